"""What every single-snapshot estimator returns, and the one place where a fix is scored.

An estimator validates its inputs once (:mod:`tdoa.estimators.problem`), solves, and hands its
:class:`Solution` to :func:`build_result`, which scores it the same way for every estimator:

* the two Cramér-Rao bounds at the estimate, ``J1^-1`` (the mean-only bound: the information in
  the TDOA values alone, all that the closed form and the SDP use) and ``(J1 + J2)^-1`` (the full
  bound, which the full-likelihood ML targets; eq 7-14), from one pass of the FIM kernel;
* the estimate's residual ``e^T Sigma(x)^-1 e``, ``e = z - T r(x)``: chi-square with ``M - 3``
  degrees of freedom at a correct fix (M - 1 TDOAs, 2 unknowns), so above its 99.9% point
  (M >= 4) the fix does not explain the data: POOR_FIT;
* the likelihood-ratio test, on the full negative log-likelihood ``l`` and its minima on the
  global search's grid (:mod:`tdoa.estimators.search`; the ML passes the grid it searched):
  ``2 (l(x) - l_min)``, ``l_min`` the lowest grid minimum (an upper bound of the true minimum, so
  the test errs towards OK), is the likelihood-ratio statistic of "the emitter is at x",
  chi-square with 2 dof; above its 99.9% point (13.82) the full model puts the emitter elsewhere.
  And the likelihood's 99.9% confidence region ``{x: 2 (l(x) - l_min) <= 13.82}``, read off the
  grid, must stay within 10 sigma (:data:`FAR_D2`) of the reported covariance: when it reaches
  farther, the data do not fix the position as tightly as the covariance says. So must the
  goodness-of-fit 99.9% confidence set ``{x: e^T Sigma(x)^-1 e <= chi2_{M-1} 99.9%}``: the
  residual at the true emitter is chi-square with ``M - 1`` dof whatever the geometry, so this set
  holds the truth in 99.9% of snapshots, and a fix that is more than 10 sigma from the truth is
  OK in at most 0.1% of them. It catches the snapshots that a point inside the swarm fits exactly
  and that the likelihood ratio alone lets through (``log det Sigma`` favours the near point,
  whose noise is small). These are the far field's threshold region, where a mean-only fix
  collapses onto the sensors (small ``J1^-1`` there, an error a thousand times the reported
  sigma). THRESHOLD. The set is conservative: where a point near ``max_range`` only just fits (its noise is
  far larger), it also flags accurate near-field fixes (docs/math.md §6.1 says where);
* the range test: the reported sigma along the range direction (from the sensors' centroid) must
  be below :data:`RANGE_RTOL` of the distance plus the aperture, else the range is nearly
  unobservable and its error skewed. THRESHOLD;
* for the ML, the share of the information along J's weakest direction that J1 holds: below
  :data:`J1_SHARE` the range is carried by the noise level (J2) alone, where the single-snapshot
  error is skewed (the range scales with the residual's size) and the Gaussian bound at the
  estimate understates it. THRESHOLD (the fix is still the global ML: usable to acquire, with a
  wider covariance).

The closed form adds its own check (REFERENCE_DEPENDENT, :func:`tdoa.estimators.closed_form.solve_closed_form`).
An estimator never raises on a numerical failure: the :class:`Status` says what went wrong and
what to do (``throw=True`` turns a non-OK status into :class:`EstimationError`).
"""

from __future__ import annotations

import enum
import functools
import math
import time
from dataclasses import dataclass, field

import numpy as np
import scipy.stats

from ..fim import fim_sums, inverse_2x2, unit_terms
from ..geometry import centroid_aperture, variance_along
from .likelihood import neg_log_likelihood
from .problem import Problem
from .search import Grid, likelihood_grid

__all__ = ["RANGE_RTOL", "EstimateResult", "EstimationError", "Solution", "Status", "build_result", "range_test"]

#: chi-square 99.9% point with 2 degrees of freedom: the threshold test and the NEES calibration.
CHI2_2_999 = float(scipy.stats.chi2.ppf(0.999, 2))


class Status(enum.Enum):
    """Outcome of an estimator; each value is a fix-it message (``code`` is the short name)."""

    OK = (
        "ok: the estimate passed every check (residual, threshold test, bound finite); covariance is the CRLB "
        "the estimator targets at it (see bound: J1 for the mean-only closed form and SDP, J1 + J2 for the ML)"
    )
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

    POOR_FIT = (
        "the fix does not explain the data: its residual e^T Sigma^-1 e is above the chi-square (M - 3 dof) 99.9% "
        "point (see detail); an outlier, a wrong noise model or a wrong local minimum: position is unverified, "
        "use localize_ml (global search) or check the noise model"
    )
    THRESHOLD = (
        "threshold region: this snapshot determines the position only weakly (see detail: the full likelihood "
        "prefers another position, its 99.9% confidence region reaches far beyond the reported covariance, the "
        "range is nearly unobservable, or, for ML, the range is carried by the noise level alone), so the error "
        "can be many times the reported sigma; a mean-only fix (closed form, SDP): use localize_ml, whose global "
        "search uses the range information in the noise level (J2); an ML fix: usable to acquire with a wider "
        "covariance, or take more snapshots, fly closer, widen the aperture"
    )
    REFERENCE_DEPENDENT = (
        "the Chan-Ho fix changes with the reference sensor by more than its covariance allows (its first stage "
        "is exactly determined for M = 4, see detail): position is unverified; use localize_sdp or localize_ml, "
        "whose fixes do not depend on the reference"
    )

    @property
    def code(self) -> str:
        """Short lower-case name, e.g. ``"solver_failed"`` (a DataFrame column value)."""
        return self.name.lower()


#: Which bound an estimator's ``covariance`` is: J1^-1 for the mean-only estimators, (J1 + J2)^-1 for ML.
BOUND = {"closed_form": "J1", "sdp": "J1", "ml": "J1+J2"}

_INF2 = np.array([[math.inf, 0.0], [0.0, math.inf]])


@dataclass(frozen=True, eq=False)
class EstimateResult:
    """One emitter fix.

    Attributes
    ----------
    position : ndarray (2,)
        Estimated emitter position [m]; on failure the best fallback guess, or NaN if none.
    covariance : ndarray (2, 2)
        The bound the estimator targets, at ``position`` [m^2]: ``crlb_j1`` for the mean-only
        estimators (closed form, SDP), ``crlb_full`` for ML (see ``bound``); ``inf`` on the
        diagonal where that information is singular or there is no position.
    status : Status
    solve_time_s : float
        Wall time of the call [s], validation included.
    estimator : str
        ``"closed_form"``, ``"sdp"`` or ``"ml"``.
    iterations : int
        Solver iterations (Clarabel interior-point steps summed over solves, or refinement steps).
    candidates : ndarray (K, 2)
        Every position found to fit the data; ``K = 2`` when AMBIGUOUS, ``K = 0`` without a position.
    cost : float
        The estimator's objective at ``position``: the residual ``e^T Sigma(x)^-1 e`` (closed form,
        sdp) or the negative log-likelihood without ``(M-1)/2 log 2 pi`` (ml); NaN without a position.
    detail : str
        What exactly happened (solver status string, fallback taken, the failed check), for logs.
    bound : str
        Which bound ``covariance`` is: ``"J1"`` (mean-only, ``J1^-1``) or ``"J1+J2"`` (full, ``(J1 + J2)^-1``),
        both evaluated at ``position``.
    crlb_j1, crlb_full : ndarray (2, 2)
        ``J1^-1`` and ``(J1 + J2)^-1`` at ``position`` [m^2] (inf diagonal where singular).
    residual : float
        ``e^T Sigma(x)^-1 e`` at ``position``, chi-square with M - 3 dof at a correct fix; NaN without one.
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
    bound: str = "J1+J2"
    crlb_j1: np.ndarray = field(default_factory=lambda: _INF2.copy())
    crlb_full: np.ndarray = field(default_factory=lambda: _INF2.copy())
    residual: float = math.nan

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


@dataclass(frozen=True, eq=False)
class Solution:
    """What a solver found, before scoring: position (None: none), status, and its own bookkeeping.

    ``cost`` is the ML's negative log-likelihood; the mean-only estimators leave it NaN and
    :func:`build_result` fills in their residual. ``grid`` is the likelihood grid of
    :func:`tdoa.estimators.search.likelihood_grid` if the solver computed it (else the scoring does).
    """

    position: np.ndarray | None
    status: Status
    iterations: int = 0
    candidates: np.ndarray | None = None
    cost: float = math.nan
    detail: str = ""
    grid: Grid | None = None


@functools.cache
def chi2_999(dof: int) -> float:
    """99.9% point of the chi-square distribution with ``dof`` degrees of freedom."""
    return float(scipy.stats.chi2.ppf(0.999, dof))


def bounds_at(p: Problem, x: float, y: float):
    """``(J1^-1, (J1 + J2)^-1, e^T Sigma(x)^-1 e, J1 share)`` at the emitter position ``(x, y)``, one kernel pass.

    The bounds are (2, 2) arrays [m^2]; the share is :func:`j1_share`. Infinite bounds, a NaN
    residual and share 0 at a position on a sensor or not finite.
    """
    if not (math.isfinite(x) and math.isfinite(y)):
        return _INF2.copy(), _INF2.copy(), math.nan, 0.0
    r, ux, uy, w, c, bad = unit_terms(p.pts, x, y, p.noise, True)
    if bad is not None:
        return _INF2.copy(), _INF2.copy(), math.nan, 0.0
    j1 = fim_sums(ux, uy, w, c)
    j2 = j1[3]
    j = j1[:3] if j2 is None else (j1[0] + j2[0], j1[1] + j2[1], j1[2] + j2[2])
    c1 = inverse_2x2(*j1[:3])
    cf = c1 if j2 is None else inverse_2x2(*j)
    return _sym(c1), _sym(cf), residual(p, r, w), j1_share(j1[:3], j)


def residual(p: Problem, r: list[float], w: list[float]) -> float:
    """``e^T Sigma^-1 e``, ``e = z - T r``, with ``Sigma^-1 = diag(w') - w' w'^T / sum(w)`` (eq 3)."""
    ref = p.ref
    rref = r[ref]
    swe = swe2 = 0.0
    j = 0
    for i, wi in enumerate(w):
        if i != ref:
            e = p.zl[j] - (r[i] - rref)
            swe += wi * e
            swe2 += wi * e * e
            j += 1
    return swe2 - swe * swe / math.fsum(w)


def _sym(c: tuple[float, float, float]) -> np.ndarray:
    return np.array([[c[0], c[1]], [c[1], c[2]]])


#: Mahalanobis^2 (under the reported covariance) beyond which a point of the likelihood's 99.9% confidence
#: region means the covariance does not describe the error: 10 sigma.
FAR_D2 = 100.0
#: The fix's range is "nearly unobservable" when its reported sigma along the range direction exceeds this
#: fraction of (its distance from the sensors' centroid + the aperture): the linearisation behind a Gaussian
#: bound needs sigma_r << r, and beyond it the range error is skewed.
RANGE_RTOL = 0.1
#: ML: the fix's range is "carried by the noise level" when J1 holds less than this share of the
#: information along J's weakest direction.
J1_SHARE = 0.5


def range_test(sensors: np.ndarray, x: float, y: float, cov: np.ndarray) -> str | None:
    """Why the fix at ``(x, y)`` [m] with covariance ``cov`` (2, 2) [m^2] has a nearly unobservable range
    (:data:`RANGE_RTOL`; ``sensors (M, 2)`` [m]), or None."""
    (cx, cy), aperture = centroid_aperture(sensors)
    rho = math.hypot(x - cx, y - cy)
    if rho > 0.0:
        ux, uy = (x - cx) / rho, (y - cy) / rho
        var = variance_along(np.asarray(cov, dtype=float), ux, uy)
    else:
        var = 0.0
    if math.sqrt(var) > RANGE_RTOL * (rho + aperture):
        return (f"the range is nearly unobservable: sigma along it {math.sqrt(var):.4g} m > {RANGE_RTOL:g} x "
                f"(distance from the centroid + aperture) = {RANGE_RTOL * (rho + aperture):.4g} m")  # fmt: skip
    return None


def threshold_test(p: Problem, x: float, y: float, cov: np.ndarray, grid: Grid | None) -> str | None:
    """Why the fix at ``(x, y)`` with covariance ``cov`` is in the threshold region (module docstring), or None.

    ``grid``: :func:`~tdoa.estimators.search.likelihood_grid`, or None to compute it.
    """
    out = neg_log_likelihood(p.z, p.sensors, p.noise, p.ref, x, y, grad=False)
    if out is None:
        return None
    l_fix = out[0]
    grid = likelihood_grid(p.z, p.sensors, p.noise, p.ref, p.max_range) if grid is None else grid
    if not grid.minima:
        return None
    gap = 2.0 * (l_fix - grid.minima[0][0])
    if gap > CHI2_2_999:
        return f"the full likelihood prefers another position: 2 (l(x) - l_min) = {gap:.4g} > {CHI2_2_999:.4g}"
    c11, c12, c22 = float(cov[0, 0]), float(cov[0, 1]), float(cov[1, 1])
    det = c11 * c22 - c12 * c12
    if not det > 0.0:
        return None
    dx, dy = grid.x - x, grid.y - y
    d2 = (c22 * dx * dx - 2.0 * c12 * dx * dy + c11 * dy * dy) / det
    q_max = chi2_999(p.M - 1)
    regions = (
        ("likelihood-ratio", 2.0 * (grid.f - min(l_fix, grid.minima[0][0])) <= CHI2_2_999),
        ("goodness-of-fit", grid.q <= q_max),
    )
    for name, inside in regions:
        reach = d2[inside].max(initial=0.0)
        if reach > FAR_D2:
            far = float(np.sqrt(dx * dx + dy * dy)[inside & (d2 > FAR_D2)].max())
            return (f"the {name} 99.9% confidence region reaches {far:.4g} m from the fix, {math.sqrt(reach):.3g} "
                    "sigma of the reported covariance")  # fmt: skip
    return None


def j1_share(j1: tuple[float, float, float], j: tuple[float, float, float]) -> float:
    """Share of the information along J's weakest direction ``v`` that J1 holds: ``v^T J1 v / v^T J v``."""
    j11, j12, j22 = j
    half, rad = 0.5 * (j11 + j22), math.hypot(0.5 * (j11 - j22), j12)
    lam = half - rad
    if j12 != 0.0:
        vx, vy = j12, lam - j11
    else:
        vx, vy = (1.0, 0.0) if j11 <= j22 else (0.0, 1.0)
    den = j11 * vx * vx + 2.0 * j12 * vx * vy + j22 * vy * vy
    num = j1[0] * vx * vx + 2.0 * j1[1] * vx * vy + j1[2] * vy * vy
    return num / den if den > 0.0 else 0.0


def build_result(
    estimator: str, p: Problem, sol: Solution, t0: float, *, throw: bool = False, checks: bool = True
) -> EstimateResult:
    """Score ``sol`` (module docstring) and build the one :class:`EstimateResult`; raise if ``throw`` and not OK.

    The checks apply only to a solution whose status is OK, in this order: a non-finite position
    is SOLVER_FAILED; a singular targeted information (J1 for the mean-only estimators, J1 + J2
    for ML; singular as :data:`tdoa.fim.SINGULAR_RTOL`) is ILL_CONDITIONED; then POOR_FIT
    (M >= 4), then THRESHOLD. ``checks=False`` skips the last two (for a caller that gates fixes
    itself, e.g. the closed loop's innovation gate); the residual is still reported.
    """
    bound = BOUND.get(estimator, "J1+J2")
    pos = np.full(2, math.nan) if sol.position is None else np.array(sol.position, dtype=np.float64)
    px, py = pos.tolist()
    c1, cf, res, share = bounds_at(p, px, py)
    cov = c1 if bound == "J1" else cf
    status, detail = sol.status, sol.detail
    cost = res if bound == "J1" and math.isfinite(px) else sol.cost
    finite = math.isfinite(px) and math.isfinite(py)
    why, candidates = None, sol.candidates
    if status is Status.OK:
        if not finite:
            status, why = Status.SOLVER_FAILED, "no finite position"
        elif cov[0, 0] == math.inf:
            status, why = Status.ILL_CONDITIONED, ("J1" if bound == "J1" else "J") + " singular at the estimate"
        elif not checks:
            pass
        elif p.M >= 4 and not res <= chi2_999(p.M - 3):
            status, why = Status.POOR_FIT, f"residual {res:.4g} > chi2({p.M - 3}) 99.9% point {chi2_999(p.M - 3):.4g}"
        else:
            why = range_test(p.sensors, px, py, cov) or threshold_test(p, px, py, cov, sol.grid)
            if why is not None:
                status = Status.THRESHOLD
            elif bound == "J1+J2" and share < J1_SHARE:
                status = Status.THRESHOLD
                why = (f"the range is carried by the noise level: J1 holds {share:.3g} < {J1_SHARE:g} of the "
                       "information along J's weakest direction, where the error is skewed and exceeds the "
                       "Gaussian bound at the estimate")  # fmt: skip
    if why is not None:
        detail = f"{detail}; {why}" if detail else why
    if candidates is None:
        candidates = pos[None, :] if finite else np.empty((0, 2))
    else:
        candidates = np.array(candidates, dtype=np.float64).reshape(-1, 2)
    for a in (pos, cov, c1, cf, candidates):
        a.flags.writeable = False
    result = EstimateResult(pos, cov, status, time.perf_counter() - t0, estimator, int(sol.iterations), candidates,
                            float(cost), detail, bound, c1, cf, float(res))  # fmt: skip
    if throw and status is not Status.OK:
        raise EstimationError(result)
    return result
