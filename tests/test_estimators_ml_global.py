"""Global ML: the grid likelihood against the scalar one, the search against a dense-grid + Nelder-Mead oracle.

The oracle (here, in tests/) shares only the scalar likelihood with the engine: ``l`` on a dense
polar grid (360 bearings x 200 ranges out to 40 km, past the engine's 30 km), then Nelder-Mead
from the best few distinct grid points.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.optimize

from tdoa import crlb_trace, paper_noise, simulate_tdoa, uaa
from tdoa.estimators.likelihood import neg_log_likelihood, neg_log_likelihood_grid
from tdoa.estimators.ml import localize_ml, ml_fix
from tdoa.estimators.result import Status
from tdoa.paper import TABLE1_EMITTER, TABLE1_UAV_START

NOISE = paper_noise()
S1 = np.array(TABLE1_UAV_START)
E1 = np.array(TABLE1_EMITTER)
#: Likelihoods closer than this [nats] are equal: at a minimum on a kink of sigma(r) (a sensor at
#: exactly r0) the refinement stops within a few cm, ~1e-6 nats above the oracle's point.
TIE = 1e-5


def dense_nll(z, s, noise, ref, x, y):
    """``l`` at points ``x, y`` (any one shape) from ``Sigma = T diag(sigma^2) T^T`` by batched dense algebra."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    M = s.shape[0]
    T = np.delete(np.eye(M), ref, axis=0) - np.delete(np.eye(M)[ref][None].repeat(M, 0), ref, axis=0)
    r = np.hypot(x[..., None] - s[:, 0], y[..., None] - s[:, 1])  # (..., M)
    var = np.asarray(noise.variance(r))
    e = z - r @ T.T
    Sig = np.einsum("im,...m,jm->...ij", T, var, T)
    sol = np.linalg.solve(Sig, e[..., None])[..., 0]
    return 0.5 * np.einsum("...i,...i->...", e, sol) + 0.5 * np.linalg.slogdet(Sig)[1]


def oracle(z, s, noise, ref=0, rmax=40000.0, n_ang=360, n_rad=200, k=5):
    """(position, l) of the lowest of k Nelder-Mead runs started at the best distinct dense-grid points."""
    c = s.mean(0)
    ap = np.ptp(s, axis=0).max()
    R, A = np.meshgrid(np.geomspace(0.05 * ap, rmax, n_rad), np.linspace(0, 2 * np.pi, n_ang, endpoint=False))
    x, y = c[0] + R * np.cos(A), c[1] + R * np.sin(A)
    f = dense_nll(z, s, noise, ref, x, y)
    seen, best = [], None
    for i in np.argsort(f, axis=None)[:200]:
        p = np.array([x.flat[i], y.flat[i]])
        if any(np.hypot(*(p - q)) < 0.05 * np.hypot(*(p - c)) for q in seen):
            continue
        seen.append(p)
        if len(seen) > k:
            break
        res = scipy.optimize.minimize(
            lambda v: float(dense_nll(z, s, noise, ref, v[0], v[1])),
            p,
            method="Nelder-Mead",
            options={"xatol": 1e-6, "fatol": 1e-12, "maxiter": 4000, "maxfev": 8000},
        )
        if best is None or res.fun < best[1]:
            best = (res.x, float(res.fun))
    return best


@pytest.mark.parametrize("seed", range(3))
def test_grid_likelihood_equals_the_scalar_one(seed):
    """neg_log_likelihood_grid equals neg_log_likelihood point by point (rel 1e-12), +inf on a sensor."""
    rng = np.random.default_rng(seed)
    s = rng.uniform(-3000.0, 3000.0, (5, 2))
    ref = int(rng.integers(5))
    z = rng.normal(0.0, 500.0, 4)
    x, y = rng.uniform(-20000.0, 20000.0, (2, 7, 3))
    f = neg_log_likelihood_grid(z, s, NOISE, ref, x, y)
    assert f.shape == (7, 3)
    for fi, xi, yi in zip(f.ravel(), x.ravel(), y.ravel(), strict=True):
        assert fi == pytest.approx(neg_log_likelihood(z, s, NOISE, ref, xi, yi)[0], rel=1e-12)
    on = neg_log_likelihood_grid(z, s, NOISE, ref, s[:1, 0], s[:1, 1])
    assert on[0] == math.inf


def test_dense_oracle_likelihood_matches_the_engine():
    """The oracle's dense l equals the engine's sums (rel 1e-10): the comparison below is of searches, not formulas."""
    rng = np.random.default_rng(4)
    z = simulate_tdoa(S1, E1, NOISE, rng=rng)
    for p in rng.uniform(-15000.0, 5000.0, (20, 2)):
        ref_l = float(dense_nll(z, S1, NOISE, 0, p[0], p[1]))
        assert neg_log_likelihood(z, S1, NOISE, 0, *p.tolist())[0] == pytest.approx(ref_l, rel=1e-10)


@pytest.mark.parametrize("seed", range(3))
def test_global_ml_is_never_worse_than_the_oracle_at_the_table1_start(seed):
    """Table 1 start, 30 snapshots per seed: the global ML's l is never above the oracle's (tie TIE nats)."""
    Z = simulate_tdoa(S1, E1, NOISE, rng=np.random.default_rng(1000 + seed), size=30)
    worse = []
    for z in Z:
        res = localize_ml(z, S1, NOISE)
        assert res.status not in (Status.NOT_CONVERGED, Status.SOLVER_FAILED), res.detail
        _, f_or = oracle(z, S1, NOISE)
        if res.cost > f_or + TIE:
            worse.append((res.cost, f_or))
    assert not worse


@pytest.mark.parametrize("seed", range(3))
def test_global_ml_rmse_at_the_table1_start(seed):
    """Table 1 start, 400 snapshots per seed: RMSE / sqrt(tr CRLB(J1 + J2)) in [1.05, 1.32].

    Measured: 1.19 (95% bootstrap 1.17-1.21) over 4000 snapshots, seeds 0-4 of 800 each from
    1.18 to 1.20; per seed at n = 400 the 95% half-width is about 0.05, so the window is the
    measured value +-2.5 half-widths. The local refinement from the closed-form/SDP fix is
    at 1.5-1.6 (trapped near the sensors): this test fails if the search loses the range.
    """
    Z = simulate_tdoa(S1, E1, NOISE, rng=np.random.default_rng(seed), size=400)
    bound = math.sqrt(float(crlb_trace(S1, E1, NOISE)))
    err2 = [float(np.sum((ml_fix(z, S1, NOISE, 0).position - E1) ** 2)) for z in Z]
    ratio = math.sqrt(np.mean(err2)) / bound
    assert 1.05 <= ratio <= 1.32, ratio


@pytest.mark.parametrize("radius", [3000.0, 4000.0])
def test_near_field_global_equals_local_refinement(radius):
    """UAA of M = 4 around the emitter: the global search returns the local refinement's fix (1e-6 m) on 100 draws."""
    s = uaa(4, radius)
    for z in simulate_tdoa(s, np.zeros(2), NOISE, rng=np.random.default_rng(int(radius)), size=100):
        g, loc = localize_ml(z, s, NOISE), localize_ml(z, s, NOISE, start="local")
        assert g.ok and loc.ok, (g.detail, loc.detail)
        assert np.linalg.norm(g.position - loc.position) <= 1e-6


@pytest.mark.parametrize("seed", range(3))
def test_near_field_rmse_is_efficient(seed):
    """UAA of M = 4 at 3 km around the emitter, 1500 snapshots: RMSE / sqrt(tr CRLB) <= 1.02 + sampling margin.

    Measured 0.985 (95% bootstrap 0.961-1.006) at 3 km and 1.005 (0.982-1.029) at 4 km over 2000
    snapshots; the per-seed 95% half-width at n = 1500 is about 0.025, so the bound asserted is 1.05.
    """
    s = uaa(4, 3000.0)
    Z = simulate_tdoa(s, np.zeros(2), NOISE, rng=np.random.default_rng(50 + seed), size=1500)
    bound = math.sqrt(float(crlb_trace(s, np.zeros(2), NOISE)))
    err2 = [float(np.sum(ml_fix(z, s, NOISE, 0).position ** 2)) for z in Z]
    assert math.sqrt(np.mean(err2)) / bound <= 1.05


def test_a_minimum_on_the_sigma_kink_is_polished():
    """Table 1 start, a snapshot whose likelihood minimum lies where a sensor is at r0 (sigma(r) has a kink, the
    Newton steps stall 20 cm short): the ML polishes it (detail says so) and matches the oracle's l to 1e-8 nats."""
    z = simulate_tdoa(S1, E1, NOISE, rng=np.random.default_rng(1000), size=400)[86]
    res = localize_ml(z, S1, NOISE)
    _, f_or = oracle(z, S1, NOISE)
    assert "kink" in res.detail
    assert res.cost <= f_or + 1e-8


def test_bad_start_and_range_are_value_errors():
    """start and max_range are validated at entry, naming the parameter."""
    z = simulate_tdoa(S1, E1, NOISE, rng=np.random.default_rng(0))
    with pytest.raises(ValueError, match=r"^start"):
        localize_ml(z, S1, NOISE, start="grid")
    with pytest.raises(ValueError, match=r"^max_range"):
        localize_ml(z, S1, NOISE, max_range=-1.0)


def test_numpy_scalar_settings_are_numbers():
    """max_range, xtol and max_iter from numpy (np.float32, np.int64) are the same settings as Python numbers."""
    z = simulate_tdoa(S1, E1, NOISE, rng=np.random.default_rng(0))
    a = localize_ml(z, S1, NOISE, max_range=30000.0, xtol=1e-6, max_iter=50)
    b = localize_ml(z, S1, NOISE, max_range=np.float32(30000.0), xtol=np.float64(1e-6), max_iter=np.int64(50))
    np.testing.assert_array_equal(a.position, b.position)


def measure(n: int, seeds: list[int], n_oracle: int) -> None:
    """Print, per seed and pooled: RMSE / sqrt(tr CRLB(J1 + J2)) of the global ML at the Table 1 start with a 95%
    bootstrap interval and the median call time; then the number of n_oracle snapshots whose l is above the oracle's."""
    import time

    bound = math.sqrt(float(crlb_trace(S1, E1, NOISE)))
    pooled, times = [], []
    for seed in seeds:
        err2 = []
        for z in simulate_tdoa(S1, E1, NOISE, rng=np.random.default_rng(seed), size=n):
            t0 = time.perf_counter()
            res = ml_fix(z, S1, NOISE, 0)
            times.append(time.perf_counter() - t0)
            err2.append(float(np.sum((res.position - E1) ** 2)))
        pooled += err2
        print(f"seed {seed}: {_ratio_with_interval(np.array(err2), bound)}")
    ratio = _ratio_with_interval(np.array(pooled), bound)
    print(f"pooled ({len(pooled)}): {ratio}; median call {np.median(times) * 1e3:.3f} ms")
    worse = 0
    for z in simulate_tdoa(S1, E1, NOISE, rng=np.random.default_rng(1000), size=n_oracle):
        worse += localize_ml(z, S1, NOISE).cost > oracle(z, S1, NOISE)[1] + TIE
    print(f"likelihood above the oracle's (+{TIE} nats) in {worse} of {n_oracle} snapshots")


def _ratio_with_interval(err2, bound, n_boot=1000):
    rng = np.random.default_rng(0)
    boot = [math.sqrt(err2[rng.integers(0, len(err2), len(err2))].mean()) / bound for _ in range(n_boot)]
    lo, hi = np.percentile(boot, [2.5, 97.5])
    return f"{math.sqrt(err2.mean()) / bound:.4f} [{lo:.4f}, {hi:.4f}]"


if __name__ == "__main__":  # python -m tests.test_estimators_ml_global N SEEDS N_ORACLE, e.g. 800 0,1,2,3,4 400
    import sys

    measure(int(sys.argv[1]), [int(v) for v in sys.argv[2].split(",")], int(sys.argv[3]))
