"""The trajectory planner (tdoa.planner.trajectory) and its rollout kernels (tdoa.planner.rollout)."""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest

from tdoa import ConstantNoise, crlb_trace, paper_noise, uaa
from tdoa.dynamics import step_uavs
from tdoa.dynamics import wrap_angle as wrap
from tdoa.planner import BarrierPlanner, PlannerConfig, PlanningState, TrajectoryPlanner, TrajectorySettings
from tdoa.planner.constraints import range_buffer
from tdoa.planner.cost import step_fim_trace
from tdoa.planner.rollout import (
    FIM_EVERY,
    arrival_phase,
    assign_leads,
    rollout_plans,
    target_radius,
)
from tdoa.scenario import paper_scenario
from tdoa.simulate import run_episode, run_monte_carlo

from .oracle import numeric_fim

CFG = PlannerConfig()


def _noise_row(noise, limit=100.0, variance_term=True):
    var0, r0, dd = (noise.a / noise.snr0, noise.r0, 1.0) if hasattr(noise, "r0") else (noise.sigma**2, math.inf, 0.0)
    return np.array([var0, r0, dd, float(variance_term), limit])


@pytest.mark.parametrize("variance_term", [True, False])
@pytest.mark.parametrize("noise", [paper_noise(), ConstantNoise(10.0)])
def test_step_fim_trace_matches_the_complex_step_oracle(noise, variance_term):
    """tr J^-1 of the kernel equals the trace of the inverse of the oracle's numeric FIM (random geometries,
    ranges on both sides of r0)."""
    rng = np.random.default_rng(3)
    row = _noise_row(noise, variance_term=variance_term)
    for _ in range(20):
        M = int(rng.integers(3, 7))
        s = rng.uniform(-3000.0, 3000.0, (M, 2))
        got = step_fim_trace(s[:, 0].copy(), s[:, 1].copy(), row[0], row[1], row[2] > 0, variance_term)
        J = numeric_fim(s, np.zeros(2), noise, variance_term=variance_term)
        want = np.trace(np.linalg.inv(J))
        assert got == pytest.approx(want, rel=1e-9)


def test_step_fim_trace_of_a_uaa_on_r_l_is_the_closed_form_limit():
    """A UAA of M = 4 at R_l (inside r0): tr CRLB = 4 sigma0^2 / M = 100 m^2 (no J2 at r <= r0)."""
    s = uaa(4, 1000.0)
    assert step_fim_trace(s[:, 0].copy(), s[:, 1].copy(), 100.0, 1000.0, True, True) == pytest.approx(100.0, rel=1e-12)


def _leads_reference(alpha):
    """Brute force over every cyclic labelling of the sorted UAVs and every reference UAV."""
    M = len(alpha)
    order = np.argsort(alpha, kind="stable")
    rank = np.empty(M, int)
    rank[order] = np.arange(M)
    best, out = math.inf, None
    for r in range(M):
        e = np.mod(alpha - 2 * np.pi * ((rank - r) % M) / M, 2 * np.pi)
        for k in range(M):
            lead = np.mod(e - e[k], 2 * np.pi)
            score = 10 * lead.max() + lead.sum()
            if score < best - 1e-12:
                best, out = score, lead
    return best, out


def test_assign_leads_matches_a_brute_force_reference():
    """Leads of the cyclic slot assignment: the kernel equals a numpy brute force; the most lagging UAV has
    lead 0 and every UAV's bearing less its lead sits on the slots 2 pi j / M of one array."""
    rng = np.random.default_rng(0)
    for _ in range(200):
        M = int(rng.integers(3, 7))
        alpha = rng.uniform(-np.pi, np.pi, M)
        out = np.empty(M)
        score = assign_leads(alpha, out)
        want_score, want = _leads_reference(alpha)
        assert score == pytest.approx(want_score, abs=1e-9)
        np.testing.assert_allclose(out, want, atol=1e-9)
        assert out.min() == pytest.approx(0.0, abs=1e-12)
        phase = np.mod(alpha - out, 2 * np.pi / M)
        assert np.ptp(np.cos(M * phase)) < 1e-9 and np.ptp(np.sin(M * phase)) < 1e-9


@pytest.mark.parametrize("d", [900.0, 1010.5, 1500.0, 4000.0, 11000.0])
@pytest.mark.parametrize("bearing", [-2.9, -1.0, 0.4, 3.0])
def test_arrival_phase_is_the_bearing_of_the_counter_clockwise_tangent_point_less_the_tangent(d, bearing):
    """Outside the orbit, arrival_phase is the bearing of the tangent point T found by root-finding
    (|T| = R, (T - P) . T = 0, T - P along the counter-clockwise tangent at T) less |T - P| / R; on
    and inside it is the bearing, continuously at the orbit."""
    from scipy.optimize import brentq

    R = 1010.0
    P = d * np.array([math.cos(bearing), math.sin(bearing)])
    if d <= R:
        assert arrival_phase(P[0], P[1], R) == pytest.approx(wrap(bearing), abs=1e-12)
        edge = (R + 1e-9) * np.array([math.cos(bearing), math.sin(bearing)])
        assert arrival_phase(edge[0], edge[1], R) == pytest.approx(wrap(bearing), abs=1e-5)
        return
    f = lambda th: R - P @ np.array([math.cos(th), math.sin(th)])  # noqa: E731 - zero where (T - P) . T = 0
    roots = [brentq(f, bearing, bearing + math.pi), brentq(f, bearing - math.pi, bearing)]
    ccw = [th for th in roots if (R * np.array([math.cos(th), math.sin(th)]) - P) @ [-math.sin(th), math.cos(th)] > 0]
    assert len(ccw) == 1
    T = R * np.array([math.cos(ccw[0]), math.sin(ccw[0])])
    want = ccw[0] - np.hypot(*(T - P)) / R
    got = arrival_phase(P[0], P[1], R)
    assert -math.pi <= got < math.pi
    assert math.cos(got - want) == pytest.approx(1.0, abs=1e-12) and math.sin(got - want) == pytest.approx(0, abs=1e-9)


def test_target_radius_widens_by_the_lead_only_near_the_orbit():
    """Full widening within 2 rho of R_star, none beyond 3 rho, linear between; and in the rollout a swarm far
    out (the Table 1 start) flies the same first 40 steps whatever the radius gain, since every UAV is then
    farther than 3 rho from the orbit."""
    rho, R = CFG.turn_radius, 1010.0
    assert target_radius(R + 2 * rho, R, 300.0, rho) == pytest.approx(R + 300.0)
    assert target_radius(R - 5.0, R, 300.0, rho) == pytest.approx(R + 300.0)
    assert target_radius(R + 2.5 * rho, R, 300.0, rho) == pytest.approx(R + 150.0)
    assert target_radius(R + 3 * rho, R, 300.0, rho) == R and target_radius(R + 8000.0, R, 300.0, rho) == R
    M, H = 4, 40
    far = np.array([[-9600.0, -5000.0], [-10000.0, -5000.0], [-10000.0, -5400.0], [-9600.0, -5400.0]])
    params = np.zeros((2, M + 1))
    params[:, :M] = [0.3, -0.2, 0.5, -0.6]
    params[:, M] = [200.0, 1200.0]
    delta, _, margin = _run(far, np.full(M, np.pi / 2), params, np.zeros((2, H, M)), np.zeros(2, dtype=np.int64))
    assert (margin >= 0).all()
    np.testing.assert_array_equal(delta[0], delta[1])


def _limits(R_lo=1000.0, R_star=1010.0):
    return np.array([R_lo, CFG.R_h, CFG.c_l, CFG.c_h, CFG.u_max, R_star])


def _geometry():
    return np.array([CFG.step_length, CFG.turn_radius, 2000.0, 10.0, 0.2, 1.5])


def _run(
    pos, head, params, prefix, n_prefix, centre=None, drift=None, R_lo=1000.0, R_star=1010.0, keep=None, end=False
):
    centre = np.zeros(2) if centre is None else centre
    drift = np.zeros(2) if drift is None else drift
    keep = np.zeros((0, 2)) if keep is None else keep
    N, H, M = prefix.shape
    delta, cost, margin, out_end = np.empty((N, H, M)), np.empty(N), np.empty((N, 3)), np.empty((N, M, 3))
    rollout_plans(
        pos, head, centre, drift, keep, params, prefix, n_prefix, _limits(R_lo, R_star), _geometry(),
        _noise_row(paper_noise()), delta, cost, margin, out_end, np.empty(N), False, False,
    )  # fmt: skip
    return (delta, cost, margin, out_end) if end else (delta, cost, margin)


def test_rollout_of_an_open_loop_plan_matches_a_numpy_reference():
    """A plan given entirely as heading changes: the kernel's clipped changes, margins and cost equal eq (50)
    flown in numpy, the margins of eq (53)-(56) and the engine's tr CRLB (sampled every FIM_EVERY steps)."""
    rng = np.random.default_rng(1)
    M, H = 4, 12
    pos = np.array([[-4000.0, 0.0], [-4000.0, 1500.0], [-5500.0, 0.0], [-5500.0, 1500.0]]) + 50.0
    head = np.zeros(M)
    prefix = rng.uniform(-0.1, 0.1, (3, H, M))
    prefix[:, 3, :] = [0.5, -0.5, 0.3, -0.3]  # beyond u_max: clipped
    keep = np.array([[-6000.0, 3000.0], [-2000.0, -1500.0]])  # keep-out hypotheses, relative to the estimate
    delta, cost, margin, end = _run(
        pos, head, np.zeros((3, M + 1)), prefix, np.full(3, H), centre=np.array([50.0, -20.0]), keep=keep, end=True
    )
    assert np.isfinite(cost).all()  # flown to the end (no margin violated)
    for n in range(3):
        d = np.clip(prefix[n], -CFG.u_max, CFG.u_max)
        np.testing.assert_allclose(delta[n], d, rtol=0, atol=0)
        h = head + np.cumsum(d, axis=0)
        X = pos + CFG.step_length * np.cumsum(np.stack([np.cos(h), np.sin(h)], -1), axis=0)  # (H, M, 2)
        rel = X - np.array([50.0, -20.0])
        r = np.hypot(rel[..., 0], rel[..., 1])
        i, j = np.triu_indices(M, 1)
        sep = np.hypot(*(X[:, i] - X[:, j]).transpose(2, 0, 1))
        r_keep = np.hypot(*(rel[:, :, None, :] - keep).transpose(3, 0, 1, 2)).min(axis=-1)  # (H, M)
        want_range = np.minimum(np.minimum(r - 1000.0, CFG.R_h - r), r_keep - 1000.0).min()
        assert want_range < np.minimum(r - 1000.0, CFG.R_h - r).min()  # a hypothesis is the binding limit
        assert margin[n, 0] == pytest.approx(want_range, rel=1e-12)
        np.testing.assert_allclose(end[n, :, :2], rel[-1], rtol=0, atol=1e-9)  # the plan's last waypoint
        np.testing.assert_allclose(end[n, :, 2], h[-1], rtol=0, atol=1e-12)
        assert margin[n, 1] == pytest.approx(np.minimum(sep - CFG.c_l, CFG.c_h - sep).min(), rel=1e-12)
        steps = np.arange(H)[(H - 1 - np.arange(H)) % FIM_EVERY == 0]
        ratio = crlb_trace(rel[steps], np.zeros(2), paper_noise()) / 100.0
        want = FIM_EVERY * (np.minimum(ratio, 10.0) + 0.2 * np.log(ratio)).sum()
        assert cost[n] == pytest.approx(want, rel=1e-9)


def test_rollout_turns_within_the_limit_and_a_uaa_on_the_orbit_stays_on_it():
    """Guidance plans never turn more than u_max per step (eq 52); a UAA on R_star flying counter-clockwise
    (zero leads) stays a UAA on R_star (within 1 m) over the whole plan."""
    M, H = 4, 60
    R = 1010.0
    ang = np.pi / 4 + 2 * np.pi * np.arange(M) / M
    pos = R * np.stack([np.cos(ang), np.sin(ang)], -1)
    head = ang + np.pi / 2 + np.arcsin(0.5 * CFG.step_length / R)  # the previous chord of the polygon
    params = np.zeros((1, M + 1))
    params[0, M] = 500.0
    delta, _, margin = _run(pos, head, params, np.zeros((1, H, M)), np.zeros(1, dtype=np.int64), R_star=R)
    assert np.abs(delta).max() <= CFG.u_max
    h = head + np.cumsum(delta[0], axis=0)
    X = pos + CFG.step_length * np.cumsum(np.stack([np.cos(h), np.sin(h)], -1), axis=0)
    np.testing.assert_allclose(np.hypot(X[..., 0], X[..., 1]), R, atol=1.0)
    assert margin[0, 0] >= 9.0 and margin[0, 1] > 0

    rng = np.random.default_rng(2)
    far = np.array([[-9600.0, -5000.0], [-10000.0, -5000.0], [-10000.0, -5400.0], [-9600.0, -5400.0]])
    params = np.column_stack([rng.uniform(-1.2, 1.2, (16, M)), rng.uniform(200, 1200, 16)])
    delta, _, margin = _run(far, np.full(M, np.pi / 2), params, np.zeros((16, 100, M)), np.zeros(16, dtype=np.int64))
    flown = margin.min(axis=1) >= 0  # plans cut at a violation leave later changes unset
    assert flown.any() and np.abs(delta[flown]).max() <= CFG.u_max


def _states(scenario, n_episodes=1, seed=0):
    """The planning states the closed loop handed a trajectory planner, and the plans it chose."""

    class Recorder:
        name = "trajectory"

        def __init__(self):
            self.planner = TrajectoryPlanner(scenario.planner)
            self.log = []

        def plan(self, state):
            res = self.planner.plan(state)
            self.log.append((state, res, self.planner.last_plan))
            return res

    rec = Recorder()
    for s in range(n_episodes):
        run_episode(scenario, rec, rng=np.random.default_rng(seed + s))
    return rec.log


@pytest.fixture(scope="module")
def table1_log():
    return _states(paper_scenario())


def test_every_chosen_plan_keeps_every_constraint_along_the_whole_plan(table1_log):
    """Each flown plan keeps R_l + b <= |x - x_hat| <= R_h - b and c_l <= |x_i - x_j| <= c_h at every one of its
    steps, turns at most u_max per step, and its first step gives the returned headings."""
    n_plans = 0
    for state, res, plan in table1_log:
        if plan is None:
            continue
        n_plans += 1
        assert np.abs(plan).max() <= CFG.u_max
        np.testing.assert_allclose(res.headings, state.headings + plan[0], rtol=0, atol=0)
        h = state.headings + np.cumsum(plan, axis=0)
        X = state.positions + CFG.step_length * np.cumsum(np.stack([np.cos(h), np.sin(h)], -1), axis=0)
        _, b = range_buffer(state, CFG)
        r = np.hypot(*(X - state.estimate).transpose(2, 0, 1))
        assert r.min() >= CFG.R_l + b - 1e-6 and r.max() <= CFG.R_h - b + 1e-6
        i, j = np.triu_indices(X.shape[1], 1)
        sep = np.hypot(*(X[:, i] - X[:, j]).transpose(2, 0, 1))
        assert sep.min() >= CFG.c_l - 1e-6 and sep.max() <= CFG.c_h + 1e-6
    assert n_plans >= 100


def test_evaluate_scores_a_flown_plan_as_admissible_and_rejects_bad_shapes(table1_log):
    """evaluate() flies given plans open loop: each flown plan, from its own state, has a finite cost and
    non-negative margins equal to the numpy margins (eq 53-56 with the robust buffer); a plan that crosses
    R_l + b is scored +inf; malformed plans raise ValueError."""
    planner = TrajectoryPlanner(CFG)
    checked = 0
    for state, _, plan in table1_log[60::15]:
        if plan is None:
            continue
        cost, m = planner.evaluate(state, plan[None])
        h = state.headings + np.cumsum(plan, axis=0)
        X = state.positions + CFG.step_length * np.cumsum(np.stack([np.cos(h), np.sin(h)], -1), axis=0)
        _, b = range_buffer(state, CFG)
        r = np.hypot(*(X - state.estimate).transpose(2, 0, 1))
        assert np.isfinite(cost[0]) and m[0, 0] == pytest.approx(min(r.min() - CFG.R_l - b, CFG.R_h - b - r.max()))
        assert m[0, 1] >= 0
        checked += 1
    assert checked >= 3
    state = table1_log[120][0]
    d = state.estimate - state.positions
    towards = np.arctan2(d[:, 1], d[:, 0]) - state.headings  # turn towards the emitter and fly straight at it
    plan = np.zeros((60, state.positions.shape[0]))
    plan[0] = np.clip((towards + np.pi) % (2 * np.pi) - np.pi, -CFG.u_max, CFG.u_max)
    assert np.isinf(planner.evaluate(state, plan[None])[0][0])
    with pytest.raises(ValueError, match="plans"):
        planner.evaluate(state, plan)


def test_warm_start_is_the_shifted_previous_plan(table1_log):
    """Replaying an episode's states in order reproduces its headings exactly (determinism, warm start
    included), and a state handed out of order plans afresh, exactly as a new planner would. On a share of
    the steps the plan flown is the previous plan shifted by one step (the warm-start candidate won;
    3.3-4.7% of the steps in the episodes of seeds 0-2, asserted >= 2% here: a plan equal to the previous
    one shifted, to the last bit, comes from the warm start only)."""
    planner = TrajectoryPlanner(CFG)
    for state, res, _ in table1_log:
        np.testing.assert_array_equal(planner.plan(state).headings, res.headings)
    kept = 0
    for (_, _, prev), (_, _, plan) in itertools.pairwise(table1_log):
        if prev is not None and plan is not None:
            n = min(prev.shape[0] - 1, plan.shape[0])
            kept += bool(np.array_equal(plan[:n], prev[1 : n + 1]))
    assert kept >= 0.02 * len(table1_log)
    cold = planner.plan(table1_log[90][0])  # not consecutive: starts afresh, like a new planner
    again = TrajectoryPlanner(CFG).plan(table1_log[90][0])
    np.testing.assert_array_equal(cold.headings, again.headings)


def test_one_planner_object_gives_each_episode_the_headings_of_a_fresh_one():
    """The warm start is dropped at k = 1: an episode flown after another by the same planner object (as a
    serial Monte Carlo does) equals that episode flown by a new planner, so serial and parallel runs agree."""
    sc = dataclasses.replace(paper_scenario(), n_steps=40)
    reused = TrajectoryPlanner(sc.planner)
    run_episode(sc, reused, rng=np.random.default_rng(7))
    a = run_episode(sc, reused, rng=np.random.default_rng(8))
    b = run_episode(sc, TrajectoryPlanner(sc.planner), rng=np.random.default_rng(8))
    np.testing.assert_array_equal(a.headings, b.headings)


def test_shifted_plan_enters_as_an_open_loop_prefix():
    """The candidate built from the previous plan flies that plan's steps 2.. open loop (kernel prefix)."""
    planner = TrajectoryPlanner(CFG)
    M, H = 4, 90
    plan = np.random.default_rng(0).uniform(-0.1, 0.1, (H + 10, M))
    best = np.array([0.1, -0.2, 0.3, 0.0, 300.0])
    params, prefix, n_prefix = planner._candidates(M, 5, H, (4, best, plan))
    assert n_prefix[1] == H and np.array_equal(prefix[1], plan[1 : H + 1])
    assert np.array_equal(params[0], best) and n_prefix[0] == 0


def test_bad_settings_and_noise_raise_value_errors():
    with pytest.raises(ValueError, match="n_samples"):
        TrajectorySettings(n_samples=2)
    with pytest.raises(ValueError, match="min_horizon"):
        TrajectorySettings(horizon=50, min_horizon=60)
    with pytest.raises(ValueError, match="orbit_margin"):
        TrajectorySettings(orbit_margin=-1.0)
    with pytest.raises(ValueError, match="velocity_hedge"):
        TrajectorySettings(velocity_hedge=-1.0)
    with pytest.raises(ValueError, match="config"):
        TrajectoryPlanner(object())

    class OtherNoise:
        def variance(self, r):
            return r * 0 + 1.0

        def dlog_variance(self, r):
            return None

    state = PlanningState(1, uaa(4, 3000.0), np.zeros(4), np.zeros(2), None, OtherNoise())
    with pytest.raises(ValueError, match=r"state\.noise"):
        TrajectoryPlanner(CFG).plan(state)
    moving = PlanningState(1, uaa(4, 3000.0), np.zeros(4), np.zeros(2), None, paper_noise(), velocity=np.ones(2))
    for bad in (np.full((2, 2), np.nan), np.eye(3), -np.eye(2)):
        with pytest.raises(ValueError, match=r"state\.velocity_covariance"):
            TrajectoryPlanner(CFG).plan(dataclasses.replace(moving, velocity_covariance=bad))


def test_moving_emitter_plans_follow_the_velocity():
    """With a velocity estimate the plan is flown relative to the emitter predicted along it: a swarm on a
    UAA on 1.5 km about an emitter moving at 50 m/s keeps R_l of the *moving* emitter at every step of the
    plan and closes in on it (one UAV onto the orbit R_star = R_l + 10 m, the swarm's mean range below 1.3 km
    at the end)."""
    v = np.array([50.0, 0.0])
    ang = 2 * np.pi * np.arange(4) / 4
    R = 1500.0
    pos = R * np.stack([np.cos(ang), np.sin(ang)], -1)
    state = PlanningState(1, pos, ang + np.pi / 2, np.zeros(2), np.eye(2), paper_noise(), velocity=v)
    planner = TrajectoryPlanner(CFG)
    planner.plan(state)
    plan = planner.last_plan
    assert plan is not None
    h = state.headings + np.cumsum(plan, axis=0)
    X = pos + CFG.step_length * np.cumsum(np.stack([np.cos(h), np.sin(h)], -1), axis=0)
    em = np.arange(1, plan.shape[0] + 1)[:, None] * v
    r = np.hypot(*(X - em[:, None, :]).transpose(2, 0, 1))
    assert r.min() >= CFG.R_l and r[-1].min() <= CFG.R_l + 15.0 and r[-1].mean() < 1300.0


@pytest.mark.parametrize("hedge", [0.0, 1.0, 4.0])
def test_moving_emitter_prediction_shrinks_the_velocity_by_its_uncertainty(hedge):
    """The plans move the emitter along s v with s = |v|^2 / (|v|^2 + hedge tr P_v): the plan equals the one
    made for a velocity s v known exactly (no covariance, no hedge); hedge 0 ignores P_v."""
    v = np.array([40.0, -25.0])
    P_v = np.array([[900.0, 200.0], [200.0, 1600.0]])
    ang = 2 * np.pi * np.arange(4) / 4
    pos = 4000.0 * np.stack([np.cos(ang), np.sin(ang)], -1)
    base = dict(k=1, positions=pos, headings=ang + np.pi / 2, estimate=np.zeros(2), P_pred=np.eye(2))
    state = PlanningState(**base, noise=paper_noise(), velocity=v, velocity_covariance=P_v)
    s = float(v @ v) / (float(v @ v) + hedge * float(np.trace(P_v)))
    known = PlanningState(**base, noise=paper_noise(), velocity=s * v)
    a = TrajectoryPlanner(CFG, TrajectorySettings(velocity_hedge=hedge))
    b = TrajectoryPlanner(CFG, TrajectorySettings(velocity_hedge=0.0))
    a.plan(state)
    b.plan(known)
    assert a.last_plan is not None
    np.testing.assert_array_equal(a.last_plan, b.last_plan)
    if hedge > 0:  # and the shrunk prediction is a different plan from the unshrunk one
        b.plan(PlanningState(**base, noise=paper_noise(), velocity=v))
        assert not np.array_equal(a.last_plan, b.last_plan)


def test_closed_loop_pooled_median_over_three_seeds():
    """Table 1, M = 4, the trajectory planner from the first step (the policy object itself: no far-field transit
    in front of it, which the default method puts there): the pooled median of tr CRLB at the truth at step 150
    over 3 seeds x 6 runs is <= 110 m^2 (the issue's target, 1.1x the UAA limit of 100 m^2), and no step flies
    inside R_l of the true emitter, breaks c_l/c_h or turns above u_max.

    Margin: at 50 runs per seed (seeds 0-2; distance_rule's no_fan arm, the same runs) the per-seed medians are
    102.6 m^2 and none of the 150 runs ends above 102.8 m^2; a pooled median of 18 runs exceeds 110 m^2 only if 9
    of 18 runs do, which even at 3.3% per run has probability below 1e-8. The safety checks are exact: a run that
    flies inside R_l of the true emitter (a filter failure, a few runs in 150) fails it, so the seeds' first 6 runs
    are known to be free of those."""
    sc = paper_scenario()
    finals = []
    for seed in (0, 1, 2):
        policy = TrajectoryPlanner(sc.planner)
        df = run_monte_carlo(sc, [policy], n_runs=6, seed=seed, executor="serial", progress=False)
        finals.extend(df[df.step == sc.n_steps].crlb_trace)
        assert (df.margin_g2_true >= 0).all() and (df.margin_g3 >= 0).all() and (df.margin_g4 >= 0).all()
        assert df.max_turn.max() <= sc.planner.u_max + 1e-12
    assert np.median(finals) <= 110.0
    assert dataclasses.is_dataclass(TrajectorySettings())


def test_keep_out_hypotheses_are_kept_along_the_plan_and_by_the_escape(table1_log):
    """A keep-out hypothesis no plan can reach changes nothing (bit-identical headings); one the swarm is heading
    for is kept R_l + b of along the whole flown plan, or, when no guidance plan can keep it, by the
    constant-turn escape (next waypoints outside R_l + b of it, status ok); bad hypotheses raise ValueError."""
    a, b_ = TrajectoryPlanner(CFG), TrajectoryPlanner(CFG)
    checked = escaped = 0
    for state, _, _ in table1_log[:150]:
        far = dataclasses.replace(state, keep_out=state.estimate + np.array([[0.0, 1e6]]))
        np.testing.assert_array_equal(a.plan(state).headings, b_.plan(far).headings)
    for state, _, _ in table1_log[40:150:10]:
        _, b = range_buffer(state, CFG)
        for i in range(state.positions.shape[0]):  # ahead of UAV i, on its way to the estimate
            u = state.estimate - state.positions[i]
            hyp = state.positions[i] + (CFG.R_l + b + 300.0) * u / np.hypot(*u)
            if np.hypot(*(state.positions - hyp).T).min() <= CFG.R_l + b + CFG.step_length:
                continue  # another UAV is already inside (or one step from) its keep-out circle
            planner = TrajectoryPlanner(CFG)
            res = planner.plan(dataclasses.replace(state, keep_out=hyp[None]))
            X1 = state.positions + CFG.step_length * np.stack([np.cos(res.headings), np.sin(res.headings)], -1)
            assert np.hypot(*(X1 - hyp).T).min() >= CFG.R_l + b - 1e-6
            plan = planner.last_plan
            if plan is None:
                escaped += 1
                assert res.status.code in ("ok", "recovering")
            else:
                h = state.headings + np.cumsum(plan, axis=0)
                X = state.positions + CFG.step_length * np.cumsum(np.stack([np.cos(h), np.sin(h)], -1), axis=0)
                assert np.hypot(*(X - hyp).transpose(2, 0, 1)).min() >= CFG.R_l + b - 1e-6
            checked += 1
    assert checked >= 5
    with pytest.raises(ValueError, match="keep_out"):
        TrajectoryPlanner(CFG).plan(dataclasses.replace(table1_log[0][0], keep_out=np.array([[np.nan, 0.0]])))


def test_viability_with_a_keep_out_point_is_the_wall_of_that_point():
    """With the lower range limit alone and the estimate out of reach, the wall against a keep-out point equals
    the wall with that point as the estimate (the same closed form), and adding the estimate itself as a
    keep-out point changes no margin."""
    from tdoa.planner.constraints import viability_margin

    low = dataclasses.replace(CFG, constraints=("range_low",))
    rng = np.random.default_rng(3)
    p = np.array([100.0, -200.0])
    r, a = rng.uniform(1000.0, 1600.0, (40, 4)), rng.uniform(-np.pi, np.pi, (40, 4))
    X = p + np.stack([r * np.cos(a), r * np.sin(a)], axis=-1)
    h = rng.uniform(-np.pi, np.pi, (40, 4))
    far = np.array([1e6, 0.0])
    got = viability_margin(X, h, far, low, buffer=30.0, keep_out=p[None])
    want = viability_margin(X, h, p, low, buffer=30.0)
    assert (want <= 0).any() and (want > 0).any()
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)
    est = np.array([-300.0, 50.0])
    np.testing.assert_allclose(
        viability_margin(X, h, est, CFG, buffer=30.0, keep_out=est[None]),
        viability_margin(X, h, est, CFG, buffer=30.0),
        rtol=0,
        atol=1e-9,
    )


def test_recovery_after_an_estimate_jump_gets_out_and_keeps_the_uav_separation(table1_log):
    """An estimate that jumps to 600 m from a UAV (inside R_l + b): no plan keeps every margin, so the planner
    recovers (status recovering); flying its headings with the estimate held there, every UAV is outside
    R_l + b within 40 steps, and c_l <= |x_i - x_j| <= c_h and the turn limit hold at every step."""

    checked = 0
    for state, _, _ in table1_log[90:150:12]:
        u = state.positions[1] - state.estimate
        est = state.positions[1] - 600.0 * u / np.hypot(*u)
        s = dataclasses.replace(state, estimate=est)
        _, b = range_buffer(s, CFG)
        planner = TrajectoryPlanner(CFG)
        statuses = []
        for _ in range(40):
            res = planner.plan(s)
            statuses.append(res.status.code)
            assert np.abs(wrap(res.headings - s.headings)).max() <= CFG.u_max + 1e-12
            X = step_uavs(s.positions, res.headings, CFG.v0, CFG.T)
            i, j = np.triu_indices(X.shape[0], 1)
            sep = np.hypot(*(X[i] - X[j]).T)
            assert sep.min() >= CFG.c_l and sep.max() <= CFG.c_h
            s = dataclasses.replace(s, k=s.k + 1, positions=X, headings=res.headings)
        assert statuses[0] == "recovering"
        assert np.hypot(*(s.positions - est).T).min() >= CFG.R_l + b - 1e-6
        checked += 1
    assert checked == 5


def test_fallback_with_a_moving_emitter_keeps_r_l_of_its_one_step_prediction():
    """When no plan qualifies, the one-step barrier fallback keeps the next waypoints R_l + b from the emitter
    predicted at step k+1, x_hat + T v (the mean P_pred describes), not from x_hat: a UAV 60 m outside R_l + b
    of x_hat, ahead of an emitter moving at 50 m/s. The barrier planner told the static x_hat flies it inside."""
    v = np.array([50.0, 0.0])
    ang = 2 * np.pi * np.arange(4) / 4
    pos = np.array([1090.0, 1500.0, 1500.0, 1500.0])[:, None] * np.stack([np.cos(ang), np.sin(ang)], -1)
    state = PlanningState(
        5,
        pos,
        ang + np.pi / 2,
        np.zeros(2),
        100.0 * np.eye(2),
        paper_noise(),
        velocity=v,
        velocity_covariance=np.eye(2),
    )
    _, b = range_buffer(state, CFG)
    planner = TrajectoryPlanner(CFG)
    planner._choose = lambda *args: None  # no candidate qualifies: the fallback flies
    res = planner.plan(state)
    predicted = state.estimate + CFG.T * v
    X = step_uavs(pos, res.headings, CFG.v0, CFG.T)
    assert res.status.code == "ok" and np.hypot(*(X - predicted).T).min() >= CFG.R_l + b
    raw = BarrierPlanner(CFG).plan(state)  # the barrier planner keeps its margins about state.estimate
    X_raw = step_uavs(pos, raw.headings, CFG.v0, CFG.T)
    assert np.hypot(*X_raw.T).min() >= CFG.R_l + b > np.hypot(*(X_raw - predicted).T).min()
