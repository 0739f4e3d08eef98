r"""Maximum-likelihood emitter fix on the full Gaussian likelihood (eq 3-6, 8), found globally.

Minimises ``l(x) = 1/2 e^T Sigma^-1 e + 1/2 log det Sigma`` (:mod:`tdoa.estimators.likelihood`).
Unlike the closed form and the SDP, which use the mean ``T r(x)`` alone and so target the J1-only
bound, the ML also uses the range dependence of ``Sigma(x)`` and targets the full bound
``(J1 + J2)^-1``: in the far field, where the range is seen only through the noise level, that
is the difference between a fix and no fix.

Two ways to start (``start``):

* ``"global"`` (default): the search of :mod:`tdoa.estimators.search` (polar grid of ``l`` out to
  ``max_range``, its sharpened local minima) plus the closed-form fix and ``x0`` if given; each
  start is refined, lowest ``l`` first, and the lowest refined ``l`` wins. Robust to the
  collapsed closed-form/SDP fix of the far field; in the near field the closed-form start wins
  and the result is the local refinement of before.
* ``"local"``: refine from ``x0`` alone (default: the SDP fix, else the closed-form fix). At M = 3
  with two exact roots both are refined and the position is the one nearest ``x0`` (the other is in
  the candidates): a local refinement answers which solution lies near the start, as a tracker
  refining from its prediction needs; the roots' likelihoods differ only through ``1/2 log det
  Sigma``, which favours the root nearer the sensors whether or not the emitter is there.

Refinement (``method="scoring"``, the default): Newton steps on the observed information
(:func:`~tdoa.estimators.likelihood.observed_information`, forward differences of the analytic
score) where it is positive definite, else Fisher scoring with the exact ``J = J1 + J2`` of
:mod:`tdoa.fim`; Levenberg-Marquardt damped when a step does not lower ``l``. Every start (the
global search's sharpened grid minima, the filter's prediction, an SDP fix) sits next to a
minimum, where Newton converges quadratically. In the far field and at optima close to the
sensors ``J`` misses the Hessian by up to 2x in one direction and pure scoring
(``method="fisher"``) crawls. ``method="trust-exact"`` runs ``scipy.optimize.minimize`` with
``jac=score, hess=J`` instead, as a cross-check.

Note: with distance-dependent noise beyond ``r0`` the ``log det`` term has a non-zero
gradient at the true position, so on *noiseless* data the ML estimate is a different
stationary point, about ``-J^-1 grad(1/2 log det Sigma)`` away. It is exact on noiseless data
only for constant noise or ranges within r0.
"""

from __future__ import annotations

import math
import time
import warnings

import numpy as np
import scipy.optimize

from .._validate import as_flag, as_integer, as_real
from ..fim import fim_one, fim_points
from ..geometry import centroid_aperture
from ..noise import NoiseModel
from .closed_form import closed_form_solution
from .collinear import line_solution
from .likelihood import neg_log_likelihood, observed_information
from .problem import COINCIDENT, MAX_RANGE, Problem, as_hint, make_problem, mirror, trusted_problem
from .result import EstimateResult, Solution, Status, build_result
from .sdp import solve_sdp
from .search import SKIP_MARGIN, likelihood_grid

__all__ = ["MAX_RANGE", "localize_ml", "ml_fix", "solve_ml"]


def _scoring(z, s, noise, ref, x, y, max_iter, xtol, *, newton=True):
    """Damped Newton / Fisher scoring from ``(x, y)``: (x, y, l, iterations, converged, score at (x, y)).

    Curvature: with ``newton`` the observed information where it is positive definite, else (and
    always without ``newton``) the Fisher information ``J = J1 + J2``. Levenberg-Marquardt damping
    ``(1 + mu) diag`` when a step does not lower ``l``. Converged when a step is shorter than
    ``xtol`` [m].
    """
    out = neg_log_likelihood(z, s, noise, ref, x, y)
    if out is None:
        return x, y, math.nan, 0, False, None
    f, (gx, gy) = out
    mu, last = 0.0, math.inf
    for k in range(max_iter):
        curv = None
        if newton:  # step of the difference stencil: a ten-thousandth of the last step (<= 0.1 m)
            curv = observed_information(z, s, noise, ref, x, y, 1e-4 * min(last, 1e3) + 1e-6, (gx, gy))
        j11, j12, j22 = curv if curv is not None else fim_one(s, np.array([x, y]), noise, True)
        while True:
            a11, a22 = j11 * (1.0 + mu), j22 * (1.0 + mu)
            det = a11 * a22 - j12 * j12
            if not det > 0.0:
                return x, y, f, k, False, (gx, gy)
            dx, dy = -(a22 * gx - j12 * gy) / det, -(a11 * gy - j12 * gx) / det
            new = neg_log_likelihood(z, s, noise, ref, x + dx, y + dy)
            if new is not None and new[0] <= f + 1e-12 * abs(f):
                break
            mu = max(10.0 * mu, 1e-3)
            if mu > 1e12:
                return x, y, f, k, math.hypot(dx, dy) <= xtol, (gx, gy)
        x, y, mu = x + dx, y + dy, 0.1 * mu if mu > 1e-6 else 0.0
        f, (gx, gy) = new
        last = math.hypot(dx, dy)
        if last <= xtol:
            return x, y, f, k + 1, True, (gx, gy)
    return x, y, f, max_iter, False, (gx, gy)


def _trust_exact(z, s, noise, ref, x, y, max_iter, xtol):
    """The same problem through ``scipy.optimize.minimize(method="trust-exact")``; the score is left to the caller."""
    c = s.mean(axis=0)
    j11, j12, j22 = fim_one(s, np.array([x, y]), noise, True)
    lmin = 0.5 * (j11 + j22 - math.hypot(j11 - j22, 2.0 * j12))
    gtol = xtol * lmin  # a Newton step J^-1 g is then shorter than xtol

    def fun(v):
        out = neg_log_likelihood(z, s, noise, ref, v[0] + c[0], v[1] + c[1])
        return (math.inf, np.zeros(2)) if out is None else (out[0], np.array(out[1]))

    def hess(v):
        j11, j12, j22 = fim_one(s, v + c, noise, True)
        return np.array([[j11, j12], [j12, j22]])

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # failures are reported through the status
        opts = {"maxiter": max_iter, "gtol": gtol}
        v0 = np.array([x, y]) - c
        res = scipy.optimize.minimize(fun, v0, jac=True, hess=hess, method="trust-exact", options=opts)
    # scipy's trust region stops where decreases of l fall below its rounding (a Newton step of
    # ~sqrt(eps) of the scale): accept that floor, i.e. a remaining Newton step below 1e4 xtol.
    j11, j12, j22 = hess(res.x)[[0, 0, 1], [0, 1, 1]]
    g = res.jac
    det = j11 * j22 - j12 * j12
    newton = math.hypot(j22 * g[0] - j12 * g[1], j11 * g[1] - j12 * g[0]) / det if det > 0.0 else math.inf
    x, y = (res.x + c).tolist()
    return x, y, float(res.fun), int(res.nit), bool(res.success) or newton <= 1e4 * xtol, None


#: Newton decrement ``g^T J^-1 g`` [nats] above which a converged refinement sits on a kink of
#: ``sigma(r)`` (a sensor at exactly r0, where the score jumps), not at a stationary point.
KINK_DECREMENT = 1e-8


def _kink_polish(z, s, noise, ref, x, y, f, xtol, score=None):
    """Nelder-Mead on ``l`` from ``(x, y)`` when the score there (``score``, or computed) is not ~0 (a minimum on a
    kink of sigma(r), where the Newton steps stall): ``(x, y, l, polished?)``; kept only if it lowers ``l``."""
    if score is None:
        out = neg_log_likelihood(z, s, noise, ref, x, y)
        if out is None:
            return x, y, f, False
        score = out[1]
    gx, gy = score
    j11, j12, j22 = fim_points(s.tolist(), x, y, noise, True)
    det = j11 * j22 - j12 * j12
    if not det > 0.0 or (j22 * gx * gx - 2.0 * j12 * gx * gy + j11 * gy * gy) / det <= KINK_DECREMENT:
        return x, y, f, False
    step = 1e-3 * math.sqrt((j11 + j22) / det)  # a thousandth of sqrt(tr J^-1)
    simplex = np.array([[x, y], [x + step, y], [x, y + step]])

    def fun(v):
        o = neg_log_likelihood(z, s, noise, ref, float(v[0]), float(v[1]), grad=False)
        return math.inf if o is None else o[0]

    opts = {"initial_simplex": simplex, "xatol": xtol, "fatol": 1e-13, "maxfev": 400}
    res = scipy.optimize.minimize(fun, np.array([x, y]), method="Nelder-Mead", options=opts)
    if res.fun < f:
        return float(res.x[0]), float(res.x[1]), float(res.fun), True
    return x, y, f, False


def localize_ml(
    z: object,
    sensors: object,
    noise: NoiseModel,
    *,
    ref: int = 0,
    x0: object = None,
    start: str = "global",
    max_range: float = MAX_RANGE,
    max_iter: int = 50,
    xtol: float = 1e-10,
    method: str = "scoring",
    min_aperture: float = 1.0,
    throw: bool = False,
) -> EstimateResult:
    """Maximum-likelihood emitter fix from one TDOA snapshot (full Gaussian likelihood, eq 3-6, 8).

    Parameters
    ----------
    z : array (M-1,)
        Range differences ``r_i - r_ref`` [m], sensors ``i != ref`` in increasing order (eq 1).
    sensors : array (M, 2)
        Sensor positions [m], M >= 3.
    noise : NoiseModel
        Gives ``Sigma(x)`` and its range dependence (eq 3, 6).
    ref : int
        Reference sensor of ``z``.
    x0 : array (2,), optional
        With ``start="global"`` one more start; with ``"local"`` the start (default: the SDP fix,
        else the closed-form fix).
    start : {"global", "local"}
        Global search of the likelihood (default) or local refinement from ``x0`` (module docstring).
    max_range : float
        Largest emitter range [m] from the sensors' centroid: the outer range of the global search's grid
        and of the threshold test (default R_h = 30 km).
    max_iter : int
        Refinement steps per start before NOT_CONVERGED.
    xtol : float
        Stop when a step is shorter than ``xtol`` times (range of the start + sensor aperture).
    method : {"scoring", "fisher", "trust-exact"}
        Damped Newton steps on the observed information, Fisher scoring where it is not positive
        definite (default, module docstring);
        pure Fisher scoring; or ``scipy.optimize.minimize(method="trust-exact")`` with ``hess=J``.
    min_aperture : float
        Sensors all within this distance [m] of each other are ILL_CONDITIONED.
    throw : bool
        Raise :class:`EstimationError` instead of returning a non-OK status.

    Returns
    -------
    EstimateResult
        ``estimator="ml"``, ``bound="J1+J2"`` (``covariance`` is ``(J1 + J2)^-1`` at the fix), ``cost``
        the negative log-likelihood (without ``(M-1)/2 log 2 pi``). AMBIGUOUS (with both refined
        candidates) for M = 3 with two exact roots, or collinear sensors; THRESHOLD where the fix is
        the global ML but its Gaussian bound understates the error (the far field, see
        :func:`~tdoa.estimators.result.build_result`).
    """
    t0 = time.perf_counter()
    p = make_problem(z, sensors, noise, ref, min_aperture, max_range)
    x0 = as_hint(x0, "x0")
    if start not in ("global", "local"):
        raise ValueError(f"start must be 'global' or 'local'; got {start!r}")
    max_iter = as_integer(max_iter, "max_iter", 1)
    xtol = as_real(xtol, "xtol", low=0.0, strict=True, what="a finite number > 0 (relative step size)")
    if method not in ("scoring", "fisher", "trust-exact"):
        raise ValueError(f"method must be 'scoring', 'fisher' or 'trust-exact'; got {method!r}")
    throw = as_flag(throw, "throw")
    sol = solve_ml(p, x0, start=start, max_iter=max_iter, xtol=xtol, method=method)
    return build_result("ml", p, sol, t0, throw=throw)


def ml_fix(
    z: np.ndarray,
    sensors: np.ndarray,
    noise: NoiseModel,
    ref: int,
    x0: np.ndarray | None = None,
    *,
    start: str = "global",
    throw: bool = False,
    checks: bool = True,
) -> EstimateResult:
    """:func:`localize_ml` on inputs known to be valid (the closed loop's), other knobs at their defaults.

    ``z (M-1,)``, ``sensors (M, 2)`` finite float64 arrays, ``ref`` a valid index, ``x0`` None or a
    finite ``(2,)`` array. ``checks=False`` skips the residual and threshold checks of
    :func:`~tdoa.estimators.result.build_result`.
    """
    t0 = time.perf_counter()
    p = trusted_problem(z, sensors, noise, ref)
    return build_result("ml", p, solve_ml(p, x0, start=start), t0, throw=throw, checks=checks)


def solve_ml(
    p: Problem,
    x0: np.ndarray | None,
    *,
    start: str = "global",
    max_iter: int = 50,
    xtol: float = 1e-10,
    method: str = "scoring",
) -> Solution:
    """The ML fix of ``p`` (module docstring), before scoring; the knobs as in :func:`localize_ml`."""
    if p.kind == "coincident":
        return Solution(None, Status.ILL_CONDITIONED, detail=COINCIDENT)
    s, noise, ref, z, zl, pts = p.sensors, p.noise, p.ref, p.z, p.zl, p.pts
    (cx, cy), aperture = centroid_aperture(s)

    def refine(x, y):
        tol = xtol * (aperture + math.hypot(x - cx, y - cy))
        if method == "trust-exact":
            return _trust_exact(z, s, noise, ref, x, y, max_iter, tol)
        return _scoring(z, s, noise, ref, x, y, max_iter, tol, newton=method == "scoring")

    if p.kind == "collinear":  # the mirror image fits equally: refine one side, report both
        pos, status, cands, detail = line_solution(z, s, noise, ref, x0)
        if status is not Status.AMBIGUOUS:  # on the line: J is singular there, nothing to refine
            return Solution(pos, status, candidates=cands, detail=detail)
        x, y, f, iters, converged, _ = refine(*(pos if x0 is None else x0).tolist())
        pos = np.array([x, y])
        status = Status.AMBIGUOUS if converged else Status.NOT_CONVERGED
        cands = np.stack([pos, mirror(pos, s)]) if converged else None
        return Solution(pos, status, iters, cands, cost=f)
    roots = []
    if start == "global" or x0 is None or p.M == 3:  # a local start from x0 uses the closed form only at M = 3
        cf, cf_status, _, cf_cands, _, _ = closed_form_solution(zl, pts, noise, ref, x0)
        roots = [] if cf is None or not np.isfinite(cf).all() else [cf]
        if cf_status is Status.AMBIGUOUS and cf_cands is not None and len(cf_cands) == 2:
            roots = [np.array(c) for c in cf_cands]  # M = 3, two exact roots: refine both
    if start == "local":
        if x0 is None:
            guess = solve_sdp(p, None).position
            x0 = guess if guess is not None and np.isfinite(guess).all() else (roots[0] if roots else None)
        if x0 is None:
            return Solution(None, Status.SOLVER_FAILED, detail="no start: sdp and closed form failed")
        starts = [(0.0, *x0.tolist())]
        if len(roots) == 2:
            far = max(roots, key=lambda c: float(np.hypot(*(c - x0))))
            starts.append((1.0, *far.tolist()))
        margin, modes = math.inf, None
    else:
        modes = likelihood_grid(z, s, noise, ref, p.max_range)
        starts = list(modes.minima)
        for q in roots + ([] if x0 is None else [x0]):
            out = neg_log_likelihood(z, s, noise, ref, *q.tolist(), grad=False)
            if out is not None:
                starts.append((out[0], *q.tolist()))
        starts.sort()
        margin = SKIP_MARGIN
    found, iters = [], 0
    for f0, x, y in starts:
        if found and f0 > min(r[2] for r in found) + margin:
            continue
        res = refine(x, y)
        iters += res[3]
        found.append(res)
    if not found:
        return Solution(None, Status.SOLVER_FAILED, detail="likelihood not finite at any start")
    x, y, f, _, converged, score = min(found, key=lambda r: r[2] if math.isfinite(r[2]) else math.inf)
    if start == "local" and len(roots) == 2:  # M = 3: the refined root nearest the start (module docstring)
        near = [r for r in found if r[4] and math.isfinite(r[2])]
        if near:
            x, y, f, _, converged, score = min(near, key=lambda r: math.hypot(r[0] - x0[0], r[1] - x0[1]))
    cands, detail = None, ""
    if converged and math.isfinite(f):
        tol = xtol * (aperture + math.hypot(x - cx, y - cy))
        x, y, f, kinked = _kink_polish(z, s, noise, ref, x, y, f, tol, score)
        detail = "minimum on a kink of sigma(r): polished by Nelder-Mead" if kinked else ""
    status = Status.OK if converged else Status.NOT_CONVERGED
    if len(roots) == 2 and converged:  # M = 3: the chosen root and the best other minimum
        scale = aperture + math.hypot(x - cx, y - cy)
        other = [r for r in found if r[4] and math.hypot(r[0] - x, r[1] - y) > 1e-6 * scale]
        if other:
            o = min(other, key=lambda r: r[2])
            cands, status = np.array([[x, y], [o[0], o[1]]]), Status.AMBIGUOUS
    if not math.isfinite(f):
        status, detail = Status.SOLVER_FAILED, "likelihood not finite at the start (start on a sensor?)"
    return Solution(np.array([x, y]), status, iters, cands, cost=f, detail=detail, grid=modes)
