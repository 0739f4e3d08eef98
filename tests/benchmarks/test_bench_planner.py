"""Planner and closed-loop speed (run with `nox -s bench`; skipped in the normal test run).

M = 4, one core. The barrier planner (the paper's preset and the 20-step horizon planner, the trajectory
planner's recovery) is timed here, the default trajectory planner in test_bench_trajectory.py. Targets: one
closed-loop step of the default method (estimation + planning) <= 2 ms; a 50-run x 150-step x 2-policy Monte
Carlo of the Table 1 scenario <= 60 s wall on the 2-core machine.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from tdoa.planner import BarrierPlanner, PlannerConfig, StraightLinePolicy
from tdoa.scenario import paper_scenario
from tdoa.simulate import run_episode, run_monte_carlo


class _Recorder:
    """The default planner, keeping every state the closed loop hands it (the filter's estimate and P_pred)."""

    name = "planned"

    def __init__(self, config):
        self.planner, self.log = BarrierPlanner(config), []

    def plan(self, state):
        result = self.planner.plan(state)
        self.log.append((state, result.status.code))
        return result


def _states():
    """The planning states of planned episodes of the Table 1 scenario (this suite's default method), exactly as
    the closed loop passed them to the planner, split by the planner's status: seeds 0, 1, 2, and further seeds
    (up to 9) until at least 20 "recovering" states are found (recovery is rare once the first fixes are honest)."""
    sc = paper_scenario()
    out = {"ok": [], "recovering": []}
    for seed in range(10):
        if seed >= 3 and len(out["recovering"]) >= 20:
            break
        rec = _Recorder(sc.planner)
        run_episode(sc, rec, rng=np.random.default_rng(seed))
        for state, code in rec.log:
            if seed < 3 or code == "recovering":
                out.setdefault(code, []).append(state)
    return out


@pytest.fixture(scope="module")
def states():
    return _states()


@pytest.mark.parametrize("kind", ["ok", "recovering"])
def test_planner_step(benchmark, states, kind):
    """One BarrierPlanner.plan call, M = 4, the horizon barrier planner (horizon objective, refinement), cycling
    through the states of real episodes where the planner found admissible headings ("ok") or had to recover
    ("recovering": mostly early steps, while the far-field estimate sits among the UAVs)."""
    planner = BarrierPlanner(PlannerConfig())
    pool = states[kind]
    if not pool:
        pytest.skip(f"no {kind!r} planning state in 10 episodes")
    it = iter(range(10**9))
    result = benchmark(lambda: planner.plan(pool[next(it) % len(pool)]))
    benchmark.extra_info["n_states"] = len(pool)
    benchmark.extra_info["last_status"] = result.status.code
    benchmark.extra_info["n_evals_last"] = result.n_evals


def test_planner_step_paper(benchmark, states):
    """One BarrierPlanner.plan call with the paper's one-step planner (PlannerConfig.paper()), "ok" states."""
    planner = BarrierPlanner(PlannerConfig.paper())
    pool = states["ok"]
    it = iter(range(10**9))
    benchmark(lambda: planner.plan(pool[next(it) % len(pool)]))
    benchmark.extra_info["n_states"] = len(pool)


def test_straight_line_step(benchmark, states):
    """One StraightLinePolicy.plan call (baseline), M = 4."""
    policy = StraightLinePolicy(PlannerConfig())
    benchmark(policy.plan, states["ok"][5])


def test_formation_time(benchmark):
    """The formation-time bound of the Table 1 start (M = 4): 720 rotations per slot spacing, then refined."""
    from tdoa.paper import TABLE1_UAV_START
    from tdoa.planner import formation_time

    cfg = PlannerConfig()
    b = benchmark(formation_time, TABLE1_UAV_START, np.full(4, np.pi / 2), np.zeros(2), cfg)
    benchmark.extra_info["steps"] = b.steps


def test_closed_loop_step(benchmark):
    """One closed-loop step of the default method (TDOA draw, the fix: global ML while acquiring, else ML from
    the filter's prediction; EKF; the trajectory planner), as the per-step mean of a full 150-step episode. One
    warm-up episode first: it compiles (or loads) the planner's kernels and builds the solvers, once per process."""
    sc = paper_scenario()
    ep = benchmark.pedantic(
        run_episode, args=(sc, "planned"), kwargs={"rng": np.random.default_rng(1)}, rounds=5, warmup_rounds=1
    )
    per_step = benchmark.stats.stats.median / sc.n_steps
    benchmark.extra_info["per_step_s_median"] = per_step
    benchmark.extra_info["measured_s"] = per_step  # what the report compares with the target
    benchmark.extra_info["estimate_s_median"] = float(np.median(ep.t_estimate))
    benchmark.extra_info["estimate_s_mean"] = float(np.mean(ep.t_estimate))
    benchmark.extra_info["plan_s_median"] = float(np.median(ep.t_plan))
    benchmark.extra_info["plan_s_mean"] = float(np.mean(ep.t_plan))
    benchmark.extra_info["target_s"] = 2e-3
    benchmark.extra_info["meets_target"] = per_step <= 2e-3


def test_monte_carlo_50x150x2(benchmark):
    """The 50-run x 150-step x 2-policy Monte Carlo of the Table 1 scenario, local processes (one per core)."""
    sc = paper_scenario()

    def run():
        t0 = time.perf_counter()
        df = run_monte_carlo(sc, ("planned", "straight"), n_runs=50, seed=0, progress=False)
        return df, time.perf_counter() - t0

    df, wall = benchmark.pedantic(run, rounds=1, iterations=1)
    assert len(df) == 2 * 50 * 150
    benchmark.extra_info["wall_s"] = wall
    benchmark.extra_info["target_s"] = 60.0
    benchmark.extra_info["meets_target"] = wall <= 60.0
    for policy, g in df.groupby("policy"):  # correctness travels with the timing
        benchmark.extra_info[f"{policy}_median_err_steps_101_150_m"] = float(g[g.step > 100].err.median())
