"""EstimateResult, Status and EstimationError: the failure contract shared by the estimators."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from tdoa import crlb, paper_noise, tdoa_covariance, tdoa_mean
from tdoa.estimators.closed_form import localize_closed_form
from tdoa.estimators.problem import screen_geometry, trusted_problem
from tdoa.estimators.result import EstimateResult, EstimationError, Solution, Status, build_result

SENSORS = np.array([[1800.0, 300.0], [-400.0, 2200.0], [-2600.0, -700.0], [600.0, -1500.0]])
EMITTER = np.array([150.0, -80.0])


def test_status_codes_are_lowercase_names_and_messages_are_distinct_fix_its():
    """Each Status has code == name.lower() and its own message saying what to do (a ';' or ':' clause)."""
    values = [s.value for s in Status]
    assert len(set(values)) == len(values)  # no enum aliases
    for s in Status:
        assert s.code == s.name.lower()
        assert len(s.value) > 30 and (":" in s.value or ";" in s.value)
    assert {"ok", "solver_failed", "ill_conditioned", "not_converged", "ambiguous"} <= {s.code for s in Status}


def test_result_is_frozen_with_read_only_arrays():
    """An EstimateResult cannot be mutated: neither its fields nor its arrays."""
    res = localize_closed_form(tdoa_mean(SENSORS, EMITTER), SENSORS, paper_noise())
    with pytest.raises(dataclasses.FrozenInstanceError):
        res.status = Status.SOLVER_FAILED
    for a in (res.position, res.covariance, res.candidates):
        with pytest.raises(ValueError, match="read-only"):
            a[0] = 1.0


def test_covariance_is_the_targeted_bound_at_the_estimate_and_both_bounds_are_attached():
    """closed form / SDP: covariance = J1^-1 at the position (bound "J1"); ML: (J1 + J2)^-1 ("J1+J2"); both attached."""
    from tdoa.estimators.ml import localize_ml

    noise = paper_noise()
    z = tdoa_mean(SENSORS, EMITTER) + [3.0, -2.0, 1.0]
    for fn, bound in ((localize_closed_form, "J1"), (localize_ml, "J1+J2")):
        res = fn(z, SENSORS, noise)
        j1 = crlb(SENSORS, res.position, noise, variance_term=False)
        full = crlb(SENSORS, res.position, noise)
        np.testing.assert_allclose(res.crlb_j1, j1, rtol=1e-12)
        np.testing.assert_allclose(res.crlb_full, full, rtol=1e-12)
        np.testing.assert_allclose(res.covariance, j1 if bound == "J1" else full, rtol=1e-12)
        assert res.bound == bound and res.ok and res.solve_time_s > 0.0


def test_build_result_never_lets_a_nan_position_be_ok():
    """A NaN position reported as OK is turned into SOLVER_FAILED with an inf covariance."""
    p = trusted_problem(tdoa_mean(SENSORS, EMITTER), SENSORS, paper_noise(), 0)
    res = build_result("x", p, Solution(np.array([np.nan, 0.0]), Status.OK), 0.0)
    assert res.status is Status.SOLVER_FAILED
    assert np.isinf(np.diag(res.covariance)).all()
    assert res.candidates.shape == (0, 2)


def test_build_result_flags_a_position_on_a_sensor():
    """An OK estimate on a sensor gets an inf covariance and ILL_CONDITIONED."""
    p = trusted_problem(tdoa_mean(SENSORS, EMITTER), SENSORS, paper_noise(), 0)
    on = build_result("x", p, Solution(SENSORS[1], Status.OK), 0.0)
    assert on.status is Status.ILL_CONDITIONED and np.isinf(np.diag(on.covariance)).all()


def test_residual_is_the_dense_weighted_residual():
    """residual equals e^T Sigma(x)^-1 e by dense algebra at the returned position (rel 1e-10)."""
    noise = paper_noise()
    z = tdoa_mean(SENSORS, EMITTER) + [3.0, -2.0, 1.0]
    res = localize_closed_form(z, SENSORS, noise)
    e = z - tdoa_mean(SENSORS, res.position)
    dense = float(e @ np.linalg.solve(tdoa_covariance(SENSORS, res.position, noise), e))
    assert res.residual == pytest.approx(dense, rel=1e-10) and res.cost == res.residual


def test_estimation_error_message_and_result():
    """EstimationError is a RuntimeError whose message carries the code and the fix-it, and keeps the result."""
    res = EstimateResult(np.zeros(2), np.eye(2), Status.NOT_CONVERGED, 0.1, "ml", detail="50 steps")
    err = EstimationError(res)
    assert isinstance(err, RuntimeError) and err.result is res
    assert "ml: not_converged" in str(err) and "max_iter" in str(err) and "50 steps" in str(err)
    assert not res.ok


@pytest.mark.parametrize(
    ("sensors", "kind"),
    [
        (SENSORS, None),
        (np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0], [3.0, 3.0]]) * 1000.0, "collinear"),
        (np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0 + 1e-7]]) * 1000.0, "collinear"),  # 1e-7 off: inside rtol
        (np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 2.01]]) * 1000.0, None),
        (np.array([[0.0, 0.0], [0.9, 0.0], [0.0, 0.3]]) + 5e3, "coincident"),
        (np.array([[0.0, 0.0], [1.1, 0.0], [0.0, 0.3]]), None),  # 1.1 m apart: not coincident
    ],
)
def test_geometry_screen(sensors, kind):
    """Coincident = aperture below 1 m; collinear = second singular value below 1e-6 of the first."""
    assert screen_geometry(sensors, 1.0) == kind
