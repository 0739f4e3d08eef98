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

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ..dynamics import step_uavs
from ..fim import _fim_batched, _fim_units, _unit_arrays
from ..noise import NoiseModel
from .config import PlannerConfig
from .horizon import _horizon_relative, horizon_emitter, horizon_schedule, horizon_waypoints
from .viability import _norm, _pairs, _viability_z, viability_margin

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
    if config.range_sigma <= 0.0 or P is None:
        return np.zeros(M), 0.0
    (p00, p01), (p10, p11) = np.asarray(P, dtype=float).tolist()
    if not all(math.isfinite(v) for v in (p00, p01, p10, p11)):
        return np.zeros(M), 0.0
    # M scalars: plain floats (the same operations as the array form, several times faster)
    ex, ey = state.estimate.tolist()
    sigma, cap = config.range_sigma, config.range_margin_cap
    b = []
    for x, y in state.positions.tolist():
        dx, dy = x - ex, y - ey
        r = math.sqrt(dx * dx + dy * dy)
        r = r if r > 0 else 1.0
        e0, e1 = dx / r, dy / r
        var = p00 * (e0 * e0) + 2.0 * p01 * e0 * e1 + p11 * (e1 * e1)
        b.append(min(sigma * math.sqrt(max(var, 0.0)), cap))
    lam = 0.5 * (p00 + p11) + float(np.hypot(0.5 * (p00 - p11), p01))
    return np.array(b), float(min(sigma * math.sqrt(max(lam, 0.0)), cap))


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
    zone = config.R_l + config.orbit_zone
    near = [math.sqrt(dx * dx + dy * dy) < zone for dx, dy in d.tolist()]
    if not any(near):
        return None
    base = s * (state.headings - np.arctan2(d[:, 1], d[:, 0]))  # s (u - beta)
    u = config.u_max
    need = []
    for near_i, b in zip(near, base.tolist(), strict=True):  # M scalars: plain floats
        if not near_i:
            need.append(-math.inf)
            continue
        y = (b + math.pi) % (2.0 * math.pi) - math.pi  # s (u - beta) in [-pi, pi)
        reach_top = abs((y - 0.5 * math.pi + math.pi) % (2.0 * math.pi) - math.pi) <= u  # pi/2 within [y - u, y + u]
        best = 1.0 if reach_top else max(math.sin(y - u), math.sin(y + u))
        need.append(min(0.0, best) - 1e-9)
    return np.array(near), base, np.array(need)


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
    return _log_f_from_fim(J11, J12, J22, state, config)


def _log_f_from_fim(J11, J12, J22, state: PlanningState, config: PlannerConfig) -> np.ndarray:
    """``ln f`` of eq (51) from the FIM components ``(..., n)`` at the n sampled horizon steps."""
    n = J11.shape[-1]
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
    if not np.iscomplexobj(det):  # the same in fewer operations: log(tr/det) where J is regular, else +inf
        regular = det > 1e-13 * (tr * tr)  # (tr/det is then positive)
        out = np.divide(tr, det, out=np.full(det.shape, np.inf), where=regular)
        return np.log(out, out=out)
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
        v, v_pair = _viability(delta, e.points, ctx, both=True)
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

    points: np.ndarray  # next waypoints: x + i y (..., M) for real heading changes, else (..., M, 2) (complex step)
    log_f: np.ndarray  # (...)
    G: np.ndarray  # (...) ln f + gamma B (meaningful where feasible)
    feasible: np.ndarray  # (...) bool: finite objective, every active margin > 0
    violation: np.ndarray  # (...) normalised violation of the margins

    @property
    def X(self) -> np.ndarray:
        """Next waypoints (..., M, 2) [m]."""
        P = self.points
        return np.stack([P.real, P.imag], axis=-1) if P.ndim == np.ndim(self.log_f) + 1 else P


@dataclass(frozen=True, eq=False)
class _Bank:
    """Horizon data of a table of heading changes, UAV by UAV (internal; see :func:`_evaluate`).

    A UAV's horizon depends on its own heading change only, so a candidate set that reuses a
    few values per UAV (a grid, coordinate lines) is scored from this table: candidates are
    rows of indices into it, one per UAV."""

    levels: np.ndarray  # (M, K) heading changes [rad]
    points: np.ndarray  # (M, K) next waypoint x + i y [m]
    units: np.ndarray  # (3 or 4, M, K, n): u_x, u_y, w = 1/sigma^2 [, d ln sigma^2/dr] at the sampled waypoints
    ranges: tuple  # the active range margins g1, g2 (robust) of the next waypoint, each (M, K) [m]


def _bank(levels: np.ndarray, ctx: _Context) -> _Bank:
    """The :class:`_Bank` of real heading changes ``levels (M, K)``."""
    state, config = ctx.state, ctx.config
    Zt = _horizon_relative(levels, state, config)  # (M, K, n) relative to the emitter at each sampled step
    ux, uy, w, c = _horizon_units(Zt, ctx)
    units = np.stack([ux, uy, w] if c is None else [ux, uy, w, c])
    origin = complex(state.estimate[0], state.estimate[1])
    if state.velocity is not None:
        origin += config.T * complex(state.velocity[0], state.velocity[1])
    points = Zt[:, :, 0] + origin
    return _Bank(levels=levels, points=points, units=units, ranges=_range_margins(points, ctx))


def _range_margins(P: np.ndarray, ctx: _Context) -> tuple:
    """The active range margins (robust: less the buffers of :func:`range_buffer`) of next waypoints
    ``P (M, ...)`` (x + i y) [m], in the order of ``config.constraints``."""
    config = ctx.config
    active = config.constraints
    if "range_high" not in active and "range_low" not in active:
        return ()
    est = ctx.state.estimate
    dist = np.abs(P - complex(est[0], est[1]))
    b = ctx.buffer.reshape((-1,) + (1,) * (P.ndim - 1)) if ctx.buffer.any() else None
    out = []
    if "range_high" in active:
        out.append(config.R_h - dist if b is None else (config.R_h - dist) - b)
    if "range_low" in active:
        out.append(dist - config.R_l if b is None else (dist - config.R_l) - b)
    return tuple(out)


def _bank_extend(bank: _Bank, levels: np.ndarray, ctx: _Context) -> _Bank:
    """``bank`` with the heading changes ``levels (M, K')`` appended (columns K, K + 1, ...)."""
    new = _bank(levels, ctx)
    return _Bank(
        levels=np.concatenate([bank.levels, new.levels], axis=1),
        points=np.concatenate([bank.points, new.points], axis=1),
        units=np.concatenate([bank.units, new.units], axis=2),
        ranges=tuple(np.concatenate([a, b], axis=1) for a, b in zip(bank.ranges, new.ranges, strict=True)),
    )


def _evaluate(delta: np.ndarray, ctx: _Context, *, lazy: bool = False, table=None) -> _Evaluation:
    """Waypoints, objective, barrier, feasibility and margin violation of ``delta (n, M)`` or ``(M,)``.

    With ``lazy=True`` the objective is computed only where every margin is positive
    (elsewhere ``log_f = G = +inf``): the recovery search, where most candidates fail.
    ``table = (levels (M, K), index (n, M))`` with ``delta[c, i] == levels[i, index[c, i]]``
    tells the per-UAV values a candidate set reuses (a grid, coordinate lines): the
    horizon is then computed once per UAV and value (:class:`_Bank`)."""
    state, config = ctx.state, ctx.config
    delta = np.asarray(delta)
    shape = delta.shape[:-1]
    if not np.iscomplexobj(delta):  # real heading changes: the per-UAV table, complex arithmetic
        M = delta.shape[-1]
        flat = delta.reshape(-1, M)
        if table is None:  # every candidate its own column: no table to gather from
            e = _evaluate_direct(flat, ctx, lazy=lazy and delta.ndim == 2)
        else:
            e = _evaluate_index(table[1], _bank(table[0], ctx), ctx, lazy=lazy and delta.ndim == 2)[1]
        if shape == e.G.shape:
            return e
        return _Evaluation(
            points=e.points.reshape(shape + (M,)),
            log_f=e.log_f.reshape(shape),
            G=e.G.reshape(shape),
            feasible=e.feasible.reshape(shape),
            violation=e.violation.reshape(shape),
        )
    # the general (complex-step safe) forms
    W = horizon_waypoints(delta, state, config) if config.horizon > 1 else None
    X = next_positions(delta, state, config) if W is None else W[..., 0, :, :]
    points = X if np.iscomplexobj(X) else X[..., 0] + 1j * X[..., 1]
    m, scale = _active_margins(points, ctx, general=points is X)
    margin_ok, positive, violation = _margin_status(m, scale, shape)

    def objective(idx):
        if idx is None:
            return _log_f(X, W, state, config)
        return _log_f(X[idx], None if W is None else W[idx], state, config)

    log_f = _lazy(objective, margin_ok, shape, lazy and delta.ndim == 2)
    return _finish(points, log_f, m, positive, margin_ok, violation, config)


def _evaluate_index(index: np.ndarray, bank: _Bank, ctx: _Context, *, lazy: bool = False):
    """:func:`_evaluate` of the candidates ``index (N, M)`` into ``bank`` (candidate c takes column
    ``index[c, i]`` for UAV i). Returns ``(delta (N, M), _Evaluation)``."""
    M, K = bank.levels.shape
    flat = index.T + _column_offsets(M, K)  # (M, N) into the flattened (M K) columns
    delta = np.take(bank.levels, flat).T
    points = np.take(bank.points, flat).T
    shape = delta.shape[:-1]
    m, scale = _active_margins(points, ctx, ranges=[np.take(g, flat).T for g in bank.ranges])
    margin_ok, positive, violation = _margin_status(m, scale, shape)
    units = bank.units.reshape(len(bank.units), M * K, -1)
    log_f = _lazy(lambda idx: _log_f_units(np.take(units, flat if idx is None else flat[:, idx], axis=1), ctx),
                  margin_ok, shape, lazy)  # fmt: skip
    return delta, _finish(points, log_f, m, positive, margin_ok, violation, ctx.config)


def _evaluate_direct(delta: np.ndarray, ctx: _Context, *, lazy: bool = False) -> _Evaluation:
    """:func:`_evaluate` of real heading changes ``delta (N, M)``, each candidate its own horizon."""
    state, config = ctx.state, ctx.config
    Zh = _horizon_relative(delta.T, state, config)  # (M, N, n) relative to the emitter at each sampled step
    origin = complex(state.estimate[0], state.estimate[1])
    if state.velocity is not None:
        origin += config.T * complex(state.velocity[0], state.velocity[1])
    points = Zh[:, :, 0].T + origin
    shape = delta.shape[:-1]
    m, scale = _active_margins(points, ctx)
    margin_ok, positive, violation = _margin_status(m, scale, shape)
    log_f = _lazy(lambda idx: _log_f_horizon(Zh if idx is None else Zh[:, idx], ctx), margin_ok, shape, lazy)
    return _finish(points, log_f, m, positive, margin_ok, violation, config)


def _lazy(objective, margin_ok: np.ndarray, shape: tuple, lazy: bool) -> np.ndarray:
    """``ln f`` of every candidate, ``objective(None)``; with ``lazy`` (and some margin violated) only
    where every margin is positive, ``objective(idx)``, and +inf elsewhere."""
    if not lazy or margin_ok.all():
        return objective(None)
    log_f = np.full(shape, np.inf)
    idx = np.flatnonzero(margin_ok)
    if len(idx):
        log_f[idx] = np.real(objective(idx))
    return log_f


def _log_f_horizon(Zh: np.ndarray, ctx: _Context) -> np.ndarray:
    """``ln f`` (N,) from horizon waypoints ``(M, N, n)`` relative to the emitter (x + i y)."""
    J11, J12, J22 = _fim_units(*_horizon_units(Zh, ctx))
    return _log_f_from_fim(J11, J12, J22, ctx.state, ctx.config)


def _horizon_units(Zh: np.ndarray, ctx: _Context):
    """(u_x, u_y, w, c or None) of :func:`~tdoa.fim._unit_arrays` at horizon waypoints relative to the emitter."""
    dx = np.ascontiguousarray(Zh.real)
    dy = np.ascontiguousarray(Zh.imag)
    r = dx * dx
    r += dy * dy
    np.sqrt(r, out=r)
    return _unit_arrays(dx, dy, r, ctx.state.noise, ctx.config.variance_term)


@lru_cache(maxsize=64)
def _column_offsets(M: int, K: int) -> np.ndarray:
    offsets = K * np.arange(M)[:, None]
    offsets.flags.writeable = False
    return offsets


def _margin_status(m, scale, shape):
    """(every margin > 0, each margin > 0 or None when all are, normalised violation) of the active margins ``m``."""
    if m is None:
        return np.ones(shape, dtype=bool), None, np.zeros(shape)
    mr = np.real(m) if np.iscomplexobj(m) else m
    positive = mr > 0
    margin_ok = positive.all(axis=-1)
    if margin_ok.all():
        return margin_ok, None, np.zeros(shape)
    return margin_ok, positive, (np.maximum(0.0, -mr) / scale).sum(axis=-1)


def _finish(points, log_f, m, positive, margin_ok, violation, config) -> _Evaluation:
    feasible = margin_ok & np.isfinite(np.real(log_f) if np.iscomplexobj(log_f) else log_f)
    G = log_f
    if m is not None and config.gamma != 0.0:
        G = log_f - config.gamma * np.log(m if positive is None else np.where(positive, m, 1.0)).sum(axis=-1)
    return _Evaluation(points=points, log_f=log_f, G=G, feasible=feasible, violation=violation)


def _log_f_units(units: np.ndarray, ctx: _Context) -> np.ndarray:
    """``ln f`` (N,) from gathered :attr:`_Bank.units` ``(3 or 4, M, N, n)``."""
    J11, J12, J22 = _fim_units(units[0], units[1], units[2], units[3] if len(units) == 4 else None)
    return _log_f_from_fim(J11, J12, J22, ctx.state, ctx.config)


def _log_f(X, W, state, config):
    if W is None:
        return log_objective(X, state, config)
    return horizon_log_objective(W, state, config)


def _viability(delta, P, ctx: _Context, *, both: bool):
    """Viability margin of the next waypoints ``P`` (:attr:`_Evaluation.points`; and, with ``both``, of its
    UAV-UAV family alone)."""
    heading = ctx.state.headings + delta
    est, cfg = ctx.state.estimate, ctx.config
    if P.ndim == np.ndim(delta):  # x + i y: real heading changes
        return _viability_z(P, heading, est, cfg, buffer=ctx.buffer_max, per_family=both)
    return viability_margin(P, heading, est, cfg, buffer=ctx.buffer_max, per_family=both, exact=False)


def _viability_violation(v: np.ndarray, v_pair: np.ndarray, config: PlannerConfig) -> np.ndarray:
    v, v_pair = np.real(v), np.real(v_pair)
    return np.maximum(0.0, -v) / config.R_l + np.maximum(0.0, -v_pair) / (config.c_l / 1e3)


def _active_margins(P: np.ndarray, ctx: _Context, *, general: bool = False, ranges=None):
    """The active margins g1..g4 (robust range margins) side by side on the last axis, and each column's scale.

    ``P``: next waypoints as complex ``x + i y (..., M)``, or with ``general=True`` as ``(..., M, 2)``
    (complex-step inputs). ``ranges``: the range margins of ``P`` when already known (:class:`_Bank`)."""
    config = ctx.config
    if not config.constraints:
        return None, None
    M = P.shape[-2] if general else P.shape[-1]
    if general:
        g = margins(P, ctx.state.estimate, config)
        if ctx.buffer.any():
            g = {**g, "range_high": g["range_high"] - ctx.buffer, "range_low": g["range_low"] - ctx.buffer}
        parts = [g[name] for name in config.constraints]
    else:  # the same margins in complex arithmetic (fewer array operations)
        parts = list(_range_margins(P.T, ctx)) if ranges is None else list(ranges)
        if ranges is None:
            parts = [p.T for p in parts]
        if "comm" in config.constraints or "collision" in config.constraints:
            i, j = _pairs(M)
            sep = np.abs(P[..., i] - P[..., j])
            if "comm" in config.constraints:
                parts.append(config.c_h - sep)
            if "collision" in config.constraints:
                parts.append(sep - config.c_l)
    return np.concatenate(parts, axis=-1), _scales(config, M)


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
    v, v_pair = _viability_chunked(cand, e.points, ctx, both=True)
    return e.violation + _viability_violation(v, v_pair, ctx.config)
