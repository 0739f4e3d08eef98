r"""Static sensor-emitter geometry (paper §3.1, Figures 1-2): Tr J surface, optimal layouts, CRLB maps.

Three computations, each on the exact FIM of :mod:`tdoa.fim` (J1 + J2, or J1 alone):

* :func:`trace_surface` -- Figure 1: ``Tr J`` for M = 3 sensors at one common range ``r``
  from the emitter, over the angle separations ``A = theta2 - theta1`` and
  ``B = theta3 - theta2`` (docs/math.md: the reading with a unique maximum, at A = B = 120 deg,
  and the one that fits the printed domain ``A + B <= 2 pi``). At equal ranges
  ``Tr J = M eta1 - eta2 |sum u_i|^2`` (eq 35, corrected), maximal where ``sum u_i = 0``.
* :func:`optimal_geometry` -- Figure 2: the uniform angular array (eq 37) of M sensors at
  range ``r`` (the paper's R_l), its tr CRLB, and the closed-form minimum over all
  equal-range layouts (eq 30, corrected); :func:`numeric_optimum` confirms it by
  minimising tr CRLB over the bearings from random starts.
* :func:`crlb_map` -- tr CRLB over a grid of emitter positions for a fixed sensor layout,
  in one batched FIM call (+inf where J is singular or a grid point sits on a sensor).

Angles are in degrees only at this module's edge (the surface grid); everything else is
SI (m, rad). Points are rows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from ._validate import as_points, as_positive, check_sensor_count
from .fim import crlb_trace, fim, fim_batched, inverse_2x2
from .geometry import uaa
from .measurement import check_noise
from .noise import NoiseModel

__all__ = [
    "CrlbMap",
    "OptimalGeometry",
    "TraceSurface",
    "crlb_map",
    "equal_range_sensors",
    "numeric_optimum",
    "optimal_geometry",
    "pixel_grid",
    "trace_surface",
]

#: Relative margin by which a range that equals the noise model's ``r0`` (to 1e-9) is
#: moved to the intended side of ``r0``: the FIM jumps there (J2 switches on), and
#: rounding in the sensor coordinates (~1 ulp) would otherwise pick the branch at random.
R0_MARGIN = 1e-12


def check_M(M: object) -> int:
    if isinstance(M, bool) or not isinstance(M, (int, np.integer)) or M < 3:
        raise ValueError(f"M must be an integer >= 3 (TDOA in 2-D needs three sensors); got {M!r}")
    return int(M)


def _branch_safe_range(r: float, noise: NoiseModel) -> float:
    """``r``, moved by :data:`R0_MARGIN` to its own side of ``noise.r0`` when it equals r0 to 1e-9."""
    r0 = getattr(noise, "r0", None)
    if r0 is None or abs(r - r0) > 1e-9 * r0:
        return r
    return r * (1.0 - R0_MARGIN) if r <= r0 else r * (1.0 + R0_MARGIN)


def equal_range_sensors(theta: object, r: float, emitter: object = (0.0, 0.0)) -> np.ndarray:
    """Sensors at range ``r`` [m] whose bearings of the emitter are ``theta`` [rad].

    Sensor i sits at ``emitter - r (cos theta_i, sin theta_i)``, so that
    ``u_i = (emitter - s_i)/r_i = (cos theta_i, sin theta_i)`` (eq 24).

    Returns
    -------
    ndarray, shape (..., M, 2)
    """
    t = np.asarray(theta, dtype=np.float64)
    e = as_points(emitter, "emitter")
    if e.shape != (2,):
        raise ValueError(f"emitter must be one point, shape (2,); got shape {e.shape}")
    return e - r * np.stack([np.cos(t), np.sin(t)], axis=-1)


# --- Figure 1 -------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class TraceSurface:
    """``Tr J`` for M = 3 at equal ranges over (A, B) (Figure 1).

    Attributes
    ----------
    A_deg, B_deg : ndarray (n,)
        Grid of ``A = theta2 - theta1`` and ``B = theta3 - theta2`` [deg], 0 to 360.
    trace : ndarray (n, n)
        ``trace[i, j] = Tr J`` [1/m^2] at ``A = A_deg[i]``, ``B = B_deg[j]``; NaN where
        ``A + B > 360`` (outside the domain).
    r : float
        The common sensor-emitter range [m].
    variance_term : bool
        Whether J includes J2.
    argmax_deg : (float, float)
        (A, B) [deg] of the largest grid value.
    max_value : float
        That value [1/m^2].
    """

    A_deg: np.ndarray
    B_deg: np.ndarray
    trace: np.ndarray
    r: float
    variance_term: bool
    argmax_deg: tuple[float, float]
    max_value: float


def trace_surface(noise: NoiseModel, *, r: float, step_deg: float = 1.0, variance_term: bool = True) -> TraceSurface:
    """Figure 1: ``Tr J`` of three sensors at range ``r`` over the angle separations (A, B).

    The bearings are ``theta = (0, A, A + B)``; the FIM is the general one (eq 8-14,
    corrected), evaluated for all grid points in one batched call.

    Parameters
    ----------
    noise : NoiseModel
        Range-noise model, e.g. ``paper_noise()``.
    r : float
        Common range [m]; beyond the noise model's ``r0`` J2 is active.
    step_deg : float
        Grid step [deg]; ``360 / step_deg`` must be an integer so the grid ends at 360.
    variance_term : bool
        ``True``: J1 + J2; ``False``: J1 alone.

    Returns
    -------
    TraceSurface
    """
    check_noise(noise)
    r = as_positive(r, "r", " m")
    step = as_positive(step_deg, "step_deg", " deg")
    n_steps = 360.0 / step
    if step > 120.0 or abs(n_steps - round(n_steps)) > 1e-9 * n_steps:
        raise ValueError(f"step_deg must divide 360 deg into a whole number of steps (<= 120 deg); got {step_deg!r}")
    grid = np.linspace(0.0, 360.0, round(n_steps) + 1)
    a, b = np.meshgrid(grid, grid, indexing="ij")
    theta = np.radians(np.stack([np.zeros_like(a), a, a + b], axis=-1))
    J = fim(equal_range_sensors(theta, r), np.zeros(2), noise, variance_term=bool(variance_term))
    tr = np.where(a + b <= 360.0 + 1e-9, J[..., 0, 0] + J[..., 1, 1], np.nan)
    i, j = np.unravel_index(np.nanargmax(tr), tr.shape)
    for arr in (grid, tr):
        arr.flags.writeable = False
    return TraceSurface(
        A_deg=grid,
        B_deg=grid,
        trace=tr,
        r=r,
        variance_term=bool(variance_term),
        argmax_deg=(float(grid[i]), float(grid[j])),
        max_value=float(tr[i, j]),
    )


# --- Figure 2 -------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class OptimalGeometry:
    """A uniform angular array at range ``r`` and its bound (Figure 2).

    Attributes
    ----------
    M : int
    r : float
        Range of every sensor [m] (moved by at most ``R0_MARGIN r`` off the noise
        model's ``r0`` when it equals it, so that every sensor is on the intended branch).
    sensors : ndarray (M, 2)
        Sensor positions [m]; sensor i at angle ``theta0 + 2 pi i / M`` around the emitter.
    emitter : ndarray (2,)
    crlb_trace : float
        tr CRLB of this layout [m^2] (general FIM, J1 + J2 unless ``variance_term`` is False).
    bound : float
        Closed-form minimum of tr CRLB over all equal-range layouts at ``r`` [m^2]:
        ``4 / (M / sigma^2 + c^2 (M - 2) / 2)``, ``sigma^2 = sigma^2(r)`` and
        ``c = d ln sigma^2 / dr`` (0 without J2); for eq (6) beyond r0 this is the
        corrected eq (30), ``4 / (M eta1)``. Valid while ``eta2 >= 0`` (``beta <= M/2``).
    variance_term : bool
    """

    M: int
    r: float
    sensors: np.ndarray
    emitter: np.ndarray
    crlb_trace: float
    bound: float
    variance_term: bool


def _uaa_bound(M: int, r: float, noise: NoiseModel, variance_term: bool) -> float:
    sigma2 = float(noise.variance(float(r)))
    c = noise.dlog_variance(float(r)) if variance_term else None
    c = 0.0 if c is None else float(c)
    return 4.0 / (M / sigma2 + 0.5 * c * c * (M - 2))


def optimal_geometry(
    M: int,
    r: float,
    noise: NoiseModel,
    *,
    theta0: float = math.pi / 2,
    emitter: object = (0.0, 0.0),
    variance_term: bool = True,
) -> OptimalGeometry:
    """Figure 2: the uniform angular array (eq 37) of ``M`` sensors at range ``r`` around ``emitter``.

    Theorem 3 (docs/math.md): at equal ranges it minimises tr CRLB whenever ``beta <= M/2`` (with J1 alone at any beta);
    for M = 4, 5 it is the unique minimiser (up to rotation), for M = 3 too, while ``beta < M/2`` (at ``beta = M/2``
    the variance term cancels ``|sum u|^2`` in tr J and other layouts tie).

    Parameters
    ----------
    M : int
        Number of sensors, >= 3.
    r : float
        Common range [m], e.g. R_l. A range equal to the noise model's ``r0`` counts as
        ``r <= r0`` (J2 off), as eq (6) defines it.
    noise : NoiseModel
    theta0 : float
        Angle [rad] of sensor 0 seen from the emitter (pi/2: north); any value is optimal.
    emitter : array (2,)
        Emitter position [m].
    variance_term : bool
        Include J2 in the FIM.
    """
    M = check_M(M)
    r = as_positive(r, "r", " m")
    check_noise(noise)
    e = as_points(emitter, "emitter")
    if e.shape != (2,):
        raise ValueError(f"emitter must be one point, shape (2,); got shape {e.shape}")
    r_eff = _branch_safe_range(r, noise)
    sensors = uaa(M, r_eff, theta0=theta0, center=e)
    sensors.flags.writeable = False
    value = float(crlb_trace(sensors, e, noise, variance_term=bool(variance_term)))
    return OptimalGeometry(
        M=M,
        r=r_eff,
        sensors=sensors,
        emitter=e.copy(),
        crlb_trace=value,
        bound=_uaa_bound(M, r_eff, noise, bool(variance_term)),
        variance_term=bool(variance_term),
    )


def numeric_optimum(
    M: int,
    r: float,
    noise: NoiseModel,
    *,
    rng: np.random.Generator,
    n_starts: int = 8,
    variance_term: bool = True,
) -> tuple[float, np.ndarray]:
    """Smallest tr CRLB [m^2] over equal-range layouts of ``M`` sensors at range ``r``, numerically.

    Minimises ``ln tr CRLB`` over the bearings theta_2..theta_M (theta_1 = 0: the bound is
    rotation invariant) with L-BFGS-B from ``n_starts`` uniform random starts. An
    independent check of :func:`optimal_geometry` (Theorem 3).

    Returns
    -------
    (value, theta)
        The best value found and its bearings [rad], shape (M,), in [0, 2 pi).
    """
    M = check_M(M)
    check_noise(noise)
    r = _branch_safe_range(as_positive(r, "r", " m"), noise)
    variance_term = bool(variance_term)
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng must be a numpy.random.Generator; got {rng!r}")
    if isinstance(n_starts, bool) or not isinstance(n_starts, (int, np.integer)) or n_starts < 1:
        raise ValueError(f"n_starts must be an integer >= 1; got {n_starts!r}")
    emitter = np.zeros(2)

    def objective(free: np.ndarray) -> float:
        theta = np.concatenate([[0.0], free])
        value = float(crlb_trace(equal_range_sensors(theta, r), emitter, noise, variance_term=variance_term))
        return math.log(min(value, 1e300))

    best_value, best_theta = math.inf, np.zeros(M)
    for _ in range(int(n_starts)):
        res = minimize(objective, rng.uniform(0.0, 2.0 * np.pi, M - 1), method="L-BFGS-B")
        value = math.exp(res.fun)
        if value < best_value:
            best_value, best_theta = value, np.mod(np.concatenate([[0.0], res.x]), 2.0 * np.pi)
    return best_value, best_theta


# --- CRLB heat maps -------------------------------------------------------------------------


def pixel_grid(center: float, half_width: float, n: int) -> np.ndarray:
    """Centres of ``n`` equal cells covering ``[center - half_width, center + half_width]`` [m].

    Cell centres (not edges) keep grid points off round-number sensor positions and map
    one-to-one onto image pixels.
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 2:
        raise ValueError(f"n must be an integer >= 2 (cells per axis); got {n!r}")
    half_width = as_positive(half_width, "half_width", " m")
    try:
        c = float(center)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"center must be a finite coordinate [m]; got {center!r}") from exc
    if not math.isfinite(c):
        raise ValueError(f"center must be a finite coordinate [m]; got {center!r}")
    d = 2.0 * half_width / n
    return c - half_width + d * (np.arange(n) + 0.5)


def _axis(a: object, name: str) -> np.ndarray:
    try:
        arr = np.asarray(a, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a 1-D array of grid coordinates [m]; got {a!r}") from exc
    if arr.ndim != 1 or arr.size < 1 or not np.isfinite(arr).all():
        raise ValueError(f"{name} must be a non-empty 1-D finite array of grid coordinates [m]; got shape {arr.shape}")
    if arr.size > 1 and not (np.diff(arr) > 0).all():
        raise ValueError(f"{name} must be strictly increasing")
    return arr


@dataclass(frozen=True, eq=False)
class CrlbMap:
    """tr CRLB over a grid of emitter positions for one sensor layout.

    Attributes
    ----------
    x : ndarray (nx,)
    y : ndarray (ny,)
        Grid axes [m], increasing.
    crlb_trace : ndarray (ny, nx)
        ``crlb_trace[k, j]`` = tr CRLB [m^2] with the emitter at ``(x[j], y[k])``;
        +inf where J is singular or the point coincides with a sensor.
    sensors : ndarray (M, 2)
    variance_term : bool
    """

    x: np.ndarray
    y: np.ndarray
    crlb_trace: np.ndarray
    sensors: np.ndarray
    variance_term: bool


def crlb_map(sensors: object, noise: NoiseModel, *, x: object, y: object, variance_term: bool = True) -> CrlbMap:
    """tr CRLB [m^2] of a fixed layout for every emitter position on the grid ``x`` by ``y``.

    One batched FIM evaluation (about 2 million geometries per second); the values equal
    :func:`tdoa.crlb_trace` point by point.

    Parameters
    ----------
    sensors : array (M, 2)
        Sensor positions [m], M >= 3.
    noise : NoiseModel
    x, y : array (nx,), (ny,)
        Increasing grid axes [m], e.g. from :func:`pixel_grid`.
    variance_term : bool
        Include J2.
    """
    s = as_points(sensors, "sensors").copy()
    check_sensor_count(s)
    if s.ndim != 2:
        raise ValueError(f"sensors must be one layout, shape (M, 2); got shape {s.shape}")
    check_noise(noise)
    gx, gy = _axis(x, "x"), _axis(y, "y")
    e = np.stack(np.meshgrid(gx, gy, indexing="xy"), axis=-1)  # (ny, nx, 2)
    with np.errstate(invalid="ignore", divide="ignore"):  # a point on a sensor: NaN entries, then +inf
        J11, J12, J22 = fim_batched(s, e, noise, bool(variance_term), strict=False)
        i11, _, i22 = inverse_2x2(J11, J12, J22)
    tr = np.asarray(i11 + i22)
    for arr in (gx, gy, tr, s):
        arr.flags.writeable = False
    return CrlbMap(x=gx, y=gy, crlb_trace=tr, sensors=s, variance_term=bool(variance_term))
