"""Single-snapshot estimator latency, M = 4 (run with `nox -s bench`; skipped in the normal test run).

Targets (issue 3, pytest-benchmark medians): SDP re-solve <= 1.5 ms; closed form <= 50 us;
ML refinement from the SDP fix <= 0.5 ms. Timings are recorded, never asserted; each benchmark
stores its correctness (error against the truth, status) and the target in ``extra_info``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from tdoa import DistanceDependentNoise, crlb_trace, simulate_tdoa, uaa
from tdoa.estimators.closed_form import localize_closed_form
from tdoa.estimators.ml import localize_ml
from tdoa.estimators.problem import weights_at
from tdoa.estimators.sdp import SOLVER_DEFAULTS, localize_sdp, sdp_model

NOISE = DistanceDependentNoise.from_sigma0(10.0, 1000.0)
SENSORS = uaa(4, 3000.0)
EMITTER = np.array([1200.0, -700.0])
Z = simulate_tdoa(SENSORS, EMITTER, NOISE, rng=np.random.default_rng(0))
BOUND = math.sqrt(float(crlb_trace(SENSORS, EMITTER, NOISE)))


def _record(benchmark, result, target_s=None):
    benchmark.extra_info["status"] = result.status.code
    benchmark.extra_info["error_m"] = float(np.linalg.norm(result.position - EMITTER))
    benchmark.extra_info["crlb_rmse_m"] = BOUND
    benchmark.extra_info["median_s"] = benchmark.stats.stats.median
    if target_s is not None:
        benchmark.extra_info["target_s"] = target_s
        benchmark.extra_info["meets_target"] = benchmark.stats.stats.median <= target_s
    assert result.ok
    assert benchmark.extra_info["error_m"] <= 4.0 * BOUND  # a sane fix, not just a fast one


def test_closed_form(benchmark):
    """localize_closed_form, M = 4, validation and CRLB at the estimate included."""
    localize_closed_form(Z, SENSORS, NOISE)  # warm-up
    res = benchmark(localize_closed_form, Z, SENSORS, NOISE)
    _record(benchmark, res, 50e-6)


def _resolve_inputs():
    model = sdp_model(4)
    centre = SENSORS.mean(axis=0)
    L = math.sqrt(float(((SENSORS - centre) ** 2).sum(axis=1).mean()))
    guess = localize_closed_form(Z, SENSORS, NOISE).position
    w = np.array(weights_at(SENSORS.tolist(), NOISE, *guess.tolist()))
    w /= w.mean()
    return model, centre, L, w, model.geometry((SENSORS - centre) / L), (guess - centre) / L


@pytest.mark.parametrize("backend", ["clarabel", "cvxpy"])
def test_sdp_resolve(benchmark, backend):
    """One re-solve of the cached M = 4 relaxation at new weights: parameters, cone data, solve, x back (clarabel:
    the thread's persistent solver with its data updated; cvxpy: Problem.solve on the DPP problem)."""
    model, centre, L, w, geometry, x0 = _resolve_inputs()

    def resolve():
        return model.solve(model.parameters(w, Z / L, 0, geometry, 1e-2, x0), SOLVER_DEFAULTS, backend)

    resolve()  # warm-up (and the cvxpy compilation for that backend)
    x, status, detail, iters = benchmark(resolve)
    benchmark.extra_info.update(
        status=status.code,
        detail=detail,
        iterations=iters,
        relaxation_error_m=float(np.linalg.norm(centre + L * x - EMITTER)),
        target_s=1.5e-3,
        median_s=benchmark.stats.stats.median,
        meets_target=benchmark.stats.stats.median <= 1.5e-3,
    )
    assert status.code == "ok"


@pytest.mark.parametrize(("reweight", "resolve"), [(0, "auto"), (1, "auto"), (1, "always")], ids=["0", "1", "1-always"])
def test_sdp_full_call(benchmark, reweight, resolve):
    """localize_sdp end to end (no issue target): closed-form guess, solve, rounding, ``reweight`` reweighting rounds
    (``"auto"``: by rounding only after a converged rounding; ``"always"``: each a solve), CRLB."""
    localize_sdp(Z, SENSORS, NOISE, reweight=reweight, resolve=resolve)
    res = benchmark(localize_sdp, Z, SENSORS, NOISE, reweight=reweight, resolve=resolve)
    benchmark.extra_info["iterations"] = res.iterations
    benchmark.extra_info["detail"] = res.detail
    _record(benchmark, res)


@pytest.mark.parametrize("method", ["scoring", "fisher", "trust-exact"])
def test_ml_refinement_from_the_sdp_fix(benchmark, method):
    """localize_ml started at the SDP fix (the refinement step alone), M = 4."""
    x0 = localize_sdp(Z, SENSORS, NOISE).position
    localize_ml(Z, SENSORS, NOISE, x0=x0, method=method)
    res = benchmark(localize_ml, Z, SENSORS, NOISE, x0=x0, method=method)
    benchmark.extra_info["iterations"] = res.iterations
    _record(benchmark, res, 0.5e-3)
