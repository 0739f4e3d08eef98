"""Search strategies over the next heading changes, as small interchangeable pieces (paper §4, Steps 1-5).

Each piece takes a :class:`~tdoa.planner.scoring.Scorer` (one planning state) and returns a point:

* :func:`grid_point` - the interior point: the best admissible point of a grid of ``grid_levels``
  heading changes per UAV (all ``grid_levels^M`` combinations, or a fixed Sobol subset of 4096);
  the co-rotation rule is dropped for the step if it leaves no admissible candidate.
* :func:`recover` - no admissible grid point: a coordinate search on the total normalised violation.
* :func:`refine` - coordinate refinement of an admissible point: every UAV's line through it (its
  heading change over the ``refine_levels`` lattice, the others held), then a finer local sweep.
  Needed with a horizon: holding the headings for H steps makes the objective sharper in the
  headings than the 3-level grid resolves, and its optimum often sits on a wall.
* :func:`polish` - L-BFGS-B on G without the walls, the result checked against them once.

:class:`~tdoa.planner.barrier.BarrierPlanner` chains them; another strategy may reuse any of them.
"""

from __future__ import annotations

import itertools
from functools import lru_cache

import numpy as np
from scipy.optimize import minimize
from scipy.stats import qmc

from .config import PlannerConfig
from .scoring import Bank, Evaluation, Scorer, barrier_objective

__all__ = ["MAX_CANDIDATES", "search_columns", "coordinate_lines", "grid_point", "recover", "refine", "polish"]

MAX_CANDIDATES = 4096
RECOVERY_LEVELS = 5  # lower bound on the per-UAV levels of the recovery search
PGTOL = 1e-6  # projected-gradient tolerance on G = ln f + gamma B [1/rad]
FD_STEP = 1e-6  # central-difference step [rad]; truncation ~1e-12, rounding ~1e-10 on ln f


@lru_cache(maxsize=64)
def _unit_grid(M: int, levels: int) -> tuple[np.ndarray, np.ndarray | None]:
    """Candidates in [-1, 1]^M: the full grid with its index table into ``linspace(-1, 1, levels)``, or a fixed
    scrambled Sobol subset (index None) when the grid has more than MAX_CANDIDATES points."""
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


@lru_cache(maxsize=64)
def search_columns(M: int, span: float, grid_levels: int, refine_levels: int):
    """The grid ``(n, M)``; the heading changes of the grid then of the refinement lattice, UAV by UAV,
    ``levels (M, K)`` (a :class:`~tdoa.planner.scoring.Bank`'s columns); the grid's rows of column indices
    ``(n, M)``; and the lattice ``(refine_levels,)``."""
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


def coordinate_lines(delta: np.ndarray, levels: np.ndarray, extra: np.ndarray | None = None) -> np.ndarray:
    """Candidates ``(M K [+ 1], M)``: for each UAV i in turn, ``delta`` with its entry set to each of
    ``levels[i]`` (``levels (M, K)``), the others held; then ``extra`` as the last row, if given.
    (Works alike on heading changes and on rows of column indices.)"""
    M, K = levels.shape
    lines = np.repeat(delta[None], M * K + (extra is not None), axis=0)
    for i in range(M):
        lines[i * K : (i + 1) * K, i] = levels[i]
    if extra is not None:
        lines[-1] = extra
    return lines


def grid_point(cand: np.ndarray, e: Evaluation, scorer: Scorer) -> tuple[int | None, bool]:
    """The best admissible candidate of a scored grid: ``(index or None, co-rotation rule kept)``."""
    G = np.where(e.feasible, e.G, np.inf)
    cor = scorer.corotation(cand)
    best = scorer.best_viable(cand, e.points, np.where(cor, G, np.inf))
    if best is not None:
        return best, True
    if not cor.all():  # the rule leaves nothing admissible: drop it (what it allowed was found not viable)
        return scorer.best_viable(cand, e.points, np.where(cor, np.inf, G)), False
    return None, False


def recover(cand: np.ndarray, e: Evaluation, scorer: Scorer, span: float) -> tuple[np.ndarray, bool, int]:
    """Coordinate search on the total violation from the grid's least-violating candidate.

    Each UAV's heading change over ``refine_levels`` values (at least RECOVERY_LEVELS), the others
    held, for up to ``refine_sweeps + 1`` sweeps, stopping at the first admissible candidate.
    Returns ``(delta, admissible, evaluations)``."""
    cfg = scorer.config
    M = cand.shape[1]
    total = scorer.total_violation(cand, e)
    k = int(np.argmin(total))
    delta, best = cand[k], float(total[k])
    levels = np.linspace(-min(span, cfg.u_max), min(span, cfg.u_max), max(cfg.refine_levels, RECOVERY_LEVELS))
    K = len(levels)
    n_new = 0
    for _ in range(cfg.refine_sweeps + 1):
        lines = coordinate_lines(delta, np.broadcast_to(levels, (M, K)))
        e_l = scorer.evaluate(lines, lazy=True)
        n_new += len(lines)
        t = scorer.total_violation(lines, e_l)
        admissible = (t == 0.0) & e_l.feasible
        if admissible.any():
            return lines[int(np.argmin(np.where(admissible, e_l.G, np.inf)))], True, n_new
        j = int(np.argmin(t))
        if not t[j] < best * (1.0 - 1e-12):
            break
        delta, best = lines[j], float(t[j])
    return delta, False, n_new


def refine(cur, bank: Bank, lattice_cols, g_best, log_f, scorer: Scorer, span: float, corotation: bool):
    """Coordinate refinement from the admissible point ``cur`` (its column indices into ``bank``, ``(M,)``).

    Per sweep, one batched call: every UAV's line through the current point over the lattice
    columns ``lattice_cols``, plus the combination of every UAV's best value of the previous sweep;
    the best improving candidate that passes the walls becomes the current point. ``refine_sweeps``
    lattice sweeps (a sweep that finds nothing better ends them), then one at +/- 1/4 and 1/2 of the
    lattice spacing. Returns ``(delta, G, ln f, evaluations)``."""
    cfg = scorer.config
    M = cur.size
    local = (2.0 * span / (cfg.refine_levels - 1)) * np.array([-0.5, -0.25, 0.25, 0.5])
    rows = np.arange(M)
    delta = bank.levels[rows, cur]
    lattice = np.tile(lattice_cols, (M, 1))
    n_new, comb, sweep = 0, None, 0
    while sweep <= cfg.refine_sweeps:
        if sweep < cfg.refine_sweeps:
            cols = lattice
        else:
            K0 = bank.levels.shape[1]
            bank = scorer.extend(bank, np.minimum(np.maximum(delta[:, None] + local, -span), span))
            cols = np.tile(np.arange(K0, K0 + local.size), (M, 1))
        K = cols.shape[1]
        index = coordinate_lines(cur, cols, extra=comb)
        lines, e = scorer.evaluate_index(index, bank)
        ok = e.feasible & scorer.corotation(lines) if corotation else e.feasible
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
        j = scorer.best_viable(lines[better], e.points[better], G[better]) if len(better) else None
        if j is None:  # the same lattice lines again would find nothing: go to the local sweep
            comb = None
            sweep = cfg.refine_sweeps + (sweep >= cfg.refine_sweeps)
            continue
        j = int(better[j])
        cur, delta, g_best, log_f = index[j], lines[j], float(G[j]), float(e.log_f[j])
        sweep += 1
    return delta, g_best, log_f, n_new


def value_and_grad(delta: np.ndarray, state, config: PlannerConfig) -> tuple[float, np.ndarray]:
    """G without the walls and its gradient by central differences (the 2M + 1 points in one batch);
    ``(1e300, 0)`` where G is not finite."""
    M = delta.size
    steps = FD_STEP * np.eye(M)
    G, _, _ = barrier_objective(
        np.vstack([delta, delta + steps, delta - steps]), state, config, check_viability=False, corotation=False
    )
    if not np.all(np.isfinite(G)):
        return 1e300, np.zeros(M)
    return float(G[0]), (G[1 : M + 1] - G[M + 1 :]) / (2.0 * FD_STEP)


def _is_kkt_point(delta: np.ndarray, state, config: PlannerConfig) -> bool:
    """True when the projected gradient of G vanishes in the box |delta| <= u_max (a vertex with an outward
    gradient is optimal: the turn-limited optimum often is one)."""
    if config.turn_handling != "bounds":
        return False
    _, grad = value_and_grad(delta, state, config)
    u = config.u_max
    at_upper = delta >= u * (1 - 1e-12)
    at_lower = delta <= -u * (1 - 1e-12)
    projected = np.where(at_upper, np.minimum(grad, 0.0), np.where(at_lower, np.maximum(grad, 0.0), grad))
    return bool(np.abs(projected).max() <= PGTOL)


def polish(delta: np.ndarray, g_best: float, state, config: PlannerConfig, corotation: bool):
    """L-BFGS-B on G from ``delta`` (bounds |delta| <= u_max with ``turn_handling="bounds"``), unless it is a
    KKT point; the result replaces ``delta`` if it passes the walls and lowers G. Returns
    ``(delta, ln f or None if unchanged, failed, evaluations)``."""
    if _is_kkt_point(delta, state, config):
        return delta, None, False, 0
    M = delta.size
    bounds = [(-config.u_max, config.u_max)] * M if config.turn_handling == "bounds" else None
    res = minimize(
        value_and_grad,
        delta,
        args=(state, config),
        jac=True,
        method="L-BFGS-B",
        bounds=bounds,
        options={"maxiter": config.max_iter, "ftol": 1e-10, "gtol": PGTOL},
    )
    x = np.asarray(res.x)
    G_x, log_f_x = np.inf, np.inf
    if np.isfinite(res.fun):  # with the walls
        G_x, log_f_x, _ = (float(a) for a in barrier_objective(x, state, config, corotation=corotation))
    if G_x < g_best:
        return x, log_f_x, False, M * res.nfev + 1
    return delta, None, not res.success, M * res.nfev + 1
