r"""Extended Kalman filter tracking of the emitter (paper §3.2, eq 38-43; §5.4, eq 60-61).

Motion models (``EKFConfig.motion``):

* ``"static"``: state ``[x, y]``, ``F = I``, ``Q = position_var I`` (a random walk of
  ``position_var`` m^2 per step; the default 0 is an exactly static emitter).
* ``"cv"``: state ``[x, vx, y, vy]`` (eq 60-61 ordering), ``F`` of eq (61), and the
  discrete white-noise acceleration ``Q`` (Bar-Shalom 2001 §6.3.2): an acceleration
  of variance ``accel_var`` [m^2/s^4] held over each step, per axis
  ``accel_var [[dt^4/4, dt^3/2], [dt^3/2, dt^2]]`` (filterpy's ``Q_discrete_white_noise``).

Update modes (``EKFConfig.update``), both selectable and recorded in the config:

* ``"fix"``, the paper's eq (40-42): the SDP/ML fix is a position pseudo-measurement,
  ``H`` selects the position and ``R = J^-1`` is the CRLB at the *predicted* position
  with the current sensors. For the static model ``K = P (P + J^-1)^-1`` (eq 40) and
  ``P_{k+1|k+1} = (P_{k+1|k}^-1 + J_{k+1})^-1`` (eq 43). A singular J skips the update.
* ``"tdoa"``: the direct EKF update, ``h(x) = T r(x)`` (eq 1), ``H = T U`` (rows
  ``u_i = (x - s_i)/r_i``, zeros for the velocities), ``R = Sigma(x_pred)`` (eq 3).
  Then ``H^T R^-1 H = J1``: the position block of the posterior is ``(P^-1 + J1)^-1``
  at the predicted position; a linearised update cannot use J2.

Initialisation (:func:`ekf_init`) from the first fix ``p0`` and its CRLB ``C0``:
position ``p0`` with covariance ``init_inflation C0``; for ``"cv"`` velocity 0 with
variance ``init_velocity_std^2`` per axis, uncorrelated with the position. The
default 100 m/s puts the paper's 50 m/s emitter within 0.5 sigma per axis;
``init_inflation > 1`` suits fixes in the threshold region, whose errors exceed the CRLB.

The updates are filterpy's module-level ``predict`` and ``update`` (Joseph form).
Every function returns new objects; states hold read-only arrays. :func:`predict_state`
and :func:`update_state` are the same steps on inputs checked already (the closed loop
validates once per episode): ``ekf_predict`` and ``ekf_update`` check, then call them.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from functools import cached_property, lru_cache
from typing import Literal

import numpy as np
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import predict as _kf_predict
from filterpy.kalman import update as _kf_update

from .._validate import as_index, as_points, as_positive, check_sensor_count
from ..fim import fim_points, inverse_2x2
from ..geometry import ranges
from ..measurement import check_noise, difference_matrix
from ..noise import NoiseModel

__all__ = [
    "EKFConfig",
    "EKFStep",
    "TrackState",
    "UpdateStatus",
    "condition_on_position",
    "ekf_init",
    "ekf_predict",
    "ekf_step",
    "ekf_update",
]


def _as_nonnegative(value: object, name: str, unit: str) -> float:
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        v = math.nan
    if not (math.isfinite(v) and v >= 0.0):
        raise ValueError(f"{name} must be a finite number >= 0{unit}; got {value!r}")
    return v


def _finite(a: np.ndarray) -> bool:
    """All entries finite: a float sum is finite iff every term is, unless it overflows (then check exactly)."""
    return math.isfinite(sum(a.ravel().tolist())) or bool(np.isfinite(a).all())


def _readonly(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False
    return a


def _position_index(dim: int) -> slice:
    return slice(None, None, dim // 2)  # position entries: [x, y] (dim 2) or [x, _, y, _] (dim 4)


@dataclass(frozen=True)
class EKFConfig:
    """EKF settings, recorded with every result (the maths is in the module docstring).

    Parameters
    ----------
    motion : {"static", "cv"}
        2 states ``[x, y]`` or 4 states ``[x, vx, y, vy]`` (eq 60-61).
    update : {"fix", "tdoa"}
        Fix as pseudo-measurement with ``R = J^-1`` (eq 40-42), or direct TDOA update.
    dt : float
        Time step [s] (eq 61).
    position_var : float
        Static: random-walk variance per step [m^2].
    accel_var : float
        CV: white-noise acceleration variance [m^2/s^4].
    init_velocity_std : float
        CV: standard deviation [m/s] of the zero initial velocity, per axis.
    init_inflation : float
        Factor >= 1 on the first fix's CRLB for the initial position covariance.
    variance_term : bool
        Fix mode: ``R = (J1 + J2)^-1`` (True, the paper's J) or ``J1^-1``. J2 is the information
        the noise level carries about the range (sigma grows with it): a filter that uses it
        assumes the noise level a/SNR0 is known exactly, and credits it to every fix.
    fix_r_at : {"prediction", "fix", "likelihood", "posterior"}
        Fix mode: where eq (40)'s ``R = J^-1`` is evaluated, at the prediction (default) or at the
        fix. ``"likelihood"``: at the prediction, except that the closed loop's tracker gives a fix
        in the threshold region its likelihood spread instead (:func:`tdoa.tracker.fix_r`; it
        needs the snapshot, so the tracker passes it to :func:`update_state` as ``R``).
        ``"posterior"``: as ``"likelihood"``, but a threshold-region fix that passes the gate is not
        used as a point: the tracker updates with the moments of the prediction times the
        snapshot's likelihood (:func:`condition_on_position`).
    accumulate : bool
        Static emitter with ``position_var = 0`` only: after each step the closed loop's tracker moves the
        track to the maximum of the summed likelihood of every snapshot since the track began, with the
        inverse observed information as its covariance, once the prediction's covariance passes the range test
        (never at a track's start) and wherever the refined covariance passes it too
        (:func:`tdoa.tracker.accumulated_refinement`). The recursion above carries the past as one Gaussian;
        in the hand-over from the far field that loses what the Gaussian misstates of the curved likelihood.
    """

    motion: Literal["static", "cv"] = "static"
    update: Literal["fix", "tdoa"] = "fix"
    dt: float = 1.0
    position_var: float = 0.0
    accel_var: float = 1.0
    init_velocity_std: float = 100.0
    init_inflation: float = 1.0
    variance_term: bool = True
    fix_r_at: Literal["prediction", "fix", "likelihood", "posterior"] = "prediction"
    accumulate: bool = False

    def __post_init__(self) -> None:
        if self.motion not in ("static", "cv"):
            raise ValueError(f"motion must be 'static' ([x, y]) or 'cv' ([x, vx, y, vy], eq 61); got {self.motion!r}")
        if self.update not in ("fix", "tdoa"):
            raise ValueError(f"update must be 'fix' (eq 40-42) or 'tdoa' (h = T r, R = Sigma); got {self.update!r}")
        for name, unit, check in (
            ("dt", " s", as_positive),
            ("position_var", " m^2 per step", _as_nonnegative),
            ("accel_var", " m^2/s^4", _as_nonnegative),
            ("init_velocity_std", " m/s", as_positive),
        ):
            object.__setattr__(self, name, check(getattr(self, name), name, unit))
        if not as_positive(self.init_inflation, "init_inflation") >= 1.0:
            raise ValueError(f"init_inflation must be a finite number >= 1; got {self.init_inflation!r}")
        object.__setattr__(self, "init_inflation", float(self.init_inflation))
        if not isinstance(self.variance_term, (bool, np.bool_)):
            raise ValueError(f"variance_term must be True or False; got {self.variance_term!r}")
        object.__setattr__(self, "variance_term", bool(self.variance_term))
        if self.fix_r_at not in ("prediction", "fix", "likelihood", "posterior"):
            raise ValueError(
                f"fix_r_at must be 'prediction', 'fix', 'likelihood' or 'posterior'; got {self.fix_r_at!r}"
            )
        if not isinstance(self.accumulate, (bool, np.bool_)):
            raise ValueError(f"accumulate must be True or False; got {self.accumulate!r}")
        object.__setattr__(self, "accumulate", bool(self.accumulate))
        if self.accumulate and (self.motion != "static" or self.position_var != 0.0):
            raise ValueError(
                "accumulate=True needs a static emitter without process noise (motion='static', position_var=0): "
                f"the summed likelihood assumes one fixed position; got motion={self.motion!r}, "
                f"position_var={self.position_var!r}"
            )

    @property
    def dim(self) -> int:
        """Number of states: 2 (static) or 4 (cv)."""
        return 2 if self.motion == "static" else 4

    @cached_property
    def F(self) -> np.ndarray:
        """State transition matrix ``f^x``: ``I`` (static) or eq (61) (cv), read-only."""
        if self.motion == "static":
            return _readonly(np.eye(2))
        return _readonly(np.kron(np.eye(2), [[1.0, self.dt], [0.0, 1.0]]))

    @cached_property
    def Q(self) -> np.ndarray:
        """Process noise covariance ``f^w Q f^w^T`` of eq (39), read-only."""
        if self.motion == "static":
            return _readonly(self.position_var * np.eye(2))
        Q = Q_discrete_white_noise(dim=2, dt=self.dt, var=self.accel_var, block_size=2, order_by_dim=True)
        return _readonly(np.asarray(Q, dtype=np.float64))

    @cached_property
    def H_position(self) -> np.ndarray:
        """``(2, dim)`` matrix selecting the position from the state, read-only."""
        H = np.zeros((2, self.dim))
        H[[0, 1], np.arange(self.dim)[_position_index(self.dim)]] = 1.0
        return _readonly(H)


@dataclass(frozen=True, eq=False)
class TrackState:
    """State ``x`` ([x, y] [m] or [x, vx, y, vy] [m, m/s]), its covariance ``P`` and step ``k``.

    The arrays are stored as read-only float64 copies; ``k`` is 0 at initialisation
    and grows by one per predict.
    """

    x: np.ndarray
    P: np.ndarray
    k: int = 0

    def __post_init__(self) -> None:
        try:
            x = np.array(self.x, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"x must be a numeric state [x, y] or [x, vx, y, vy]; got {self.x!r}") from exc
        try:
            P = np.array(self.P, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"P must be a numeric covariance matrix; got {self.P!r}") from exc
        if x.shape not in ((2,), (4,)):
            raise ValueError(f"x must have shape (2,) [x, y] or (4,) [x, vx, y, vy]; got shape {x.shape}")
        if P.shape != 2 * x.shape:
            raise ValueError(f"P must have shape {2 * x.shape} to match x; got shape {P.shape}")
        if not (_finite(x) and _finite(P)):
            raise ValueError(f"x and P must be finite; got x = {x!r}, P = {P!r}")
        if isinstance(self.k, bool) or not isinstance(self.k, (int, np.integer)) or self.k < 0:
            raise ValueError(f"k must be an integer >= 0 (the step index); got {self.k!r}")
        object.__setattr__(self, "x", _readonly(x))
        object.__setattr__(self, "P", _readonly(P))
        object.__setattr__(self, "k", int(self.k))

    @property
    def position(self) -> np.ndarray:
        """Position estimate [m], shape (2,)."""
        return self.x[_position_index(self.x.shape[0])]

    @property
    def position_covariance(self) -> np.ndarray:
        """Covariance of the position estimate [m^2], shape (2, 2)."""
        idx = _position_index(self.x.shape[0])
        return self.P[idx, idx]


class UpdateStatus(enum.Enum):
    """Outcome of an update; every value but ``APPLIED`` means the predicted state is returned unchanged."""

    APPLIED = "update applied"
    NO_MEASUREMENT = "no measurement (z or fix is None, e.g. the fix failed): update skipped"
    SINGULAR_FIM = "singular FIM at the predicted position (infinite CRLB, e.g. collinear sensors): update skipped"
    SENSOR_AT_PREDICTION = "predicted position on a sensor (range 0, the TDOA model is singular): update skipped"


@dataclass(frozen=True, eq=False)
class EKFStep:
    """Result of :func:`ekf_update` / :func:`ekf_step`: the new state and what the update did."""

    state: TrackState
    status: UpdateStatus

    @property
    def applied(self) -> bool:
        """True if the measurement was used."""
        return self.status is UpdateStatus.APPLIED


def _check_state(state: object, config: object) -> TrackState:
    if not isinstance(config, EKFConfig):
        raise ValueError(f"config must be an EKFConfig; got {config!r}")
    if not isinstance(state, TrackState):
        raise ValueError(f"state must be a TrackState (from ekf_init); got {state!r}")
    if state.x.shape[0] != config.dim:
        raise ValueError(f"state must have {config.dim} states for motion={config.motion!r}; got {state.x.shape[0]}")
    return state


def _new_state(x: np.ndarray, P: np.ndarray, k: int) -> TrackState:
    """A TrackState from fresh arrays computed here (finite, right shapes), without re-validation."""
    S = P + P.T
    S *= 0.5  # Joseph form and F P F^T are symmetric only to rounding
    state = object.__new__(TrackState)
    object.__setattr__(state, "x", _readonly(x))
    object.__setattr__(state, "P", _readonly(S))
    object.__setattr__(state, "k", k)
    return state


@lru_cache(maxsize=64)
def _difference_matrix(M: int, ref: int) -> np.ndarray:
    return _readonly(difference_matrix(M, ref))


def _as_vector(value: object, name: str, n: int, what: str) -> np.ndarray:
    v = np.asarray(value, dtype=np.float64) if np.ndim(value) == 1 else None
    if v is None or v.shape != (n,) or not _finite(v):
        raise ValueError(f"{name} must be a finite array of shape ({n},) ({what}); got {value!r}")
    return v


def ekf_init(fix_position: object, fix_covariance: object, config: EKFConfig) -> TrackState:
    """Initial state ``x_{0|0}, P_{0|0}`` (``k = 0``) from the first fix (module docstring).

    Parameters
    ----------
    fix_position : array (2,)
        First fix [m] (the SDP/ML estimate).
    fix_covariance : array (2, 2)
        Its covariance [m^2], the CRLB at the fix: finite and symmetric positive
        definite. A fix with an infinite CRLB cannot start the filter; wait for the next.
    config : EKFConfig
    """
    if not isinstance(config, EKFConfig):
        raise ValueError(f"config must be an EKFConfig; got {config!r}")
    p = as_points(fix_position, "fix_position")
    if p.shape != (2,):
        raise ValueError(f"fix_position must be one point, shape (2,); got shape {p.shape}")
    C = np.asarray(fix_covariance, dtype=np.float64) if np.ndim(fix_covariance) == 2 else None
    if C is None or C.shape != (2, 2) or not np.isfinite(C).all():
        raise ValueError(f"fix_covariance must be a finite (2, 2) matrix [m^2]; got {fix_covariance!r}")
    if not (abs(C[0, 1] - C[1, 0]) <= 1e-9 * abs(C).max() and C[0, 0] > 0 and np.linalg.det(C) > 0):
        raise ValueError(f"fix_covariance must be symmetric positive definite; got {C.tolist()!r}")
    n, idx = config.dim, _position_index(config.dim)
    x = np.zeros(n)
    x[idx] = p
    P = np.zeros((n, n))
    P[idx, idx] = config.init_inflation * C
    if n == 4:
        P[1, 1] = P[3, 3] = config.init_velocity_std**2
    return _new_state(x, P, 0)


def ekf_predict(state: TrackState, config: EKFConfig) -> TrackState:
    """Predict: ``x_{k+1|k} = F x_{k|k}`` (eq 38), ``P_{k+1|k} = F P_{k|k} F^T + Q`` (eq 39)."""
    return predict_state(_check_state(state, config), config)


def predict_state(state: TrackState, config: EKFConfig) -> TrackState:
    """:func:`ekf_predict` for a state and config already checked (the closed loop).

    An exactly static emitter (``motion="static"``, ``position_var=0``: ``F = I``, ``Q = 0``) keeps its
    arrays: ``I x`` and ``I P I^T + 0`` equal ``x`` and ``P`` bit for bit, so the products are skipped.
    """
    if config.motion == "static" and config.position_var == 0.0:
        return _new_state(state.x, state.P, state.k + 1)
    x, P = _kf_predict(state.x, state.P, config.F, config.Q)
    return _new_state(x, P, state.k + 1)


def ekf_update(
    state: TrackState,
    config: EKFConfig,
    *,
    sensors: object,
    noise: NoiseModel,
    ref: int = 0,
    z: object = None,
    fix: object = None,
) -> EKFStep:
    """Update the predicted state with the measurement of ``config.update`` (eq 40-43).

    Parameters
    ----------
    state : TrackState
        Predicted state ``x_{k+1|k}, P_{k+1|k}``.
    config : EKFConfig
    sensors : array (M, 2)
        Sensor positions [m] at this step, M >= 3.
    noise : NoiseModel
    ref : int
        Reference sensor of ``z``.
    z : array (M-1,), optional
        Range differences ``r_i - r_ref`` [m], sensors ``i != ref`` in order (tdoa mode).
    fix : array (2,), optional
        Position fix [m] (fix mode). The argument the mode does not use is ignored.

    Returns
    -------
    EKFStep
        The posterior ``x_{k+1|k+1}, P_{k+1|k+1}`` (Joseph form, same ``k``), or the
        predicted state and the reason (:class:`UpdateStatus`) when the update is skipped.
    """
    _check_state(state, config)
    s = as_points(sensors, "sensors")
    M = check_sensor_count(s)
    if s.ndim != 2:
        raise ValueError(f"sensors must be one swarm, shape (M, 2); got shape {s.shape}")
    check_noise(noise)
    ref = as_index(ref, "ref", M)
    if (fix if config.update == "fix" else z) is None:
        return EKFStep(state, UpdateStatus.NO_MEASUREMENT)
    if config.update == "fix":
        meas = _as_vector(fix, "fix", 2, "a position [m]")
    else:
        meas = _as_vector(z, "z", M - 1, f"range differences r_i - r_ref, ref = {ref}")
    return update_state(state, config, s, noise, ref, meas)


def _min_range(pts: list[list[float]], x: float, y: float) -> float:
    return min([math.hypot(x - sx, y - sy) for sx, sy in pts])


def update_state(
    state: TrackState,
    config: EKFConfig,
    s: np.ndarray,
    noise: NoiseModel,
    ref: int,
    meas: np.ndarray,
    R: np.ndarray | None = None,
) -> EKFStep:
    """:func:`ekf_update` on checked inputs: ``s (M, 2)`` float, ``meas`` the fix (2,) or z (M-1,) float.

    For the closed loop, which validates once per episode.
    ``R`` (fix mode): the fix's covariance [m^2], finite SPD (2, 2), if the caller has it (the tracker:
    the R its innovation gate used, eq (40)'s ``J^-1`` or a threshold-region fix's likelihood
    spread); None computes eq (40)'s ``J^-1`` here.
    """
    p = state.position
    if config.update == "fix":
        pts = s.tolist()
        px, py = p.tolist()
        if not _min_range(pts, px, py) > 0.0:
            return EKFStep(state, UpdateStatus.SENSOR_AT_PREDICTION)
        if R is not None:
            x, P = _kf_update(state.x, state.P, meas, R, config.H_position)
            return EKFStep(_new_state(x, P, state.k), UpdateStatus.APPLIED)
        if config.fix_r_at != "fix":
            ax, ay = px, py
        else:
            ax, ay = meas.tolist()
            if not _min_range(pts, ax, ay) > 0.0:
                return EKFStep(state, UpdateStatus.SINGULAR_FIM)
        # eq (40): R = J^-1, as tdoa.fim.crlb computes it (+inf diagonal where J is singular)
        r11, r12, r22 = inverse_2x2(*fim_points(pts, ax, ay, noise, config.variance_term))
        if not math.isfinite(r11):
            return EKFStep(state, UpdateStatus.SINGULAR_FIM)
        R = np.array([[r11, r12], [r12, r22]])
        H = config.H_position
    else:
        r = ranges(s, p)
        if not min(r.tolist()) > 0.0:
            return EKFStep(state, UpdateStatus.SENSOR_AT_PREDICTION)
        # h = T r (eq 1), H = T U, R = T diag(sigma^2(r)) T^T (eq 3), all at the prediction;
        # filterpy's residual (z - h + H x_pred) - H x_pred is then z - h(x_pred).
        M = s.shape[0]
        T = _difference_matrix(M, ref)
        H = np.zeros((M - 1, config.dim))
        H[:, _position_index(config.dim)] = T @ ((p - s) / r[:, None])
        R = (T * np.asarray(noise.variance(r), dtype=np.float64)) @ T.T
        meas = meas - T @ r + H @ state.x
    x, P = _kf_update(state.x, state.P, meas, R, H)
    return EKFStep(_new_state(x, P, state.k), UpdateStatus.APPLIED)


def condition_on_position(state: TrackState, mean: np.ndarray, cov: np.ndarray) -> TrackState:
    """The predicted state updated to a position posterior with moments ``mean`` (2,) [m], ``cov`` (2, 2) [m^2].

    For a Gaussian prior ``N(x_pred, P)`` and a likelihood of the position ``p = H x`` alone, the
    rest of the state given the position is unchanged by the measurement, ``x | p ~ N(x_pred +
    G (p - H x_pred), ...)`` with ``G = P H^T (H P H^T)^-1``. Averaging it over a position posterior
    of mean ``mu`` and covariance ``C`` gives the moments carried on (assumed-density filtering)::

        x = x_pred + G (mu - H x_pred),    P_post = P - G (H P H^T - C) G^T.

    With a Gaussian likelihood ``N(z; p, R)`` (``mu``, ``C`` the Kalman position posterior) this is
    the Kalman update; for the position block it returns ``mu`` and ``C`` themselves. ``cov`` is
    assumed symmetric positive definite (from :func:`tdoa.estimators.likelihood.posterior_moments`).
    """
    idx = _position_index(state.x.shape[0])
    Pp = state.P[idx, idx]
    G = state.P[:, idx] @ np.linalg.inv(Pp)
    x = state.x + G @ (np.asarray(mean, dtype=np.float64) - state.x[idx])
    P = state.P - G @ (Pp - np.asarray(cov, dtype=np.float64)) @ G.T
    return _new_state(x, P, state.k)


def ekf_step(
    state: TrackState,
    config: EKFConfig,
    *,
    sensors: object,
    noise: NoiseModel,
    ref: int = 0,
    z: object = None,
    fix: object = None,
) -> EKFStep:
    """One cycle, :func:`ekf_predict` (eq 38-39) then :func:`ekf_update` (eq 40-43), same arguments.

    With ``fix=None`` (or ``z=None``), e.g. when the fix failed, the result holds the
    predicted state and ``applied`` is False.
    """
    return ekf_update(ekf_predict(state, config), config, sensors=sensors, noise=noise, ref=ref, z=z, fix=fix)
