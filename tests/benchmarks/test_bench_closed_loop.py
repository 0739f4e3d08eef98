"""Closed-loop fix cost (run with `nox -s bench`; skipped in the normal test run).

Target (issue 13): the fix and the tracker (``Episode.t_estimate``: the fix, gating, the EKF update and
prediction, a track start's likelihood spread) cost <= 0.5 ms per step on average over a 150-step
episode of the default method, §5.2, M = 4. Both tracking fixes are timed in the same process, so their
ratio is the speed-up of refining from the filter's prediction over a new SDP each step.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from tdoa.scenario import paper_scenario
from tdoa.simulate import run_episode

TARGET_S = 0.5e-3


@pytest.mark.parametrize("estimator", ["ml", "sdp+ml"])
def test_closed_loop_fix_cost(benchmark, estimator):
    """Mean per-step fix + tracker time over a 150-step episode (planned policy), seeds 1..5 (one per round)."""
    sc = dataclasses.replace(paper_scenario(), estimator=estimator)
    run_episode(sc, "planned", rng=np.random.default_rng(0))  # warm-up: builds the SDP model and its solver
    seeds = iter(range(1, 100))
    means = []

    def episode():
        ep = run_episode(sc, "planned", rng=np.random.default_rng(next(seeds)))
        means.append(float(np.mean(ep.t_estimate)))
        return ep

    benchmark.pedantic(episode, rounds=5, iterations=1)
    fix_mean = float(np.median(means))
    benchmark.extra_info.update(
        {
            "estimator": estimator,
            "fix_s_mean_per_step_median_over_episodes": fix_mean,
            "measured_s": fix_mean,
            "fix_s_mean_per_step_each_episode": means,
        }
    )
    if estimator == "ml":  # the default method's target; the SDP-every-step arm is the comparison
        benchmark.extra_info.update({"target_s": TARGET_S, "meets_target": fix_mean <= TARGET_S})
