"""Theorem 1: the choice of reference sensor (indeed of difference basis) does not change the CRLB."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from tdoa import ConstantNoise, DistanceDependentNoise, crlb, difference_matrix, fim
from tdoa.report.theory import reference_fim, theorem1_evidence, theorem1_verdict
from tests.oracle import numeric_fim, rel_err

NOISES = [DistanceDependentNoise.from_sigma0(10.0, 1000.0), ConstantNoise(10.0)]
RTOL = 1e-9  # rounding of the dense oracle is ~1e-13; see test_fim_closed_form


@st.composite
def cases(draw):
    M = draw(st.integers(3, 8))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    emitter = rng.uniform(-1000.0, 1000.0, 2)
    r = rng.uniform(300.0, 8000.0, M)
    phi = rng.uniform(0.0, 2.0 * np.pi, M)
    sensors = emitter + r[:, None] * np.stack([np.cos(phi), np.sin(phi)], -1)
    return sensors, emitter, rng


@given(cases(), st.sampled_from([0, 1]), st.booleans())
def test_crlb_same_for_every_reference(case, noise_idx, variance_term):
    """The Slepian-Bangs FIM of the model differenced against each reference (complex-step oracle on
    tdoa_mean/tdoa_covariance with that reference's T) is the same for every reference, and equals the
    reference-free closed form fim(); its inverse equals crlb()."""
    sensors, emitter, _ = case
    noise = NOISES[noise_idx]
    M = len(sensors)
    fims = [numeric_fim(sensors, emitter, noise, ref=k, variance_term=variance_term) for k in range(M)]
    # Inverting amplifies the ~1e-13 rounding of J by its condition number (up to ~1e5 for the
    # far, narrow geometries drawn here), so the CRLB tolerance scales with it.
    rtol_crlb = max(RTOL, 1e-13 * np.linalg.cond(fims[0]))
    closed = fim(sensors, emitter, noise, variance_term=variance_term)
    for k in range(M):
        assert rel_err(fims[k], fims[0]) <= RTOL  # reference k against reference 0: both from the model
        assert rel_err(fims[k], closed) <= RTOL  # each reference against the closed form
        assert rel_err(np.linalg.inv(fims[k]), np.linalg.inv(fims[0])) <= rtol_crlb
    assert rel_err(crlb(sensors, emitter, noise, variance_term=variance_term), np.linalg.inv(fims[0])) <= rtol_crlb


def test_theorem1_row_builds_t_for_each_reference():
    """The report's Theorem 1 row (tdoa.report.theory.reference_fim: eq 9-14 with each reference's T) matches the
    complex-step oracle for every reference, so its verdict rests on a computation that could fail."""
    noise = DistanceDependentNoise.from_sigma0(10.0, 1000.0)
    rng = np.random.default_rng(5)
    for M in (3, 5, 8):
        sensors = rng.uniform(-5000.0, 5000.0, (M, 2))
        emitter = rng.uniform(-500.0, 500.0, 2)
        for k in range(M):
            assert (
                rel_err(reference_fim(sensors, emitter, noise, k), numeric_fim(sensors, emitter, noise, ref=k)) <= 1e-9
            )
    ev = theorem1_evidence()
    assert ev.numbers["ref_spread"] <= 1e-12 and ev.numbers["closed_gap"] <= 1e-12
    assert theorem1_verdict(ev.numbers) == "holds"


@given(cases(), st.sampled_from([0, 1]), st.booleans())
def test_crlb_same_for_any_full_rank_difference_basis(case, noise_idx, variance_term):
    """Measuring A z for any invertible (M-1)x(M-1) A (eq 17-19 generalised) leaves the FIM unchanged."""
    sensors, emitter, rng = case
    noise = NOISES[noise_idx]
    M = len(sensors)
    A = rng.normal(size=(M - 1, M - 1))
    while abs(np.linalg.det(A)) < 1e-2:  # keep the basis well conditioned
        A = rng.normal(size=(M - 1, M - 1))
    ref = int(rng.integers(M))
    J_basis = numeric_fim(sensors, emitter, noise, ref=ref, basis=A, variance_term=variance_term)
    assert rel_err(J_basis, fim(sensors, emitter, noise, variance_term=variance_term)) <= 1e-8


def test_paper_T2_is_U21_T1():
    """Eq (17): the reference-2 difference matrix is an invertible row transform of the reference-1 one."""
    for M in range(3, 9):
        T1, T2 = difference_matrix(M, 0), difference_matrix(M, 1)
        U21 = T2 @ np.linalg.pinv(T1)
        np.testing.assert_allclose(U21 @ T1, T2, atol=1e-12)
        assert abs(np.linalg.det(U21)) > 0.5
