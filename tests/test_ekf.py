"""EKF tracking (tdoa.estimators.ekf): updates and predict against oracles, NEES consistency, validation.

Oracles: eq (43) in information form through ``tdoa.fim.posterior_covariance`` /
``fim``, the literal eq (40-42), and a dense textbook EKF written here whose
Jacobian comes from complex-step derivatives of the public measurement model
(``tests.oracle.model_derivatives``), sharing no code with the module's ``H = T U``.

Tolerances: every update is a few products of matrices of size <= 4 and one
inverse of ``S = H P H^T + R``, so the rounding error is of order ``kappa(S) eps``.
Here ``kappa(S) <= 30`` and the largest error observed over all geometries, modes
and motions is 6e-14 (the far-field Table 1 start, tdoa mode); TOL = 1e-12 relative
to the largest entry leaves a 15x margin and still catches the smallest modelling
slip in view: J2 at 3 km is 1e-4 of J, and an R taken at the fix instead of the
prediction changes it by ~1e-2.
"""

from __future__ import annotations

import dataclasses

import filterpy.kalman
import numpy as np
import pytest
from filterpy.common import Q_discrete_white_noise
from scipy.stats import chi2

from tdoa import (
    ConstantNoise,
    DistanceDependentNoise,
    crlb,
    difference_matrix,
    fim,
    posterior_covariance,
    simulate_tdoa,
    tdoa_covariance,
    tdoa_mean,
    uaa,
)
from tdoa.estimators.ekf import (
    EKFConfig,
    EKFStep,
    TrackState,
    UpdateStatus,
    ekf_init,
    ekf_predict,
    ekf_step,
    ekf_update,
)
from tdoa.paper import TABLE1_UAV_START
from tests.oracle import model_derivatives, rel_err

NOISE = DistanceDependentNoise.from_sigma0(10.0, 1000.0)  # sigma = 10 m inside 1 km, 0.01 r beyond
SENSORS = uaa(4, 3000.0, theta0=0.3)  # UAA of 4 sensors at 3 km around the track start
TOL = 1e-12
V0 = 50.0 / np.sqrt(2.0)
X1 = np.array([0.0, V0, 0.0, V0])  # paper §5.4: x_t(1) = [0, 50/sqrt2, 0, 50/sqrt2]


def _geometries():
    """(sensors, predicted position, position std [m]) for a near-field UAA, random layouts, and the far field."""
    rng = np.random.default_rng(2024)
    out = [(SENSORS, np.array([140.0, -90.0]), 30.0)]
    for M in (3, 4, 5, 6, 8):
        out.append((rng.uniform(-5000, 5000, (M, 2)), rng.uniform(-1000, 1000, 2), 60.0))
    out.append((TABLE1_UAV_START, np.array([300.0, -200.0]), 3000.0))
    return out


GEOMETRIES = _geometries()


def _predicted(rng, motion, position, pos_std, vel_std=8.0):
    """A TrackState with a random correlated SPD covariance (the role of P_{k+1|k})."""
    n = 2 if motion == "static" else 4
    B = rng.normal(size=(n, n))
    C = B @ B.T + n * np.eye(n)
    d = 1.0 / np.sqrt(np.diag(C))
    C = C * d[:, None] * d[None, :]
    std = np.full(n, pos_std) if n == 2 else np.array([pos_std, vel_std, pos_std, vel_std])
    P = C * std[:, None] * std[None, :]
    P = 0.5 * (P + P.T)
    x = position.copy() if n == 2 else np.array([position[0], 30.0, position[1], -20.0])
    return TrackState(x, P, 5)


def _textbook_update(state, fix_or_z, sensors, noise, mode, ref=0):
    """Dense EKF: K = P H^T (H P H^T + R)^-1, x + K (z - h(x)), (I - K H) P; H by complex step."""
    n = state.x.shape[0]
    pos = [0, 1] if n == 2 else [0, 2]
    p = state.x[pos]
    H = np.zeros((2 if mode == "fix" else len(sensors) - 1, n))
    if mode == "fix":
        H[[0, 1], pos] = 1.0
        h = p
        R = np.linalg.inv(fim(sensors, p, noise))
    else:
        h, R, dmu, _ = model_derivatives(sensors, p, noise, ref=ref)
        H[:, pos[0]], H[:, pos[1]] = dmu
    S = H @ state.P @ H.T + R
    K = state.P @ H.T @ np.linalg.inv(S)
    return state.x + K @ (fix_or_z - h), (np.eye(n) - K @ H) @ state.P


# ---------------------------------------------------------------- update oracles


@pytest.mark.parametrize("g", range(len(GEOMETRIES)))
def test_fix_update_static_is_eq43_information_form(g):
    """Static fix update: P = (P^-1 + J)^-1 (eq 43, posterior_covariance), x = P (P_pred^-1 x_pred + J fix)."""
    sensors, position, std = GEOMETRIES[g]
    rng = np.random.default_rng(g)
    cfg = EKFConfig(motion="static", update="fix")
    for _ in range(10):
        pred = _predicted(rng, "static", position, std)
        fix = position + rng.normal(0.0, std, 2)
        out = ekf_update(pred, cfg, sensors=sensors, noise=NOISE, fix=fix)
        J = fim(sensors, pred.position, NOISE)  # at the predicted position, not at the fix
        P_post = posterior_covariance(pred.P, J)
        x_post = P_post @ (np.linalg.solve(pred.P, pred.x) + J @ fix)
        assert out.applied and out.status is UpdateStatus.APPLIED
        assert rel_err(out.state.P, P_post) <= TOL
        assert np.abs(out.state.x - x_post).max() <= TOL * np.abs(x_post).max()
        # the literal eq (40)-(42): K = P (P + J^-1)^-1, P = (I - K) P, x = x + K (fix - x)
        K = pred.P @ np.linalg.inv(pred.P + crlb(sensors, pred.position, NOISE))
        assert rel_err(out.state.P, (np.eye(2) - K) @ pred.P) <= TOL
        assert np.abs(out.state.x - (pred.x + K @ (fix - pred.x))).max() <= TOL * np.abs(x_post).max()


@pytest.mark.parametrize("g", range(len(GEOMETRIES)))
def test_tdoa_update_static_covariance_is_posterior_with_j1(g):
    """Static tdoa update: P = (P^-1 + J1(x_pred))^-1 with J1 = fim(..., variance_term=False) (eq 43 without J2)."""
    sensors, position, std = GEOMETRIES[g]
    rng = np.random.default_rng(100 + g)
    cfg = EKFConfig(motion="static", update="tdoa")
    for ref in range(len(sensors)):
        pred = _predicted(rng, "static", position, std)
        z = simulate_tdoa(sensors, position, NOISE, ref=ref, rng=rng)
        out = ekf_update(pred, cfg, sensors=sensors, noise=NOISE, ref=ref, z=z)
        J1 = fim(sensors, pred.position, NOISE, variance_term=False)
        assert out.applied
        assert rel_err(out.state.P, posterior_covariance(pred.P, J1)) <= TOL


@pytest.mark.parametrize("mode", ["fix", "tdoa"])
@pytest.mark.parametrize("motion", ["static", "cv"])
@pytest.mark.parametrize("g", range(len(GEOMETRIES)))
def test_update_matches_dense_textbook_ekf(g, motion, mode):
    """Both modes, both motions: mean and covariance equal a dense textbook EKF with a complex-step Jacobian."""
    sensors, position, std = GEOMETRIES[g]
    rng = np.random.default_rng(200 + g)
    cfg = EKFConfig(motion=motion, update=mode)
    ref = g % len(sensors)
    for _ in range(5):
        pred = _predicted(rng, motion, position, std)
        meas = (
            position + rng.normal(0.0, std, 2)
            if mode == "fix"
            else simulate_tdoa(sensors, position, NOISE, ref=ref, rng=rng)
        )
        out = ekf_update(pred, cfg, sensors=sensors, noise=NOISE, ref=ref, z=meas, fix=meas)
        x_ref, P_ref = _textbook_update(pred, meas, sensors, NOISE, mode, ref=ref)
        assert rel_err(out.state.P, P_ref) <= TOL
        assert np.abs(out.state.x - x_ref).max() <= TOL * np.abs(x_ref).max()
        np.testing.assert_array_equal(out.state.P, out.state.P.T)
        assert out.state.k == pred.k  # an update does not advance time


@pytest.mark.parametrize("mode", ["fix", "tdoa"])
def test_cv_update_position_block_is_eq43(mode):
    """CV: the posterior position block is (P_pos^-1 + J)^-1, J = J1 + J2 (fix) or J1 (tdoa), at x_pred."""
    rng = np.random.default_rng(7)
    cfg = EKFConfig(motion="cv", update=mode)
    for sensors, position, std in GEOMETRIES:
        pred = _predicted(rng, "cv", position, std)
        meas = position + 5.0 if mode == "fix" else simulate_tdoa(sensors, position, NOISE, rng=rng)
        out = ekf_update(pred, cfg, sensors=sensors, noise=NOISE, z=meas, fix=meas)
        J = fim(sensors, pred.position, NOISE, variance_term=mode == "fix")
        assert rel_err(out.state.position_covariance, posterior_covariance(pred.position_covariance, J)) <= TOL


def test_fix_update_without_variance_term_uses_j1():
    """variance_term=False makes the fix mode's R = J1^-1, the same covariance as the tdoa mode."""
    rng = np.random.default_rng(3)
    sensors, position, std = GEOMETRIES[-1]  # far field, where J2 dominates J1
    pred = _predicted(rng, "static", position, std)
    fix = ekf_update(pred, EKFConfig(update="fix", variance_term=False), sensors=sensors, noise=NOISE, fix=position)
    z = simulate_tdoa(sensors, position, NOISE, rng=rng)
    tdoa = ekf_update(pred, EKFConfig(update="tdoa"), sensors=sensors, noise=NOISE, z=z)
    full = ekf_update(pred, EKFConfig(update="fix"), sensors=sensors, noise=NOISE, fix=position)
    assert rel_err(fix.state.P, tdoa.state.P) <= TOL
    assert np.linalg.eigvalsh(fix.state.P - full.state.P).min() > 0.0  # J2 > 0 adds information


def test_tdoa_update_does_not_depend_on_reference():
    """The same TOAs expressed with any reference sensor give the same posterior (a full-rank re-basing of z)."""
    rng = np.random.default_rng(11)
    sensors, position, std = GEOMETRIES[3]
    pred = _predicted(rng, "cv", position, std)
    M = len(sensors)
    toa = np.linalg.norm(position - sensors, axis=1) + rng.normal(0.0, 20.0, M)
    cfg = EKFConfig(motion="cv", update="tdoa")
    posts = [
        ekf_update(pred, cfg, sensors=sensors, noise=NOISE, ref=ref, z=difference_matrix(M, ref) @ toa).state
        for ref in range(M)
    ]
    for post in posts[1:]:
        assert rel_err(post.P, posts[0].P) <= TOL
        assert np.abs(post.x - posts[0].x).max() <= TOL * np.abs(posts[0].x).max()


def test_tdoa_update_uses_engine_measurement_model():
    """A noiseless z at the predicted position leaves the mean unchanged (h = tdoa_mean), R = tdoa_covariance."""
    rng = np.random.default_rng(5)
    sensors, position, std = GEOMETRIES[2]
    pred = _predicted(rng, "cv", position, std)
    z = tdoa_mean(sensors, pred.position, ref=1)
    out = ekf_update(pred, EKFConfig(motion="cv", update="tdoa"), sensors=sensors, noise=NOISE, ref=1, z=z)
    np.testing.assert_allclose(out.state.x, pred.x, rtol=0, atol=1e-9)  # z ~ 1e3 m: rounding ~ 1e-12 m
    _, R, _, _ = model_derivatives(sensors, pred.position, NOISE, ref=1)
    np.testing.assert_array_equal(R, tdoa_covariance(sensors, pred.position, NOISE, ref=1))


# ---------------------------------------------------------------- predict and init


def test_cv_transition_and_process_noise_match_eq61_and_filterpy():
    """CV: F is eq (61) with dt; Q is filterpy's Q_discrete_white_noise(2, dt, var, block_size=2), [x, vx, y, vy]."""
    dt, q = 0.7, 2.5
    cfg = EKFConfig(motion="cv", dt=dt, accel_var=q)
    F = np.array([[1, dt, 0, 0], [0, 1, 0, 0], [0, 0, 1, dt], [0, 0, 0, 1]], dtype=float)
    a, b, c = q * dt**4 / 4, q * dt**3 / 2, q * dt**2
    Q = np.array([[a, b, 0, 0], [b, c, 0, 0], [0, 0, a, b], [0, 0, b, c]])
    np.testing.assert_array_equal(cfg.F, F)
    np.testing.assert_allclose(cfg.Q, Q, rtol=1e-15, atol=0)
    np.testing.assert_array_equal(cfg.Q, Q_discrete_white_noise(dim=2, dt=dt, var=q, block_size=2))
    rng = np.random.default_rng(1)
    state = _predicted(rng, "cv", np.array([10.0, 20.0]), 40.0)
    pred = ekf_predict(state, cfg)
    np.testing.assert_allclose(pred.x, F @ state.x, rtol=1e-15)
    np.testing.assert_allclose(pred.P, F @ state.P @ F.T + Q, rtol=1e-14)
    assert pred.k == state.k + 1
    np.testing.assert_allclose(pred.position, state.position + dt * state.x[[1, 3]], rtol=1e-15)


def test_static_predict_adds_random_walk_variance():
    """Static: F = I, Q = position_var I; with position_var = 0 only k changes."""
    rng = np.random.default_rng(2)
    state = _predicted(rng, "static", np.array([1.0, 2.0]), 40.0)
    pred = ekf_predict(state, EKFConfig(position_var=4.0))
    np.testing.assert_array_equal(pred.x, state.x)
    np.testing.assert_allclose(pred.P, state.P + 4.0 * np.eye(2), rtol=1e-15)
    still = ekf_predict(state, EKFConfig())
    np.testing.assert_array_equal(still.P, state.P)
    assert still.k == state.k + 1
    # the exactly static emitter skips the products: bit for bit filterpy's predict, symmetrised as every state
    x, P = filterpy.kalman.predict(state.x, state.P, EKFConfig().F, EKFConfig().Q)
    np.testing.assert_array_equal(still.x, x)
    np.testing.assert_array_equal(still.P, 0.5 * (P + P.T))


@pytest.mark.parametrize("motion", ["static", "cv"])
def test_init_places_fix_and_inflated_crlb(motion):
    """ekf_init: position = fix, position block = init_inflation * C0, cv velocity 0 with init_velocity_std^2."""
    fix = np.array([120.0, -45.0])
    C0 = crlb(SENSORS, fix, NOISE)
    cfg = EKFConfig(motion=motion, init_inflation=2.0, init_velocity_std=80.0)
    state = ekf_init(fix, C0, cfg)
    assert state.k == 0
    np.testing.assert_array_equal(state.position, fix)
    np.testing.assert_array_equal(state.position_covariance, 2.0 * C0)
    if motion == "cv":
        np.testing.assert_array_equal(state.x[[1, 3]], 0.0)
        P = np.zeros((4, 4))
        P[np.ix_([0, 2], [0, 2])] = 2.0 * C0
        P[1, 1] = P[3, 3] = 80.0**2
        np.testing.assert_array_equal(state.P, P)


def test_states_are_immutable_and_inputs_untouched():
    """TrackState arrays are read-only copies; init, predict and update never change their arguments."""
    fix = np.array([10.0, 20.0])
    C0 = crlb(SENSORS, fix, NOISE)
    cfg = EKFConfig(motion="cv", update="fix")
    state = ekf_init(fix, C0, cfg)
    fix[0] = 999.0
    assert state.position[0] == 10.0
    with pytest.raises(ValueError, match="read-only"):
        state.x[0] = 1.0
    with pytest.raises(ValueError, match="read-only"):
        state.P[0, 0] = 1.0
    with pytest.raises(ValueError, match="read-only"):
        cfg.Q[0, 0] = 1.0
    x0, P0 = state.x.copy(), state.P.copy()
    out = ekf_step(state, cfg, sensors=SENSORS, noise=NOISE, fix=np.array([15.0, 25.0]))
    np.testing.assert_array_equal(state.x, x0)
    np.testing.assert_array_equal(state.P, P0)
    assert out.state.k == 1 and state.k == 0


# ---------------------------------------------------------------- skipped updates


@pytest.mark.parametrize("mode", ["fix", "tdoa"])
def test_missing_measurement_returns_prediction(mode):
    """fix=None / z=None (e.g. the SDP failed): the step returns the predicted state, applied is False."""
    cfg = EKFConfig(motion="cv", update=mode)
    state = ekf_init([10.0, 20.0], crlb(SENSORS, np.array([10.0, 20.0]), NOISE), cfg)
    z = simulate_tdoa(SENSORS, np.array([0.0, 0.0]), NOISE, rng=np.random.default_rng(0))
    other = {"z": z} if mode == "fix" else {"fix": np.zeros(2)}  # the unused measurement is ignored
    out = ekf_step(state, cfg, sensors=SENSORS, noise=NOISE, **other)
    pred = ekf_predict(state, cfg)
    assert isinstance(out, EKFStep) and not out.applied and out.status is UpdateStatus.NO_MEASUREMENT
    np.testing.assert_array_equal(out.state.x, pred.x)
    np.testing.assert_array_equal(out.state.P, pred.P)
    assert out.state.k == 1


def test_singular_fim_skips_fix_update():
    """Sensors collinear with the predicted position: J is singular, the fix update is skipped with a status."""
    line = np.array([np.cos(0.4), np.sin(0.4)])
    p = np.array([50.0, 80.0])
    sensors = p + np.array([1500.0, 2600.0, -3100.0, 4800.0])[:, None] * line
    pred = TrackState(p, 100.0 * np.eye(2), 3)
    for noise in (ConstantNoise(10.0), NOISE):
        out = ekf_update(pred, EKFConfig(update="fix"), sensors=sensors, noise=noise, fix=p + 1.0)
        assert out.status is UpdateStatus.SINGULAR_FIM and not out.applied
        assert out.state is pred


@pytest.mark.parametrize("mode", ["fix", "tdoa"])
def test_prediction_on_a_sensor_skips_update(mode):
    """A predicted position exactly on a sensor gives SENSOR_AT_PREDICTION, not a crash or NaN."""
    pred = TrackState(SENSORS[2].copy(), 100.0 * np.eye(2), 3)
    z = np.zeros(3)
    out = ekf_update(pred, EKFConfig(update=mode), sensors=SENSORS, noise=NOISE, z=z, fix=np.zeros(2))
    assert out.status is UpdateStatus.SENSOR_AT_PREDICTION and out.state is pred


# ---------------------------------------------------------------- NEES consistency


def _track(seed, motion, mode, *, filter_accel_var, truth_accel_var, n_runs, n_steps):
    """NEES (n_runs, n_steps) of a tracker fed with efficient fixes or TDOA draws at the truth."""
    assert motion == "cv" or truth_accel_var == 0.0
    cfg = EKFConfig(motion=motion, update=mode, accel_var=filter_accel_var)
    truth_cfg = EKFConfig(motion=motion, accel_var=truth_accel_var)
    # DWNA truth: w = G a, a ~ N(0, truth_accel_var I) per axis, so cov(w) = truth_cfg.Q (rank 2, no Cholesky)
    G = np.kron(np.eye(2), [[0.5 * truth_cfg.dt**2], [truth_cfg.dt]]) * np.sqrt(truth_accel_var)
    if motion == "cv":
        np.testing.assert_allclose(G @ G.T, truth_cfg.Q, rtol=1e-15, atol=0)
    nees = np.empty((n_runs, n_steps))
    for run, ss in enumerate(np.random.SeedSequence(seed).spawn(n_runs)):
        rng = np.random.default_rng(ss)
        truth = X1.copy() if motion == "cv" else np.array([250.0, -400.0])
        pos = truth[::2] if motion == "cv" else truth
        # the first fix: an efficient estimate, truth + N(0, J^-1) at the truth
        fix = pos + np.linalg.cholesky(crlb(SENSORS, pos, NOISE)) @ rng.standard_normal(2)
        state = ekf_init(fix, crlb(SENSORS, fix, NOISE), cfg)
        for k in range(n_steps):
            truth = truth_cfg.F @ truth
            if truth_accel_var > 0:
                truth = truth + G @ rng.standard_normal(2)
            pos = truth[::2] if motion == "cv" else truth
            if mode == "fix":
                meas = {"fix": pos + np.linalg.cholesky(crlb(SENSORS, pos, NOISE)) @ rng.standard_normal(2)}
            else:
                meas = {"z": simulate_tdoa(SENSORS, pos, NOISE, rng=rng)}
            out = ekf_step(state, cfg, sensors=SENSORS, noise=NOISE, **meas)
            assert out.applied
            state = out.state
            err = state.x - truth
            nees[run, k] = err @ np.linalg.solve(state.P, err)
    return nees


def _check_consistent(nees, dim, skip):
    """The two NEES criteria (Bar-Shalom 2001 §5.4.2) on NEES of shape (n_runs, n_steps).

    Per step: the run-averaged NEES lies in the two-sided 99% band of chi2(n_runs dim) / n_runs
    at >= 95% of the steps after ``skip``. Steps of one run are strongly correlated (with
    Q = 0 the estimate is a least-squares fit of all past fixes), so this criterion has
    a false-alarm rate of a few per cent per seed even for a consistent filter. Per run:
    the time-averaged NEES of independent runs has mean ``dim`` within 3 standard errors.
    """
    n_runs = nees.shape[0]
    lo, hi = chi2.ppf([0.005, 0.995], n_runs * dim) / n_runs
    avg = nees[:, skip:].mean(axis=0)
    frac = float(np.mean((avg >= lo) & (avg <= hi)))
    assert frac >= 0.95, (frac, (lo, hi), avg)
    per_run = nees[:, skip:].mean(axis=1)
    se = per_run.std(ddof=1) / np.sqrt(n_runs)
    assert abs(per_run.mean() - dim) <= 3.0 * se, (per_run.mean(), se)


N_RUNS, N_STEPS, SKIP, SEED = 100, 50, 5, 0


@pytest.mark.parametrize("mode", ["fix", "tdoa"])
def test_cv_nees_consistent_on_straight_track_with_zero_q(mode):
    """CV filter, Q = 0, on the paper's exactly straight 50 m/s track: NEES consistent (chi-square band, 100 runs).

    Q = 0 is the exact model of the §5.4 truth (eq 60 with v(k) = 0); a Q > 0 filter on
    that track is conservative (test below). Steps 1-5 are skipped: the zero-velocity
    prior (100 m/s std against a 35 m/s true speed per axis) is conservative until
    the fixes outweigh it (velocity variance from fixes ~ 12 sigma^2 / k^3).
    """
    nees = _track(SEED, "cv", mode, filter_accel_var=0.0, truth_accel_var=0.0, n_runs=N_RUNS, n_steps=N_STEPS)
    _check_consistent(nees, 4, SKIP)


@pytest.mark.parametrize("mode", ["fix", "tdoa"])
def test_cv_nees_consistent_with_matched_process_noise(mode):
    """CV filter, accel_var = 1 m^2/s^4, on truth simulated with that same Q: NEES consistent (100 runs)."""
    nees = _track(SEED, "cv", mode, filter_accel_var=1.0, truth_accel_var=1.0, n_runs=N_RUNS, n_steps=N_STEPS)
    _check_consistent(nees, 4, SKIP)


@pytest.mark.parametrize("mode", ["fix", "tdoa"])
def test_cv_filter_with_q_is_conservative_on_exactly_straight_track(mode):
    """A Q > 0 filter on a noise-free straight track overstates its error: average NEES well below 4."""
    nees = _track(SEED, "cv", mode, filter_accel_var=1.0, truth_accel_var=0.0, n_runs=N_RUNS, n_steps=N_STEPS)
    per_run = nees[:, SKIP:].mean(axis=1)
    assert per_run.mean() + 3.0 * per_run.std(ddof=1) / np.sqrt(N_RUNS) < 0.75 * 4


@pytest.mark.parametrize("mode", ["fix", "tdoa"])
def test_static_nees_consistent_on_static_emitter(mode):
    """Static filter (Q = 0) on a static emitter: NEES consistent from the first update on (100 runs)."""
    nees = _track(SEED, "static", mode, filter_accel_var=0.0, truth_accel_var=0.0, n_runs=N_RUNS, n_steps=N_STEPS)
    _check_consistent(nees, 2, 0)


def test_same_seed_same_track():
    """Determinism: the same seed gives bit-identical NEES; another seed does not."""
    kw = dict(filter_accel_var=1.0, truth_accel_var=1.0, n_runs=3, n_steps=10)
    a = _track(9, "cv", "tdoa", **kw)
    np.testing.assert_array_equal(a, _track(9, "cv", "tdoa", **kw))
    assert not np.array_equal(a, _track(10, "cv", "tdoa", **kw))


def test_config_is_recordable():
    """EKFConfig is hashable and dataclasses.asdict gives exactly its ten settings (F, Q, H are derived)."""
    cfg = EKFConfig(motion="cv", update="tdoa", accel_var=0.5)
    cfg.Q  # compute a derived matrix first: it must not leak into the record
    assert dataclasses.asdict(cfg) == {
        "motion": "cv",
        "update": "tdoa",
        "dt": 1.0,
        "position_var": 0.0,
        "accel_var": 0.5,
        "init_velocity_std": 100.0,
        "init_inflation": 1.0,
        "variance_term": True,
        "fix_r_at": "prediction",
        "accumulate": False,
    }
    assert cfg == EKFConfig(motion="cv", update="tdoa", accel_var=0.5) and len({cfg, dataclasses.replace(cfg)}) == 1
    np.testing.assert_array_equal(dataclasses.replace(cfg, accel_var=2.0).Q, 4.0 * cfg.Q)


# ---------------------------------------------------------------- validation


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"motion": "ca"}, "motion must be"),
        ({"update": "sdp"}, "update must be"),
        ({"dt": 0.0}, "dt must be"),
        ({"dt": float("nan")}, "dt must be"),
        ({"position_var": -1.0}, "position_var must be"),
        ({"accel_var": float("inf")}, "accel_var must be"),
        ({"accel_var": "big"}, "accel_var must be"),
        ({"init_velocity_std": 0.0}, "init_velocity_std must be"),
        ({"init_inflation": 0.5}, "init_inflation must be"),
        ({"variance_term": 1}, "variance_term must be"),
    ],
)
def test_bad_config_raises(kwargs, match):
    """Invalid EKFConfig fields raise ValueError naming the field."""
    with pytest.raises(ValueError, match=match):
        EKFConfig(**kwargs)


def _good():
    cfg = EKFConfig(motion="cv", update="tdoa")
    return cfg, ekf_init([0.0, 0.0], 100.0 * np.eye(2), cfg)


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda cfg, st: ekf_init([0.0, 0.0, 1.0], np.eye(2), cfg), "fix_position must have shape"),
        (lambda cfg, st: ekf_init([0.0, np.nan], np.eye(2), cfg), "fix_position must be finite"),
        (lambda cfg, st: ekf_init([0.0, 0.0], np.eye(3), cfg), "fix_covariance must be"),
        (lambda cfg, st: ekf_init([0.0, 0.0], np.full((2, 2), np.inf), cfg), "fix_covariance must be"),
        (lambda cfg, st: ekf_init([0.0, 0.0], [[1.0, 2.0], [2.0, 1.0]], cfg), "positive definite"),
        (lambda cfg, st: ekf_init([0.0, 0.0], [[1.0, 0.5], [0.0, 1.0]], cfg), "symmetric"),
        (lambda cfg, st: ekf_init([0.0, 0.0], np.eye(2), "cv"), "config must be"),
        (lambda cfg, st: ekf_predict(st, EKFConfig(motion="static")), "state must have 2 states"),
        (lambda cfg, st: ekf_predict((st.x, st.P), cfg), "state must be a TrackState"),
        (lambda cfg, st: ekf_step(st, cfg, sensors=SENSORS, noise=NOISE, z=np.zeros(4)), "z must be"),
        (lambda cfg, st: ekf_step(st, cfg, sensors=SENSORS, noise=NOISE, z=[0.0, np.nan, 0.0]), "z must be"),
        (
            lambda cfg, st: ekf_step(st, EKFConfig(motion="cv"), sensors=SENSORS, noise=NOISE, fix=[1.0]),
            "fix must be",
        ),
        (lambda cfg, st: ekf_step(st, cfg, sensors=SENSORS[:2], noise=NOISE, z=np.zeros(1)), "sensors must hold"),
        (lambda cfg, st: ekf_step(st, cfg, sensors=SENSORS[None], noise=NOISE, z=np.zeros(3)), "sensors must be one"),
        (lambda cfg, st: ekf_step(st, cfg, sensors=SENSORS, noise=10.0, z=np.zeros(3)), "noise must be"),
        (lambda cfg, st: ekf_step(st, cfg, sensors=SENSORS, noise=NOISE, ref=4, z=np.zeros(3)), "ref must be"),
        (lambda cfg, st: TrackState(np.zeros(3), np.eye(3)), "x must have shape"),
        (lambda cfg, st: TrackState(np.zeros(4), np.eye(2)), "P must have shape"),
        (lambda cfg, st: TrackState(np.zeros(2), np.full((2, 2), np.nan)), "x and P must be finite"),
        (lambda cfg, st: TrackState(np.zeros(2), np.eye(2), -1), "k must be"),
        (lambda cfg, st: TrackState(["a", "b"], np.eye(2)), "x must be a numeric state"),
        (lambda cfg, st: TrackState(np.zeros(2), "eye"), "P must be a numeric covariance"),
    ],
)
def test_bad_input_raises(call, match):
    """Bad arguments raise ValueError naming the parameter and the expected form."""
    cfg, st = _good()
    with pytest.raises(ValueError, match=match):
        call(cfg, st)


@pytest.mark.parametrize("variance_term", [True, False])
def test_fix_update_with_r_at_the_fix(variance_term):
    """fix_r_at='fix': the posterior is (P^-1 + J(fix))^-1, J evaluated at the fix instead of the prediction."""
    from tdoa import DistanceDependentNoise, fim, posterior_covariance, uaa

    noise = DistanceDependentNoise.from_sigma0(10.0, 1000.0)
    sensors = uaa(4, 3000.0, center=(200.0, -100.0))
    cfg = EKFConfig(variance_term=variance_term, fix_r_at="fix")
    state = ekf_init(np.array([150.0, -60.0]), np.diag([4e4, 9e4]), cfg)
    fix = np.array([900.0, 400.0])
    out = ekf_update(state, cfg, sensors=sensors, noise=noise, fix=fix)
    expected = posterior_covariance(state.P, fim(sensors, fix, noise, variance_term=variance_term))
    np.testing.assert_allclose(out.state.P, expected, rtol=1e-12)
    at_pred = ekf_update(state, dataclasses.replace(cfg, fix_r_at="prediction"), sensors=sensors, noise=noise, fix=fix)
    assert not np.allclose(at_pred.state.P, out.state.P, rtol=1e-3)
    # "likelihood": the EKF alone has no snapshot for a spread, so it evaluates J at the prediction
    at_lik = ekf_update(state, dataclasses.replace(cfg, fix_r_at="likelihood"), sensors=sensors, noise=noise, fix=fix)
    np.testing.assert_array_equal(at_lik.state.P, at_pred.state.P)
    with pytest.raises(ValueError, match="fix_r_at must be"):
        EKFConfig(fix_r_at="truth")


@pytest.mark.parametrize("motion", ["static", "cv"])
@pytest.mark.parametrize("mode", ["fix", "tdoa"])
@pytest.mark.parametrize("fix_r_at", ["prediction", "fix"])
def test_checked_entry_points_equal_the_public_functions(motion, mode, fix_r_at):
    """predict_state / update_state (the closed loop's entries, inputs checked once per episode) give exactly
    the states of ekf_predict / ekf_update."""
    from tdoa.estimators.ekf import predict_state, update_state

    cfg = EKFConfig(motion=motion, update=mode, fix_r_at=fix_r_at, position_var=4.0)
    rng = np.random.default_rng(9)
    for s, p, std in GEOMETRIES:
        state = ekf_init(p, std**2 * np.eye(2), cfg)
        pred, own = ekf_predict(state, cfg), predict_state(state, cfg)
        np.testing.assert_array_equal(own.x, pred.x)
        np.testing.assert_array_equal(own.P, pred.P)
        assert own.k == pred.k and not own.P.flags.writeable
        truth = p + rng.normal(0.0, std, 2)
        meas = simulate_tdoa(s, truth, NOISE, rng=rng) if mode == "tdoa" else truth + rng.normal(0.0, 10.0, 2)
        a = ekf_update(pred, cfg, sensors=s, noise=NOISE, z=meas, fix=meas)
        b = update_state(pred, cfg, s, NOISE, 0, meas)
        assert a.status is b.status
        np.testing.assert_array_equal(a.state.x, b.state.x)
        np.testing.assert_array_equal(a.state.P, b.state.P)
