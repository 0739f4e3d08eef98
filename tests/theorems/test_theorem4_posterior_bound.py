"""Theorem 4 / eq (43)-(48): the posterior trace bound, its equality conditions and the optimal angles."""

from __future__ import annotations

import numpy as np
import pytest
from filterpy.kalman import update as kf_update
from hypothesis import given
from hypothesis import strategies as st
from scipy.optimize import least_squares, minimize

from tdoa import (
    DistanceDependentNoise,
    double_angle_reach,
    eq46_residuals,
    eq48_targets,
    equal_range_eta,
    fim,
    posterior_covariance,
    posterior_trace_bound,
    printed_eq46_residuals,
    printed_eq48_targets,
    uaa,
)
from tdoa.report.theory import theorem4_evidence, theorem4_verdict
from tests.oracle import equal_range_sensors, rel_err

R = 2000.0
NOISE = DistanceDependentNoise.from_sigma0(10.0, 1000.0)  # beta = 1e-4


@st.composite
def prior_and_fim(draw):
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    A = rng.normal(size=(2, 2)) * 10.0 ** rng.uniform(0, 3)
    P = A @ A.T + 1e-3 * np.eye(2)
    M = int(rng.integers(3, 7))
    emitter = rng.uniform(-500, 500, 2)
    r = rng.uniform(300, 15000, M)
    phi = rng.uniform(0, 2 * np.pi, M)
    sensors = emitter + r[:, None] * np.stack([np.cos(phi), np.sin(phi)], -1)
    return P, fim(sensors, emitter, NOISE)


@given(prior_and_fim())
def test_posterior_matches_information_form_and_kalman_update(case):
    """Eq (43): (P^-1 + J)^-1 equals the dense inverse and filterpy's Kalman update with H = I, R = J^-1."""
    P, J = case
    post = posterior_covariance(P, J)
    assert rel_err(post, np.linalg.inv(np.linalg.inv(P) + J)) <= 1e-8
    _, P_kf = kf_update(np.zeros(2), P, np.zeros(2), np.linalg.inv(J), np.eye(2))
    assert rel_err(post, P_kf) <= 1e-7


@given(prior_and_fim())
def test_posterior_trace_bound_holds(case):
    """Eq (45): tr (P^-1 + J)^-1 >= 4 / tr(P^-1 + J) for any prior and any geometry."""
    P, J = case
    assert np.trace(posterior_covariance(P, J)) >= posterior_trace_bound(P, J) * (1 - 1e-12)


def test_equality_when_p_inverse_plus_j_is_a_multiple_of_identity():
    """Eq (45) holds with equality for P = c I and a UAA (J = lambda I)."""
    J = fim(uaa(4, R), np.zeros(2), NOISE)
    P = 250.0 * np.eye(2)
    assert np.trace(posterior_covariance(P, J)) == pytest.approx(posterior_trace_bound(P, J), rel=1e-12)


def _solve_angles(M, c, s, seed=0):
    """Bearings with sum e^{i theta} = 0 and sum e^{2 i theta} = c + i s (least squares, many starts)."""
    rng = np.random.default_rng(seed)

    def res(th):
        return [np.cos(th).sum(), np.sin(th).sum(), np.cos(2 * th).sum() - c, np.sin(2 * th).sum() - s]

    fits = [least_squares(res, rng.uniform(0, 2 * np.pi, M), xtol=1e-15, ftol=1e-15, gtol=1e-15) for _ in range(20)]
    best = min(fits, key=lambda f: f.cost)
    return best.x, np.sqrt(2 * best.cost)


P_SKEW = np.array([[400.0, 150.0], [150.0, 900.0]])


def test_corrected_eq48_angles_attain_the_bound():
    """Eq (48) corrected: angles with sum sin 2theta = 2 p12/(eta1 det P) make eq (45) an equality (M = 4)."""
    c, s, feasible = eq48_targets(P_SKEW, 4, R, NOISE.beta)
    assert feasible
    theta, resid = _solve_angles(4, c, s)
    assert resid < 1e-12
    J = fim(equal_range_sensors(theta, R), np.zeros(2), NOISE)
    first, second = eq46_residuals(P_SKEW, J)
    scale = 1.0 / np.linalg.det(P_SKEW)
    assert abs(first) < 1e-9 * scale and abs(second) < 1e-9 * scale  # corrected eq (46) holds
    assert np.trace(posterior_covariance(P_SKEW, J)) == pytest.approx(posterior_trace_bound(P_SKEW, J), rel=1e-10)
    # the printed second condition (J11 = 2 p12 / det P) fails at this optimum
    assert abs(printed_eq46_residuals(P_SKEW, J)[1]) > 1e-3 * abs(J[0, 0])


def test_printed_eq48_angles_miss_the_bound():
    """Eq (48) as printed (sum sin 2theta = p12/(eta1 det P)) gives a layout strictly above the bound."""
    eta1, _ = equal_range_eta(4, R, NOISE.beta)
    c, s = printed_eq48_targets(P_SKEW, eta1)
    theta, resid = _solve_angles(4, c, s)
    assert resid < 1e-12
    J = fim(equal_range_sensors(theta, R), np.zeros(2), NOISE)
    assert np.trace(posterior_covariance(P_SKEW, J)) > posterior_trace_bound(P_SKEW, J) * (1 + 1e-6)


def test_m3_attains_the_bound_only_for_isotropic_prior():
    """For M = 3, sum u = 0 forces an equilateral layout, so eq (48) is feasible only if P is a multiple of I."""
    c, s, feasible = eq48_targets(P_SKEW, 3, R, NOISE.beta)
    assert not feasible
    _, resid = _solve_angles(3, c, s)
    assert resid > 1e-3
    c0, s0, feasible0 = eq48_targets(300.0 * np.eye(2), 3, R, NOISE.beta)
    assert feasible0 and c0 == 0.0 and s0 == 0.0


def test_report_row_for_theorem4():
    """The report's Theorem 4 row: eq (45) never violated, equality at P^-1 + J ∝ I, corrected eq (48) attains the
    bound and the printed one misses it, so the verdict is "holds with correction"."""
    ev = theorem4_evidence()
    assert ev.numbers["min_ratio"] >= 1 - 1e-12 and ev.numbers["equality_gap"] <= 1e-12
    assert ev.numbers["corrected_gap"] <= 1e-10 and ev.numbers["printed_gap"] > 1e-6
    assert theorem4_verdict(ev.numbers) == "holds with correction"
    assert theorem4_verdict({**ev.numbers, "min_ratio": 0.99}) == "false"


def _odd_reach_layout(M):
    """m bearings at phi, m at pi - phi and one at -pi/2, sin phi = 1/(2m), M = 2m + 1."""
    m = (M - 1) // 2
    phi = np.arcsin(1.0 / (2 * m))
    return np.concatenate([np.full(m, phi), np.full(m, np.pi - phi), [-np.pi / 2]])


@pytest.mark.parametrize("M", [3, 4, 5, 6, 7, 8, 9])
def test_double_angle_reach_is_attained_and_no_search_exceeds_it(M):
    """``double_angle_reach(M)``: a layout with sum e^{i theta} = 0 reaches it (half and half on a line for even M, the
    odd-M layout of its docstring), and a constrained search from 40 random starts (SLSQP, maximising
    |sum e^{2i theta}| subject to sum e^{i theta} = 0) finds nothing above it and, for M >= 4, its maximum within 1e-6
    of it: the independent check of the odd-M value, which is not proved."""
    reach = double_angle_reach(M)
    theta = _odd_reach_layout(M) if M % 2 else np.repeat([0.0, np.pi], M // 2)
    z = np.exp(1j * theta)
    assert abs(z.sum()) < 1e-12 and abs(np.sum(z**2)) == pytest.approx(reach, abs=1e-12)
    rng = np.random.default_rng(M)
    cons = {"type": "eq", "fun": lambda t: np.array([np.cos(t).sum(), np.sin(t).sum()])}
    found = []
    for _ in range(40):
        res = minimize(lambda t: -np.cos(2 * t).sum(), rng.uniform(0, 2 * np.pi, M), method="SLSQP",
                       constraints=[cons], options={"maxiter": 500, "ftol": 1e-14})  # fmt: skip
        if abs(np.exp(1j * res.x).sum()) < 1e-8:  # a layout with sum u = 0
            found.append(abs(np.exp(2j * res.x).sum()))
    assert len(found) >= 20 and max(found) <= reach + 1e-8
    if M >= 4:
        assert max(found) >= reach - 1e-6


def test_odd_m_eq48_targets_beyond_the_reach_are_infeasible():
    """M = 5, P = diag(400, 100) m^2: |c + i s| = 3.0 lies between the odd-M reach 2.5 and M = 5. eq48_targets says
    infeasible, no layout meets the targets (least squares from 20 starts leaves a residual), and the best equal-range
    posterior misses eq (45). Scaled to 2.4 (P = diag(400, c) with the same eta1), the targets are met exactly."""
    P = np.diag([400.0, 100.0])
    c, s, feasible = eq48_targets(P, 5, R, NOISE.beta)
    assert c == pytest.approx(3.0, rel=1e-3) and s == 0.0 and not feasible
    theta, resid = _solve_angles(5, c, s)
    assert resid > 1e-2
    J = fim(equal_range_sensors(theta, R), np.zeros(2), NOISE)
    assert np.trace(posterior_covariance(P, J)) > posterior_trace_bound(P, J) * (1 + 1e-4)
    eta1, _ = equal_range_eta(5, R, NOISE.beta)
    p22 = 400.0 / (1.0 + 2.4 * eta1 * 400.0)  # (p11 - p22)/(eta1 p11 p22) = 2.4
    c2, s2, feasible2 = eq48_targets(np.diag([400.0, p22]), 5, R, NOISE.beta)
    assert c2 == pytest.approx(2.4, rel=1e-9) and feasible2
    theta2, resid2 = _solve_angles(5, c2, s2)
    assert resid2 < 1e-10
    J2 = fim(equal_range_sensors(theta2, R), np.zeros(2), NOISE)
    P2 = np.diag([400.0, p22])
    assert np.trace(posterior_covariance(P2, J2)) == pytest.approx(posterior_trace_bound(P2, J2), rel=1e-9)
