r"""Equal-range closed forms (paper eq 27-31, 35, 45-48, corrected).

All sensors at the same range ``r > r0`` from the emitter, so every TOA variance
is ``sigma^2 = beta r^2``. With ``u_i = (cos theta_i, sin theta_i)`` (bearings
theta_i of the emitter seen from the sensors):

* ``J1 = 1/(beta r^2) [sum u u^T - (1/M)(sum u)(sum u)^T]``                   (eq 27, corrected)
* ``J2 = (2/r^2) [(M-2)/M sum u u^T + (1/M^2)(sum u)(sum u)^T]``              (eq 28, corrected)
* ``J = eta1 sum u u^T - eta2 (sum u)(sum u)^T``, with
  ``eta1 = (1/r^2)(1/beta + 2(M-2)/M)`` and ``eta2 = (1/r^2)(1/(M beta) - 2/M^2)``  (eq 29, corrected)
* ``tr J = M eta1 - eta2 |sum u|^2`` (eq 35) and, when ``eta2 >= 0`` (``beta <= M/2``),
  ``tr J^-1 >= 4 / tr J >= 4 / (M eta1)``, with equality iff ``sum u = 0`` and
  ``sum e^{2 i theta} = 0`` (eq 30-31), e.g. a uniform angular array, while ``beta < M/2``; at ``beta = M/2``
  ``eta2 = 0`` and ``sum e^{2 i theta} = 0`` alone suffices.

The forms as the paper prints them are in :mod:`tdoa.printed`.
"""

from __future__ import annotations

import numpy as np

from ._validate import as_positive
from .fim import as_sym2

__all__ = [
    "double_angle_reach",
    "eq46_residuals",
    "eq48_targets",
    "equal_range_eta",
    "equal_range_fim",
    "equal_range_j1",
    "equal_range_j2",
    "equal_range_min_crlb_trace",
    "equal_range_trace_fim",
    "posterior_trace_bound",
]


def as_bearings(theta: object) -> np.ndarray:
    """Validate bearings ``theta`` [rad] of shape ``(..., M)``, M >= 3, and return them as float64."""
    try:
        t = np.asarray(theta, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"theta must be a real array of bearings [rad], shape (..., M); got {theta!r}") from exc
    if t.ndim == 0 or t.shape[-1] < 3:
        raise ValueError(f"theta must have shape (..., M) with M >= 3 bearings; got shape {t.shape}")
    if not np.isfinite(t).all():
        raise ValueError("theta must be finite")
    return t


def outer_sums(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(sum u u^T, (sum u)(sum u)^T), each (..., 2, 2)."""
    u = np.stack([np.cos(theta), np.sin(theta)], axis=-1)
    su = u.sum(axis=-2)
    return np.swapaxes(u, -1, -2) @ u, su[..., :, None] * su[..., None, :]


def check_M(M: object) -> int:
    """Validate a swarm size: an integer M >= 3."""
    if isinstance(M, bool) or not isinstance(M, (int, np.integer)) or M < 3:
        raise ValueError(f"M must be an integer >= 3; got {M!r}")
    return int(M)


def equal_range_eta(M: int, r: float, beta: float, *, variance_term: bool = True) -> tuple[float, float]:
    """Corrected (eta1, eta2) of eq (29) [1/m^2]; ``variance_term=False`` gives J1 alone.

    J1 alone: ``eta1 = 1/(beta r^2)``, ``eta2 = 1/(M beta r^2)``.
    """
    M = check_M(M)
    r = as_positive(r, "r", " m")
    beta = as_positive(beta, "beta")
    eta1 = 1.0 / beta
    eta2 = 1.0 / (M * beta)
    if variance_term:
        eta1 += 2.0 * (M - 2) / M
        eta2 -= 2.0 / M**2
    return eta1 / r**2, eta2 / r**2


def equal_range_j1(theta: object, r: float, beta: float) -> np.ndarray:
    """Corrected eq (27): J1 at equal ranges, shape (..., 2, 2) [1/m^2]."""
    t = as_bearings(theta)
    r = as_positive(r, "r", " m")
    beta = as_positive(beta, "beta")
    uu, ss = outer_sums(t)
    return (uu - ss / t.shape[-1]) / (beta * r**2)


def equal_range_j2(theta: object, r: float) -> np.ndarray:
    """Corrected eq (28): J2 at equal ranges ``r > r0``, shape (..., 2, 2) [1/m^2]."""
    t = as_bearings(theta)
    r = as_positive(r, "r", " m")
    M = t.shape[-1]
    uu, ss = outer_sums(t)
    return (2.0 / r**2) * ((M - 2) / M * uu + ss / M**2)


def equal_range_fim(theta: object, r: float, beta: float, *, variance_term: bool = True) -> np.ndarray:
    """Corrected eq (29): ``J = eta1 sum u u^T - eta2 (sum u)(sum u)^T``, shape (..., 2, 2)."""
    t = as_bearings(theta)
    eta1, eta2 = equal_range_eta(t.shape[-1], r, beta, variance_term=variance_term)
    uu, ss = outer_sums(t)
    return eta1 * uu - eta2 * ss


def equal_range_trace_fim(theta: object, r: float, beta: float, *, variance_term: bool = True) -> np.ndarray:
    """Corrected eq (35): ``tr J = M eta1 - eta2 |sum u|^2``, shape (...)."""
    t = as_bearings(theta)
    M = t.shape[-1]
    eta1, eta2 = equal_range_eta(M, r, beta, variance_term=variance_term)
    return M * eta1 - eta2 * (np.cos(t).sum(-1) ** 2 + np.sin(t).sum(-1) ** 2)


def equal_range_min_crlb_trace(M: int, r: float, beta: float, *, variance_term: bool = True) -> float:
    """Corrected eq (30): ``min over angles of tr J^-1 = 4 / (M eta1)`` [m^2], attained by a UAA.

    Valid only while ``eta2 >= 0``, i.e. ``beta <= M/2`` with J2 (``beta`` any with
    J1 alone); above it clustered bearings carry more information and the bound
    does not hold.
    """
    M = check_M(M)
    eta1, eta2 = equal_range_eta(M, r, beta, variance_term=variance_term)
    if eta2 < 0.0:
        raise ValueError(
            f"beta must be <= M/2 = {M / 2} for the equal-range bound 4/(M eta1) to hold "
            f"(eta2 >= 0); got beta = {beta!r}"
        )
    return 4.0 / (M * eta1)


def posterior_trace_bound(P_prior: object, J: object) -> np.ndarray:
    """Eq (45): ``tr (P^-1 + J)^-1 >= 4 / tr(P^-1 + J)``; returns the right-hand side, shape (...)."""
    P = as_sym2(P_prior, "P_prior")
    Jm = as_sym2(J, "J")
    det = P[..., 0, 0] * P[..., 1, 1] - P[..., 0, 1] ** 2
    if not (det > 0).all():
        raise ValueError("P_prior must be positive definite (det P > 0)")
    tr_pinv = (P[..., 0, 0] + P[..., 1, 1]) / det
    return 4.0 / (tr_pinv + Jm[..., 0, 0] + Jm[..., 1, 1])


def eq46_residuals(P_prior: object, J: object) -> tuple[np.ndarray, np.ndarray]:
    """Corrected eq (46): residuals of the equality conditions of eq (45).

    Equality holds iff ``P^-1 + J`` is a multiple of I, i.e. both
    ``J11 - J22 - (p11 - p22)/det P`` and ``J12 - p12/det P`` vanish.
    """
    P = as_sym2(P_prior, "P_prior")
    Jm = as_sym2(J, "J")
    det = P[..., 0, 0] * P[..., 1, 1] - P[..., 0, 1] ** 2
    first = Jm[..., 0, 0] - Jm[..., 1, 1] - (P[..., 0, 0] - P[..., 1, 1]) / det
    second = Jm[..., 0, 1] - P[..., 0, 1] / det
    return first, second


def double_angle_reach(M: int) -> float:
    """The largest ``|sum_i e^{2i theta_i}|`` of M bearings with ``sum_i e^{i theta_i} = 0`` (an equal-range layout
    with ``s = 0``, eq 34): how far the targets of eq (48) can lie from 0.

    Even M: M (half the UAVs on one bearing, half on the opposite one). Odd M = 2m + 1: M (M - 3) / (M - 1), reached
    by m UAVs at phi, m at pi - phi and one at -pi/2 with sin phi = 1/(2m), so 0 for M = 3 (only the equilateral
    triangle has ``sum u = 0``). An odd number of bearings cannot all lie on one line through the centre with their
    unit vectors cancelling, so odd M falls short of M; that this layout is the largest is checked numerically
    (``tests/theorems/test_theorem4_posterior_bound.py``), not proved here.
    """
    M = check_M(M)
    return float(M) if M % 2 == 0 else M * (M - 3) / (M - 1)


def eq48_targets(P_prior: object, M: int, r: float, beta: float) -> tuple[float, float, bool]:
    """Corrected eq (48): the angle sums that make an equal-range swarm meet eq (45) with equality.

    With ``sum cos theta = sum sin theta = 0`` the optimum needs
    ``sum cos 2theta = (p11 - p22)/(eta1 det P)`` and ``sum sin 2theta = 2 p12/(eta1 det P)``.

    Returns
    -------
    (c, s, feasible)
        The two targets and whether some layout meets them: ``|c + i s|`` at most
        :func:`double_angle_reach` (M for even M, M (M - 3)/(M - 1) for odd M), so for M = 3
        only ``c = s = 0`` (P a multiple of I), since ``sum u = 0`` forces an equilateral layout.
    """
    P = as_sym2(P_prior, "P_prior")
    if P.shape != (2, 2):
        raise ValueError(f"P_prior must be one 2x2 matrix; got shape {P.shape}")
    M = check_M(M)
    eta1, _ = equal_range_eta(M, r, beta)
    det = P[0, 0] * P[1, 1] - P[0, 1] ** 2
    if not det > 0:
        raise ValueError("P_prior must be positive definite (det P > 0)")
    c = (P[0, 0] - P[1, 1]) / (eta1 * det)
    s = 2.0 * P[0, 1] / (eta1 * det)
    feasible = bool(np.hypot(c, s) <= double_angle_reach(M) + 1e-9)  # M = 3: the reach is 0, so c = s = 0
    return float(c), float(s), feasible
