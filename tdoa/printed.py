r"""The paper's closed forms exactly as printed (eq 27-30, 35, 46, 48), kept for comparison.

These are wrong; they exist so that the tests and the report can show where and
by how much. Use :mod:`tdoa.equal_range` for the corrected forms. Notation as in
:mod:`tdoa.equal_range`: equal ranges ``r``, ``sigma^2 = beta r^2``, bearings theta.
"""

from __future__ import annotations

import numpy as np

from .equal_range import as_bearings, check_M, outer_sums
from .fim import as_sym2

__all__ = [
    "printed_eq27_j1",
    "printed_eq28_j2",
    "printed_eq29_eta",
    "printed_eq29_fim",
    "printed_eq30_bound",
    "printed_eq35_trace_fim",
    "printed_eq46_residuals",
    "printed_eq48_targets",
]


def printed_eq27_j1(theta: object, r: float, beta: float) -> np.ndarray:
    """Eq (27) as printed: prefactor ``r^2/beta`` (correct: ``1/(beta r^2)``)."""
    t = as_bearings(theta)
    uu, ss = outer_sums(t)
    return (r**2 / beta) * (uu - ss / t.shape[-1])


def printed_eq28_j2(theta: object) -> np.ndarray:
    """Eq (28) as printed (no ``1/r^2``; diagonal coefficients wrong, off-diagonal right up to ``1/r^2``)."""
    t = as_bearings(theta)
    M = t.shape[-1]
    c, s = np.cos(t), np.sin(t)
    a = (2.0 * (M - 1) ** 2 - 4.0) / M**2
    j11 = a * (c**2).sum(-1) + 4.0 / M**2 * c.sum(-1) ** 2
    j22 = a * (s**2).sum(-1) + 4.0 / M**2 * s.sum(-1) ** 2
    iu, ju = np.triu_indices(M, k=1)
    pair = np.sin(t[..., iu] + t[..., ju]).sum(-1)
    j12 = (M - 1) ** 2 / M**2 * np.sin(2.0 * t).sum(-1) + 2.0 / M**2 * pair
    return np.stack([np.stack([j11, j12], -1), np.stack([j12, j22], -1)], -2)


def printed_eq29_eta(M: int, r: float, beta: float) -> tuple[float, float]:
    """Eq (29) as printed: ``eta1 = (2(M-1)^2 - 2)/M^2 + r^2/beta``, ``eta2 = r^2/(M beta) - 2/M^2``."""
    M = check_M(M)
    return (2.0 * (M - 1) ** 2 - 2.0) / M**2 + r**2 / beta, r**2 / (M * beta) - 2.0 / M**2


def printed_eq29_fim(theta: object, r: float, beta: float) -> np.ndarray:
    """Eq (29) as printed, with the printed eta1, eta2."""
    t = as_bearings(theta)
    eta1, eta2 = printed_eq29_eta(t.shape[-1], r, beta)
    uu, ss = outer_sums(t)
    return eta1 * uu - eta2 * ss


def printed_eq30_bound(M: int, r: float, beta: float) -> float:
    """Eq (30) as printed: ``tr J^-1 >= eta1 / 4`` (printed eta1; correct: ``4/(M eta1)``)."""
    eta1, _ = printed_eq29_eta(M, r, beta)
    return eta1 / 4.0


def printed_eq35_trace_fim(theta: object, r: float, beta: float) -> np.ndarray:
    """Eq (35) as printed: ``tr J = eta1 - eta2 |sum u|^2`` (factor M missing on eta1)."""
    t = as_bearings(theta)
    eta1, eta2 = printed_eq29_eta(t.shape[-1], r, beta)
    return eta1 - eta2 * (np.cos(t).sum(-1) ** 2 + np.sin(t).sum(-1) ** 2)


def printed_eq46_residuals(P_prior: object, J: object) -> tuple[np.ndarray, np.ndarray]:
    """Eq (46) as printed: ``J11 - J22 = (p11 - p22)/det P`` and ``J11 = 2 p12/det P``."""
    P = as_sym2(P_prior, "P_prior")
    Jm = as_sym2(J, "J")
    det = P[..., 0, 0] * P[..., 1, 1] - P[..., 0, 1] ** 2
    return (
        Jm[..., 0, 0] - Jm[..., 1, 1] - (P[..., 0, 0] - P[..., 1, 1]) / det,
        Jm[..., 0, 0] - 2.0 * P[..., 0, 1] / det,
    )


def printed_eq48_targets(P_prior: object, eta1: float) -> tuple[float, float]:
    """Eq (48) as printed: ``sum cos 2theta = (p11-p22)/(eta1 det P)``, ``sum sin 2theta = p12/(eta1 det P)``."""
    P = as_sym2(P_prior, "P_prior")
    det = P[0, 0] * P[1, 1] - P[0, 1] ** 2
    return float((P[0, 0] - P[1, 1]) / (eta1 * det)), float(P[0, 1] / (eta1 * det))
