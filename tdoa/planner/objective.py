r"""Planning objective (eq 51), constraints (eq 52-56) and log barrier (eq 58-59), batched.

Everything here takes candidate heading changes ``delta (..., M)`` for one
planning state and is vectorised over the leading axes, so a planner evaluates a
whole candidate set (or the M complex-step perturbations that give an exact
gradient) in one call. Complex inputs are propagated (the planners' own calls take
faster real-arithmetic paths, tested equal; the batch machinery the planners share is
:mod:`~tdoa.planner.scoring`).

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

import numpy as np

from ..dynamics import step_uavs
from ..fim import fim_batched
from ..noise import NoiseModel
from .config import PlannerConfig
from .horizon import horizon_emitter, horizon_schedule, horizon_waypoints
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
    from .scoring import _context, _corotation_mask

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
    J11, J12, J22 = fim_batched(W, emitter, state.noise, config.variance_term, strict=False)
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
    from .scoring import _context, _corotation_mask, _evaluate, _viability, _viability_violation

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
