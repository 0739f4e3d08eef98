"""Noise models, eq (5)-(6)."""

from __future__ import annotations

import numpy as np
import pytest

from tdoa import ConstantNoise, DistanceDependentNoise, paper_noise


def test_paper_noise_defaults():
    """paper_noise(): sigma0 = 10 m, r0 = 1000 m, SNR0 = 30 dB, a = 1e5 m^2, beta = 1e-4 (docs/math.md)."""
    n = paper_noise()
    assert (n.a, n.snr0_db, n.r0) == (1e5, 30.0, 1000.0)
    assert n.snr0 == pytest.approx(1000.0, rel=1e-15)
    assert n.sigma0 == pytest.approx(10.0, rel=1e-15)
    assert n.beta == pytest.approx(1e-4, rel=1e-15)


def test_eq6_values():
    """sigma^2 = a/SNR0 up to r0 and (a/SNR0) r^2/r0^2 beyond, for arrays and floats alike."""
    n = DistanceDependentNoise(a=2e4, snr0_db=20.0, r0=500.0)  # a/SNR0 = 200 m^2
    r = np.array([1.0, 499.0, 500.0, 500.0 * (1 + 1e-9), 1500.0, 1e5])
    expected = np.where(r > 500.0, 200.0 * r**2 / 500.0**2, 200.0)
    np.testing.assert_allclose(n.variance(r), expected, rtol=1e-15)
    assert [n.variance(float(x)) for x in r] == pytest.approx(list(expected), rel=1e-15)
    assert n.beta == pytest.approx(200.0 / 500.0**2, rel=1e-15)


def test_from_sigma0_round_trip():
    """from_sigma0 builds the model whose standard deviation at r <= r0 is sigma0."""
    n = DistanceDependentNoise.from_sigma0(3.0, 750.0, snr0_db=25.0)
    assert n.sigma0 == pytest.approx(3.0, rel=1e-14)
    assert n.variance(100.0) == pytest.approx(9.0, rel=1e-14)
    assert n.beta == pytest.approx(9.0 / 750.0**2, rel=1e-14)


@pytest.mark.parametrize("r", [200.0, 999.0, 1000.0 * (1 + 1e-9), 1001.0, 5000.0, 31000.0])
def test_dlog_variance_is_the_derivative_of_log_variance(r):
    """d ln sigma^2 / dr equals the complex-step derivative of ln(variance) on either branch."""
    n = paper_noise()
    h = 1e-20 * r
    numeric = np.imag(np.log(n.variance(np.array([r + 1j * h]))))[0] / h
    assert n.dlog_variance(np.array([r]))[0] == pytest.approx(numeric, rel=1e-14, abs=0.0)
    assert n.dlog_variance(r) == pytest.approx(numeric, rel=1e-14, abs=0.0)


def test_constant_noise():
    """ConstantNoise has the same variance everywhere and no range slope (J2 = 0)."""
    n = ConstantNoise(4.0)
    np.testing.assert_array_equal(n.variance(np.array([1.0, 1e4])), [16.0, 16.0])
    assert n.variance(7.0) == 16.0
    assert n.dlog_variance(np.array([1.0])) is None


@pytest.mark.parametrize(
    ("factory", "match"),
    [
        (lambda: ConstantNoise(0.0), "sigma must be a finite number > 0"),
        (lambda: ConstantNoise(-1.0), "sigma must be a finite number > 0"),
        (lambda: ConstantNoise(float("nan")), "sigma must be a finite number > 0"),
        (lambda: ConstantNoise("ten"), "sigma must be a finite number > 0"),
        (lambda: DistanceDependentNoise(a=-1.0, snr0_db=30.0, r0=1000.0), "a must be a finite number > 0"),
        (lambda: DistanceDependentNoise(a=1e5, snr0_db=float("inf"), r0=1000.0), "snr0_db must be a finite number"),
        (lambda: DistanceDependentNoise(a=1e5, snr0_db=30.0, r0=0.0), "r0 must be a finite number > 0"),
        (lambda: DistanceDependentNoise.from_sigma0(0.0, 1000.0), "sigma0 must be a finite number > 0"),
        (lambda: DistanceDependentNoise.from_sigma0(10.0, 1000.0, "loud"), "snr0_db must be a finite number"),
    ],
)
def test_bad_noise_parameters(factory, match):
    """Non-positive or non-finite noise parameters raise ValueError naming the parameter."""
    with pytest.raises(ValueError, match=match):
        factory()
