"""Closed-loop targets of issue 4 on the Table 1 scenario at the issue's scale: 50 runs x 150 steps, seed 0.

The suite's default method (``paper_scenario()``: horizon planner, SDP + ML fixes) against the
straight-line baseline, on common random numbers. Measured with this code (median tr CRLB at the
truth after 150 steps, planned): 131.8 m^2 at seed 0, 151.1 at seed 1, 141.9 at seed 2 (the median
of 50 runs scatters by ~15 m^2 between seeds); the bound of the best feasible layout (a UAA on
R_l, M = 4) is 100 m^2.
"""

from __future__ import annotations

import numpy as np
import pytest

from tdoa import crlb_trace, paper_noise, uaa
from tdoa.scenario import paper_scenario
from tdoa.simulate import run_monte_carlo

N_RUNS = 50
# tr CRLB [m^2] of the best feasible layout: a uniform angular array on R_l = 1 km, M = 4 (100 m^2)
UAA_BOUND = float(crlb_trace(uaa(4, paper_scenario().planner.R_l), np.zeros(2), paper_noise()))


@pytest.fixture(scope="module")
def table1():
    """50 runs x 150 steps of the planned and straight-line policies, seed 0 (local processes)."""
    return run_monte_carlo(paper_scenario(), ("planned", "straight"), n_runs=N_RUNS, seed=0, progress=False)


def test_planner_never_breaks_uav_constraints_or_the_turn_rate(table1):
    """Planned: every step keeps c_l <= |x_i - x_j| <= c_h (eq 55-56) and |u(k) - u(k-1)| <= u_max (eq 52)."""
    d = table1[table1.policy == "planned"]
    cfg = paper_scenario().planner
    assert d.margin_g3.min() >= 0.0 and d.margin_g4.min() >= 0.0
    assert d.max_turn.max() <= cfg.u_max + 1e-12


def test_range_violations_come_only_from_estimate_jumps(table1):
    """After a step planned with a viable escape (status ok), a range margin (eq 53-54, to the estimate) can turn
    negative only by as much as the estimate moved: the escape keeps its margin against the old estimate."""
    n_checked = 0
    for _, run in table1[table1.policy == "planned"].groupby("run"):
        run = run.sort_values("step")
        jump = np.hypot(np.diff(run.x_hat.to_numpy()), np.diff(run.y_hat.to_numpy()))
        g = np.minimum(run.margin_g1.to_numpy(), run.margin_g2.to_numpy())
        ok = (run.plan_status == "ok").to_numpy()
        after_ok = np.flatnonzero(ok[:-1]) + 1
        n_checked += len(after_ok)
        for k in after_ok:
            if g[k] < 0:
                assert -g[k] <= jump[k - 1] + 1.0, f"step {k + 1}: margin {g[k]:.1f} m after a {jump[k - 1]:.1f} m jump"
    assert n_checked >= 0.5 * N_RUNS * 150


def test_range_violations_against_the_truth_are_bounded_by_the_estimate_error(table1):
    """A step planned with status ok keeps its next waypoints at least R_l (plus the robust buffer) from the
    estimate, so against the true (static) emitter a range margin can only be negative by the estimate's error."""
    d = table1[(table1.policy == "planned") & (table1.plan_status == "ok")]
    assert (d.margin_g2 >= 0).all()
    assert (d.margin_g2_true >= -d.err - 1e-6).all()


def test_planned_error_is_below_straight_line(table1):
    """§5.2: over steps 20-150 the planned policy's median error is below the straight-line policy's."""
    late = table1[table1.step >= 20]
    med = late.groupby("policy").err.median()
    assert med["planned"] < med["straight"]


def test_planned_geometry_ends_near_the_physical_limit(table1):
    """Issue 4: after 150 steps the median over runs of tr CRLB at the true emitter is within 1.5x of the best
    feasible configuration (UAA on R_l); the straight-line swarm, bunched on one side, is far from it."""
    last = table1[table1.step == 150].groupby("policy").crlb_trace.median()
    assert last["planned"] <= 1.5 * UAA_BOUND
    assert last["straight"] > 10 * UAA_BOUND


def test_filter_converges(table1):
    """Both policies end with the EKF within 100 m of the emitter in most runs (the far-field start is hard)."""
    last = table1[table1.step == 150]
    assert (last.groupby("policy").err.median() < 100.0).all()
