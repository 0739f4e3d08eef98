"""The tracker's threshold-region update: a Gaussian prior times one snapshot's full likelihood, moment-matched
(the polar grid of posterior_moments for M >= 4, the grid along the posterior's axes for M = 3).

Checked three ways: the grid moments against a dense Cartesian integration; their Bayesian honesty by Monte Carlo
(for the exact posterior, the NEES of the truth against the posterior's own mean and covariance averages exactly 2
over draws of emitter and noise, Gaussian or not); and the state conditioning against the Kalman update, which it
must equal for a Gaussian likelihood.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from filterpy.kalman import update as kf_update

from tdoa.estimators.ekf import EKFConfig, TrackState, condition_on_position, predict_state
from tdoa.estimators.likelihood import neg_log_likelihood_grid, posterior_moments, posterior_moments_cartesian
from tdoa.estimators.ml import ml_fix
from tdoa.measurement import simulate_tdoa
from tdoa.noise import paper_noise
from tdoa.scenario import paper_scenario
from tdoa.tracker import Tracker, track_step

NOISE = paper_noise()
SQUARE = np.array([[0.0, 0.0], [400.0, 0.0], [400.0, 400.0], [0.0, 400.0]])  # Table 1's 400 m square


def _dense(z, sensors, m, P, n=2001, span=8.0, exclude=True):
    """Oracle: the posterior's moments on an n x n Cartesian grid over +-span prior sds along its axes, leaving out
    (``exclude``) the nodes within one aperture of the centroid as posterior_moments does."""
    lam, V = np.linalg.eigh(P)
    A = V * np.sqrt(lam)
    u = np.linspace(-span, span, n)
    u1, u2 = np.meshgrid(u, u, indexing="ij")
    x, y = m[0] + A[0, 0] * u1 + A[0, 1] * u2, m[1] + A[1, 0] * u1 + A[1, 1] * u2
    f = neg_log_likelihood_grid(z, sensors, NOISE, 0, x, y) + 0.5 * (u1**2 + u2**2)
    g = sensors.mean(axis=0)
    if exclude:
        f[np.hypot(x - g[0], y - g[1]) < np.ptp(sensors, axis=0).max()] = np.inf
    w = np.exp(-(f - f.min()))
    w /= w.sum()
    mu = np.array([(w * x).sum(), (w * y).sum()])
    dx, dy = x - mu[0], y - mu[1]
    return mu, np.array([[(w * dx * dx).sum(), (w * dx * dy).sum()], [(w * dx * dy).sum(), (w * dy * dy).sum()]])


@pytest.mark.parametrize(
    ("distance", "prior_sd"), [(11000.0, 3000.0), (7000.0, 1500.0), (5000.0, 400.0), (3000.0, 50.0)]
)
def test_posterior_moments_match_a_dense_grid(distance, prior_sd):
    """The regimes the tracker meets from the Table 1 start to the orbit: the mean within 0.02 posterior sds and each
    posterior sd within 2% of a 2001^2-node Cartesian integration (the polar grid accepts a spacing of 1.5 sds, whose
    midpoint error for a Gaussian is ~1e-4; the rest is the valley's skew at the coarsest accepted spacing)."""
    sensors = SQUARE + [-distance, -200.0]
    rng = np.random.default_rng(7)
    for _ in range(3):
        z = simulate_tdoa(sensors, np.zeros(2), NOISE, rng=rng)
        m = rng.normal(0.0, prior_sd, 2)
        P = np.array([[prior_sd**2, 0.3 * prior_sd**2], [0.3 * prior_sd**2, (0.6 * prior_sd) ** 2]])
        got = posterior_moments(z, sensors, NOISE, 0, m, P)
        assert got is not None
        mu, C = _dense(z, sensors, m, P)
        sd = np.sqrt(np.diag(C))
        np.testing.assert_array_less(np.abs(got[0] - mu) / sd, 0.02)
        np.testing.assert_allclose(np.sqrt(np.diag(got[1])), sd, rtol=0.02)


def _three(kind, rng):
    """An M = 3 geometry about an emitter at the origin and a prior sd [m] for it: ``"among"`` (sensors about the
    emitter, 1-1.8 km out) or ``"side"`` (all on one side, 1.5-4 km out, spread ~800 m)."""
    if kind == "among":
        ang = rng.uniform(0.0, 2.0 * np.pi) + np.array([0.0, 2.1, 4.2]) + rng.normal(0.0, 0.3, 3)
        r = rng.uniform(1000.0, 1800.0, 3)
        return np.c_[r * np.cos(ang), r * np.sin(ang)], rng.uniform(30.0, 400.0)
    a = rng.uniform(0.0, 2.0 * np.pi)
    centre = rng.uniform(1500.0, 4000.0) * np.array([np.cos(a), np.sin(a)])
    return centre + rng.normal(0.0, 800.0, (3, 2)), rng.uniform(50.0, 600.0)


def _zoomed(z, sensors, m, P, n=601, zooms=2):
    """Oracle for the Cartesian grid: the posterior's moments on an n x n grid over +-9 prior sds along the prior's
    axes, then ``zooms`` times on an n x n grid along the posterior's axes over the box that holds every node above
    1e-13 of the peak (padded by 3 old spacings): a narrow lobe the first grid shows is resolved by the next."""
    Pi = np.linalg.inv(P)
    lam, V = np.linalg.eigh(P)
    A, c = V * np.sqrt(lam), np.asarray(m, float)
    lo, hi = np.full(2, -9.0), np.full(2, 9.0)
    for it in range(zooms + 1):
        u1, u2 = np.meshgrid(np.linspace(lo[0], hi[0], n), np.linspace(lo[1], hi[1], n), indexing="ij")
        x, y = c[0] + A[0, 0] * u1 + A[0, 1] * u2, c[1] + A[1, 0] * u1 + A[1, 1] * u2
        dx, dy = x - m[0], y - m[1]
        f = neg_log_likelihood_grid(z, sensors, NOISE, 0, x, y)
        f = f + 0.5 * (Pi[0, 0] * dx * dx + 2.0 * Pi[0, 1] * dx * dy + Pi[1, 1] * dy * dy)
        w = np.exp(-(f - f.min()))
        W = w / w.sum()
        mu = np.array([(W * x).sum(), (W * y).sum()])
        ex, ey = x - mu[0], y - mu[1]
        C = np.array([[(W * ex * ex).sum(), (W * ex * ey).sum()], [(W * ex * ey).sum(), (W * ey * ey).sum()]])
        if it == zooms:
            return mu, C
        lp, Vp = np.linalg.eigh(C)
        Ap = Vp * np.sqrt(lp)
        U = np.linalg.solve(Ap, np.stack([ex.ravel(), ey.ravel()]))[:, w.ravel() > 1e-13 * w.max()]
        pad = 3.0 * np.abs(np.linalg.solve(Ap, A * (hi - lo) / (n - 1))).sum(axis=1)
        lo, hi, c, A = U.min(axis=1) - pad, U.max(axis=1) + pad, mu, Ap


@pytest.mark.parametrize("kind", ["among", "side"])
def test_cartesian_posterior_moments_match_a_dense_grid(kind):
    """M = 3 where the tracker takes this grid (40 draws each of sensors, prior and noise, emitter at the origin): at
    least 36 of 40 within 0.1 of the posterior's smallest sd in the mean and 2% in each sd of the zoomed dense
    oracle, no result off by more than 1 sd or 20%. Measured over 16 sets of 40 (seeds 0-7): 38-40 within, the
    rest None (no grid accepted, the tracker then updates with the spread) or a sd up to 5.4% off; never gross.
    Every accepted grid has a spacing of at most 1.5 conditional sds along each line and agrees with the grid before
    it to 2%."""
    rng = np.random.default_rng({"among": 31, "side": 32}[kind])
    good = 0
    for _ in range(40):
        sensors, sd = _three(kind, rng)
        z = simulate_tdoa(sensors, np.zeros(2), NOISE, rng=rng)
        m = rng.normal(0.0, sd, 2)
        rho, q = rng.uniform(-0.7, 0.7), rng.uniform(0.3, 1.0)
        P = np.array([[sd**2, rho * q * sd**2], [rho * q * sd**2, (q * sd) ** 2]])
        got = posterior_moments_cartesian(z, sensors, NOISE, 0, m, P)
        if got is None:
            continue
        mu, C = _zoomed(z, sensors, m, P)
        mean_err = np.abs(got[0] - mu).max() / np.sqrt(np.linalg.eigvalsh(C)[0])
        sd_err = np.abs(np.sqrt(np.diag(got[1]) / np.diag(C)) - 1.0).max()
        assert mean_err <= 1.0 and sd_err <= 0.2, (mean_err, sd_err)
        good += mean_err <= 0.1 and sd_err <= 0.02
    assert good >= 36, good


def _honesty(moments, sensors, m, P, seed, n=400):
    """The NEES of the truth against ``moments``' posterior and its tr C, over ``n`` draws of the emitter from the
    prior ``N(m, P)`` and of a snapshot from the emitter."""
    rng = np.random.default_rng(seed)
    vals, traces = [], []
    for _ in range(n):
        x = rng.multivariate_normal(m, P)
        z = simulate_tdoa(sensors, x, NOISE, rng=rng)
        mu, C = moments(z, sensors, NOISE, 0, m, P)
        e = x - mu
        vals.append(e @ np.linalg.solve(C, e))
        traces.append(np.trace(C))
    return np.array(vals), np.array(traces)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_cartesian_posterior_is_honest_by_monte_carlo(seed):
    """M = 3 beside the swarm, where a snapshot's likelihood has a second peak by the sensors: emitter drawn from a
    400 m x 250 m prior 2.5 km out, snapshot from the emitter, 400 draws; the mean NEES of the truth against the
    posterior is 2 within 4 standard errors (exact for the exact posterior, two peaks or not), and the posterior is
    informative: mean tr C at most half tr P (measured 0.35 at these seeds; the prior itself gives 1)."""
    sensors = np.array([[0.0, 0.0], [1500.0, 0.0], [700.0, 1200.0]])
    P = np.array([[400.0**2, 0.0], [0.0, 250.0**2]])
    vals, traces = _honesty(posterior_moments_cartesian, sensors, np.array([700.0, 3700.0]), P, seed)
    se = vals.std(ddof=1) / np.sqrt(vals.size)
    assert abs(vals.mean() - 2.0) <= 4.0 * se, (vals.mean(), se)
    assert traces.mean() <= 0.5 * np.trace(P)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_posterior_is_honest_by_monte_carlo(seed):
    """Emitter drawn from the prior, snapshot from the emitter: the NEES of the truth against the posterior averages
    2 (exactly, for the exact posterior, whatever its shape). 400 draws at 7 km with a 1.5 km prior: the mean is
    within 4 standard errors of 2 (a 1.3 km-wide prior ~7 km out is where the tracker hands over). An update that
    ignored the snapshot would pass that too, so the posterior must also be informative: mean tr C at most 0.9 tr P
    (measured 0.82-0.83 at these seeds; the prior itself gives 1)."""
    P = np.diag([1500.0**2, 700.0**2])
    vals, traces = _honesty(posterior_moments, SQUARE + [-7000.0, -200.0], np.zeros(2), P, seed)
    se = vals.std(ddof=1) / np.sqrt(vals.size)
    assert abs(vals.mean() - 2.0) <= 4.0 * se, (vals.mean(), se)
    assert traces.mean() <= 0.9 * np.trace(P)


@pytest.mark.parametrize("motion", ["static", "cv"])
def test_conditioning_on_a_gaussian_position_posterior_is_the_kalman_update(motion):
    """With a Gaussian likelihood N(z; p, R) the position posterior is the Kalman one; conditioning the whole state
    on it must give the Kalman update of every state (velocities included) to rounding."""
    cfg = EKFConfig(motion=motion)
    rng = np.random.default_rng(3)
    B = rng.normal(size=(cfg.dim, cfg.dim))
    P = B @ B.T + np.eye(cfg.dim)
    pred = TrackState(rng.normal(size=cfg.dim) * 100.0, P * 1e4)
    H = cfg.H_position
    R = np.array([[900.0, 200.0], [200.0, 400.0]])
    z = H @ pred.x + rng.normal(size=2) * 30.0
    x_kf, P_kf = kf_update(pred.x, pred.P, z, R, H)
    Pp = H @ pred.P @ H.T
    C = np.linalg.inv(np.linalg.inv(Pp) + np.linalg.inv(R))
    mu = C @ (np.linalg.solve(Pp, H @ pred.x) + np.linalg.solve(R, z))
    got = condition_on_position(pred, mu, C)
    np.testing.assert_allclose(got.x, x_kf, rtol=1e-10, atol=1e-8)
    np.testing.assert_allclose(got.P, P_kf, rtol=1e-9, atol=1e-6)
    assert got.k == pred.k


def test_the_tracker_uses_the_posterior_in_the_threshold_region():
    """Default scenario at the Table 1 start with fix_r_at="posterior" (the closed loop's calls: unchecked ML fixes,
    global then from the prediction): a far-field fix that passes the gate moves the track to the posterior's
    moments, not to the fix."""
    sc = paper_scenario()
    sc = dataclasses.replace(sc, ekf=dataclasses.replace(sc.ekf, fix_r_at="posterior"))
    X = sc.start_positions
    rng = np.random.default_rng(11)
    z0 = simulate_tdoa(X, np.zeros(2), sc.noise, rng=rng)
    first = track_step(Tracker(), ml_fix(z0, X, sc.noise, sc.ref, start="global", checks=False), z0, X, sc)
    assert first.status == "initialised"
    pred = first.tracker.prediction
    z = simulate_tdoa(X, np.zeros(2), sc.noise, rng=rng)
    fix = ml_fix(z, X, sc.noise, sc.ref, pred.position, start="local", checks=False)
    out = track_step(first.tracker, fix, z, X, sc)
    assert out.status == "applied"
    mu, C = posterior_moments(z, X, sc.noise, sc.ref, pred.position, pred.position_covariance)
    np.testing.assert_allclose(out.tracker.track.position, mu, rtol=0, atol=1e-9)
    np.testing.assert_allclose(out.tracker.track.position_covariance, C, rtol=1e-12)
    assert np.linalg.norm(out.tracker.track.position - fix.position) > 1.0
    assert predict_state(out.tracker.track, sc.ekf).k == out.tracker.track.k + 1


def test_no_posterior_for_an_emitter_among_the_sensors():
    """A swarm spread on a 3 km orbit with the prior at its centre: the prior's mean is within one aperture of the
    centroid, where the grid leaves nodes out, so the update declines (None) rather than miss the prior's core."""
    from tdoa.geometry import uaa

    sensors = uaa(4, 3000.0)
    z = simulate_tdoa(sensors, np.array([100.0, 50.0]), NOISE, rng=np.random.default_rng(0))
    assert posterior_moments(z, sensors, NOISE, 0, np.array([100.0, 0.0]), np.diag([1e4, 4e3])) is None
    far = SQUARE + [-7000.0, -200.0]
    z = simulate_tdoa(far, np.zeros(2), NOISE, rng=np.random.default_rng(0))
    assert posterior_moments(z, far, NOISE, 0, np.zeros(2), np.diag([1e6, 2.5e5])) is not None


def test_m3_tracker_takes_the_cartesian_grid_near_the_swarm_and_the_polar_grid_far():
    """M = 3, a threshold-region fix (its spread replaces R) that passes the gate: with the prediction 2.1 apertures
    from the sensors' centroid the track becomes the Cartesian grid's posterior, at 7.1 apertures the polar grid's
    (tracker.FAR_APERTURES = 3)."""
    from tdoa.estimators.ekf import TrackState
    from tdoa.geometry import centroid_aperture
    from tdoa.tracker import FAR_APERTURES, bound_r, fix_r

    sc = paper_scenario(M=3)
    X = np.array([[0.0, 0.0], [1500.0, 0.0], [700.0, 1200.0]])
    cases = (
        (np.array([700.0, 4000.0]), np.array([800.0, 3600.0]), np.diag([500.0**2, 700.0**2]), False),
        (np.array([700.0, 12000.0]), np.array([900.0, 11000.0]), np.diag([800.0**2, 2500.0**2]), True),
    )
    (gx, gy), aperture = centroid_aperture(X)
    for emitter, mean, P, far in cases:
        assert bool(np.hypot(mean[0] - gx, mean[1] - gy) >= FAR_APERTURES * aperture) is far
        z = simulate_tdoa(X, emitter, sc.noise, rng=np.random.default_rng(4))
        pred = TrackState(mean, P)
        fix = ml_fix(z, X, sc.noise, sc.ref, mean, start="local", checks=False)
        assert fix_r(pred, bound_r(pred, fix.position, X, sc), fix, z, X, sc) is not None
        out = track_step(Tracker(pred, pred, mean, 0), fix, z, X, sc)
        assert out.status == "applied"
        grid = posterior_moments if far else posterior_moments_cartesian
        mu, C = grid(z, X, sc.noise, sc.ref, mean, P)
        np.testing.assert_allclose(out.tracker.track.position, mu, rtol=0, atol=1e-9)
        np.testing.assert_allclose(out.tracker.track.position_covariance, C, rtol=1e-12)
