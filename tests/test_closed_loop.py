"""Closed-loop checks on the Table 1 scenario (§5.2, M = 4), pooled over three seeds: 16 runs x 150 steps each.

The suite's default method (``paper_scenario()``: the far-field fan transit, then the trajectory planner; global-ML
acquisition, ML fixes refined from the filter's prediction, a track started from the likelihood's spread,
R = (J1 + J2)^-1 at the prediction, or the moments of the prediction times the snapshot likelihood while the
prediction is in the far field) against the straight-line baseline as the studies run it (the paper preset's
estimation: SDP fixes, R = J1^-1), on common random numbers. Thresholds are stated with their margin against the
values measured at 50 runs x 3 seeds on the default's paths: the distance_rule study's ``suite`` arm
(``tdoa study distance_rule --runs 50 --seed S``, S = 0, 1, 2; its run r is run r here). "Without the transit" is
its ``no_fan`` arm, the same runs with ``transit=None`` (the default before the fan).
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from tdoa import crlb_trace, paper_noise, uaa
from tdoa.planner import formation_time
from tdoa.scenario import paper_scenario, replace_planner
from tdoa.simulate import run_monte_carlo

SEEDS = (0, 1, 2)
N_RUNS = 16
# tr CRLB [m^2] of the best feasible layout: a uniform angular array on R_l = 1 km, M = 4 (100 m^2)
UAA_BOUND = float(crlb_trace(uaa(4, paper_scenario().planner.R_l), np.zeros(2), paper_noise()))


def _no_fan():
    sc = paper_scenario()
    return replace_planner(sc, transit=None)


@pytest.fixture(scope="module")
def table1():
    """16 runs x 150 steps at each of seeds 0, 1, 2 (local processes) of the default method (policy ``planned``), the
    same without the transit (``no_fan``: the trajectory planner from the first step) and the straight line."""
    arms = (
        (paper_scenario(), "planned", "planned"),
        (_no_fan(), "planned", "no_fan"),
        (paper_scenario(preset="paper"), "straight", "straight"),
    )
    frames = [
        run_monte_carlo(scen, (policy,), n_runs=N_RUNS, seed=s, progress=False).assign(seed=s, policy=label)
        for s in SEEDS
        for scen, policy, label in arms
    ]
    return pd.concat(frames, ignore_index=True)


def _runs(df: pd.DataFrame):
    return df.sort_values("step").groupby(["seed", "run"])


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
    for _, run in _runs(table1[table1.policy == "planned"]):
        jump = np.hypot(np.diff(run.x_hat.to_numpy()), np.diff(run.y_hat.to_numpy()))
        g = np.minimum(run.margin_g1.to_numpy(), run.margin_g2.to_numpy())
        ok = (run.plan_status == "ok").to_numpy()
        after_ok = np.flatnonzero(ok[:-1]) + 1
        n_checked += len(after_ok)
        for k in after_ok:
            if g[k] < 0:
                assert -g[k] <= jump[k - 1] + 1.0, f"step {k + 1}: margin {g[k]:.1f} m after a {jump[k - 1]:.1f} m jump"
    assert n_checked >= 0.5 * len(SEEDS) * N_RUNS * 150


def test_range_violations_against_the_truth_are_bounded_by_the_estimate_error(table1):
    """A step planned with status ok keeps its next waypoints at least R_l (plus the robust buffer) from the
    estimate, so against the true (static) emitter a range margin can only be negative by the estimate's error."""
    d = table1[(table1.policy == "planned") & (table1.plan_status == "ok")]
    assert (d.margin_g2 >= 0).all()
    assert (d.margin_g2_true >= -d.err - 1e-6).all()


def test_planned_error_is_below_straight_line(table1):
    """§5.2: over steps 20-150 the planned policy's median error is below the straight-line policy's, at every seed."""
    late = table1[table1.step >= 20]
    med = late.groupby(["seed", "policy"]).err.median().unstack()
    assert (med["planned"] < med["straight"]).all()


def test_planned_geometry_ends_near_the_physical_limit(table1):
    """Issue 4: after 150 steps the pooled median over runs of tr CRLB at the true emitter is within 1.5x of the best
    feasible configuration (UAA on R_l; measured 102.6 m^2 pooled over 150 runs, every run ending at 102.6-102.7
    m^2, so the 150 m^2 limit fails only if 24 of the 48 runs end above it); the straight-line swarm, bunched on one
    side, is far from it."""
    last = table1[table1.step == 150].groupby("policy").crlb_trace.median()
    assert last["planned"] <= 1.5 * UAA_BOUND
    assert last["straight"] > 10 * UAA_BOUND


def test_no_track_is_lost_at_the_end(table1):
    """Planned: every run's EKF is within 100 m of the emitter over steps 101-150 (measured RMSE there 1.68 m over
    150 runs, the largest error 5.3 m; 1.59 m without the transit); a track that locked onto a wrong point would
    stay kilometres off."""
    late = table1[(table1.policy == "planned") & (table1.step > 100)]
    assert late.err.max() < 100.0


def test_early_filter_starts_honestly(table1):
    """Planned: the pooled median NEES over steps 2-30 lies inside the chi-square(2) 95% band [0.05, 7.38] (issue 13's
    target). Measured 1.18 on these 48 runs and 1.34 over 150 with the default's far-field posterior update and
    accumulated refinement (the median over runs of each run's median, docs/filter.md's statistic: 1.21, 95%
    interval 1.07-1.38; 1.36, 1.22-1.54 without the transit), 1.40 over 150 with the posterior update alone; R =
    (J1 + J2)^-1 throughout (fix_r_at="prediction", accumulate=False, on the fan's paths) gave 19.8 (17.4 on these
    48), so the band separates the two by far more than the ~30% spread of a 48-run median."""
    early = table1[(table1.policy == "planned") & (table1.step >= 2) & (table1.step <= 30)]
    lo, hi = stats.chi2.ppf([0.025, 0.975], 2)
    assert lo <= np.nanmedian(early.nees) <= hi


def test_filter_converges(table1):
    """Both policies end with the EKF within 100 m of the emitter in most runs (the far-field start is hard)."""
    last = table1[table1.step == 150]
    assert (last.groupby("policy").err.median() < 100.0).all()


def test_planned_swarm_forms_within_20_steps_of_the_formation_bound(table1):
    """Issue 14: the pooled median over runs of the first step with tr CRLB <= 1.2x the UAA bound (120 m^2) is at
    most 20 steps after the formation-time bound (step 1 + k_f = 79 from the Table 1 start, k_f = 78 steps flown).
    Measured 93 / 94 / 93 at seeds 0-2 (50 runs each) with 4% (6) of the 150 runs later than step 99, and 94 on
    these 48 runs (without the transit 93 / 92 / 93 and 7%, docs/planner.md); the 48-run pooled median passes step
    99 only if 24 of 48 runs do (probability below 1e-9 at 10% per run). The law before its arrival phases (leads
    from bearings, orbits widened far out; no transit) gave 99 / 99 / 103.5, and 101 on these 48 runs."""
    sc = paper_scenario()
    start = np.array(sc.uav_start)
    k_f = formation_time(start, np.full(len(start), sc.heading_start), np.array(sc.emitter_start[::2]), sc.planner)
    d = table1[table1.policy == "planned"]
    first = d[d.crlb_trace <= 1.2 * UAA_BOUND].groupby(["seed", "run"]).step.min()
    first = first.reindex(pd.MultiIndex.from_product([SEEDS, range(N_RUNS)]), fill_value=sc.n_steps + 1)
    assert np.median(first) <= 1 + k_f.steps + 20


@pytest.mark.parametrize("policy", ["planned", "no_fan"])
def test_the_filter_follows_the_track_bound_from_the_far_field(table1, policy):
    """Over steps 31-50 (the swarm 7-4 km out) the pooled RMSE is within 1.25x the track bound, sqrt(sum err^2 / sum
    tr B_k) with B_k the CRB from every snapshot so far (frame column crlb_trace_track), on the default method's
    paths and on the trajectory planner's without the transit, where the hand-over is harder.

    Default (the fan's paths): measured 0.89 on these 48 runs (per seed 0.74-1.00 at 16 runs; 0.94 over 150 runs);
    48 runs drawn from those 150 (without replacement) give 0.94 +- 0.06, 99th percentile 1.07. The posterior
    update alone (accumulate=False) gave 1.10 on the same runs (48 of its 150: 1.16 +- 0.09): the fan's paths hold
    enough range information that 1.25 does not separate the two. Without the transit: 1.02 on these 48 runs (per
    seed 0.87-1.09; 0.97 over 150 runs; 48 of those 150 give 0.97 +- 0.08, 99th percentile 1.15), and the posterior
    update alone 1.33 on the same runs (48 of its 150: 1.28 +- 0.11), so there the bound separates the two. A run
    without a track in the window counts as an infinite error."""
    w = table1[(table1.policy == policy) & (table1.step >= 31) & (table1.step <= 50)]
    err = w.err.to_numpy(dtype=float)
    err = np.where(np.isfinite(err), err, np.inf)
    assert np.sqrt(np.sum(err**2) / np.sum(w.crlb_trace_track.to_numpy(dtype=float))) <= 1.25
