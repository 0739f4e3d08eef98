"""The compiled likelihood grid against an independent form: scipy's Gaussian log-density of the TDOA vector."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.stats

from tdoa.estimators.likelihood import likelihood_terms_grid, neg_log_likelihood_grid
from tdoa.noise import ConstantNoise, DistanceDependentNoise, paper_noise, variance_law

NOISES = [paper_noise(), DistanceDependentNoise.from_sigma0(3.0, 1500.0, 20.0), ConstantNoise(7.0)]


def _dense(sensors, noise, ref, x, y):
    """``(T r, T diag(sigma^2(r)) T^T)`` at the emitter ``(x, y)``, built densely (no shared code with the engine)."""
    M = sensors.shape[0]
    T = np.delete(np.eye(M), ref, axis=0)
    T[:, ref] = -1.0
    r = np.hypot(x - sensors[:, 0], y - sensors[:, 1])
    if isinstance(noise, ConstantNoise):
        var = np.full(M, noise.sigma**2)
    else:
        var = noise.a / 10.0 ** (noise.snr0_db / 10.0) * np.maximum(1.0, r / noise.r0) ** 2
    return T @ r, T @ np.diag(var) @ T.T


def _reference(z, sensors, noise, ref, x, y):
    """-log N(z; T r, T diag(sigma^2(r)) T^T) - (M-1)/2 log 2 pi."""
    mean, cov = _dense(sensors, noise, ref, x, y)
    logpdf = scipy.stats.multivariate_normal(mean=mean, cov=cov).logpdf(z)
    return -logpdf - 0.5 * len(z) * math.log(2.0 * math.pi)


def _reference_residual(z, sensors, noise, ref, x, y):
    """e^T Sigma^-1 e with the dense Sigma (a linear solve, not the engine's matrix-determinant-lemma sums)."""
    mean, cov = _dense(sensors, noise, ref, x, y)
    e = z - mean
    return float(e @ np.linalg.solve(cov, e))


@pytest.mark.parametrize("noise", NOISES, ids=["paper", "dd_1500", "constant"])
@pytest.mark.parametrize("seed", range(3))
def test_grid_equals_the_gaussian_log_density(noise, seed):
    """l on a batch of points (near, inside r0, far: 30 km) equals scipy's multivariate normal to 1e-10 relative."""
    rng = np.random.default_rng(seed)
    M = int(rng.integers(3, 8))
    sensors = rng.uniform(-2000.0, 2000.0, (M, 2))
    ref = int(rng.integers(M))
    emitter = rng.uniform(-15000.0, 15000.0, 2)
    r = np.hypot(*(emitter - sensors).T)
    z = np.delete(r - r[ref], ref) + rng.normal(0.0, 20.0, M - 1)
    rho = np.geomspace(10.0, 30000.0, 15)[:, None]
    th = rng.uniform(0.0, 2.0 * math.pi, 9)
    x, y = rho * np.cos(th), rho * np.sin(th)  # (15, 9)
    got = neg_log_likelihood_grid(z, sensors, noise, ref, x, y)
    assert got.shape == x.shape
    want = np.vectorize(lambda a, b: _reference(z, sensors, noise, ref, a, b))(x, y)
    np.testing.assert_allclose(got, want, rtol=1e-10, atol=0.0)
    f, q = likelihood_terms_grid(z, sensors, noise, ref, x, y)
    np.testing.assert_array_equal(f, got)
    want_q = np.vectorize(lambda a, b: _reference_residual(z, sensors, noise, ref, a, b))(x, y)
    np.testing.assert_allclose(q, want_q, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("seed", range(3))
def test_residual_at_the_truth_is_chi_square_with_m_minus_1_dof(seed):
    """The goodness-of-fit statistic behind the threshold test: at the true emitter (Table 1 start, 11 km, and a
    near emitter) e^T Sigma^-1 e exceeds the chi2_{M-1} 95% point in 5% of 4000 snapshots, within 4 binomial
    standard deviations (4 x 0.0034)."""
    from tdoa import simulate_tdoa
    from tdoa.paper import TABLE1_EMITTER, TABLE1_UAV_START

    sensors = np.array(TABLE1_UAV_START)
    for emitter in (np.array(TABLE1_EMITTER), sensors.mean(axis=0) + [700.0, -300.0]):
        Z = simulate_tdoa(sensors, emitter, paper_noise(), rng=np.random.default_rng(seed), size=4000)
        q = np.array([likelihood_terms_grid(z, sensors, paper_noise(), 0, *emitter)[1] for z in Z])
        rate = float(np.mean(q > scipy.stats.chi2.ppf(0.95, len(sensors) - 1)))
        assert abs(rate - 0.05) <= 4.0 * math.sqrt(0.05 * 0.95 / len(Z))


def test_grid_on_a_sensor_is_infinite_and_shapes_broadcast():
    """+inf at a sensor; a scalar y broadcasts against an x array; a 0-d input gives a 0-d output."""
    s = np.array([[0.0, 0.0], [1000.0, 0.0], [0.0, 1000.0], [-800.0, -300.0]])
    z = np.array([10.0, -20.0, 5.0])
    f = neg_log_likelihood_grid(z, s, paper_noise(), 1, s[:, 0], s[:, 1])
    assert np.isinf(f).all() and (f > 0).all()
    g = neg_log_likelihood_grid(z, s, paper_noise(), 1, np.array([100.0, 200.0]), 50.0)
    assert g.shape == (2,) and np.isfinite(g).all()
    assert neg_log_likelihood_grid(z, s, paper_noise(), 1, np.float64(100.0), np.float64(50.0)).shape == ()


def test_variance_law_matches_the_models_and_refuses_others():
    """variance_law reproduces each model's sigma^2(r) on both sides of r0; another model is a ValueError."""
    r = np.array([10.0, 999.0, 1000.0, 1001.0, 25000.0])
    for noise in NOISES:
        var0, beta, r0 = variance_law(noise)
        law = np.where(r > r0, beta * r * r, var0)
        np.testing.assert_allclose(law, noise.variance(r), rtol=1e-14)

    class Other:
        def variance(self, r):
            return r * 0 + 1.0

        def dlog_variance(self, r):
            return None

    with pytest.raises(ValueError, match="noise"):
        variance_law(Other())
