"""The planner's additions to the paper (horizon, co-rotation, robust margins): schedule, presets, and what
they buy when the emitter position is known (the planner's own part of the issue-4 "physical limit" target)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from tdoa import crlb_trace, paper_noise
from tdoa.dynamics import step_uavs
from tdoa.paper import TABLE1_UAV_START
from tdoa.planner import BarrierPlanner, GridPlanner, PlannerConfig, PlanningState, PlanStatus, barrier_objective
from tdoa.planner.horizon import horizon_schedule

NOISE = paper_noise()
UAA_BOUND = 100.0  # tr CRLB [m^2] of a uniform angular array on R_l = 1 km, M = 4 (the best feasible layout)


def _state(positions, headings, k=1, estimate=(0.0, 0.0), P_pred=None):
    return PlanningState(
        k, np.asarray(positions, float), np.asarray(headings, float), np.array(estimate), P_pred, NOISE
    )


def test_horizon_schedule():
    """Steps 1, 1 + s, ... <= H, each standing for s steps; with horizon_max > H the horizon extends (every 3 s
    steps) to the steps the farthest UAV needs to reach R_l, at most horizon_max."""
    cfg = PlannerConfig(horizon=20, horizon_stride=2)
    near = _state([[1500.0, 0.0], [0.0, 2000.0], [-1800.0, 0.0]], [0.0, 0.0, 0.0])
    far = _state([[1500.0, 0.0], [0.0, 2000.0], [-10_000.0, 0.0]], [0.0, 0.0, 0.0])
    steps, w = horizon_schedule(far, cfg)
    np.testing.assert_array_equal(steps, np.arange(1, 21, 2))
    np.testing.assert_array_equal(w, 2.0)
    ext = dataclasses.replace(cfg, horizon_max=90)
    np.testing.assert_array_equal(horizon_schedule(near, ext)[0], steps)  # everyone within 20 steps of R_l
    steps, w = horizon_schedule(far, ext)  # 9000 m to R_l: 60 steps
    np.testing.assert_array_equal(steps, np.concatenate([np.arange(1, 21, 2), np.arange(25, 61, 6)]))
    np.testing.assert_array_equal(w, np.r_[np.full(10, 2.0), np.full(6, 6.0)])
    assert horizon_schedule(far, dataclasses.replace(ext, horizon_max=40))[0][-1] == 37


def test_paper_preset_is_the_one_step_planner():
    """PlannerConfig.paper(): H = 1, the eq (51) objective (posterior after k = 3), no co-rotation rule, nominal
    margins, the 3-level grid alone: its choice is the best admissible point of that grid for eq (58)."""
    cfg = PlannerConfig.paper()
    assert (cfg.horizon, cfg.objective, cfg.orbit, cfg.range_sigma, cfg.refine_levels) == (1, "posterior", None, 0, 0)
    st = _state(TABLE1_UAV_START + [5000.0, 3000.0], np.full(4, np.pi / 2), k=8, P_pred=np.diag([1e4, 4e4]))
    grid = GridPlanner(cfg, levels=3).plan(st)
    plan = BarrierPlanner(cfg).plan(st)
    assert plan.status is grid.status is PlanStatus.OK
    np.testing.assert_allclose(plan.headings, grid.headings, atol=1e-12)
    assert plan.log_objective == pytest.approx(float(barrier_objective(plan.headings - st.headings, st, cfg)[1]))


def _fly_known_emitter(cfg, start, heading, n=150):
    """Plan n steps against the true emitter at the origin (no estimation error); tr CRLB at the truth per step."""
    planner = BarrierPlanner(cfg)
    X, H = start.copy(), np.full(len(start), heading)
    bound, far = [], []
    for k in range(1, n + 1):
        plan = planner.plan(_state(X, H, k=k))
        assert plan.status is PlanStatus.OK
        bound.append(crlb_trace(X, np.zeros(2), NOISE))
        far.append(np.hypot(*X.T).max())
        X, H = step_uavs(X, plan.headings, cfg.v0, cfg.T), plan.headings
    return np.array(bound), np.array(far)


@pytest.fixture(scope="module")
def known_emitter_runs():
    """8 jittered Table 1 starts (up to 150 m per coordinate, +/- 0.5 rad of heading, UAVs > 250 m apart), the
    default and the paper's planner."""
    out = {}
    for name, cfg in (("default", PlannerConfig()), ("paper", PlannerConfig.paper())):
        runs = []
        rng = np.random.default_rng(1000)
        while len(runs) < 8:
            start = TABLE1_UAV_START + rng.uniform(-150, 150, (4, 2))
            heading = np.pi / 2 + rng.uniform(-0.5, 0.5)
            i, j = np.triu_indices(4, k=1)
            if np.hypot(*(start[i] - start[j]).T).min() > 1.25 * cfg.c_l:  # a feasible start
                runs.append(_fly_known_emitter(cfg, start, heading))
        out[name] = runs
    return out


def test_known_emitter_reaches_the_physical_limit(known_emitter_runs):
    """Planned against the true emitter, the default planner ends within 1.5x of a UAA on R_l (median of tr CRLB at
    step 150 over the starts), with the whole swarm within 1.3 km of the emitter by step ~115 (the nearest R_l
    point is ~10 km and 70 steps away); the paper's one-step planner ends more than twice as far from it."""
    final = np.median([b[-1] for b, _ in known_emitter_runs["default"]])
    arrive = np.median(
        [np.argmax(f < 1300.0) + 1 if (f < 1300.0).any() else 151 for _, f in known_emitter_runs["default"]]
    )
    paper = np.median([b[-1] for b, _ in known_emitter_runs["paper"]])
    assert final <= 1.5 * UAA_BOUND
    assert arrive <= 115
    assert paper >= 2.0 * final
