"""Statistics of a Monte Carlo results frame (one row per policy x run x step): RMSE, late-window
summaries, bearings, the angular spread index and orbit onsets. The report, the recordings and
the paper-claim tests share these definitions. No rerun, no plotting.

Definitions (the report quotes them next to every number):

- RMSE at step k: ``sqrt(mean over runs of err_k^2)``, runs without a track at k (``err``
  NaN) left out, per policy (and per M).
- Late window: the second half of the episode, steps ``k > K/2`` (K the last step).
  ``rmse_late = sqrt(mean of err^2 over runs and late steps)``; ``median_late`` the median
  of err there; ``rmse_std_late`` the standard deviation over late steps of the per-step
  RMSE (the report's measure of "stable").
- Bearing ``θ_i(k) = atan2(y_t − y_i, x_t − x_i)``: the emitter seen from UAV i (the paper's
  eq 24, ``u_i = (cos θ_i, sin θ_i)``), unwrapped over time.
- Angular spread index ``S_n(k) = |Σ_i exp(j n θ_i(k))| / M`` (n = 1, 2): 1 when all bearings
  coincide, 0 at a uniform angular array (Theorem 3 / eq 31 need S_1 = S_2 = 0).
- Orbit onset of UAV i: the first step k from which, for ``ORBIT_WINDOW`` consecutive steps,
  the true range ``ρ_i = |x_i − x_t|`` stays in ``[0.9, 1.1] R_l`` and the UAV sweeps at least
  ``ORBIT_SWEEP_DEG`` of bearing around the emitter. A straight pass cannot stay in that
  annulus for 10 steps at 150 m/s (the longest chord is 1.27 km), so this is circling.
"""

from __future__ import annotations

import re

import numpy as np
import pandas as pd

from .geometry import bearings

__all__ = [
    "ORBIT_BAND",
    "ORBIT_SWEEP_DEG",
    "ORBIT_WINDOW",
    "bearings_deg",
    "late_stats",
    "orbit_onsets",
    "representative_run",
    "rmse_per_step",
    "track_bound_per_step",
    "spread_index",
    "uav_columns",
    "uav_positions",
]

ORBIT_BAND = (0.9, 1.1)
ORBIT_WINDOW = 10
ORBIT_SWEEP_DEG = 30.0

_PATTERNS = (r"x_uav(\d+)", r"uav(\d+)_x")


def uav_columns(df: pd.DataFrame) -> list[tuple[str, str, str | None]]:
    """``(x, y, heading)`` column names per UAV i = 0, 1, ... (``x_uav{i}`` or ``uav{i}_x`` naming)."""
    out = []
    for pat, fmt in zip(
        _PATTERNS, (("x_uav{}", "y_uav{}", "heading_uav{}"), ("uav{}_x", "uav{}_y", "uav{}_heading")), strict=True
    ):
        idx = sorted(int(m.group(1)) for c in df.columns if (m := re.fullmatch(pat, c)))
        for i in idx:
            x, y, h = (f.format(i) for f in fmt)
            if y in df.columns:
                out.append((x, y, h if h in df.columns else None))
        if out:
            return out
    return out


def representative_run(df: pd.DataFrame) -> int:
    """The run drawn in the path figures: the smallest run id (run 0)."""
    return int(df["run"].min())


def uav_positions(run: pd.DataFrame) -> np.ndarray:
    """``(n, M, 2)`` waypoints of one run (sorted by step); UAVs that are NaN throughout dropped."""
    cols = uav_columns(run)
    if not cols:
        return np.empty((len(run), 0, 2))
    run = run.sort_values("step")
    xy = np.stack([run[[x, y]].to_numpy(dtype=float) for x, y, _ in cols], axis=1)
    keep = np.isfinite(xy).all(axis=2).any(axis=0)
    return xy[:, keep]


def bearings_deg(run: pd.DataFrame) -> np.ndarray:
    """``(n, M)`` bearings θ_i [deg] of the true emitter seen from each UAV, unwrapped over steps."""
    uav = uav_positions(run)
    truth = run.sort_values("step")[["x_true", "y_true"]].to_numpy(dtype=float)
    if uav.shape[1] == 0:
        return np.empty((len(run), 0))
    return np.degrees(np.unwrap(bearings(uav, truth), axis=0))


def spread_index(run: pd.DataFrame, order: int = 1) -> np.ndarray:
    """``(n,)`` spread index ``|Σ exp(j order θ_i)| / M`` per step (see the module docstring)."""
    theta = np.radians(bearings_deg(run))
    if theta.shape[1] == 0:
        return np.full(len(run), np.nan)
    return np.abs(np.exp(1j * order * theta).sum(axis=1)) / theta.shape[1]


def rmse_per_step(df: pd.DataFrame, by: tuple[str, ...] = ("policy",)) -> pd.DataFrame:
    """Columns ``*by, step, t, rmse, n`` (n runs with a finite err); groups in order of appearance."""
    frame = df[[*by, "step", "t"]].copy()
    frame["sq"] = df["err"].to_numpy(dtype=float) ** 2
    g = frame.groupby([*by, "step"], sort=False)
    out = g.agg(t=("t", "first"), mse=("sq", "mean"), n=("sq", "count")).reset_index()
    out["rmse"] = np.sqrt(out.pop("mse"))
    return out.sort_values([*by, "step"], kind="stable").reset_index(drop=True)


def track_bound_per_step(df: pd.DataFrame, by: tuple[str, ...] = ("policy",)) -> pd.DataFrame:
    """Columns ``*by, step, t, bound``: ``sqrt`` of the mean over runs of the track bound's trace (frame column
    ``crlb_trace_track``, :mod:`tdoa.track_bound`) [m], the RMSE an estimator at the bound would have; ``inf``
    where a run's bound is (a moving emitter's first step). Groups in order of appearance."""
    g = df.groupby([*by, "step"], sort=False)
    out = g.agg(t=("t", "first"), mean=("crlb_trace_track", "mean")).reset_index()
    out["bound"] = np.sqrt(out.pop("mean"))
    return out.sort_values([*by, "step"], kind="stable").reset_index(drop=True)


def late_stats(df: pd.DataFrame, by: tuple[str, ...] = ("policy",)) -> pd.DataFrame:
    """Per group: ``rmse_late, median_late, rmse_std_late, runs, steps, lost`` over steps k > K/2.

    ``lost``: runs whose error at the last step exceeds 10x that step's median error (a lost
    track; such runs dominate an RMSE).
    """
    last = int(df["step"].max())
    late = df[df["step"] > last / 2]
    per_step = rmse_per_step(late, by)
    rows = []
    for key, grp in late.groupby(list(by), sort=False):
        key = key if isinstance(key, tuple) else (key,)
        err = grp["err"].to_numpy(dtype=float)
        err = err[np.isfinite(err)]
        sel = np.ones(len(per_step), bool)
        for col, val in zip(by, key, strict=True):
            sel &= (per_step[col] == val).to_numpy()
        end = grp[grp["step"] == grp["step"].max()]["err"].to_numpy(dtype=float)
        med_end = np.nanmedian(end) if np.isfinite(end).any() else np.nan
        rows.append(
            {
                **dict(zip(by, key, strict=True)),
                "rmse_late": float(np.sqrt(np.mean(err**2))) if err.size else np.nan,
                "median_late": float(np.median(err)) if err.size else np.nan,
                "rmse_std_late": float(np.nanstd(per_step.loc[sel, "rmse"])) if sel.any() else np.nan,
                "runs": int(grp["run"].nunique()),
                "steps": int(grp["step"].nunique()),
                "lost": int(np.sum(~(end <= 10 * med_end))) if np.isfinite(med_end) else int(end.size),
            }
        )
    return pd.DataFrame(rows)


def orbit_onsets(df: pd.DataFrame, R_l: float) -> pd.DataFrame:
    """One row per (run, UAV): ``run, uav, onset_step, onset_t`` (NaN where the UAV never orbits).

    ``df`` holds one policy (and one M). Definition in the module docstring.
    """
    lo, hi = (f * R_l for f in ORBIT_BAND)
    rows = []
    for run_id, run in df.groupby("run", sort=True):
        run = run.sort_values("step")
        uav = uav_positions(run)
        truth = run[["x_true", "y_true"]].to_numpy(dtype=float)
        steps = run["step"].to_numpy()
        t = run["t"].to_numpy(dtype=float)
        rho = np.hypot(*(uav - truth[:, None, :]).transpose(2, 0, 1))  # (n, M)
        if uav.shape[1] == 0:
            continue
        phi = np.degrees(np.unwrap(bearings(uav, truth), axis=0))
        inside = (rho >= lo) & (rho <= hi)
        n = len(run)
        for i in range(uav.shape[1]):
            onset = None
            for k in range(n - ORBIT_WINDOW + 1):
                w = slice(k, k + ORBIT_WINDOW)
                if inside[w, i].all() and abs(phi[k + ORBIT_WINDOW - 1, i] - phi[k, i]) >= ORBIT_SWEEP_DEG:
                    onset = k
                    break
            rows.append(
                {
                    "run": int(run_id),
                    "uav": i,
                    "onset_step": float(steps[onset]) if onset is not None else np.nan,
                    "onset_t": float(t[onset]) if onset is not None else np.nan,
                }
            )
    return pd.DataFrame(rows, columns=["run", "uav", "onset_step", "onset_t"])
