"""ML refinement: likelihood and score against a dense complex-step oracle, convergence, ambiguity."""

from __future__ import annotations

import numpy as np
import pytest

from tdoa import ConstantNoise, DistanceDependentNoise, fim, simulate_tdoa, tdoa_covariance, tdoa_mean, uaa
from tdoa.estimators.closed_form import localize_closed_form
from tdoa.estimators.likelihood import neg_log_likelihood
from tdoa.estimators.ml import localize_ml
from tdoa.estimators.result import Status
from tests.oracle import H

NOISE = DistanceDependentNoise.from_sigma0(10.0, 1000.0)


def dense_nll(s, x, z, noise, ref):
    """1/2 e^T Sigma^-1 e + 1/2 log det Sigma by dense linear algebra; complex x propagates (complex step)."""
    e = z - tdoa_mean(s, x, ref=ref)
    S = tdoa_covariance(s, x, noise, ref=ref)
    return 0.5 * e @ np.linalg.solve(S, e) + 0.5 * np.log(np.linalg.det(S))


CASES = [
    (NOISE, 4, 3000.0, 5000.0),  # every range beyond r0: all three score terms active
    (NOISE, 6, 800.0, 600.0),  # some ranges inside r0: the variance slope switches off per sensor
    (ConstantNoise(7.0), 5, 3000.0, 3000.0),  # constant noise: only the mean term
]


@pytest.mark.parametrize(("noise", "M", "spread", "offset"), CASES)
@pytest.mark.parametrize("seed", range(4))
def test_likelihood_and_score_match_a_complex_step_oracle(noise, M, spread, offset, seed):
    """neg_log_likelihood equals the dense formula and its score the complex-step derivative of that formula."""
    # rel 1e-12 on l; rel 1e-9 on the score: complex step is exact to rounding, the dense solve of
    # a conditioned Sigma loses a few digits.
    rng = np.random.default_rng(seed)
    s = rng.uniform(-spread, spread, (M, 2))
    x = rng.uniform(-offset, offset, 2)
    ref = int(rng.integers(M))
    z = tdoa_mean(s, x, ref=ref) + rng.normal(0.0, 20.0, M - 1)
    f, g = neg_log_likelihood(z, s, noise, ref, *x.tolist())
    assert f == pytest.approx(float(np.real(dense_nll(s, x.astype(complex), z, noise, ref))), rel=1e-12)
    h = H * np.abs(s).max()
    numeric = [np.imag(dense_nll(s, x + 1j * h * np.eye(2)[k], z, noise, ref)) / h for k in range(2)]
    np.testing.assert_allclose(g, numeric, rtol=1e-9, atol=1e-12 * np.abs(numeric).max())


def test_noiseless_far_field_ml_is_offset_by_the_log_det_pull():
    """Beyond r0, noiseless data: the ML estimate is another stationary point, with lower l than the truth."""
    # The log det term has a non-zero gradient at the truth, so the full-likelihood ML is not exact.
    s = uaa(4, 3000.0)
    e = np.array([1200.0, -700.0])
    z = tdoa_mean(s, e)
    res = localize_ml(z, s, NOISE, x0=e)
    assert res.ok
    truth = neg_log_likelihood(z, s, NOISE, 0, *e.tolist())
    f, g = neg_log_likelihood(z, s, NOISE, 0, *res.position.tolist())
    assert truth[1] != (0.0, 0.0) and f < truth[0]
    assert float(np.asarray(g) @ np.linalg.solve(fim(s, res.position, NOISE), g)) <= 1e-18  # stationary
    offset = np.linalg.norm(res.position - e)
    assert 1e-3 < offset < 0.1 * np.sqrt(np.trace(np.linalg.inv(fim(s, e, NOISE))))  # present, and small


def test_scoring_and_trust_exact_agree():
    """The default scoring and scipy trust-exact on the same l, score and J converge to one point (1e-5 m)."""
    # 1e-5 m: scipy's trust region stops where decreases of l reach its rounding,
    # ~sqrt(1e-16 l / lambda_min(J)) ~ 1e-6 m here.
    s = uaa(4, 3000.0)
    e = np.array([1200.0, -700.0])
    for z in simulate_tdoa(s, e, NOISE, rng=np.random.default_rng(8), size=10):
        x0 = localize_closed_form(z, s, NOISE).position
        a = localize_ml(z, s, NOISE, x0=x0)
        b = localize_ml(z, s, NOISE, x0=x0, method="trust-exact")
        assert a.ok and b.ok, (a.detail, b.detail)
        assert np.linalg.norm(a.position - b.position) <= 1e-5


def test_default_local_start_is_the_sdp_fix():
    """start="local" without x0 starts from the SDP fix: same answer as starting there explicitly (to 1e-9 m)."""
    from tdoa.estimators.sdp import localize_sdp

    s = uaa(5, 2000.0)
    z = simulate_tdoa(s, np.array([400.0, 100.0]), NOISE, rng=np.random.default_rng(9))
    a = localize_ml(z, s, NOISE, start="local")
    b = localize_ml(z, s, NOISE, x0=localize_sdp(z, s, NOISE).position, start="local")
    assert a.ok and np.linalg.norm(a.position - b.position) <= 1e-9


def test_not_converged_and_bad_start_are_statuses():
    """max_iter=1 from a far start is NOT_CONVERGED (last iterate returned); a start on a sensor is SOLVER_FAILED."""
    s = uaa(4, 3000.0)
    z = simulate_tdoa(s, np.zeros(2), NOISE, rng=np.random.default_rng(10))
    res = localize_ml(z, s, NOISE, x0=[1500.0, 900.0], max_iter=1, start="local")
    assert res.status is Status.NOT_CONVERGED and np.isfinite(res.position).all()
    bad = localize_ml(z, s, NOISE, x0=s[2], start="local")
    assert bad.status is Status.SOLVER_FAILED and "sensor" in bad.detail


def test_m3_two_roots_are_both_refined():
    """M = 3 with two exact roots: AMBIGUOUS, and each candidate is a refined stationary point of l."""
    tri = np.array([[0.0, 0.0], [4000.0, 0.0], [1500.0, 3000.0]])
    z = tdoa_mean(tri, np.array([-3000.0, -2000.0])) + np.array([2.0, -3.0])
    res = localize_ml(z, tri, NOISE)
    assert res.status is Status.AMBIGUOUS and res.candidates.shape == (2, 2)
    for c in res.candidates:
        _, g = neg_log_likelihood(z, tri, NOISE, 0, *c.tolist())
        assert float(np.asarray(g) @ np.linalg.solve(fim(tri, c, NOISE), g)) <= 1e-16


def test_m3_local_start_returns_the_root_nearest_it():
    """M = 3 with two exact roots, local start: the position is the refined root nearest x0 whichever root the
    likelihood prefers (the roots differ in l only through 1/2 log det Sigma), and the other root is the second
    candidate; the global search returns the likelier root."""
    tri = np.array([[0.0, 0.0], [4000.0, 0.0], [1500.0, 3000.0]])
    z = tdoa_mean(tri, np.array([-3000.0, -2000.0])) + np.array([2.0, -3.0])
    roots = localize_ml(z, tri, NOISE).candidates
    likelier = localize_ml(z, tri, NOISE).position
    for root in roots:
        res = localize_ml(z, tri, NOISE, x0=root + [30.0, -20.0], start="local")
        assert res.status is Status.AMBIGUOUS
        np.testing.assert_allclose(res.position, root, atol=1e-6)
        other = roots[np.argmax(np.linalg.norm(roots - root, axis=1))]
        np.testing.assert_allclose(res.candidates[1], other, atol=1e-6)
    assert any(np.linalg.norm(r - likelier) < 1e-6 for r in roots)


def test_newton_switch_converges_where_pure_scoring_crawls():
    """Paper cluster at sigma0 = 100 m: the Newton switch converges in >= 18 of 20 fixes, pure scoring in <= 10."""
    # J misses the Hessian there by up to 2x in one direction, so pure Fisher scoring crawls.
    from tdoa.estimators.sdp import localize_sdp
    from tdoa.paper import TABLE1_EMITTER, TABLE1_UAV_START

    noise = DistanceDependentNoise.from_sigma0(100.0, 1000.0)
    Zs = simulate_tdoa(TABLE1_UAV_START, TABLE1_EMITTER, noise, rng=np.random.default_rng(5), size=20)
    ok = {"scoring": 0, "fisher": 0}
    for z in Zs:
        x0 = localize_sdp(z, TABLE1_UAV_START, noise).position
        for method in ok:
            res = localize_ml(z, TABLE1_UAV_START, noise, x0=x0, method=method, start="local")
            ok[method] += res.status is not Status.NOT_CONVERGED  # far field: converged fixes are THRESHOLD
    assert ok["scoring"] >= 18 and ok["fisher"] <= 10, ok


def test_validated_entry_point_equals_the_public_function():
    """ml_fix (validated inputs, for the closed loop) returns exactly localize_ml's fix with its defaults, so the
    two signatures' defaults (start, max_range, max_iter, xtol, method, min_aperture) cannot drift apart unnoticed;
    M = 3 (two roots), 4 and the far-field Table 1 start, with and without x0."""
    from tdoa.estimators.ml import ml_fix
    from tdoa.paper import TABLE1_EMITTER, TABLE1_UAV_START

    near = uaa(4, 3000.0) + 200.0
    for s, e in (
        (near[:3], np.array([400.0, -300.0])),
        (near, np.array([400.0, -300.0])),
        (TABLE1_UAV_START, TABLE1_EMITTER),
    ):
        Zs = simulate_tdoa(s, e, NOISE, rng=np.random.default_rng(31), size=4)
        for z, start in zip(Zs, [None, e + 150.0] * 2, strict=True):
            a = localize_ml(z, s, NOISE, x0=start)
            b = ml_fix(z, np.asarray(s, dtype=float), NOISE, 0, start)
            assert a.status is b.status and a.detail == b.detail and a.iterations == b.iterations
            np.testing.assert_array_equal(a.position, b.position)
            np.testing.assert_array_equal(a.candidates, b.candidates)
            np.testing.assert_array_equal(a.covariance, b.covariance)
