"""One snapshot's inputs, validated once: the :class:`Problem` every estimator solves.

Public estimators call :func:`make_problem` (validation: ``ValueError`` naming the parameter);
the closed loop, whose arrays are right by construction, calls :func:`trusted_problem`. Both
screen the geometry (coincident, collinear) and keep the plain-list copies the scalar kernels use.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .._validate import as_index, as_points, as_real, check_sensor_count
from ..measurement import check_noise
from ..noise import NoiseModel

__all__ = [
    "COINCIDENT",
    "MAX_RANGE",
    "SINGULAR_PIVOT",
    "Problem",
    "as_hint",
    "line_frame",
    "make_problem",
    "mirror",
    "pick",
    "screen_geometry",
    "trusted_problem",
    "weights_at",
]


#: Default largest emitter range [m] from the sensors' centroid that the estimators consider (the ML's global
#: search, the threshold test's grid): R_h = 30 km, the largest range of the paper's scenarios.
MAX_RANGE = 30000.0


@dataclass(frozen=True, eq=False)
class Problem:
    """One TDOA snapshot and its sensors.

    Attributes
    ----------
    z : ndarray (M-1,)
        Range differences ``r_i - r_ref`` [m] (eq 1).
    sensors : ndarray (M, 2)
        Sensor positions [m].
    noise : NoiseModel
    ref : int
        Reference sensor of ``z``.
    kind : {"coincident", "collinear", None}
        :func:`screen_geometry` of the sensors.
    zl, pts : list
        ``z.tolist()`` and ``sensors.tolist()`` for the scalar kernels.
    max_range : float
        Largest emitter range [m] from the sensors' centroid the estimate may have: the extent of the
        ML's global search and of the threshold test (:data:`MAX_RANGE` by default).
    """

    z: np.ndarray
    sensors: np.ndarray
    noise: NoiseModel
    ref: int
    kind: str | None
    zl: list[float]
    pts: list[list[float]]
    max_range: float = MAX_RANGE

    @property
    def M(self) -> int:
        """Number of sensors."""
        return len(self.pts)


def trusted_problem(
    z: np.ndarray, sensors: np.ndarray, noise: NoiseModel, ref: int, min_aperture: float = 1.0,
    max_range: float = MAX_RANGE,
) -> Problem:  # fmt: skip
    """:class:`Problem` from inputs known to be valid (finite float64 ``z (M-1,)``, ``sensors (M, 2)``, ``ref``)."""
    kind = screen_geometry(sensors, min_aperture)
    return Problem(z, sensors, noise, ref, kind, z.tolist(), sensors.tolist(), max_range)


def make_problem(
    z: object, sensors: object, noise: object, ref: object, min_aperture: object = 1.0, max_range: object = MAX_RANGE
) -> Problem:
    """Validate ``z (M-1,)``, ``sensors (M, 2)`` (M >= 3), ``noise``, ``ref``, ``min_aperture``, ``max_range`` and
    screen the layout.

    Raises ``ValueError`` naming the parameter, the value and the expected form.
    """
    s = as_points(sensors, "sensors")
    check_sensor_count(s)
    if s.ndim != 2:
        raise ValueError(f"sensors must have shape (M, 2) (one snapshot); got shape {s.shape}")
    M = s.shape[0]
    ref = as_index(ref, "ref", M)
    check_noise(noise)
    try:
        zz = np.asarray(z, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"z must be a real array of M-1 = {M - 1} range differences [m]; got {z!r}") from exc
    if zz.shape != (M - 1,):
        raise ValueError(f"z must have shape (M-1,) = ({M - 1},) for M = {M} sensors; got shape {zz.shape}")
    if not math.isfinite(sum(zz.tolist())) and not np.isfinite(zz).all():
        raise ValueError(f"z must be finite; got {zz!r}")
    max_range = as_real(max_range, "max_range", low=0.0, strict=True, what="a finite number > 0 [m]")
    return trusted_problem(zz, s, noise, ref, min_aperture, max_range)


def as_hint(hint: object, name: str = "hint") -> np.ndarray | None:
    """``None`` or one finite point ``(2,)``."""
    if hint is None:
        return None
    h = as_points(hint, name)
    if h.shape != (2,):
        raise ValueError(f"{name} must be one point, shape (2,), or None; got shape {h.shape}")
    return h


def weights_at(pts: list[list[float]], noise: NoiseModel, x: float, y: float) -> list[float]:
    """``w_i = 1 / sigma^2(r_i)`` at the point ``(x, y)`` [1/m^2] (ranges floored at 1e-300 m)."""
    return [1.0 / noise.variance(max(math.hypot(x - sx, y - sy), 1e-300)) for sx, sy in pts]


#: Sensors whose centred coordinates have second singular value below this fraction of the
#: first are treated as collinear (the emitter's mirror image fits the data equally well).
COLLINEAR_RTOL = 1e-6

#: A pivot below this fraction of its diagonal entries makes a closed-form linear system singular.
SINGULAR_PIVOT = 1e-12


COINCIDENT = "sensors coincident: aperture below min_aperture, TDOAs cannot exceed it"


def screen_geometry(sensors: np.ndarray, min_aperture: object) -> str | None:
    """``"coincident"``, ``"collinear"`` or ``None`` for a sensor layout ``(M, 2)``.

    Coincident: the aperture (largest sensor-sensor distance) is below ``min_aperture`` [m]
    (TDOAs are bounded by it) or below 1e-9 of the coordinates' magnitude. Collinear: the second
    singular value of the centred layout is below :data:`COLLINEAR_RTOL` times the first.
    Scalar code: it runs on every call of the fast closed form. Raises ``ValueError`` for a
    ``min_aperture`` that is not a finite number >= 0.
    """
    as_real(min_aperture, "min_aperture", low=0.0, what="a finite number >= 0 [m]")
    pts = sensors.tolist()
    M = len(pts)
    xs, ys = [p[0] for p in pts], [p[1] for p in pts]
    mx, my = sum(xs) / M, sum(ys) / M
    sxx = sxy = syy = far = 0.0
    for x, y in pts:
        dx, dy = x - mx, y - my
        d2 = dx * dx + dy * dy
        sxx += dx * dx
        sxy += dx * dy
        syy += dy * dy
        if d2 > far:
            far = d2
    big = max(max(map(abs, xs)), max(map(abs, ys)))
    floor2 = max(min_aperture * min_aperture, (1e-9 * big) ** 2)
    if far < floor2:  # the aperture is at least the largest distance from the centroid
        aperture2 = max((p[0] - q[0]) ** 2 + (p[1] - q[1]) ** 2 for i, p in enumerate(pts) for q in pts[i + 1 :])
        if aperture2 < floor2:
            return "coincident"
    half = 0.5 * (sxx + syy)
    rad = math.hypot(0.5 * (sxx - syy), sxy)
    if half - rad <= COLLINEAR_RTOL**2 * (half + rad):  # eigenvalues of the scatter matrix
        return "collinear"
    return None


def line_frame(sensors: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(centroid, unit direction d, unit normal n) of the principal line through the sensors."""
    mean = sensors.mean(axis=0)
    c = sensors - mean
    sxx, sxy, syy = float(c[:, 0] @ c[:, 0]), float(c[:, 0] @ c[:, 1]), float(c[:, 1] @ c[:, 1])
    phi = 0.5 * math.atan2(2.0 * sxy, sxx - syy)
    d = np.array([math.cos(phi), math.sin(phi)])
    return mean, d, np.array([-d[1], d[0]])


def mirror(point: np.ndarray, sensors: np.ndarray) -> np.ndarray:
    """Reflection of ``point`` across the sensors' line (same TDOAs when the sensors are collinear)."""
    mean, _, n = line_frame(sensors)
    return point - 2.0 * float((point - mean) @ n) * n


def pick(candidates: np.ndarray, hint: np.ndarray | None, default: int = 0) -> int:
    """Index of the candidate nearest ``hint``, or ``default`` without one."""
    if hint is None:
        return default
    d = ((candidates - hint) ** 2).sum(axis=1)
    return int(np.argmin(d))
