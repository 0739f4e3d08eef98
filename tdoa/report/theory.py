"""Closed-form numbers quoted in the theorem rows, evaluated by the engine at build time.

These are deterministic evaluations of :mod:`tdoa.fim` and :mod:`tdoa.equal_range` at the
paper's geometries (no simulation); the theorem verdicts themselves come from MATH.md and the
tests in ``tests/theorems/`` (each row links its test file). A failure here is reported in the
row instead of stopping the build.
"""

from __future__ import annotations

import numpy as np

from ..equal_range import equal_range_min_crlb_trace, posterior_trace_bound
from ..fim import crlb_trace, fim, posterior_covariance
from ..geometry import uaa
from ..measurement import difference_matrix
from ..noise import DistanceDependentNoise, paper_noise
from ..paper import TABLE1_EMITTER, TABLE1_UAV_START
from ..printed import printed_eq30_bound
from .fmt import num

__all__ = ["theorem_numbers"]


def _slepian_bangs(sensors: np.ndarray, emitter: np.ndarray, noise, ref: int) -> np.ndarray:
    """J = ∂μᵀ Σ⁻¹ ∂μ + ½ tr(Σ⁻¹ ∂Σ Σ⁻¹ ∂Σ) built explicitly from the difference matrix T of ``ref`` (eq 9–14)."""
    d = emitter - sensors
    r = np.hypot(d[:, 0], d[:, 1])
    U = d / r[:, None]
    T = difference_matrix(len(sensors), ref)
    var = np.asarray(noise.variance(r), dtype=float)
    slope = noise.dlog_variance(r)
    dvar = (np.zeros_like(r) if slope is None else var * np.asarray(slope, dtype=float))[:, None] * U  # ∂σ_i²/∂x
    S_inv = np.linalg.inv(T @ np.diag(var) @ T.T)
    G = T @ U
    dS = [T @ np.diag(dvar[:, k]) @ T.T for k in range(2)]
    J2 = np.array([[0.5 * np.trace(S_inv @ dS[a] @ S_inv @ dS[b]) for b in range(2)] for a in range(2)])
    return G.T @ S_inv @ G + J2


def _t1() -> str:
    noise = paper_noise()
    traces = np.array(
        [np.trace(np.linalg.inv(_slepian_bangs(TABLE1_UAV_START, TABLE1_EMITTER, noise, k))) for k in range(4)]
    )
    engine = float(crlb_trace(TABLE1_UAV_START, TABLE1_EMITTER, noise))
    rel = float(np.ptp(traces) / traces.mean())
    return (
        f"Table 1 start, J1 + J2 built from T for reference UAV1…UAV4: tr CRLB = {num(traces[0], 6)} m², max rel. "
        f"diff over references {rel:.1e}; the engine's reference-free closed form gives {num(engine, 6)} m²"
    )


def _move_uav4(r: float) -> np.ndarray:
    s = TABLE1_UAV_START.copy()
    s[3] = r * s[3] / np.linalg.norm(s[3])
    return s


def _t2() -> str:
    noise = paper_noise()
    far, near = (float(crlb_trace(_move_uav4(r), TABLE1_EMITTER, noise)) for r in (3060.0, 1000.0 * (1 + 1e-9)))
    far1, near1 = (
        float(crlb_trace(_move_uav4(r), TABLE1_EMITTER, noise, variance_term=False))
        for r in (3060.0, 1000.0 * (1 + 1e-9))
    )
    return (
        f"UAV4 flown alone (fixed bearing) from 3060 m to r0: tr CRLB(J1+J2) {num(far, 4)} → {num(near, 4)} m² "
        f"({100 * (near / far - 1):+.0f}%); J1 only {num(far1, 4)} → {num(near1, 4)} m² "
        f"({100 * (near1 / far1 - 1):+.0f}%)"
    )


def _t3() -> str:
    noise = DistanceDependentNoise.from_sigma0(10.0, 1000.0)  # beta = 1e-4
    r = 2000.0
    got = float(crlb_trace(uaa(4, r), np.zeros(2), noise))
    bound = equal_range_min_crlb_trace(4, r, noise.beta)
    printed = printed_eq30_bound(4, r, noise.beta)
    return (
        f"UAA, M = 4, r = 2 km, β = 1e-4: tr CRLB = {got:.6f} m² = corrected bound 4/(Mη1) = {bound:.6f} m²; "
        f"printed bound η1/4 = {num(printed, 4)} m²"
    )


def _t4() -> str:
    noise = paper_noise()
    P = np.array([[4.0e4, 1.0e4], [1.0e4, 2.0e4]])
    J = fim(TABLE1_UAV_START, TABLE1_EMITTER, noise)
    post = float(np.trace(posterior_covariance(P, J)))
    bound = float(posterior_trace_bound(P, J))
    Pi = 400.0 * np.eye(2)
    Ju = fim(uaa(4, 2000.0), np.zeros(2), noise)
    post_eq, bound_eq = float(np.trace(posterior_covariance(Pi, Ju))), float(posterior_trace_bound(Pi, Ju))
    return (
        f"Table 1 start, P = [[4e4, 1e4], [1e4, 2e4]] m²: tr P+ = {post:.5g} ≥ bound {bound:.5g} m²; "
        f"UAA at 2 km with P = 400 I (P⁻¹ + J ∝ I): tr P+ = {post_eq:.6g} = bound {bound_eq:.6g} m²"
    )


def theorem_numbers() -> dict[str, str]:
    """``{"T1": text, ..., "T4": text}``; an evaluation error becomes its own message."""
    out = {}
    for key, fn in (("T1", _t1), ("T2", _t2), ("T3", _t3), ("T4", _t4)):
        try:
            out[key] = fn()
        except Exception as exc:  # a broken engine function must not stop the report
            out[key] = f"not evaluated ({type(exc).__name__}: {exc})"
    return out
