"""Single-snapshot estimator latency, M = 4, at the Table 1 start and at a near-field UAA (run with `nox -s bench`;
skipped in the normal test run).

Targets (pytest-benchmark medians): SDP re-solve <= 1.5 ms; the closed-form solver (Chan-Ho's two steps on
validated inputs, ``closed_form_solution``) <= 50 us (issue 3, near field); global ML <= 1 ms at the Table 1
start (issue 13). The public calls (``test_estimator``) also validate, score and run the status checks (a
likelihood grid for the threshold test; for the closed form, the fix again with every other reference sensor);
only the global ML's has a target. Timings are recorded, never asserted; each benchmark stores its accuracy
over a batch of snapshots (RMSE against the bound the estimator targets, status counts) and the target in
``extra_info``.
"""

from __future__ import annotations

import math
from collections import Counter

import numpy as np
import pytest

from tdoa import crlb_trace, paper_noise, simulate_tdoa, uaa
from tdoa.estimators.closed_form import closed_form_solution, localize_closed_form
from tdoa.estimators.ml import localize_ml, ml_fix
from tdoa.estimators.problem import weights_at
from tdoa.estimators.sdp import SOLVER_DEFAULTS, localize_sdp, sdp_model
from tdoa.paper import TABLE1_EMITTER, TABLE1_UAV_START

NOISE = paper_noise()
GEOMETRIES = {
    "table1_start": (np.array(TABLE1_UAV_START), np.array(TABLE1_EMITTER)),
    "uaa_3km": (uaa(4, 3000.0), np.array([1200.0, -700.0])),
}
N_ACCURACY = 100  # snapshots behind the accuracy numbers in extra_info


def _ml_local(z, s, noise):
    return localize_ml(z, s, noise, start="local", x0=localize_sdp(z, s, noise).position)


ESTIMATORS = {
    "closed_form": (localize_closed_form, False, {}),
    "sdp": (localize_sdp, False, {}),
    "ml_local": (_ml_local, True, {}),
    "ml_global": (localize_ml, True, {"table1_start": 1e-3}),
    "ml_fix_global": (lambda z, s, noise: ml_fix(z, s, noise, 0), True, {"table1_start": 1e-3}),
}


def _accuracy(fn, full, s, e):
    """RMSE / sqrt(tr CRLB) (J1 + J2 for ML, J1 for the mean-only estimators) over all fixes, and the statuses."""
    Z = simulate_tdoa(s, e, NOISE, rng=np.random.default_rng(1), size=N_ACCURACY)
    res = [fn(z, s, NOISE) for z in Z]
    err2 = [float(np.sum((r.position - e) ** 2)) for r in res if np.isfinite(r.position).all()]
    bound = math.sqrt(float(crlb_trace(s, e, NOISE, variance_term=full)))
    return {
        "bound": "J1+J2" if full else "J1",
        "crlb_rmse_m": bound,
        "rmse_over_bound": math.sqrt(np.mean(err2)) / bound,
        "statuses": dict(Counter(r.status.code for r in res)),
    }


@pytest.mark.parametrize("geometry", list(GEOMETRIES))
@pytest.mark.parametrize("name", list(ESTIMATORS))
def test_estimator(benchmark, name, geometry):
    """One call of each estimator (public entry, validation and scoring included) on one snapshot of the geometry."""
    fn, full, targets = ESTIMATORS[name]
    s, e = GEOMETRIES[geometry]
    z = simulate_tdoa(s, e, NOISE, rng=np.random.default_rng(0))
    fn(z, s, NOISE)  # warm-up (the SDP model is built once per M)
    res = benchmark(fn, z, s, NOISE)
    benchmark.extra_info.update(_accuracy(fn, full, s, e))
    benchmark.extra_info.update(status=res.status.code, error_m=float(np.linalg.norm(res.position - e)))
    median = benchmark.stats.stats.median
    benchmark.extra_info["median_s"] = median
    if geometry in targets:
        benchmark.extra_info.update(target_s=targets[geometry], meets_target=median <= targets[geometry])
    assert np.isfinite(res.position).all()


@pytest.mark.parametrize("geometry", list(GEOMETRIES))
def test_closed_form_solver(benchmark, geometry):
    """Chan-Ho's two steps alone (``closed_form_solution`` on the plain lists a validated call hands it), the
    fast initialiser issue 3 timed; extra_info: the fix's error and its status."""
    s, e = GEOMETRIES[geometry]
    z = simulate_tdoa(s, e, NOISE, rng=np.random.default_rng(0))
    zl, pts = z.tolist(), s.tolist()
    pos, status, *_ = benchmark(closed_form_solution, zl, pts, NOISE, 0, None)
    median = benchmark.stats.stats.median
    benchmark.extra_info.update(status=status.code, error_m=float(np.linalg.norm(np.asarray(pos) - e)), median_s=median)
    if geometry == "uaa_3km":
        benchmark.extra_info.update(target_s=50e-6, meets_target=median <= 50e-6)
    assert np.isfinite(pos).all()


def _resolve_inputs():
    s, e = GEOMETRIES["uaa_3km"]
    z = simulate_tdoa(s, e, NOISE, rng=np.random.default_rng(0))
    model = sdp_model(4)
    centre = s.mean(axis=0)
    L = math.sqrt(float(((s - centre) ** 2).sum(axis=1).mean()))
    guess = localize_closed_form(z, s, NOISE).position
    w = np.array(weights_at(s.tolist(), NOISE, *guess.tolist()))
    w /= w.mean()
    return model, centre, L, w, model.geometry((s - centre) / L), (guess - centre) / L, z, e


@pytest.mark.parametrize("backend", ["clarabel", "cvxpy"])
def test_sdp_resolve(benchmark, backend):
    """One re-solve of the cached M = 4 relaxation at new weights (near-field UAA): parameters, cone data, solve,
    x back (clarabel: the thread's persistent solver with its data updated; cvxpy: Problem.solve, DPP)."""
    model, centre, L, w, geometry, x0, z, e = _resolve_inputs()

    def resolve():
        return model.solve(model.parameters(w, z / L, 0, geometry, 1e-2, x0), SOLVER_DEFAULTS, backend)

    resolve()  # warm-up (and the cvxpy compilation for that backend)
    x, status, detail, iters = benchmark(resolve)
    benchmark.extra_info.update(
        status=status.code,
        detail=detail,
        iterations=iters,
        relaxation_error_m=float(np.linalg.norm(centre + L * x - e)),
        target_s=1.5e-3,
        median_s=benchmark.stats.stats.median,
        meets_target=benchmark.stats.stats.median <= 1.5e-3,
    )
    assert status.code == "ok"


@pytest.mark.parametrize("n_points", [64 * 24, 66 * 81])
def test_likelihood_grid(benchmark, n_points):
    """The compiled full negative log-likelihood over a batch of points (the global search's 64 x 24 polar grid;
    the tracker's 66 x 81 spread pass), Table 1 start; records the time per point and the value range."""
    from tdoa.estimators.likelihood import neg_log_likelihood_grid

    s, e = GEOMETRIES["table1_start"]
    z = simulate_tdoa(s, e, NOISE, rng=np.random.default_rng(0))
    rng = np.random.default_rng(1)
    x, y = rng.uniform(-30000.0, 30000.0, (2, n_points))
    neg_log_likelihood_grid(z, s, NOISE, 0, x, y)  # warm-up (loads the compiled kernel)
    f = benchmark(neg_log_likelihood_grid, z, s, NOISE, 0, x, y)
    median = benchmark.stats.stats.median
    benchmark.extra_info.update(median_s=median, s_per_point=median / n_points, l_min=float(f.min()))
    assert np.isfinite(f).all()


@pytest.mark.parametrize(("distance", "prior_sd"), [(11000.0, 3000.0), (5000.0, 400.0)])
def test_posterior_moments(benchmark, distance, prior_sd):
    """The tracker's threshold-region update: a Gaussian prior times one snapshot's likelihood on the adaptive polar
    grid (Table 1's square at the distance; a 2:1 prior of the sd given); records the posterior it found."""
    import tdoa.estimators.likelihood as lik

    s = np.array(TABLE1_UAV_START) - np.array(TABLE1_UAV_START).mean(axis=0) + [-distance, 0.0]
    z = simulate_tdoa(s, np.zeros(2), NOISE, rng=np.random.default_rng(0))
    m, P = np.array([0.3, -0.2]) * prior_sd, np.diag([prior_sd**2, (0.5 * prior_sd) ** 2])
    assert lik.posterior_moments(z, s, NOISE, 0, m, P) is not None  # warm-up (loads the compiled kernel)
    mu, C = benchmark(lik.posterior_moments, z, s, NOISE, 0, m, P)
    benchmark.extra_info.update(
        median_s=benchmark.stats.stats.median,
        posterior_sd_m=np.sqrt(np.diag(C)).tolist(),
        error_m=float(np.linalg.norm(mu)),
    )


@pytest.mark.parametrize("where", ["among", "beside"])
def test_posterior_moments_cartesian(benchmark, where):
    """The M = 3 tracker's update near the swarm: a Gaussian prior times one snapshot's likelihood on the adaptive
    grid along the posterior's axes (three sensors 1-1.5 km about the emitter with a 300 m x 200 m prior, or a
    1.5 km triangle with the emitter 2.8 km beyond it and a 500 m x 700 m prior); records the posterior it found."""
    import tdoa.estimators.likelihood as lik

    if where == "among":
        s, e = np.array([[1500.0, 0.0], [-800.0, 1200.0], [-600.0, -1300.0]]), np.zeros(2)
        m, P = np.array([60.0, -40.0]), np.diag([300.0**2, 200.0**2])
    else:
        s, e = np.array([[0.0, 0.0], [1500.0, 0.0], [700.0, 1200.0]]), np.array([700.0, 4000.0])
        m, P = np.array([800.0, 3600.0]), np.diag([500.0**2, 700.0**2])
    z = simulate_tdoa(s, e, NOISE, rng=np.random.default_rng(0))
    assert lik.posterior_moments_cartesian(z, s, NOISE, 0, m, P) is not None  # warm-up (loads the compiled kernel)
    mu, C = benchmark(lik.posterior_moments_cartesian, z, s, NOISE, 0, m, P)
    benchmark.extra_info.update(
        median_s=benchmark.stats.stats.median,
        posterior_sd_m=np.sqrt(np.diag(C)).tolist(),
        error_m=float(np.linalg.norm(mu - e)),
    )


@pytest.mark.parametrize("distance", [5000.0, 1500.0])
def test_accumulated_ml(benchmark, distance):
    """The tracker's accumulated refinement: Newton's method on the summed likelihood of a full window (20 snapshots
    of Table 1's square flying past the emitter, 60 m per step, with an expansion of 20 older ones), started a tenth
    of a bound standard deviation from the optimum as the prediction is; records the error and sqrt(tr C)."""
    import tdoa.estimators.likelihood as lik
    from tdoa.fim import fim

    sq = np.array(TABLE1_UAV_START) - np.array(TABLE1_UAV_START).mean(axis=0)
    S = np.array([sq + [-distance, -1200.0 + 60.0 * j] for j in range(40)])
    rng = np.random.default_rng(0)
    Z = np.array([simulate_tdoa(s, np.zeros(2), NOISE, rng=rng) for s in S])
    x0 = lik.accumulated_ml(Z, S, NOISE, 0, np.zeros(2))[0]
    q = None
    for z, s in zip(Z[:20], S[:20], strict=True):
        q = lik.snapshot_expansion(q, z, s, NOISE, 0, x0)
    sd = math.sqrt(np.trace(np.linalg.inv(sum(fim(s, np.zeros(2), NOISE) for s in S))))
    start = x0 + 0.1 * sd * np.array([0.6, 0.8])
    pos, C, _ = benchmark(lik.accumulated_ml, Z[20:], S[20:], NOISE, 0, start, q)
    benchmark.extra_info.update(
        median_s=benchmark.stats.stats.median, error_m=float(np.linalg.norm(pos)), sqrt_tr_C_m=math.sqrt(np.trace(C))
    )
