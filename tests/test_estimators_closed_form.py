"""Closed-form fixes: Chan-Ho two-step WLS (M >= 4), the exact M = 3 solution, rank-deficient step 1."""

from __future__ import annotations

import numpy as np
import pytest

from tdoa import ConstantNoise, DistanceDependentNoise, crlb_trace, simulate_tdoa, tdoa_mean, uaa
from tdoa.estimators.closed_form import localize_closed_form
from tdoa.estimators.ml import localize_ml
from tdoa.estimators.result import Status

NOISE = DistanceDependentNoise.from_sigma0(10.0, 1000.0)
TRI = np.array([[0.0, 0.0], [4000.0, 0.0], [1500.0, 3000.0]])


def _logdet_sigma(s, x, noise):
    from tdoa import tdoa_covariance

    return float(np.linalg.slogdet(tdoa_covariance(s, x, noise))[1])


def test_m3_two_roots_are_ambiguous_and_hint_selects():
    """M = 3 with two valid roots: AMBIGUOUS, both reproduce z, hint picks either, else the smaller det Sigma."""
    e = np.array([-3000.0, -2000.0])  # the other root is near sensor 0, at about (163, 1)
    z = tdoa_mean(TRI, e)
    res = localize_closed_form(z, TRI, NOISE)
    assert res.status is Status.AMBIGUOUS and res.candidates.shape == (2, 2)
    for c in res.candidates:  # both are exact solutions of the range-difference equations
        np.testing.assert_allclose(tdoa_mean(TRI, c), z, rtol=0, atol=1e-6)
        assert np.linalg.norm(localize_closed_form(z, TRI, NOISE, hint=c + 5.0).position - c) <= 1e-9
    assert np.linalg.norm(res.candidates - e, axis=1).min() <= 1e-6
    likelier = min(res.candidates, key=lambda c: _logdet_sigma(TRI, c, NOISE))
    np.testing.assert_array_equal(res.position, likelier)


def test_m3_inside_the_triangle_has_one_root():
    """M = 3, emitter inside the sensor triangle: a single valid root, status OK, exact."""
    e = np.array([1800.0, 1000.0])
    res = localize_closed_form(tdoa_mean(TRI, e), TRI, NOISE)
    assert res.ok and res.candidates.shape == (1, 2)
    np.testing.assert_allclose(res.position, e, atol=1e-6)


def test_m3_impossible_range_differences_are_inconsistent():
    """|r_1 - r_0| can never exceed the baseline |s_1 - s_0| = 4000 m: such z is INCONSISTENT, with a finite fit."""
    res = localize_closed_form(np.array([4500.0, 100.0]), TRI, NOISE)
    assert res.status is Status.INCONSISTENT
    assert np.isfinite(res.position).all()


@pytest.mark.parametrize("M", [4, 5, 6, 8])
def test_equidistant_emitter_where_chan_ho_step_1_cannot_see_rho(M):
    """UAA centre (all z_j = 0, textbook Chan-Ho blind to r_ref): exact when noiseless, within 4 CRLB-sigma noisy."""
    # (CH1) carries no information on r_ref there: step 1 is solved on its line of solutions
    s = uaa(M, 3000.0, theta0=0.3)
    e = np.zeros(2)
    res = localize_closed_form(tdoa_mean(s, e), s, NOISE)
    assert res.ok
    np.testing.assert_allclose(res.position, e, atol=1e-6)
    bound = float(np.sqrt(crlb_trace(s, e, NOISE)))
    for z in simulate_tdoa(s, e, NOISE, rng=np.random.default_rng(M), size=20):
        noisy = localize_closed_form(z, s, NOISE)
        assert noisy.ok and np.linalg.norm(noisy.position - e) <= 4.0 * bound


@pytest.mark.parametrize("ref", range(4))
def test_closed_form_is_asymptotically_ml(ref):
    """At high SNR (sigma0 = 0.1 m) Chan-Ho and ML differ by < 2% of sqrt(tr CRLB) in each of 50 draws."""
    # Both attain the CRLB to first order, so their difference is second order: relative to the
    # bound it shrinks like sigma0 (measured max over 100 draws: 4% at 1 m, 0.4% at 0.1 m).
    s = uaa(4, 3000.0)
    e = np.array([1200.0, -700.0])
    noise = DistanceDependentNoise.from_sigma0(0.1, 1000.0)
    bound = float(np.sqrt(crlb_trace(s, e, noise)))
    for z in simulate_tdoa(s, e, noise, ref=ref, rng=np.random.default_rng(ref), size=50):
        cf = localize_closed_form(z, s, noise, ref=ref)
        ml = localize_ml(z, s, noise, ref=ref, x0=cf.position)
        assert cf.ok and ml.ok
        assert np.linalg.norm(cf.position - ml.position) <= 0.02 * bound


def test_cost_is_the_weighted_residual_at_the_estimate():
    """cost = e^T Sigma(x)^-1 e at the returned position (dense oracle), ~chi-square(M - 1) in size."""
    from tdoa import tdoa_covariance

    s = uaa(5, 2000.0)
    e = np.array([300.0, 200.0])
    z = simulate_tdoa(s, e, ConstantNoise(5.0), rng=np.random.default_rng(3))
    res = localize_closed_form(z, s, ConstantNoise(5.0))
    r = z - tdoa_mean(s, res.position)
    expected = r @ np.linalg.solve(tdoa_covariance(s, res.position, ConstantNoise(5.0)), r)
    assert res.cost == pytest.approx(expected, rel=1e-9)


def test_validated_entry_point_equals_the_public_function():
    """closed_form_fix (validated inputs, for the SDP and the closed loop) gives exactly localize_closed_form's fix."""
    from tdoa.estimators.closed_form import closed_form_fix

    rng = np.random.default_rng(17)
    line = np.stack([np.linspace(-2e3, 2e3, 4), np.zeros(4)], 1)
    for s in (uaa(4, 3000.0), TRI, line, rng.uniform(-3e3, 3e3, (5, 2))):
        for z in simulate_tdoa(s, np.array([700.0, 2500.0]), NOISE, rng=rng, size=4):
            a = localize_closed_form(z, s, NOISE, hint=np.array([0.0, 1000.0]))
            b = closed_form_fix(z, s, NOISE, 0, np.array([0.0, 1000.0]))
            assert a.status is b.status and a.detail == b.detail and a.iterations == b.iterations
            for f in ("position", "covariance", "candidates"):
                np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
            assert a.cost == b.cost or (np.isnan(a.cost) and np.isnan(b.cost))
