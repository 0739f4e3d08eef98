r"""The paper's planner: log-barrier minimisation of the CRLB objective over the next headings.

Each step (paper §4, Steps 1-5):

1. Interior point. Evaluate the barrier objective ``G`` (eq 58; over the planning
   horizon, see :func:`~tdoa.planner.objective.horizon_waypoints`) on a grid of
   ``grid_levels`` heading changes per UAV (all ``grid_levels^M`` combinations in
   one batched call; a fixed quasi-random subset of 4096 when that is more) and take
   the best admissible one. The walls are checked lazily, best candidate first: the
   viability margin (the costly part) only until the first viable candidate. The
   co-rotation rule is dropped for the step if it leaves no admissible candidate.
   If still none, a coordinate search on the total normalised violation (margins and
   viability walls) starts from the grid's least-violating candidate; if it finds no
   admissible candidate either, the state cannot be kept feasible in one step: return
   its least-violating heading set (status RECOVERING).
2. Coordinate refinement (``refine_levels > 0``, the default): per sweep, one batched
   call evaluates every UAV's line through the current point (its heading change over
   ``refine_levels`` values across the turn limit, the others held) and the combination
   of every UAV's best value of the previous sweep; the best improving candidate that
   passes the walls (viability checked lazily) becomes the current point.
   ``refine_sweeps`` sweeps, then one at +/- 1/4 and 1/2 of the lattice spacing. Needed
   with a horizon: holding the headings for H steps makes the objective sharper in the
   headings than the 3-level grid resolves, and its optimum often sits on a wall.
3. Continuous refinement (when ``max_iter > 0``; off by default, see
   :class:`~tdoa.planner.config.PlannerConfig`): L-BFGS-B (scipy) on ``G`` without the
   walls from that point, gradient by central differences (the 2M + 1 perturbed
   geometries in one batched call), the result checked against the walls once.
   With ``turn_handling="bounds"`` the turn limit eq (52) is a box constraint of the
   optimiser; with ``"clip"`` the headings are optimised freely (the grid then spans
   +/- 180 deg) and clipped afterwards, the paper's Step 4. Skipped when the point
   already satisfies the first-order (KKT) conditions of the box.
4. The better of the searched point and the refined point is returned.

Speed: a UAV's horizon depends on its own heading change only, so the grid and the coordinate
lines, which reuse a few values per UAV, are scored from one table of (UAV, heading change)
horizons (:class:`~tdoa.planner.scoring._Bank`: the grid's and the lattice's values at the
start, the local sweep's appended), candidates being rows of column indices into it; same
values as scoring every candidate on its own (tested).
"""

from __future__ import annotations

import itertools
import time
from functools import lru_cache

import numpy as np
from scipy.optimize import minimize
from scipy.stats import qmc

from .config import PlannerConfig
from .objective import PlanningState, barrier_objective
from .policy import PlanResult, PlanStatus
from .scoring import (
    _bank,
    _bank_extend,
    _best_viable,
    _context,
    _corotation_mask,
    _evaluate,
    _evaluate_index,
    _total_violation,
)

__all__ = ["BarrierPlanner"]

MAX_CANDIDATES = 4096
RECOVERY_LEVELS = 5  # lower bound on the per-UAV levels of the recovery search
PGTOL = 1e-6  # projected-gradient tolerance on G = ln f + gamma B [1/rad]
_FD = 1e-6  # central-difference step [rad]; truncation ~1e-12, rounding ~1e-10 on ln f


@lru_cache(maxsize=64)
def _unit_grid(M: int, levels: int) -> tuple[np.ndarray, np.ndarray | None]:
    """Candidate points in [-1, 1]^M: the full grid, or a fixed scrambled Sobol subset; and for the
    full grid its index table ``(levels^M, M)`` into the axis ``linspace(-1, 1, levels)`` (None for
    the subset)."""
    if levels**M <= MAX_CANDIDATES:
        axis = np.linspace(-1.0, 1.0, levels)
        index = np.array(list(itertools.product(range(levels), repeat=M)))
        grid = axis[index]
    else:
        grid = 2.0 * qmc.Sobol(d=M, scramble=True, seed=12345).random_base2(int(np.log2(MAX_CANDIDATES))) - 1.0
        grid[0] = 0.0  # always include "hold every heading"
        index = None
    for a in (grid, index):
        if a is not None:
            a.flags.writeable = False
    return grid, index


def _coordinate_lines(delta: np.ndarray, levels: np.ndarray, extra: np.ndarray | None = None) -> np.ndarray:
    """Candidates ``(M K [+ 1], M)``: for each UAV i in turn, ``delta`` with its heading change set to each
    of ``levels[i]`` (``levels (M, K)``) and the others held; then ``extra`` as the last row, if given.
    (With column indices for ``delta``, ``levels`` and ``extra``: the same candidates as rows of indices.)"""
    M, K = levels.shape
    lines = np.repeat(delta[None], M * K + (extra is not None), axis=0)
    for i in range(M):
        lines[i * K : (i + 1) * K, i] = levels[i]
    if extra is not None:
        lines[-1] = extra
    return lines


@lru_cache(maxsize=64)
def _search_columns(M: int, span: float, grid_levels: int, refine_levels: int):
    """The grid ``(n, M)`` and the heading changes of the grid and the refinement lattice UAV by UAV:
    ``levels (M, K)`` (the grid's values, or with a Sobol subset every candidate's, then the lattice's),
    the grid's rows of column indices into it ``(n, M)``, and the lattice's values ``(refine_levels,)``."""
    unit, index = _unit_grid(M, grid_levels)
    grid = span * unit
    columns = span * np.linspace(-1.0, 1.0, grid_levels) if index is not None else grid.T
    lattice = np.linspace(-span, span, refine_levels) if refine_levels > 0 else np.zeros(0)
    levels = np.concatenate([np.broadcast_to(columns, (M, columns.shape[-1])), np.tile(lattice, (M, 1))], axis=1)
    if index is None:
        index = np.broadcast_to(np.arange(len(grid))[:, None], grid.shape)
    for a in (grid, levels, lattice):
        a.flags.writeable = False
    return grid, levels, index, lattice


class BarrierPlanner:
    """Eq (51)-(59): minimise ``ln f + gamma B`` over the M headings of the next step."""

    name = "planned"

    def __init__(self, config: PlannerConfig | None = None) -> None:
        self.config = PlannerConfig() if config is None else config

    def _value_and_grad(self, delta: np.ndarray, state: PlanningState) -> tuple[float, np.ndarray]:
        """G without the walls and its gradient by central differences, all 2M + 1 points in
        one batched call. The walls add no term to G; the refined point is checked against
        them once, at the end. (Complex step gives the same gradient to ~1e-9 but costs
        ~4x more here: numpy's per-call overhead dominates these tiny arrays.)"""
        M = delta.size
        steps = _FD * np.eye(M)
        G, _, _ = barrier_objective(
            np.vstack([delta, delta + steps, delta - steps]),
            state,
            self.config,
            check_viability=False,
            corotation=False,
        )
        if not np.all(np.isfinite(G)):
            return 1e300, np.zeros(M)
        return float(G[0]), (G[1 : M + 1] - G[M + 1 :]) / (2.0 * _FD)

    def _is_kkt_point(self, delta: np.ndarray, state: PlanningState) -> bool:
        """True when the projected gradient of G at ``delta`` vanishes (first-order optimal in the box).

        In "bounds" mode a heading change at +/- u_max whose gradient pushes outward is
        optimal along that coordinate; interior coordinates need a zero gradient. The
        turn-limited optimum is often a vertex (every UAV turning as hard as it may), where
        this check spares the quasi-Newton refinement.
        """
        if self.config.turn_handling != "bounds":
            return False
        _, grad = self._value_and_grad(delta, state)
        u = self.config.u_max
        at_upper = delta >= u * (1 - 1e-12)
        at_lower = delta <= -u * (1 - 1e-12)
        projected = np.where(at_upper, np.minimum(grad, 0.0), np.where(at_lower, np.maximum(grad, 0.0), grad))
        return bool(np.abs(projected).max() <= PGTOL)

    def _recover(self, cand, e, ctx, span):
        """No admissible candidate on the grid: a coordinate search on the total violation.

        From the grid's least-violating candidate, each UAV's heading change is searched over
        ``refine_levels`` values (at least ``RECOVERY_LEVELS``) with the others held, for up
        to ``refine_sweeps + 1`` sweeps; the search stops at the first admissible candidate.
        Returns (delta, admissible, n_evals)."""
        cfg = self.config
        M = cand.shape[1]
        total = _total_violation(cand, e, ctx)
        k = int(np.argmin(total))
        delta, best = cand[k], float(total[k])
        levels = np.linspace(-min(span, cfg.u_max), min(span, cfg.u_max), max(cfg.refine_levels, RECOVERY_LEVELS))
        K = len(levels)
        n_new = 0
        for _ in range(cfg.refine_sweeps + 1):
            lines = _coordinate_lines(delta, np.broadcast_to(levels, (M, K)))
            e_l = _evaluate(lines, ctx, lazy=True)
            n_new += len(lines)
            t = _total_violation(lines, e_l, ctx)
            admissible = (t == 0.0) & e_l.feasible
            if admissible.any():
                G = np.where(admissible, e_l.G, np.inf)
                return lines[int(np.argmin(G))], True, n_new
            j = int(np.argmin(t))
            if not t[j] < best * (1.0 - 1e-12):
                break
            delta, best = lines[j], float(t[j])
        return delta, False, n_new

    def _refine(self, cur, bank, lattice, g_best, log_f, ctx, span, corotation):
        """Coordinate refinement from the admissible grid point ``cur`` (module docstring, step 2).

        Per sweep, one batched call: every UAV's line through the current point (its heading
        change over the ``refine_levels`` lattice across the turn limit, the others held),
        plus the combination of every UAV's best value of the previous sweep; the improving
        candidates are checked against the walls (viability lazily) and the best admissible
        one becomes the current point. ``refine_sweeps`` sweeps on the lattice, then one at
        +/- 1/4 and 1/2 of its spacing around the current point. Candidates are rows of
        column indices into ``bank`` (the current point ``cur (M,)``; ``lattice``: the
        lattice's columns). Returns the point, its G and ln f, and the number of evaluations."""
        cfg = self.config
        M = cur.size
        local = (2.0 * span / (cfg.refine_levels - 1)) * np.array([-0.5, -0.25, 0.25, 0.5])
        rows = np.arange(M)
        delta = bank.levels[rows, cur]
        lattice_cols = np.tile(lattice, (M, 1))
        n_new = 0
        comb = None
        skip_to_local = False
        for sweep in range(cfg.refine_sweeps + 1):
            if skip_to_local and sweep < cfg.refine_sweeps:
                continue
            if sweep < cfg.refine_sweeps:
                cols = lattice_cols
            else:
                K0 = bank.levels.shape[1]
                bank = _bank_extend(bank, np.minimum(np.maximum(delta[:, None] + local, -span), span), ctx)
                cols = np.tile(np.arange(K0, K0 + local.size), (M, 1))
            K = cols.shape[1]
            index = _coordinate_lines(cur, cols, extra=comb)
            lines, e = _evaluate_index(index, bank, ctx)
            ok = e.feasible & _corotation_mask(lines, ctx) if corotation else e.feasible
            G = np.where(ok, e.G, np.inf)
            n_new += len(lines)
            per_uav = G[: M * K].reshape(M, K)
            k = np.argmin(per_uav, axis=1)
            gains = per_uav[rows, k] < g_best - 1e-12
            comb = None
            if gains.sum() > 1:  # every UAV's best value at once: a candidate of the next sweep
                comb = cur.copy()
                comb[gains] = cols[rows, k][gains]
            better = np.flatnonzero(G < g_best - 1e-12)
            j = _best_viable(lines[better], e.points[better], G[better], ctx) if len(better) else None
            if j is None:
                if sweep >= cfg.refine_sweeps:
                    break
                # Nothing better on this lattice sweep: a further lattice sweep from the same point
                # would evaluate the same lines again, so go straight to the local sweep.
                comb = None
                if sweep < cfg.refine_sweeps - 1:
                    skip_to_local = True
                continue
            j = int(better[j])
            cur, delta, g_best, log_f = index[j], lines[j], float(G[j]), float(np.real(e.log_f[j]))
        return delta, g_best, log_f, n_new

    def plan(self, state: PlanningState) -> PlanResult:
        """Headings u(k) for the step k -> k+1 (see the module docstring)."""
        t0 = time.perf_counter()
        cfg = self.config
        M = state.positions.shape[0]
        span = cfg.u_max if cfg.turn_handling == "bounds" else np.pi
        cand, levels, grid_index, lattice = _search_columns(M, float(span), cfg.grid_levels, cfg.refine_levels)
        ctx = _context(state, cfg)
        bank = _bank(levels, ctx)
        e = _evaluate_index(grid_index, bank, ctx)[1]
        recovered = False
        G = np.where(e.feasible, e.G, np.inf)
        cor = _corotation_mask(cand, ctx)
        corotation = True
        best = _best_viable(cand, e.points, np.where(cor, G, np.inf), ctx)
        if best is None and not cor.all():  # the co-rotation rule leaves nothing admissible: drop it
            corotation = False  # (the candidates it allowed were all found not viable)
            best = _best_viable(cand, e.points, np.where(cor, np.inf, G), ctx)
        n_evals = len(cand)
        if best is None:
            corotation = False
            delta, admissible, n = self._recover(cand, e, ctx, span)
            n_evals += n
            cand, e, recovered = delta[None], _evaluate(delta[None], ctx), True
            if not admissible:
                return self._result(delta, state, PlanStatus.RECOVERING, n_evals, t0, float(np.real(e.log_f[0])))
            G, best = e.G, 0
        delta, g_best, log_f = cand[best], float(G[best]), float(np.real(e.log_f[best]))
        if cfg.refine_levels > 0:
            lat_cols = np.arange(levels.shape[1] - lattice.size, levels.shape[1])
            if recovered:  # the recovery's point: a bank of its own
                bank = _bank(np.concatenate([delta[:, None], levels[:, lat_cols]], axis=1), ctx)
                cur, lat_cols = np.zeros(M, dtype=int), lat_cols - lat_cols[0] + 1
            else:
                cur = grid_index[best]
            delta, g_best, log_f, n = self._refine(cur, bank, lat_cols, g_best, log_f, ctx, span, corotation)
            n_evals += n
        status = PlanStatus.OK
        if cfg.max_iter > 0 and not self._is_kkt_point(delta, state):
            bounds = [(-cfg.u_max, cfg.u_max)] * M if cfg.turn_handling == "bounds" else None
            res = minimize(
                self._value_and_grad,
                delta,
                args=(state,),
                jac=True,
                method="L-BFGS-B",
                bounds=bounds,
                options={"maxiter": cfg.max_iter, "ftol": 1e-10, "gtol": PGTOL},
            )
            n_evals += M * res.nfev + 1
            x = np.asarray(res.x)
            G_x, log_f_x = np.inf, np.inf
            if np.isfinite(res.fun):  # with the walls
                G_x, log_f_x, _ = (float(np.real(a)) for a in barrier_objective(x, state, cfg, corotation=corotation))
            if G_x < g_best:
                delta, log_f = x, log_f_x
            elif not res.success:
                status = PlanStatus.REFINEMENT_FAILED
        if cfg.turn_handling == "clip":
            delta = np.clip(delta, -cfg.u_max, cfg.u_max)
            G_clip, log_f_clip, _ = barrier_objective(delta, state, cfg, corotation=False)
            log_f = float(np.real(log_f_clip))
            if not np.isfinite(G_clip):
                status = PlanStatus.CLIPPED_INFEASIBLE
        return self._result(delta, state, status, n_evals, t0, log_f)

    def _result(self, delta, state, status, n_evals, t0, log_f) -> PlanResult:
        return PlanResult(
            headings=state.headings + delta,
            status=status,
            log_objective=log_f,
            n_evals=n_evals,
            solve_time_s=time.perf_counter() - t0,
        )
