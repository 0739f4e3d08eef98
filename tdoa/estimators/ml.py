r"""Maximum-likelihood refinement on the full Gaussian likelihood (eq 3-6, 8).

Minimises the negative log-likelihood of ``z ~ N(mu(x), Sigma(x))``, ``mu = T r(x)``,
``Sigma = T diag(sigma^2(r(x))) T^T``, up to the constant ``(M-1)/2 log 2 pi``::

    l(x) = 1/2 e^T Sigma^-1 e + 1/2 log det Sigma,    e = z - mu(x).

Everything reduces to sums over sensors with ``w_i = 1 / sigma_i^2``, ``W = sum w_i``,
``p_i = w_i / W`` (``Sigma^-1 = diag(w') - w' w'^T / W`` and ``log det Sigma = sum log sigma_i^2
+ log W``, matrix determinant lemma). With ``lambda = T^T Sigma^-1 e`` (an M-vector) and
``c_i = d ln sigma^2 / dr`` at ``r_i`` the score is::

    dl/dx_k = -sum_i u_ik lambda_i - 1/2 sum_i sigma_i^2 c_i u_ik lambda_i^2 + 1/2 sum_i (1 - p_i) c_i u_ik,

the three terms being ``-dmu_k^T Sigma^-1 e``, ``-1/2 e^T Sigma^-1 dSigma_k Sigma^-1 e`` and
``1/2 tr(Sigma^-1 dSigma_k)``.

Curvature (``method="scoring"``, the default): Fisher scoring with the exact ``J = J1 + J2`` of
:mod:`tdoa.fim`, Levenberg-Marquardt damped when a step does not lower ``l``; once scoring
converges slowly (a step longer than 0.3 times the previous one) or a step is rejected, the
observed information, the Hessian of ``l`` by central differences of the analytic score,
replaces ``J`` where it is positive definite. Near the CRLB
regime scoring converges in 2-3 steps; in the far field and at optima close to the sensors
``J`` misses the Hessian by up to 2x in one direction and pure scoring (``method="fisher"``)
crawls: 13% (sigma0 = 10 m) to 86% (100 m) of the paper-cluster fixes were unconverged after
50 steps, against 0-2% with the switch (~10 steps).

Speed, M = 4 UAA at 3 km, from the SDP fix (pytest-benchmark medians on the shared 2-core
machine): ``scoring`` ~0.2-0.35 ms; ``trust-exact`` (``scipy.optimize.minimize`` with
``jac=score, hess=J``) ~1-1.7 ms, scipy's per-call and per-iteration overhead, so it misses the
0.5 ms target and is kept as a cross-check.

:func:`polish` is the fixed-weight sibling (the weighted least-squares cost ``e^T Sigma^-1 e``
with ``Sigma`` frozen, no ``log det``, Gauss-Newton curvature ``J1``): the SDP's rank-one rounding.

Note: with distance-dependent noise beyond ``r0`` the ``log det`` term has a non-zero
gradient at the true position, so on *noiseless* data the ML estimate is a different
stationary point, about ``-J^-1 grad(1/2 log det Sigma)`` away: a fraction of a metre to a few
metres in the UAA studies, up to a kilometre along a weakly determined direction. It is
exact on noiseless data only for constant noise or ranges within r0.
"""

from __future__ import annotations

import math
import time
import warnings

import numpy as np
import scipy.optimize

from ..fim import fim_one, weighted_mean
from ..noise import NoiseModel
from .closed_form import line_solution, localize_closed_form
from .result import COINCIDENT, EstimateResult, Status, as_hint, finish, mirror, screen_geometry, validate_inputs

__all__ = ["localize_ml", "neg_log_likelihood", "polish"]


def neg_log_likelihood(zl, pts, noise, ref, x, y, *, grad=True):
    """``(l, (dl/dx, dl/dy))`` at ``(x, y)`` in scalar arithmetic (module docstring); None if on a sensor.

    ``zl`` and ``pts`` are plain lists (``z.tolist()``, ``sensors.tolist()``).
    """
    r, ux, uy, var, w, c = [], [], [], [], [], []
    slope = noise.dlog_variance if grad else None
    for sx, sy in pts:
        dx, dy = x - sx, y - sy
        ri = math.sqrt(dx * dx + dy * dy)
        if not ri > 0.0:
            return None
        vi = noise.variance(ri)
        r.append(ri)
        ux.append(dx / ri)
        uy.append(dy / ri)
        var.append(vi)
        w.append(1.0 / vi)
        if slope is not None:
            ci = slope(ri)
            if ci is None:  # constant noise: no variance terms
                slope = None
            else:
                c.append(ci)
    wt = math.fsum(w)
    e = [zj - (ri - r[ref]) for zj, ri in zip(zl, r[:ref] + r[ref + 1 :], strict=True)]
    wo = w[:ref] + w[ref + 1 :]
    swe = math.fsum(wi * ei for wi, ei in zip(wo, e, strict=True))
    quad = math.fsum(wi * ei * ei for wi, ei in zip(wo, e, strict=True)) - swe * swe / wt
    nll = 0.5 * quad + 0.5 * (math.fsum(math.log(v) for v in var) + math.log(wt))
    if not grad:
        return nll, None
    lam = [wi * ei - wi * swe / wt for wi, ei in zip(wo, e, strict=True)]
    lam.insert(ref, -swe * w[ref] / wt)
    gx = -sum(li * a for li, a in zip(lam, ux, strict=True))
    gy = -sum(li * a for li, a in zip(lam, uy, strict=True))
    if slope is not None:
        for li, vi, wi, ci, ax, ay in zip(lam, var, w, c, ux, uy, strict=True):
            k = 0.5 * ci * ((1.0 - wi / wt) - vi * li * li)
            gx += k * ax
            gy += k * ay
    return nll, (gx, gy)


def polish(zl, pts, ref, w, x, y, *, max_iter=30, tol=1e-12, reach=0.5):
    """Gauss-Newton on ``e^T Sigma^-1 e`` (weights ``w`` fixed) from ``(x, y)``: the rank-one rounding.

    Normal matrix ``U^T Pi U = sum w_i (u_i - ubar)(u_i - ubar)^T``, step ``(U^T Pi U)^-1 U^T
    lambda`` with ``lambda = T^T Sigma^-1 e``, halved until the cost does not increase. A rounding
    stays local: leaving the disc of radius ``reach * min_i r_i`` around the start (the far field,
    where the TDOA-only cost is flat in range) is a failure. Returns ``(x, y, steps, outcome)``:
    ``"converged"`` (the rounded point), ``"singular"`` (J1 singular: the last iterate, the best
    guess), or ``"left"`` / ``"stalled"`` / ``"max_iter"`` (the start).
    """
    wl = w.tolist()
    wt = math.fsum(wl)
    wo = wl[:ref] + wl[ref + 1 :]
    wref = wl[ref]
    others = [i for i in range(len(pts)) if i != ref]
    hypot = math.hypot

    def terms(x, y):
        r = [hypot(x - sx, y - sy) for sx, sy in pts]
        rref = r[ref]
        e = [zj - (r[i] - rref) for zj, i in zip(zl, others, strict=True)]
        swe = math.fsum([wi * ei for wi, ei in zip(wo, e, strict=True)])
        lam = [wi * ei - wi * swe / wt for wi, ei in zip(wo, e, strict=True)]
        lam.insert(ref, -swe * wref / wt)
        return math.fsum([wi * ei * ei for wi, ei in zip(wo, e, strict=True)]) - swe * swe / wt, r, lam

    x0, y0 = x, y
    f, r, lam = terms(x, y)
    radius = reach * min(r)
    for k in range(max_iter):
        ux = [(x - sx) / ri for (sx, _), ri in zip(pts, r, strict=True)]
        uy = [(y - sy) / ri for (_, sy), ri in zip(pts, r, strict=True)]
        mx, my = weighted_mean(wl, ux, uy, wt)
        a11 = a22 = a12 = g1 = g2 = 0.0
        for wi, a, b, li in zip(wl, ux, uy, lam, strict=True):
            a11 += wi * (a - mx) ** 2
            a22 += wi * (b - my) ** 2
            a12 += wi * (a - mx) * (b - my)
            g1 += li * a
            g2 += li * b
        det = a11 * a22 - a12 * a12
        if not det > 1e-13 * (a11 + a22) ** 2:
            return x, y, k, "singular"
        dx, dy = (a22 * g1 - a12 * g2) / det, (a11 * g2 - a12 * g1) / det
        for _ in range(30):
            fn, rn, ln = terms(x + dx, y + dy)
            if fn <= f * (1.0 + 1e-12) + 1e-300 and min(rn) > 0.0:
                break
            dx, dy = 0.5 * dx, 0.5 * dy
        else:
            return x0, y0, k, "stalled"
        x, y, f, r, lam = x + dx, y + dy, fn, rn, ln
        if hypot(x - x0, y - y0) > radius:
            return x0, y0, k + 1, "left"
        if hypot(dx, dy) <= tol * radius:
            return x, y, k + 1, "converged"
    return x0, y0, max_iter, "max_iter"


def _observed_information(zl, pts, noise, ref, x, y, step):
    """Hessian of ``l`` at ``(x, y)`` by central differences of the analytic score, or None."""
    cols = []
    for hx, hy in ((step, 0.0), (0.0, step)):
        plus = neg_log_likelihood(zl, pts, noise, ref, x + hx, y + hy)
        minus = neg_log_likelihood(zl, pts, noise, ref, x - hx, y - hy)
        if plus is None or minus is None:
            return None
        cols.append(((plus[1][0] - minus[1][0]) / (2 * step), (plus[1][1] - minus[1][1]) / (2 * step)))
    h11, h22, h12 = cols[0][0], cols[1][1], 0.5 * (cols[0][1] + cols[1][0])
    return (h11, h12, h22) if h11 > 0.0 and h11 * h22 - h12 * h12 > 0.0 else None


def _scoring(zl, s, pts, noise, ref, x, y, max_iter, xtol, *, newton=True):
    """Damped Fisher scoring from ``(x, y)``, turning to Newton: (x, y, l, iterations, converged).

    Curvature: the Fisher information ``J = J1 + J2``; with ``newton``, once a step is longer than
    0.3 times the one before (scoring converging slowly) or a step was rejected, the observed
    information where it is positive definite. Levenberg-Marquardt damping ``(1 + mu) diag`` when a
    step does not lower ``l``. Converged when a step is shorter than ``xtol`` [m].
    """
    out = neg_log_likelihood(zl, pts, noise, ref, x, y)
    if out is None:
        return x, y, math.nan, 0, False
    f, (gx, gy) = out
    mu, last, prev, rejected = 0.0, math.inf, math.inf, False
    for k in range(max_iter):
        curv = None
        if newton and (rejected or last > 0.3 * prev):  # scoring converging slowly (or overshooting)
            curv = _observed_information(zl, pts, noise, ref, x, y, 1e-4 * min(last, 1e3) + 1e-6)
        j11, j12, j22 = curv if curv is not None else fim_one(s, np.array([x, y]), noise, True)
        while True:
            a11, a22 = j11 * (1.0 + mu), j22 * (1.0 + mu)
            det = a11 * a22 - j12 * j12
            if not det > 0.0:
                return x, y, f, k, False
            dx, dy = -(a22 * gx - j12 * gy) / det, -(a11 * gy - j12 * gx) / det
            new = neg_log_likelihood(zl, pts, noise, ref, x + dx, y + dy)
            if new is not None and new[0] <= f + 1e-12 * abs(f):
                break
            mu, rejected = max(10.0 * mu, 1e-3), True
            if mu > 1e12:
                return x, y, f, k, math.hypot(dx, dy) <= xtol
        x, y, mu = x + dx, y + dy, 0.1 * mu if mu > 1e-6 else 0.0
        f, (gx, gy) = new
        prev, last = last, math.hypot(dx, dy)
        if last <= xtol:
            return x, y, f, k + 1, True
    return x, y, f, max_iter, False


def _trust_exact(zl, s, pts, noise, ref, x, y, max_iter, xtol):
    """The same problem through ``scipy.optimize.minimize(method="trust-exact")``."""
    c = s.mean(axis=0)
    j11, j12, j22 = fim_one(s, np.array([x, y]), noise, True)
    lmin = 0.5 * (j11 + j22 - math.hypot(j11 - j22, 2.0 * j12))
    gtol = xtol * lmin  # a Newton step J^-1 g is then shorter than xtol

    def fun(v):
        out = neg_log_likelihood(zl, pts, noise, ref, v[0] + c[0], v[1] + c[1])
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
    return x, y, float(res.fun), int(res.nit), bool(res.success) or newton <= 1e4 * xtol


def localize_ml(
    z: object,
    sensors: object,
    noise: NoiseModel,
    *,
    ref: int = 0,
    x0: object = None,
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
        Start [m]; default the SDP fix, else the closed-form fix.
    max_iter : int
        Scoring steps before NOT_CONVERGED.
    xtol : float
        Stop when a step is shorter than ``xtol`` times (range of the start + sensor aperture).
    method : {"scoring", "fisher", "trust-exact"}
        Damped Fisher scoring that turns to Newton steps when slow (default, module docstring);
        pure Fisher scoring; or ``scipy.optimize.minimize(method="trust-exact")`` with ``hess=J``.
    min_aperture : float
        Sensors all within this distance [m] of each other are ILL_CONDITIONED.
    throw : bool
        Raise :class:`EstimationError` instead of returning a non-OK status.

    Returns
    -------
    EstimateResult
        ``estimator="ml"``, ``cost`` the negative log-likelihood (without ``(M-1)/2 log 2 pi``).
        AMBIGUOUS (with both refined candidates) for M = 3 with two exact roots, or collinear sensors.
    """
    t0 = time.perf_counter()
    zz, s, ref = validate_inputs(z, sensors, noise, ref)
    start = as_hint(x0, "x0")
    if isinstance(max_iter, bool) or not isinstance(max_iter, (int, np.integer)) or max_iter < 1:
        raise ValueError(f"max_iter must be an integer >= 1; got {max_iter!r}")
    if not (isinstance(xtol, (int, float)) and xtol > 0.0 and math.isfinite(xtol)):
        raise ValueError(f"xtol must be a finite number > 0 (relative step size); got {xtol!r}")
    if method not in ("scoring", "fisher", "trust-exact"):
        raise ValueError(f"method must be 'scoring', 'fisher' or 'trust-exact'; got {method!r}")
    kind = screen_geometry(s, min_aperture)
    return ml_fix(zz, s, noise, ref, start, kind, t0, max_iter=max_iter, xtol=xtol, method=method,
                  min_aperture=min_aperture, throw=throw)  # fmt: skip


def ml_fix(
    zz: np.ndarray,
    s: np.ndarray,
    noise: NoiseModel,
    ref: int,
    start: np.ndarray | None,
    kind: str | None,
    t0: float,
    *,
    max_iter: int = 50,
    xtol: float = 1e-10,
    method: str = "scoring",
    min_aperture: float = 1.0,
    throw: bool = False,
) -> EstimateResult:
    """:func:`localize_ml` on validated inputs (``kind`` from :func:`screen_geometry`, ``t0`` the start time).

    For the closed loop, whose arrays are validated once per episode.
    """
    if kind == "coincident":
        return finish("ml", None, Status.ILL_CONDITIONED, t0, s, noise, throw=throw, detail=COINCIDENT)
    others, detail = [], ""
    if kind == "collinear":
        pos, status, cands, detail = line_solution(zz, s, noise, ref, start)
        if status is not Status.AMBIGUOUS:  # on the line: J is singular there, nothing to refine
            return finish("ml", pos, status, t0, s, noise, throw=throw, candidates=cands, detail=detail)
        start = pos if start is None else start
    elif s.shape[0] == 3:
        cf = localize_closed_form(zz, s, noise, ref=ref, min_aperture=min_aperture)
        if cf.status is Status.AMBIGUOUS:  # refine both exact roots: the one nearer the start first
            start = cf.position if start is None else start
            others = sorted(np.array(cf.candidates), key=lambda c: -float(np.hypot(*(c - start))))[:1]
    if start is None:
        from .sdp import localize_sdp  # lazy: sdp is the heavier module

        guess = localize_sdp(zz, s, noise, ref=ref, min_aperture=min_aperture)
        if not np.isfinite(guess.position).all():
            guess = localize_closed_form(zz, s, noise, ref=ref, min_aperture=min_aperture)
        if not np.isfinite(guess.position).all():
            detail = f"no start: sdp and closed form failed ({guess.status.code})"
            return finish("ml", None, Status.SOLVER_FAILED, t0, s, noise, throw=throw, detail=detail)
        start = np.array(guess.position)
    pts, zl = s.tolist(), zz.tolist()
    aperture = float(np.ptp(s, axis=0).max())

    def refine(p):
        tol = xtol * (aperture + float(np.hypot(*(p - s.mean(axis=0)))))
        args = (zl, s, pts, noise, ref, float(p[0]), float(p[1]), int(max_iter), tol)
        return _trust_exact(*args) if method == "trust-exact" else _scoring(*args, newton=method == "scoring")

    x, y, f, iters, converged = refine(start)
    pos = np.array([x, y])
    status = Status.OK if converged else Status.NOT_CONVERGED
    cands = None
    if kind == "collinear" and converged:
        cands, status = np.stack([pos, mirror(pos, s)]), Status.AMBIGUOUS
    elif others and converged:
        ox, oy, _, it2, ok2 = refine(others[0])
        iters += it2
        cands, status = np.array([[x, y], [ox, oy]]), Status.AMBIGUOUS if ok2 else Status.NOT_CONVERGED
    if not math.isfinite(f):
        status, detail = Status.SOLVER_FAILED, "likelihood not finite at the start (start on a sensor?)"
    return finish(
        "ml", pos, status, t0, s, noise, throw=throw, iterations=iters, candidates=cands, cost=f, detail=detail
    )
