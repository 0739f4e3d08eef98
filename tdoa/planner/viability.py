"""The viability wall: closed-form worst case of the joint escape manoeuvres (an addition to eq 53-56).

From the next waypoints every UAV turning at the maximum rate (each to a chosen side)
keeps all later waypoints on circles of radius ``rho = v0 T / (2 sin(u_max/2))``; the
viability margin is the best such joint escape's worst-case margin over every active
constraint and the whole future. See :class:`~tdoa.planner.config.PlannerConfig`.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from .config import PlannerConfig

__all__ = ["viability_margin"]


def _norm(d: np.ndarray) -> np.ndarray:
    return np.sqrt(d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1])


@lru_cache(maxsize=16)
def _pairs(M: int) -> tuple[np.ndarray, np.ndarray]:
    """Index arrays (i, j) of the M(M-1)/2 pairs i < j (cached: np.triu_indices is slow)."""
    i, j = np.triu_indices(M, k=1)
    i.flags.writeable = False
    j.flags.writeable = False
    return i, j


def _escape_circles(X: np.ndarray, heading: np.ndarray, config: PlannerConfig):
    """Centres (..., M, 2 sides, 2) and unit phase vectors (..., M, 2, 2) of the max-rate escape turns.

    Side 0 turns left (+u_max per step), side 1 right. From waypoint ``p`` flown with
    heading ``psi`` the next headings are ``psi +/- u_max, psi +/- 2 u_max, ...``; the
    waypoints are the vertices of a regular polygon inscribed in a circle of radius
    ``rho`` whose centre is ``p + (L/2) e(psi +/- u_max) +/- rho cos(u_max/2) n(psi +/- u_max)``.
    """
    rho = config.turn_radius
    half = 0.5 * config.step_length
    inset = rho * np.cos(0.5 * config.u_max)
    side = _SIDE
    h = heading[..., None] + side * config.u_max  # (..., M, 2)
    ch, sh = np.cos(h), np.sin(h)
    cx = X[..., 0, None] + half * ch - side * inset * sh
    cy = X[..., 1, None] + half * sh + side * inset * ch
    centre = np.stack([cx, cy], axis=-1)
    phase = (X[..., None, :] - centre) / rho
    return centre, phase


_SIDE = np.array([1.0, -1.0])
_SAME = np.eye(2, dtype=bool)


def _is_complex(*arrays: np.ndarray) -> bool:
    return any(np.iscomplexobj(a) for a in arrays)


def _rmin(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Elementwise minimum, chosen by real part (complex-step safe)."""
    if not _is_complex(a, b):
        return np.minimum(a, b)
    return np.where(np.real(a) < np.real(b), a, b)


@lru_cache(maxsize=16)
def _assignments(M: int) -> np.ndarray:
    """All 2^M side assignments, shape (2^M, M), entries 0 (left) or 1 (right)."""
    A = np.array(np.meshgrid(*[[0, 1]] * M, indexing="ij")).reshape(M, -1).T
    A.flags.writeable = False
    return A


@lru_cache(maxsize=16)
def _assignment_index(M: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Flat gather indices for the range part (2^M, M) and the pair part (2^M, P) of the viability margin."""
    A = _assignments(M)
    i, j = _pairs(M)
    rng_idx = np.arange(M) * 2 + A  # into a (..., M * 2) view
    pair_idx = np.arange(len(i)) * 4 + A[:, i] * 2 + A[:, j]  # into a (..., P * 2 * 2) view
    for a in (rng_idx, pair_idx):
        a.flags.writeable = False
    return rng_idx, pair_idx, i, j


def viability_margin(
    X: np.ndarray,
    heading: np.ndarray,
    estimate: np.ndarray,
    config: PlannerConfig,
    *,
    families: tuple[str, ...] = ("range", "pair"),
    buffer: float = 0.0,
    per_family: bool = False,
    exact: bool = True,
) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Margin [m] of the best joint escape manoeuvre from waypoints ``X (..., M, 2)`` flown with ``heading (..., M)``.

    The escape: every UAV turns at u_max forever, each to the side of an assignment
    in {left, right}^M. All waypoints then lie on known circles of radius ``rho``, so
    the worst case of every active constraint over the whole future is closed-form:
    a circle with centre at distance ``dc`` from the estimate stays in
    ``[dc - rho, dc + rho]``; two UAVs turning the same way keep a separation in
    ``[|D - rho |e_i - e_j||, D + rho |e_i - e_j|]`` (``D`` between centres, ``e`` the
    unit phase vectors); turning opposite ways, their offset moves on the segment
    ``D_vec + s n``, ``|s| <= 2 rho``. The margin is the maximum over assignments of the
    minimum over all active constraints; ``> 0`` means a safe continuation exists
    (while the estimate stays put). ``families`` restricts it to the emitter-distance
    constraints ("range") or the UAV-UAV ones ("pair"); ``buffer`` [m] tightens the range
    limits to ``[R_l + buffer, R_h - buffer]`` (robust margins). With ``per_family=True``
    (both families) it returns the pair ``(joint margin, best margin of the pair family
    alone)`` from one evaluation. With ``exact=False`` (the planner) a family whose circles
    are all certainly clear of its limits (every future waypoint lies within 2 rho of the
    current one) is skipped and reported as +inf: the margin's sign, and its value wherever
    it is <= 0, are unchanged.
    """
    if not exact and not _is_complex(X, heading, estimate):
        return _viability_fast(X, heading, estimate, config, families, buffer, per_family)
    rho = config.turn_radius
    M = X.shape[-2]
    centre, phase = _escape_circles(X, heading, config)
    active = set(config.constraints)
    rng_idx, pair_idx, i, j = _assignment_index(M)
    batch = centre.shape[:-3]
    range_part = pair_part = None
    if "range" in families and active & {"range_low", "range_high"}:
        dc = _norm(centre - estimate)  # (..., M, 2)
        m = None
        if "range_low" in active:
            m = dc - (rho + config.R_l + buffer)
        if "range_high" in active:
            hi = (config.R_h - buffer - rho) - dc
            m = hi if m is None else _rmin(m, hi)
        per = m.reshape(batch + (2 * M,))[..., rng_idx]  # (..., 2^M, M)
        range_part = _reduce_min(per)
    if "pair" in families and active & {"comm", "collision"} and M > 1:
        ci, cj = centre[..., i, :, None, :], centre[..., j, None, :, :]
        pi, pj = phase[..., i, :, None, :], phase[..., j, None, :, :]
        D = ci - cj  # (..., P, 2, 2, 2)
        dlen = _norm(D)
        dphase = _norm(pi - pj)
        same_lo = _rabs(dlen - rho * dphase)
        same_hi = dlen + rho * dphase
        s_sum = pi + pj
        # opposite turns: e_i(t) - e_j(t) = 2 sin(.) n with n fixed, perpendicular to e_i + e_j
        # (n = e_i when e_i and e_j are antipodal)
        n = np.stack([-s_sum[..., 1], s_sum[..., 0]], axis=-1)
        n_len = _norm(n)
        degenerate = np.real(n_len) < 1e-9
        if degenerate.any():
            e_i = np.broadcast_to(pi, n.shape)
            n = np.where(degenerate[..., None], e_i, n / np.where(degenerate, 1.0, n_len)[..., None])
        else:
            n = n / n_len[..., None]
        along = -(D[..., 0] * n[..., 0] + D[..., 1] * n[..., 1])
        if _is_complex(along):
            s_star = np.where(np.real(along) > 2 * rho, 2 * rho, np.where(np.real(along) < -2 * rho, -2 * rho, along))
        else:
            s_star = np.clip(along, -2 * rho, 2 * rho)
        opp_lo = _norm(D + s_star[..., None] * n)
        m = None
        if "collision" in active:
            m = np.where(_SAME, same_lo, opp_lo) - config.c_l
        if "comm" in active:
            plus, minus = _norm(D + 2 * rho * n), _norm(D - 2 * rho * n)
            hi = np.where(_SAME, same_hi, -_rmin(-plus, -minus))
            m = (config.c_h - hi) if m is None else _rmin(m, config.c_h - hi)
        per = m.reshape(batch + (4 * len(i),))[..., pair_idx]  # (..., 2^M, P)
        pair_part = _reduce_min(per)
    parts = [p for p in (range_part, pair_part) if p is not None]
    if not parts:
        best = np.full(batch, np.inf)
        return (best, best) if per_family else best
    joint = _reduce_max(parts[0] if len(parts) == 1 else _rmin(parts[0], parts[1]))
    if per_family:
        return joint, (_reduce_max(pair_part) if pair_part is not None else np.full(batch, np.inf))
    return joint


@lru_cache(maxsize=16)
def _escape_coefficients(step_length: float, rho: float, u_max: float) -> tuple[np.ndarray, np.ndarray]:
    """(side * u_max, (L/2) + i side rho cos(u_max/2)) for the two sides of :func:`_escape_circles`."""
    side_u = _SIDE * u_max
    coef = 0.5 * step_length + 1j * rho * np.cos(0.5 * u_max) * _SIDE
    for a in (side_u, coef):
        a.flags.writeable = False
    return side_u, coef


def _viability_fast(X, heading, estimate, config, families, buffer, per_family):
    """:func:`viability_margin` for real inputs (see :func:`_viability_z`)."""
    return _viability_z(X[..., 0] + 1j * X[..., 1], heading, estimate, config, families, buffer, per_family)


@lru_cache(maxsize=16)
def _assignment_index_first(M: int) -> tuple[np.ndarray, np.ndarray]:
    """Gather indices of :func:`_viability_z` (constraint axis first): the range part ``(M, 2^M)`` into
    ``(M, 2 sides)`` flattened, and the pair part ``(P, 2^M)`` into ``(P, 4)`` flattened, whose four
    columns are both turning left, both right, i left and j right, i right and j left."""
    A = _assignments(M)
    i, j = _pairs(M)
    rng_idx = (np.arange(M) * 2 + A).T
    si, sj = A[:, i], A[:, j]
    combo = np.where(si == sj, si, 2 + si)
    pair_idx = (np.arange(len(i)) * 4 + combo).T
    for a in (rng_idx, pair_idx):
        a.flags.writeable = False
    return rng_idx, pair_idx


def _viability_z(Z, heading, estimate, config, families=("range", "pair"), buffer=0.0, per_family=False):
    """:func:`viability_margin` for real inputs, waypoints given as complex ``Z = x + i y (..., M)``.

    A limit that no escape circle can reach is skipped (every future waypoint lies within
    2 rho of the current one): its term is +inf, which leaves the margin's sign, and its
    value wherever it is <= 0, unchanged. Same results as the general form otherwise. The
    arithmetic runs with the UAV (pair) axis first and the candidates last, so that the
    minima over UAVs and pairs reduce the first axis, and each side combination of a pair is
    computed with its own formula only (both sides alike, or opposite)."""
    rho = config.turn_radius
    M = Z.shape[-1]
    batch = Z.shape[:-1]
    active = config.constraints
    reach = 2.0 * rho * (1.0 + 1e-9) + 1e-6
    ez = complex(estimate[0], estimate[1])
    Zt = Z.reshape(-1, M).T  # (M, N)
    i, j = _pairs(M)
    low = high = coll = comm = False
    if "range" in families and ("range_low" in active or "range_high" in active):
        d = np.abs(Zt - ez)
        low = "range_low" in active and float(d.min()) - reach <= config.R_l + buffer
        high = "range_high" in active and float(d.max()) + reach >= config.R_h - buffer
    if "pair" in families and ("comm" in active or "collision" in active) and M > 1:
        sep = np.abs(Zt[i] - Zt[j])
        coll = "collision" in active and float(sep.min()) - 2.0 * reach <= config.c_l
        comm = "comm" in active and float(sep.max()) + 2.0 * reach >= config.c_h
    if not (low or high or coll or comm):
        joint = np.full(batch, np.inf)
        return (joint, joint) if per_family else joint
    rng_idx, pair_idx = _assignment_index_first(M)
    side_u, coef = _escape_coefficients(config.step_length, rho, config.u_max)
    ht = np.broadcast_to(heading, Z.shape).reshape(-1, M).T  # (M, N)
    e_h = np.exp(1j * (ht[:, None, :] + side_u[:, None]))  # (M, 2, N)
    C = Zt[:, None, :] + coef[:, None] * e_h  # centre = p + (L/2) e(h) + side * rho cos(u/2) * i e(h)
    parts = []
    if low or high:
        dc = np.abs(C - ez)  # (M, 2, N)
        m = None
        if low:
            m = dc - (rho + config.R_l + buffer)
        if high:
            hi = (config.R_h - buffer - rho) - dc
            m = hi if m is None else np.minimum(m, hi)
        parts.append(np.take(m.reshape(2 * M, -1), rng_idx, axis=0).min(axis=0))  # (2^M, N)
    pair_part = None
    if coll or comm:
        E = (Zt[:, None, :] - C) / rho  # unit phase (M, 2, N)
        Ci, Cj, Ei, Ej = C[i], C[j], E[i], E[j]  # (P, 2, N)
        Cjo, Ejo = Cj[:, ::-1], Ej[:, ::-1]  # j on the other side
        # both turning the same way: separations within [|D - rho |e_i - e_j||, D + rho |e_i - e_j|]
        D = Ci - Cj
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
        pair_part = np.take(m.reshape(4 * len(i), -1), pair_idx, axis=0).min(axis=0)  # (2^M, N)
        parts.append(pair_part)
    joint = (parts[0] if len(parts) == 1 else np.minimum(parts[0], parts[1])).max(axis=0).reshape(batch)
    if per_family:
        return joint, (pair_part.max(axis=0).reshape(batch) if pair_part is not None else np.full(batch, np.inf))
    return joint


def _rabs(a: np.ndarray) -> np.ndarray:
    if not _is_complex(a):
        return np.abs(a)
    return np.where(np.real(a) < 0, -a, a)


def _reduce_min(a: np.ndarray) -> np.ndarray:
    """Minimum over the last axis, chosen by real part (complex-step safe)."""
    if not _is_complex(a):
        return a.min(axis=-1)
    k = np.argmin(np.real(a), axis=-1)
    return np.take_along_axis(a, k[..., None], axis=-1)[..., 0]


def _reduce_max(a: np.ndarray) -> np.ndarray:
    """Maximum over the last axis, chosen by real part (complex-step safe)."""
    if not _is_complex(a):
        return a.max(axis=-1)
    k = np.argmax(np.real(a), axis=-1)
    return np.take_along_axis(a, k[..., None], axis=-1)[..., 0]
