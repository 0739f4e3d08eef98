"""Statistics behind the paper's §5 claims, computed from a results frame (tests and report share them).

* :func:`angular_concentration`: ``|sum_i exp(i theta_i)| / M`` per (policy, M, run, step),
  theta_i the bearing of UAV i seen from the true emitter. 1 is a swarm seen in one direction,
  0 a balanced spread such as a uniform angular array (§5.1, Fig 4b; Theorem 3).
* :func:`orbit_onsets`: when a UAV closes to the lower range limit and then circles the emitter
  (§5.2: "UAV1 ... starts to rotate around the emitter ... at about t = 63 s").
"""

from __future__ import annotations

import numpy as np
import pandas as pd

__all__ = ["angular_concentration", "orbit_onsets", "uav_positions"]

_KEYS = ["policy", "M", "run", "step"]


def uav_positions(df: pd.DataFrame) -> np.ndarray:
    """UAV positions ``(n_rows, M_max, 2)`` from the ``x_uav{i}, y_uav{i}`` columns (NaN where a row has fewer UAVs)."""
    n = 0
    while f"x_uav{n}" in df.columns:
        n += 1
    if n == 0:
        raise ValueError("df must have UAV position columns x_uav0, y_uav0, ... (a run_monte_carlo frame)")
    return np.stack([df[[f"x_uav{i}", f"y_uav{i}"]].to_numpy(dtype=float) for i in range(n)], axis=1)


def angular_concentration(df: pd.DataFrame) -> pd.DataFrame:
    """``|sum_i exp(i theta_i)| / M`` for every row of a results frame.

    Returns columns ``policy, M, run, step, t, concentration`` (UAVs with NaN positions,
    i.e. beyond the row's M, are left out).
    """
    X = uav_positions(df)
    d = X - df[["x_true", "y_true"]].to_numpy(dtype=float)[:, None, :]
    z = np.exp(1j * np.arctan2(d[..., 1], d[..., 0]))
    ok = np.isfinite(d).all(axis=-1)
    total = np.where(ok, z, 0.0).sum(axis=1)
    out = df[[k for k in (*_KEYS, "t") if k in df.columns]].copy()
    out["concentration"] = np.abs(total) / ok.sum(axis=1)
    return out.reset_index(drop=True)


def orbit_onsets(
    df: pd.DataFrame, *, R_l: float, enter: float = 1.2, stay: float = 2.0, sweep_deg: float = 90.0, window: int = 60
) -> pd.DataFrame:
    """The first time each UAV closes to ``enter * R_l`` of the true emitter and then orbits it.

    A UAV *orbits from step k* when ``r(k) <= enter * R_l`` for the first time, and over the
    next ``window`` steps (or to the end of the run) it stays within ``stay * R_l`` while its
    bearing seen from the emitter (unwrapped) sweeps at least ``sweep_deg`` degrees.

    Returns one row per (policy, M, run, uav) with columns ``t_enter`` (first time within
    ``enter * R_l``, NaN if never), ``t_onset`` (= ``t_enter`` when the orbit condition holds
    there, else NaN) and ``sweep_deg`` (the bearing sweep measured over the window).
    """
    if not (np.isfinite(R_l) and R_l > 0):
        raise ValueError(f"R_l must be a finite number > 0 [m]; got {R_l!r}")
    rows = []
    keys = [k for k in ("policy", "M", "run") if k in df.columns]
    for key, run in df.groupby(keys, sort=False):
        run = run.sort_values("step")
        X = uav_positions(run)
        d = X - run[["x_true", "y_true"]].to_numpy(dtype=float)[:, None, :]
        r = np.hypot(d[..., 0], d[..., 1])
        t = run["t"].to_numpy(dtype=float)
        for i in range(X.shape[1]):
            if not np.isfinite(r[:, i]).any():
                continue
            inside = np.flatnonzero(r[:, i] <= enter * R_l)
            row = dict(zip(keys, key if isinstance(key, tuple) else (key,), strict=True))
            row.update(uav=i, t_enter=np.nan, t_onset=np.nan, sweep_deg=np.nan)
            if inside.size:
                k = int(inside[0])
                seg = slice(k, min(k + window + 1, len(t)))
                phi = np.unwrap(np.arctan2(d[seg, i, 1], d[seg, i, 0]))
                sweep = float(np.degrees(phi.max() - phi.min()))
                row.update(t_enter=t[k], sweep_deg=sweep)
                if sweep >= sweep_deg and (r[seg, i] <= stay * R_l).all():
                    row["t_onset"] = t[k]
            rows.append(row)
    return pd.DataFrame(rows)
