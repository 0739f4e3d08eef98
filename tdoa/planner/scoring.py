"""Scoring candidate plans for one planning state: eq (51) with the constraints of eq (53)-(59) and the walls.

A :class:`Scorer` holds one state's constants (robust buffers, co-rotation rule) and scores batches
of candidate heading changes: :meth:`Scorer.evaluate` any candidates, :meth:`Scorer.evaluate_index`
rows of column indices into a :class:`Bank`, the table of (UAV, heading change) horizons a grid or
coordinate lines share (a UAV's horizon depends on its own heading change only: M K horizons
instead of N M). The walls are checked lazily, best candidate first (:meth:`Scorer.best_viable`).
:func:`barrier_objective` is the whole of it for one batch.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .config import PlannerConfig
from .constraints import (
    active_margins,
    barrier_term,
    corotation_mask,
    corotation_rule,
    margin_scales,
    margin_status,
    range_buffer,
    range_margins,
    viability_margin_z,
    viability_violation,
)
from .horizon import horizon_relative
from .objective import horizon_units, log_objective_from_units
from .policy import PlanningState

__all__ = ["Evaluation", "Bank", "Scorer", "barrier_objective"]

#: Candidates whose viability margin is computed at once when searching the best viable one (then 4x, 16x, ...).
VIABILITY_CHUNK = 8


@dataclass(frozen=True, eq=False)
class Evaluation:
    """A batch of candidates scored without the walls.

    points: next waypoints ``x + i y (N, M)``; log_f: ``ln f`` of eq (51) (N,); G: eq (58),
    ``ln f + gamma B`` (meaningful where feasible); feasible: finite objective and every active
    margin > 0; violation: normalised margin violation (0 where every margin holds)."""

    points: np.ndarray
    log_f: np.ndarray
    G: np.ndarray
    feasible: np.ndarray
    violation: np.ndarray


@dataclass(frozen=True, eq=False)
class Bank:
    """Horizons of a table of heading changes, UAV by UAV: candidates are rows of column indices into it.

    levels: heading changes (M, K) [rad]; points: next waypoints ``x + i y`` (M, K); units: the FIM's
    unit arrays at the sampled waypoints (3 or 4, M, K, n); ranges: the active range margins (each (M, K))."""

    levels: np.ndarray
    points: np.ndarray
    units: np.ndarray
    ranges: tuple


@lru_cache(maxsize=64)
def _column_offsets(M: int, K: int) -> np.ndarray:
    offsets = K * np.arange(M)[:, None]
    offsets.flags.writeable = False
    return offsets


class Scorer:
    """Scores candidate heading changes ``delta (N, M)`` at one planning state (real arithmetic)."""

    def __init__(self, state: PlanningState, config: PlannerConfig) -> None:
        self.state, self.config = state, config
        b, self.buffer_max = range_buffer(state, config)
        self.buffer = b if b.any() else None  # per-UAV robust buffers on the range margins
        self.rule = corotation_rule(state, config)
        est = state.estimate
        self.ez = complex(est[0], est[1])
        self.origin = self.ez  # the emitter at step 1 (the frame of the horizon waypoints)
        if state.velocity is not None:
            self.origin += config.T * complex(state.velocity[0], state.velocity[1])
        self.walls = bool(config.viability and config.constraints)

    def corotation(self, delta: np.ndarray) -> np.ndarray:
        """Bool (N,): candidates that keep the co-rotation rule."""
        return corotation_mask(delta, self.rule, self.config)

    def bank(self, levels: np.ndarray) -> Bank:
        """The :class:`Bank` of heading changes ``levels (M, K)``."""
        Zt = horizon_relative(levels, self.state, self.config)  # (M, K, n)
        ux, uy, w, c = horizon_units(Zt, self.state, self.config)
        units = np.stack([ux, uy, w] if c is None else [ux, uy, w, c])
        points = Zt[:, :, 0] + self.origin
        return Bank(levels, points, units, range_margins(points, self.ez, self.buffer, self.config))

    def extend(self, bank: Bank, levels: np.ndarray) -> Bank:
        """``bank`` with the heading changes ``levels (M, K')`` appended as columns K, K + 1, ..."""
        new = self.bank(levels)
        return Bank(
            levels=np.concatenate([bank.levels, new.levels], axis=1),
            points=np.concatenate([bank.points, new.points], axis=1),
            units=np.concatenate([bank.units, new.units], axis=2),
            ranges=tuple(np.concatenate([a, b], axis=1) for a, b in zip(bank.ranges, new.ranges, strict=True)),
        )

    def evaluate(self, delta: np.ndarray, *, lazy: bool = False) -> Evaluation:
        """Score ``delta (N, M)`` (or ``(M,)``), each candidate its own horizon. ``lazy``: the objective only
        where every margin holds (+inf elsewhere), for the recovery search where most candidates fail."""
        delta = np.asarray(delta, dtype=float)
        shape, M = delta.shape[:-1], delta.shape[-1]
        flat = delta.reshape(-1, M)
        Zh = horizon_relative(flat.T, self.state, self.config)  # (M, N, n)
        points = Zh[:, :, 0].T + self.origin
        m = active_margins(points, self.ez, self.buffer, self.config)
        log_f = lambda idx: log_objective_from_units(  # noqa: E731
            horizon_units(Zh if idx is None else Zh[:, idx], self.state, self.config), self.state, self.config
        )
        e = self._finish(points, m, log_f, lazy and delta.ndim == 2)
        if e.G.shape == shape:
            return e
        return Evaluation(
            e.points.reshape(shape + (M,)),
            e.log_f.reshape(shape),
            e.G.reshape(shape),
            e.feasible.reshape(shape),
            e.violation.reshape(shape),
        )

    def evaluate_index(self, index: np.ndarray, bank: Bank, *, lazy: bool = False) -> tuple[np.ndarray, Evaluation]:
        """Score the candidates ``index (N, M)`` into ``bank`` (candidate c takes column ``index[c, i]`` for
        UAV i); the same values as :meth:`evaluate` of their heading changes. Returns ``(delta (N, M), scores)``."""
        M, K = bank.levels.shape
        flat = index.T + _column_offsets(M, K)  # (M, N) into the flattened (M K) columns
        delta = np.take(bank.levels, flat).T
        points = np.take(bank.points, flat).T
        m = active_margins(points, self.ez, self.buffer, self.config, ranges=[np.take(g, flat).T for g in bank.ranges])
        units = bank.units.reshape(len(bank.units), M * K, -1)
        log_f = lambda idx: log_objective_from_units(  # noqa: E731
            np.take(units, flat if idx is None else flat[:, idx], axis=1), self.state, self.config
        )
        return delta, self._finish(points, m, log_f, lazy)

    def _finish(self, points, m, objective, lazy) -> Evaluation:
        shape = points.shape[:-1]
        scales = None if m is None else margin_scales(self.config, points.shape[-1])
        margin_ok, positive, violation = margin_status(m, scales, shape)
        if not lazy or margin_ok.all():
            log_f = objective(None)
        else:
            log_f = np.full(shape, np.inf)
            idx = np.flatnonzero(margin_ok)
            if len(idx):
                log_f[idx] = objective(idx)
        feasible = margin_ok & np.isfinite(log_f)
        G = log_f
        if m is not None and self.config.gamma != 0.0:
            G = log_f + barrier_term(m, positive, self.config.gamma)
        return Evaluation(points, log_f, G, feasible, violation)

    def viability(self, delta: np.ndarray, points: np.ndarray, *, both: bool = False):
        """Viability margin of candidates with next waypoints ``points (N, M)`` (and, with ``both``, of its
        UAV-UAV family alone), in chunks small enough for the 2^M side assignments."""
        M = delta.shape[-1]
        cap = max(8, (1 << 20) // ((1 << M) * max(1, M * (M - 1) // 2)))
        heading = self.state.headings + delta
        est, cfg, b = self.state.estimate, self.config, self.buffer_max
        parts = []
        for s in range(0, max(len(delta), 1), cap):
            chunk = slice(s, s + cap)
            parts.append(viability_margin_z(points[chunk], heading[chunk], est, cfg, buffer=b, per_family=both))
        if len(parts) == 1:
            return parts[0]
        if both:
            return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])
        return np.concatenate(parts)

    def best_viable(self, cand: np.ndarray, points: np.ndarray, G: np.ndarray) -> int | None:
        """Index of the best candidate by ``G`` (+inf: inadmissible) that passes the viability wall, or None.

        Candidates are ranked by G and the (costly) viability margin is evaluated on growing chunks
        of the ranking (8, 32, 128, ...) until one passes: that one is the best viable candidate."""
        order = np.argsort(G, kind="stable")
        order = order[np.isfinite(G[order])]
        if len(order) == 0:
            return None
        if not self.walls:
            return int(order[0])
        start, size = 0, VIABILITY_CHUNK
        while start < len(order):
            idx = order[start : start + size]
            ok = self.viability(cand[idx], points[idx]) > 0
            if ok.any():
                return int(idx[int(np.argmax(ok))])
            start, size = start + size, 4 * size
        return None

    def total_violation(self, cand: np.ndarray, e: Evaluation) -> np.ndarray:
        """The margins' plus the viability wall's normalised violation of scored candidates."""
        if not self.walls:
            return e.violation
        v, v_pair = self.viability(cand, e.points, both=True)
        return e.violation + viability_violation(v, v_pair, self.config)


def barrier_objective(
    delta: np.ndarray,
    state: PlanningState,
    config: PlannerConfig,
    *,
    check_viability: bool = True,
    corotation: bool = True,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eq (58): ``G = ln f + gamma B`` for heading changes ``delta (..., M)``, with the walls.

    ``ln f`` is eq (51) over the horizon, ``B`` eq (59) over the active margins of the next waypoints
    (with the robust buffers). The viability wall (``config.viability``; skipped with
    ``check_viability=False``) and the co-rotation rule (``corotation``) make ``G`` infinite where
    violated but add no term. Returns ``G`` (+inf outside the feasible set), ``ln f``, and the
    normalised violation of the margins and the viability wall (0 where feasible).
    """
    delta = np.asarray(delta, dtype=float)
    scorer = Scorer(state, config)
    e = scorer.evaluate(delta)
    feasible = e.feasible
    if corotation:
        feasible = feasible & scorer.corotation(delta)
    violation = e.violation
    if check_viability and scorer.walls:
        flat = delta.reshape(-1, delta.shape[-1])
        v, v_pair = scorer.viability(flat, e.points.reshape(flat.shape), both=True)
        v, v_pair = v.reshape(feasible.shape), v_pair.reshape(feasible.shape)
        feasible = feasible & (v > 0)
        if not feasible.all():  # violations only matter where some candidate is infeasible
            violation = violation + viability_violation(v, v_pair, config)
    return np.where(feasible, e.G, np.inf), e.log_f, violation
