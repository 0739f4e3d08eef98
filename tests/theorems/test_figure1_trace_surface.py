"""Figure 1: Tr J for M = 3 over the angle separations (A, B)."""

from __future__ import annotations

import numpy as np

from tdoa import DistanceDependentNoise, equal_range_trace_fim, fim
from tdoa.report.theory import fig1_surface, figure1_evidence, figure1_verdict
from tests.oracle import equal_range_sensors

R = 2000.0
NOISE = DistanceDependentNoise.from_sigma0(10.0, 1000.0)  # beta = 1e-4
DEG = np.pi / 180.0


def _surface(convention):
    """Tr J on a 1-degree grid over A + B <= 10.0 deg; NaN outside the domain."""
    a, b = np.meshgrid(np.arange(361.0), np.arange(361.0), indexing="ij")
    if convention == "B = theta3 - theta2":
        theta = np.stack([np.zeros_like(a), a, a + b], -1) * DEG
    else:  # as printed: B = theta3 - theta1
        theta = np.stack([np.zeros_like(a), a, b], -1) * DEG
    J = fim(equal_range_sensors(theta, R), np.zeros(2), NOISE)
    tr = J[..., 0, 0] + J[..., 1, 1]
    # The corrected closed form of eq (35) agrees with the general FIM everywhere. Where
    # all bearings coincide M eta1 - eta2 |sum u|^2 cancels by ~1e4 (eta1 ~ M eta2), so
    # the closed form loses four digits there: 1e-10 covers it.
    np.testing.assert_allclose(tr, equal_range_trace_fim(theta, R, NOISE.beta), rtol=1e-10)
    return a, b, np.where(a + b <= 360.0, tr, np.nan)


def _near_max(a, b, tr):
    top = np.nanmax(tr)
    near = tr >= top - 1e-3 * (top - np.nanmin(tr))  # the top 0.1% of the range: peaks are ~7 deg wide
    return np.stack([a[near], b[near]], -1)


def test_unique_maximum_at_120_120_with_b_from_theta2():
    """With B = theta3 - theta2 (which fits A + B <= 2 pi) the unique maximum is A = B = 120 deg."""
    a, b, tr = _surface("B = theta3 - theta2")
    assert np.nanargmax(tr) == np.ravel_multi_index((120, 120), tr.shape)
    pts = _near_max(a, b, tr)
    assert np.all(np.hypot(pts[:, 0] - 120, pts[:, 1] - 120) <= 10.0)


def test_two_maxima_with_b_from_theta1_as_printed():
    """With B = theta3 - theta1 as printed, the maximum is at (120, 240) and (240, 120): not unique."""
    a, b, tr = _surface("B = theta3 - theta1")
    assert tr[120, 240] == np.nanmax(tr)
    assert tr[240, 120] == np.nanmax(tr)
    assert tr[120, 120] < np.nanmax(tr)
    pts = _near_max(a, b, tr)
    near_first = np.hypot(pts[:, 0] - 120, pts[:, 1] - 240) <= 10.0
    near_second = np.hypot(pts[:, 0] - 240, pts[:, 1] - 120) <= 10.0
    assert near_first.any() and near_second.any()
    assert np.all(near_first | near_second)


def test_report_row_uses_the_same_surfaces():
    """The report's Figure 1 row (tdoa.report.theory.fig1_surface) evaluates these surfaces and finds these maxima."""
    for convention, theirs in (("B = theta3 - theta2", "theta3-theta2"), ("B = theta3 - theta1", "theta3-theta1")):
        _, _, ours = _surface(convention)
        _, _, row = fig1_surface(theirs)
        np.testing.assert_allclose(row, ours, rtol=1e-12)
    ev = figure1_evidence()
    assert ev.numbers == {"printed_unique_120": 0.0, "corrected_unique_120": 1.0}
    assert figure1_verdict(ev.numbers) == "holds with correction"
