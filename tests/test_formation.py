"""The formation-time bound: no turn-limited path beats it, it is tight, and it has the closed forms it must."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from tdoa.dynamics import step_uavs
from tdoa.paper import TABLE1_UAV_START
from tdoa.planner import PlannerConfig
from tdoa.planner.formation import formation_time, steps_to_point

CFG = PlannerConfig()


def _fly(start, heading, deltas, cfg):
    """Waypoints (n, 2) of one UAV flying the heading changes ``deltas (n,)`` from ``start`` (heading flown in)."""
    h = heading + np.cumsum(deltas)
    return start + cfg.step_length * np.cumsum(np.stack([np.cos(h), np.sin(h)], -1), axis=0)


@pytest.mark.parametrize("u_deg", [15.0, 40.0])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_no_discrete_path_reaches_a_point_before_its_bound(seed, u_deg):
    """Every waypoint x_n of random turn-limited paths (uniform, bang-bang and hard-turn-then-straight heading
    changes) has a bound <= n: the bound never exceeds the steps a path actually took."""
    cfg = PlannerConfig(u_max=float(np.deg2rad(u_deg)))
    rng = np.random.default_rng(seed)
    u, n, worst = cfg.u_max, 40, -np.inf
    for kind in range(600):
        start, heading = rng.uniform(-2000, 2000, 2), rng.uniform(-np.pi, np.pi)
        if kind % 3 == 0:
            d = rng.uniform(-u, u, n)
        elif kind % 3 == 1:
            d = u * rng.choice([-1.0, 1.0]) * np.where(rng.random(n) < 0.1, -1.0, 1.0).cumprod()
        else:
            d = np.where(np.arange(n) < rng.integers(0, n), u * rng.choice([-1.0, 1.0]), 0.0)
        X = _fly(start, heading, d, cfg)
        bound = steps_to_point(start, heading, X, cfg)
        worst = max(worst, float((bound - np.arange(1, n + 1)).max()))
    assert worst <= 1e-9


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_bound_is_within_two_steps_of_pure_pursuit(seed):
    """Pure pursuit (turn toward the target by <= u_max per step) passes within L/2 of a target 3-12 km away
    no more than 2 steps after the bound for that target, and at most one step before it (within L/2 is up to
    half a step short of the target itself). Measured: -0.49 to 1.48 steps over these seeds."""
    rng = np.random.default_rng(seed)
    L = CFG.step_length
    gaps = []
    for _ in range(40):
        start, heading = np.zeros(2), rng.uniform(-np.pi, np.pi)
        target = rng.uniform(3000, 12000) * np.array([np.cos(a := rng.uniform(-np.pi, np.pi)), np.sin(a)])
        x, h, k = start.copy(), heading, 0
        while np.hypot(*(x - target)) > L / 2 and k < 200:
            want = np.arctan2(*(target - x)[::-1])
            h = h + np.clip(np.angle(np.exp(1j * (want - h))), -CFG.u_max, CFG.u_max)
            x = x + L * np.array([np.cos(h), np.sin(h)])
            k += 1
        assert k < 200
        gaps.append(k - float(steps_to_point(start, heading, target, CFG)))
    assert min(gaps) >= -1.0 and max(gaps) <= 2.0


@pytest.mark.parametrize("M", [3, 4, 6])
@pytest.mark.parametrize("m", [0, 10, 25])
def test_closed_form_for_a_uaa_flying_straight_in(M, m):
    """A UAA at R_l + m v0 T, every UAV heading straight at the emitter, reaches R_l in exactly m steps (m = 0:
    the UAA on R_l, flying tangentially, is formed already); any rotation and emitter position."""
    phi = 2 * np.pi * np.arange(M) / M + 0.37
    emitter = np.array([300.0, -200.0])
    X = emitter + (CFG.R_l + m * CFG.step_length) * np.stack([np.cos(phi), np.sin(phi)], -1)
    headings = phi + (np.pi if m else np.pi / 2)
    b = formation_time(X, headings, emitter, CFG)
    assert b.steps == m and b.seconds == m * CFG.T
    np.testing.assert_allclose(b.uav_steps, m, atol=1e-6)
    if m == 0:  # (the relaxation cannot tell points within one step's corner cut apart: any nearby slot is 0)
        return
    # flown straight in, the UAVs are on their slots at step m
    X_m = step_uavs(X, headings, m * CFG.v0, CFG.T)
    angle = b.rotation + 2 * np.pi * b.assignment / M
    slots = emitter + CFG.R_l * np.stack([np.cos(angle), np.sin(angle)], -1)
    np.testing.assert_allclose(X_m, slots, atol=1e-3)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_bound_is_the_min_over_rotations_and_assignments(seed):
    """The bound equals an exhaustive search: every permutation of slots on a fine grid of rotations (for the
    Table 1 start and random swarms, M = 3..5)."""
    rng = np.random.default_rng(seed)
    cases = [(TABLE1_UAV_START, np.full(4, np.pi / 2))] if seed == 0 else []
    for M in (3, 4, 5):
        cases.append((rng.uniform(-6000, 6000, (M, 2)), rng.uniform(-np.pi, np.pi, M)))
    for X, headings in cases:
        M = len(X)
        b = formation_time(X, headings, np.zeros(2), CFG)
        value = float(b.uav_steps.max())
        assert b.steps == int(np.ceil(value - 1e-6))
        theta = np.linspace(0, 2 * np.pi / M, 2001)[:, None] + 2 * np.pi * np.arange(M) / M  # (n, M slots)
        pts = CFG.R_l * np.stack([np.cos(theta), np.sin(theta)], -1)
        c = steps_to_point(X[:, None, None], headings[:, None, None], pts[None], CFG)  # (M, n, M)
        brute = min(c[np.arange(M), :, list(p)].max(axis=0).min() for p in itertools.permutations(range(M)))
        assert value <= brute + 1e-9  # never above any sampled rotation and assignment
        assert value >= brute - 0.05  # and the grid's 1/2000 of the spacing is within 0.05 steps of it


def test_table1_bound_exceeds_the_straight_distance():
    """At the Table 1 start the bound is at least the straight flight of the UAV farthest from its nearest
    point of R_l, less the step already flown in."""
    b = formation_time(TABLE1_UAV_START, np.full(4, np.pi / 2), np.zeros(2), CFG)
    far = (np.hypot(*TABLE1_UAV_START.T).max() - CFG.R_l) / CFG.step_length
    assert b.steps >= far - 1


@pytest.mark.parametrize(
    ("args", "match"),
    [
        ((np.zeros((1, 2)), np.zeros(1), np.zeros(2)), "positions must be a finite"),
        ((np.zeros((3, 3)), np.zeros(3), np.zeros(2)), "positions must be a finite"),
        ((np.ones((3, 2)), np.zeros(2), np.zeros(2)), "headings must be a finite array of shape"),
        ((np.ones((3, 2)), np.zeros(3), np.array([np.nan, 0.0])), "emitter must be a finite"),
    ],
)
def test_bad_input(args, match):
    """Malformed inputs raise ValueError naming the parameter."""
    with pytest.raises(ValueError, match=match):
        formation_time(*args, CFG)
