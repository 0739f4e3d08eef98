"""The Bayes estimator of the lost-track rule (:mod:`tests.lost_study`): the disc of largest posterior mass, checked
against closed forms of the Gaussian's disc mass and against a bimodal density whose mean lies in neither mode."""

from __future__ import annotations

import math

import numpy as np
import pytest

from .lost_study import best_disc


def _grid(half: float, n: int):
    g = np.linspace(-half, half, n)
    return g, g, *np.meshgrid(g, g)


@pytest.mark.parametrize(("sigma", "radius"), [(100.0, 200.0), (190.0, 200.0), (400.0, 200.0)])
def test_best_disc_of_an_isotropic_gaussian_is_at_its_mean_with_its_closed_form_mass(sigma, radius):
    """An isotropic Gaussian's disc of radius r about its mean holds 1 - exp(-r^2 / 2 sigma^2), the most of any disc.
    On a 5 m grid the disc's indicator has ~ 2 pi r / h boundary cells, each off by up to half its area, so its area
    is within about 0.5 % (measured here: at most 0.03 %)."""
    mu = np.array([37.0, -12.0])
    gx, gy, X, Y = _grid(2000.0, 801)
    p = np.exp(-((X - mu[0]) ** 2 + (Y - mu[1]) ** 2) / (2.0 * sigma**2))
    centre, mass = best_disc(gx, gy, p, radius)
    h = gx[1] - gx[0]
    assert np.abs(centre - mu).max() <= h  # the grid point nearest the mean
    assert mass == pytest.approx(1.0 - math.exp(-(radius**2) / (2.0 * sigma**2)), rel=5e-3)


def test_best_disc_of_a_bimodal_density_sits_on_the_heavier_mode_not_the_mean():
    """0.6 N(a, 80^2 I) + 0.4 N(b, 80^2 I), 1.5 km apart: the mean is 600 m from a, the best 200 m disc is at a and
    holds 0.6 (1 - exp(-200^2 / 2 80^2)) of the mass."""
    a, b = np.array([-900.0, 0.0]), np.array([600.0, 0.0])
    gx, gy, X, Y = _grid(2000.0, 801)
    p = 0.6 * np.exp(-((X - a[0]) ** 2 + (Y - a[1]) ** 2) / (2 * 80.0**2))
    p += 0.4 * np.exp(-((X - b[0]) ** 2 + (Y - b[1]) ** 2) / (2 * 80.0**2))
    centre, mass = best_disc(gx, gy, p, 200.0)
    assert np.abs(centre - a).max() <= gx[1] - gx[0]
    assert mass == pytest.approx(0.6 * (1.0 - math.exp(-(200.0**2) / (2 * 80.0**2))), rel=5e-3)
