"""The paper's planner: log-barrier minimisation of the CRLB objective over the next headings (§4, eq 51-59).

Each step chains the pieces of :mod:`~tdoa.planner.search`: the interior point of a grid
(:func:`~tdoa.planner.search.grid_point`, or :func:`~tdoa.planner.search.recover` when the grid has
no admissible point: status RECOVERING if that finds none either), the coordinate refinement
(``refine_levels > 0``), the L-BFGS-B polish (``max_iter > 0``), and, with ``turn_handling="clip"``,
the paper's Step 4 (clip each heading change to +/- u_max). The grid and the refinement lines are
scored from one :class:`~tdoa.planner.scoring.Bank` of the grid's and the lattice's values.
"""

from __future__ import annotations

import time

import numpy as np

from .config import PlannerConfig
from .policy import PlanningState, PlanResult, PlanStatus
from .scoring import Scorer, barrier_objective
from .search import grid_point, polish, recover, refine, search_columns

__all__ = ["BarrierPlanner"]


class BarrierPlanner:
    """Eq (51)-(59): minimise ``ln f + gamma B`` over the M heading changes of the next step."""

    name = "planned"

    def __init__(self, config: PlannerConfig | None = None) -> None:
        self.config = PlannerConfig() if config is None else config

    def plan(self, state: PlanningState) -> PlanResult:
        """Headings u(k) for the step k -> k+1 (see the module docstring)."""
        t0 = time.perf_counter()
        cfg = self.config
        M = state.positions.shape[0]
        span = float(cfg.u_max if cfg.turn_handling == "bounds" else np.pi)
        cand, levels, grid_index, lattice = search_columns(M, span, cfg.grid_levels, cfg.refine_levels)
        scorer = Scorer(state, cfg)
        bank = scorer.bank(levels)
        e = scorer.evaluate_index(grid_index, bank)[1]
        best, corotation = grid_point(cand, e, scorer)
        n_evals = len(cand)
        recovered = best is None
        if recovered:
            delta, admissible, n = recover(cand, e, scorer, span)
            n_evals += n
            e = scorer.evaluate(delta[None])
            if not admissible:
                return _result(delta, state, PlanStatus.RECOVERING, n_evals, t0, float(e.log_f[0]))
            cand, best = delta[None], 0
        delta, g_best, log_f = cand[best], float(e.G[best]), float(e.log_f[best])
        if cfg.refine_levels > 0:
            lat_cols = np.arange(levels.shape[1] - lattice.size, levels.shape[1])
            if recovered:  # the recovery's point: a bank of its own
                bank = scorer.bank(np.concatenate([delta[:, None], levels[:, lat_cols]], axis=1))
                cur, lat_cols = np.zeros(M, dtype=int), lat_cols - lat_cols[0] + 1
            else:
                cur = grid_index[best]
            delta, g_best, log_f, n = refine(cur, bank, lat_cols, g_best, log_f, scorer, span, corotation)
            n_evals += n
        status = PlanStatus.OK
        if cfg.max_iter > 0:
            delta, log_f_p, failed, n = polish(delta, g_best, state, cfg, corotation)
            n_evals += n
            log_f = log_f if log_f_p is None else log_f_p
            status = PlanStatus.REFINEMENT_FAILED if failed else status
        if cfg.turn_handling == "clip":
            delta = np.clip(delta, -cfg.u_max, cfg.u_max)
            G_clip, log_f_clip, _ = barrier_objective(delta, state, cfg, corotation=False)
            log_f = float(log_f_clip)
            if not np.isfinite(G_clip):
                status = PlanStatus.CLIPPED_INFEASIBLE
        return _result(delta, state, status, n_evals, t0, log_f)


def _result(delta, state, status, n_evals, t0, log_f) -> PlanResult:
    return PlanResult(
        headings=state.headings + delta,
        status=status,
        log_objective=log_f,
        n_evals=n_evals,
        solve_time_s=time.perf_counter() - t0,
    )
