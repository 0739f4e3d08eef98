"""Sensor-emitter geometry: ranges, unit vectors, bearings, uniform angular arrays.

Points are rows: sensors ``(..., M, 2)``, emitter ``(..., 2)``, SI units.
``u_i = (x_t - s_i) / r_i = (cos theta_i, sin theta_i)``: theta_i is the bearing of
the emitter seen from sensor i (paper eq 24).
"""

from __future__ import annotations

import numpy as np

from ._validate import as_points, as_positive, broadcast_batch, check_sensor_count

__all__ = ["bearings", "centroid_aperture", "covariance_ellipse", "ranges", "uaa", "unit_vectors", "validate_geometry",
           "variance_along"]  # fmt: skip


def validate_geometry(
    sensors: object, emitter: object, *, allow_complex: bool = False, check_coincident: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """Validate ``sensors (..., M, 2)`` with M >= 3 and ``emitter (..., 2)``.

    With ``check_coincident`` no sensor may sit on the emitter (the FIM kernel
    checks that itself, on the ranges it computes anyway). Returns the two
    arrays (float64, or complex when allowed).
    """
    s = as_points(sensors, "sensors", allow_complex=allow_complex)
    e = as_points(emitter, "emitter", allow_complex=allow_complex)
    check_sensor_count(s)
    broadcast_batch(s, e)
    if not check_coincident:
        return s, e
    d = np.real(e)[..., None, :] - np.real(s)
    r2 = d[..., 0] ** 2 + d[..., 1] ** 2
    if not (r2 > 0.0).all():
        bad = np.argwhere(~(r2 > 0.0))[0]
        idx = tuple(int(i) for i in bad)
        raise ValueError(
            "sensors must not coincide with the emitter (range 0 makes the TDOA model singular); "
            f"sensor {idx[-1]} of geometry {idx[:-1]} has range 0.0"
        )
    return s, e


def ranges(sensors: np.ndarray, emitter: np.ndarray) -> np.ndarray:
    """Sensor-emitter ranges r_i [m], shape ``(..., M)`` (eq 1). Complex-safe (no abs)."""
    d = np.asarray(emitter)[..., None, :] - np.asarray(sensors)
    return np.sqrt(d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1])


def unit_vectors(sensors: np.ndarray, emitter: np.ndarray) -> np.ndarray:
    """Unit vectors u_i from each sensor toward the emitter, shape ``(..., M, 2)`` (eq 24)."""
    d = np.asarray(emitter)[..., None, :] - np.asarray(sensors)
    r = np.sqrt(d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1])
    return d / r[..., None]


def bearings(sensors: object, emitter: object) -> np.ndarray:
    """Bearings theta_i [rad] in [-pi, pi] (arctan2) of the emitter seen from each sensor, shape ``(..., M)``."""
    s = as_points(sensors, "sensors")
    e = as_points(emitter, "emitter")
    d = e[..., None, :] - s
    return np.arctan2(d[..., 1], d[..., 0])


def uaa(M: int, r: float, *, theta0: float = 0.0, center: object = (0.0, 0.0)) -> np.ndarray:
    """Uniform angular array (eq 37): M sensors on a circle of radius ``r`` around ``center``.

    Sensor i sits at angle ``theta0 + 2 pi i / M`` seen from the centre, so the
    bearings of the centre seen from the sensors are those angles plus pi, which
    leaves the FIM unchanged.

    Returns
    -------
    ndarray, shape (M, 2)
    """
    if isinstance(M, bool) or not isinstance(M, (int, np.integer)) or M < 3:
        raise ValueError(f"M must be an integer >= 3 (TDOA in 2-D needs three sensors); got {M!r}")
    r = as_positive(r, "r", " m")
    try:
        theta0 = float(theta0)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"theta0 must be a finite angle in radians; got {theta0!r}") from exc
    if not np.isfinite(theta0):
        raise ValueError(f"theta0 must be a finite angle in radians; got {theta0!r}")
    c = as_points(center, "center")
    if c.shape != (2,):
        raise ValueError(f"center must be one point, shape (2,); got shape {c.shape}")
    phi = theta0 + 2.0 * np.pi * np.arange(M) / M
    return c + r * np.stack([np.cos(phi), np.sin(phi)], axis=-1)


#: Chi-square quantile with 2 degrees of freedom for 95% probability: ``-2 ln 0.05``.
CHI2_2DOF_95 = float(-2.0 * np.log(0.05))


def covariance_ellipse(mean: object, cov: object, *, k2: float = CHI2_2DOF_95, n: int = 48) -> np.ndarray:
    """Closed outlines ``{m + L v : |v| = sqrt(k2)}`` of Gaussian confidence ellipses, ``L L^T = cov``.

    The region ``(x - m)^T C^-1 (x - m) <= k2`` holds probability ``1 - exp(-k2 / 2)`` of a 2-D
    Gaussian (the default ``k2`` = 5.991: 95%). Uses the symmetric eigendecomposition, so a
    covariance that is only positive semi-definite gives a degenerate (flat) ellipse.

    Parameters
    ----------
    mean : array (..., 2)
    cov : array (..., 2, 2)
        Symmetric positive semi-definite.
    k2 : float
        Squared Mahalanobis radius, > 0.
    n : int
        Points per outline (>= 3); the first point is repeated at the end to close it.

    Returns
    -------
    array (..., n + 1, 2)
        NaN for a batch entry whose mean or covariance is not finite.
    """
    m = np.asarray(mean, dtype=float)
    C = np.asarray(cov, dtype=float)
    if m.shape[-1:] != (2,) or C.shape[-2:] != (2, 2) or C.shape[:-2] != m.shape[:-1]:
        msg = f"mean must be (..., 2) and cov (..., 2, 2) with the same batch shape; got {m.shape}, {C.shape}"
        raise ValueError(msg)
    if not (isinstance(k2, (int, float)) and np.isfinite(k2) and k2 > 0):
        raise ValueError(f"k2 must be a finite number > 0; got {k2!r}")
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 3:
        raise ValueError(f"n must be an integer >= 3; got {n!r}")
    ok = np.isfinite(m).all(axis=-1) & np.isfinite(C).all(axis=(-2, -1))
    Cs = np.where(ok[..., None, None], 0.5 * (C + np.swapaxes(C, -1, -2)), np.eye(2))
    w, V = np.linalg.eigh(Cs)
    axes = V * np.sqrt(np.clip(w, 0.0, None) * k2)[..., None, :]  # columns: semi-axes
    phi = np.linspace(0.0, 2.0 * np.pi, n + 1)
    circle = np.stack([np.cos(phi), np.sin(phi)], axis=-1)  # (n + 1, 2)
    circle[-1] = circle[0]  # closed exactly (sin 2 pi is not 0 in floating point)
    out = m[..., None, :] + np.einsum("...ij,pj->...pi", axes, circle)
    out[~ok] = np.nan
    return out


def centroid_aperture(sensors: np.ndarray) -> tuple[tuple[float, float], float]:
    """``((cx, cy), aperture)``: the sensors' centroid [m] and their largest coordinate extent [m] (``sensors
    (M, 2)``), as ``sensors.mean(axis=0)`` and ``np.ptp(sensors, axis=0).max()`` give them (the same sums in the
    same order), in plain floats: the closed loop asks for them several times a step, where numpy's per-call cost
    dominates."""
    xs, ys = sensors.T.tolist()
    n = len(xs)
    return (sum(xs) / n, sum(ys) / n), max(max(xs) - min(xs), max(ys) - min(ys))


def variance_along(cov: np.ndarray, ux: float, uy: float) -> float:
    """``u^T C u`` [m^2]: the variance of a (2, 2) covariance ``cov`` along the unit direction ``(ux, uy)`` (its
    upper triangle read), in a plain float, as the per-step range tests ask for it."""
    (c11, c12), (_, c22) = cov.tolist()
    return c11 * ux * ux + 2.0 * c12 * ux * uy + c22 * uy * uy
