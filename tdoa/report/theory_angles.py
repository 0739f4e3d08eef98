"""Theorem rows on angles at equal range: Theorem 3 (angle rule), eq (37) / Figure 2 and Figure 1.

Same contract as :mod:`tdoa.report.theory` (which re-exports these names): ``*_evidence()``
evaluates the engine (cached, deterministic), ``*_verdict(numbers)`` applies the row's rule.
"""

from __future__ import annotations

import functools

import numpy as np

from ..equal_range import equal_range_min_crlb_trace
from ..fim import crlb_trace, fim
from ..geometry import uaa
from ..noise import DistanceDependentNoise
from ..printed import printed_eq30_bound
from ..static_geometry import equal_range_sensors, numeric_optimum
from .evidence import NOISE_EQ, R_EQ, TOL, Evidence
from .fmt import num

__all__ = [
    "eq37_evidence",
    "eq37_verdict",
    "fig1_surface",
    "figure1_evidence",
    "figure1_verdict",
    "grid_maxima",
    "theorem3_evidence",
    "theorem3_verdict",
]


# --- Theorem 3 and eq (37) ------------------------------------------------------------------


def _noise_beta(beta: float) -> DistanceDependentNoise:
    return DistanceDependentNoise.from_sigma0(np.sqrt(beta) * 1000.0, 1000.0)


@functools.cache
def theorem3_evidence() -> Evidence:
    """UAA against the corrected and printed bounds and random layouts; the picture above β = M/2."""
    rng = np.random.default_rng(3)
    gap, worst, printed_ratio = 0.0, np.inf, []
    for M in (3, 4, 5, 6):
        for vt in (True, False):
            t_uaa = float(crlb_trace(uaa(M, R_EQ), np.zeros(2), NOISE_EQ, variance_term=vt))
            bound = equal_range_min_crlb_trace(M, R_EQ, NOISE_EQ.beta, variance_term=vt)
            gap = max(gap, abs(t_uaa / bound - 1))
            theta = rng.uniform(0, 2 * np.pi, (20_000, M))
            t_rand = crlb_trace(equal_range_sensors(theta, R_EQ), np.zeros(2), NOISE_EQ, variance_term=vt)
            worst = min(worst, float(t_rand.min()) / t_uaa)
            if vt:
                printed_ratio.append(printed_eq30_bound(M, R_EQ, NOISE_EQ.beta) / t_uaa)
    high = _noise_beta(1.1 * 4 / 2)  # beta = 2.2 > M/2 for M = 4
    above = {}
    for vt in (True, False):
        t_uaa = float(crlb_trace(uaa(4, R_EQ), np.zeros(2), high, variance_term=vt))
        best, _ = numeric_optimum(4, R_EQ, high, rng=np.random.default_rng(4), n_starts=6, variance_term=vt)
        above[vt] = best / t_uaa
    n = {
        "bound_gap": gap,
        "random_min_ratio": worst,
        "printed_ratio": float(max(printed_ratio, key=lambda v: abs(np.log(v)))),
        "above_ratio": above[True],
        "above_ratio_j1": above[False],
    }
    t4 = float(crlb_trace(uaa(4, R_EQ), np.zeros(2), NOISE_EQ))
    text = (
        f"UAA, M = 4, r = 2 km, β = 1e-4: tr CRLB = {t4:.6f} m² = 4/(Mη1) (largest gap over M = 3…6, with and "
        f"without J2: {gap:.1e}); best of 20 000 random layouts per case / UAA = {worst:.6f}; printed bound η1/4 "
        f"/ UAA up to {num(n['printed_ratio'], 3)}. Above β = M/2 (M = 4, β = 2.2): best layout found / UAA = "
        f"{above[True]:.3f} with J1 + J2 (the UAA is no longer optimal), {above[False]:.6f} with J1 alone"
    )
    return Evidence(n, text)


def theorem3_verdict(n: dict[str, float]) -> str:
    if n["random_min_ratio"] < 1 - TOL:
        return "false"
    if n["bound_gap"] > TOL:
        return "differs"
    return "holds" if abs(n["printed_ratio"] - 1) <= TOL else "holds with correction"


def _is_uaa(theta: np.ndarray, M: int, tol: float = 1e-4) -> bool:
    t = np.sort(np.mod(theta, 2 * np.pi))
    return bool(np.allclose(np.diff(t, append=t[0] + 2 * np.pi), 2 * np.pi / M, atol=tol))


@functools.cache
def eq37_evidence() -> Evidence:
    """θ0 and centre invariance of the UAA, uniqueness for M = 4, 5 (local optima), the M = 6 tie."""
    ref = float(crlb_trace(uaa(4, R_EQ), np.zeros(2), NOISE_EQ))
    centre = np.array([350.0, -1200.0])
    shift = max(
        abs(float(crlb_trace(uaa(4, R_EQ, theta0=t0, center=centre), centre, NOISE_EQ)) / ref - 1)
        for t0 in (0.0, 0.3, 1.234, -2.5, 5.9)
    )
    non_uaa = 0
    reached = 0
    for M in (4, 5):
        t_uaa = float(crlb_trace(uaa(M, R_EQ), np.zeros(2), NOISE_EQ))
        for s in range(6):
            value, theta = numeric_optimum(M, R_EQ, NOISE_EQ, rng=np.random.default_rng(100 + 10 * M + s), n_starts=1)
            if value <= t_uaa * (1 + 1e-8):
                reached += 1
                non_uaa += not _is_uaa(theta, M)
    tri = 2 * np.pi * np.arange(3) / 3
    t6 = float(crlb_trace(uaa(6, R_EQ), np.zeros(2), NOISE_EQ))
    theta6 = np.concatenate([tri, tri + 0.5])
    tie = float(crlb_trace(equal_range_sensors(theta6, R_EQ), np.zeros(2), NOISE_EQ)) / t6 - 1
    n = {"theta0_gap": shift, "non_uaa_optima": float(non_uaa), "optima": float(reached), "m6_tie_gap": abs(tie)}
    text = (
        f"UAA tr CRLB over θ0 ∈ {{0, 0.3, 1.234, −2.5, 5.9}} and a shifted centre: largest relative change "
        f"{shift:.1e}; M = 4, 5: {reached} of 12 local searches reach the optimum, {non_uaa} of them not a UAA; "
        f"M = 6: two interleaved triangles (offset 0.5 rad) / UAA − 1 = {tie:.1e}"
    )
    return Evidence(n, text)


def eq37_verdict(n: dict[str, float]) -> str:
    if n["non_uaa_optima"] > 0:
        return "false"
    if n["theta0_gap"] <= TOL and n["optima"] > 0 and n["m6_tie_gap"] <= TOL:
        return "holds with correction"
    return "differs"


# --- Figure 1 -------------------------------------------------------------------------------


def fig1_surface(convention: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Tr J (J1 + J2) of three sensors at range 2 km, β = 1e-4, on a 1° grid; NaN where A + B > 360°.

    ``convention`` is ``"theta3-theta2"`` (bearings 0, A, A + B) or ``"theta3-theta1"``
    (as printed: bearings 0, A, B). Returns ``(A_deg, B_deg, trace)``, trace[i, j] at (A_i, B_j).
    """
    if convention not in ("theta3-theta2", "theta3-theta1"):
        raise ValueError(f"convention must be 'theta3-theta2' or 'theta3-theta1'; got {convention!r}")
    grid = np.arange(361.0)
    a, b = np.meshgrid(grid, grid, indexing="ij")
    third = a + b if convention == "theta3-theta2" else b
    theta = np.radians(np.stack([np.zeros_like(a), a, third], -1))
    J = fim(equal_range_sensors(theta, R_EQ), np.zeros(2), NOISE_EQ)
    return grid, grid, np.where(a + b <= 360.0, J[..., 0, 0] + J[..., 1, 1], np.nan)


def grid_maxima(A: np.ndarray, B: np.ndarray, V: np.ndarray, *, sep: float = 10.0) -> list[tuple[float, float]]:
    """Grid points attaining the maximum of ``V`` (to 1e-9 relative), merged when closer than ``sep`` degrees."""
    finite = np.where(np.isfinite(V), V, -np.inf)
    top = finite.max()
    ii, jj = np.nonzero(finite >= top - 1e-9 * abs(top))
    peaks: list[tuple[float, float]] = []
    for i, j in zip(ii, jj, strict=True):
        p = (float(A[i]), float(B[j]))
        if all(np.hypot(p[0] - q[0], p[1] - q[1]) > sep for q in peaks):
            peaks.append(p)
    return peaks


def _unique_at_120(peaks: list[tuple[float, float]], tol: float = 2.0) -> bool:
    return len(peaks) == 1 and max(abs(peaks[0][0] - 120), abs(peaks[0][1] - 120)) <= tol


@functools.cache
def figure1_evidence() -> Evidence:
    """Where Tr J peaks under the printed and the corrected definition of B."""
    printed = grid_maxima(*fig1_surface("theta3-theta1"))
    corrected = grid_maxima(*fig1_surface("theta3-theta2"))
    fmt = ", ".join
    text = (
        "Engine FIM, M = 3, r = 2 km, β = 1e-4, 1° grid: with B = θ3 − θ1 (printed) the maximum of Tr J is at "
        + fmt(f"({a:.0f}°, {b:.0f}°)" for a, b in printed)
        + "; with B = θ3 − θ2 at "
        + fmt(f"({a:.0f}°, {b:.0f}°)" for a, b in corrected)
    )
    n = {"printed_unique_120": float(_unique_at_120(printed)), "corrected_unique_120": float(_unique_at_120(corrected))}
    return Evidence(n, text)


def figure1_verdict(n: dict[str, float]) -> str:
    if n["printed_unique_120"]:
        return "holds"
    return "holds with correction" if n["corrected_unique_120"] else "false"
