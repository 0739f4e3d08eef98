"""Trajectory planner speed (skipped in the normal run; ``pytest tests/benchmarks -o addopts= --benchmark-only``).

Target (issue 14), M = 4, the Table 1 scenario: a planner step <= 1 ms median, on the states the closed
loop hands the planner. The states are replayed in episode order, so the warm start (the previous plan,
which the replaying planner itself chose) is the one of the closed loop.
"""

from __future__ import annotations

import numpy as np
import pytest

from tdoa.planner import TrajectoryPlanner
from tdoa.scenario import paper_scenario
from tdoa.simulate import run_episode


class _Recorder:
    """A trajectory planner keeping every state the closed loop hands it and whether it fell back."""

    name = "trajectory"

    def __init__(self, config):
        self.planner, self.log = TrajectoryPlanner(config), []

    def plan(self, state):
        result = self.planner.plan(state)
        self.log.append((state, self.planner.last_plan is None))
        return result


@pytest.fixture(scope="module")
def episodes():
    """The planning states of three closed-loop episodes of the Table 1 scenario (M = 4), in order."""
    sc = paper_scenario()
    out = []
    for seed in range(3):
        rec = _Recorder(sc.planner)
        run_episode(sc, rec, rng=np.random.default_rng(seed))
        out.append(rec.log)
    return out


def test_trajectory_planner_step(benchmark, episodes):
    """One TrajectoryPlanner.plan call, cycling through three episodes' states in order (warm start as in the
    closed loop), M = 4. extra_info: the share of steps that fell back to the barrier planner, and the median
    solve time of the planner's own steps and of the fallback steps (from one pass before the rounds)."""
    states = [s for log in episodes for s, _ in log]
    planner = TrajectoryPlanner(paper_scenario().planner)
    own, fallback = [], []
    for s in states:  # one pass: the kernels compiled (cached on disk), the warm start filled
        t = planner.plan(s).solve_time_s
        (own if planner.last_plan is not None else fallback).append(t)
    it = iter(range(10**9))
    benchmark.pedantic(lambda: planner.plan(states[next(it) % len(states)]), rounds=3 * len(states), iterations=1)
    benchmark.extra_info["n_states"] = len(states)
    benchmark.extra_info["fallback_share"] = len(fallback) / len(states)
    benchmark.extra_info["own_step_median_s"] = float(np.median(own))
    benchmark.extra_info["fallback_step_median_s"] = float(np.median(fallback)) if fallback else float("nan")
    benchmark.extra_info["target_s"] = 1e-3
    benchmark.extra_info["meets_target"] = benchmark.stats.stats.median <= 1e-3
