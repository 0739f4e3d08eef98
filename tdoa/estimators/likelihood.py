r"""The full Gaussian negative log-likelihood of one TDOA snapshot, its score and its curvature (eq 3-6, 8).

For ``z ~ N(mu(x), Sigma(x))``, ``mu = T r(x)``, ``Sigma = T diag(sigma^2(r(x))) T^T``, up to the
constant ``(M-1)/2 log 2 pi``::

    l(x) = 1/2 e^T Sigma^-1 e + 1/2 log det Sigma,    e = z - mu(x).

Everything reduces to sums over sensors with ``w_i = 1 / sigma_i^2``, ``W = sum w_i``,
``p_i = w_i / W`` (``Sigma^-1 = diag(w') - w' w'^T / W`` and ``log det Sigma = sum log sigma_i^2
+ log W``, matrix determinant lemma). With ``lambda = T^T Sigma^-1 e`` (an M-vector) and
``c_i = d ln sigma^2 / dr`` at ``r_i`` the score is::

    dl/dx_k = -sum_i u_ik lambda_i - 1/2 sum_i sigma_i^2 c_i u_ik lambda_i^2 + 1/2 sum_i (1 - p_i) c_i u_ik,

the three terms being ``-dmu_k^T Sigma^-1 e``, ``-1/2 e^T Sigma^-1 dSigma_k Sigma^-1 e`` and
``1/2 tr(Sigma^-1 dSigma_k)``.

:func:`neg_log_likelihood` evaluates ``l`` and the score at one point in scalar arithmetic (the
local refinement's kernel: for a handful of sensors plain floats beat numpy calls);
:func:`neg_log_likelihood_grid` evaluates ``l`` alone at many points at once (the global
search's kernel), with the same sums in numpy.
"""

from __future__ import annotations

import math

import numpy as np

from ..noise import NoiseModel

__all__ = ["neg_log_likelihood", "neg_log_likelihood_grid", "observed_information"]


def neg_log_likelihood(
    zl: list[float], pts: list[list[float]], noise: NoiseModel, ref: int, x: float, y: float, *, grad: bool = True
) -> tuple[float, tuple[float, float] | None] | None:
    """``(l, (dl/dx, dl/dy))`` at the emitter position ``(x, y)`` [m] (module docstring); None if on a sensor.

    Parameters
    ----------
    zl : list of float, length M-1
        Range differences ``r_i - r_ref`` [m] (``z.tolist()``).
    pts : list of [x, y], length M
        Sensor positions [m] (``sensors.tolist()``).
    noise : NoiseModel
    ref : int
        Reference sensor of ``zl``.
    x, y : float
        Emitter position [m].
    grad : bool
        Also return the score [1/m]; else the second item is None.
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


def neg_log_likelihood_grid(
    z: np.ndarray, sensors: np.ndarray, noise: NoiseModel, ref: int, x: np.ndarray, y: np.ndarray
) -> np.ndarray:
    """``l`` at the points ``(x, y)`` [m] (arrays of one shape): that shape; ``+inf`` at a point on a sensor.

    ``z (M-1,)`` and ``sensors (M, 2)`` as for :func:`neg_log_likelihood`, as arrays. The same
    sums, with a leading sensor axis: ``e_i = z_i - (r_i - r_ref)`` with ``e_ref = 0``.
    """
    lead = (slice(None),) + (None,) * np.ndim(x)
    dx = x - sensors[:, 0][lead]  # (M, *shape)
    dy = y - sensors[:, 1][lead]
    r = np.sqrt(dx * dx + dy * dy)
    var = noise.variance(r)
    if var.shape != r.shape:
        var = np.broadcast_to(var, r.shape)
    w = 1.0 / var
    zf = np.concatenate((z[:ref], [0.0], z[ref:]))
    e = (zf[lead] + r[ref]) - r
    we = w * e
    wt = w.sum(axis=0)
    swe = we.sum(axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        nll = 0.5 * ((we * e).sum(axis=0) - swe * swe / wt) + 0.5 * (np.log(var).sum(axis=0) + np.log(wt))
    return np.where((r > 0.0).all(axis=0) & np.isfinite(nll), nll, math.inf)


def observed_information(zl, pts, noise, ref, x, y, step, score):
    """Hessian ``(h11, h12, h22)`` of ``l`` at ``(x, y)`` by forward differences (``step`` [m]) of the
    analytic score, given ``score`` there; None where it is not positive definite or a stencil point
    is on a sensor. (Forward, not central: it only steers Newton steps; convergence is judged on the
    step length.)"""
    cols = []
    gx, gy = score
    for hx, hy in ((step, 0.0), (0.0, step)):
        plus = neg_log_likelihood(zl, pts, noise, ref, x + hx, y + hy)
        if plus is None:
            return None
        cols.append(((plus[1][0] - gx) / step, (plus[1][1] - gy) / step))
    h11, h22, h12 = cols[0][0], cols[1][1], 0.5 * (cols[0][1] + cols[1][0])
    return (h11, h12, h22) if h11 > 0.0 and h11 * h22 - h12 * h12 > 0.0 else None
