"""The claims table: each statement of the paper, what this suite measured, the rule, and the verdict.

Theorem rows (Theorems 1–4, Figure 1, eq 37 / Figure 2) are recomputed by the engine when the
report is built (:mod:`tdoa.report.theory`: the same functions the tests in ``tests/theorems/``
call) and their verdicts follow from those numbers by the rule shown in the row. The §5 rows
are measured from the saved Monte Carlo results with bootstrap intervals
(:mod:`tdoa.report.claims_sim`); a study that did not run gives the verdict "not run". The
derivations are in ``docs/math.md``.
"""

from __future__ import annotations

from collections.abc import Callable

from . import theory
from .claims_sim import simulation_claims
from .data import StudyData
from .figures_static import surface_grid
from .model import VERDICTS, Claim

__all__ = ["VERDICTS", "Claim", "build_claims", "theorem_claims"]

_T = "tests/theorems/"
_DOC = ("derivation", "docs/math.md")


def _evaluate(key: str) -> tuple[str, str]:
    """``(measured text, verdict)`` of theorem row ``key`` from :mod:`.theory` (an error: "not run", named)."""
    name = {"T1": "theorem1", "T2": "theorem2", "T3": "theorem3", "T4": "theorem4", "FIG1": "figure1",
            "EQ37": "eq37"}[key]  # fmt: skip
    evidence: Callable[[], theory.Evidence] = getattr(theory, f"{name}_evidence")
    verdict: Callable[[dict], str] = getattr(theory, f"{name}_verdict")
    try:
        ev = evidence()
        return ev.text + ".", verdict(ev.numbers)
    except Exception as exc:  # a broken engine function must not stop the report
        return f"not evaluated ({type(exc).__name__}: {exc}).", "not run"


def _fig1_results(sd: StudyData) -> str:
    """The maxima of the static study's saved surface (shown beside the engine's own evaluation)."""
    if not sd.ok or not (sd.df["panel"] == "trj_surface").any():
        return " static_geometry not run: no saved surface."
    rows = sd.df[sd.df["panel"] == "trj_surface"]
    layout = "M3" if (rows["layout"] == "M3").any() else rows["layout"].iloc[0]
    A, B, V = surface_grid(rows[rows["layout"] == layout])
    where = ", ".join(f"({a:.0f}°, {b:.0f}°)" for a, b in theory.grid_maxima(A, B, V))
    return f" The study's saved surface ({layout}, {A.size}×{B.size} grid) peaks at {where}."


def _fig2_results(sd: StudyData) -> str:
    if not sd.ok or not (sd.df["panel"] == "optimal_geometry").any():
        return " static_geometry not run: no saved layouts."
    rows = sd.df[(sd.df["panel"] == "optimal_geometry")]
    if "sensor" in rows.columns:
        rows = rows[rows["sensor"] >= 0]
    parts = [f"{lay}: tr CRLB {g['value'].min():.4g} m²" for lay, g in rows.groupby("layout", sort=True)]
    return " Plotted layouts: " + "; ".join(parts) + "."


def theorem_claims(static: StudyData) -> list[Claim]:
    """Rows for Theorems 1–4, Figure 1 and eq (37) / Figure 2, recomputed now."""
    rows = (
        ("T1", "Theorem 1 (§3.1)",
         "The choice of the reference receiver does not change the CRLB with distance-dependent noise.",
         "", (("test", _T + "test_theorem1_reference_invariance.py"), _DOC)),
        ("T2", "Theorem 2 (§3.1, distance rule)",
         "Given the angles θ_i, the smaller the receiver–emitter distances, the lower the localization error.",
         "", (("test", _T + "test_theorem2_distance_rule.py"), _DOC)),
        ("T3", "Theorem 3 (§3.1, angle rule; eq 30–31)",
         "At equal ranges Tr J⁻¹ ≥ η1/4, with equality iff Σcos θ_i = Σsin θ_i = Σcos 2θ_i = Σsin 2θ_i = 0.",
         " The bound is Tr J⁻¹ ≥ 4/Tr J ≥ 4/(Mη1) with the corrected η1 = (1/r²)(1/β + 2(M−2)/M) (eq 29). "
         "For J1 alone the UAA is optimal at every β; for J1 + J2 only while β ≤ M/2 (every physical case).",
         (("test", _T + "test_theorem3_angle_rule.py"), ("errata", "tests/test_equal_range.py"), _DOC)),
        ("FIG1", "Figure 1 (§3.1)",
         "M = 3, η1 = 7, A = θ2 − θ1, B = θ3 − θ1, A + B ≤ 2π: Tr J has its only maximum at A = B = 2π/3.",
         _fig1_results(static),
         (("test", _T + "test_figure1_trace_surface.py"), ("Fig 1", "#fig1_trj_surface"))),
        ("EQ37", "Eq (37), Figure 2 (§3.1)",
         "UAAs θ_i = θ0 + 2π(i−1)/M (θ0 on [0, 2πM/(M−1))) are optimal; the unique solution for M = 4, 5; "
         "an optimal solution for M ≥ 6.",
         _fig2_results(static),
         (("test", _T + "test_theorem3_angle_rule.py"), ("Fig 2", "#fig2_optimal_geometry"))),
        ("T4", "Theorem 4 (§3.2, eq 45–48)",
         "Tr P(k+1|k+1) ≥ 4/(J11 + J22 + (p11 + p22)/det P), equality iff J11 − J22 = (p11 − p22)/det P and "
         "J11 = 2p12/det P (eq 46); at equal ranges Σ sin 2θ_i = p12/(η1 det P) (eq 48).",
         " Equality iff P⁻¹ + J ∝ I: the second condition of (46) is J12 = p12/det P and eq (48) reads "
         "Σ sin 2θ_i = 2p12/(η1 det P) (feasible iff |c + is| ≤ M for even M, ≤ M(M − 3)/(M − 1) for odd M).",
         (("test", _T + "test_theorem4_posterior_bound.py"), _DOC)),
    )  # fmt: skip
    out = []
    for key, where, statement, extra, links in rows:
        measured, verdict = _evaluate(key)
        out.append(Claim(key, where, statement, measured + extra, verdict, links, None, theory.RULES[key]))
    return out


def build_claims(studies: dict[str, StudyData]) -> list[Claim]:
    """Every row of the claims table, theorem rows first, then §5 in paper order."""
    return theorem_claims(studies["static_geometry"]) + simulation_claims(studies)
