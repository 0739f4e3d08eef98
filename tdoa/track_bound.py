r"""The track bound: the Cramér-Rao bound on the emitter position from every snapshot so far.

The snapshot bound ``J(s_k; x_k)^-1`` (:func:`tdoa.fim.crlb`) is what one TDOA snapshot can give. A
tracker fuses snapshots 1..k, so its error at step k is bounded by the Cramér-Rao bound of the whole
record ``z_1..z_k`` under the emitter's true motion model, with no prior (derived in docs/math.md):

* **static** emitter (position known to be constant): the snapshots are independent, the information
  adds up, and the bound is ``B_k = (sum_{j<=k} J_j)^-1`` with ``J_j = J1 + J2`` of eq (8)-(14) at the
  truth for the sensors of step j.
* **constant velocity** (eq 60-61, state ``[x, vx, y, vy]``, ``x_{k+1} = F x_k + G v_k`` with
  ``v_k ~ N(0, sigma_a^2 I_2)`` the discrete white-noise acceleration of
  :func:`tdoa.dynamics.emitter_trajectory`): the posterior Cramér-Rao recursion of Tichavsky,
  Muravchik and Nehorai (1998) for linear Gaussian dynamics,
  ``Y_{k+1} = (F Y_k^-1 F^T + G G^T sigma_a^2)^-1 + H^T J_{k+1} H``, ``H`` the position rows. It is
  computed in information form, ``M = F^-T Y_k F^-1``,
  ``Y_{k+1|k} = M - sigma_a^2 M G (I_2 + sigma_a^2 G^T M G)^-1 G^T M``, which needs neither
  ``Y_k^-1`` (singular until two snapshots have been fused) nor ``Q^-1`` (``Q = sigma_a^2 G G^T`` has
  rank 2). With ``sigma_a = 0`` (the paper's uniform linear motion) it is the information sum
  ``Y_{k+1} = F^-T Y_k F^-1 + H^T J_{k+1} H``. The bound is the position block of ``Y_k^-1``.

The position bound has ``+inf`` on the diagonal and 0 off it while the information is singular (a
constant-velocity track at step 1). :func:`efficient_track_errors` draws the errors of an estimator
that attains the bound (the Kalman filter of the linear Gaussian model with the same information),
correlated over steps as the real errors of a fused track are.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._validate import as_real
from .dynamics import cv_noise_gain, cv_transition
from .fim import SINGULAR_RTOL, as_sym2, fim, inverse_2x2

__all__ = ["MOTIONS", "TrackModel", "efficient_track_errors", "scenario_track_bound", "track_bound",
           "track_bound_trace"]  # fmt: skip

#: The emitter motion models of the track bound.
MOTIONS = ("static", "cv")
_POS = [0, 2]  # position rows of the state [x, vx, y, vy]


@dataclass(frozen=True)
class TrackModel:
    """The emitter's true motion model, as the track bound assumes it.

    Parameters
    ----------
    motion : {"static", "cv"}
        ``"static"``: the position is constant and known to be (2 states). ``"cv"``: constant velocity,
        state ``[x, vx, y, vy]`` (eq 60-61).
    dt : float
        Step interval T [s] (``"cv"`` only).
    accel_std : float
        Standard deviation sigma_a [m/s^2] of the discrete white-noise acceleration (``"cv"`` only; 0 for
        uniform linear motion).
    """

    motion: str
    dt: float = 1.0
    accel_std: float = 0.0

    def __post_init__(self) -> None:
        if self.motion not in MOTIONS:
            raise ValueError(f"motion must be one of {MOTIONS}; got {self.motion!r}")
        object.__setattr__(self, "dt", as_real(self.dt, "dt", low=0.0, strict=True, what="a finite number > 0 [s]"))
        a = as_real(self.accel_std, "accel_std", low=0.0, what="a finite number >= 0 [m/s^2]")
        object.__setattr__(self, "accel_std", a)
        if self.motion == "static" and a > 0:
            raise ValueError(f"accel_std must be 0 for a static emitter; got {a!r} (use motion='cv')")

    @classmethod
    def of(cls, scenario) -> TrackModel:
        """The true motion of a :class:`tdoa.scenario.Scenario`'s emitter: static if it starts at rest and does
        not accelerate, else constant velocity with the scenario's step ``planner.T`` and ``emitter_accel_std``."""
        a = float(scenario.emitter_accel_std)
        if scenario.emitter_motion == "static" and a == 0.0:
            return cls("static")
        return cls("cv", float(scenario.planner.T), a)

    @property
    def G(self) -> np.ndarray:
        """Noise gain (4, 2) of eq (60) (:func:`tdoa.dynamics.cv_noise_gain`)."""
        return cv_noise_gain(self.dt)


def _check_J(J: object) -> np.ndarray:
    a = as_sym2(J, "J")
    if a.ndim < 3:
        raise ValueError(f"J must hold one 2x2 FIM per step, shape (..., n_steps, 2, 2); got shape {a.shape}")
    det = a[..., 0, 0] * a[..., 1, 1] - a[..., 0, 1] ** 2
    tr = a[..., 0, 0] + a[..., 1, 1]
    if not ((a[..., 0, 0] >= 0) & (a[..., 1, 1] >= 0) & (det >= -1e-12 * tr * tr)).all():
        raise ValueError("J must be positive semidefinite (non-negative diagonal and determinant)")
    return a


def _check_model(model: object) -> TrackModel:
    if not isinstance(model, TrackModel):
        raise ValueError(f"model must be a TrackModel; got {model!r}")
    return model


def _sqrt_psd(J: np.ndarray) -> np.ndarray:
    """``L`` (..., 2, 2) with ``L L^T = J`` for symmetric positive semidefinite ``J``."""
    lam, V = np.linalg.eigh(J)
    return V * np.sqrt(np.clip(lam, 0.0, None))[..., None, :]


def _inverse_sym(Y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(Y^-1, singular)`` of symmetric PSD matrices (..., n, n), scaled to a unit diagonal first.

    Singular where a diagonal entry is not positive or the scaled matrix's smallest eigenvalue is at most
    :data:`tdoa.fim.SINGULAR_RTOL` (a condition number above about 1e13); ``Y^-1`` is then NaN.
    """
    d = np.sqrt(np.clip(np.diagonal(Y, axis1=-2, axis2=-1), 0.0, None))
    ok_d = (d > 0).all(axis=-1)
    s = np.where(ok_d[..., None], 1.0 / np.where(d > 0, d, 1.0), 0.0)
    Yn = Y * s[..., :, None] * s[..., None, :]
    Yn = np.where(ok_d[..., None, None], Yn, np.eye(Y.shape[-1]))
    singular = ~ok_d | ~(np.linalg.eigvalsh(Yn)[..., 0] > SINGULAR_RTOL)
    inv = (
        np.linalg.inv(np.where(singular[..., None, None], np.eye(Y.shape[-1]), Yn)) * s[..., :, None] * s[..., None, :]
    )
    return np.where(singular[..., None, None], np.nan, inv), singular


def _cv_information(J: np.ndarray, model: TrackModel, w: np.ndarray | None):
    """The information recursion of the module docstring over the step axis -3 of ``J (..., n, 2, 2)``.

    Returns ``Y (..., n, 4, 4)`` and, given unit normal draws ``w (..., n, 4)`` (2 for the snapshot, 2 for
    the acceleration), the information-weighted errors ``b_k = Y_k e_k (..., n, 4)`` of the efficient
    estimator: ``b_{k+1|k} = (I - K G^T) F^-T b_k - sigma_a M G (I + sigma_a^2 G^T M G)^-1 w_a`` with
    ``K = sigma_a^2 M G (I + sigma_a^2 G^T M G)^-1``, then ``b_{k+1} = b_{k+1|k} + H^T L_{k+1} w_z``.
    """
    n = J.shape[-3]
    batch = J.shape[:-3] if w is None else np.broadcast_shapes(J.shape[:-3], w.shape[:-2])
    Finv_T = cv_transition(-model.dt).T
    G, s2 = model.G, model.accel_std**2
    Y = np.zeros((*batch, n, 4, 4))
    b = None if w is None else np.zeros((*batch, n, 4))
    L = None if w is None else _sqrt_psd(J)
    y, bk = np.zeros((*batch, 4, 4)), np.zeros((*batch, 4))
    for k in range(n):
        if k:
            M = Finv_T @ y @ Finv_T.T
            if s2 > 0.0:
                MG = M @ G
                Sinv = np.linalg.inv(np.eye(2) + s2 * (G.T @ MG))
                K = s2 * MG @ Sinv
                y = M - K @ np.swapaxes(MG, -1, -2)
                if w is not None:
                    bk = bk @ Finv_T.T
                    bk = (
                        bk
                        - (K @ (G.T @ bk[..., None]))[..., 0]
                        - model.accel_std * (MG @ (Sinv @ w[..., k, 2:, None]))[..., 0]
                    )
            else:
                y = M
                if w is not None:
                    bk = bk @ Finv_T.T
            y = 0.5 * (y + np.swapaxes(y, -1, -2))
        y = y.copy()
        y[..., 0::2, 0::2] += J[..., k, :, :]  # H^T J_k H
        Y[..., k, :, :] = y
        if w is not None:
            bk = bk.copy()
            bk[..., 0::2] += (L[..., k, :, :] @ w[..., k, :2, None])[..., 0]
            b[..., k, :] = bk
    return Y, b


def track_bound(J: object, model: TrackModel) -> np.ndarray:
    """Cramér-Rao bound [m^2] on the emitter position at each step from all snapshots so far, shape (..., n, 2, 2).

    Parameters
    ----------
    J : array (..., n_steps, 2, 2)
        Snapshot Fisher information ``J1 + J2`` [1/m^2] of steps 1..n at the true emitter position
        (:func:`tdoa.fim.fim`), symmetric positive semidefinite.
    model : TrackModel
        The emitter's true motion.

    Returns
    -------
    ndarray (..., n_steps, 2, 2)
        Step k's bound: ``(sum_{j<=k} J_j)^-1`` (static), the position block of ``Y_k^-1`` (constant
        velocity, module docstring). ``+inf`` on the diagonal and 0 off it while the information is singular.
    """
    J = _check_J(J)
    model = _check_model(model)
    out = np.empty(J.shape)
    if model.motion == "static":
        C = np.cumsum(J, axis=-3)
        i11, i12, i22 = inverse_2x2(C[..., 0, 0], C[..., 0, 1], C[..., 1, 1])
    else:
        inv, singular = _inverse_sym(_cv_information(J, model, None)[0])
        P = inv[..., _POS, :][..., :, _POS]
        i11 = np.where(singular, np.inf, P[..., 0, 0])
        i12 = np.where(singular, 0.0, 0.5 * (P[..., 0, 1] + P[..., 1, 0]))
        i22 = np.where(singular, np.inf, P[..., 1, 1])
    out[..., 0, 0], out[..., 0, 1], out[..., 1, 0], out[..., 1, 1] = i11, i12, i12, i22
    return out


def track_bound_trace(J: object, model: TrackModel) -> np.ndarray:
    """``tr`` of :func:`track_bound` [m^2], the mean-square position error bound per step, shape (..., n)."""
    B = track_bound(J, model)
    return B[..., 0, 0] + B[..., 1, 1]


def efficient_track_errors(J: object, model: TrackModel, *, rng: np.random.Generator, n_draws: int = 1) -> np.ndarray:
    """Position errors [m] of an estimator at the track bound, ``n_draws`` records each, shape (..., n_draws, n, 2).

    The estimator is the Kalman filter without prior on the linear Gaussian model with the same
    information: snapshot j measures the position with noise of covariance ``J_j^-1`` and the emitter
    moves as ``model`` says. Its error covariance at step k is exactly :func:`track_bound`, and its errors
    are correlated over steps as a fused track's are. Static: ``e_k = C_k^-1 sum_{j<=k} L_j w_j`` with
    ``L_j L_j^T = J_j``, ``C_k = sum_{j<=k} J_j``, ``w_j ~ N(0, I_2)``; constant velocity: ``e_k = Y_k^-1 b_k``
    with ``b_k`` of the information recursion (module docstring). NaN while the information is singular.

    Parameters
    ----------
    J : array (..., n_steps, 2, 2)
        Snapshot FIMs [1/m^2], as for :func:`track_bound`.
    model : TrackModel
        The emitter's true motion.
    rng : numpy.random.Generator
        Source of the draws.
    n_draws : int
        Independent error records per batch entry, >= 1.
    """
    J = _check_J(J)
    model = _check_model(model)
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng must be a numpy.random.Generator; got {rng!r}")
    if isinstance(n_draws, bool) or not isinstance(n_draws, (int, np.integer)) or n_draws < 1:
        raise ValueError(f"n_draws must be an integer >= 1; got {n_draws!r}")
    n = J.shape[-3]
    Jd = J[..., None, :, :, :]  # (..., 1, n, 2, 2): one record per draw
    if model.motion == "static":
        w = rng.standard_normal((*J.shape[:-3], int(n_draws), n, 2))
        score = np.cumsum((_sqrt_psd(Jd) @ w[..., None])[..., 0], axis=-2)
        C = np.cumsum(Jd, axis=-3)
        i11, i12, i22 = inverse_2x2(C[..., 0, 0], C[..., 0, 1], C[..., 1, 1])
        e = np.stack([i11 * score[..., 0] + i12 * score[..., 1], i12 * score[..., 0] + i22 * score[..., 1]], -1)
        return np.where(np.isfinite(i11)[..., None], e, np.nan)
    w = rng.standard_normal((*J.shape[:-3], int(n_draws), n, 4))
    Y, b = _cv_information(Jd, model, w)
    inv, _ = _inverse_sym(Y)
    return (inv @ b[..., None])[..., _POS, 0]


def scenario_track_bound(scenario, sensors: object, truth: object) -> np.ndarray:
    """``tr`` of the track bound [m^2] per step of a recorded episode, shape (..., n).

    Parameters
    ----------
    scenario : tdoa.scenario.Scenario
        Gives the noise model (for ``J = J1 + J2``) and the emitter's true motion (:meth:`TrackModel.of`).
    sensors : array (..., n_steps, M, 2)
        Sensor positions of steps 1..n [m].
    truth : array (..., n_steps, 2)
        True emitter positions of steps 1..n [m].
    """
    model = TrackModel.of(scenario)
    J = fim(sensors, truth, scenario.noise)
    return track_bound_trace(J, model)
