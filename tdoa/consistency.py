"""Filter consistency: the NEES of a position estimate and chi-square bands for it and for the NIS.

For an unbiased estimate ``x_hat`` of ``x`` whose reported covariance ``P`` is its true error
covariance (Gaussian errors), the normalised estimation error squared
``NEES = (x_hat - x)^T P^-1 (x_hat - x)`` is chi-square with ``d = 2`` degrees of freedom;
so is the normalised innovation squared (NIS) of a consistent filter's 2-D fix
(:func:`tdoa.tracker.fix_nis`). A NEES well above the band means the filter is over-confident
(its P too small for its error), well below it under-confident.

The per-step check across ``n`` Monte Carlo runs uses the *median* over runs, which is robust to
the few runs that lose the track: if the n values are independent chi-square(d), their sample
median ``m`` satisfies ``F(m) ~ Beta((n+1)/2, (n+1)/2)`` (F the chi-square CDF; exact for odd n,
the continuous interpolation for even n), which gives :func:`median_band`.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
from scipy import stats

__all__ = ["nees", "chi2_band", "median_band", "median_per_step"]


def nees(e: np.ndarray, P: np.ndarray) -> float:
    """Position NEES ``e^T P^-1 e``, error ``e (2,)`` [m], covariance ``P (2, 2)`` [m^2]; inf for a singular P."""
    e1, e2 = e.tolist()
    (p11, p12), (_, p22) = P.tolist()
    det = p11 * p22 - p12 * p12
    if not det > 0.0:
        return math.inf
    return (p22 * e1 * e1 - 2.0 * p12 * e1 * e2 + p11 * e2 * e2) / det


def _check(dof: object, level: object) -> tuple[int, float]:
    if isinstance(dof, bool) or not isinstance(dof, (int, np.integer)) or dof < 1:
        raise ValueError(f"dof must be an integer >= 1; got {dof!r}")
    if not (isinstance(level, (float, int)) and 0.0 < float(level) < 1.0):
        raise ValueError(f"level must be a probability in (0, 1); got {level!r}")
    return int(dof), float(level)


def chi2_band(dof: int = 2, level: float = 0.95) -> tuple[float, float]:
    """Central ``level`` interval of one chi-square(dof) value (``dof = 2``, 95%: 0.0506 to 7.38)."""
    dof, level = _check(dof, level)
    a = 0.5 * (1.0 - level)
    return float(stats.chi2.ppf(a, dof)), float(stats.chi2.ppf(1.0 - a, dof))


def median_band(n: int, dof: int = 2, level: float = 0.95) -> tuple[float, float]:
    """Central ``level`` interval of the median of ``n`` independent chi-square(dof) values (module docstring)."""
    dof, level = _check(dof, level)
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n must be an integer >= 1 (the number of runs); got {n!r}")
    a = 0.5 * (1.0 - level)
    k = 0.5 * (int(n) + 1)
    lo, hi = stats.beta.ppf([a, 1.0 - a], k, k)
    return float(stats.chi2.ppf(lo, dof)), float(stats.chi2.ppf(hi, dof))


def median_per_step(df: pd.DataFrame, column: str = "nees", *, by: tuple[str, ...] = ("policy",)) -> pd.DataFrame:
    """Median over runs of ``column`` per step (and per ``by`` group), with the 95% band of that median.

    Parameters
    ----------
    df : DataFrame
        A Monte Carlo frame (:func:`tdoa.simulate.run_monte_carlo`), columns ``step``, ``t``,
        ``column`` and ``by``.
    column : str
        ``"nees"`` or ``"nis"`` (NaN rows, i.e. steps without a track or a fix, are left out).

    Returns
    -------
    DataFrame
        Columns ``*by, step, t, median, n, lo, hi``: the median over the ``n`` runs with a finite
        value and the band of :func:`median_band` for that ``n`` (NaN where ``n = 0``).
    """
    missing = sorted({"step", "t", column, *by} - set(df.columns))
    if missing:
        raise ValueError(f"df must be a Monte Carlo frame; missing columns {missing}")
    v = df[[*by, "step", "t"]].copy()
    v["v"] = df[column].to_numpy(dtype=float)  # an inf (singular P) counts as over-confident, not as missing
    g = v.groupby([*by, "step"], sort=True)
    out = g.agg(t=("t", "first"), median=("v", "median"), n=("v", "count")).reset_index()
    bands = {n: median_band(int(n)) for n in out["n"].unique() if n > 0}
    out["lo"] = [bands[n][0] if n > 0 else np.nan for n in out["n"]]
    out["hi"] = [bands[n][1] if n > 0 else np.nan for n in out["n"]]
    return out
