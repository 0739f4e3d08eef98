"""The claims table: each statement of the paper, what this suite measured, and a verdict.

Theorem rows (Theorems 1–4, Figure 1, eq 37 / Figure 2) take their verdicts from MATH.md and
the tests in ``tests/theorems/`` (linked), with numbers evaluated by the engine at build time
(:mod:`tdoa.report.theory`) and, where the static study ran, from its results. The §5 rows
are measured from the saved Monte Carlo results only (:mod:`tdoa.report.claims_sim`); a
study that did not run gives the verdict "not run".
"""

from __future__ import annotations

from .claims_sim import simulation_claims
from .data import StudyData
from .figures_static import surface_grid, surface_maxima
from .model import VERDICTS, Claim
from .theory import theorem_numbers

__all__ = ["VERDICTS", "Claim", "build_claims"]

_T = "tests/theorems/"


def _fig1(sd: StudyData) -> tuple[str, str]:
    test = (
        "Test: with B = θ3 − θ2 (which fits A + B ≤ 2π) the unique maximum is A = B = 120°; with B = θ3 − θ1 "
        "as printed the maximum sits at (120°, 240°) and (240°, 120°), not unique."
    )
    if not sd.ok or not (sd.df["panel"] == "trj_surface").any():
        return f"{test} static_geometry not run: no surface from the results.", "holds with correction"
    rows = sd.df[sd.df["panel"] == "trj_surface"]
    layout = "M3" if (rows["layout"] == "M3").any() else rows["layout"].iloc[0]
    A, B, V = surface_grid(rows[rows["layout"] == layout])
    peaks = surface_maxima(A, B, V)
    where = ", ".join(f"({a:.0f}°, {b:.0f}°)" for a, b in peaks)
    step = float(min(abs(A[1] - A[0]) if len(A) > 1 else 1.0, abs(B[1] - B[0]) if len(B) > 1 else 1.0))
    tol = max(2.0, 1.5 * step)
    corrected = len(peaks) == 1 and max(abs(peaks[0][0] - 120), abs(peaks[0][1] - 120)) <= tol
    printed = len(peaks) == 2 and all(
        min(max(abs(a - p), abs(b - q)) for p, q in ((120, 240), (240, 120))) <= tol for a, b in peaks
    )
    measured = f"{test} From the results ({layout}, {A.size}×{B.size} grid): maximum of Tr J at {where}."
    return measured, "holds with correction" if corrected or printed else "differs"


def _fig2(sd: StudyData) -> str:
    base = (
        "Test: a UAA attains the corrected bound 4/(Mη1) for every θ0 and centre; it is the unique optimum for "
        "M = 4, 5; for M = 6 two interleaved equilateral triangles at any offset tie with it."
    )
    if not sd.ok or not (sd.df["panel"] == "optimal_geometry").any():
        return f"{base} static_geometry not run: no layouts from the results."
    rows = sd.df[(sd.df["panel"] == "optimal_geometry")]
    if "sensor" in rows.columns:
        rows = rows[rows["sensor"] >= 0]
    parts = [f"{lay}: tr CRLB {g['value'].min():.4g} m²" for lay, g in rows.groupby("layout", sort=True)]
    return f"{base} Plotted layouts: " + "; ".join(parts) + "."


def theorem_claims(static: StudyData) -> list[Claim]:
    """Rows for Theorems 1–4, Figure 1 and eq (37) / Figure 2."""
    n = theorem_numbers()
    fig1_measured, fig1_verdict = _fig1(static)
    return [
        Claim(
            "T1",
            "Theorem 1 (§3.1)",
            "The choice of the reference receiver does not change the CRLB with distance-dependent noise.",
            f"Holds with J2 too, for any full-rank difference basis (tests: M = 3…8, random geometries). {n['T1']}.",
            "holds",
            (("test", _T + "test_theorem1_reference_invariance.py"),),
        ),
        Claim(
            "T2",
            "Theorem 2 (§3.1, distance rule)",
            "Given the angles θ_i, the smaller the receiver–emitter distances, the lower the localization error.",
            "True for J1 alone (J1 is Loewner-monotone in each weight 1/σ_i²); false for the paper's J1 + J2: "
            f"{n['T2']}. Cause: in J2 a sensor's own term is weighted by (1 − 2p_i).",
            "false",
            (("test", _T + "test_theorem2_distance_rule.py"),),
        ),
        Claim(
            "T3",
            "Theorem 3 (§3.1, angle rule; eq 30–31)",
            "At equal ranges Tr J⁻¹ ≥ η1/4, with equality iff Σcos θ_i = Σsin θ_i = Σcos 2θ_i = Σsin 2θ_i = 0.",
            "The equality conditions (a UAA) are right; the bound is Tr J⁻¹ ≥ 4/Tr J ≥ 4/(Mη1) with the corrected "
            "η1 = (1/r²)(1/β + 2(M−2)/M) (eq 29), valid iff η2 ≥ 0 ⇔ β ≤ M/2 (every physical case). "
            f"{n['T3']}.",
            "holds with correction",
            (("test", _T + "test_theorem3_angle_rule.py"), ("errata", "tests/test_equal_range.py")),
        ),
        Claim(
            "FIG1",
            "Figure 1 (§3.1)",
            "M = 3, η1 = 7, A = θ2 − θ1, B = θ3 − θ1, A + B ≤ 2π: Tr J has its only maximum at A = B = 2π/3.",
            fig1_measured,
            fig1_verdict,
            (("test", _T + "test_figure1_trace_surface.py"), ("Fig 1", "#fig1_trj_surface")),
        ),
        Claim(
            "EQ37",
            "Eq (37), Figure 2 (§3.1)",
            "UAAs θ_i = θ0 + 2π(i−1)/M (θ0 on [0, 2πM/(M−1))) are optimal; the unique solution for M = 4, 5; "
            "an optimal solution for M ≥ 6.",
            "θ0 (and the centre) is arbitrary, not restricted to the printed interval. " + _fig2(static),
            "holds with correction",
            (("test", _T + "test_theorem3_angle_rule.py"), ("Fig 2", "#fig2_optimal_geometry")),
        ),
        Claim(
            "T4",
            "Theorem 4 (§3.2, eq 45–48)",
            "Tr P(k+1|k+1) ≥ 4/(J11 + J22 + (p11 + p22)/det P), equality iff J11 − J22 = (p11 − p22)/det P and "
            "J11 = 2p12/det P (eq 46); at equal ranges Σ sin 2θ_i = p12/(η1 det P) (eq 48).",
            "Eq (45) holds; equality iff P⁻¹ + J ∝ I, i.e. the second condition of (46) is J12 = p12/det P, and "
            f"eq (48) reads Σ sin 2θ_i = 2p12/(η1 det P) (feasible iff |c + is| ≤ M). {n['T4']}.",
            "holds with correction",
            (("test", _T + "test_theorem4_posterior_bound.py"),),
        ),
    ]


def build_claims(studies: dict[str, StudyData]) -> list[Claim]:
    """Every row of the claims table, theorem rows first, then §5 in paper order."""
    return theorem_claims(studies["static_geometry"]) + simulation_claims(studies)
