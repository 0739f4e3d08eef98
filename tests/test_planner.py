"""The path planner (eq 49-59): objective, constraints, barrier, policies."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest

from tdoa import crlb_trace, fim, paper_noise, posterior_covariance
from tdoa.dynamics import step_uavs, wrap_angle
from tdoa.paper import TABLE1_UAV_START
from tdoa.planner import (
    BarrierPlanner,
    GridPlanner,
    PlannerConfig,
    PlanningState,
    PlanStatus,
    StraightLinePolicy,
    barrier_objective,
    corotation_ok,
    horizon_log_objective,
    horizon_waypoints,
    log_objective,
    margins,
    next_positions,
    range_buffer,
    viability_margin,
)
from tdoa.planner.scoring import Scorer
from tdoa.planner.search import coordinate_lines, value_and_grad

from . import planner_oracle as oracle

CFG = PlannerConfig()
PAPER = PlannerConfig.paper()
NOISE = paper_noise()


def _state(k=1, positions=TABLE1_UAV_START, headings=None, estimate=(0.0, 0.0), P_pred=None):
    positions = np.array(positions, dtype=float)
    headings = np.full(len(positions), np.pi / 2) if headings is None else np.asarray(headings, dtype=float)
    return PlanningState(
        k=k, positions=positions, headings=headings, estimate=np.array(estimate), P_pred=P_pred, noise=NOISE
    )


def test_objective_is_log_crlb_then_log_posterior_trace():
    """Eq (51), the paper's objective: ln tr J^-1 for k <= 3, ln tr (P^-1 + J)^-1 afterwards, at the estimate."""
    P = np.array([[4e4, 1e4], [1e4, 9e4]])
    X = TABLE1_UAV_START + 500.0
    est = np.array([100.0, -50.0])
    early = log_objective(X, _state(k=3, estimate=est, P_pred=P), PAPER)
    late = log_objective(X, _state(k=4, estimate=est, P_pred=P), PAPER)
    assert early == pytest.approx(np.log(crlb_trace(X, est, NOISE)), rel=1e-12)
    post = posterior_covariance(P, fim(X, est, NOISE))
    assert late == pytest.approx(np.log(np.trace(post)), rel=1e-12)
    j1 = log_objective(X, _state(k=1, estimate=est), dataclasses.replace(PAPER, variance_term=False))
    assert j1 == pytest.approx(np.log(crlb_trace(X, est, NOISE, variance_term=False)), rel=1e-12)
    # objective="crlb" (the default) ignores P at every step
    assert log_objective(X, _state(k=40, estimate=est, P_pred=P), CFG) == pytest.approx(early, rel=1e-12)


def test_horizon_objective_is_the_bound_of_the_mean_information_along_the_held_headings():
    """Far from R_l, the horizon objective is ln tr (mean_h J(x + h v0 T e))^-1 over the sampled steps
    h = 1, 1 + stride, ... <= H; "posterior" adds P^-1 to (H / n) times their sum."""
    X = TABLE1_UAV_START.copy()
    st = _state(k=10, positions=X, estimate=(0.0, 0.0), P_pred=np.diag([4e4, 9e4]))
    delta = np.array([0.1, -0.2, 0.0, 0.25])
    psi = st.headings + delta
    e = np.stack([np.cos(psi), np.sin(psi)], -1)
    hs = np.arange(1, CFG.horizon + 1, CFG.horizon_stride)
    W = horizon_waypoints(delta, st, CFG)
    np.testing.assert_allclose(W, X + CFG.step_length * hs[:, None, None] * e, rtol=1e-12)
    J = sum(fim(X + CFG.step_length * h * e, st.estimate, NOISE) for h in hs)
    got = horizon_log_objective(W, st, CFG)
    assert got == pytest.approx(np.log(np.trace(np.linalg.inv(J / len(hs)))), rel=1e-12)
    post = dataclasses.replace(CFG, objective="posterior")
    want = np.log(np.trace(np.linalg.inv(np.linalg.inv(st.P_pred) + (CFG.horizon / len(hs)) * J)))
    assert horizon_log_objective(W, st, post) == pytest.approx(want, rel=1e-12)
    # H = 1 is the paper's next waypoint
    one = dataclasses.replace(CFG, horizon=1)
    np.testing.assert_allclose(horizon_waypoints(delta, st, one)[0], next_positions(delta, st, one), rtol=1e-15)


@pytest.mark.parametrize("orbit", ["ccw", "cw", None])
def test_orbit_continuation_flies_along_r_l_from_the_entry_point(orbit):
    """A horizon line that reaches R_l continues on the circle at v0 T per step, in the co-rotation sense
    (without the rule: the sense of its velocity at entry); step 1 is always the true next waypoint."""
    cfg = dataclasses.replace(CFG, horizon=12, horizon_stride=1, horizon_max=12, orbit=orbit)
    X = np.array([[-3000.0, 400.0], [5000.0, 5000.0], [-6000.0, -6000.0]])
    st = _state(positions=X, headings=[0.0, 0.0, np.pi / 4], estimate=(0.0, 0.0))
    W = horizon_waypoints(np.zeros(3), st, cfg)
    np.testing.assert_allclose(W[0], next_positions(np.zeros(3), st, cfg), rtol=1e-15)
    # UAV 0 flies east, passing 400 m north of the estimate: it meets R_l after
    # 3000 - sqrt(1000^2 - 400^2) = 2083.5 m, i.e. between steps 13 and 14 -> not within 12 steps
    np.testing.assert_allclose(W[:, 0], X[0] + cfg.step_length * np.arange(1, 13)[:, None] * [1.0, 0.0])
    # UAV 2 flies straight at the estimate: it reaches R_l after 8485 - 1000 m = 49.9 steps: straight too
    # UAV 0 from closer: entry at t = 1500 - 916.5 m, between steps 3 and 4
    X2 = X.copy()
    X2[0] = [-1500.0, 400.0]
    st2 = dataclasses.replace(st, positions=X2)
    W2 = horizon_waypoints(np.zeros(3), st2, cfg)
    r = np.hypot(*W2[:, 0].T)
    np.testing.assert_allclose(r[:3], np.hypot(X2[0, 0] + 150.0 * np.arange(1, 4), 400.0))
    np.testing.assert_allclose(r[3:], cfg.R_l, rtol=2e-9)  # (taken at R_l (1 + 1e-9))
    theta = np.unwrap(np.arctan2(W2[3:, 0, 1], W2[3:, 0, 0]))
    sense = {"ccw": 1.0, "cw": -1.0, None: -1.0}[orbit]  # flying east north of the estimate: clockwise
    np.testing.assert_allclose(np.diff(theta), sense * cfg.step_length / cfg.R_l, rtol=2e-9)


def test_margins_match_eq53_to_56():
    """g1 = R_h - d, g2 = d - R_l to the estimate; g3 = c_h - s, g4 = s - c_l for each pair i < j."""
    X = np.array([[1500.0, 0.0], [0.0, 2500.0], [-1200.0, -300.0]])
    g = margins(X, np.array([0.0, 0.0]), CFG)
    d = np.hypot(*X.T)
    np.testing.assert_allclose(g["range_high"], 30_000.0 - d)
    np.testing.assert_allclose(g["range_low"], d - 1000.0)
    sep = np.array([np.hypot(*(X[0] - X[1])), np.hypot(*(X[0] - X[2])), np.hypot(*(X[1] - X[2]))])
    np.testing.assert_allclose(g["comm"], 15_000.0 - sep)
    np.testing.assert_allclose(g["collision"], sep - 200.0)


def _brute_force_escape_margin(X, psi, est, cfg, steps=60):
    """Best worst-case margin over all 2^M 'turn at u_max forever' manoeuvres, by flying them."""
    M = len(X)
    best = -np.inf
    for sides in itertools.product([1.0, -1.0], repeat=M):
        P, h, worst = X.copy(), psi.copy(), np.inf
        for _ in range(steps):
            h = h + np.array(sides) * cfg.u_max
            P = P + cfg.step_length * np.stack([np.cos(h), np.sin(h)], -1)
            d = np.hypot(*(P - est).T)
            worst = min(worst, (d - cfg.R_l).min(), (cfg.R_h - d).min())
            for i, j in itertools.combinations(range(M), 2):
                sep = np.hypot(*(P[i] - P[j]))
                worst = min(worst, sep - cfg.c_l, cfg.c_h - sep)
        best = max(best, worst)
    return best


def test_viability_margin_is_a_conservative_closed_form_of_the_escape_manoeuvres():
    """The closed-form viability margin (the oracle's full form) never exceeds the margin found by flying every
    escape, and is close to it; the package's form has its sign."""
    rng = np.random.default_rng(1)
    gaps = []
    for _ in range(60):
        X = rng.uniform(-2500, 2500, (3, 2))
        psi = rng.uniform(-np.pi, np.pi, 3)
        est = rng.uniform(-300, 300, 2)
        v = float(oracle.viability_margin(X, psi, est, CFG))
        brute = _brute_force_escape_margin(X, psi, est, CFG)
        assert (float(viability_margin(X, psi, est, CFG)) > 0) == (v > 0)  # the package's form: the same sign
        assert v <= brute + 1e-6  # conservative: the continuous circles bound the discrete waypoints
        gaps.append(brute - v)
    assert np.median(gaps) < 10.0  # and tight: waypoints sample the circle every 15 deg


def test_viability_of_a_rotating_uaa_on_r_l():
    """Four UAVs orbiting counter-clockwise just outside R_l, 90 deg apart, are viable; two meeting head-on are not.

    (Exactly on R_l the continuous escape circle dips ~3 m inside it between waypoints:
    the closed form is conservative by that much.)"""
    phi = np.arange(4) * np.pi / 2
    X = 1010.0 * np.stack([np.cos(phi), np.sin(phi)], -1)
    assert float(viability_margin(X, phi + np.pi / 2, np.zeros(2), CFG)) > 0
    head_on = np.array([[1000.0, 0.0], [0.0, 1000.0 + 300.0], [-3000.0, 0.0]])
    headings = np.array([np.pi / 2, 0.0, 0.0])  # UAV 0 flies north into UAV 1 flying east, 400 m apart
    assert float(viability_margin(head_on + [[0, 0], [-350, -300], [0, 0]], headings, np.zeros(2), CFG)) < 0


@pytest.mark.parametrize("velocity", [None, (35.0, 35.0)])
@pytest.mark.parametrize("continuation", ["orbit", "project"])
@pytest.mark.parametrize("orbit", ["ccw", None])
def test_horizon_and_objective_match_the_general_forms(continuation, orbit, velocity):
    """The planner's horizon waypoints and barrier objective equal the oracle's general forms, for a static
    emitter and one moving with a known velocity (the horizon then follows it)."""
    cfg = dataclasses.replace(CFG, continuation=continuation, orbit=orbit)
    rng = np.random.default_rng(11)
    X = np.array([[1300.0, 200.0], [-200.0, 1800.0], [-2000.0, -900.0], [600.0, -2400.0]])
    st = _state(positions=X, headings=rng.uniform(-np.pi, np.pi, 4), estimate=(30.0, -20.0))
    st = dataclasses.replace(st, velocity=None if velocity is None else np.array(velocity))
    delta = rng.uniform(-cfg.u_max, cfg.u_max, (200, 4))
    W = horizon_waypoints(delta, st, cfg)
    np.testing.assert_allclose(W, oracle.horizon_waypoints(delta, st, cfg), atol=1e-8)
    np.testing.assert_allclose(W[:, 0], next_positions(delta, st, cfg), atol=1e-8)  # step 1 is the next waypoint
    G_fast = barrier_objective(delta, st, cfg, check_viability=False, corotation=False)[0]
    G_slow = oracle.barrier_G(delta, st, cfg)
    finite = np.isfinite(G_fast)
    assert finite.any()
    np.testing.assert_array_equal(finite, np.isfinite(G_slow))
    np.testing.assert_allclose(G_fast[finite], G_slow[finite], rtol=1e-10)


@pytest.mark.parametrize(("cfg", "r0"), [(CFG, 1200.0), (PAPER, 1120.0)], ids=["default", "paper"])
def test_candidates_scored_from_a_shared_table_match_one_by_one(cfg, r0):
    """The planner scores candidate sets that reuse a few values per UAV (grid, coordinate lines) from one
    per-UAV table of horizons (scoring.Bank): the same G, ln f, margins and feasibility as scoring every
    candidate on its own, and as the oracle's general form (to rounding)."""
    rng = np.random.default_rng(5)
    # UAV 0 r0 from the estimate, flying nearly at it: some of its heading changes cross R_l (+ buffer)
    X = np.array([[30.0 + r0, -20.0], [-200.0, 1800.0], [-2000.0, -900.0], [600.0, -2400.0]])
    headings = np.concatenate([[np.pi - 0.5], rng.uniform(-np.pi, np.pi, 3)])
    st = _state(k=9, positions=X, headings=headings, estimate=(30.0, -20.0), P_pred=np.eye(2) * 400.0)
    scorer = Scorer(st, cfg)
    levels = np.sort(rng.uniform(-cfg.u_max, cfg.u_max, (4, 7)), axis=1)
    bank = scorer.extend(scorer.bank(levels[:, :5]), levels[:, 5:])  # columns 0..6, built in two parts
    cur = rng.integers(0, 7, 4)
    index = coordinate_lines(cur, np.broadcast_to(np.arange(7), (4, 7)), extra=rng.integers(0, 7, 4))
    delta, e = scorer.evaluate_index(index, bank)
    np.testing.assert_array_equal(delta, levels[np.arange(4), index])
    alone = scorer.evaluate(delta)
    assert e.feasible.any() and not e.feasible.all()  # both kinds of candidates are compared
    np.testing.assert_array_equal(e.feasible, alone.feasible)
    for a, b in ((e.G, alone.G), (e.log_f, alone.log_f), (e.violation, alone.violation), (e.points, alone.points)):
        np.testing.assert_allclose(a, b, rtol=1e-13, atol=1e-9)
    buffer, _ = range_buffer(st, cfg)
    general = oracle.barrier_G(delta, st, cfg, buffer=buffer)
    np.testing.assert_array_equal(e.feasible, np.isfinite(general))
    f = e.feasible
    np.testing.assert_allclose(e.G[f], general[f], rtol=1e-10)
    W = oracle.horizon_waypoints(delta, st, cfg)[:, 0]  # the general path's next waypoints (n, M, 2)
    np.testing.assert_allclose(e.points, W[..., 0] + 1j * W[..., 1], atol=1e-9)


def test_batched_viability_matches_one_geometry_at_a_time():
    """The package's viability margin on a batch of candidates has the sign of the oracle's full closed form
    geometry by geometry, and its value where that is <= 0 or nothing is skipped (comm within reach at 9 km)."""
    rng = np.random.default_rng(8)
    for scale in (800.0, 3000.0, 9000.0):
        X = rng.uniform(-scale, scale, (64, 4, 2))
        psi = rng.uniform(-np.pi, np.pi, (64, 4))
        fast, fast_pair = viability_margin(X, psi, np.zeros(2), CFG, per_family=True, buffer=50.0)
        for k in range(64):
            exact = float(oracle.viability_margin(X[k], psi[k], np.zeros(2), CFG, buffer=50.0))
            assert (float(fast[k]) > 0) == (exact > 0)
            if exact <= 0 or scale == 800.0:
                assert float(fast[k]) == pytest.approx(exact, rel=1e-9, abs=1e-9)
            pair = float(oracle.viability_margin(X[k], psi[k], np.zeros(2), CFG, families=("pair",)))
            assert (float(fast_pair[k]) > 0) == (pair > 0)


def test_corotation_rule():
    """Near R_l a UAV must fly with a non-negative counter-clockwise component; one flying clockwise must
    turn toward counter-clockwise at the full rate; outside R_l + orbit_zone, or with orbit=None, anything goes."""
    u = CFG.u_max
    X = np.array([[1100.0, 0.0], [0.0, 1100.0], [-5000.0, 0.0]])
    # UAV 0: tangent counter-clockwise (north), UAV 1: tangent clockwise (east), UAV 2: far, flying west
    st = _state(positions=X, headings=[np.pi / 2, 0.0, np.pi], estimate=(0.0, 0.0))
    steps = np.array([-u, 0.0, u])
    grid = np.array(np.meshgrid(steps, steps, steps, indexing="ij")).reshape(3, -1).T
    ok = corotation_ok(grid, st, CFG)
    # UAV 0 (bearing 0, flying north: counter-clockwise) may turn either way; UAV 1 (bearing 90 deg, flying
    # east: clockwise, s sin(u - beta) = -1) must turn by u_max, either way (both give -cos u_max); UAV 2 is far
    np.testing.assert_array_equal(ok, grid[:, 1] != 0.0)
    np.testing.assert_array_equal(corotation_ok(grid, st, dataclasses.replace(CFG, orbit="cw")), grid[:, 0] != 0.0)
    assert corotation_ok(grid, st, dataclasses.replace(CFG, orbit=None)).all()
    assert corotation_ok(grid, st, dataclasses.replace(CFG, constraints=())).all()  # needs "range_low"


def test_robust_range_margins_use_the_predicted_covariance_along_the_line_of_sight():
    """range_sigma > 0: g2 = |x' - x_hat| - R_l - b_i, b_i = min(k sigma_i, cap), sigma_i along i's line of sight."""
    cfg = dataclasses.replace(CFG, range_sigma=3.0, range_margin_cap=100.0)
    X = np.array([[1200.0, 0.0], [0.0, 1200.0], [-3000.0, 0.0]])
    P = np.diag([20.0**2, 5.0**2])
    st = _state(positions=X, headings=[np.pi / 2, np.pi, -np.pi / 2], estimate=(0.0, 0.0), P_pred=P)
    b, b_max = range_buffer(st, cfg)
    np.testing.assert_allclose(b, [60.0, 15.0, 60.0], rtol=1e-12)
    assert b_max == pytest.approx(60.0)
    assert range_buffer(dataclasses.replace(st, P_pred=np.eye(2) * 1e8), cfg)[1] == 100.0  # capped
    assert not range_buffer(st, PAPER)[0].any()  # off in the paper's planner
    # a next waypoint 1040 m out is feasible nominally but not within a 60 m buffer
    st2 = dataclasses.replace(st, positions=np.array([[1040.0, -150.0], [0.0, 3000.0], [-3000.0, 0.0]]))
    zero = np.zeros(3)
    assert np.isfinite(barrier_objective(zero, st2, PAPER, check_viability=False)[0])
    assert not np.isfinite(barrier_objective(zero, st2, cfg, check_viability=False)[0])


def test_viability_skip_keeps_the_sign_and_the_nonpositive_values():
    """The package's viability margin skips limits no escape circle can reach: the oracle's sign, its value
    where <= 0, and its value everywhere when nothing is skipped."""
    rng = np.random.default_rng(3)
    for _ in range(200):
        scale = rng.choice([800.0, 3000.0, 9000.0])
        X = rng.uniform(-scale, scale, (4, 2))
        psi = rng.uniform(-np.pi, np.pi, 4)
        exact = float(oracle.viability_margin(X, psi, np.zeros(2), CFG))
        fast = float(viability_margin(X, psi, np.zeros(2), CFG))
        assert (exact > 0) == (fast > 0)
        if exact <= 0 or scale == 800.0:  # (at 800 m every limit is within reach: nothing is skipped)
            assert fast == pytest.approx(exact, rel=1e-9, abs=1e-9)
        j, p = viability_margin(X, psi, np.zeros(2), CFG, per_family=True)
        assert (float(j) > 0) == (exact > 0)
        assert (float(p) > 0) == (float(oracle.viability_margin(X, psi, np.zeros(2), CFG, families=("pair",))) > 0)


def test_planner_gradient_matches_complex_step():
    """The planner's central-difference gradient (the L-BFGS-B polish) equals the exact complex-step derivative
    of the oracle's general G."""
    st = _state(k=5, estimate=(250.0, -120.0), P_pred=np.diag([1e6, 4e6]))
    delta = np.array([0.05, -0.1, 0.12, 0.0])
    value, grad = value_and_grad(delta, st, CFG)
    h = 1e-20
    G = oracle.barrier_G(delta + 1j * h * np.eye(4), st, CFG, buffer=range_buffer(st, CFG)[0])
    exact = np.imag(G) / h
    assert value == pytest.approx(float(barrier_objective(delta, st, CFG)[0]), rel=1e-14)
    assert np.real(G) == pytest.approx(value, rel=1e-14)
    np.testing.assert_allclose(grad, exact, rtol=1e-6, atol=1e-8)  # central differences, h = 1e-6 rad


def _rollout_states(M, seed, n=120, every=6, cfg=CFG):
    """Planning states along a planned episode: a drifting estimate error, accumulated information, and
    headings perturbed by up to 3 deg in the sampled copies (off-trajectory states)."""
    rng = np.random.default_rng(seed)
    planner = BarrierPlanner(cfg)
    X = TABLE1_UAV_START[:M].copy()
    H = np.full(M, np.pi / 2)
    P = None
    offset = np.zeros(2)
    states = []
    for k in range(1, n + 1):
        offset = 0.9 * offset + rng.normal(0, 5.0, 2)
        st = _state(k=k, positions=X, headings=H, estimate=offset, P_pred=P)
        if k % every == 0:
            states.append(dataclasses.replace(st, headings=H + rng.uniform(-0.05, 0.05, M)))
        r = planner.plan(st)
        X_next = step_uavs(X, r.headings, CFG.v0, CFG.T)
        J = fim(X_next, np.zeros(2), NOISE)
        P = np.linalg.inv(J) if P is None else posterior_covariance(P, J)
        X, H = X_next, r.headings
    return states


@pytest.mark.parametrize(
    ("M", "levels", "cfg"), [(3, 21, CFG), (4, 11, CFG), (4, 11, PAPER)], ids=["M3", "M4", "M4-paper"]
)
def test_barrier_planner_is_step_optimal(M, levels, cfg):
    """On >= 95% of sampled states the barrier planner's objective is within 1% of the exhaustive grid optimum
    (default: horizon objective; and the paper's one-step objective)."""
    states = _rollout_states(M, seed=M, cfg=cfg) + _rollout_states(M, seed=10 + M, cfg=cfg)
    ratios = []
    for st in states:
        g = GridPlanner(cfg, levels=levels).plan(st)
        if g.status is not PlanStatus.OK:  # no feasible heading set: nothing to certify
            continue
        b = BarrierPlanner(cfg).plan(st)
        assert b.status is PlanStatus.OK
        ratios.append(np.exp(b.log_objective - g.log_objective))
    ratios = np.array(ratios)
    assert len(ratios) >= 0.9 * len(states) and len(ratios) >= 36
    assert np.mean(ratios <= 1.01) >= 0.95


def test_refinement_never_worsens_the_grid_point():
    """With max_iter > 0 the L-BFGS-B refinement returns a point at least as good as the grid's, and stays feasible."""
    refined = BarrierPlanner(dataclasses.replace(CFG, max_iter=30))
    grid_only = BarrierPlanner(CFG)
    improved = 0
    for st in _rollout_states(4, seed=21, n=90, every=5):
        a, b = grid_only.plan(st), refined.plan(st)
        if a.status is not PlanStatus.OK:
            continue
        assert b.log_objective <= a.log_objective + 1e-12
        improved += b.log_objective < a.log_objective - 1e-9
        g = margins(step_uavs(st.positions, b.headings, CFG.v0, CFG.T), st.estimate, CFG)
        assert min(v.min() for v in g.values()) > 0
    assert improved >= 1  # the refinement does act


def test_grid_reference_is_converged():
    """Paper objective: the reference grid (11 levels, M = 4) is within 0.2% of a finer one (15 levels).
    Horizon objective (default): it is only piecewise smooth at the scale of a few degrees (the horizon lines
    meet R_l, the optimum often sits on a wall), so an 11-level grid is itself > 1% above a 15-level one on
    ~1 state in 6; the planner's own search (lines through its best point, and a finer local sweep) must be
    within 1% of the 15-level grid on >= 90% of sampled states."""
    for st in _rollout_states(4, seed=99, n=90, every=30, cfg=PAPER):
        coarse = GridPlanner(PAPER, levels=11).plan(st).log_objective
        fine = GridPlanner(PAPER, levels=15).plan(st).log_objective
        assert coarse - fine <= np.log(1.002)
    ratios = []
    for st in _rollout_states(4, seed=99, n=120, every=15) + _rollout_states(4, seed=7, n=120, every=15):
        g = GridPlanner(CFG, levels=15).plan(st)
        if g.status is PlanStatus.OK:
            ratios.append(np.exp(BarrierPlanner(CFG).plan(st).log_objective - g.log_objective))
    assert len(ratios) >= 12
    assert np.mean(np.array(ratios) <= 1.01) >= 0.9


def test_planner_respects_turn_rate_and_constraints():
    """Whenever it reports OK, the headings change by at most u_max and every margin of the next waypoints is > 0."""
    n_ok = 0
    for st in _rollout_states(4, seed=5, n=120, every=2):
        r = BarrierPlanner(CFG).plan(st)
        assert np.abs(wrap_angle(r.headings - st.headings)).max() <= CFG.u_max + 1e-12
        if r.status is PlanStatus.OK:
            n_ok += 1
            g = margins(step_uavs(st.positions, r.headings, CFG.v0, CFG.T), st.estimate, CFG)
            assert min(v.min() for v in g.values()) > 0
    assert n_ok >= 54


def test_infeasible_state_recovers_without_nan():
    """A state that already violates eq (54) and (56) returns finite, turn-limited, least-violating headings."""
    X = np.array([[600.0, 0.0], [650.0, 50.0], [-2000.0, 100.0], [0.0, -3000.0]])  # UAV 0, 1 inside R_l, 71 m apart
    st = _state(k=10, positions=X, headings=[0.3, 0.2, 0.0, np.pi / 2], P_pred=np.eye(2) * 100.0)
    axis = np.linspace(-CFG.u_max, CFG.u_max, 5)
    grid = np.array(np.meshgrid(*[axis] * 4, indexing="ij")).reshape(4, -1).T
    least = barrier_objective(grid, st, CFG)[2].min()
    for policy in (BarrierPlanner(CFG), GridPlanner(CFG, levels=9)):
        r = policy.plan(st)
        assert r.status is PlanStatus.RECOVERING
        assert np.isfinite(r.headings).all() and np.isfinite(r.log_objective)
        assert np.abs(wrap_angle(r.headings - st.headings)).max() <= CFG.u_max + 1e-12
        violation = barrier_objective(wrap_angle(r.headings - st.headings), st, CFG)[2]
        assert violation <= least + 1e-12  # at least as good as every candidate of a 5-level grid


def test_clip_mode_is_the_papers_step4():
    """turn_handling='clip' optimises freely and clips each heading change to u_max."""
    cfg = dataclasses.replace(CFG, turn_handling="clip")
    st = _state(k=1, estimate=(0.0, 0.0))
    r = BarrierPlanner(cfg).plan(st)
    change = wrap_angle(r.headings - st.headings)
    assert np.abs(change).max() <= cfg.u_max + 1e-12
    assert np.isclose(np.abs(change), cfg.u_max).any()  # at the far-field start the free optimum turns harder


def test_straight_line_policy_pursues_then_loiters():
    """Straight-line: far away, each UAV turns toward the estimate by <= u_max; at R_l it flies tangentially."""
    pol = StraightLinePolicy(CFG)
    st = _state(k=1)
    r = pol.plan(st)
    bearing = np.arctan2(-TABLE1_UAV_START[:, 1], -TABLE1_UAV_START[:, 0])
    change = wrap_angle(r.headings - st.headings)
    np.testing.assert_allclose(np.abs(change), CFG.u_max)  # north-bound, the emitter is ~120 deg away: full turn
    assert np.all(np.sign(change) == np.sign(wrap_angle(bearing - st.headings)))
    # on the circle R_l, heading tangent (counter-clockwise around the estimate): stays put
    X = np.array([[1000.0, 0.0], [0.0, 1000.0], [-1000.0, 0.0]])
    tangent = np.arctan2(X[:, 1], X[:, 0]) + np.pi / 2
    r = pol.plan(_state(positions=X, headings=tangent))
    np.testing.assert_allclose(wrap_angle(r.headings - tangent), 0.0, atol=1e-12)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (dict(v0=0.0), "v0 must be a finite number > 0"),
        (dict(u_max=-0.1), "u_max must be a finite number > 0"),
        (dict(u_max=4.0), "u_max must be <= pi"),
        (dict(R_l=40_000.0), "R_l must be < R_h"),
        (dict(c_l=20_000.0), "c_l must be < c_h"),
        (dict(gamma=-1.0), "gamma must be a finite number >= 0"),
        (dict(turn_handling="soft"), "turn_handling must be 'bounds' or 'clip'"),
        (dict(constraints=("range_low", "altitude")), "constraints must be a subset"),
        (dict(grid_levels=1), "grid_levels must be an integer >= 2"),
        (dict(crlb_steps=-1), "crlb_steps must be an integer >= 0"),
        (dict(horizon=0), "horizon must be an integer >= 1"),
        (dict(horizon_stride=0), "horizon_stride must be an integer >= 1"),
        (dict(continuation="teleport"), "continuation must be 'orbit' or 'project'"),
        (dict(objective="error"), "objective must be 'crlb' or 'posterior'"),
        (dict(orbit="up"), "orbit must be 'ccw', 'cw' or None"),
        (dict(orbit_zone=-1.0), "orbit_zone must be a finite number >= 0"),
        (dict(range_sigma=float("nan")), "range_sigma must be a finite number >= 0"),
        (dict(refine_levels=1), "refine_levels must be 0"),
        (dict(refine_sweeps=0), "refine_sweeps must be an integer >= 1"),
        (dict(gamma="1"), "gamma must be a finite number >= 0; got '1'"),
        (dict(constraints=None), "constraints must be a tuple of names from .* got None"),
        (dict(constraints="comm"), "constraints must be a tuple of names from .* got 'comm'"),
        (dict(viability="yes"), "viability must be True or False; got 'yes'"),
        (dict(variance_term=3), "variance_term must be True or False; got 3"),
        (dict(grid_levels=3.0), "grid_levels must be an integer >= 2; got 3.0"),
    ],
)
def test_bad_planner_config(kwargs, match):
    """Invalid PlannerConfig values raise ValueError naming the field."""
    with pytest.raises(ValueError, match=match):
        PlannerConfig(**kwargs)


def test_config_parts_group_every_field_once():
    """PlannerConfig's fields are exactly those of its five parts (platform, safety, scoring, search, transit),
    each part reading the config's values; the paper preset differs from the default in the documented fields."""
    from tdoa.planner import Platform, Safety, Scoring, Search, Transit

    parts = {"platform": Platform, "safety": Safety, "scoring": Scoring, "search": Search, "transit_rule": Transit}
    names = [f.name for cls in parts.values() for f in dataclasses.fields(cls)]
    assert sorted(names) == sorted(f.name for f in dataclasses.fields(PlannerConfig))
    for attr, cls in parts.items():
        part = getattr(PAPER, attr)
        assert isinstance(part, cls)
        assert all(getattr(part, f.name) == getattr(PAPER, f.name) for f in dataclasses.fields(cls))
    differ = {f.name for f in dataclasses.fields(PlannerConfig) if getattr(CFG, f.name) != getattr(PAPER, f.name)}
    assert differ == {"strategy", "horizon", "objective", "orbit", "range_sigma", "refine_levels"}
    assert CFG.orbit_zone == pytest.approx(2 * CFG.platform.turn_radius)  # None: 2 rho


def test_make_planner_builds_the_configured_strategy():
    """config.strategy selects the planner class (the trajectory planner by default, the barrier planner for
    the paper's preset); an unknown name is refused by the config."""
    from tdoa.planner import TrajectoryPlanner, make_planner

    assert isinstance(make_planner(PlannerConfig()), TrajectoryPlanner)
    assert isinstance(make_planner(PlannerConfig.paper()), BarrierPlanner)
    assert isinstance(make_planner(dataclasses.replace(CFG, strategy="barrier")), BarrierPlanner)
    grid = make_planner(dataclasses.replace(CFG, strategy="grid"))
    assert isinstance(grid, GridPlanner) and grid.config.strategy == "grid"
    with pytest.raises(ValueError, match="strategy must be 'trajectory', 'barrier' or 'grid'"):
        PlannerConfig(strategy="anneal")


@pytest.mark.parametrize("horizon", [1, 3])
def test_planner_without_constraints_is_the_grid_optimum(horizon):
    """constraints=() (§5.1: the turn rate alone): no margin, no wall; the paper's planner returns the best
    point of its 3-level grid, as the exhaustive grid planner does."""
    cfg = PlannerConfig.paper(constraints=(), horizon=horizon)
    st = _state(k=2, estimate=(400.0, -300.0))
    plan = BarrierPlanner(cfg).plan(st)
    grid = GridPlanner(cfg, levels=3).plan(st)
    assert plan.status is grid.status is PlanStatus.OK
    np.testing.assert_allclose(plan.headings, grid.headings, atol=1e-12)
    G, log_f, violation = barrier_objective(np.zeros((2, 4)), st, cfg)
    np.testing.assert_array_equal(G, log_f)  # no barrier term
    np.testing.assert_array_equal(violation, 0.0)


def test_largest_variance_is_the_largest_eigenvalue():
    """constraints.largest_variance of random SPD 2x2 covariances equals numpy's largest eigenvalue (rel 1e-12);
    a non-finite covariance gives a non-finite value (the callers treat it as unknown)."""
    from tdoa.planner.constraints import largest_variance

    rng = np.random.default_rng(3)
    for _ in range(200):
        A = rng.normal(size=(2, 2)) * 10.0 ** rng.uniform(-2, 4)
        P = A @ A.T
        assert largest_variance(P) == pytest.approx(np.linalg.eigvalsh(P)[-1], rel=1e-12)
    assert not np.isfinite(largest_variance(np.array([[np.inf, 0.0], [0.0, 1.0]])))
