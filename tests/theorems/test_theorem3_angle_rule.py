"""Theorem 3 (angle rule): at equal ranges a uniform angular array minimises tr CRLB; with J2 iff beta <= M/2,
with J1 alone at every beta."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize

from tdoa import DistanceDependentNoise, crlb_trace, equal_range_min_crlb_trace, uaa
from tdoa.report.theory import eq37_evidence, eq37_verdict, theorem3_evidence, theorem3_verdict
from tests.oracle import equal_range_sensors

R = 2000.0  # common range, beyond r0 so that sigma^2 = beta r^2 and J2 is active
R0 = 1000.0
EMITTER = np.zeros(2)
N_STARTS = 12


def _noise(beta):
    return DistanceDependentNoise.from_sigma0(np.sqrt(beta) * R0, R0)


def _tr(theta, noise, variance_term):
    return crlb_trace(equal_range_sensors(theta, R), EMITTER, noise, variance_term=variance_term)


def _local_optima(M, noise, variance_term, seed):
    """(value, angles) of L-BFGS-B minima of log tr CRLB over the M bearings, from random starts."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(N_STARTS):
        res = minimize(
            lambda th: np.log(_tr(th, noise, variance_term)), rng.uniform(0, 2 * np.pi, M), method="L-BFGS-B"
        )
        out.append((float(np.exp(res.fun)), res.x))
    return out


def _is_uaa(theta, M, tol=1e-4):
    gaps = np.diff(np.sort(np.mod(theta, 2 * np.pi)), append=np.sort(np.mod(theta, 2 * np.pi))[0] + 2 * np.pi)
    return np.allclose(gaps, 2 * np.pi / M, atol=tol)


CASES = [(M, beta, vt) for M in (3, 4, 5, 6) for beta in (1e-4, 0.1, 0.45 * M) for vt in (True, False)]


@pytest.mark.parametrize(("M", "beta", "variance_term"), CASES)
def test_uaa_is_optimal_at_equal_ranges(M, beta, variance_term):
    """For beta <= M/2 no equal-range layout (optimised from many starts, or random) beats the UAA."""
    noise = _noise(beta)
    t_uaa = float(crlb_trace(uaa(M, R), EMITTER, noise, variance_term=variance_term))
    # the corrected eq (30) bound 4/(M eta1) is the UAA's value
    assert t_uaa == pytest.approx(equal_range_min_crlb_trace(M, R, beta, variance_term=variance_term), rel=1e-12)
    optima = _local_optima(M, noise, variance_term, seed=M)
    best = min(v for v, _ in optima)
    assert best >= t_uaa * (1 - 1e-10)
    assert best == pytest.approx(t_uaa, rel=1e-7)  # the optimiser does find the bound
    theta = np.random.default_rng(100 + M).uniform(0, 2 * np.pi, (20_000, M))
    assert _tr(theta, noise, variance_term).min() >= t_uaa * (1 - 1e-12)


@pytest.mark.parametrize("M", [3, 4, 5, 6])
@pytest.mark.parametrize("factor", [1.1, 2.0])
def test_uaa_is_not_optimal_above_beta_m_over_2(M, factor):
    """For beta > M/2 (eta2 < 0) with J2, clustered bearings beat the UAA."""
    noise = _noise(factor * M / 2)
    t_uaa = float(crlb_trace(uaa(M, R), EMITTER, noise))
    best = min(v for v, _ in _local_optima(M, noise, True, seed=7))
    assert best < t_uaa * (1 - 5e-3)
    with pytest.raises(ValueError, match="beta must be <= M/2"):
        equal_range_min_crlb_trace(M, R, factor * M / 2)


@pytest.mark.parametrize("M", [4, 5])
def test_uaa_is_the_unique_optimum_for_m4_m5(M):
    """Eq (37): for M = 4, 5 every layout that attains the optimum is a UAA (up to rotation and order)."""
    noise = _noise(1e-4)
    t_uaa = float(crlb_trace(uaa(M, R), EMITTER, noise))
    at_optimum = [th for v, th in _local_optima(M, noise, True, seed=11) if v <= t_uaa * (1 + 1e-8)]
    assert len(at_optimum) >= N_STARTS // 2
    assert all(_is_uaa(th, M) for th in at_optimum)


def test_m6_has_non_uaa_optima():
    """Eq (37): for M = 6 two interleaved equilateral triangles at any offset tie with the UAA."""
    noise = _noise(1e-4)
    t_uaa = float(crlb_trace(uaa(6, R), EMITTER, noise))
    tri = 2 * np.pi * np.arange(3) / 3
    for offset in (0.2, 0.5, 1.0):
        theta = np.concatenate([tri, tri + offset])
        assert not _is_uaa(theta, 6)
        assert float(_tr(theta, noise, True)) == pytest.approx(t_uaa, rel=1e-12)


@pytest.mark.parametrize("theta0", [0.0, 0.3, 1.234, -2.5])
def test_uaa_bound_does_not_depend_on_theta0(theta0):
    """Eq (37): theta0 is arbitrary, and so is the centre."""
    noise = _noise(1e-4)
    ref = float(crlb_trace(uaa(4, R), EMITTER, noise))
    centre = np.array([350.0, -1200.0])
    assert float(crlb_trace(uaa(4, R, theta0=theta0, center=centre), centre, noise)) == pytest.approx(ref, rel=1e-12)


def test_uaa_value_at_2km():
    """UAA, M = 4, r = 2000 m, beta = 1e-4: tr CRLB = 399.960004 m^2 (400 without J2)."""
    noise = _noise(1e-4)
    assert float(crlb_trace(uaa(4, R), EMITTER, noise)) == pytest.approx(399.960004, abs=1e-6)
    assert float(crlb_trace(uaa(4, R), EMITTER, noise, variance_term=False)) == pytest.approx(400.0, rel=1e-12)


@pytest.mark.parametrize("M", [3, 4, 5, 6])
@pytest.mark.parametrize("factor", [1.1, 2.0, 10.0])
def test_j1_alone_uaa_is_optimal_at_every_beta(M, factor):
    """For J1 alone eta2 = eta1/M > 0 at every beta: above beta = M/2 the UAA still attains 4/(M eta1) and nothing
    (local optima from many starts, 20 000 random layouts) beats it. Theorem 3 fails above M/2 only with J2."""
    beta = factor * M / 2
    noise = _noise(beta)
    t_uaa = float(crlb_trace(uaa(M, R), EMITTER, noise, variance_term=False))
    assert t_uaa == pytest.approx(equal_range_min_crlb_trace(M, R, beta, variance_term=False), rel=1e-12)
    best = min(v for v, _ in _local_optima(M, noise, False, seed=3))
    assert best >= t_uaa * (1 - 1e-10)
    theta = np.random.default_rng(200 + M).uniform(0, 2 * np.pi, (20_000, M))
    assert _tr(theta, noise, False).min() >= t_uaa * (1 - 1e-12)


def test_report_rows_for_theorem3_and_eq37():
    """The report's rows (tdoa.report.theory) reach the verdicts these tests establish."""
    t3 = theorem3_evidence()
    assert t3.numbers["bound_gap"] <= 1e-12 and t3.numbers["random_min_ratio"] >= 1.0
    assert t3.numbers["above_ratio"] < 0.995 and t3.numbers["above_ratio_j1"] >= 1 - 1e-9
    assert theorem3_verdict(t3.numbers) == "holds with correction"
    e37 = eq37_evidence()
    assert e37.numbers["non_uaa_optima"] == 0 and e37.numbers["optima"] >= 6
    assert eq37_verdict(e37.numbers) == "holds with correction"
