r"""Closed-form TDOA fixes: Chan-Ho two-step WLS (M >= 4), the exact M = 3 solution, collinear sensors.

With ``s'_i = s_i - s_ref``, ``x' = x - s_ref`` and the reference range ``rho = r_ref``, squaring
``r_i = z_j + rho`` (eq 1) gives one equation per non-reference sensor that is *linear* in
``theta = (x', rho)``::

    s'_i^T x' + z_j rho = (|s'_i|^2 - z_j^2) / 2.                                   (CH1)

Its error is ``r_i n_j + n_j^2 / 2`` for TDOA noise ``n``, so to first order its covariance is
``B Sigma B`` with ``B = diag(r_i, i != ref)`` and ``Sigma`` the TDOA covariance of eq (3).

* **M >= 4** (Chan & Ho 1994): step 1 solves (CH1) by WLS, first with unit weights, then once
  more with ``W = (B Sigma B)^-1`` evaluated at that first estimate (``Sigma^-1 = diag(w) -
  w w^T / sum(w)``, ``w_i = 1 / sigma^2(r_i)``: no matrix inverse). Step 2 imposes
  ``rho = |x'|``, which step 1 ignores: it minimises the same weighted cost over ``x'`` with
  ``theta = (x', |x'|)``, i.e. ``(theta(x) - theta_1)^T N (theta(x) - theta_1)`` with ``N`` the
  step-1 normal matrix (the inverse covariance of ``theta_1``), by up to two Gauss-Newton steps
  from the step-1 estimate, the gradient formed from the residuals. This is Chan-Ho's step 2
  linearised in ``x'`` instead of in ``x'^2``: the same first-order solution, without the sign
  ambiguity of ``sqrt(x'^2)`` or the singular weight when the emitter is level with the
  reference. If step 2 is invalid (singular, or it increases the cost) the step-1 estimate is
  returned (``detail`` says so).
* **Rank-deficient step 1**: when (CH1) cannot see ``rho`` (all ``z_j = 0``: an emitter
  equidistant from the sensors, e.g. at the centre of a UAA, where textbook Chan-Ho breaks), or
  two non-reference sensors are collinear with the reference and the emitter, its solutions form a
  line ``x' = p - m rho`` and ``rho = |x'|`` picks the point(s) on it, as for M = 3 below.
* **M = 3**: (CH1) gives ``x' = p - q rho``; substituting into ``rho^2 = |x'|^2`` leaves a quadratic
  in ``rho``. Roots with ``rho < 0`` or some ``r_i = z_j + rho < 0`` are spurious. Two valid roots:
  AMBIGUOUS; no real root: INCONSISTENT (the vertex is returned).
* **Collinear sensors** (any M): the layout is symmetric about its line, so the emitter and its
  mirror image give identical TDOAs. Along-line coordinate and ``rho`` follow from (CH1) in line
  coordinates; the offset from the line is ``+-sqrt(rho^2 - a^2)``: AMBIGUOUS, or ILL_CONDITIONED
  when the emitter is on the line (J singular) or on a baseline extension (the system is singular);
  in :mod:`tdoa.estimators.collinear`.

All of this is exact on noiseless data. The M >= 4 and M = 3 paths are scalar Python: for a
handful of sensors that is faster than numpy's per-call overhead (docs/performance.md).
"""

from __future__ import annotations

import math
import time

import numpy as np

from .._validate import as_flag
from ..fim import fim_terms
from ..noise import NoiseModel
from .collinear import line_solution
from .problem import COINCIDENT, MAX_RANGE, SINGULAR_PIVOT, Problem, as_hint, make_problem, pick, trusted_problem
from .result import CHI2_2_999, EstimateResult, Solution, Status, build_result

__all__ = ["closed_form_fix", "closed_form_solution", "localize_closed_form", "solve_closed_form"]


def localize_closed_form(
    z: object,
    sensors: object,
    noise: NoiseModel,
    *,
    ref: int = 0,
    hint: object = None,
    min_aperture: float = 1.0,
    max_range: float = MAX_RANGE,
    throw: bool = False,
) -> EstimateResult:
    """Closed-form emitter fix from one TDOA snapshot (Chan-Ho WLS; exact M = 3 solution).

    Parameters
    ----------
    z : array (M-1,)
        Range differences ``r_i - r_ref`` [m] for the sensors ``i != ref`` in increasing order (eq 1).
    sensors : array (M, 2)
        Sensor positions [m], M >= 3.
    noise : NoiseModel
        Gives ``Sigma`` (eq 3, 6) for the weights and the CRLB.
    ref : int
        Reference sensor of ``z``.
    hint : array (2,), optional
        Picks among AMBIGUOUS candidates (the nearest one); without it the likelier one
        (smaller ``det Sigma``) for M = 3, the one left of the sensors' line when collinear.
    min_aperture : float
        Sensors all within this distance [m] of each other are ILL_CONDITIONED.
    max_range : float
        Largest emitter range [m] from the sensors' centroid the threshold test considers (default R_h =
        30 km): a known smaller range lets a fix that only a farther emitter could rival be OK.
    throw : bool
        Raise :class:`EstimationError` instead of returning a non-OK status.

    Returns
    -------
    EstimateResult
        ``estimator="closed_form"``, ``bound="J1"`` (``covariance`` is ``J1^-1`` at the fix: the estimator uses
        the TDOA mean alone), ``iterations`` = Gauss-Newton steps of step 2; REFERENCE_DEPENDENT when the fix
        moves with the reference sensor (:func:`solve_closed_form`).
    """
    t0 = time.perf_counter()
    p = make_problem(z, sensors, noise, ref, min_aperture, max_range)
    throw = as_flag(throw, "throw")
    return build_result("closed_form", p, solve_closed_form(p, as_hint(hint)), t0, throw=throw)


def closed_form_fix(
    z: np.ndarray, sensors: np.ndarray, noise: NoiseModel, ref: int, hint: np.ndarray | None = None, *,
    throw: bool = False, checks: bool = True,
) -> EstimateResult:  # fmt: skip
    """:func:`localize_closed_form` on inputs known to be valid (the closed loop's; ``min_aperture`` 1 m).

    ``checks=False`` skips the residual and threshold checks of :func:`~tdoa.estimators.result.build_result`.
    """
    t0 = time.perf_counter()
    p = trusted_problem(z, sensors, noise, ref)
    return build_result("closed_form", p, solve_closed_form(p, hint, checks), t0, throw=throw, checks=checks)


def solve_closed_form(p: Problem, hint: np.ndarray | None, check_reference: bool = True) -> Solution:
    """The closed-form fix of ``p`` (module docstring), before scoring; for M >= 4 with the reference check.

    Chan-Ho's first stage is exactly determined for M = 4 in 2-D, so its fix depends on the
    reference sensor. The fix is recomputed with every other sensor as reference (``z``
    re-referenced, no new data); if one of them lies outside the chi-square 2 dof 99.9% ellipse of
    the fix's own J1, the status is REFERENCE_DEPENDENT.
    """
    if p.kind == "coincident":
        return Solution(None, Status.ILL_CONDITIONED, detail=COINCIDENT)
    if p.kind == "collinear":
        pos, status, cands, detail = line_solution(p.z, p.sensors, p.noise, p.ref, hint)
        return Solution(pos, status, candidates=cands, detail=detail)
    pos, status, it, cands, detail, _ = closed_form_solution(p.zl, p.pts, p.noise, p.ref, hint)
    if check_reference and status is Status.OK and pos is not None and p.M >= 4:
        worst = reference_spread(p, pos, hint)
        if worst is not None and worst[1] > CHI2_2_999:
            status = Status.REFERENCE_DEPENDENT
            k, d2, dist = worst
            detail = (
                f"with reference {k} the fix moves {dist:.4g} m (Mahalanobis^2 {d2:.4g} under J1 > {CHI2_2_999:.4g})"
            )
    return Solution(pos, status, it, cands, detail=detail)


def reference_spread(p: Problem, pos: np.ndarray, hint: np.ndarray | None) -> tuple[int, float, float] | None:
    """``(reference, d^2, distance [m])`` of the other-reference fix farthest from ``pos`` in ``d^2 = D^T J1 D``.

    None when J1 at ``pos`` cannot be evaluated (``pos`` on a sensor).
    """
    x, y = pos.tolist()
    try:
        j11, j12, j22, _ = fim_terms(p.pts, x, y, p.noise, False)
    except ValueError:
        return None
    zf = p.zl[: p.ref] + [0.0] + p.zl[p.ref :]
    worst = None
    for k in range(p.M):
        if k == p.ref:
            continue
        zk = [zi - zf[k] for i, zi in enumerate(zf) if i != k]
        other = _chan_ho(zk, p.pts, p.noise, k, hint)[0]
        if other is None:
            continue
        dx, dy = float(other[0]) - x, float(other[1]) - y
        d2 = j11 * dx * dx + 2.0 * j12 * dx * dy + j22 * dy * dy
        if worst is None or d2 > worst[1]:
            worst = (k, d2, math.hypot(dx, dy))
    return worst


def closed_form_solution(zl, pts, noise, ref, h):
    """The fix alone (no scoring) for sensors neither coincident nor collinear: the SDP's starting guess.

    ``zl``, ``pts`` plain lists. Returns ``(position or None, status, steps, candidates, detail, w)``;
    ``candidates`` None means the position alone, ``w`` the weights Chan-Ho used (None for M = 3).
    """
    if len(pts) == 3:
        pos, status, cands, detail = _three_sensors(zl, pts, noise, ref, h)
        return pos, status, 0, cands, detail, None
    return _chan_ho(zl, pts, noise, ref, h)


def _solve3(n, b):
    """Solve the symmetric 3x3 system ``n theta = b`` (``n`` = upper triangle a, b, c, d, e, f).

    Block elimination, x-block first, each pivot tested against :data:`SINGULAR_PIVOT`. Returns
    ``(theta, None)``; or ``(None, (p, m))`` when only the ``rho`` pivot vanishes, so that the
    solutions form the line ``x' = p - m rho`` (all ``z_j`` ~ 0 at the centre of a UAA; or two
    sensors collinear with the reference and the emitter), for ``rho = |x'|`` to pin down;
    ``(None, None)`` when the x-block itself is singular.
    """
    a, nb, c, d, e, f = n
    b0, b1, b2 = b
    d2 = a * d - nb * nb
    if not d2 > SINGULAR_PIVOT * a * d:
        return None, None
    m0, m1 = (d * c - nb * e) / d2, (a * e - nb * c) / d2  # N_xx^-1 N_x,rho
    p0, p1 = (d * b0 - nb * b1) / d2, (a * b1 - nb * b0) / d2  # N_xx^-1 b_x
    schur = f - (c * m0 + e * m1)
    if not schur > SINGULAR_PIVOT * f:
        return None, (p0, p1, m0, m1)
    rho = (b2 - (c * p0 + e * p1)) / schur
    return (p0 - m0 * rho, p1 - m1 * rho, rho), None


def _step1(rows, w, wtot):
    """WLS of (CH1): rows ``(a0, a1, a2, h)`` already divided by ``r_j``, weights ``w`` (None: all 1).

    Returns ``(theta, family, N, g)`` (see :func:`_solve3`; ``N`` the normal matrix's upper
    triangle, ``g = sum_j w_j a_j``, which step 2 reuses).
    """
    n00 = n01 = n02 = n11 = n12 = n22 = b0 = b1 = b2 = g0 = g1 = g2 = gh = 0.0
    for (a0, a1, a2, hj), wj in zip(rows, [1.0] * len(rows) if w is None else w, strict=True):
        wa0, wa1, wa2 = wj * a0, wj * a1, wj * a2
        n00 += wa0 * a0
        n01 += wa0 * a1
        n02 += wa0 * a2
        n11 += wa1 * a1
        n12 += wa1 * a2
        n22 += wa2 * a2
        b0 += wa0 * hj
        b1 += wa1 * hj
        b2 += wa2 * hj
        g0 += wa0
        g1 += wa1
        g2 += wa2
        gh += wj * hj
    k = 1.0 / wtot
    N = (n00 - g0 * g0 * k, n01 - g0 * g1 * k, n02 - g0 * g2 * k)
    N += (n11 - g1 * g1 * k, n12 - g1 * g2 * k, n22 - g2 * g2 * k)
    rhs = (b0 - g0 * gh * k, b1 - g1 * gh * k, b2 - g2 * gh * k)
    theta, family = _solve3(N, rhs)
    return theta, family, N, (g0, g1, g2)


def _chan_ho(zl, pts, noise, ref, hint):
    """Chan-Ho two-step WLS for M >= 4: (position, status, GN steps, candidates, detail, weights used)."""
    xr, yr = pts[ref]
    raw = []
    scale = 0.0
    j = 0
    for i, (px, py) in enumerate(pts):
        if i != ref:
            zj = zl[j]
            j += 1
            ax, ay = px - xr, py - yr
            raw.append((ax, ay, zj, 0.5 * (ax * ax + ay * ay - zj * zj)))
            d = math.hypot(ax, ay)
            if d > scale:
                scale = d
    M = len(pts)
    theta, family, _, _ = _step1(raw, None, float(M))
    if theta is None and family is not None:
        roots, _ = _on_line(*family, zl, scale)
        theta = roots[0] if roots else None
    if theta is None:
        return None, Status.ILL_CONDITIONED, 0, None, "step-1 normal equations singular", None
    x1, y1, _ = theta
    # Weights at the first estimate: rows / r_j (the B of B Sigma B), w = 1 / sigma^2(r).
    ex, ey, floor = x1 + xr, y1 + yr, 1e-9 * scale
    variance = noise.variance
    w, rows, wj = [], [], []
    j = 0
    for i, (px, py) in enumerate(pts):
        ri = max(math.hypot(ex - px, ey - py), floor)
        wi = 1.0 / variance(ri)
        w.append(wi)
        if i != ref:
            a0, a1, a2, hj = raw[j]
            j += 1
            rows.append((a0 / ri, a1 / ri, a2 / ri, hj / ri))
            wj.append(wi)
    wtot = math.fsum(w)
    theta, family, N, g = _step1(rows, wj, wtot)
    if theta is None and family is None:
        return None, Status.ILL_CONDITIONED, 0, None, "weighted step-1 normal equations singular", w
    if theta is None:  # rho unidentified by (CH1): rho = |x'| on the line of solutions decides
        roots, status = _on_line(*family, zl, scale)
        cands = np.array([[x + xr, y + yr] for x, y, _ in roots])
        if status is not Status.OK or len(cands) == 1:
            return cands[0], status, 0, cands[:1], "rank-deficient step 1 solved on its line of solutions", w
        k = pick(cands, hint, default=_likelier(pts, noise, cands))
        return cands[k], Status.AMBIGUOUS, 0, cands, "rank-deficient step 1: two valid roots", w
    x, y, steps, detail = _step2(theta[0], theta[1], N, g, rows, wj, wtot, scale)
    return np.array([x + xr, y + yr]), Status.OK, steps, None, detail, w


def _step2_residual(x, y, t2, rows, w, g, wtot):
    """Step-1 cost ``psi^T W psi`` and ``A^T W psi`` at ``theta = (x, y, t2 = |x|)``, from the residuals ``psi``.

    ``g = sum_j w_j a_j`` (from :func:`_step1`).
    """
    s = s2 = sa0 = sa1 = sa2 = 0.0
    for (a0, a1, a2, hj), wj in zip(rows, w, strict=True):
        psi = a0 * x + a1 * y + a2 * t2 - hj
        wp = wj * psi
        s += wp
        s2 += wp * psi
        sa0 += wp * a0
        sa1 += wp * a1
        sa2 += wp * a2
    k = s / wtot
    return s2 - s * k, (sa0 - g[0] * k, sa1 - g[1] * k, sa2 - g[2] * k)


def _step2(x1, y1, N, g, rows, w, wtot, scale, max_steps=2):
    """Gauss-Newton on the step-1 cost with ``rho = |x'|`` imposed, from the step-1 estimate.

    The gradient ``H^T A^T W psi`` is formed from the residuals ``psi`` (no cancellation at the
    solution, no inverse of ``N``), so this also works when step 1 could not determine ``rho``.
    """
    a, b, c, d, e, f = N
    x, y = x1, y1
    f0 = None
    for k in range(max_steps):
        rn = math.hypot(x, y)
        if not rn > 0.0:
            return x1, y1, k, "step 2 invalid (estimate at the reference sensor): step-1 estimate returned"
        ux, uy = x / rn, y / rn
        fx, (q0, q1, q2) = _step2_residual(x, y, rn, rows, w, g, wtot)
        f0 = fx if f0 is None else f0
        # H = [[1, 0], [0, 1], [ux, uy]]: normal matrix H^T N H, gradient H^T A^T W psi
        h00 = a + 2.0 * c * ux + f * ux * ux
        h01 = b + c * uy + e * ux + f * ux * uy
        h11 = d + 2.0 * e * uy + f * uy * uy
        g0, g1 = q0 + ux * q2, q1 + uy * q2
        det = h00 * h11 - h01 * h01
        if not det > SINGULAR_PIVOT * h00 * h11:
            return x1, y1, k, "step 2 invalid (singular): step-1 estimate returned"
        dx, dy = -(h11 * g0 - h01 * g1) / det, -(h00 * g1 - h01 * g0) / det
        x, y = x + dx, y + dy
        if math.hypot(dx, dy) <= 1e-9 * (rn + scale):  # um at km scales; quadratic when noiseless
            break
    fx = _step2_residual(x, y, math.hypot(x, y), rows, w, g, wtot)[0]
    if not (math.isfinite(fx) and fx <= f0 * (1.0 + 1e-9) + 1e-300):
        return x1, y1, k + 1, "step 2 invalid (cost increased): step-1 estimate returned"
    return x, y, k + 1, ""


def _on_line(p0, p1, m0, m1, zl, scale):
    """Points ``x' = p - m rho`` with ``rho = |x'|``: roots of ``(|m|^2 - 1) rho^2 - 2 p.m rho + |p|^2``.

    Roots with ``rho < 0`` or some ``r_j = z_j + rho < 0`` are spurious (squaring). Returns
    (list of ``(x', y', rho)``, status): OK with the valid roots in increasing ``rho``, or
    INCONSISTENT with the vertex (no real root) or the larger (invalid) root.
    """
    qa = m0 * m0 + m1 * m1 - 1.0
    qb = p0 * m0 + p1 * m1
    qc = p0 * p0 + p1 * p1
    disc = qb * qb - qa * qc
    if disc < -1e-12 * (qb * qb + abs(qa * qc)):
        rho = qb / qa
        return [(p0 - m0 * rho, p1 - m1 * rho, rho)], Status.INCONSISTENT
    t = qb + math.copysign(math.sqrt(max(disc, 0.0)), qb)
    pair = (t / qa if qa != 0.0 else math.inf, qc / t if t != 0.0 else math.inf)  # Vieta: stable roots
    roots = sorted(rt for rt in pair if math.isfinite(rt))
    tol = 1e-9 * scale
    valid = [rt for rt in roots if rt >= -tol and all(rt + zj >= -tol for zj in zl)]
    if len(valid) == 2 and valid[1] - valid[0] <= tol:
        valid = valid[:1]
    status = Status.OK if valid else Status.INCONSISTENT
    return [(p0 - m0 * rt, p1 - m1 * rt, rt) for rt in (valid or roots[-1:])], status


def _likelier(pts, noise, cands):
    """Index of the candidate with the smaller ``log det Sigma`` (the larger likelihood at zero residual)."""
    logdet = [_logdet_sigma(pts, noise, cx, cy) for cx, cy in cands.tolist()]
    return int(logdet[1] < logdet[0])


def _three_sensors(zl, pts, noise, ref, hint):
    """Exact M = 3 solution of (CH1) + ``rho^2 = |x'|^2``; returns (position, status, candidates, detail)."""
    xr, yr = pts[ref]
    (ax, ay), (bx, by) = [(px - xr, py - yr) for i, (px, py) in enumerate(pts) if i != ref]
    z1, z2 = zl
    h1, h2 = 0.5 * (ax * ax + ay * ay - z1 * z1), 0.5 * (bx * bx + by * by - z2 * z2)
    det = ax * by - ay * bx  # non-zero: collinear layouts were screened out
    p = ((by * h1 - ay * h2) / det, (ax * h2 - bx * h1) / det)  # x' = P^-1 h - P^-1 z rho
    m = ((by * z1 - ay * z2) / det, (ax * z2 - bx * z1) / det)
    roots, status = _on_line(*p, *m, zl, max(math.hypot(ax, ay), math.hypot(bx, by)))
    cands = np.array([[x + xr, y + yr] for x, y, _ in roots])
    if status is Status.INCONSISTENT:
        return cands[0], status, None, "no exact solution: closest point of the quadratic returned"
    if len(cands) == 1:
        return cands[0], Status.OK, cands, ""
    k = pick(cands, hint, default=_likelier(pts, noise, cands))
    return cands[k], Status.AMBIGUOUS, cands, "two valid roots"


def _logdet_sigma(pts, noise, x, y):
    """``log det Sigma(x) = sum_i log sigma_i^2 + log sum_i 1 / sigma_i^2`` (matrix determinant lemma)."""
    var = [noise.variance(math.hypot(x - sx, y - sy)) for sx, sy in pts]
    return math.fsum(math.log(v) for v in var) + math.log(math.fsum(1.0 / v for v in var))
