"""Seeded percentile bootstrap over Monte Carlo runs, and the interval rule behind every §5 verdict.

A §5 claim compares a statistic of the runs (a median over runs of a per-run number) with
a threshold. Resampling the runs with replacement :data:`N_BOOT` times from
``np.random.default_rng(BOOT_SEED)`` gives a 95% percentile interval; the verdict is
*holds* when the whole interval lies on the claimed side of the threshold, *differs* when
it lies wholly on the other side, and *inconclusive* when it straddles it
(:func:`interval_verdict`). Paired comparisons (two policies on common random numbers:
run r of each policy sees the same noise) resample the run ids once for both arms.
Deterministic: the same runs give the same interval.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .fmt import num

__all__ = [
    "BOOT_SEED",
    "LEVEL",
    "N_BOOT",
    "Interval",
    "bootstrap",
    "combine",
    "interval_verdict",
    "median_diff",
    "median_of",
    "median_ratio",
]

N_BOOT = 2000
BOOT_SEED = 20250101
LEVEL = 0.95


@dataclass(frozen=True)
class Interval:
    """A statistic and its bootstrap interval ``[lo, hi]`` (``n``: runs resampled)."""

    value: float
    lo: float
    hi: float
    n: int

    def text(self, sig: int = 3, unit: str = "") -> str:
        u = f" {unit}" if unit else ""
        return f"{num(self.value, sig)}{u} (95% CI {num(self.lo, sig)}–{num(self.hi, sig)}, {self.n} runs)"


def bootstrap(stat, *samples: np.ndarray, paired: bool = True) -> Interval:
    """95% percentile interval of ``stat(*samples)`` over runs resampled with replacement.

    Parameters
    ----------
    stat : callable
        ``stat(*arrays, axis=-1) -> ndarray``, vectorised over leading axes (e.g. a ratio of medians).
    samples : ndarray (n,) each
        One number per run and arm; NaN entries are dropped (per arm; a paired comparison
        drops a run missing in either arm).
    paired : bool
        Resample the same run indices for every arm (common random numbers); needs equal lengths.
    """
    arrs = [np.asarray(s, dtype=float) for s in samples]
    if paired:
        if len({a.size for a in arrs}) != 1:
            raise ValueError(f"paired samples must have equal lengths; got {[a.size for a in arrs]}")
        keep = np.logical_and.reduce([~np.isnan(a) for a in arrs])
        arrs = [a[keep] for a in arrs]
    else:
        arrs = [a[~np.isnan(a)] for a in arrs]
    sizes = [a.size for a in arrs]
    if min(sizes) == 0:
        return Interval(np.nan, np.nan, np.nan, 0)
    rng = np.random.default_rng(BOOT_SEED)
    if paired:
        idx = rng.integers(0, sizes[0], (N_BOOT, sizes[0]))
        draws = [a[idx] for a in arrs]
    else:
        draws = [a[rng.integers(0, a.size, (N_BOOT, a.size))] for a in arrs]
    with np.errstate(invalid="ignore", divide="ignore"):
        point = float(stat(*arrs, axis=-1))
        boot = np.asarray(stat(*draws, axis=-1), dtype=float)
    alpha = (1 - LEVEL) / 2
    lo, hi = np.quantile(boot, [alpha, 1 - alpha])
    return Interval(point, float(lo), float(hi), min(sizes))


def interval_verdict(iv: Interval, threshold: float, *, claimed: str = "below") -> str:
    """``holds`` if the interval lies wholly on the ``claimed`` side of ``threshold`` ("below" or "above"),
    ``differs`` if wholly on the other side (touching counts as not clearing), else ``inconclusive``."""
    if not (np.isfinite(iv.lo) or np.isfinite(iv.hi)) and np.isnan(iv.value):
        return "inconclusive"
    below, above = iv.hi < threshold, iv.lo > threshold
    if claimed == "below":
        return "holds" if below else "differs" if above else "inconclusive"
    return "holds" if above else "differs" if below else "inconclusive"


def combine(verdicts: list[str]) -> str:
    """All parts hold: holds; any part differs: differs; otherwise inconclusive."""
    if all(v == "holds" for v in verdicts):
        return "holds"
    return "differs" if "differs" in verdicts else "inconclusive"


def median_ratio(a: np.ndarray, b: np.ndarray, axis: int = -1) -> np.ndarray:
    """``median(a) / median(b)`` along ``axis`` (the statistic of a paired comparison of two arms)."""
    return np.median(a, axis) / np.median(b, axis)


def median_of(a: np.ndarray, axis: int = -1) -> np.ndarray:
    """``median(a)`` along ``axis`` (one arm against a fixed threshold)."""
    return np.median(a, axis)


def median_diff(a: np.ndarray, b: np.ndarray, axis: int = -1) -> np.ndarray:
    """``median(a) - median(b)`` along ``axis``."""
    return np.median(a, axis) - np.median(b, axis)
