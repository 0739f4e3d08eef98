"""The theorem rows of the claims table: evidence computed by the engine, and the rule that turns it into a verdict.

Theorems 1, 2 and 4 live here; Theorem 3, eq (37) and Figure 1 in :mod:`.theory_angles`
(re-exported, so ``theory.<name>`` reaches every row). Each ``*_evidence()`` evaluates
:mod:`tdoa.fim`, :mod:`tdoa.equal_range`, :mod:`tdoa.printed` and :mod:`tdoa.static_geometry`
at the paper's geometries and at seeded random ones (no simulation; deterministic, cached
per process) and returns an :class:`Evidence`: the numbers and a sentence. Each
``*_verdict(numbers)`` applies the rule stated in :data:`RULES` to those numbers only, so a
changed number changes the verdict. The tests in ``tests/theorems/`` call the same
functions; ``docs/math.md`` derives the statements.
"""

from __future__ import annotations

import functools

import numpy as np
from scipy.optimize import least_squares

from ..equal_range import (
    eq46_residuals,
    eq48_targets,
    equal_range_eta,
    posterior_trace_bound,
)
from ..fim import crlb_trace, fim, posterior_covariance
from ..geometry import uaa
from ..measurement import difference_matrix
from ..noise import NoiseModel, paper_noise
from ..paper import TABLE1_EMITTER, TABLE1_UAV_START
from ..printed import printed_eq46_residuals, printed_eq48_targets
from ..static_geometry import equal_range_sensors
from .evidence import NOISE_EQ, R_EQ, TOL, Evidence
from .fmt import num
from .theory_angles import (
    eq37_evidence,
    eq37_verdict,
    fig1_surface,
    figure1_evidence,
    figure1_verdict,
    grid_maxima,
    theorem3_evidence,
    theorem3_verdict,
)

__all__ = [
    "RULES",
    "TOL",
    "Evidence",
    "reference_fim",
    "move_uav4",
    "fig1_surface",
    "grid_maxima",
    "theorem1_evidence",
    "theorem1_verdict",
    "theorem2_evidence",
    "theorem2_verdict",
    "theorem3_evidence",
    "theorem3_verdict",
    "figure1_evidence",
    "figure1_verdict",
    "eq37_evidence",
    "eq37_verdict",
    "theorem4_evidence",
    "theorem4_verdict",
]

RULES = {
    "T1": f"holds if, at the Table 1 start and 20 seeded random geometries (M = 3…8), the FIM built from the "
    f"difference matrix T of every reference (eq 9–14) agrees between references and with the reference-free "
    f"closed form to a relative {TOL:g}; else false.",
    "T2": "the theorem says tr CRLB cannot rise when one range shrinks at fixed bearings; false if the paper's own "
    f"move (UAV4 alone from 3060 m to r0 at the Table 1 start) raises tr CRLB(J1 + J2) by more than {TOL:g} "
    "relative; else holds. Reported beside it: the same move with J1 alone and the share of 400 seeded random "
    "one-sensor shrinks that raise the bound (J1 + J2, and J1 alone).",
    "T3": f"holds with correction if a UAA attains the corrected bound 4/(Mη1) to {TOL:g}, no one of 20 000 seeded "
    "random equal-range layouts per M = 3…6 at β = 1e-4 beats it, and the printed bound η1/4 differs from it; "
    "holds if the printed bound is the attained one; false if a layout beats the UAA at β ≤ M/2.",
    "FIG1": "Tr J of M = 3 at equal range on a 1° grid (engine FIM). holds if, with B = θ3 − θ1 as printed, the "
    "maximum is unique (grid maxima merged within 10°) and at (120°, 120°) within 2°; holds with correction if "
    "not, but with B = θ3 − θ2 it is; else false.",
    "EQ37": f"holds with correction if the UAA's tr CRLB does not depend on θ0 or the centre (to {TOL:g}; the "
    "printed interval for θ0 is then needless), every numerical optimum found for M = 4, 5 is a UAA, and for "
    "M = 6 a non-UAA layout ties with it; false if an optimum for M = 4, 5 is not a UAA; else differs.",
    "T4": "eq (45) must hold for 200 seeded random priors and geometries (tr P⁺ ≥ bound to 1e-12) and be an "
    f"equality when P⁻¹ + J ∝ I (to {TOL:g}); false if violated. Then holds with correction if the corrected "
    "eq (48) angles attain the bound and the printed ones miss it by more than 1e-6; holds if the printed ones "
    "attain it too.",
}


# --- Theorem 1 ------------------------------------------------------------------------------


def reference_fim(sensors: np.ndarray, emitter: np.ndarray, noise: NoiseModel, ref: int) -> np.ndarray:
    """Theorem 1's object: the Slepian–Bangs FIM built from the difference matrix T of ``ref`` (eq 9–14).

    ``J = (T U)ᵀ Σ⁻¹ (T U) + ½ tr(Σ⁻¹ ∂_k Σ Σ⁻¹ ∂_l Σ)`` with ``Σ = T diag(σ²) Tᵀ`` and
    ``∂_k Σ = T diag(∂σ_i²/∂x_k) Tᵀ``; dense algebra on one geometry, shape (2, 2) [1/m²].
    :func:`tdoa.fim.fim` is the reference-free closed form of the same matrix.

    Parameters
    ----------
    sensors : ndarray (M, 2)
        Sensor positions [m].
    emitter : ndarray (2,)
        Emitter position [m].
    noise : NoiseModel
    ref : int
        Reference sensor of T, in [0, M).
    """
    d = np.asarray(emitter, float) - np.asarray(sensors, float)
    r = np.hypot(d[:, 0], d[:, 1])
    U = d / r[:, None]
    T = difference_matrix(len(r), ref)
    var = np.asarray(noise.variance(r), dtype=float)
    slope = noise.dlog_variance(r)
    dvar = (np.zeros_like(r) if slope is None else var * np.asarray(slope, dtype=float))[:, None] * U
    S_inv = np.linalg.inv(T @ np.diag(var) @ T.T)
    G = T @ U
    dS = [S_inv @ T @ np.diag(dvar[:, k]) @ T.T for k in range(2)]
    J2 = np.array([[0.5 * np.trace(dS[a] @ dS[b]) for b in range(2)] for a in range(2)])
    return G.T @ S_inv @ G + J2


def _random_geometries(n: int, seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        M = int(rng.integers(3, 9))
        emitter = rng.uniform(-1000.0, 1000.0, 2)
        r = rng.uniform(300.0, 8000.0, M)
        phi = rng.uniform(0.0, 2.0 * np.pi, M)
        out.append((emitter + r[:, None] * np.stack([np.cos(phi), np.sin(phi)], -1), emitter))
    return out


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


@functools.cache
def theorem1_evidence() -> Evidence:
    """Spread of the FIM over the references, and its distance from the closed form."""
    noise = paper_noise()
    cases = [(TABLE1_UAV_START, TABLE1_EMITTER), *_random_geometries(20, seed=1)]
    spread, closed = 0.0, 0.0
    for sensors, emitter in cases:
        Js = [reference_fim(sensors, emitter, noise, k) for k in range(len(sensors))]
        spread = max(spread, max(_rel(J, Js[0]) for J in Js))
        closed = max(closed, _rel(Js[0], fim(sensors, emitter, noise)))
    traces = [np.trace(np.linalg.inv(reference_fim(TABLE1_UAV_START, TABLE1_EMITTER, noise, k))) for k in range(4)]
    text = (
        f"Table 1 start: tr CRLB from T of reference UAV1…UAV4 = {num(traces[0], 6)} m² for all four; over 21 "
        f"geometries the largest relative FIM difference between references is {spread:.1e}, and from the "
        f"reference-free closed form {closed:.1e}"
    )
    return Evidence({"ref_spread": spread, "closed_gap": closed}, text)


def theorem1_verdict(n: dict[str, float]) -> str:
    return "holds" if n["ref_spread"] <= TOL and n["closed_gap"] <= TOL else "false"


# --- Theorem 2 ------------------------------------------------------------------------------


def move_uav4(r: float) -> np.ndarray:
    """The Table 1 start with UAV4 moved along its own bearing to range ``r`` [m] from the emitter."""
    s = np.array(TABLE1_UAV_START, dtype=float)
    s[3] = r * s[3] / np.linalg.norm(s[3])
    return s


def _shrink_cases(n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``n`` random M = 4 geometries and the same with one sensor moved toward the emitter at its bearing."""
    rng = np.random.default_rng(seed)
    emitter = rng.uniform(-1000.0, 1000.0, (n, 2))
    r = rng.uniform(200.0, 20000.0, (n, 4))
    phi = rng.uniform(0.0, 2.0 * np.pi, (n, 4))
    u = np.stack([np.cos(phi), np.sin(phi)], -1)
    before = emitter[:, None, :] + r[..., None] * u
    after = before.copy()
    i = rng.integers(0, 4, n)
    factor = rng.uniform(0.01, 1.0, n)
    after[np.arange(n), i] = emitter + (factor * r[np.arange(n), i])[:, None] * u[np.arange(n), i]
    return before, after, emitter


@functools.cache
def theorem2_evidence() -> Evidence:
    """The paper's counterexample move, and how often random shrinks raise the bound."""
    noise = paper_noise()
    near_r = 1000.0 * (1 + 1e-9)
    far, near = (float(crlb_trace(move_uav4(r), TABLE1_EMITTER, noise)) for r in (3060.0, near_r))
    far1, near1 = (
        float(crlb_trace(move_uav4(r), TABLE1_EMITTER, noise, variance_term=False)) for r in (3060.0, near_r)
    )
    before, after, emitter = _shrink_cases(400, seed=2)
    share = {}
    for vt in (True, False):
        b = crlb_trace(before, emitter, noise, variance_term=vt)
        a = crlb_trace(after, emitter, noise, variance_term=vt)
        share[vt] = float(np.mean(a > b * (1 + TOL)))
    n = {"change": near / far - 1, "change_j1": near1 / far1 - 1, "share": share[True], "share_j1": share[False]}
    text = (
        f"UAV4 flown alone (fixed bearing) from 3060 m to r0: tr CRLB(J1 + J2) {num(far, 4)} → {num(near, 4)} m² "
        f"({100 * n['change']:+.0f}%); J1 alone {num(far1, 4)} → {num(near1, 4)} m² ({100 * n['change_j1']:+.0f}%). "
        f"Random one-sensor shrinks that raise the bound: {100 * share[True]:.1f}% with J1 + J2, "
        f"{100 * share[False]:.1f}% with J1 alone"
    )
    return Evidence(n, text)


def theorem2_verdict(n: dict[str, float]) -> str:
    return "false" if n["change"] > TOL else "holds"


# --- Theorem 4 ------------------------------------------------------------------------------

P_SKEW = np.array([[400.0, 150.0], [150.0, 900.0]])  # a prior with correlation: the eq (48) targets are not 0


def _eq48_layout(c: float, s: float, M: int = 4) -> np.ndarray:
    """Bearings with Σ e^{iθ} = 0 and Σ e^{2iθ} = c + i s (least squares from seeded starts)."""
    rng = np.random.default_rng(5)

    def res(th):
        return [np.cos(th).sum(), np.sin(th).sum(), np.cos(2 * th).sum() - c, np.sin(2 * th).sum() - s]

    fits = [least_squares(res, rng.uniform(0, 2 * np.pi, M), xtol=1e-15, ftol=1e-15, gtol=1e-15) for _ in range(8)]
    return min(fits, key=lambda f: f.cost).x


def _posterior_gap(P: np.ndarray, theta: np.ndarray) -> float:
    J = fim(equal_range_sensors(theta, R_EQ), np.zeros(2), NOISE_EQ)
    return float(np.trace(posterior_covariance(P, J)) / posterior_trace_bound(P, J) - 1)


@functools.cache
def theorem4_evidence() -> Evidence:
    """Eq (45) on random cases, its equality case, and the corrected vs printed eq (46)/(48)."""
    rng = np.random.default_rng(6)
    worst = np.inf
    for sensors, emitter in _random_geometries(200, seed=7):
        A = rng.normal(size=(2, 2)) * 10.0 ** rng.uniform(0, 3)
        P = A @ A.T + 1e-3 * np.eye(2)
        J = fim(sensors, emitter, NOISE_EQ)
        worst = min(worst, float(np.trace(posterior_covariance(P, J)) / posterior_trace_bound(P, J)))
    Ju = fim(uaa(4, R_EQ), np.zeros(2), NOISE_EQ)
    Pi = 400.0 * np.eye(2)
    equality = abs(float(np.trace(posterior_covariance(Pi, Ju)) / posterior_trace_bound(Pi, Ju)) - 1)
    c, s, _ = eq48_targets(P_SKEW, 4, R_EQ, NOISE_EQ.beta)
    theta_c = _eq48_layout(c, s)
    eta1, _ = equal_range_eta(4, R_EQ, NOISE_EQ.beta)
    theta_p = _eq48_layout(*printed_eq48_targets(P_SKEW, eta1))
    Jc = fim(equal_range_sensors(theta_c, R_EQ), np.zeros(2), NOISE_EQ)
    n = {
        "min_ratio": worst,
        "equality_gap": equality,
        "corrected_gap": abs(_posterior_gap(P_SKEW, theta_c)),
        "printed_gap": _posterior_gap(P_SKEW, theta_p),
    }
    printed46 = abs(float(printed_eq46_residuals(P_SKEW, Jc)[1])) / abs(float(Jc[0, 0]))
    corrected46 = max(abs(float(v)) for v in eq46_residuals(P_SKEW, Jc)) * np.linalg.det(P_SKEW)
    text = (
        f"200 random priors and geometries: min tr P⁺ / bound = {worst:.6f}; UAA at 2 km with P = 400 I "
        f"(P⁻¹ + J ∝ I): |tr P⁺ / bound − 1| = {equality:.1e}. P = [[400, 150], [150, 900]] m², M = 4: the "
        f"corrected eq (48) angles give tr P⁺ / bound − 1 = {n['corrected_gap']:.1e} (corrected eq 46 residual "
        f"× det P {corrected46:.1e}, printed second condition off by {printed46:.2f} J11); the printed eq (48) "
        f"angles give {n['printed_gap']:.1e}"
    )
    return Evidence(n, text)


def theorem4_verdict(n: dict[str, float]) -> str:
    if n["min_ratio"] < 1 - 1e-12 or n["equality_gap"] > TOL:
        return "false"
    if n["corrected_gap"] > 1e-8:
        return "differs"
    return "holds" if n["printed_gap"] <= 1e-8 else "holds with correction" if n["printed_gap"] > 1e-6 else "differs"
