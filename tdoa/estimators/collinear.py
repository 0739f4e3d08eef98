"""Collinear sensors (any M): the closed-form fix on the sensors' line and its mirror image.

The layout is symmetric about its line, so the emitter and its mirror image give identical TDOAs.
Along-line coordinate and ``rho = r_ref`` follow from (CH1) of :mod:`tdoa.estimators.closed_form` in
line coordinates; the offset from the line is ``+-sqrt(rho^2 - a^2)``: AMBIGUOUS, or
ILL_CONDITIONED when the emitter is on the line (J singular) or on a baseline extension (the
system is singular).
"""

from __future__ import annotations

import math

import numpy as np

from .problem import SINGULAR_PIVOT, line_frame, pick
from .result import Status

__all__ = ["line_solution"]


def _wls(A, hv, w, wtot):
    """Minimise ``(A theta - h)^T Sigma^-1 (A theta - h)``, ``Sigma^-1 = diag(w) - w w^T / wtot``; None if singular."""
    wa = A * w[:, None]
    g = wa.sum(axis=0)
    N = A.T @ wa - np.outer(g, g) / wtot
    rhs = wa.T @ hv - g * float(w @ hv) / wtot
    if not np.linalg.det(N) > SINGULAR_PIVOT * float(np.prod(np.diag(N))):
        return None
    return np.linalg.solve(N, rhs)


def line_solution(z, s, noise, ref, hint):
    """Collinear sensors: (position, status, candidates, detail) from (CH1) in line coordinates."""
    _, d, n = line_frame(s)
    t = np.delete((s - s[ref]) @ d, ref)  # along-line coordinates of the other sensors, from s_ref
    A = np.stack([t, z], axis=1)
    hv = 0.5 * (t * t - z * z)
    M = s.shape[0]
    theta = _wls(A, hv, np.ones(M - 1), float(M))
    if theta is not None:  # once more with the weights (B Sigma B)^-1 at the first fix (mirror-invariant)
        guess = s[ref] + theta[0] * d + math.sqrt(max(theta[1] ** 2 - theta[0] ** 2, 0.0)) * n
        r = np.maximum(np.hypot(*(guess - s).T), 1e-9 * float(np.abs(t).max()))
        w = 1.0 / np.asarray(noise.variance(r), dtype=np.float64)
        rj = np.delete(r, ref)
        theta = _wls(A / rj[:, None], hv / rj, np.delete(w, ref), float(w.sum()))
    if theta is None:
        detail = "collinear sensors, emitter on a baseline extension: its range is unidentifiable"
        return None, Status.ILL_CONDITIONED, None, detail
    a, rho = float(theta[0]), float(theta[1])
    b2 = rho * rho - a * a
    foot = s[ref] + a * d
    if not b2 > (1e-6 * rho) ** 2:
        return foot, Status.ILL_CONDITIONED, foot[None, :], "collinear sensors, emitter on their line"
    b = math.sqrt(b2)
    cands = np.stack([foot + b * n, foot - b * n])
    return cands[pick(cands, hint)], Status.AMBIGUOUS, cands, "collinear sensors: mirror image fits equally"
