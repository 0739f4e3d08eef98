"""SDP relaxation: DPP form, the cone data handed to Clarabel, backends, statuses and fallbacks."""

from __future__ import annotations

import cvxpy as cp
import numpy as np
import pytest

from tdoa import DistanceDependentNoise, simulate_tdoa, tdoa_mean, uaa
from tdoa.estimators.closed_form import localize_closed_form
from tdoa.estimators.result import Status
from tdoa.estimators.rounding import polish
from tdoa.estimators.sdp import localize_sdp, sdp_model
from tdoa.paper import TABLE1_EMITTER, TABLE1_UAV_START

NOISE = DistanceDependentNoise.from_sigma0(10.0, 1000.0)
S4 = uaa(4, 3000.0)
E_OFF = np.array([1200.0, -700.0])


@pytest.mark.parametrize("M", range(3, 9))
def test_problem_is_dpp_and_cached(M):
    """The relaxation follows the DPP rules (one compilation per M) and is built once per M."""
    model = sdp_model(M)
    assert model.problem.is_dpp()
    assert sdp_model(M) is model


@pytest.mark.parametrize("M", [3, 4, 7])
def test_cone_data_map_equals_cvxpys_problem_data(M):
    """The affine map read off cvxpy reproduces get_problem_data(CLARABEL) at random parameters (1e-14)."""
    # The probe is exact: each entry is a sum of products with 0 and 1.
    model = sdp_model(M)
    p = np.random.default_rng(M).normal(size=model.D.shape[1] - 1)
    model.set_parameters(p)
    data, _, _ = model.problem.get_problem_data(cp.CLARABEL, solver_opts={})
    mapped = model.D @ np.append(p, 1.0)
    i, j = model.split
    A = model.A.copy()
    A.data[:] = mapped[i:j]
    np.testing.assert_allclose(mapped[:i], data["c"], rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(A.toarray(), data["A"].toarray(), rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(mapped[j:], data["b"], rtol=1e-14, atol=1e-14)


def test_direct_clarabel_and_cvxpy_backends_agree():
    """Direct Clarabel on the cached cone data and cvxpy's own solve give the same rounded fix (1e-6 m)."""
    # The relaxations differ at solver tolerance; the rounding converges to one point.
    for z in simulate_tdoa(S4, E_OFF, NOISE, rng=np.random.default_rng(5), size=10):
        a = localize_sdp(z, S4, NOISE)
        b = localize_sdp(z, S4, NOISE, backend="cvxpy")
        assert a.ok and b.ok, (a.detail, b.detail)
        assert np.linalg.norm(a.position - b.position) <= 1e-6
        assert a.detail.startswith("clarabel: Solved") and b.detail.startswith("cvxpy: optimal")


def test_rounding_lands_on_the_weighted_least_squares_minimum():
    """Rounded fix = stationary point of the rank-one weighted cost (re-polish moves it < 1e-9 m); raw x is not."""
    z = simulate_tdoa(S4, E_OFF, NOISE, rng=np.random.default_rng(1))
    res = localize_sdp(z, S4, NOISE, reweight=0)
    cf = localize_closed_form(z, S4, NOISE)
    w = np.array([1.0 / NOISE.variance(float(r)) for r in np.linalg.norm(cf.position - S4, axis=1)])
    x, y, _, outcome = polish(z.tolist(), S4.tolist(), 0, w / w.mean(), *res.position.tolist())
    assert outcome == "converged" and np.hypot(x - res.position[0], y - res.position[1]) <= 1e-9
    raw = localize_sdp(z, S4, NOISE, reweight=0, polish_steps=False)
    assert raw.ok and np.linalg.norm(raw.position - res.position) > 1e-6


def test_solver_failure_is_a_status_with_the_closed_form_fallback():
    """Clarabel stopped after 2 iterations: NOT_CONVERGED, and the position is the closed-form fix."""
    z = simulate_tdoa(S4, E_OFF, NOISE, rng=np.random.default_rng(2))
    res = localize_sdp(z, S4, NOISE, solver_options={"max_iter": 2})
    assert res.status is Status.NOT_CONVERGED
    assert "MaxIterations" in res.detail and "closed-form fix" in res.detail
    np.testing.assert_array_equal(res.position, localize_closed_form(z, S4, NOISE).position)
    with pytest.raises(Exception, match="not_converged"):
        localize_sdp(z, S4, NOISE, solver_options={"max_iter": 2}, throw=True)


@pytest.mark.parametrize(
    ("options", "match"),
    [
        ({"max_iters": 2}, r"solver_options\['max_iters'\]: not a Clarabel setting"),
        ({"tol_gap_abs": "tight"}, r"solver_options\['tol_gap_abs'\] = 'tight': "),
        ([("max_iter", 2)], "solver_options must be a mapping of Clarabel settings"),
    ],
)
def test_bad_solver_options_are_value_errors(options, match):
    """A misspelt or mistyped Clarabel setting is a ValueError before any solve, not a SOLVER_FAILED fix."""
    z = simulate_tdoa(S4, E_OFF, NOISE, rng=np.random.default_rng(2))
    with pytest.raises(ValueError, match=match):
        localize_sdp(z, S4, NOISE, solver_options=options)


@pytest.mark.parametrize("backend", ["clarabel", "cvxpy"])
def test_inaccurate_solves_are_reported(backend):
    """A solve that meets only the reduced tolerances (set unreachably tight) is INACCURATE without the rounding;
    with it, the converged rounding verifies the fix, which is OK and equals the normal solve's (1e-6 m)."""
    z = simulate_tdoa(S4, E_OFF, NOISE, rng=np.random.default_rng(3))
    opts = {"tol_gap_abs": 1e-16, "tol_gap_rel": 1e-16, "tol_feas": 1e-16, "max_iter": 200}
    raw = localize_sdp(z, S4, NOISE, solver_options=opts, backend=backend, polish_steps=False)
    assert raw.status is Status.INACCURATE, raw.detail  # Clarabel AlmostSolved / cvxpy optimal_inaccurate
    assert np.isfinite(raw.position).all() and not raw.ok
    res = localize_sdp(z, S4, NOISE, solver_options=opts, backend=backend)
    assert res.ok and "verified" in res.detail, res.detail
    assert np.linalg.norm(res.position - localize_sdp(z, S4, NOISE, backend=backend).position) <= 1e-6


@pytest.mark.parametrize("reweight", [0, 1, 3])
def test_reweighting_rounds_count_iterations(reweight):
    """resolve="always": each reweighting round is a Clarabel solve, iterations grow with reweight; the fix
    stays within 1 m. resolve="auto": after a converged rounding a round re-runs only the rounding (one
    solve in all) and lands on the same fix as the re-solve (1e-6 m)."""
    z = simulate_tdoa(S4, E_OFF, NOISE, rng=np.random.default_rng(4))
    base = localize_sdp(z, S4, NOISE, reweight=0)
    res = localize_sdp(z, S4, NOISE, reweight=reweight, resolve="always")
    assert res.ok and res.iterations >= (reweight + 1) * 5
    assert np.linalg.norm(res.position - base.position) <= 1.0
    auto = localize_sdp(z, S4, NOISE, reweight=reweight)
    assert auto.ok and auto.iterations == base.iterations
    assert ("by rounding only" in auto.detail) == (reweight > 0)
    assert np.linalg.norm(auto.position - res.position) <= 1e-6


def test_reweighting_re_solves_where_the_rounding_did_not_converge():
    """Far field (paper cluster, emitter 11 km away): the rounding leaves its disc, so "auto" re-solves
    exactly as "always" does: the same position, bit for bit, and the same iterations."""
    n_solved = 0
    for z in simulate_tdoa(TABLE1_UAV_START, TABLE1_EMITTER, NOISE, rng=np.random.default_rng(8), size=10):
        auto = localize_sdp(z, TABLE1_UAV_START, NOISE)
        full = localize_sdp(z, TABLE1_UAV_START, NOISE, resolve="always")
        if "by rounding only" not in auto.detail:
            n_solved += 1
            np.testing.assert_array_equal(auto.position, full.position)
            assert auto.iterations == full.iterations and auto.status is full.status
    assert n_solved >= 5


def test_resolve_is_validated():
    """resolve must name a mode."""
    z = simulate_tdoa(S4, E_OFF, NOISE, rng=np.random.default_rng(4))
    with pytest.raises(ValueError, match="resolve"):
        localize_sdp(z, S4, NOISE, resolve="never")


def test_far_field_cluster_never_raises():
    """Paper cluster (11 km away, 400 m aperture), sigma0 = 100 m: every call returns a finite position."""
    noise = DistanceDependentNoise.from_sigma0(100.0, 1000.0)
    for z in simulate_tdoa(TABLE1_UAV_START, TABLE1_EMITTER, noise, rng=np.random.default_rng(6), size=25):
        res = localize_sdp(z, TABLE1_UAV_START, noise)
        assert np.isfinite(res.position).all(), res.detail


def test_m3_ambiguous_roots_follow_the_hint():
    """M = 3 with two exact roots: AMBIGUOUS, the candidates are the closed-form roots, hint picks either."""
    tri = np.array([[0.0, 0.0], [4000.0, 0.0], [1500.0, 3000.0]])
    e = np.array([-3000.0, -2000.0])
    z = tdoa_mean(tri, e)
    cf = localize_closed_form(z, tri, NOISE)
    for c in cf.candidates:
        res = localize_sdp(z, tri, NOISE, hint=c)
        assert res.status is Status.AMBIGUOUS
        np.testing.assert_allclose(res.position, c, atol=1e-6)
        np.testing.assert_allclose(np.sort(res.candidates, axis=0), np.sort(cf.candidates, axis=0), atol=1e-6)


def test_validated_entry_point_equals_the_public_function():
    """sdp_fix (validated inputs, for the closed loop) returns exactly localize_sdp's fix."""
    from tdoa.estimators.sdp import sdp_fix

    for s, e in ((S4, E_OFF), (TABLE1_UAV_START, TABLE1_EMITTER)):
        for z in simulate_tdoa(s, e, NOISE, rng=np.random.default_rng(21), size=4):
            a = localize_sdp(z, s, NOISE, hint=e)
            b = sdp_fix(z, s, NOISE, 0, e)
            assert a.status is b.status and a.detail == b.detail and a.iterations == b.iterations
            np.testing.assert_array_equal(a.position, b.position)
            np.testing.assert_array_equal(a.covariance, b.covariance)


def test_solves_do_not_depend_on_what_was_solved_before():
    """The per-thread persistent solver is built on fixed reference data: a solve gives the same bits after any
    other solves, and in a new thread (hence the same Monte Carlo frame for any executor)."""
    import threading

    model = sdp_model(4)
    zs = simulate_tdoa(S4, E_OFF, NOISE, rng=np.random.default_rng(22), size=3)
    far = simulate_tdoa(TABLE1_UAV_START, TABLE1_EMITTER, NOISE, rng=np.random.default_rng(23), size=3)
    first = [localize_sdp(z, S4, NOISE) for z in zs]
    for z in far:
        localize_sdp(z, TABLE1_UAV_START, NOISE)
    again = [localize_sdp(z, S4, NOISE) for z in zs[::-1]][::-1]
    out = []
    thread = threading.Thread(target=lambda: out.extend(localize_sdp(z, S4, NOISE) for z in zs))
    thread.start()
    thread.join()
    assert len(out) == len(zs)
    for a, b, c in zip(first, again, out, strict=True):
        np.testing.assert_array_equal(a.position, b.position)
        np.testing.assert_array_equal(a.position, c.position)
        assert a.iterations == b.iterations == c.iterations
    assert len(model._local.solvers) >= 1


def test_persistent_solver_agrees_with_a_fresh_solver():
    """Updating the persistent solver's data and building a fresh solver per call (presolve on, which disables
    updates) solve the same problem: the rounded fixes agree to 1e-6 m."""
    for z in simulate_tdoa(S4, E_OFF, NOISE, rng=np.random.default_rng(24), size=5):
        a = localize_sdp(z, S4, NOISE)
        b = localize_sdp(z, S4, NOISE, solver_options={"presolve_enable": True})
        assert a.ok and b.ok, (a.detail, b.detail)
        assert np.linalg.norm(a.position - b.position) <= 1e-6


def test_failed_update_solve_is_retried_with_a_fresh_solver(monkeypatch):
    """A persistent-solver solve that fails (e.g. InsufficientProgress) is solved again by a solver built on the
    problem's own data; the iterations of both count, and detail says so."""
    from types import SimpleNamespace

    from tdoa.estimators.sdp import SOLVER_DEFAULTS

    class Failing:
        def update(self, **kw):
            pass

        def solve(self):
            return SimpleNamespace(status="SolverStatus.InsufficientProgress", x=np.zeros(50), iterations=7)

    model = sdp_model(4)
    z = simulate_tdoa(S4, E_OFF, NOISE, rng=np.random.default_rng(25))
    good = localize_sdp(z, S4, NOISE, reweight=0, solver_options={"presolve_enable": True})
    monkeypatch.setattr(model, "_persistent", lambda settings: (Failing(), model.A.copy()))
    res = localize_sdp(z, S4, NOISE, reweight=0)
    assert res.ok and res.detail.startswith("clarabel: Solved (after InsufficientProgress with updated data)")
    assert res.iterations == good.iterations + 7
    np.testing.assert_array_equal(res.position, good.position)
    assert SOLVER_DEFAULTS["presolve_enable"] is False  # the default path is the persistent one
