"""What every single-snapshot estimator returns, and the checks they share.

An estimator never raises on a numerical failure: it returns an
:class:`EstimateResult` whose :class:`Status` says what went wrong and what to
do about it (``throw=True`` turns a non-OK status into :class:`EstimationError`).
Bad *input* (shapes, non-finite values, M < 3, a bad ``ref``, ``z`` of the wrong
length) is a ``ValueError`` at entry, naming the parameter.

The private helpers at the bottom (entry validation, the geometry screen and
:func:`finish`, which attaches the CRLB) are shared by ``closed_form``, ``sdp``
and ``ml`` so that the three estimators report failures identically.
"""

from __future__ import annotations

import enum
import math
import time
from dataclasses import dataclass, field

import numpy as np

from .._validate import as_index, as_points, check_sensor_count
from ..fim import SINGULAR_RTOL, fim_points, fim_sums, inverse_2x2, unit_terms, weighted_mean
from ..measurement import check_noise
from ..noise import NoiseModel

__all__ = ["EstimateResult", "EstimationError", "Status"]


class Status(enum.Enum):
    """Outcome of an estimator; each value is a fix-it message (``code`` is the short name)."""

    OK = "ok: the estimate is valid; covariance is the exact CRLB (J1 + J2) at it"
    SOLVER_FAILED = (
        "the numerical solver returned no usable solution (see detail); position is the closed-form "
        "fallback if one exists, else NaN: check the inputs' scale, or use localize_closed_form / localize_ml"
    )
    INACCURATE = (
        "the solver met only its reduced tolerances (Clarabel AlmostSolved / cvxpy optimal_inaccurate); "
        "position is usable but unverified: check the geometry's conditioning or refine with localize_ml"
    )
    ILL_CONDITIONED = (
        "the geometry cannot locate the emitter (sensors coincident within min_aperture, emitter on the "
        "sensors' line or a baseline extension, or a singular system): the Fisher information the estimator "
        "uses is singular, position is the best guess if any, else NaN; spread the sensors or move them off the line"
    )
    NOT_CONVERGED = (
        "the iteration stopped at max_iter before its step fell below tol; position is the last iterate: "
        "raise max_iter, or start closer (x0)"
    )
    AMBIGUOUS = (
        "more than one position fits the data equally well (M = 3 with two valid roots, or collinear "
        "sensors and the mirror image); position is the one nearest hint (else the likelier one) and all "
        "are in candidates: pass hint, or add a sensor off the line"
    )
    INCONSISTENT = (
        "no position reproduces the range differences exactly (M = 3: noise pushed them outside the "
        "feasible set); position is the closest fit: refine it with localize_ml"
    )

    @property
    def code(self) -> str:
        """Short lower-case name, e.g. ``"solver_failed"`` (a DataFrame column value)."""
        return self.name.lower()


@dataclass(frozen=True, eq=False)
class EstimateResult:
    """One emitter fix.

    Attributes
    ----------
    position : ndarray (2,)
        Estimated emitter position [m]; on failure the best fallback guess, or NaN if none.
    covariance : ndarray (2, 2)
        CRLB ``J^-1`` (exact J1 + J2, eq 7-14) evaluated at ``position`` [m^2]; ``inf`` on the
        diagonal where J is singular or there is no position.
    status : Status
    solve_time_s : float
        Wall time of the call [s], validation included.
    estimator : str
        ``"closed_form"``, ``"sdp"`` or ``"ml"``.
    iterations : int
        Solver iterations (Clarabel interior-point steps summed over solves, or scoring steps).
    candidates : ndarray (K, 2)
        Every position found to fit the data; ``K = 2`` when AMBIGUOUS, ``K = 0`` without a position.
    cost : float
        The estimator's objective at ``position``: the weighted squared residual ``e^T Sigma^-1 e``
        with the ``Sigma`` it last used (closed form, sdp), or the negative log-likelihood without
        its constant (ml); NaN without a position.
    detail : str
        What exactly happened (solver status string, fallback taken), for logs.
    """

    position: np.ndarray
    covariance: np.ndarray
    status: Status
    solve_time_s: float
    estimator: str
    iterations: int = 0
    candidates: np.ndarray = field(default_factory=lambda: np.empty((0, 2)))
    cost: float = math.nan
    detail: str = ""

    @property
    def ok(self) -> bool:
        """True iff ``status is Status.OK``."""
        return self.status is Status.OK


class EstimationError(RuntimeError):
    """Raised by an estimator called with ``throw=True`` whose status is not OK; ``.result`` holds it."""

    def __init__(self, result: EstimateResult) -> None:
        self.result = result
        extra = f" ({result.detail})" if result.detail else ""
        super().__init__(f"{result.estimator}: {result.status.code}: {result.status.value}{extra}")


# --------------------------------------------------------------------------- shared helpers

#: Sensors whose centred coordinates have second singular value below this fraction of the
#: first are treated as collinear (the emitter's mirror image fits the data equally well).
COLLINEAR_RTOL = 1e-6


def validate_inputs(z: object, sensors: object, noise: object, ref: object) -> tuple[np.ndarray, np.ndarray, int]:
    """Check ``z (M-1,)``, ``sensors (M, 2)`` with M >= 3, ``noise`` and ``ref``; return float arrays and ref."""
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
    return zz, s, ref


def as_hint(hint: object, name: str = "hint") -> np.ndarray | None:
    """``None`` or one finite point ``(2,)``."""
    if hint is None:
        return None
    h = as_points(hint, name)
    if h.shape != (2,):
        raise ValueError(f"{name} must be one point, shape (2,), or None; got shape {h.shape}")
    return h


COINCIDENT = "sensors coincident: aperture below min_aperture, TDOAs cannot exceed it"


def screen_geometry(sensors: np.ndarray, min_aperture: object) -> str | None:
    """``"coincident"``, ``"collinear"`` or ``None`` for a sensor layout ``(M, 2)``.

    Coincident: the aperture (largest sensor-sensor distance) is below ``min_aperture`` [m]
    (TDOAs are bounded by it) or below 1e-9 of the coordinates' magnitude. Collinear: the second
    singular value of the centred layout is below :data:`COLLINEAR_RTOL` times the first.
    Scalar code: it runs on every call of the fast closed form. Raises ``ValueError`` for a
    ``min_aperture`` that is not a finite number >= 0.
    """
    if not (isinstance(min_aperture, (int, float)) and 0.0 <= min_aperture < math.inf):
        raise ValueError(f"min_aperture must be a finite number >= 0 [m]; got {min_aperture!r}")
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


def crlb_at(
    sensors: np.ndarray, x: np.ndarray, noise: NoiseModel, pts: list[list[float]] | None = None
) -> tuple[np.ndarray, bool]:
    """(CRLB ``J^-1`` (2, 2) at ``x``, J singular?); inf diagonal where singular or undefined.

    Uses the engine's validated-input kernel (inputs were validated at entry); ``pts`` is
    ``sensors.tolist()`` when the caller already has it.
    """
    ex, ey = x.tolist()
    if not (math.isfinite(ex) and math.isfinite(ey)):
        return np.array([[math.inf, 0.0], [0.0, math.inf]]), True
    try:
        J = fim_points(sensors.tolist() if pts is None else pts, ex, ey, noise, True)
    except ValueError:  # estimate exactly on a sensor: the model is singular there
        return np.array([[math.inf, 0.0], [0.0, math.inf]]), True
    c11, c12, c22 = inverse_2x2(*J)
    return np.array([[c11, c12], [c12, c22]]), c11 == math.inf


def weights_at(pts: list[list[float]], noise: NoiseModel, x: float, y: float) -> list[float]:
    """``w_i = 1 / sigma^2(r_i)`` at the point ``(x, y)`` [1/m^2] (ranges floored at 1e-300 m)."""
    return [1.0 / noise.variance(max(math.hypot(x - sx, y - sy), 1e-300)) for sx, sy in pts]


def fit_stats(zl: list[float], pts: list[list[float]], ref: int, x: np.ndarray, w: list[float]) -> tuple[float, bool]:
    """(``e^T Sigma^-1 e`` with ``e = z - T r(x)``, is J1(x) singular?) in one scalar pass.

    ``Sigma^-1 = diag(w') - w' w'^T / sum(w)`` for the weights ``w`` the estimator used;
    ``J1 = sum_i w_i (u_i - ubar)(u_i - ubar)^T`` (MATH.md), singular as in
    :data:`tdoa.fim.SINGULAR_RTOL`. J1, the information of the TDOA values alone (all that the
    closed form and the SDP use), is exactly singular iff the bearings ``u_i`` take at most two
    values, whatever the positive weights.
    """
    ex, ey = x.tolist()
    r, ux, uy = [], [], []
    for sx, sy in pts:
        dx, dy = ex - sx, ey - sy
        ri = math.sqrt(dx * dx + dy * dy)
        if not ri > 0.0:
            return math.nan, True
        r.append(ri)
        ux.append(dx / ri)
        uy.append(dy / ri)
    return _fit_sums(zl, ref, r, ux, uy, w)


def _fit_sums(zl, ref, r, ux, uy, w):
    """The sums of :func:`fit_stats` from the ranges ``r_i`` and unit vectors ``u_i`` at the point."""
    wtot = math.fsum(w)
    mx, my = weighted_mean(w, ux, uy, wtot)
    j11 = j12 = j22 = swe = swe2 = 0.0
    rref = r[ref]
    j = 0
    for i, wi in enumerate(w):
        cx, cy = ux[i] - mx, uy[i] - my
        j11 += wi * cx * cx
        j12 += wi * cx * cy
        j22 += wi * cy * cy
        if i != ref:
            e = zl[j] - (r[i] - rref)
            swe += wi * e
            swe2 += wi * e * e
            j += 1
    tr = j11 + j22
    return swe2 - swe * swe / wtot, not (j11 * j22 - j12 * j12 > SINGULAR_RTOL * tr * tr)


def fit_and_crlb(
    zl: list[float], pts: list[list[float]], ref: int, x: np.ndarray, w: list[float] | None, noise: NoiseModel
) -> tuple[float, bool, tuple[np.ndarray, bool]]:
    """:func:`fit_stats` (weights ``w``, or ``None``: ``1/sigma^2`` at ``x``) and :func:`crlb_at` in one pass.

    The ranges and unit vectors at ``x`` are computed once; each result is the one the two
    functions give. Returns ``(cost, J1 singular, (CRLB (2, 2), J singular))``, for :func:`finish`.
    """
    ex, ey = x.tolist()
    r, ux, uy, wx, c, bad = unit_terms(pts, ex, ey, noise, True)
    if bad is not None:  # on a sensor, or no finite position: the model is singular there
        return math.nan, True, (np.array([[math.inf, 0.0], [0.0, math.inf]]), True)
    cost, j1_singular = _fit_sums(zl, ref, r, ux, uy, wx if w is None else w)
    j11, j12, j22, j2 = fim_sums(ux, uy, wx, c)
    if j2 is not None:
        j11, j12, j22 = j11 + j2[0], j12 + j2[1], j22 + j2[2]
    c11, c12, c22 = inverse_2x2(j11, j12, j22)
    return cost, j1_singular, (np.array([[c11, c12], [c12, c22]]), c11 == math.inf)


def finish(
    estimator: str,
    position: np.ndarray | None,
    status: Status,
    t0: float,
    sensors: np.ndarray,
    noise: NoiseModel,
    *,
    throw: bool,
    iterations: int = 0,
    candidates: np.ndarray | None = None,
    cost: float = math.nan,
    detail: str = "",
    info_singular: bool = False,
    pts: list[list[float]] | None = None,
    crlb: tuple[np.ndarray, bool] | None = None,
) -> EstimateResult:
    """Attach the CRLB at the estimate, enforce the status contract, and raise if ``throw``.

    A non-finite position never carries OK (it becomes SOLVER_FAILED). An OK estimate at which
    J, or the information the estimator uses (``info_singular``: J1 for the TDOA-only estimators,
    from :func:`fit_stats`), is singular becomes ILL_CONDITIONED. ``pts`` is ``sensors.tolist()``
    if the caller has it; ``crlb`` is :func:`crlb_at` at ``position`` if the caller has it (from
    :func:`fit_and_crlb`).
    """
    pos = np.full(2, math.nan) if position is None else np.array(position, dtype=np.float64)
    cov, singular = crlb_at(sensors, pos, noise, pts) if crlb is None else crlb
    px, py = pos.tolist()
    finite = math.isfinite(px) and math.isfinite(py)
    if status is Status.OK and not finite:
        status, detail = Status.SOLVER_FAILED, (detail + "; " if detail else "") + "no finite position"
    elif status is Status.OK and (singular or info_singular):
        status = Status.ILL_CONDITIONED
        detail = (detail + "; " if detail else "") + ("J" if singular else "J1") + " singular at the estimate"
    if candidates is None:
        candidates = pos[None, :] if finite else np.empty((0, 2))
    else:
        candidates = np.array(candidates, dtype=np.float64).reshape(-1, 2)
    pos.flags.writeable = False
    cov.flags.writeable = False
    candidates.flags.writeable = False
    result = EstimateResult(
        pos, cov, status, time.perf_counter() - t0, estimator, int(iterations), candidates, float(cost), detail
    )
    if throw and status is not Status.OK:
        raise EstimationError(result)
    return result


def pick(candidates: np.ndarray, hint: np.ndarray | None, default: int = 0) -> int:
    """Index of the candidate nearest ``hint``, or ``default`` without one."""
    if hint is None:
        return default
    d = ((candidates - hint) ** 2).sum(axis=1)
    return int(np.argmin(d))
