"""Baseline policies: straight-line pursuit with loiter, and the exhaustive grid planner."""

from __future__ import annotations

import itertools
import time

import numpy as np

from .._validate import as_integer
from ..dynamics import wrap_angle
from .config import PlannerConfig
from .policy import PlanningState, PlanResult, PlanStatus
from .scoring import Scorer, barrier_objective

__all__ = ["StraightLinePolicy", "GridPlanner"]


class StraightLinePolicy:
    """Fly at the emitter estimate, then loiter around it on the circle of radius R_l.

    Exactly: let ``phi_i`` be the bearing from UAV i to the estimate and ``d_i`` its
    distance. While ``d_i > R_l + 2 rho`` (``rho`` the turn radius at u_max, 575 m at
    Table 1 values) the desired heading is ``phi_i`` (pursuit). Closer in, the desired
    heading is the vector-field loiter law ``phi_i - (pi/2 - atan((d_i - R_l)/rho))``:
    tangent to the circle (counter-clockwise, emitter on the left) at ``d_i = R_l``,
    turning inward outside it and outward inside it. Every UAV then turns toward its
    desired heading by at most u_max per step. The policy ignores the other UAVs and
    the objective: it is the "fixed deployment" of the paper's Figures 4c, 5c and 7b.
    """

    name = "straight"

    def __init__(self, config: PlannerConfig | None = None) -> None:
        self.config = PlannerConfig() if config is None else config

    def plan(self, state: PlanningState) -> PlanResult:
        """Pursuit / loiter headings, turn-limited."""
        t0 = time.perf_counter()
        cfg = self.config
        d = state.estimate - state.positions
        dist = np.hypot(d[:, 0], d[:, 1])
        phi = np.arctan2(d[:, 1], d[:, 0])
        rho = cfg.turn_radius
        loiter = phi - (0.5 * np.pi - np.arctan((dist - cfg.R_l) / rho))
        desired = np.where(dist > cfg.R_l + 2.0 * rho, phi, loiter)
        delta = np.clip(wrap_angle(desired - state.headings), -cfg.u_max, cfg.u_max)
        _, log_f, _ = barrier_objective(delta, state, cfg, check_viability=False, corotation=False)
        return PlanResult(
            headings=state.headings + delta,
            status=PlanStatus.OK,
            log_objective=float(log_f),
            n_evals=1,
            solve_time_s=time.perf_counter() - t0,
        )


class GridPlanner:
    """Exhaustive search over ``levels`` heading changes per UAV in [-u_max, u_max].

    Evaluates the barrier objective on all ``levels^M`` combinations (in chunks of
    ``chunk`` candidates) and returns the best admissible one, with the same rules as
    :class:`~tdoa.planner.barrier.BarrierPlanner`: the co-rotation rule is dropped when it
    leaves no admissible candidate, and the least-violating one is returned when none is
    admissible (status RECOVERING). In the spirit of Stone Soup's brute-force sensor
    manager; the reference that certifies the barrier planner's step optimality in the tests.
    """

    name = "grid"

    def __init__(self, config: PlannerConfig | None = None, *, levels: int = 11, chunk: int = 65536) -> None:
        levels = as_integer(levels, "levels", 2)
        self.config = PlannerConfig() if config is None else config
        self.levels = levels
        self.chunk = chunk

    def plan(self, state: PlanningState) -> PlanResult:
        """The grid optimum of the barrier objective."""
        t0 = time.perf_counter()
        cfg = self.config
        M = state.positions.shape[0]
        axis = np.linspace(-cfg.u_max, cfg.u_max, self.levels)
        scorer = Scorer(state, cfg)
        # best (G, delta, ln f) with the co-rotation rule and without it (walls checked lazily)
        with_rule = (np.inf, None, np.inf)
        without = (np.inf, None, np.inf)
        n = 0
        for block in self._blocks(axis, M):
            n += len(block)
            e = scorer.evaluate(block)
            G = np.where(e.feasible, e.G, np.inf)
            G_rule = np.where(scorer.corotation(block), G, np.inf)
            for key, values in ((0, G_rule), (1, G)):
                best = with_rule if key == 0 else without
                k = scorer.best_viable(block, e.points, np.where(values < best[0], values, np.inf))
                if k is not None:
                    cand = (float(values[k]), block[k], float(e.log_f[k]))
                    with_rule, without = (cand, without) if key == 0 else (with_rule, cand)
        status = PlanStatus.OK
        if np.isfinite(with_rule[0]):
            _, delta, log_f = with_rule
        elif np.isfinite(without[0]):
            _, delta, log_f = without
        else:  # nothing admissible: the least total violation
            least = (np.inf, None)
            for block in self._blocks(axis, M):
                e = scorer.evaluate(block, lazy=True)
                total = scorer.total_violation(block, e)
                k = int(np.argmin(total))
                if total[k] < least[0]:
                    least = (float(total[k]), block[k])
            delta = least[1]
            log_f = float(scorer.evaluate(delta).log_f)
            status = PlanStatus.RECOVERING
        return PlanResult(
            headings=state.headings + delta,
            status=status,
            log_objective=log_f,
            n_evals=n,
            solve_time_s=time.perf_counter() - t0,
        )

    def _blocks(self, axis, M):
        combos = itertools.product(axis, repeat=M)
        while True:
            block = np.array(list(itertools.islice(combos, self.chunk)))
            if block.size == 0:
                return
            yield block
