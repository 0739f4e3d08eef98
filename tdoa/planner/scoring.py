"""The planners' batch machinery: score candidate heading sets for one planning state (internal).

:func:`~tdoa.planner.objective.barrier_objective` is the public form of what is here. A
planning step builds one :class:`_Context` (the state's constants), then scores candidate
sets: :func:`_evaluate` for any candidates, :func:`_evaluate_index` for rows of indices into a
:class:`_Bank`, the table of (UAV, heading change) horizons that a grid or coordinate lines
share (a UAV's horizon depends on its own heading change only). The walls are checked
lazily: :func:`_best_viable` evaluates the viability margin on the best candidates only.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ..fim import fim_units, unit_arrays
from .config import PlannerConfig
from .horizon import _horizon_relative, horizon_waypoints
from .objective import (
    PlanningState,
    _corotation_rule,
    _log_f_from_fim,
    horizon_log_objective,
    log_objective,
    margins,
    next_positions,
    range_buffer,
)
from .viability import _pairs, _viability_z, viability_margin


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


def _corotation_mask(delta: np.ndarray, ctx: _Context) -> np.ndarray:
    if ctx.corotation is None:
        return np.ones(delta.shape[:-1], dtype=bool)
    _, base, need = ctx.corotation
    s = ctx.config.orbit_sign
    return np.all(np.sin(base + s * np.real(delta)) >= need, axis=-1)


@dataclass(frozen=True, eq=False)
class _Evaluation:
    """One batched evaluation without the walls (internal: the planners reuse its pieces)."""

    points: np.ndarray  # next waypoints: x + i y (..., M) for real heading changes, else (..., M, 2) (complex step)
    log_f: np.ndarray  # (...)
    G: np.ndarray  # (...) ln f + gamma B (meaningful where feasible)
    feasible: np.ndarray  # (...) bool: finite objective, every active margin > 0
    violation: np.ndarray  # (...) normalised violation of the margins


@dataclass(frozen=True, eq=False)
class _Bank:
    """Horizon data of a table of heading changes, UAV by UAV (internal; see :func:`_evaluate_index`).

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


def _evaluate(delta: np.ndarray, ctx: _Context, *, lazy: bool = False) -> _Evaluation:
    """Waypoints, objective, barrier, feasibility and margin violation of ``delta (n, M)`` or ``(M,)``.

    With ``lazy=True`` the objective is computed only where every margin is positive
    (elsewhere ``log_f = G = +inf``): the recovery search, where most candidates fail.
    Candidate sets that reuse a few values per UAV are scored faster through a
    :class:`_Bank` (:func:`_evaluate_index`)."""
    state, config = ctx.state, ctx.config
    delta = np.asarray(delta)
    shape = delta.shape[:-1]
    if not np.iscomplexobj(delta):  # real heading changes: each candidate its own horizon, complex arithmetic
        M = delta.shape[-1]
        e = _evaluate_direct(delta.reshape(-1, M), ctx, lazy=lazy and delta.ndim == 2)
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
    J11, J12, J22 = fim_units(*_horizon_units(Zh, ctx))
    return _log_f_from_fim(J11, J12, J22, ctx.state, ctx.config)


def _horizon_units(Zh: np.ndarray, ctx: _Context):
    """(u_x, u_y, w, c or None) of :func:`~tdoa.fim.unit_arrays` at horizon waypoints relative to the emitter."""
    dx = np.ascontiguousarray(Zh.real)
    dy = np.ascontiguousarray(Zh.imag)
    r = dx * dx
    r += dy * dy
    np.sqrt(r, out=r)
    return unit_arrays(dx, dy, r, ctx.state.noise, ctx.config.variance_term)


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
    J11, J12, J22 = fim_units(units[0], units[1], units[2], units[3] if len(units) == 4 else None)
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
