"""The track bound against independent oracles: weighted least squares (static), the stacked batch model (constant
velocity, no process noise), the batch model over the acceleration sequence and a Kalman filter (process noise)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from filterpy.kalman import predict as kf_predict
from filterpy.kalman import update as kf_update

from tdoa import fim, paper_noise
from tdoa.dynamics import cv_transition, emitter_trajectory
from tdoa.paper import TABLE1_UAV_START
from tdoa.scenario import paper_scenario
from tdoa.track_bound import TrackModel, efficient_track_errors, scenario_track_bound, track_bound, track_bound_trace

N_STEPS = 30


def _far_field_J(n=N_STEPS, *, seed=0, emitter_velocity=(0.0, 0.0)):
    """Snapshot FIMs (n, 2, 2) of the Table 1 swarm flying at 150 m/s towards the emitter with a random wobble:
    far-field geometries, ill-conditioned (range information from J2 only)."""
    rng = np.random.default_rng(seed)
    truth = emitter_trajectory(np.array([0.0, emitter_velocity[0], 0.0, emitter_velocity[1]]), n, 1.0)[:, [0, 2]]
    centre = TABLE1_UAV_START.mean(axis=0)
    heading = np.arctan2(-centre[1], -centre[0]) + rng.normal(0.0, 0.3, n)
    steps = 150.0 * np.stack([np.cos(heading), np.sin(heading)], -1)
    sensors = TABLE1_UAV_START[None] + np.concatenate([np.zeros((1, 2)), np.cumsum(steps[:-1], axis=0)])[:, None]
    return fim(sensors, truth, paper_noise()), sensors, truth


def _stacked_cv_bound(J, k, dt, accel_std=0.0):
    """Oracle: position bound at step k (1-based) from the batch linear model over theta = (x_1, v_1..v_{k-1}):
    x_j = F^(j-1) x_1 + sum_{i<j} F^(j-1-i) G v_i, z_j = H x_j + noise of information J_j, v_i ~ N(0, s^2 I)."""
    F = cv_transition(dt)
    G = np.array([[0.5 * dt * dt, 0.0], [dt, 0.0], [0.0, 0.5 * dt * dt], [0.0, dt]])  # eq (60)'s gain, written out
    H = np.zeros((2, 4))
    H[0, 0] = H[1, 2] = 1.0
    n_theta = 4 + 2 * (k - 1)

    def state_map(j):  # x_j = A_j theta, j 1-based
        A = np.zeros((4, n_theta))
        A[:, :4] = np.linalg.matrix_power(F, j - 1)
        for i in range(1, j):
            A[:, 4 + 2 * (i - 1) : 4 + 2 * i] = np.linalg.matrix_power(F, j - 1 - i) @ G
        return A

    info = np.zeros((n_theta, n_theta))
    for j in range(1, k + 1):
        B = H @ state_map(j)
        info += B.T @ J[j - 1] @ B
    if k > 1:
        if accel_std > 0:
            info[4:, 4:] += np.eye(2 * (k - 1)) / accel_std**2
        else:  # no process noise: the accelerations are known to be zero
            keep = slice(0, 4)
            T = state_map(k)[:, keep]
            P = T @ np.linalg.inv(info[keep, keep]) @ T.T
            return P[np.ix_([0, 2], [0, 2])], P
    T = state_map(k)
    P = T @ np.linalg.solve(info, T.T)
    return P[np.ix_([0, 2], [0, 2])], P


def test_static_bound_is_the_inverse_of_the_summed_information_and_scenario_uses_it():
    """Static: B_k = (sum_{j<=k} J_j)^-1 by explicit solves, and scenario_track_bound (Table 1, static) is its trace."""
    J, sensors, truth = _far_field_J()
    B = track_bound(J, TrackModel("static"))
    for k in (0, 5, N_STEPS - 1):
        expected = np.linalg.inv(J[: k + 1].sum(axis=0))
        np.testing.assert_allclose(B[k], expected, rtol=1e-9, atol=1e-9 * np.abs(expected).max())
    np.testing.assert_allclose(scenario_track_bound(paper_scenario(), sensors, truth), np.trace(B, axis1=1, axis2=2),
                               rtol=1e-12)  # fmt: skip


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_static_bound_is_the_covariance_of_weighted_least_squares(seed):
    """Static oracle: WLS on pseudo-measurements z_j ~ N(x, J_j^-1) is efficient; over 4000 trials the mean of
    e_k^T B_k^-1 e_k is 2 (chi-square, 2 dof: std of the mean 0.032) within 0.15, at three steps."""
    J, _, _ = _far_field_J(seed=seed)
    B = track_bound(J, TrackModel("static"))
    rng = np.random.default_rng(100 + seed)
    n_trials = 4000
    x = np.array([0.0, 0.0])
    z = np.stack([rng.multivariate_normal(x, np.linalg.inv(J[j]), n_trials) for j in range(N_STEPS)], 1)
    for k in (2, 12, N_STEPS - 1):
        C = J[: k + 1].sum(axis=0)
        rhs = np.einsum("jab,tjb->ta", J[: k + 1], z[:, : k + 1])
        err = np.linalg.solve(C, rhs.T).T - x
        q = np.einsum("ta,ab,tb->t", err, np.linalg.inv(B[k]), err)
        assert abs(q.mean() - 2.0) < 0.15, (k, q.mean())


@pytest.mark.parametrize("accel_std", [0.0, 0.5])
def test_cv_bound_equals_the_stacked_batch_model(accel_std):
    """Constant velocity: the recursion equals the inverse of the batch information built directly, to 1e-9,
    with Q = 0 and with white-noise acceleration; infinite at step 1 (position only), finite from step 2."""
    J, _, _ = _far_field_J(emitter_velocity=(35.0, 35.0))
    model = TrackModel("cv", 1.0, accel_std)
    B = track_bound(J, model)
    assert np.isinf(B[0, 0, 0]) and np.isinf(B[0, 1, 1]) and B[0, 0, 1] == 0.0
    assert np.isfinite(B[1:]).all()
    for k in (2, 3, 10, N_STEPS):
        expected, _ = _stacked_cv_bound(J, k, 1.0, accel_std)
        np.testing.assert_allclose(B[k - 1], expected, rtol=1e-9, atol=1e-9 * np.abs(expected).max())


def test_cv_bound_with_process_noise_equals_a_kalman_filter_covariance():
    """Process noise: from the exact 4x4 bound at step 3, filterpy's Kalman filter on the linear model
    (Q = s^2 G G^T, R = J_k^-1) carries the same position covariance as the recursion, to 1e-8."""
    J, _, _ = _far_field_J(emitter_velocity=(35.0, 35.0))
    model = TrackModel("cv", 1.0, 0.8)
    B = track_bound(J, model)
    _, P = _stacked_cv_bound(J, 3, 1.0, 0.8)
    F, Q = cv_transition(1.0), 0.64 * model.G @ model.G.T
    H = np.zeros((2, 4))
    H[0, 0] = H[1, 2] = 1.0
    x = np.zeros(4)
    for k in range(3, N_STEPS):
        x, P = kf_predict(x, P, F, Q)
        x, P = kf_update(x, P, np.zeros(2), np.linalg.inv(J[k]), H)
        pos = P[np.ix_([0, 2], [0, 2])]
        np.testing.assert_allclose(B[k], pos, rtol=1e-8, atol=1e-8 * np.abs(pos).max())


def test_process_noise_raises_the_bound_and_the_static_model_is_the_tightest():
    """More acceleration noise never lowers the bound; knowing the emitter is static beats constant velocity."""
    J, _, _ = _far_field_J()
    t = [track_bound_trace(J, TrackModel("cv", 1.0, a))[1:] for a in (0.0, 0.3, 3.0)]
    assert (t[0] <= t[1] * (1 + 1e-12)).all() and (t[1] <= t[2] * (1 + 1e-12)).all() and (t[2] > t[0]).any()
    assert (track_bound_trace(J, TrackModel("static"))[1:] < t[0]).all()


_MODELS = [(TrackModel("static"), 0), (TrackModel("static"), 1), (TrackModel("cv", 1.0, 0.0), 2),
           (TrackModel("cv", 1.0, 2.0), 3)]  # fmt: skip


@pytest.mark.parametrize(("model", "seed"), _MODELS)
def test_efficient_errors_have_the_bound_as_covariance(model, seed):
    """efficient_track_errors: over 4000 records, the mean of e_k^T B_k^-1 e_k is 2 within 0.15 at three steps (with
    process noise on, at a geometry where it is a large part of the error); for the static model the cross-step
    covariance E[e_k e_l^T] (k < l) is B_l (shared snapshots), within 5% of B_l plus 4 standard errors."""
    J, _, _ = _far_field_J(seed=seed, emitter_velocity=(0.0, 0.0) if model.motion == "static" else (35.0, 35.0))
    if model.accel_std > 0:
        J = 1e4 * J  # 100x smaller snapshot errors, so that the process noise matters
    B = track_bound(J, model)
    e = efficient_track_errors(J, model, rng=np.random.default_rng(seed), n_draws=4000)
    assert e.shape == (4000, N_STEPS, 2)
    for k in (2, 12, N_STEPS - 1):
        q = np.einsum("ta,ab,tb->t", e[:, k], np.linalg.inv(B[k]), e[:, k])
        assert abs(q.mean() - 2.0) < 0.15, (k, q.mean())
    if model.motion == "static":
        cross = np.einsum("ta,tb->ab", e[:, 5], e[:, 20]) / len(e)
        assert np.abs(cross - B[20]).max() < 0.05 * np.abs(B[20]).max() + 4 * np.sqrt(
            np.trace(B[5]) * np.trace(B[20]) / len(e)
        )
    else:
        assert np.isnan(e[:, 0]).all()


def test_efficient_errors_are_reproducible_and_batched():
    """Same rng seed, same errors; a batch of two episodes gives each its own records of the right shape."""
    J, _, _ = _far_field_J()
    a = efficient_track_errors(np.stack([J, J]), TrackModel("static"), rng=np.random.default_rng(5), n_draws=3)
    b = efficient_track_errors(np.stack([J, J]), TrackModel("static"), rng=np.random.default_rng(5), n_draws=3)
    assert a.shape == (2, 3, N_STEPS, 2)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a[0], a[1])


def test_track_model_of_a_scenario():
    """Table 1 static -> static; §5.4 -> cv with T and no acceleration; an accelerating one keeps its sigma_a."""
    assert TrackModel.of(paper_scenario()) == TrackModel("static")
    assert TrackModel.of(paper_scenario(emitter="cv")) == TrackModel("cv", 1.0, 0.0)
    moving = dataclasses.replace(paper_scenario(), emitter_accel_std=0.5)
    assert TrackModel.of(moving) == TrackModel("cv", 1.0, 0.5)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"motion": "ca"}, "motion must be one of"),
        ({"motion": "cv", "dt": 0.0}, "dt must be a finite number > 0"),
        ({"motion": "cv", "accel_std": -1.0}, "accel_std must be a finite number >= 0"),
        ({"motion": "static", "accel_std": 1.0}, "accel_std must be 0 for a static emitter"),
    ],
)
def test_track_model_rejects_bad_parameters(kwargs, match):
    with pytest.raises(ValueError, match=match):
        TrackModel(**kwargs)


def test_bad_information_is_rejected_before_any_work():
    J, _, _ = _far_field_J(5)
    with pytest.raises(ValueError, match="shape"):
        track_bound(J[0], TrackModel("static"))
    with pytest.raises(ValueError, match="positive semidefinite"):
        track_bound(-J, TrackModel("static"))
    with pytest.raises(ValueError, match="finite"):
        track_bound(np.where(np.eye(2, dtype=bool), np.nan, J), TrackModel("static"))
    with pytest.raises(ValueError, match="model must be a TrackModel"):
        track_bound(J, "static")
    with pytest.raises(ValueError, match="n_draws must be an integer >= 1"):
        efficient_track_errors(J, TrackModel("static"), rng=np.random.default_rng(0), n_draws=0)
    with pytest.raises(ValueError, match=r"rng must be a numpy\.random\.Generator"):
        efficient_track_errors(J, TrackModel("static"), rng=0)
