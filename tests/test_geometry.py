"""Geometry helpers: the covariance ellipse outline used by the recordings."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2

from tdoa.geometry import CHI2_2DOF_95, covariance_ellipse


def test_chi2_quantile_matches_scipy():
    assert CHI2_2DOF_95 == pytest.approx(chi2.ppf(0.95, 2), rel=1e-12)


@pytest.mark.parametrize("seed", range(5))
def test_outline_lies_on_the_mahalanobis_contour(seed):
    """Every outline point x has (x - m)^T C^-1 (x - m) = k2 (checked with an explicit inverse, not eigh)."""
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(2, 2)) * 10.0 ** rng.uniform(-1, 3)
    C = A @ A.T + 1e-3 * np.eye(2)
    m = rng.normal(size=2) * 1e3
    pts = covariance_ellipse(m, C, k2=3.0, n=64)
    d = pts - m
    q = np.einsum("pi,ij,pj->p", d, np.linalg.inv(C), d)
    np.testing.assert_allclose(q, 3.0, rtol=1e-9)
    np.testing.assert_array_equal(pts[0], pts[-1])  # closed


def test_batch_and_non_finite_entries():
    mean = np.array([[0.0, 0.0], [np.nan, 0.0], [1.0, 2.0]])
    cov = np.stack([np.eye(2), np.eye(2), np.diag([4.0, 0.0])])
    out = covariance_ellipse(mean, cov, n=8)
    assert out.shape == (3, 9, 2)
    assert np.isnan(out[1]).all() and np.isfinite(out[[0, 2]]).all()
    np.testing.assert_allclose(out[2][:, 1], 2.0, atol=1e-12)  # degenerate along y: a segment on y = 2
    np.testing.assert_allclose(np.abs(out[2][:, 0] - 1.0).max(), 2.0 * np.sqrt(CHI2_2DOF_95), rtol=1e-12)


def test_monte_carlo_coverage():
    """About 95% of Gaussian draws fall inside the default outline (polygon test, 20 000 draws: 3 sigma = 0.5%)."""
    from matplotlib.path import Path

    rng = np.random.default_rng(7)
    C = np.array([[400.0, 150.0], [150.0, 100.0]])
    m = np.array([5.0, -3.0])
    outline = covariance_ellipse(m, C, n=720)
    draws = rng.multivariate_normal(m, C, size=20_000)
    inside = Path(outline).contains_points(draws).mean()
    assert abs(inside - 0.95) < 0.005


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"mean": np.zeros(3), "cov": np.eye(2)}, "mean must be"),
        ({"mean": np.zeros(2), "cov": np.eye(2), "k2": -1.0}, "k2 must be"),
        ({"mean": np.zeros(2), "cov": np.eye(2), "n": 2}, "n must be"),
    ],
)
def test_bad_input(kwargs, match):
    with pytest.raises(ValueError, match=match):
        covariance_ellipse(**kwargs)


def test_centroid_aperture_is_numpy_bit_for_bit():
    """The tracker's plain-float centroid and aperture equal numpy's mean and ptp exactly (same sums, same order),
    so using it in place of the numpy calls changes no result."""
    from tdoa.geometry import centroid_aperture

    rng = np.random.default_rng(5)
    for M in (3, 4, 5, 8, 16, 50):
        for _ in range(200):
            s = rng.normal(0.0, 1.0, (M, 2)) * rng.choice([1.0, 1e3, 1e5]) + rng.normal(0.0, 1e4, 2)
            (cx, cy), ap = centroid_aperture(s)
            assert (cx, cy) == tuple(s.mean(axis=0).tolist())
            assert ap == float(np.ptp(s, axis=0).max())


def test_variance_along_is_the_quadratic_form_of_the_direction():
    """variance_along(C, u) = u^T C u against numpy's matrix product, for random SPD C and unit u (1e-12 relative:
    the same three products, summed in another order)."""
    from tdoa.geometry import variance_along

    rng = np.random.default_rng(3)
    for _ in range(50):
        A = rng.normal(size=(2, 2)) * 10.0 ** rng.uniform(-2, 4)
        C = A @ A.T
        t = rng.uniform(-np.pi, np.pi)
        u = np.array([np.cos(t), np.sin(t)])
        assert variance_along(C, *u.tolist()) == pytest.approx(float(u @ C @ u), rel=1e-12, abs=1e-300)
