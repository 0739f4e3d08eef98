"""The far-field fan transit (tdoa.planner.transit): its headings, its hand-over, and what it buys in the loop."""

from __future__ import annotations

import dataclasses
import math
import re

import numpy as np
import pytest

from tdoa.dynamics import wrap_angle
from tdoa.noise import paper_noise
from tdoa.paper import TABLE1_UAV_START
from tdoa.planner import FanTransit, PlannerConfig, PlanningState, PlanResult, PlanStatus, make_planner, margins
from tdoa.planner.trajectory import TrajectoryPlanner
from tdoa.scenario import paper_scenario, replace_planner
from tdoa.simulate import run_episode
from tdoa.track_bound import scenario_track_bound

FAN = PlannerConfig(transit="fan")
BEARING = math.atan2(5200.0, 9800.0)  # from the Table 1 start's centroid to the emitter at the origin


class Recording:
    """A stand-in planner that records the states it is asked about and flies straight on."""

    name = "recording"

    def __init__(self):
        self.states = []

    def plan(self, state):
        self.states.append(state)
        return PlanResult(np.asarray(state.headings, dtype=float), PlanStatus.OK, 0.0, 1, 0.0)


def _state(k=1, positions=TABLE1_UAV_START, headings=None, estimate=(0.0, 0.0), P=None, keep_out=None):
    X = np.array(positions, dtype=float)
    H = np.full(X.shape[0], math.pi / 2) if headings is None else np.asarray(headings, dtype=float)
    P = None if P is None else np.asarray(P, dtype=float)
    return PlanningState(k, X, H, np.asarray(estimate, dtype=float), P, paper_noise(), keep_out=keep_out)


def _range_cov(sigma_r, sigma_t=50.0, bearing=BEARING):
    """A covariance with standard deviation ``sigma_r`` along the bearing and ``sigma_t`` across it."""
    u = np.array([math.cos(bearing), math.sin(bearing)])
    v = np.array([-u[1], u[0]])
    return sigma_r**2 * np.outer(u, u) + sigma_t**2 * np.outer(v, v)


@pytest.mark.parametrize(
    ("field", "value", "expected"),
    [
        ("transit", "spiral", "PlannerConfig.transit must be None or 'fan'; got 'spiral'"),
        ("transit_angle", 0.0, "PlannerConfig.transit_angle must be a finite number > 0; got 0.0"),
        ("transit_angle", math.pi / 2, "PlannerConfig.transit_angle must be < pi/2 rad"),
        ("transit_rtol", 1.0, "PlannerConfig.transit_rtol must be < 1; got 1.0"),
        ("transit_rtol", float("nan"), "PlannerConfig.transit_rtol must be a finite number > 0; got nan"),
    ],
)
def test_bad_transit_settings_name_the_field(field, value, expected):
    with pytest.raises(ValueError, match=re.escape(expected)):
        PlannerConfig(**{field: value})


def test_make_planner_puts_the_fan_in_front_only_when_asked():
    assert isinstance(make_planner(PlannerConfig()), TrajectoryPlanner)
    fan = make_planner(FAN)
    assert isinstance(fan, FanTransit) and isinstance(fan.planner, TrajectoryPlanner)
    with pytest.raises(ValueError, match=r"config\.transit must be 'fan' for FanTransit; got None"):
        FanTransit(PlannerConfig(), Recording())


@pytest.mark.parametrize("M", [3, 4, 5])
def test_the_default_method_flies_the_fan_for_a_static_emitter_only(M):
    """paper_scenario: the suite's method puts the fan in front of its planner for a static emitter; a moving emitter
    (the fan arrives too late there, docs/planner.md) and the paper's preset fly their planner from the first step."""
    assert paper_scenario(M).planner.transit == "fan"
    assert isinstance(make_planner(paper_scenario(M).planner), FanTransit)
    assert paper_scenario(M, emitter="cv").planner.transit is None
    assert paper_scenario(M, preset="paper").planner.transit is None
    assert paper_scenario(M, emitter="cv", preset="paper").planner.transit is None


def test_the_fan_steers_the_outer_pair_off_the_bearing_within_the_turn_limit():
    """The UAVs outermost across the bearing head for bearing -/+ transit_angle, the others for the bearing; every
    heading changes by at most u_max a step, and the targets are reached and then held."""
    inner = Recording()
    fan = FanTransit(FAN, inner)
    X = np.array(TABLE1_UAV_START, dtype=float)
    c = X.mean(axis=0)
    lateral = -(X[:, 0] - c[0]) * math.sin(BEARING) + (X[:, 1] - c[1]) * math.cos(BEARING)
    right, left = int(np.argmin(lateral)), int(np.argmax(lateral))
    target = np.full(4, BEARING)
    target[right] -= FAN.transit_angle
    target[left] += FAN.transit_angle
    H = np.full(4, math.pi / 2)
    for k in range(1, 12):
        res = fan.plan(_state(k, X, H))
        assert res.status is PlanStatus.TRANSIT and math.isnan(res.log_objective)
        assert np.abs(wrap_angle(res.headings - H)).max() <= FAN.u_max * (1 + 1e-12)
        # each heading moves towards its target by u_max, or lands on it
        expected = H + np.clip(wrap_angle(target - H), -FAN.u_max, FAN.u_max)
        np.testing.assert_allclose(wrap_angle(res.headings - expected), 0.0, atol=1e-12)
        H = res.headings
    np.testing.assert_allclose(wrap_angle(H - target), 0.0, atol=1e-12)
    assert not inner.states and not fan.handed_over


def test_it_hands_over_for_good_once_the_range_is_resolved():
    """Hand-over when the predicted sigma along the range drops below transit_rtol of the distance (11.09 km: 333 m
    at 3%), and the planner keeps every later step even if the covariance grows again."""
    inner = Recording()
    fan = FanTransit(FAN, inner)
    rho = math.hypot(9800.0, 5200.0)
    assert fan.plan(_state(2, P=_range_cov(1.01 * FAN.transit_rtol * rho))).status is PlanStatus.TRANSIT
    assert fan.plan(_state(3, P=_range_cov(0.99 * FAN.transit_rtol * rho))).status is PlanStatus.OK
    assert fan.handed_over and len(inner.states) == 1
    assert fan.plan(_state(4, P=_range_cov(5000.0))).status is PlanStatus.OK
    assert len(inner.states) == 2


@pytest.mark.parametrize(
    ("case", "kwargs"),
    [
        # the estimate 1.2 km ahead of the lead UAV: the next waypoints would come within R_l + orbit_zone of it
        ("range_low", dict(estimate=(-9000.0, -4000.0))),
        # a keep-out hypothesis there instead
        ("keep_out", dict(keep_out=np.array([[-9000.0, -4000.0]]))),
        # two UAVs 14 km apart: beyond c_h - 2 orbit_zone
        ("comm", dict(positions=[[-9600.0, -5000.0], [-10000.0, -5000.0], [-10000.0, -5400.0], [4400.0, -5400.0]])),
    ],
)
def test_the_planner_flies_the_steps_where_the_fan_would_leave_it_no_room(case, kwargs):
    """Such a step is the planner's; the transit is not over, and the fan flies the next step that has room."""
    inner = Recording()
    fan = FanTransit(FAN, inner)
    assert fan.plan(_state(**kwargs)).status is PlanStatus.OK
    assert not fan.handed_over and len(inner.states) == 1
    assert fan.plan(_state(2)).status is PlanStatus.TRANSIT and len(inner.states) == 1


M5_START = paper_scenario(5).start_positions  # the Table 1 square and a fifth UAV at its centre, 283 m from each


def test_a_pair_inside_the_collision_buffer_that_the_fan_does_not_close_leaves_it_the_step():
    """From the M = 5 start every corner is 283 m from the centre UAV, inside c_l + v0 T = 350 m; the fan parts the
    outer pair and flies the others parallel, so no pair closes and the step is the fan's."""
    inner = Recording()
    fan = FanTransit(FAN, inner)
    X = M5_START
    res = fan.plan(_state(positions=X, headings=np.full(5, math.pi / 2)))
    assert res.status is PlanStatus.TRANSIT and not inner.states
    X_next = X + FAN.step_length * np.stack([np.cos(res.headings), np.sin(res.headings)], axis=-1)
    now, nxt = margins(X, np.zeros((1, 2)), FAN)["collision"], margins(X_next, np.zeros((1, 2)), FAN)["collision"]
    assert (nxt < FAN.step_length).any() and (nxt >= now - 1e-9).all()


def test_a_pair_the_fan_would_close_inside_the_collision_buffer_is_the_planners_step():
    """The centre UAV heading at a corner 283 m off (turning at most u_max): its next waypoint is closer to that
    corner, inside c_l + v0 T, so the planner flies the step."""
    inner = Recording()
    fan = FanTransit(FAN, inner)
    headings = np.full(5, BEARING)
    headings[4] = math.atan2(-5000.0 + 5200.0, -9600.0 + 9800.0)  # towards UAV 0 at the square's corner
    assert fan.plan(_state(positions=M5_START, headings=headings)).status is PlanStatus.OK
    assert len(inner.states) == 1 and not fan.handed_over


def test_the_fan_lowers_the_track_bound_in_the_loop_at_every_seed():
    """Closed loop, Table 1 start, 60 steps: the track bound at step 41 (every snapshot so far, at the truth) along
    the default method's paths (the fan, then the trajectory planner) against the trajectory planner's from the
    first step, per seed.

    Measured (50 runs at seeds 0-4, tests/transit_study.py): median sqrt tr B_41 186-187 m with the fan against
    334-361 m without, a ratio of about 0.53, the run-to-run spread of each a few per cent. The test asks for a
    median ratio below 0.75 at each of three seeds (6 runs each); every run keeps the pair limits and R_l of the
    true emitter.
    """
    fan = dataclasses.replace(paper_scenario(), n_steps=60)
    assert fan.planner.transit == "fan"  # the default method for a static emitter
    no_fan = replace_planner(fan, transit=None)
    for seed in (0, 1, 2):
        b = {}
        for name, sc in (("no_fan", no_fan), ("fan", fan)):
            out = []
            for run in range(6):
                ep = run_episode(sc, "planned", rng=np.random.default_rng([seed, run]))
                out.append(math.sqrt(scenario_track_bound(sc, ep.uav, ep.truth)[40]))
                g = margins(ep.uav, ep.truth, sc.planner)
                assert (g["range_low"] >= 0).all() and (g["collision"] >= 0).all() and (g["comm"] >= 0).all()
                if name == "fan":  # the planner flies a step where a first fix inside the swarm leaves no room
                    assert (ep.plan_status[:30] == "transit").mean() >= 0.8
            b[name] = np.median(out)
        assert b["fan"] < 0.75 * b["no_fan"], (seed, b)
