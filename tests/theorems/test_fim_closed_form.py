"""The closed-form FIM (tdoa.fim) against an independent complex-step Slepian-Bangs FIM."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from tdoa import ConstantNoise, DistanceDependentNoise, fim, paper_noise
from tests.oracle import numeric_fim, rel_err

# Rounding in the oracle (dense solves of an (M-1)x(M-1) covariance) and in the
# closed form stays near 1e-13 relative; 1e-9 leaves four decades of margin and
# still catches any wrong coefficient (the errata differ at order 1).
RTOL = 1e-9

NOISES = [paper_noise(), DistanceDependentNoise.from_sigma0(1.0, 500.0, snr0_db=20.0), ConstantNoise(7.0)]


@st.composite
def geometries(draw):
    """Random M = 3..8 geometry, sensors at 200 m .. 6 km, some inside and some beyond r0 = 1 km."""
    M = draw(st.integers(3, 8))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    emitter = rng.uniform(-2000.0, 2000.0, 2)
    r = rng.uniform(200.0, 6000.0, M)
    r[0] = rng.uniform(200.0, 950.0)  # at least one sensor inside r0 ...
    r[1] = rng.uniform(1050.0, 6000.0)  # ... and one beyond it
    phi = rng.uniform(0.0, 2.0 * np.pi, M)
    sensors = emitter + r[:, None] * np.stack([np.cos(phi), np.sin(phi)], -1)
    ref = draw(st.integers(0, M - 1))
    return sensors, emitter, ref


@given(geometries(), st.sampled_from(range(len(NOISES))), st.booleans())
def test_closed_form_matches_numeric_fim(geom, noise_idx, variance_term):
    """J1 + J2 (or J1 alone) in closed form equals the numeric Slepian-Bangs FIM to 1e-9 relative."""
    sensors, emitter, ref = geom
    noise = NOISES[noise_idx]
    J = fim(sensors, emitter, noise, ref=ref, variance_term=variance_term)
    J_num = numeric_fim(sensors, emitter, noise, ref=ref, variance_term=variance_term)
    assert rel_err(J, J_num) <= RTOL


@pytest.mark.parametrize("side", [1.0 - 1e-9, 1.0 + 1e-9])
def test_closed_form_either_side_of_r0(side):
    """At r = r0(1 +/- 1e-9) the closed form follows the branch of eq (6) that applies there."""
    noise = paper_noise()
    emitter = np.array([0.0, 0.0])
    sensors = np.array([[1000.0 * side, 0.0], [0.0, 2500.0], [-1800.0, -900.0], [700.0, -2100.0]])
    assert rel_err(fim(sensors, emitter, noise), numeric_fim(sensors, emitter, noise)) <= RTOL


def test_fim_jumps_at_r0():
    """J2 switches on beyond r0: the FIM is discontinuous at r = r0."""
    noise = paper_noise()
    emitter = np.zeros(2)
    base = np.array([[0.0, 2500.0], [-1800.0, -900.0], [700.0, -2100.0]])
    inside = np.vstack([[1000.0 * (1 - 1e-9), 0.0], base])
    outside = np.vstack([[1000.0 * (1 + 1e-9), 0.0], base])
    jump = fim(outside, emitter, noise) - fim(inside, emitter, noise)
    # the new J2 contribution of sensor 0 is of order (2/r0)^2 / 2 = 2e-6 per m^2
    assert abs(jump[0, 0]) > 1e-7
    assert (
        rel_err(fim(outside, emitter, noise, variance_term=False), fim(inside, emitter, noise, variance_term=False))
        < 1e-6
    )


def test_table1_values():
    """tr CRLB at the paper's start: 2.998e7 (J1+J2), 1.703e11 (J1), 1.383e9 m^2 (constant noise)."""
    from tdoa import crlb_trace
    from tdoa.paper import TABLE1_EMITTER, TABLE1_UAV_START

    noise = paper_noise()
    assert crlb_trace(TABLE1_UAV_START, TABLE1_EMITTER, noise) == pytest.approx(2.998e7, rel=5e-4)
    assert crlb_trace(TABLE1_UAV_START, TABLE1_EMITTER, noise, variance_term=False) == pytest.approx(1.703e11, rel=5e-4)
    assert crlb_trace(TABLE1_UAV_START, TABLE1_EMITTER, ConstantNoise(10.0)) == pytest.approx(1.383e9, rel=5e-4)
