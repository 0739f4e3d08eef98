"""UAV and emitter motion: the waypoint update of eq (50) and the constant-velocity emitter (eq 60-61)."""

from __future__ import annotations

import numpy as np

__all__ = ["wrap_angle", "step_uavs", "cv_transition", "cv_noise_gain", "emitter_trajectory"]


def wrap_angle(a: np.ndarray | float) -> np.ndarray:
    """Wrap angles [rad] to [-pi, pi) (+pi for an input within rounding of -pi from below)."""
    return np.mod(np.asarray(a) + np.pi, 2.0 * np.pi) - np.pi


def step_uavs(positions: np.ndarray, headings: np.ndarray, v0: float, T: float) -> np.ndarray:
    """Eq (50): ``x_i(k+1) = x_i(k) + v0 T (cos u_i, sin u_i)``.

    Parameters
    ----------
    positions : array (..., M, 2)
        Current waypoints [m].
    headings : array (..., M)
        Headings u_i(k) [rad] flown during the step (x axis east, counter-clockwise).
    v0, T : float
        Speed [m/s] and waypoint interval [s].

    Works for complex headings too (complex-step derivatives in the planner).
    """
    step = v0 * T
    return positions + step * np.stack([np.cos(headings), np.sin(headings)], axis=-1)


def cv_transition(dt: float) -> np.ndarray:
    """Eq (61): the constant-velocity transition matrix for the state ``[x, vx, y, vy]``."""
    F = np.eye(4)
    F[0, 1] = dt
    F[2, 3] = dt
    return F


def cv_noise_gain(dt: float) -> np.ndarray:
    """Eq (60)'s noise gain ``(4, 2)`` for the state ``[x, vx, y, vy]``: an acceleration held over one step of
    ``dt`` [s] moves the position by ``dt^2 / 2`` and the velocity by ``dt`` per axis."""
    return np.array([[0.5 * dt**2, 0.0], [dt, 0.0], [0.0, 0.5 * dt**2], [0.0, dt]])


def emitter_trajectory(
    x0: np.ndarray,
    n_steps: int,
    dt: float,
    *,
    accel_std: float = 0.0,
    rng: np.random.Generator | None = None,
) -> np.ndarray:
    """Eq (60): states ``x_t(k) = F x_t(k-1) + v(k)`` for k = 1..n_steps, shape (n_steps, 4).

    ``x0`` is the state ``[x, vx, y, vy]`` at k = 1 (§5.4: ``[0, 50/sqrt 2, 0, 50/sqrt 2]``).
    With ``accel_std = 0`` (the paper's uniform linear motion) the track is a
    straight line; otherwise ``v(k)`` is discrete white-noise acceleration of that
    standard deviation [m/s^2] (needs ``rng``). A static emitter is ``vx = vy = 0``.
    """
    x0 = np.asarray(x0, dtype=np.float64)
    if x0.shape != (4,) or not np.isfinite(x0).all():
        raise ValueError(f"x0 must be a finite state [x, vx, y, vy], shape (4,); got {x0!r}")
    if accel_std > 0.0 and rng is None:
        raise ValueError("rng must be given when accel_std > 0")
    F = cv_transition(dt)
    G = cv_noise_gain(dt)
    out = np.empty((n_steps, 4))
    x = x0
    for k in range(n_steps):
        if k:
            x = F @ x
            if accel_std > 0.0:
                x = x + G @ (accel_std * rng.standard_normal(2))
        out[k] = x
    return out
