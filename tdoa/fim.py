r"""Fisher information and Cramér-Rao bound of the TDOA model (paper eq 7-14, 43).

For a Gaussian ``z ~ N(mu(x), Sigma(x))`` the Slepian-Bangs formula gives
``J_kl = d_k mu^T Sigma^-1 d_l mu + 1/2 tr(Sigma^-1 d_k Sigma Sigma^-1 d_l Sigma) = J1 + J2``.
With ``mu = T r``, ``Sigma = T diag(sigma^2) T^T`` and ``w_i = 1/sigma_i^2`` both
terms reduce to sums over sensors (derived in docs/math.md), with no dependence on ``T`` or the
reference sensor (Theorem 1):

* ``J1 = U^T Pi U = sum_i w_i (u_i - ubar)(u_i - ubar)^T``, ``Pi = diag(w) - w w^T / sum(w)``,
  ``ubar = sum_i p_i u_i`` and ``p_i = w_i / sum(w)``. The centred form is the same
  matrix as ``sum w u u^T - (sum w u)(sum w u)^T / sum w`` but keeps its accuracy
  in the far field, where all ``u_i`` nearly coincide.
* ``J2 = 1/2 D^T (Pi o Pi) D = 1/2 sum_i (1 - 2 p_i) g_i g_i^T + 1/2 (sum p_i g_i)(sum p_i g_i)^T``,
  ``g_i = (d ln sigma^2 / dr)(r_i) u_i``; for eq (6) ``g_i = 2 u_i / r_i`` beyond ``r0``
  and 0 inside it. Constant noise has ``J2 = 0``.

Public API, two layers:

* :func:`fim`, :func:`crlb`, :func:`crlb_trace`, :func:`posterior_covariance`: validated entry
  points over batches of geometries.
* The kernel, on inputs the caller has validated: the scalar path for one geometry in plain
  floats (:func:`unit_terms` -> :func:`fim_sums`, or :func:`fim_terms` / :func:`fim_points` /
  :func:`fim_one` in one call; :func:`weighted_mean`, :func:`inverse_2x2`), used per fix by the
  estimators and per step by the closed loop; and the batched path in a structure-of-arrays
  layout, sensor axis first (:func:`unit_arrays` -> :func:`fim_units`, or :func:`fim_batched`),
  so that one call evaluates millions of geometries at numpy's streaming speed (the planner).
"""

from __future__ import annotations

import math

import numpy as np

from ._validate import as_index
from .geometry import validate_geometry
from .measurement import check_noise
from .noise import NoiseModel

__all__ = [
    "SINGULAR_RTOL",
    "crlb",
    "crlb_trace",
    "fim",
    "fim_batched",
    "fim_one",
    "fim_points",
    "fim_sums",
    "fim_terms",
    "fim_units",
    "inverse_2x2",
    "posterior_covariance",
    "unit_arrays",
    "unit_terms",
    "weighted_mean",
]

#: A 2x2 FIM with ``det J <= SINGULAR_RTOL * (tr J)^2`` (condition number above
#: about 1e13, where the smallest eigenvalue carries a relative rounding error of
#: order 1e-3 or worse) is treated as singular: its CRLB is infinite.
SINGULAR_RTOL = 1e-13


def _soa(a: np.ndarray, batch: tuple[int, ...]) -> np.ndarray:
    """Move the sensor axis of ``a (..., M)`` first and pad it to broadcast against ``batch``."""
    nd = a.ndim
    if nd > 1:  # np.moveaxis(a, -1, 0) without its argument normalisation (hot in the planner)
        a = a.transpose((nd - 1, *range(nd - 1)))
    pad = len(batch) - (nd - 1)
    return np.ascontiguousarray(a).reshape(a.shape[:1] + (1,) * pad + a.shape[1:])


def _coincident_error(geometry: tuple[int, ...], sensor: int, r: float) -> ValueError:
    return ValueError(
        "sensors must not coincide with the emitter (range 0 makes the TDOA model singular); "
        f"sensor {sensor} of geometry {geometry} has range {r!r}"
    )


def unit_terms(
    pts: list[list[float]], ex: float, ey: float, noise: NoiseModel, variance_term: bool
) -> tuple[list[float], list[float], list[float], list[float], list[float] | None, int | None]:
    """Per-sensor terms of J at the emitter ``(ex, ey)``, in plain floats (eq 9-14).

    Parameters
    ----------
    pts : list of [x, y], length M
        Sensor positions [m] (``sensors.tolist()``).
    ex, ey : float
        Emitter position [m].
    noise : NoiseModel
    variance_term : bool
        Also return the slopes ``c`` that J2 needs.

    Returns
    -------
    r, ux, uy, w : list of float, length M
        Ranges ``r_i`` [m], unit vectors ``u_i = (x - s_i) / r_i`` and weights ``w_i = 1 / sigma^2(r_i)`` [1/m^2].
    c : list of float or None
        ``c_i = d ln sigma^2 / dr (r_i)`` [1/m]; None when ``variance_term`` is False or the noise is constant.
    bad : int or None
        Index of the first sensor on the emitter (range 0 or NaN; the lists are then
        partial), else None.
    """
    r: list[float] = []
    ux: list[float] = []
    uy: list[float] = []
    w: list[float] = []
    c: list[float] = []
    variance = noise.variance
    slope = noise.dlog_variance if variance_term else None
    for i, (sx, sy) in enumerate(pts):
        dx = ex - sx
        dy = ey - sy
        ri = math.sqrt(dx * dx + dy * dy)
        if not ri > 0.0:
            return r, ux, uy, w, None, i
        r.append(ri)
        ux.append(dx / ri)
        uy.append(dy / ri)
        w.append(1.0 / variance(ri))
        if slope is not None:
            ci = slope(ri)
            if ci is None:
                slope = None
            else:
                c.append(ci)
    return r, ux, uy, w, (c if slope is not None else None), None


def weighted_mean(w: list[float], ux: list[float], uy: list[float], total: float) -> tuple[float, float]:
    """``sum_i w_i u_i / total`` of the unit vectors ``u_i = (ux_i, uy_i)`` (``total`` usually ``sum_i w_i``)."""
    mx = my = 0.0
    for wi, x, y in zip(w, ux, uy, strict=True):
        mx += wi * x
        my += wi * y
    return mx / total, my / total


def fim_terms(
    pts: list[list[float]], ex: float, ey: float, noise: NoiseModel, variance_term: bool
) -> tuple[float, float, float, tuple[float, float, float] | None]:
    """``(J1_11, J1_12, J1_22, (J2_11, J2_12, J2_22) or None)`` [1/m^2] of one geometry, in plain floats.

    ``pts`` is ``sensors.tolist()`` (M rows ``[x, y]`` [m]), ``(ex, ey)`` the emitter [m]; the same
    formulas as :func:`fim_batched`. ``None`` for J2 when ``variance_term`` is False or the
    noise is constant. Raises ``ValueError`` for a sensor on the emitter.
    """
    _, ux, uy, w, c, bad = unit_terms(pts, ex, ey, noise, variance_term)
    if bad is not None:
        raise _coincident_error((), bad, math.hypot(ex - pts[bad][0], ey - pts[bad][1]))
    return fim_sums(ux, uy, w, c)


def fim_sums(
    ux: list[float], uy: list[float], w: list[float], c: list[float] | None
) -> tuple[float, float, float, tuple[float, float, float] | None]:
    """``(J1_11, J1_12, J1_22, J2 components or None)`` [1/m^2] from the terms of :func:`unit_terms`.

    ``J1 = sum_i w_i (u_i - ubar)(u_i - ubar)^T``, ``J2 = 1/2 sum_i (1 - 2 p_i) g_i g_i^T + 1/2
    (sum p_i g_i)(sum p_i g_i)^T`` with ``p_i = w_i / sum w``, ``g_i = c_i u_i`` (module docstring);
    ``c`` None gives no J2.
    """
    total = math.fsum(w)
    mx, my = weighted_mean(w, ux, uy, total)
    j11 = j12 = j22 = 0.0
    for wi, x, y in zip(w, ux, uy, strict=True):
        cx = x - mx
        cy = y - my
        j11 += wi * cx * cx
        j12 += wi * cx * cy
        j22 += wi * cy * cy
    if c is None:
        return j11, j12, j22, None
    a11 = a12 = a22 = bx = by = 0.0
    for wi, x, y, ci in zip(w, ux, uy, c, strict=True):
        pi = wi / total
        gx = ci * x
        gy = ci * y
        q = 1.0 - 2.0 * pi
        a11 += q * gx * gx
        a12 += q * gx * gy
        a22 += q * gy * gy
        bx += pi * gx
        by += pi * gy
    return j11, j12, j22, (0.5 * (a11 + bx * bx), 0.5 * (a12 + bx * by), 0.5 * (a22 + by * by))


def fim_points(
    pts: list[list[float]], ex: float, ey: float, noise: NoiseModel, variance_term: bool
) -> tuple[float, float, float]:
    """``(J11, J12, J22)`` [1/m^2] of ``J1 + J2`` (``J1`` alone if ``variance_term`` is False) of one geometry
    given as plain lists, as :func:`fim_terms`."""
    j11, j12, j22, j2 = fim_terms(pts, ex, ey, noise, variance_term)
    if j2 is None:
        return j11, j12, j22
    return j11 + j2[0], j12 + j2[1], j22 + j2[2]


def fim_one(s: np.ndarray, e: np.ndarray, noise: NoiseModel, variance_term: bool) -> tuple[float, float, float]:
    """``(J11, J12, J22)`` [1/m^2] of one geometry, sensors ``s (M, 2)`` and emitter ``e (2,)`` [m], in floats.

    Same formulas as :func:`fim_batched`; for a single geometry plain floats are
    several times faster than numpy calls on length-M arrays.
    """
    ex, ey = e.tolist()
    return fim_points(s.tolist(), ex, ey, noise, variance_term)


def fim_batched(
    s: np.ndarray, e: np.ndarray, noise: NoiseModel, variance_term: bool, *, strict: bool = True
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(J11, J12, J22)`` [1/m^2], each of the broadcast batch shape of ``s (..., M, 2)`` and ``e (..., 2)`` [m].

    With ``strict=False`` (internal callers such as the planner) a sensor on the
    emitter is not an error: its geometry's entries come out non-finite, and the
    kernel also accepts complex positions (complex-step derivatives).
    """
    batch = np.broadcast_shapes(s.shape[:-2], e.shape[:-1])
    dx = e[..., 0] - _soa(s[..., 0], batch)  # (M, *batch), contiguous
    dy = e[..., 1] - _soa(s[..., 1], batch)
    r = dx * dx
    r += dy * dy
    np.sqrt(r, out=r)
    if strict and not (r > 0.0).all():
        bad = np.argwhere(~(r > 0.0))[0]
        raise _coincident_error(tuple(int(i) for i in bad[1:]), int(bad[0]), float(r[tuple(bad)]))
    J11, J12, J22 = fim_units(*unit_arrays(dx, dy, r, noise, variance_term))
    if J11.shape != batch:  # only when the geometry does not depend on every batch axis
        return (np.broadcast_to(J11, batch), np.broadcast_to(J12, batch), np.broadcast_to(J22, batch))
    return J11, J12, J22


def unit_arrays(dx: np.ndarray, dy: np.ndarray, r: np.ndarray, noise: NoiseModel, variance_term: bool):
    """Per-sensor ``(u_x, u_y, w = 1/sigma^2 [1/m^2], c = d ln sigma^2/dr [1/m] or None)``, arrays ``(M, ...)``.

    From sensor-first arrays ``(M, ...)``: offsets ``dx, dy`` [m] between emitter and sensor (either
    sign: J is even in them), which are overwritten by the unit vector, and ranges ``r`` [m]. Split
    from :func:`fim_units` so that the planner can compute them once per horizon waypoint and
    reuse them across candidates.
    """
    ux = np.divide(dx, r, out=dx)
    uy = np.divide(dy, r, out=dy)
    w = noise.variance(r)
    w = np.divide(1.0, w, out=w if w.dtype == np.float64 and w.shape == r.shape else None)
    c = noise.dlog_variance(r) if variance_term else None
    return ux, uy, w, c


def fim_units(ux: np.ndarray, uy: np.ndarray, w: np.ndarray, c: np.ndarray | None):
    """``(J11, J12, J22)`` [1/m^2], arrays ``(...)``, from the sensor-first arrays ``(M, ...)`` of
    :func:`unit_arrays` (``w`` is overwritten); the formulas of :func:`fim_sums`."""
    p = w / w.sum(axis=0)
    cx = ux - (p * ux).sum(axis=0)
    cy = uy - (p * uy).sum(axis=0)
    wcx = w * cx
    wcy = np.multiply(w, cy, out=w)
    J11 = (wcx * cx).sum(axis=0)
    J12 = np.multiply(wcx, cy, out=wcx).sum(axis=0)
    J22 = np.multiply(wcy, cy, out=wcy).sum(axis=0)
    if c is not None:
        gx = np.multiply(c, ux, out=cx)
        gy = np.multiply(c, uy, out=cy)
        bx = (p * gx).sum(axis=0)
        by = (p * gy).sum(axis=0)
        q = np.multiply(p, -2.0, out=p)
        q += 1.0
        qgx = q * gx
        qgy = np.multiply(q, gy, out=q)
        J11 += 0.5 * ((qgx * gx).sum(axis=0) + bx * bx)
        J12 += 0.5 * (np.multiply(qgx, gy, out=qgx).sum(axis=0) + bx * by)
        J22 += 0.5 * (np.multiply(qgy, gy, out=qgy).sum(axis=0) + by * by)
    return J11, J12, J22


def _fim_components(
    s: np.ndarray, e: np.ndarray, noise: NoiseModel, variance_term: bool
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return (J11, J12, J22) of the broadcast batch shape. Inputs already validated."""
    if s.ndim == 2 and e.ndim == 1:
        return fim_one(s, e, noise, variance_term)  # type: ignore[return-value]
    return fim_batched(s, e, noise, variance_term)


def _pack(a11: np.ndarray, a12: np.ndarray, a22: np.ndarray) -> np.ndarray:
    out = np.empty(np.shape(a11) + (2, 2))
    out[..., 0, 0] = a11
    out[..., 0, 1] = a12
    out[..., 1, 0] = a12
    out[..., 1, 1] = a22
    return out


def _validated(sensors: object, emitter: object, noise: object, ref: object) -> tuple[np.ndarray, np.ndarray]:
    s, e = validate_geometry(sensors, emitter, check_coincident=False)
    check_noise(noise)
    as_index(ref, "ref", s.shape[-2])
    return s, e


def fim(sensors: object, emitter: object, noise: NoiseModel, *, ref: int = 0, variance_term: bool = True) -> np.ndarray:
    """Fisher information matrix of the emitter position, J1 + J2 [1/m^2] (eq 8-14, corrected).

    Exact for any geometry and either noise model. The result does not depend on
    ``ref`` (Theorem 1); the argument is validated and accepted so that callers
    can state the reference they measure with.

    Parameters
    ----------
    sensors : array (..., M, 2)
        Sensor positions [m], M >= 3.
    emitter : array (..., 2)
        Emitter position [m]. Batch shapes broadcast against those of ``sensors``.
    noise : NoiseModel
        ``ConstantNoise`` or ``DistanceDependentNoise`` (or any model with the protocol).
    ref : int
        Reference sensor, in ``[0, M)``.
    variance_term : bool
        Include J2, the information in the range dependence of the variance.
        ``False`` gives J1 alone.

    Returns
    -------
    ndarray, shape (..., 2, 2)
    """
    s, e = _validated(sensors, emitter, noise, ref)
    return _pack(*_fim_components(s, e, noise, bool(variance_term)))


def _is_singular(J11, J12, J22):
    """True where ``det J <= SINGULAR_RTOL * tr(J)^2`` (also for any non-positive det)."""
    tr = J11 + J22
    return ~(J11 * J22 - J12 * J12 > SINGULAR_RTOL * tr * tr)


def inverse_2x2(J11, J12, J22):
    """``(C11, C12, C22)`` of the inverse of symmetric 2x2 matrices given by components (floats or arrays).

    Singular where ``det J <= SINGULAR_RTOL (tr J)^2``: there ``+inf`` on the diagonal and 0 off it.
    """
    if type(J11) is float:
        tr = J11 + J22
        if not J11 * J22 - J12 * J12 > SINGULAR_RTOL * tr * tr:
            return math.inf, 0.0, math.inf
        det = J11 * J22 - J12 * J12
        return J22 / det, -J12 / det, J11 / det
    singular = _is_singular(J11, J12, J22)
    det = np.where(singular, 1.0, J11 * J22 - J12 * J12)
    return (
        np.where(singular, np.inf, J22 / det),
        np.where(singular, 0.0, -J12 / det),
        np.where(singular, np.inf, J11 / det),
    )


def crlb(
    sensors: object, emitter: object, noise: NoiseModel, *, ref: int = 0, variance_term: bool = True
) -> np.ndarray:
    """Cramér-Rao bound ``J^-1`` [m^2], shape (..., 2, 2) (eq 7).

    A singular FIM (see :data:`SINGULAR_RTOL`), e.g. an emitter between collinear
    sensors under constant noise, gives ``+inf`` on the diagonal and 0 off it:
    the bound is infinite, never NaN. An emitter on the sensors' line beyond them
    (every unit vector equal) under constant noise has J = 0 up to rounding, which the
    relative test cannot always tell from a small J: the bound then comes out huge
    (~1e34 m^2) but finite.
    """
    s, e = _validated(sensors, emitter, noise, ref)
    return _pack(*inverse_2x2(*_fim_components(s, e, noise, bool(variance_term))))


def crlb_trace(
    sensors: object, emitter: object, noise: NoiseModel, *, ref: int = 0, variance_term: bool = True
) -> np.ndarray:
    """``tr J^-1`` [m^2], the mean-square-error bound, shape ``(...)``; ``+inf`` where J is singular."""
    s, e = _validated(sensors, emitter, noise, ref)
    i11, _, i22 = inverse_2x2(*_fim_components(s, e, noise, bool(variance_term)))
    return np.asarray(i11 + i22)


def as_sym2(x: object, name: str) -> np.ndarray:
    try:
        a = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a real array of 2x2 matrices, shape (..., 2, 2); got {x!r}") from exc
    if a.ndim < 2 or a.shape[-2:] != (2, 2):
        raise ValueError(f"{name} must have shape (..., 2, 2); got shape {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"{name} must be finite; got a non-finite entry")
    scale = np.abs(a).max(axis=(-2, -1))
    if not (np.abs(a[..., 0, 1] - a[..., 1, 0]) <= 1e-9 * scale).all():
        raise ValueError(f"{name} must be symmetric; got off-diagonals {a[..., 0, 1]!r} and {a[..., 1, 0]!r}")
    return a


def posterior_covariance(P_prior: object, J: object) -> np.ndarray:
    """Posterior covariance ``(P^-1 + J)^-1`` [m^2] of eq (43), shape (..., 2, 2).

    Computed as ``(I + P J)^-1 P``, which needs no inverse of ``P`` or ``J`` and
    so stays exact when ``J`` is singular.

    Parameters
    ----------
    P_prior : array (..., 2, 2)
        Predicted covariance P_{k+1|k}, symmetric positive definite.
    J : array (..., 2, 2)
        Fisher information of the next measurement, symmetric positive semidefinite.
    """
    P = as_sym2(P_prior, "P_prior")
    Jm = as_sym2(J, "J")
    if not ((P[..., 0, 0] > 0) & (P[..., 0, 0] * P[..., 1, 1] - P[..., 0, 1] ** 2 > 0)).all():
        raise ValueError("P_prior must be positive definite (p11 > 0 and det P > 0)")
    if not ((Jm[..., 0, 0] >= 0) & (Jm[..., 1, 1] >= 0)).all():
        raise ValueError("J must be positive semidefinite (non-negative diagonal)")
    A = np.eye(2) + P @ Jm
    a11, a12, a21, a22 = A[..., 0, 0], A[..., 0, 1], A[..., 1, 0], A[..., 1, 1]
    det = a11 * a22 - a12 * a21
    inv = np.stack([np.stack([a22, -a12], -1), np.stack([-a21, a11], -1)], -2) / det[..., None, None]
    post = inv @ P
    return 0.5 * (post + np.swapaxes(post, -1, -2))
