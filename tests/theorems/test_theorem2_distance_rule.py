"""Theorem 2 (distance rule): true for J1 alone, false in general for J1 + J2."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from tdoa import ConstantNoise, DistanceDependentNoise, crlb_trace, fim, paper_noise
from tdoa.paper import TABLE1_EMITTER, TABLE1_UAV_START
from tdoa.report.theory import move_uav4, theorem2_evidence, theorem2_verdict

NOISES = [paper_noise(), DistanceDependentNoise.from_sigma0(3.0, 300.0), ConstantNoise(10.0)]


@st.composite
def shrink_cases(draw):
    M = draw(st.integers(3, 8))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    emitter = rng.uniform(-1000.0, 1000.0, 2)
    r = rng.uniform(200.0, 20000.0, M)
    phi = rng.uniform(0.0, 2.0 * np.pi, M)
    u = np.stack([np.cos(phi), np.sin(phi)], -1)
    i = int(rng.integers(M))
    factor = draw(st.floats(0.01, 1.0))
    before = emitter + r[:, None] * u
    after = before.copy()
    after[i] = emitter + factor * r[i] * u[i]
    return before, after, emitter


@given(shrink_cases(), st.sampled_from(range(len(NOISES))))
def test_shrinking_a_range_never_increases_j1_crlb(case, noise_idx):
    """With J1 alone, moving one sensor toward the emitter at a fixed bearing never increases tr CRLB."""
    before, after, emitter = case
    noise = NOISES[noise_idx]
    J_before = fim(before, emitter, noise, variance_term=False)
    J_after = fim(after, emitter, noise, variance_term=False)
    # J1 is Loewner-monotone in each weight w_i = 1/sigma_i^2: the difference is PSD ...
    scale = np.abs(J_after).max()
    assert np.linalg.eigvalsh(J_after - J_before).min() >= -1e-12 * scale
    # ... so its inverse, and the trace of the inverse, can only shrink.
    t_before = crlb_trace(before, emitter, noise, variance_term=False)
    t_after = crlb_trace(after, emitter, noise, variance_term=False)
    assert t_after <= t_before * (1.0 + 1e-10)


def test_counterexample_at_paper_start_geometry():
    """With J1 + J2, flying UAV4 alone from 3060 m to r0(1+1e-9) raises tr CRLB from 1.862e7 to 2.086e7 m^2;
    the report's Theorem 2 row (tdoa.report.theory) computes the same move and calls the theorem false."""
    noise = paper_noise()
    far = crlb_trace(move_uav4(3060.0), TABLE1_EMITTER, noise)
    near = crlb_trace(move_uav4(1000.0 * (1 + 1e-9)), TABLE1_EMITTER, noise)
    assert far == pytest.approx(1.862e7, rel=5e-4)
    assert near == pytest.approx(2.086e7, rel=5e-4)
    assert near > 1.10 * far  # +12%: the printed theorem is false for the paper's own model
    # The same move with J1 alone obeys the distance rule.
    assert crlb_trace(move_uav4(1000.0 * (1 + 1e-9)), TABLE1_EMITTER, noise, variance_term=False) < crlb_trace(
        move_uav4(3060.0), TABLE1_EMITTER, noise, variance_term=False
    )
    ev = theorem2_evidence()
    assert ev.numbers["change"] == pytest.approx(near / far - 1, rel=1e-12)
    assert ev.numbers["change_j1"] < 0 and ev.numbers["share_j1"] == 0.0  # J1: no random shrink raises the bound
    assert theorem2_verdict(ev.numbers) == "false"
    assert theorem2_verdict({**ev.numbers, "change": -0.12}) == "holds"


def test_j1_plus_j2_crlb_along_the_ray_has_an_interior_minimum():
    """Along UAV4's bearing, tr CRLB (J1+J2) is minimal near 3.07 km, not at the closest range r0."""
    noise = paper_noise()
    r = np.linspace(1000.0 * (1 + 1e-9), 11000.0, 10001)
    sensors = np.broadcast_to(TABLE1_UAV_START, (r.size, 4, 2)).copy()
    sensors[:, 3] = r[:, None] * TABLE1_UAV_START[3] / np.linalg.norm(TABLE1_UAV_START[3])
    t = crlb_trace(sensors, TABLE1_EMITTER, noise)
    r_best = r[np.argmin(t)]
    assert 2900.0 < r_best < 3250.0
    assert t[0] > t.min() * 1.10
