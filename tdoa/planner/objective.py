r"""Planning objective (eq 51), constraints (eq 52-56) and log barrier (eq 58-59), batched.

Everything here takes candidate heading changes ``delta (..., M)`` for one
planning state and is vectorised over the leading axes, so a planner evaluates a
whole candidate set (or the M complex-step perturbations that give an exact
gradient) in one call. Complex inputs are propagated (the planners' own calls take
faster real-arithmetic paths, tested equal).

* Objective, eq (51), at the emitter *estimate* x_hat, over the sampled waypoints of
  the horizon (:mod:`~tdoa.planner.horizon`; H = 1 is the paper's next waypoint):
  ``objective="posterior"``: ``f = tr (sum_h J_h)^-1`` for ``k <= crlb_steps``, else
  ``f = tr (P_pred^-1 + sum_h J_h)^-1`` (eq 43); ``objective="crlb"``:
  ``f = tr (mean_h J_h)^-1`` at every step. The planner minimises ``ln f`` (f spans
  5-9 decades along an episode).
* Margins, eq (53)-(56) with the index slips corrected: ``g1_i = R_h - |x_i' - x_hat|``,
  ``g2_i = |x_i' - x_hat| - R_l``, ``g3_ij = c_h - |x_i' - x_j'|``, ``g4_ij = |x_i' - x_j'| - c_l``
  for the next waypoints ``x'`` and pairs ``i < j``; with ``range_sigma > 0`` the barrier
  uses the robust range margins of :func:`range_buffer`.
* Barrier, eq (58)-(59): ``G = ln f + gamma * (-sum ln g)`` over the active
  constraints; ``G = +inf`` outside the feasible set.
* Walls (additions, see :class:`~tdoa.planner.config.PlannerConfig`), which make ``G``
  infinite but add no term: viability (:mod:`~tdoa.planner.viability`) and the
  co-rotation rule near R_l (:func:`corotation_ok`).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ..dynamics import step_uavs
from ..fim import _fim_batched
from ..noise import NoiseModel
from .config import PlannerConfig
from .horizon import _horizon_relative, horizon_emitter, horizon_schedule, horizon_waypoints
from .viability import _norm, _pairs, viability_margin

__all__ = [
    "PlanningState",
    "next_positions",
    "horizon_waypoints",
    "margins",
    "range_buffer",
    "viability_margin",
    "corotation_ok",
    "log_objective",
    "horizon_log_objective",
    "barrier_objective",
]


@dataclass(frozen=True)
class PlanningState:
    """What a policy knows at step k when it picks the headings for step k -> k+1.

    Attributes
    ----------
    k : int
        Time step (1-based, as in the paper).
    positions : ndarray (M, 2)
        Current waypoints x_i(k) [m].
    headings : ndarray (M,)
        Headings u_i(k-1) flown into the current waypoints [rad].
    estimate : ndarray (2,)
        Current emitter position estimate x_hat_t(k) [m].
    P_pred : ndarray (2, 2) or None
        Predicted position covariance P_{k+1|k} (posterior objective, robust margins; None: unknown).
    noise : NoiseModel
        The range-noise model the planner assumes.
    velocity : ndarray (2,) or None
        Emitter velocity estimate [m/s] (constant-velocity track); the planning horizon then
        moves the emitter along it. None (the default): a static emitter at the estimate.
    """

    k: int
    positions: np.ndarray
    headings: np.ndarray
    estimate: np.ndarray
    P_pred: np.ndarray | None
    noise: NoiseModel
    velocity: np.ndarray | None = None


def next_positions(delta: np.ndarray, state: PlanningState, config: PlannerConfig) -> np.ndarray:
    """Waypoints x(k+1), shape (..., M, 2), for heading changes ``delta (..., M)`` (eq 50)."""
    return step_uavs(state.positions, state.headings + delta, config.v0, config.T)


def margins(X: np.ndarray, estimate: np.ndarray, config: PlannerConfig) -> dict[str, np.ndarray]:
    """Constraint margins [m] of eq (53)-(56) for waypoints ``X (..., M, 2)``.

    Returns ``{"range_high": g1 (..., M), "range_low": g2 (..., M), "comm": g3 (..., P),
    "collision": g4 (..., P)}`` with ``P = M(M-1)/2`` pairs i < j; a margin >= 0 is feasible.
    """
    dist = _norm(X - estimate)
    i, j = _pairs(X.shape[-2])
    sep = _norm(X[..., i, :] - X[..., j, :])
    return {
        "range_high": config.R_h - dist,
        "range_low": dist - config.R_l,
        "comm": config.c_h - sep,
        "collision": sep - config.c_l,
    }


def range_buffer(state: PlanningState, config: PlannerConfig) -> tuple[np.ndarray, float]:
    """Robust buffers [m] on the range constraints: per UAV (M,) along its line of sight, and the largest.

    ``b_i = min(range_sigma * sqrt(e_i^T P_pred e_i), range_margin_cap)`` with ``e_i`` the unit
    vector from the estimate to UAV i's current waypoint; the scalar is the same with P's
    largest eigenvalue (the viability wall's circles see every direction). Zero when
    ``range_sigma = 0`` or P is unknown.
    """
    M = state.positions.shape[0]
    P = state.P_pred
    if config.range_sigma <= 0.0 or P is None or not np.all(np.isfinite(P)):
        return np.zeros(M), 0.0
    d = state.positions - state.estimate
    r = _norm(d)
    e = d / np.where(r > 0, r, 1.0)[:, None]
    var = P[0, 0] * e[:, 0] ** 2 + 2.0 * P[0, 1] * e[:, 0] * e[:, 1] + P[1, 1] * e[:, 1] ** 2
    lam = 0.5 * (P[0, 0] + P[1, 1]) + np.hypot(0.5 * (P[0, 0] - P[1, 1]), P[0, 1])
    cap = config.range_margin_cap
    b = np.minimum(config.range_sigma * np.sqrt(np.maximum(var, 0.0)), cap)
    return b, float(min(config.range_sigma * np.sqrt(max(lam, 0.0)), cap))


def corotation_ok(delta: np.ndarray, state: PlanningState, config: PlannerConfig) -> np.ndarray:
    """The co-rotation rule (``config.orbit``) for heading changes ``delta (..., M)``: bool (...).

    UAV i with ``|x_i(k) - x_hat| < R_l + orbit_zone`` must fly with a non-negative
    component along the common sense of rotation about the estimate:
    ``t_i = s sin(u_i - beta_i) >= min(0, max_{|d| <= u_max} s sin(u_i(k-1) + d - beta_i))``
    (``s = +1`` counter-clockwise, ``beta_i`` the bearing of UAV i seen from the estimate):
    a UAV that cannot comply in one step must turn toward compliance at the full rate.
    Always satisfiable UAV by UAV. All True when the rule is off.
    """
    return _corotation_mask(np.asarray(delta), _context(state, config))


def _corotation_rule(state: PlanningState, config: PlannerConfig):
    """(near (M,), s (u(k-1) - beta) (M,), threshold (M,)) of the co-rotation rule, or None when it is off."""
    s = config.orbit_sign
    if s == 0.0:
        return None
    d = state.positions - state.estimate
    near = _norm(d) < config.R_l + config.orbit_zone  # (M,)
    if not near.any():
        return None
    beta = np.arctan2(d[:, 1], d[:, 0])
    base = s * (state.headings - beta)
    y = np.mod(base + np.pi, 2.0 * np.pi) - np.pi  # s (u - beta) in [-pi, pi)
    u = config.u_max
    reach_top = np.abs(np.mod(y - 0.5 * np.pi + np.pi, 2.0 * np.pi) - np.pi) <= u  # pi/2 within [y - u, y + u]
    best = np.where(reach_top, 1.0, np.maximum(np.sin(y - u), np.sin(y + u)))
    need = np.where(near, np.minimum(0.0, best) - 1e-9, -np.inf)
    return near, base, need


def _corotation_mask(delta: np.ndarray, ctx: _Context) -> np.ndarray:
    if ctx.corotation is None:
        return np.ones(delta.shape[:-1], dtype=bool)
    _, base, need = ctx.corotation
    s = ctx.config.orbit_sign
    return np.all(np.sin(base + s * np.real(delta)) >= need, axis=-1)


def horizon_log_objective(W: np.ndarray, state: PlanningState, config: PlannerConfig) -> np.ndarray:
    """``ln f`` of eq (51) at the estimate for horizon waypoints ``W (..., H, M, 2)``; +inf where singular.

    ``objective="crlb"``: ``f = tr (mean_h J_h)^-1``; ``"posterior"``: ``f = tr (sum_h J_h)^-1``
    for ``k <= crlb_steps``, else ``tr (P_pred^-1 + sum_h J_h)^-1``; sums and means over every
    step of the horizon, each sample of :func:`horizon_schedule` standing for its weight in
    steps. Same value for H = 1.
    """
    emitter = horizon_emitter(state, config) if W.shape[-3] > 1 else state.estimate
    return _information_log_objective(W, emitter, state, config)


def _information_log_objective(W: np.ndarray, emitter: np.ndarray, state: PlanningState, config: PlannerConfig):
    """:func:`horizon_log_objective` with the emitter at ``emitter`` (the FIM is translation invariant)."""
    J11, J12, J22 = _fim_batched(W, emitter, state.noise, config.variance_term, strict=False)
    n = W.shape[-3]
    posterior = config.objective == "posterior"
    if n > 1:  # information summed over the steps the samples stand for
        w = horizon_schedule(state, config)[1]
        if posterior:
            J11, J12, J22 = J11 @ w, J12 @ w, J22 @ w
        else:  # the mean over the horizon
            w = w / w.sum()
            J11, J12, J22 = J11 @ w, J12 @ w, J22 @ w
    else:
        J11, J12, J22 = J11[..., 0], J12[..., 0], J22[..., 0]
    if posterior and state.P_pred is not None and state.k > config.crlb_steps:
        P = state.P_pred
        det_p = P[0, 0] * P[1, 1] - P[0, 1] ** 2
        J11 = J11 + P[1, 1] / det_p
        J22 = J22 + P[0, 0] / det_p
        J12 = J12 - P[0, 1] / det_p
    det = J11 * J22 - J12 * J12
    tr = J11 + J22
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.log(tr / det)
    bad = ~(np.real(det) > 1e-13 * np.real(tr) ** 2) | ~np.isfinite(out)
    return np.where(bad, np.inf, out)


def log_objective(X: np.ndarray, state: PlanningState, config: PlannerConfig) -> np.ndarray:
    """``ln f`` of eq (51) at the estimate for next waypoints ``X (..., M, 2)`` (H = 1); +inf where J is singular."""
    return horizon_log_objective(X[..., None, :, :], state, config)


def barrier_objective(
    delta: np.ndarray,
    state: PlanningState,
    config: PlannerConfig,
    *,
    check_viability: bool = True,
    corotation: bool = True,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eq (58): ``G = ln f + gamma B`` for heading changes ``delta (..., M)``.

    ``ln f`` is the horizon objective (:func:`horizon_waypoints`, :func:`horizon_log_objective`),
    ``B`` is eq (59) over the active constraints g1..g4 of the next waypoints (with the
    robust range buffers of :func:`range_buffer`). The viability margin (when
    ``config.viability``) and the co-rotation rule (when ``config.orbit`` and
    ``corotation``) are hard walls: they make ``G`` infinite where violated but add no log
    term, so ``G`` and its gradient away from them do not depend on them;
    ``check_viability=False`` skips the viability wall (the planner's gradient evaluations).

    Returns
    -------
    G : ndarray (...)
        +inf outside the feasible set.
    log_f : ndarray (...)
        The objective alone.
    violation : ndarray (...)
        Sum over active constraints of ``w max(0, -g) / scale`` (0 where feasible), the
        quantity a planner minimises to recover from an infeasible state. Scales are the
        constraint limits (R_h, R_l, c_h, c_l; R_l for the joint viability margin and c_l
        for its UAV-UAV part); the weight ``w`` is 1000 for the UAV-UAV terms (they are
        physical and do not depend on the emitter estimate, which can jump) and 1 otherwise.
        The co-rotation rule does not enter it.
    """
    delta = np.asarray(delta)
    ctx = _context(state, config)
    e = _evaluate(delta, ctx)
    feasible = e.feasible
    if corotation:
        feasible = feasible & _corotation_mask(delta, ctx)
    violation = e.violation
    if config.viability and check_viability and config.constraints:
        v, v_pair = _viability(delta, e.X, ctx, both=True)
        feasible = feasible & (v > 0)
        if not feasible.all():  # violations only matter where some candidate is infeasible
            violation = violation + _viability_violation(v, v_pair, config)
    G = np.where(feasible, e.G, np.inf)
    return G, e.log_f, violation


@dataclass(frozen=True, eq=False)
class _Context:
    """Per-state constants of one planning step (internal: built once, shared by every evaluation)."""

    state: PlanningState
    config: PlannerConfig
    buffer: np.ndarray  # (M,) robust range buffers along each line of sight
    buffer_max: float  # robust buffer for the viability wall
    corotation: tuple | None  # _corotation_rule(state, config)


def _context(state: PlanningState, config: PlannerConfig) -> _Context:
    b, b_max = range_buffer(state, config)
    return _Context(state, config, b, b_max, _corotation_rule(state, config))


@dataclass(frozen=True, eq=False)
class _Evaluation:
    """One batched evaluation without the walls (internal: the planners reuse its pieces)."""

    X: np.ndarray  # (..., M, 2) next waypoints
    log_f: np.ndarray  # (...)
    G: np.ndarray  # (...) ln f + gamma B (meaningful where feasible)
    feasible: np.ndarray  # (...) bool: finite objective, every active margin > 0
    violation: np.ndarray  # (...) normalised violation of the margins


def _evaluate(delta: np.ndarray, ctx: _Context, *, lazy: bool = False) -> _Evaluation:
    """Waypoints, objective, barrier, feasibility and margin violation of ``delta (n, M)`` or ``(M,)``.

    With ``lazy=True`` the objective is computed only where every margin is positive
    (elsewhere ``log_f = G = +inf``): the recovery search, where most candidates fail."""
    state, config = ctx.state, ctx.config
    W = None
    if config.horizon > 1 and np.iscomplexobj(delta):
        W = horizon_waypoints(delta, state, config)
        X = W[..., 0, :, :]
    elif config.horizon > 1:  # the complex-arithmetic path, relative to the (moving) emitter
        Zh = _horizon_relative(delta, state, config)
        W = np.stack([Zh.real, Zh.imag], axis=-1)
        X = W[..., 0, :, :] + state.estimate
        if state.velocity is not None:
            X = X + config.T * np.asarray(state.velocity, dtype=float)
        W = (W, np.zeros(2))
    else:
        X = next_positions(delta, state, config)
    m, scale = _active_margins(X, ctx)
    shape = X.shape[:-2]
    if m is not None:
        mr = np.real(m)
        positive = mr > 0
        margin_ok = positive.all(axis=-1)
        violation = np.zeros(shape) if margin_ok.all() else (np.maximum(0.0, -mr) / scale).sum(axis=-1)
    else:
        margin_ok, violation = np.ones(shape, dtype=bool), np.zeros(shape)
    if lazy and delta.ndim == 2 and not margin_ok.all():
        idx = np.flatnonzero(margin_ok)
        log_f = np.full(shape, np.inf)
        if len(idx):
            W_idx = None if W is None else (W[0][idx], W[1]) if isinstance(W, tuple) else W[idx]
            log_f[idx] = np.real(_log_f(X[idx], W_idx, state, config))
    else:
        log_f = _log_f(X, W, state, config)
    feasible = margin_ok & np.isfinite(np.real(log_f))
    G = log_f
    if m is not None and config.gamma != 0.0:
        G = log_f - config.gamma * np.log(np.where(positive, m, 1.0)).sum(axis=-1)
    return _Evaluation(X=X, log_f=log_f, G=G, feasible=feasible, violation=violation)


def _log_f(X, W, state, config):
    if W is None:
        return log_objective(X, state, config)
    if isinstance(W, tuple):  # waypoints relative to the estimate, and the origin as the emitter
        return _information_log_objective(W[0], W[1], state, config)
    return horizon_log_objective(W, state, config)


def _viability(delta, X, ctx: _Context, *, both: bool):
    """Viability margin of the next waypoints (and, with ``both``, of its UAV-UAV family alone)."""
    heading = ctx.state.headings + delta
    est, cfg = ctx.state.estimate, ctx.config
    return viability_margin(X, heading, est, cfg, buffer=ctx.buffer_max, per_family=both, exact=False)


def _viability_violation(v: np.ndarray, v_pair: np.ndarray, config: PlannerConfig) -> np.ndarray:
    v, v_pair = np.real(v), np.real(v_pair)
    return np.maximum(0.0, -v) / config.R_l + np.maximum(0.0, -v_pair) / (config.c_l / 1e3)


def _active_margins(X: np.ndarray, ctx: _Context) -> tuple[np.ndarray | None, np.ndarray | None]:
    """The active margins g1..g4 (robust range margins) side by side on the last axis, and each column's scale."""
    config = ctx.config
    if not config.constraints:
        return None, None
    est = ctx.state.estimate
    if np.iscomplexobj(X):
        g = margins(X, est, config)
    else:  # the same margins in complex arithmetic (fewer array operations)
        Z = X[..., 0] + 1j * X[..., 1]
        dist = np.abs(Z - complex(est[0], est[1]))
        i, j = _pairs(X.shape[-2])
        sep = np.abs(Z[..., i] - Z[..., j])
        g = {"range_high": config.R_h - dist, "range_low": dist - config.R_l, "comm": config.c_h - sep}
        g["collision"] = sep - config.c_l
    if ctx.buffer.any():
        g = {**g, "range_high": g["range_high"] - ctx.buffer, "range_low": g["range_low"] - ctx.buffer}
    parts = [g[name] for name in config.constraints]
    return np.concatenate(parts, axis=-1), _scales(config, X.shape[-2])


@lru_cache(maxsize=64)
def _scales(config: PlannerConfig, M: int) -> np.ndarray:
    """Violation scale of each column of :func:`_active_margins`."""
    limit = {"range_high": config.R_h, "range_low": config.R_l, "comm": config.c_h / 1e3, "collision": config.c_l / 1e3}
    width = {"range_high": M, "range_low": M, "comm": M * (M - 1) // 2, "collision": M * (M - 1) // 2}
    out = np.concatenate([np.full(width[name], limit[name]) for name in config.constraints])
    out.flags.writeable = False
    return out


VIABILITY_CHUNK = 8


def _best_viable(cand: np.ndarray, X: np.ndarray, G: np.ndarray, ctx: _Context) -> int | None:
    """Index of the best candidate by ``G`` (+inf: inadmissible) that also passes the viability
    wall, or None. Candidates are ranked by G and the (costly) viability margin is evaluated
    on growing chunks of the ranking (8, 32, 128, ...) until one passes: the first viable
    candidate in the ranking is then the best viable one."""
    order = np.argsort(G, kind="stable")
    order = order[np.isfinite(G[order])]
    if len(order) == 0:
        return None
    if not (ctx.config.viability and ctx.config.constraints):
        return int(order[0])
    start, size = 0, VIABILITY_CHUNK
    while start < len(order):
        idx = order[start : start + size]
        v = _viability_chunked(cand[idx], X[idx], ctx, both=False)
        ok = np.real(v) > 0
        if ok.any():
            return int(idx[int(np.argmax(ok))])
        start, size = start + size, 4 * size
    return None


def _viability_chunked(cand, X, ctx: _Context, *, both: bool):
    """:func:`_viability` in chunks small enough for the 2^M assignments."""
    M = cand.shape[-1]
    cap = max(8, (1 << 20) // ((1 << M) * max(1, M * (M - 1) // 2)))
    if len(cand) <= cap:
        return _viability(cand, X, ctx, both=both)
    parts = [_viability(cand[i : i + cap], X[i : i + cap], ctx, both=both) for i in range(0, len(cand), cap)]
    if both:
        return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])
    return np.concatenate(parts)


def _total_violation(cand, e: _Evaluation, ctx: _Context) -> np.ndarray:
    """Margins' plus the viability walls' normalised violation of evaluated candidates."""
    if not (ctx.config.viability and ctx.config.constraints):
        return e.violation
    v, v_pair = _viability_chunked(cand, e.X, ctx, both=True)
    return e.violation + _viability_violation(v, v_pair, ctx.config)
