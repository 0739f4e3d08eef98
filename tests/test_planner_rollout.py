"""The rollout kernels' exactness devices (tdoa.planner.rollout, tdoa.planner.cost): the fmod-free angle wrap, the
floor of the step cost and the pruning of plans that provably cost more than the cheapest one."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tdoa import ConstantNoise, DistanceDependentNoise, paper_noise
from tdoa.noise import variance_law
from tdoa.planner import PlannerConfig
from tdoa.planner.cost import step_cost, step_cost_floor, step_fim_trace
from tdoa.planner.rollout import rollout_plans, wrap_pi

from .planner_pin import load

CFG = PlannerConfig()


def test_wrap_pi_is_python_modulo_bit_for_bit():
    """The kernels' wrap equals ``(a + pi) % (2 pi) - pi`` exactly: at the branch edges (multiples of pi and
    their neighbouring floats), at zero, far out and over a dense random sweep of [-6 pi, 6 pi]."""
    edges = [k * math.pi for k in range(-6, 7)] + [k * 2.0 * math.pi - math.pi for k in range(-3, 4)]
    edges += [np.nextafter(e, s) for e in list(edges) for s in (-np.inf, np.inf)]
    values = edges + [0.0, -0.0, 1e-300, -1e-300, 1e-17, -1e-17, 1e6, -1e6, 1e300, math.inf, math.nan]
    values += np.random.default_rng(0).uniform(-6 * math.pi, 6 * math.pi, 20000).tolist()
    for a in values:
        want = (a + math.pi) % (2.0 * math.pi) - math.pi
        got = wrap_pi(a)
        same = got == want and math.copysign(1.0, got) == math.copysign(1.0, want)
        assert same or (math.isnan(want) and math.isnan(got)), a


@pytest.mark.parametrize("variance_term", [True, False])
@pytest.mark.parametrize(
    "noise, R_lo",
    [
        (paper_noise(), 1000.0),
        (paper_noise(), 3000.0),
        (ConstantNoise(10.0), 500.0),
        (DistanceDependentNoise(a=1.0e5, snr0_db=30.0, r0=2000.0), 800.0),
    ],
)
def test_step_cost_floor_bounds_every_step_cost_outside_r_lo(noise, R_lo, variance_term):
    """No swarm with every UAV at least R_lo from the emitter has a step cost below step_cost_floor: random
    layouts, layouts on the circle R_lo (a UAA, the optimum, comes closest) and clustered ones."""
    var0, beta, r0 = variance_law(noise)
    dd = beta > 0.0
    rng = np.random.default_rng(5)
    for M in (3, 4, 5):
        a = 2 * np.pi * np.arange(M) / M
        limit = step_fim_trace(1.2 * R_lo * np.cos(a), 1.2 * R_lo * np.sin(a), var0, r0, dd, variance_term)
        floor = step_cost_floor(M, R_lo, var0, r0, dd, variance_term, limit, 10.0, 0.2)
        assert floor > 0.0  # the bound is useful: it admits pruning here
        layouts = [R_lo * np.exp(1j * (a + rng.uniform(0, 2 * np.pi))) for _ in range(50)]  # UAAs on R_lo
        layouts += [R_lo * rng.uniform(1.0, 3.0, M) * np.exp(1j * rng.uniform(0, 2 * np.pi, M)) for _ in range(500)]
        layouts += [R_lo * np.exp(1j * (0.3 + 0.1 * rng.standard_normal(M))) for _ in range(50)]
        for z in layouts:
            ratio = step_fim_trace(z.real.copy(), z.imag.copy(), var0, r0, dd, variance_term) / limit
            assert step_cost(ratio, 10.0, 0.2) >= floor


def _rollout(state, params, prune):
    """The rollout of guidance plans (no prefix) from a pinned state, the Table 1 limits about its estimate."""
    N, M, H = params.shape[0], state.positions.shape[0], 80
    var0, _, r0 = variance_law(state.noise)
    R_lo, R_star = CFG.R_l, CFG.R_l + 10.0
    a = 2 * np.pi * np.arange(M) / M
    limit = step_fim_trace(R_star * np.cos(a), R_star * np.sin(a), var0, r0, True, True)
    out = np.full((N, H, M), np.nan), np.empty(N), np.empty((N, 3)), np.empty((N, M, 3)), np.empty(N)
    rollout_plans(
        state.positions, state.headings, state.estimate, np.zeros(2), np.zeros((0, 2)), params,
        np.zeros((N, H, M)), np.zeros(N, dtype=np.int64),
        np.array([R_lo, CFG.R_h, CFG.c_l, CFG.c_h, CFG.u_max, R_star]),
        np.array([CFG.step_length, CFG.turn_radius, 500.0, 10.0, 0.2, 0.75]),
        np.array([var0, r0, 1.0, 1.0, limit]), *out, False, prune,
    )  # fmt: skip
    return out


def test_pruning_keeps_the_cheapest_plan_and_abandons_only_costlier_ones():
    """With ``prune`` every plan flown whole has exactly the outputs of the rollout without pruning (the cheapest
    among them), and every abandoned plan (cost NaN) costs strictly more than the cheapest, over 30 closed-loop
    states of the pin with 16 random candidates each; some plans are abandoned."""
    states, _ = load()
    rng = np.random.default_rng(2)
    n_abandoned = n_chosen = 0
    for state in states[5::15]:
        M = state.positions.shape[0]
        params = np.column_stack([rng.uniform(-1.2, 1.2, (16, M)), rng.uniform(200.0, 1200.0, 16)])
        whole, pruned = _rollout(state, params, False), _rollout(state, params, True)
        abandoned = np.isnan(pruned[1])
        for a, b in zip(whole, pruned, strict=True):
            np.testing.assert_array_equal(a[~abandoned], b[~abandoned])
        n_abandoned += abandoned.sum()
        if abandoned.any():
            assert (whole[1][abandoned] > whole[1].min()).all()
            assert np.argmin(whole[1]) == np.nanargmin(pruned[1])
            n_chosen += 1
    assert n_abandoned >= 30 and n_chosen >= 10
