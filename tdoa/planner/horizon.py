"""The planning horizon: the sampled future waypoints a heading set is scored on (this project's eq 51 over H steps).

Each UAV holds its new heading; from where that line meets the circle R_l about the estimate it
flies along the circle (``continuation="orbit"``) or its waypoints are pulled radially out onto it
(``"project"``). H = 1 is the paper's objective: the next waypoint alone.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from ..dynamics import step_uavs
from .config import PlannerConfig
from .policy import PlanningState

__all__ = ["horizon_schedule", "horizon_emitter", "horizon_relative", "horizon_waypoints", "next_positions"]


@lru_cache(maxsize=256)
def _schedule(H: int, stride: int, H_eff: int) -> tuple[np.ndarray, np.ndarray]:
    """Sampled steps and the number of steps each stands for: 1, 1 + s, ... <= H (weight s each),
    then every 3 s steps up to ``H_eff`` (weight 3 s each)."""
    dense = np.arange(1, H + 1, stride, dtype=float)
    tail = np.arange(dense[-1] + 3 * stride, H_eff + 1, 3 * stride, dtype=float)
    steps = np.concatenate([dense, tail])
    weights = np.concatenate([np.full(dense.size, float(stride)), np.full(tail.size, 3.0 * stride)])
    for a in (steps, weights):
        a.flags.writeable = False
    return steps, weights


def horizon_schedule(state: PlanningState, config: PlannerConfig) -> tuple[np.ndarray, np.ndarray]:
    """Steps h at which the horizon is sampled, and the number of steps each sample stands for.

    Steps ``1, 1 + s, 1 + 2 s, ... <= H`` (``H = horizon``, ``s = horizon_stride``). With
    ``horizon_max > H`` the horizon extends to the steps the farthest UAV needs to fly
    straight to R_l of the estimate (at most ``horizon_max``), sampled every ``3 s`` steps,
    so that a UAV far out sees the value of closing in. H = 1 is the paper's one-step objective:
    the next waypoint alone, whatever ``horizon_max``.
    """
    H, s = config.horizon, config.horizon_stride
    H_eff = H
    if H > 1 and config.horizon_max > H and "range_low" in config.constraints:
        d = state.positions - state.estimate
        need = (float(np.sqrt((d * d).sum(axis=1)).max()) - config.R_l) / config.step_length
        H_eff = int(min(config.horizon_max, max(H, np.ceil(need))))
    return _schedule(H, s, H_eff)


def _emitter_drift(state: PlanningState, config: PlannerConfig) -> np.ndarray | None:
    """Emitter displacement per step, ``T v`` [m] (2,), or None for a static emitter (``state.velocity``)."""
    v = state.velocity
    if v is None:
        return None
    v = np.asarray(v, dtype=float)
    return None if not v.any() else config.T * v


def horizon_emitter(state: PlanningState, config: PlannerConfig) -> np.ndarray:
    """Emitter position at the horizon's sampled steps: (n, 2) with a velocity estimate, else the estimate (2,)."""
    drift = _emitter_drift(state, config)
    if drift is None:
        return state.estimate
    return state.estimate + horizon_schedule(state, config)[0][:, None] * drift


def horizon_waypoints(delta: np.ndarray, state: PlanningState, config: PlannerConfig) -> np.ndarray:
    """Waypoints (..., n, M, 2) [m] of the planning horizon for real heading changes ``delta (..., M)``.

    :func:`horizon_relative` in the ground frame: the emitter at each sampled step is
    :func:`horizon_emitter`.
    """
    delta = np.asarray(delta, dtype=float)
    M = delta.shape[-1]
    z = horizon_relative(delta.reshape(-1, M).T, state, config)  # (M, N, n)
    z = np.moveaxis(z, 0, -1).reshape(delta.shape[:-1] + z.shape[-1:] + (M,))  # (..., n, M)
    em = horizon_emitter(state, config)
    if em.ndim == 2:
        return np.stack([z.real + em[:, 0, None], z.imag + em[:, 1, None]], axis=-1)
    return np.stack([z.real + em[0], z.imag + em[1]], axis=-1)


def horizon_relative(levels: np.ndarray, state: PlanningState, config: PlannerConfig) -> np.ndarray:
    """Sampled horizon waypoints relative to the emitter, ``x + i y`` [m], for a table of heading changes.

    ``levels (M, K)``: row i holds K real heading changes of UAV i; the result ``(M, K, n)`` holds the
    n sampled waypoints (:func:`horizon_schedule`) of each, relative to the emitter at that step. A
    UAV's horizon depends on its own heading change only, so a candidate set that reuses a few values
    per UAV (a grid, coordinate lines) is scored from one such table.

    Step h of UAV i is ``x_i(k) + h v0 T e(u_i(k-1) + delta_i)`` (the new heading held) until, in the
    frame of the emitter (static at the estimate, or moving with ``state.velocity``), its line meets
    the circle R_l about it (with "range_low" active). ``continuation="orbit"``: from the entry point
    the UAV flies along the circle at v0, in the co-rotation sense (``orbit``) or, without the rule,
    the sense of its velocity at entry; ``"project"``: waypoints inside the circle are pulled radially
    out onto it. Step 1 is the true next waypoint (eq 50). The circle is taken at ``R_l (1 + 1e-9)``,
    so that with ``r0 = R_l`` its waypoints never straddle the noise model's jump of the FIM at ``r0``.
    """
    L = config.step_length
    d = L * np.exp(1j * (state.headings[:, None] + levels))  # (M, K) displacement per step relative to the emitter
    drift = _emitter_drift(state, config)
    if drift is not None:
        d = d - complex(drift[0], drift[1])
    steps = horizon_schedule(state, config)[0]  # (n,)
    d0 = state.positions - state.estimate
    p0 = (d0[:, 0] + 1j * d0[:, 1])[:, None]  # (M, 1)
    z = p0[..., None] + d[..., None] * steps  # (M, K, n)
    if config.horizon > 1 and "range_low" in config.constraints:
        R = config.R_l * (1.0 + 1e-9)  # just outside: off the noise model's jump at r0 (= R_l by default)
        if config.continuation == "project":
            r = np.abs(z)
            inside = r < R
            inside[..., 0] = False
            if inside.any():
                z = np.where(inside, z * (R / np.where(inside, r, 1.0)), z)
        else:
            speed = np.abs(d) if drift is not None else L
            w = d / speed  # unit direction of the relative motion
            b = p0.real * w.real + p0.imag * w.imag  # ray p0 + t w meets |p| = R: t^2 + 2 b t + |p0|^2 - R^2 = 0
            disc = b * b - (np.abs(p0) ** 2 - R * R)
            hits = (disc > 0) & (b < 0)
            if not hits.any():  # no line meets the circle: the straight lines are the horizon
                return z
            t_in = -b - np.sqrt(np.where(hits, disc, 1.0))  # distance to the circle
            s_in = np.where(hits, np.maximum(t_in / speed, 1.0), np.inf)  # step of entry; step 1 is flown as it is
            if not float(s_in.min()) < steps[-1]:  # no line enters it within the horizon
                return z
            on = steps > s_in[..., None]
            on[..., 0] = False
            if on.any():
                s_e = np.where(hits, s_in, 0.0)
                q = p0 + s_e * d  # entry point, |q| = R
                sign = config.orbit_sign
                if sign == 0.0:
                    sign = np.where((q.real * d.imag - q.imag * d.real) >= 0, 1.0, -1.0)[..., None]
                z = np.where(on, q[..., None] * np.exp(1j * (sign * L / R) * (steps - s_e[..., None])), z)
    return z


def next_positions(delta: np.ndarray, state: PlanningState, config: PlannerConfig) -> np.ndarray:
    """Waypoints x(k+1) [m], shape (..., M, 2), for heading changes ``delta (..., M)`` (eq 50)."""
    return step_uavs(state.positions, state.headings + delta, config.v0, config.T)
