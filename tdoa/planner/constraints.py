r"""The planner's constraints, one implementation each: margins (eq 53-56), the log barrier (eq 58-59),
the robust range buffers, the co-rotation rule and the viability wall.

Points are complex ``z = x + i y`` [m] inside (fewer array operations than ``(..., 2)`` rows); the
public :func:`margins` and :func:`viability_margin` take rows. A margin ``>= 0`` is feasible.

* Margins, eq (53)-(56) with the index slips corrected: ``g1_i = R_h - |x_i' - x_hat|``,
  ``g2_i = |x_i' - x_hat| - R_l``, ``g3_ij = c_h - |x_i' - x_j'|``, ``g4_ij = |x_i' - x_j'| - c_l``
  for the next waypoints ``x'`` and pairs ``i < j``; the planner takes g1, g2 less the robust
  buffers of :func:`range_buffer`.
* Barrier, eq (58)-(59): ``gamma * (-sum ln g)`` over the active margins, added to ``ln f``.
* Walls, which exclude a plan but add no term: the viability margin (an escape turn at u_max
  exists that keeps every active margin forever) and the co-rotation rule near R_l.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from .config import PlannerConfig
from .policy import PlanningState

__all__ = [
    "pairs",
    "margins",
    "range_margins",
    "active_margins",
    "margin_scales",
    "margin_status",
    "barrier_term",
    "range_buffer",
    "largest_variance",
    "corotation_rule",
    "corotation_mask",
    "corotation_ok",
    "viability_margin",
    "viability_margin_z",
    "viability_violation",
]


@lru_cache(maxsize=16)
def pairs(M: int) -> tuple[np.ndarray, np.ndarray]:
    """Index arrays (i, j) of the M(M-1)/2 UAV pairs i < j, the pair order of every pair margin."""
    i, j = np.triu_indices(M, k=1)
    i.flags.writeable = False
    j.flags.writeable = False
    return i, j


def _as_z(X: np.ndarray) -> np.ndarray:
    X = np.asarray(X, dtype=float)
    return X[..., 0] + 1j * X[..., 1]


def margins(X: np.ndarray, estimate: np.ndarray, config: PlannerConfig) -> dict[str, np.ndarray]:
    """Margins [m] of eq (53)-(56) for waypoints ``X (..., M, 2)`` against the emitter ``estimate (..., 2)``.

    Returns ``{"range_high": g1 (..., M), "range_low": g2 (..., M), "comm": g3 (..., P),
    "collision": g4 (..., P)}``, ``P = M(M-1)/2`` pairs i < j (:func:`pairs`); >= 0 is feasible.
    """
    Z, ez = _as_z(X), _as_z(estimate)[..., None]
    dist = np.abs(Z - ez)
    i, j = pairs(Z.shape[-1])
    sep = np.abs(Z[..., i] - Z[..., j])
    return {
        "range_high": config.R_h - dist,
        "range_low": dist - config.R_l,
        "comm": config.c_h - sep,
        "collision": sep - config.c_l,
    }


def range_margins(Z: np.ndarray, ez: complex, buffer: np.ndarray | None, config: PlannerConfig) -> tuple:
    """The active range margins g1, g2 (in ``config.constraints`` order) of points ``Z (M, ...)``, less
    the per-UAV ``buffer (M,)`` when given (:func:`range_buffer`)."""
    active = config.constraints
    if "range_high" not in active and "range_low" not in active:
        return ()
    dist = np.abs(Z - ez)
    b = buffer.reshape((-1,) + (1,) * (Z.ndim - 1)) if buffer is not None else None
    out = []
    if "range_high" in active:
        out.append(config.R_h - dist if b is None else (config.R_h - dist) - b)
    if "range_low" in active:
        out.append(dist - config.R_l if b is None else (dist - config.R_l) - b)
    return tuple(out)


def active_margins(Z: np.ndarray, ez: complex, buffer: np.ndarray | None, config: PlannerConfig, ranges=None):
    """The active margins of next waypoints ``Z (N, M)`` side by side, ``(N, A)``, or None when none is active.

    ``ranges``: their range margins (each (N, M)) when already known."""
    if not config.constraints:
        return None
    M = Z.shape[-1]
    parts = [p.T for p in range_margins(Z.T, ez, buffer, config)] if ranges is None else list(ranges)
    if "comm" in config.constraints or "collision" in config.constraints:
        i, j = pairs(M)
        sep = np.abs(Z[..., i] - Z[..., j])
        if "comm" in config.constraints:
            parts.append(config.c_h - sep)
        if "collision" in config.constraints:
            parts.append(sep - config.c_l)
    return np.concatenate(parts, axis=-1)


@lru_cache(maxsize=64)
def margin_scales(config: PlannerConfig, M: int) -> np.ndarray:
    """Violation scale of each column of :func:`active_margins`: the limits R_h, R_l, c_h / 1000, c_l / 1000
    (the UAV-UAV terms weigh 1000x: they are physical and do not move with the estimate)."""
    limit = {"range_high": config.R_h, "range_low": config.R_l, "comm": config.c_h / 1e3, "collision": config.c_l / 1e3}
    width = {"range_high": M, "range_low": M, "comm": M * (M - 1) // 2, "collision": M * (M - 1) // 2}
    out = np.concatenate([np.full(width[name], limit[name]) for name in config.constraints])
    out.flags.writeable = False
    return out


def margin_status(m: np.ndarray | None, scale: np.ndarray | None, shape: tuple):
    """(every margin > 0 (...), each margin > 0 or None when all are, normalised violation (...)) of margins ``m``.

    The violation is ``sum max(0, -g) / scale``: what a planner minimises to recover an infeasible state."""
    if m is None:
        return np.ones(shape, dtype=bool), None, np.zeros(shape)
    positive = m > 0
    margin_ok = positive.all(axis=-1)
    if margin_ok.all():
        return margin_ok, None, np.zeros(shape)
    return margin_ok, positive, (np.maximum(0.0, -m) / scale).sum(axis=-1)


def barrier_term(m: np.ndarray, positive: np.ndarray | None, gamma: float) -> np.ndarray:
    """Eq (58)-(59): ``gamma * (-sum ln g)`` over the margins ``m (..., A)`` (meaningful where all are > 0)."""
    return -gamma * np.log(m if positive is None else np.where(positive, m, 1.0)).sum(axis=-1)


def range_buffer(state: PlanningState, config: PlannerConfig) -> tuple[np.ndarray, float]:
    """Robust buffers [m] on the range margins: per UAV (M,) along its line of sight, and the largest.

    ``b_i = min(range_sigma * sqrt(e_i^T P_pred e_i), range_margin_cap)`` with ``e_i`` the unit
    vector from the estimate to UAV i's current waypoint; the scalar is the same with P's largest
    eigenvalue (the viability wall's circles see every direction). Zero when ``range_sigma = 0``
    or P is unknown. Why: the swarm keeps out of R_l of the emitter positions the filter
    considers likely, not only of the estimate.
    """
    M = state.positions.shape[0]
    P = state.P_pred
    if config.range_sigma <= 0.0 or P is None:
        return np.zeros(M), 0.0
    (p00, p01), (p10, p11) = np.asarray(P, dtype=float).tolist()
    if not all(math.isfinite(v) for v in (p00, p01, p10, p11)):
        return np.zeros(M), 0.0
    ex, ey = state.estimate.tolist()  # M scalars: plain floats
    sigma, cap = config.range_sigma, config.range_margin_cap
    b = []
    for x, y in state.positions.tolist():
        dx, dy = x - ex, y - ey
        r = math.sqrt(dx * dx + dy * dy)
        r = r if r > 0 else 1.0
        e0, e1 = dx / r, dy / r
        var = p00 * (e0 * e0) + 2.0 * p01 * e0 * e1 + p11 * (e1 * e1)
        b.append(min(sigma * math.sqrt(max(var, 0.0)), cap))
    return np.array(b), float(min(sigma * math.sqrt(max(largest_variance(P), 0.0)), cap))


def largest_variance(P) -> float:
    """Largest eigenvalue [m^2] of a symmetric 2x2 covariance ``P`` (the variance along its worst direction);
    NaN if P is not finite."""
    (p00, p01), (_, p11) = np.asarray(P, dtype=float).tolist()
    return 0.5 * (p00 + p11) + float(np.hypot(0.5 * (p00 - p11), p01))


def corotation_rule(state: PlanningState, config: PlannerConfig) -> tuple[np.ndarray, np.ndarray] | None:
    """The co-rotation rule of a state: ``(s (u(k-1) - beta) (M,), threshold (M,))``, or None when it is off
    (``config.orbit``) or no UAV is within ``R_l + orbit_zone`` of the estimate.

    UAV i near the estimate must fly with ``t_i = s sin(u_i - beta_i) >= min(0, max_{|d| <= u_max}
    s sin(u_i(k-1) + d - beta_i))`` (``s = +1`` counter-clockwise, ``beta_i`` its bearing from the
    estimate): a non-negative component along the common sense of rotation, or, if it cannot comply
    in one step, a turn toward it at the full rate. Always satisfiable UAV by UAV; far UAVs: -inf.
    """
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
    return base, np.array(need)


def corotation_mask(delta: np.ndarray, rule: tuple | None, config: PlannerConfig) -> np.ndarray:
    """Bool (...): heading changes ``delta (..., M)`` that keep the co-rotation ``rule`` (:func:`corotation_rule`)."""
    if rule is None:
        return np.ones(np.shape(delta)[:-1], dtype=bool)
    base, need = rule
    return np.all(np.sin(base + config.orbit_sign * delta) >= need, axis=-1)


def corotation_ok(delta: np.ndarray, state: PlanningState, config: PlannerConfig) -> np.ndarray:
    """The co-rotation rule for heading changes ``delta (..., M)`` at ``state``: bool (...); all True when off."""
    return corotation_mask(np.asarray(delta, dtype=float), corotation_rule(state, config), config)


# --- the viability wall -----------------------------------------------------------------------------
# From the next waypoints, every UAV turning at u_max (each to a chosen side) keeps all later waypoints
# on circles of radius rho = v0 T / (2 sin(u_max / 2)); the margin is the best such joint escape's
# worst-case margin over every active constraint and the whole future, in closed form.

_SIDE = np.array([1.0, -1.0])


@lru_cache(maxsize=16)
def _assignment_index(M: int) -> tuple[np.ndarray, np.ndarray]:
    """Gather indices over the 2^M side assignments (0 left, 1 right): the range part ``(M, 2^M)`` into
    ``(M, 2 sides)`` flattened, the pair part ``(P, 2^M)`` into ``(P, 4)`` flattened, whose four columns
    are both turning left, both right, i left and j right, i right and j left."""
    A = np.array(np.meshgrid(*[[0, 1]] * M, indexing="ij")).reshape(M, -1).T
    i, j = pairs(M)
    rng_idx = (np.arange(M) * 2 + A).T
    si, sj = A[:, i], A[:, j]
    combo = np.where(si == sj, si, 2 + si)
    pair_idx = (np.arange(len(i)) * 4 + combo).T
    for a in (rng_idx, pair_idx):
        a.flags.writeable = False
    return rng_idx, pair_idx


@lru_cache(maxsize=16)
def _escape_coefficients(step_length: float, rho: float, u_max: float) -> tuple[np.ndarray, np.ndarray]:
    """(side * u_max, (L/2) + i side rho cos(u_max/2)): the escape circle of a UAV at ``p`` flown with
    heading ``psi`` has centre ``p + coef e(psi + side u_max)`` (side +1 left, -1 right)."""
    side_u = _SIDE * u_max
    coef = 0.5 * step_length + 1j * rho * np.cos(0.5 * u_max) * _SIDE
    for a in (side_u, coef):
        a.flags.writeable = False
    return side_u, coef


def viability_margin(
    X: np.ndarray,
    heading: np.ndarray,
    estimate: np.ndarray,
    config: PlannerConfig,
    *,
    families: tuple[str, ...] = ("range", "pair"),
    buffer: float = 0.0,
    per_family: bool = False,
    keep_out: np.ndarray | None = None,
) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Margin [m] of the best joint escape from waypoints ``X (..., M, 2)`` flown with ``heading (..., M)``.

    :func:`viability_margin_z` for points as rows; ``> 0`` means a safe continuation exists.
    """
    heading = np.asarray(heading, dtype=float)
    keep = None if keep_out is None else _as_z(np.asarray(keep_out, dtype=float).reshape(-1, 2))
    return viability_margin_z(_as_z(X), heading, estimate, config, families, buffer, per_family, keep)


def viability_margin_z(
    Z, heading, estimate, config, families=("range", "pair"), buffer=0.0, per_family=False, keep_out=None
):
    """Viability margin [m] of next waypoints ``Z = x + i y (..., M)`` flown with ``heading (..., M)``: shape (...).

    The escape: every UAV turns at u_max forever, each to the side of an assignment in
    {left, right}^M, so its waypoints lie on a circle of radius ``rho``, and the worst case of
    each active constraint over the whole future is closed-form: a circle with centre at
    distance ``dc`` from the estimate stays in ``[dc - rho, dc + rho]``; two UAVs turning the
    same way keep a separation in ``[|D - rho |e_i - e_j||, D + rho |e_i - e_j|]`` (``D``
    between centres, ``e`` the unit phase vectors); turning opposite ways, their offset moves on
    the segment ``D + s n``, ``|s| <= 2 rho``. The margin is the maximum over assignments of the
    minimum over the active constraints. ``families`` restricts it to the emitter-distance
    ("range") or the UAV-UAV ("pair") constraints; ``buffer`` [m] tightens the range limits to
    ``[R_l + buffer, R_h - buffer]``; ``per_family=True`` returns ``(joint, pair family alone)``.
    ``keep_out`` (complex (K,), None: none) are further emitter positions the escape keeps
    ``R_l + buffer`` of (the lower range limit only), jointly with the estimate's limits.
    A limit no escape circle can reach (every future waypoint lies within 2 rho of the current
    one) is skipped, as +inf: the margin's sign, and its value wherever it is <= 0, are those of
    the full closed form. Why a wall: a one-step plan can otherwise steer into a state from which
    no admissible heading keeps eq (54).
    """
    rho = config.turn_radius
    M = Z.shape[-1]
    batch = Z.shape[:-1]
    active = config.constraints
    reach = 2.0 * rho * (1.0 + 1e-9) + 1e-6
    ez = complex(estimate[0], estimate[1])
    Zt = Z.reshape(-1, M).T  # (M, N): the UAV (pair) axis first, the candidates last
    i, j = pairs(M)
    low = high = coll = comm = False
    keep = None
    if "range" in families and ("range_low" in active or "range_high" in active):
        d = np.abs(Zt - ez)
        low = "range_low" in active and float(d.min()) - reach <= config.R_l + buffer
        if "range_low" in active and keep_out is not None and len(keep_out):
            dk = np.abs(Zt[..., None] - keep_out).min(axis=-1)  # (M, N): to the nearest hypothesis
            keep = keep_out if float(dk.min()) - reach <= config.R_l + buffer else None
            low = low or keep is not None
        high = "range_high" in active and float(d.max()) + reach >= config.R_h - buffer
    if "pair" in families and ("comm" in active or "collision" in active) and M > 1:
        sep = np.abs(Zt[i] - Zt[j])
        coll = "collision" in active and float(sep.min()) - 2.0 * reach <= config.c_l
        comm = "comm" in active and float(sep.max()) + 2.0 * reach >= config.c_h
    if not (low or high or coll or comm):
        joint = np.full(batch, np.inf)
        return (joint, joint) if per_family else joint
    rng_idx, pair_idx = _assignment_index(M)
    side_u, coef = _escape_coefficients(config.step_length, rho, config.u_max)
    ht = (heading if heading.shape == Z.shape else np.broadcast_to(heading, Z.shape)).reshape(-1, M).T  # (M, N)
    e_h = np.exp(1j * (ht[:, None, :] + side_u[:, None]))  # (M, 2, N)
    C = Zt[:, None, :] + coef[:, None] * e_h  # escape circle centres
    parts = []
    if low or high:
        dc = np.abs(C - ez)  # (M, 2, N)
        m = None
        if low:
            m = dc - (rho + config.R_l + buffer)
            if keep is not None:
                m = np.minimum(m, np.abs(C[..., None] - keep).min(axis=-1) - (rho + config.R_l + buffer))
        if high:
            hi = (config.R_h - buffer - rho) - dc
            m = hi if m is None else np.minimum(m, hi)
        parts.append(m.reshape(2 * M, -1)[rng_idx].min(axis=0))  # (2^M, N)
    pair_part = None
    if coll or comm:
        E = (Zt[:, None, :] - C) / rho  # unit phase (M, 2, N)
        Ci, Cj, Ei, Ej = C[i], C[j], E[i], E[j]  # (P, 2, N)
        Cjo, Ejo = Cj[:, ::-1], Ej[:, ::-1]  # j on the other side
        D = Ci - Cj  # both turning the same way
        dlen = np.abs(D)
        dphase = np.abs(Ei - Ej)
        # opposite ways: the offset moves on D + s n, |s| <= 2 rho, n = i (e_i + e_j) / |e_i + e_j| (e_i if antipodal)
        Do = Ci - Cjo
        s_sum = Ei + Ejo
        s_len = np.abs(s_sum)
        if float(s_len.min()) < 1e-9:
            antipodal = s_len < 1e-9
            n = np.where(antipodal, Ei, 1j * s_sum / np.where(antipodal, 1.0, s_len))
        else:
            n = 1j * s_sum / s_len
        m_same = m_opp = None
        if coll:
            along = (Do * n.conj()).real
            np.negative(along, out=along)
            np.maximum(along, -2 * rho, out=along)
            np.minimum(along, 2 * rho, out=along)
            m_same = np.abs(dlen - rho * dphase) - config.c_l
            m_opp = np.abs(Do + along * n) - config.c_l
        if comm:
            hi_same = config.c_h - (dlen + rho * dphase)
            hi_opp = config.c_h - np.maximum(np.abs(Do + 2 * rho * n), np.abs(Do - 2 * rho * n))
            m_same = hi_same if m_same is None else np.minimum(m_same, hi_same)
            m_opp = hi_opp if m_opp is None else np.minimum(m_opp, hi_opp)
        m = np.concatenate([m_same, m_opp], axis=1)  # (P, 4, N)
        pair_part = m.reshape(4 * len(i), -1)[pair_idx].min(axis=0)  # (2^M, N)
        parts.append(pair_part)
    joint = (parts[0] if len(parts) == 1 else np.minimum(parts[0], parts[1])).max(axis=0).reshape(batch)
    if per_family:
        return joint, (pair_part.max(axis=0).reshape(batch) if pair_part is not None else np.full(batch, np.inf))
    return joint


def viability_violation(v: np.ndarray, v_pair: np.ndarray, config: PlannerConfig) -> np.ndarray:
    """Normalised violation of the viability wall from its joint margin ``v`` and its UAV-UAV part ``v_pair``
    (scales R_l and c_l / 1000, as :func:`margin_scales`)."""
    return np.maximum(0.0, -v) / config.R_l + np.maximum(0.0, -v_pair) / (config.c_l / 1e3)
