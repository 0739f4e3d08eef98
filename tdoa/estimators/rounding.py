"""The SDP's rank-one rounding: Gauss-Newton on the fixed-weight TDOA least-squares cost.

The weighted least-squares cost ``e^T Sigma^-1 e`` with ``Sigma`` frozen (no ``log det`` term),
``e = z - T r(x)``, and Gauss-Newton curvature ``J1 = U^T Pi U`` (eq 3, 9-12): the mean-only
sibling of the full likelihood of :mod:`tdoa.estimators.likelihood`.
"""

from __future__ import annotations

import math

from ..fim import weighted_mean

__all__ = ["polish"]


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
