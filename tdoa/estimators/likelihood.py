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

One compiled kernel (numba) evaluates these sums at a point: :func:`neg_log_likelihood` calls it
for ``l`` and the score at one point (the local refinement), :func:`neg_log_likelihood_grid` for
``l`` alone at many points (the global search and the threshold test), and :func:`polar_moments`
for the moments of the normalised likelihood on a polar grid (the tracker's likelihood spread), and
:func:`posterior_moments` (a polar grid, M >= 4) and :func:`posterior_moments_cartesian` (a grid along the
posterior's axes, M = 3) for the moments of a Gaussian prior times the likelihood (the tracker's update in
the threshold region), and :func:`accumulated_ml` for the maximum of the summed likelihood of many snapshots of
one static emitter (the tracker's accumulated refinement).
The noise law enters as the three numbers of :func:`~tdoa.noise.variance_law`.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from ..fim import inverse_2x2
from ..geometry import centroid_aperture
from ..noise import NoiseModel, variance_law

__all__ = [
    "accumulated_ml",
    "accumulated_nll",
    "likelihood_terms_grid",
    "neg_log_likelihood",
    "neg_log_likelihood_grid",
    "observed_information",
    "polar_moments",
    "posterior_moments",
    "posterior_moments_cartesian",
    "snapshot_expansion",
]

#: :func:`posterior_moments` and :func:`posterior_moments_cartesian`: nodes per grid axis, the grid's half-width in
#: standard deviations, the most grids it tries, and the margin (posterior standard deviations) the grid must keep.
POSTERIOR_NODES, POSTERIOR_SIGMAS, POSTERIOR_PASSES, POSTERIOR_MARGIN = 25, 6.0, 6, 5.0
#: The largest node spacing it accepts, in posterior standard deviations: a Gaussian sampled at spacing h, at the
#: worst offset of the nodes, gives its mean to 1.3e-3 sd and its variance to 5.4e-3 (relative) at h = 1.5 sd
#: (2e-7 at h = 1 sd); the error falls as ~(4 pi^2 sd^2 / h^2) exp(-2 pi^2 sd^2 / h^2) (Poisson summation).
POSTERIOR_SPACING = 1.5
#: :func:`posterior_moments_cartesian`: nodes per grid axis, the most grids it tries, and how closely two successive
#: grids' moments must agree (means in the posterior's smallest standard deviation, standard deviations relative).
CARTESIAN_NODES, CARTESIAN_PASSES, CARTESIAN_AGREE = 41, 8, 0.02
#: :func:`accumulated_ml`: the most Newton steps, the Newton decrement ``g^T H^-1 g`` (the squared step in standard
#: deviations) below which it takes the last step and stops (Newton's quadratic convergence leaves an error of the
#: order of the decrement itself, 1e-6 standard deviations), and the forward-difference step [m] of its observed
#: information (relative error ~ step / sigma, below 1e-3 for a standard deviation above 1 m).
ACCUMULATED_STEPS, ACCUMULATED_DECREMENT, ACCUMULATED_H = 30, 1e-6, 1e-3


def neg_log_likelihood(
    z: np.ndarray, sensors: np.ndarray, noise: NoiseModel, ref: int, x: float, y: float, *, grad: bool = True
) -> tuple[float, tuple[float, float] | None] | None:
    """``(l, (dl/dx, dl/dy))`` at the emitter position ``(x, y)`` [m] (module docstring); None if on a sensor.

    Parameters
    ----------
    z : ndarray (M-1,)
        Range differences ``r_i - r_ref`` [m], float64.
    sensors : ndarray (M, 2)
        Sensor positions [m], float64.
    noise : NoiseModel
        As :func:`~tdoa.noise.variance_law` gives it.
    ref : int
        Reference sensor of ``z``.
    x, y : float
        Emitter position [m].
    grad : bool
        Also return the score [1/m]; else the second item is None.
    """
    var0, beta, r0 = variance_law(noise)
    f, gx, gy = _nll_at(z, sensors, ref, var0, beta, r0, x, y, grad)
    if f == math.inf:
        return None
    return f, ((gx, gy) if grad else None)


#: The product of variances in ``log det Sigma`` is folded into a logarithm once it leaves [1/BIG, BIG].
_BIG = 1e150
#: ``exp(-d)`` rounds to exactly 0 in float64 for ``d`` above about 745.13: a grid node that far below the
#: likelihood's peak contributes nothing to a moment, so the polar-moment kernel skips it.
_EXP_ZERO = 746.0


@nb.njit(cache=True, nogil=True)
def _terms_at(z, s, ref, var0, beta, r0, px, py):
    """``(e^T Sigma^-1 e, log det Sigma, sum w e, W)`` at ``(px, py)`` (module docstring); the first two
    ``+inf`` on a sensor. ``sigma^2(r)`` as :func:`~tdoa.noise.variance_law`."""
    m = s.shape[0]
    rref = math.sqrt((px - s[ref, 0]) ** 2 + (py - s[ref, 1]) ** 2)
    wt = swe = swe2 = logp = 0.0
    pv = 1.0
    j = 0
    for i in range(m):
        ri = math.sqrt((px - s[i, 0]) ** 2 + (py - s[i, 1]) ** 2)
        if not ri > 0.0:
            return math.inf, math.inf, 0.0, 1.0
        vi = beta * ri * ri if ri > r0 else var0
        wi = 1.0 / vi
        wt += wi
        pv *= vi
        if pv > _BIG or pv < 1.0 / _BIG:
            logp += math.log(pv)
            pv = 1.0
        if i != ref:
            e = z[j] - (ri - rref)
            swe += wi * e
            swe2 += wi * e * e
            j += 1
    return swe2 - swe * swe / wt, logp + math.log(pv * wt), swe, wt


@nb.njit(cache=True, nogil=True)
def _nll_at(z, s, ref, var0, beta, r0, px, py, grad):
    """``(l, dl/dx, dl/dy)`` at ``(px, py)`` (module docstring); ``(+inf, 0, 0)`` on a sensor or where ``l``
    is not finite; the score only with ``grad`` (else zeros)."""
    m = s.shape[0]
    quad, logdet, swe, wt = _terms_at(z, s, ref, var0, beta, r0, px, py)
    f = 0.5 * (quad + logdet)
    if not math.isfinite(f):
        return math.inf, 0.0, 0.0
    if not grad:
        return f, 0.0, 0.0
    gx = gy = 0.0
    mean = swe / wt
    rref = math.sqrt((px - s[ref, 0]) ** 2 + (py - s[ref, 1]) ** 2)
    j = 0
    for i in range(m):
        dx, dy = px - s[i, 0], py - s[i, 1]
        ri = math.sqrt(dx * dx + dy * dy)
        far = ri > r0
        vi = beta * ri * ri if far else var0
        wi = 1.0 / vi
        e = 0.0
        if i != ref:
            e = z[j] - (ri - rref)
            j += 1
        lam = wi * (e - mean)
        ci = 2.0 / ri if far else 0.0  # d ln sigma^2 / dr
        k = 0.5 * ci * ((1.0 - wi / wt) - vi * lam * lam) - lam
        gx += k * dx / ri
        gy += k * dy / ri
    return f, gx, gy


@nb.njit(cache=True, nogil=True)
def _nll_points(z, s, ref, var0, beta, r0, x, y, out, quad):
    """``out[k] = l(x[k], y[k])`` and ``quad[k] = e^T Sigma^-1 e`` there (:func:`_terms_at`)."""
    for k in range(x.shape[0]):
        q, logdet, _, _ = _terms_at(z, s, ref, var0, beta, r0, x[k], y[k])
        f = 0.5 * (q + logdet)
        finite = math.isfinite(f)
        out[k] = f if finite else math.inf
        quad[k] = q if finite else math.inf


def neg_log_likelihood_grid(
    z: np.ndarray, sensors: np.ndarray, noise: NoiseModel, ref: int, x: np.ndarray, y: np.ndarray
) -> np.ndarray:
    """``l`` at the points ``(x, y)`` [m] (arrays of one shape): that shape; ``+inf`` at a point on a sensor.

    ``z (M-1,)`` and ``sensors (M, 2)`` as for :func:`neg_log_likelihood`, as arrays. The same
    sums in one compiled pass over the points (``e_i = z_i - (r_i - r_ref)``); the noise model as
    :func:`~tdoa.noise.variance_law` gives it.
    """
    return likelihood_terms_grid(z, sensors, noise, ref, x, y)[0]


def likelihood_terms_grid(
    z: np.ndarray, sensors: np.ndarray, noise: NoiseModel, ref: int, x: np.ndarray, y: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``(l, e^T Sigma^-1 e)`` at the points ``(x, y)`` [m], as :func:`neg_log_likelihood_grid`.

    The second array is the residual of the fit at each point (the quadratic half of ``2 l``), the
    goodness-of-fit statistic: chi-square with ``M - 1`` degrees of freedom at the true emitter, its
    own ``Sigma(x)`` included, whatever the geometry. ``+inf`` where ``l`` is.
    """
    var0, beta, r0 = variance_law(noise)
    xb, yb = np.broadcast_arrays(np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64))
    out, quad = np.empty(xb.shape), np.empty(xb.shape)
    _nll_points(np.asarray(z, dtype=np.float64), np.asarray(sensors, dtype=np.float64), int(ref), var0, beta, r0,
                xb.ravel(), yb.ravel(), out.reshape(-1), quad.reshape(-1))  # fmt: skip
    return out, quad


@nb.njit(cache=True, nogil=True)
def _polar_moments(z, s, ref, var0, beta, r0, cx, cy, th, th0, rad, ax, ay, wr):
    """Normalised moments of ``w = exp(-(l - l_min)) r^2`` on the polar grid (:func:`polar_moments`); ``wr[i]``
    the share of the weight at range ``rad[i]``."""
    na, nr = th.shape[0], rad.shape[0]
    ct, st = np.cos(th), np.sin(th)
    f = np.empty((nr, na))
    lmin = math.inf
    for i in range(nr):
        for j in range(na):
            v = _nll_at(z, s, ref, var0, beta, r0, cx + rad[i] * ct[j], cy + rad[i] * st[j], False)[0]
            f[i, j] = v
            lmin = min(lmin, v)
    sw = stt = sxx = sxy = syy = 0.0
    for i in range(nr):
        area = rad[i] * rad[i]
        wr[i] = 0.0
        for j in range(na):
            if f[i, j] == math.inf or f[i, j] - lmin > _EXP_ZERO:  # on a sensor, or exp(-d) is exactly 0 there
                continue
            w = math.exp(-(f[i, j] - lmin)) * area
            dt = th[j] - th0
            ex, ey = cx + rad[i] * ct[j] - ax, cy + rad[i] * st[j] - ay
            sw += w
            wr[i] += w
            stt += w * dt * dt
            sxx += w * ex * ex
            sxy += w * ex * ey
            syy += w * ey * ey
    for i in range(nr):
        wr[i] /= sw
    return stt / sw, sxx / sw, sxy / sw, syy / sw


def polar_moments(
    z: np.ndarray,
    sensors: np.ndarray,
    noise: NoiseModel,
    ref: int,
    centre: tuple[float, float],
    th: np.ndarray,
    th0: float,
    rad: np.ndarray,
    about: tuple[float, float],
) -> tuple[float, float, float, float, np.ndarray]:
    """Moments of the normalised likelihood ``exp(-l)`` under a flat prior in area, on a polar grid.

    The grid is the bearings ``th (na,)`` [rad] times the log-spaced ranges ``rad (nr,)`` [m] about
    ``centre``; a point's weight is ``exp(-(l - l_min)) r^2`` (the area element ``r^2 d(log r)
    d theta``). Returns ``(E[(theta - th0)^2], E[ex^2], E[ex ey], E[ey^2], p_r)``, ``ex, ey`` the offsets
    [m] of the point from ``about`` and ``p_r (nr,)`` the share of the weight at each range. One compiled
    pass (the kernel of :func:`neg_log_likelihood_grid`).
    """
    var0, beta, r0 = variance_law(noise)
    rad = np.asarray(rad, dtype=np.float64).ravel()
    wr = np.empty(rad.shape[0])
    out = _polar_moments(
        np.asarray(z, dtype=np.float64), np.asarray(sensors, dtype=np.float64), int(ref), var0, beta, r0,
        float(centre[0]), float(centre[1]), np.asarray(th, dtype=np.float64), float(th0),
        rad, float(about[0]), float(about[1]), wr,
    )  # fmt: skip
    return (*out, wr)


@nb.njit(cache=True, nogil=True)
def _fd_information(gx, gy, ax, ay, bx, by, step):
    """Observed information ``(h11, h12, h22)`` by forward differences of the score: ``(gx, gy)`` at ``(x, y)``,
    ``(ax, ay)`` at ``(x + step, y)``, ``(bx, by)`` at ``(x, y + step)``; the cross term symmetrised."""
    return (ax - gx) / step, 0.5 * ((ay - gy) / step + (bx - gx) / step), (by - gy) / step


def observed_information(z, sensors, noise, ref, x, y, step, score):
    """Hessian ``(h11, h12, h22)`` of ``l`` at ``(x, y)`` by forward differences (``step`` [m]) of the
    analytic score, given ``score`` there; None where it is not positive definite or a stencil point
    is on a sensor. (Forward, not central: it only steers Newton steps; convergence is judged on the
    step length.)"""
    a = neg_log_likelihood(z, sensors, noise, ref, x + step, y)
    b = neg_log_likelihood(z, sensors, noise, ref, x, y + step)
    if a is None or b is None:
        return None
    h11, h12, h22 = _fd_information(*score, *a[1], *b[1], step)
    return (h11, h12, h22) if h11 > 0.0 and h11 * h22 - h12 * h12 > 0.0 else None


@nb.njit(cache=True, nogil=True)
def _neg_log_posterior(z, s, ref, var0, beta, r0, x, y, m, Pi):
    """``l(x) + 1/2 (x - m)^T Pi (x - m)`` at ``(x, y)``: the negative log of the posterior that
    :func:`posterior_moments` and :func:`posterior_moments_cartesian` integrate (+inf on a sensor)."""
    dx, dy = x - m[0], y - m[1]
    v = _nll_at(z, s, ref, var0, beta, r0, x, y, False)[0]
    return v + 0.5 * (Pi[0, 0] * dx * dx + 2.0 * Pi[0, 1] * dx * dy + Pi[1, 1] * dy * dy)


@nb.njit(cache=True, nogil=True)
def _polar_posterior(z, s, ref, var0, beta, r0, g, th, rad, m, Pi):
    """Moments of ``w = exp(-(l(x) + 1/2 (x - m)^T Pi (x - m))) r`` on the polar grid ``x = g + r (cos th, sin th)``
    (:func:`posterior_moments`): ``(mean x, mean y, cxx, cxy, cyy, mean th, var th, mean r, var r)``, NaN if
    every node is on a sensor."""
    na, nr = th.shape[0], rad.shape[0]
    ct, st = np.cos(th), np.sin(th)
    f = np.empty((nr, na))
    fmin = math.inf
    for i in range(nr):
        for j in range(na):
            v = _neg_log_posterior(z, s, ref, var0, beta, r0, g[0] + rad[i] * ct[j], g[1] + rad[i] * st[j], m, Pi)
            f[i, j] = v
            fmin = min(fmin, v)
    sw = sx = sy = sxx = sxy = syy = sth = stt = sr = srr = 0.0
    for i in range(nr):
        for j in range(na):
            if f[i, j] == math.inf:
                continue
            w = math.exp(-(f[i, j] - fmin)) * rad[i]
            ox, oy = rad[i] * ct[j], rad[i] * st[j]
            sw += w
            sx += w * ox
            sy += w * oy
            sxx += w * ox * ox
            sxy += w * ox * oy
            syy += w * oy * oy
            sth += w * th[j]
            stt += w * th[j] * th[j]
            sr += w * rad[i]
            srr += w * rad[i] * rad[i]
    if sw == 0.0:
        nan = math.nan
        return nan, nan, nan, nan, nan, nan, nan, nan, nan
    mx, my, mt, mr = sx / sw, sy / sw, sth / sw, sr / sw
    return (g[0] + mx, g[1] + my, sxx / sw - mx * mx, sxy / sw - mx * my, syy / sw - my * my,
            mt, stt / sw - mt * mt, mr, srr / sw - mr * mr)  # fmt: skip


@nb.njit(cache=True, nogil=True)
def _covers(lo, hi, step, lo_limit, hi_limit, mean, var, margin, spacing):
    """Whether the posterior's ``mean +- margin sd`` lies in ``[lo, hi]`` (or ``lo``/``hi`` is at its hard limit) and
    the node spacing ``step`` is at most ``spacing`` posterior standard deviations."""
    sd = math.sqrt(max(var, 0.0))
    inside = (lo <= lo_limit or mean - margin * sd >= lo) and (hi >= hi_limit or mean + margin * sd <= hi)
    return inside and step <= spacing * sd


@nb.njit(cache=True, nogil=True)
def _posterior_search(z, s, ref, var0, beta, r0, g, r_in, m, Pi, th_c, r_c, sd_t, sd_r, n, sigmas, passes, margin,
                      spacing):  # fmt: skip
    """The adaptive polar grids of :func:`posterior_moments`: ``(accepted, mean x, mean y, cxx, cxy, cyy)``."""
    nan = math.nan
    for _ in range(passes):
        t_lo, t_hi = max(th_c - math.pi, th_c - sigmas * sd_t), min(th_c + math.pi, th_c + sigmas * sd_t)
        r_lo, r_hi = max(r_in, r_c - sigmas * sd_r), r_c + sigmas * sd_r
        th, rad = np.linspace(t_lo, t_hi, n), np.linspace(r_lo, r_hi, n)
        mx, my, c11, c12, c22, mt, vt, mr, vr = _polar_posterior(z, s, ref, var0, beta, r0, g, th, rad, m, Pi)
        if not (math.isfinite(mx + my + c11 + c12 + c22 + mt + vt + mr + vr)):
            return False, nan, nan, nan, nan, nan
        dt, dr = th[1] - th[0], rad[1] - rad[0]
        if _covers(t_lo, t_hi, dt, th_c - math.pi, th_c + math.pi, mt, vt, margin, spacing) and _covers(
            r_lo, r_hi, dr, r_in, math.inf, mr, vr, margin, spacing
        ):
            return True, mx, my, c11, c12, c22
        th_c, r_c = mt, mr
        sd_t = 1.5 * math.sqrt(max(vt, 0.0)) + 0.5 * dt
        sd_r = 1.5 * math.sqrt(max(vr, 0.0)) + 0.5 * dr
    return False, nan, nan, nan, nan, nan


@nb.njit(cache=True, nogil=True)
def _frame_posterior(z, s, ref, var0, beta, r0, c, ex, ey, u, v, m, Pi):
    """Moments of ``w = exp(-(l(x) + 1/2 (x - m)^T Pi (x - m)))`` on the grid ``x = c + u_i e + v_j e_perp``
    (``e = (ex, ey)`` a unit vector, ``e_perp = (-ey, ex)``; :func:`posterior_moments_cartesian`):
    ``(mean x, mean y, cxx, cxy, cyy, mean u, var u, mean v, var v)``, NaN if every node is on a sensor."""
    nu, nv = u.shape[0], v.shape[0]
    f = np.empty((nu, nv))
    fmin = math.inf
    for i in range(nu):
        for j in range(nv):
            x, y = c[0] + u[i] * ex - v[j] * ey, c[1] + u[i] * ey + v[j] * ex
            val = _neg_log_posterior(z, s, ref, var0, beta, r0, x, y, m, Pi)
            f[i, j] = val
            fmin = min(fmin, val)
    sw = su = sv = suu = suv = svv = 0.0
    for i in range(nu):
        for j in range(nv):
            if f[i, j] == math.inf:
                continue
            w = math.exp(-(f[i, j] - fmin))
            sw += w
            su += w * u[i]
            sv += w * v[j]
            suu += w * u[i] * u[i]
            suv += w * u[i] * v[j]
            svv += w * v[j] * v[j]
    if sw == 0.0:
        nan = math.nan
        return nan, nan, nan, nan, nan, nan, nan, nan, nan
    mu, mv = su / sw, sv / sw
    cuu, cuv, cvv = suu / sw - mu * mu, suv / sw - mu * mv, svv / sw - mv * mv
    # back to x, y: [x y] = c + R [u v] with R = [[ex, -ey], [ey, ex]]
    cxx = ex * ex * cuu - 2.0 * ex * ey * cuv + ey * ey * cvv
    cxy = ex * ey * (cuu - cvv) + (ex * ex - ey * ey) * cuv
    cyy = ey * ey * cuu + 2.0 * ex * ey * cuv + ex * ex * cvv
    return c[0] + mu * ex - mv * ey, c[1] + mu * ey + mv * ex, cxx, cxy, cyy, mu, cuu, mv, cvv


@nb.njit(cache=True, nogil=True)
def _axes(c11, c12, c22):
    """The principal axes of the covariance ``[[c11, c12], [c12, c22]]``: ``(ex, ey, var along e, var across)``."""
    half = 0.5 * math.atan2(2.0 * c12, c11 - c22)
    ex, ey = math.cos(half), math.sin(half)
    along = ex * ex * c11 + 2.0 * ex * ey * c12 + ey * ey * c22
    across = ey * ey * c11 - 2.0 * ex * ey * c12 + ex * ex * c22
    return ex, ey, max(along, 0.0), max(across, 0.0)


@nb.njit(cache=True, nogil=True)
def _agrees(last, mx, my, p11, p12, p22, tol):
    """Whether the previous grid's moments ``last`` (NaN on the first grid) agree with these: the means within
    ``tol`` of the smallest posterior standard deviation, each coordinate's standard deviation within ``tol``."""
    lam = 0.5 * (p11 + p22) - math.sqrt(0.25 * (p11 - p22) ** 2 + p12 * p12)
    near = max(abs(mx - last[0]), abs(my - last[1])) <= tol * math.sqrt(max(lam, 0.0))
    if not (near and last[2] > 0.0 and last[4] > 0.0):
        return False
    return abs(math.sqrt(p11 / last[2]) - 1.0) <= tol and abs(math.sqrt(p22 / last[4]) - 1.0) <= tol


@nb.njit(cache=True, nogil=True)
def _cartesian_search(z, s, ref, var0, beta, r0, m, Pi, c11, c12, c22, n, sigmas, passes, margin, spacing, agree):
    """The adaptive grids of :func:`posterior_moments_cartesian`: ``(accepted, mean x, mean y, cxx, cxy, cyy)``."""
    nan = math.nan
    c = np.array([m[0], m[1]])
    ex, ey, var_u, var_v = _axes(c11, c12, c22)
    sd_u, sd_v = math.sqrt(var_u), math.sqrt(var_v)
    last = np.full(5, nan)  # the previous grid's mean x, mean y, cxx, cxy, cyy
    for _ in range(passes):
        if not (sd_u > 0.0 and sd_v > 0.0):
            return False, nan, nan, nan, nan, nan
        u, v = np.linspace(-sigmas * sd_u, sigmas * sd_u, n), np.linspace(-sigmas * sd_v, sigmas * sd_v, n)
        mx, my, p11, p12, p22, mu, vu, mv, vv = _frame_posterior(z, s, ref, var0, beta, r0, c, ex, ey, u, v, m, Pi)
        if not math.isfinite(mx + my + p11 + p12 + p22 + mu + vu + mv + vv):
            return False, nan, nan, nan, nan, nan
        du, dv = u[1] - u[0], v[1] - v[0]
        det = p11 * p22 - p12 * p12  # the same in the grid's frame: conditional variances det / vv along u, det / vu
        if (  # along v; a grid line must resolve the posterior's width along it, its conditional sd
            det > 0.0
            and _covers(u[0], u[-1], 0.0, -math.inf, math.inf, mu, vu, margin, spacing)
            and _covers(v[0], v[-1], 0.0, -math.inf, math.inf, mv, vv, margin, spacing)
            and du * du * vv <= spacing * spacing * det
            and dv * dv * vu <= spacing * spacing * det
            and _agrees(last, mx, my, p11, p12, p22, agree)
        ):
            return True, mx, my, p11, p12, p22
        last[0], last[1], last[2], last[3], last[4] = mx, my, p11, p12, p22
        c[0], c[1] = mx, my
        ex, ey, var_u, var_v = _axes(p11, p12, p22)
        sd_u, sd_v = 1.5 * math.sqrt(var_u) + 0.5 * du, 1.5 * math.sqrt(var_v) + 0.5 * dv
    return False, nan, nan, nan, nan, nan


def _gaussian_prior(noise, mean, cov):
    """``((var0, beta, r0), (mx, my), (p11, p12, p22), Pi)``: the noise law and the prior ``N(mean, cov)`` (``Pi`` its
    inverse, 2 x 2) as the posterior grids take them, or None for a singular ``cov`` (no Gaussian to multiply)."""
    (mx, my), ((p11, p12), (_, p22)) = np.asarray(mean, dtype=np.float64).tolist(), np.asarray(cov).tolist()
    i11, i12, i22 = inverse_2x2(p11, p12, p22)
    if i11 == math.inf:
        return None
    return variance_law(noise), (mx, my), (p11, p12, p22), np.array([[i11, i12], [i12, i22]])


def _moments(ok, out) -> tuple[np.ndarray, np.ndarray] | None:
    """A search's ``(mean x, mean y, cxx, cxy, cyy)`` as ``(mean (2,), cov (2, 2))``, None if no grid was accepted."""
    if not ok:
        return None
    ax, ay, c11, c12, c22 = out
    return np.array([ax, ay]), np.array([[c11, c12], [c12, c22]])


def posterior_moments(
    z: np.ndarray,
    sensors: np.ndarray,
    noise: NoiseModel,
    ref: int,
    mean: np.ndarray,
    cov: np.ndarray,
) -> tuple[np.ndarray, np.ndarray] | None:
    """Mean (2,) [m] and covariance (2, 2) [m^2] of the posterior ``N(x; mean, cov) exp(-l(x))``, or None.

    The Bayesian update of a Gaussian prior on the emitter position by one snapshot's full likelihood
    (eq 3-4, with the ``1/2 log det Sigma(x)`` term), without linearising the measurement: in the
    threshold region the likelihood is a long valley along the bearing whose local Gaussian form
    misstates it, but its product with a prior that has already ruled most of the valley out is
    close to Gaussian, and its first two moments are what an assumed-density filter carries on.

    The moments are sums over a polar grid about the sensors' centroid (``POSTERIOR_NODES`` bearings
    times as many ranges, area element ``r dr dtheta``): in those coordinates the valley and the
    arcs of equal range are straight, so a node spacing below the posterior's spread in bearing and
    in range resolves it. The grid spans ``+-POSTERIOR_SIGMAS`` standard deviations in bearing and in
    range, first of the prior, then of the posterior found so far (widened 1.5 times plus half a
    spacing), until the posterior lies ``POSTERIOR_MARGIN`` of its standard deviations inside and the
    spacing is at most ``POSTERIOR_SPACING`` of them (then the sums of a smooth, near-Gaussian
    integrand are exact to far below the moments' own Monte Carlo scatter). Ranges start one
    aperture (the sensors' largest coordinate extent) from the centroid: closer in, the likelihood
    has spikes (points that fit the differences exactly with a near emitter's small noise) narrower
    than any spacing, and the posterior is for an emitter outside the swarm, where the tracker uses
    it. None when the prior's mean is within that aperture (an emitter among the sensors, e.g. a swarm
    spread on an orbit about it), or no grid of ``POSTERIOR_PASSES`` is accepted.

    ``z (M-1,)``, ``sensors (M, 2)``, ``noise`` and ``ref`` as for :func:`neg_log_likelihood`;
    ``cov`` symmetric positive definite.
    """
    prior = _gaussian_prior(noise, mean, cov)
    if prior is None:
        return None
    (var0, beta, r0), (mx, my), (p11, p12, p22), Pi = prior
    z = np.asarray(z, dtype=np.float64)
    sensors = np.asarray(sensors, dtype=np.float64)
    (gx, gy), r_in = centroid_aperture(sensors)
    dx, dy = mx - gx, my - gy
    d = math.hypot(dx, dy)
    if not d > r_in:  # the prior puts the emitter among the sensors: not the regime of this update
        return None
    r_c = d
    ux, uy = dx / d, dy / d
    sd_r = math.sqrt(ux * ux * p11 + 2.0 * ux * uy * p12 + uy * uy * p22)
    sd_t = math.sqrt(uy * uy * p11 - 2.0 * ux * uy * p12 + ux * ux * p22) / r_c
    ok, *out = _posterior_search(
        z, sensors, int(ref), var0, beta, r0, np.array([gx, gy]), r_in, np.array([mx, my]), Pi,
        math.atan2(dy, dx), r_c, sd_t, sd_r, POSTERIOR_NODES, POSTERIOR_SIGMAS, POSTERIOR_PASSES, POSTERIOR_MARGIN,
        POSTERIOR_SPACING,
    )  # fmt: skip
    return _moments(ok, out)


def posterior_moments_cartesian(
    z: np.ndarray,
    sensors: np.ndarray,
    noise: NoiseModel,
    ref: int,
    mean: np.ndarray,
    cov: np.ndarray,
) -> tuple[np.ndarray, np.ndarray] | None:
    """Mean (2,) [m] and covariance (2, 2) [m^2] of the posterior ``N(x; mean, cov) exp(-l(x))``, or None.

    The same Bayesian update as :func:`posterior_moments`, on grids that follow the posterior instead of
    the bearing: ``CARTESIAN_NODES`` x ``CARTESIAN_NODES`` nodes along the principal axes of first the
    prior's, then the posterior's covariance found so far, ``+-POSTERIOR_SIGMAS`` standard deviations
    about its mean (widened 1.5 times plus half a spacing), until the posterior lies ``POSTERIOR_MARGIN``
    of its standard deviations inside, each grid line's spacing is at most ``POSTERIOR_SPACING`` of the
    posterior's conditional standard deviation along it, and the moments agree with the previous grid's
    to ``CARTESIAN_AGREE`` (the check that a curved or skewed posterior, whose Gaussian moments
    overstate its local width, is resolved). A lobe narrower than the spacing of every grid tried (a
    second root among the sensors, where the noise is smallest) can fall between the nodes and be missed.

    Why a second grid: with three sensors (M = 3) each snapshot is exactly determined, and in much of the
    plane its likelihood has two peaks of zero residual (the two roots; their heights differ by the
    ``1/2 log det Sigma`` of each), one of them often among or behind the sensors, where the polar grid does
    not reach. The prediction rules the wrong root out, and
    a grid about the prediction covers whatever part of the plane the prior holds, near field or far.
    Points on a sensor have no likelihood and carry no weight. None when ``cov`` is singular or no grid
    of ``CARTESIAN_PASSES`` is accepted (a posterior that keeps widening).

    ``z (M-1,)``, ``sensors (M, 2)``, ``noise`` and ``ref`` as for :func:`neg_log_likelihood`;
    ``cov`` symmetric positive definite.
    """
    prior = _gaussian_prior(noise, mean, cov)
    if prior is None:
        return None
    (var0, beta, r0), (mx, my), (p11, p12, p22), Pi = prior
    ok, *out = _cartesian_search(
        np.asarray(z, dtype=np.float64), np.asarray(sensors, dtype=np.float64), int(ref), var0, beta, r0,
        np.array([mx, my]), Pi, p11, p12, p22,
        CARTESIAN_NODES, POSTERIOR_SIGMAS, CARTESIAN_PASSES, POSTERIOR_MARGIN, POSTERIOR_SPACING, CARTESIAN_AGREE,
    )  # fmt: skip
    return _moments(ok, out)


@nb.njit(cache=True, nogil=True)
def _accumulated_nll(Z, S, ref, var0, beta, r0, q, x, y):
    """``(sum_j l_j + 1/2 x^T Pi x - h^T x, gradient)`` at ``(x, y)`` for the snapshots ``Z[j]`` taken by sensors
    ``S[j]`` and the quadratic ``q = (Pi11, Pi12, Pi22, h1, h2)``; +inf on a sensor."""
    p11, p12, p22, h1, h2 = q
    f = 0.5 * (p11 * x * x + 2.0 * p12 * x * y + p22 * y * y) - h1 * x - h2 * y
    gx = p11 * x + p12 * y - h1
    gy = p12 * x + p22 * y - h2
    for j in range(Z.shape[0]):
        fj, ax, ay = _nll_at(Z[j], S[j], ref, var0, beta, r0, x, y, True)
        if fj == math.inf:
            return math.inf, 0.0, 0.0
        f += fj
        gx += ax
        gy += ay
    return f, gx, gy


@nb.njit(cache=True, nogil=True)
def _accumulated_newton(Z, S, ref, var0, beta, r0, q, x, y, steps, decrement, h):
    """Newton's method on the summed likelihood from ``(x, y)``: ``(converged, x, y, l, h11, h12, h22)``, the last
    three the observed information (forward differences of the score) at the returned point."""
    nan = math.nan
    f, gx, gy = _accumulated_nll(Z, S, ref, var0, beta, r0, q, x, y)
    if f == math.inf:
        return False, nan, nan, nan, nan, nan, nan
    for _ in range(steps + 1):
        f1, ax, ay = _accumulated_nll(Z, S, ref, var0, beta, r0, q, x + h, y)
        f2, bx, by = _accumulated_nll(Z, S, ref, var0, beta, r0, q, x, y + h)
        if f1 == math.inf or f2 == math.inf:
            return False, nan, nan, nan, nan, nan, nan
        h11, h12, h22 = _fd_information(gx, gy, ax, ay, bx, by, h)
        det = h11 * h22 - h12 * h12
        if not (h11 > 0.0 and det > 0.0):  # not in a minimum's basin of convexity
            return False, nan, nan, nan, nan, nan, nan
        dx, dy = -(h22 * gx - h12 * gy) / det, -(h11 * gy - h12 * gx) / det
        dec = -(gx * dx + gy * dy)
        if dec < decrement:  # the last step is below sqrt(decrement) standard deviations: take it as it is
            return True, x + dx, y + dy, f, h11, h12, h22
        t = 1.0
        while True:  # backtracking (Armijo) along the Newton direction
            fn, gxn, gyn = _accumulated_nll(Z, S, ref, var0, beta, r0, q, x + t * dx, y + t * dy)
            if fn <= f - 1e-4 * t * dec:
                break
            t *= 0.5
            if t < 1e-8:
                return False, nan, nan, nan, nan, nan, nan
        x, y, f, gx, gy = x + t * dx, y + t * dy, fn, gxn, gyn
    return False, nan, nan, nan, nan, nan, nan


def _accumulated_args(Z, S, noise, ref, arrival):
    """The summed likelihood's kernel arguments ``(Z, S, ref, var0, beta, r0, q)``, ``q`` the arrival quadratic
    (zero for None)."""
    var0, beta, r0 = variance_law(noise)
    q = (0.0, 0.0, 0.0, 0.0, 0.0) if arrival is None else tuple(map(float, arrival))
    Z, S = np.ascontiguousarray(Z, dtype=np.float64), np.ascontiguousarray(S, dtype=np.float64)
    return Z, S, int(ref), var0, beta, r0, q


def accumulated_nll(
    Z: np.ndarray,
    S: np.ndarray,
    noise: NoiseModel,
    ref: int,
    x: np.ndarray,
    arrival: tuple[float, float, float, float, float] | None = None,
) -> float:
    """The summed ``-log`` likelihood of the snapshots at ``x`` (2,) [m], as :func:`accumulated_ml` minimises it
    (same arguments); +inf on a sensor."""
    px, py = np.asarray(x, dtype=np.float64).tolist()
    f, _, _ = _accumulated_nll(*_accumulated_args(Z, S, noise, ref, arrival), px, py)
    return f


def accumulated_ml(
    Z: np.ndarray,
    S: np.ndarray,
    noise: NoiseModel,
    ref: int,
    start: np.ndarray,
    arrival: tuple[float, float, float, float, float] | None = None,
) -> tuple[np.ndarray, np.ndarray, float] | None:
    """Maximum-likelihood position (2,) [m] of a static emitter from many snapshots, the inverse (2, 2) [m^2] of the
    observed information there, and the minimised ``-log`` likelihood (before the last Newton step: within half
    ``ACCUMULATED_DECREMENT`` of it); None if Newton's method from ``start`` does not converge.

    The snapshots are independent given the emitter, so their joint negative log-likelihood is ``sum_j l_j(x)``
    (eq 3-4 for each, with its ``1/2 log det Sigma_j(x)``), and for a static emitter with no process noise its
    minimum is the estimate that uses every snapshot without linearising any of them. A filter that carries the
    past as one Gaussian (an EKF, or the posterior update of :func:`posterior_moments`) loses what the Gaussian
    misstates of a curved far-field likelihood valley; the sum keeps it. Its curvature is the observed information
    of all the data, whose inverse describes the estimate's error once the summed likelihood is near-Gaussian (in
    the far field it is not, and the tracker keeps its posterior update there).

    ``arrival = (Pi11, Pi12, Pi22, h1, h2)`` adds ``1/2 x^T Pi x - h^T x``: older snapshots, each replaced by
    its second-order expansion (:func:`snapshot_expansion`; a moving-horizon estimate's arrival cost).

    Newton's method (Armijo backtracking) on the observed information (forward differences of the analytic score,
    step ``ACCUMULATED_H``) from ``start`` until the Newton decrement ``g^T H^-1 g`` is below
    ``ACCUMULATED_DECREMENT`` (then that last step is taken, and the covariance is the information before it), at
    most ``ACCUMULATED_STEPS`` steps; None where the information is not positive definite on the way (``start``
    outside the basin of a minimum), or a point lands on a sensor.

    ``Z (n, M-1)`` are range differences ``r_i - r_ref`` [m] and ``S (n, M, 2)`` the sensor positions [m] of each
    snapshot; ``noise`` and ``ref`` as for :func:`neg_log_likelihood`.
    """
    x0, y0 = np.asarray(start, dtype=np.float64).tolist()
    ok, x, y, f, h11, h12, h22 = _accumulated_newton(
        *_accumulated_args(Z, S, noise, ref, arrival), x0, y0, ACCUMULATED_STEPS, ACCUMULATED_DECREMENT, ACCUMULATED_H
    )
    if not ok:
        return None
    c11, c12, c22 = inverse_2x2(h11, h12, h22)
    if c11 == math.inf:
        return None
    return np.array([x, y]), np.array([[c11, c12], [c12, c22]]), f


@nb.njit(cache=True, nogil=True)
def _expansion(z, s, ref, var0, beta, r0, x, y, h):
    """``(gx, gy, h11, h12, h22)``: the score and the observed information (forward differences) of one snapshot's
    ``l`` at ``(x, y)``; NaNs where a stencil point is on a sensor."""
    f, gx, gy = _nll_at(z, s, ref, var0, beta, r0, x, y, True)
    f1, ax, ay = _nll_at(z, s, ref, var0, beta, r0, x + h, y, True)
    f2, bx, by = _nll_at(z, s, ref, var0, beta, r0, x, y + h, True)
    if f == math.inf or f1 == math.inf or f2 == math.inf:
        return math.nan, math.nan, math.nan, math.nan, math.nan
    h11, h12, h22 = _fd_information(gx, gy, ax, ay, bx, by, h)
    return gx, gy, h11, h12, h22


def snapshot_expansion(
    quadratic: tuple[float, float, float, float, float] | None,
    z: np.ndarray,
    sensors: np.ndarray,
    noise: NoiseModel,
    ref: int,
    at: np.ndarray,
) -> tuple[float, float, float, float, float]:
    """``quadratic`` ``(Pi11, Pi12, Pi22, h1, h2)`` (None: zero) plus the second-order expansion of the snapshot's
    ``l`` about ``at`` (2,) [m]: ``l(x) ~ l(a) + g^T (x - a) + 1/2 (x - a)^T H (x - a)`` adds ``Pi += H``,
    ``h += H a - g`` (the score ``g`` and the observed information ``H``, forward differences of step
    ``ACCUMULATED_H``). Unchanged where ``at`` is on a sensor.

    The arrival cost of :func:`accumulated_ml`: a snapshot that leaves the exact sum is replaced by its Taylor
    expansion about the estimate of that time, which is much closer to the emitter than when the snapshot was
    taken, so the expansion is accurate over where the estimate can still move.
    """
    var0, beta, r0 = variance_law(noise)
    ax, ay = np.asarray(at, dtype=np.float64).tolist()
    gx, gy, h11, h12, h22 = _expansion(
        np.asarray(z, dtype=np.float64), np.asarray(sensors, dtype=np.float64), int(ref), var0, beta, r0, ax, ay,
        ACCUMULATED_H,
    )  # fmt: skip
    p11, p12, p22, q1, q2 = (0.0, 0.0, 0.0, 0.0, 0.0) if quadratic is None else quadratic
    if math.isnan(gx):
        return p11, p12, p22, q1, q2
    return (p11 + h11, p12 + h12, p22 + h22, q1 + h11 * ax + h12 * ay - gx, q2 + h12 * ax + h22 * ay - gy)
