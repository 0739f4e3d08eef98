"""Assemble the report from saved results and write ``index.html``, ``report.md`` and ``figures/*.png``."""

from __future__ import annotations

import time
from datetime import UTC, datetime
from pathlib import Path

from ..io import atomic_write_bytes, manifest
from ..metrics import ORBIT_BAND, ORBIT_SWEEP_DEG, ORBIT_WINDOW
from . import figures_consistency as fc
from . import figures_mc as mc
from . import figures_static as st
from .claims import build_claims
from .data import StudyData, load_studies
from .faults import FAULT_NOTES, fault_table, sweep_faults
from .model import Report, Section
from .provenance import bench_table, parameter_table, settings_table, study_table, versions_table
from .render import render_html, render_markdown

__all__ = ["build_report", "repo_root"]

_RMSE = "RMSE(k) = sqrt(mean over runs of err(k)²), err the EKF position error; runs without a track at k left out."
_TRACK_BOUND = (
    " Dotted, in each policy's colour: √(mean over runs of tr B_k), B_k the track bound at the truth (the Cramér–Rao "
    "bound on the position from snapshots 1..k of that run's path under the true emitter motion, no prior): the RMSE "
    "of an estimator that fuses every snapshot as well as possible."
)


def repo_root() -> Path | None:
    """The source checkout this package lives in (for links to tests and reports/errata.md), if any."""
    root = Path(__file__).resolve().parents[2]
    return root if (root / "tests").is_dir() else None


_PATHS = (
    "UAV paths of run 0 (squares: start, circles: end), EKF estimates (blue rings), true emitter (red ▲), R_l "
    "circle dotted; bottom row: zoom on the emitter."
)
_BEARINGS = (
    "Bearings θ_i = atan2(y_t − y_i, x_t − x_i) of the true emitter seen from each UAV (eq 24), run 0, unwrapped; "
    "right: median over runs of S_1 = |Σ exp(jθ_i)|/M (1 = all bearings equal, 0 = balanced)."
)
_BOUNDS = (
    "Median over runs of tr CRLB at the true emitter for the current UAV positions (solid: J1 + J2, dashed: J1 only) "
    "and of the eigenvalues of J (solid: min, dashed: max)."
)
_FIG1 = (
    "Tr J (J1 + J2) of three sensors at equal range over the angle separations A, B as saved by the study; red "
    "stars: grid maxima (merged within 10°)."
)
_EFFICIENCY = (
    "Mean-square error over Monte Carlo snapshots (every finite fix, whatever its status) divided by tr CRLB, "
    "log axes, one panel per geometry. Each "
    "estimator is divided by the bound it can reach: the mean-only estimators (closed form, SDP: they use only "
    "the mean structure of the TDOAs and cannot exploit J2) by tr CRLB(J1), the full-likelihood ML by "
    f"tr CRLB(J1 + J2). Grey band: efficient, MSE/CRLB in [{st.EFFICIENT_BAND[0]:g}, {st.EFFICIENT_BAND[1]:g}] "
    "(within a factor 2 in MSE); line at 1: the bound; dashed vertical lines: threshold σ0, the first σ0 outside "
    "the band. Far below the band means a biased estimator, which the CRLB does not bound: at the Table 1 start "
    "the mean-only fixes collapse into the swarm, ~11 km short, while their J1 bound is ~400 km. Using J2 assumes "
    "a/SNR0 is known exactly."
)
_RANGES = (
    f"True range of each UAV (planned, run 0), the band [{ORBIT_BAND[0]}, {ORBIT_BAND[1]}]·R_l and the detected "
    "orbit onsets (dotted; definition below)."
)
_CONSISTENCY = (
    "Filter consistency: median over runs per step of the position NEES (left) and of the fix's NIS (right), log "
    "axis, per policy. Each is χ²₂ (chi-square, 2 dof) when the filter's covariance describes its error; the grey "
    "band is the 95% band of the median of n χ²₂ values (n the runs at that step), the dotted lines the 95% "
    "interval of one χ²₂ value. A curve above the band: the covariance is too small for the error (over-confident); "
    "below: too large. The suite's NIS lies below the band in the far field by design: there the gate tests a fix "
    "against its likelihood spread under a flat prior out to max_fix_range (the update itself is the posterior, "
    "which does not use the fix's position), so the NEES, not the NIS, judges the filter there (docs/filter.md)."
)
_ABLATION = (
    f"Left: {_RMSE} Right: median tr CRLB at the truth (solid J1 + J2, dashed J1 only). Straight-line faded for "
    "reference."
)

# section key -> (title, intro, [(builder, study, figure key, title, caption, options)])
_LAYOUT = {
    "static": ("§3: optimal static geometry (Figures 1–2)", "From the static_geometry study.", [
        (st.fig1_figure, "static_geometry", "fig1_trj_surface", "Fig 1 — Tr J for M = 3 over (A, B)", _FIG1, {}),
        (st.fig2_figure, "static_geometry", "fig2_optimal_geometry", "Fig 2 — optimal geometries M = 3, 4, 5",
         "Sensor layouts of the study's optimal_geometry panel (red ▲: emitter) and their tr CRLB.", {}),
        (st.crlb_map_figure, "static_geometry", "static_crlb_maps", "tr CRLB maps (§3, batched FIM)",
         "log10 tr CRLB (J1 + J2) over emitter positions for the Table 1 start cluster and a UAA; white: singular "
         "FIM.", {}),
    ]),
    "efficiency": ("§3.2: single-snapshot estimator efficiency", "From the estimator_efficiency study.", [
        (st.efficiency_figure, "estimator_efficiency", "estimator_efficiency", "Estimator efficiency against σ0",
         _EFFICIENCY, {}),
    ]),
    "angle_rule": ("§5.1: angle rule (Figure 4)", "Constant noise, turn-rate constraint only, M = 4.", [
        (mc.paths_figure, "angle_rule", "angle_rule_paths", "Fig 4a, 4c — paths (planned, straight-line)", _PATHS, {}),
        (mc.bearings_figure, "angle_rule", "angle_rule_bearings", "Fig 4b — bearings θ_i over time", _BEARINGS, {}),
        (mc.bounds_figure, "angle_rule", "angle_rule_bounds", "tr CRLB and FIM eigenvalues (§5.1)", _BOUNDS, {}),
        (mc.rmse_figure, "angle_rule", "angle_rule_rmse", "Fig 4d — RMSE, planned vs straight-line", _RMSE, {}),
    ]),
    "distance_rule": (
        "§5.2: distance rule with angle rule (Figure 5) and the J1-only ablation",
        "Distance-dependent noise, all constraints, M = 4.", [
            (mc.paths_figure, "distance_rule", "distance_rule_paths", "Fig 5a — paths", _PATHS, {}),
            (mc.bearings_figure, "distance_rule", "distance_rule_bearings", "Fig 5b — bearings θ_i over time",
             _BEARINGS, {}),
            (mc.ranges_figure, "distance_rule", "distance_rule_ranges",
             "§5.2 — ranges to the emitter and orbit onset", _RANGES, {}),
            (mc.bounds_figure, "distance_rule", "distance_rule_bounds", "tr CRLB and FIM eigenvalues (§5.2)",
             _BOUNDS + " Dotted: tr CRLB of a UAA of M on R_l (the limit); dash-dot: the formation-time bound, the "
             "first step k_f = 1 + formation_time(...).steps at which every UAV can be on its slot of such a UAA "
             "(speed v0, turn limit u_max), t = (k_f − 1)T.", {"limits": True}),
            (mc.rmse_figure, "distance_rule", "distance_rule_rmse",
             "Fig 5c — RMSE, planned vs straight-line, and this suite's default method against its track bound",
             _RMSE + _TRACK_BOUND, {"policies": ("planned", "straight", "suite"), "track_bound": True}),
            (mc.ablation_figure, "distance_rule", "distance_rule_ablation",
             "Ablation — objective J1 + J2 (planned) vs J1 only (planned_j1)", _ABLATION, {}),
            (fc.consistency_figure, "distance_rule", "distance_rule_consistency",
             "§5.2 — filter consistency (NEES, NIS)", _CONSISTENCY, {}),
        ]),
    "swarm_size": (
        "§5.3: number of UAVs (Figure 6)",
        "The §5.2 scenario for M = 3, 4, 5 (start layouts for M ≠ 4 chosen by this suite).", [
            (mc.rmse_figure, "swarm_size", "swarm_size_rmse", "Fig 6 — RMSE for M = 3, 4, 5",
             _RMSE + " Solid: planned; dotted: straight-line; dashed: this suite's default method.", {"by_M": True}),
            (mc.paths_figure, "swarm_size", "swarm_size_paths", "§5.3 — paths per M (planned)", _PATHS, {"by_M": True}),
            (mc.bearings_figure, "swarm_size", "swarm_size_bearings", "§5.3 — bearings per M (planned)", _BEARINGS,
             {"by_M": True}),
        ]),
    "dynamic_emitter": (
        "§5.4: moving emitter (Figure 7)", "Constant-velocity emitter from x_t(1) = [0, 50/√2, 0, 50/√2].", [
            (mc.paths_figure, "dynamic_emitter", "dynamic_emitter_paths", "Fig 7a — paths with the moving emitter",
             _PATHS + " Red line: the true emitter path.", {}),
            (mc.rmse_figure, "dynamic_emitter", "dynamic_emitter_rmse",
             "Fig 7b — tracking RMSE, planned vs straight-line, and the track bound", _RMSE + _TRACK_BOUND,
             {"track_bound": True}),
            (mc.bounds_figure, "dynamic_emitter", "dynamic_emitter_bounds", "tr CRLB and FIM eigenvalues (§5.4)",
             _BOUNDS, {}),
            (fc.consistency_figure, "dynamic_emitter", "dynamic_emitter_consistency",
             "§5.4 — filter consistency (NEES, NIS)", _CONSISTENCY, {}),
        ]),
}  # fmt: skip


def _sections(studies: dict[str, StudyData], out: Path) -> tuple[Section, ...]:
    """Draw every figure of :data:`_LAYOUT` (a missing study gives "not run" entries)."""
    sections = []
    for key, (title, intro, figs) in _LAYOUT.items():
        items = tuple(
            fn(studies[study], out, key=fkey, title=ftitle, caption=caption, **kw)
            for fn, study, fkey, ftitle, caption, kw in figs
        )
        sections.append(Section(key, title, intro, items))
    return tuple(sections)


DEFINITIONS = (
    _RMSE,
    "Late window: steps k > K/2 (K the last step). Late RMSE = sqrt(mean of err² over runs and late steps); late "
    "median = median of err there; stability = standard deviation over late steps of RMSE(k); lost track = final "
    "error > 10× the final median error.",
    "Bearing θ_i(k) = atan2(y_t − y_i, x_t − x_i): the true emitter seen from UAV i (paper eq 24, u_i = (cos θ_i, "
    "sin θ_i)); spread index S_n = |Σ_i exp(j n θ_i)|/M, 0 for a uniform angular array (eq 31 needs S_1 = S_2 = 0).",
    f"Orbit onset of a UAV: the first t from which, for {ORBIT_WINDOW} consecutive steps, its true range stays in "
    f"[{ORBIT_BAND[0]}, {ORBIT_BAND[1]}]·R_l and its bearing sweeps ≥ {ORBIT_SWEEP_DEG:g}° (a straight pass cannot "
    "stay in that annulus for 10 steps at 150 m/s: the longest chord is 1.27 km). t = (k − 1)T.",
    "Verdicts: holds; holds with correction (true once the printed formula or definition is corrected, see Errata); "
    "inconclusive (the 95% interval straddles the rule's threshold); inconclusive across seeds (the seeds of the "
    "study give different verdicts); differs (the measured behaviour departs from the statement); false "
    "(contradicted); not run (no results).",
    "Theorem rows: recomputed by the engine (tdoa.report.theory, the functions the tests in tests/theorems/ call) "
    "when the report is built; the verdict follows from those numbers by the rule in the row; derivations in "
    "docs/math.md. §5 rows: measured from the saved results only, with 95% percentile bootstrap intervals over "
    "runs (2000 resamples, fixed seed; paired over run ids when two policies share common random numbers).",
    "Extra seeds: results/seeds/<seed>/<study>/ (e.g. tdoa study distance_rule --seed 1 --out results/seeds/1) "
    "are judged alongside results/<study>/; figures show the primary seed only.",
)


def build_report(
    results_dir: str | Path,
    out_dir: str | Path,
    *,
    bench_json: str | Path | None = None,
    errata_md: str | Path | None = None,
) -> Path:
    """Build ``out_dir/index.html``, ``out_dir/report.md`` and ``out_dir/figures/`` from saved results.

    Parameters
    ----------
    results_dir
        Folder with one sub-folder per study (``results.parquet``, ``config.json``, ``manifest.json``).
        Missing studies are reported as not run.
    out_dir
        Output folder (created); stale ``figures/*.png`` are removed first.
    bench_json
        pytest-benchmark JSON (``reports/bench/latest.json``); None or absent: the performance
        section says how to produce it.
    errata_md
        The errata table (default: ``reports/errata.md`` of the checkout).

    Returns
    -------
    Path of ``index.html``.
    """
    t0 = time.perf_counter()
    results_dir, out = Path(results_dir), Path(out_dir)
    (out / "figures").mkdir(parents=True, exist_ok=True)
    for stale in (out / "figures").glob("*.png"):
        stale.unlink()
    root = repo_root()
    studies = load_studies(results_dir)
    sections = _sections(studies, out)
    claims = tuple(build_claims(studies))
    missing = tuple((sd.name, sd.spec.section, sd.reason or "") for sd in studies.values() if not sd.ok)
    banner = []
    if missing:
        banner.append(f"{len(missing)} of {len(studies)} studies not run: " + ", ".join(m[0] for m in missing) + ".")
    smoke = [sd.name for sd in studies.values() if sd.ok and sd.manifest.get("smoke")]
    if smoke:
        banner.append("Smoke results (a few runs and steps, not the paper's scale): " + ", ".join(smoke) + ".")
    errata_path = Path(errata_md) if errata_md else (root / "reports" / "errata.md" if root else None)
    errata = errata_path.read_text() if errata_path and errata_path.is_file() else "_reports/errata.md not found._"
    perf, perf_note = bench_table(Path(bench_json) if bench_json else None)
    me = manifest(seed=None, wall_time_s=None)
    provenance = (study_table(studies), versions_table(studies), parameter_table(studies), settings_table(studies))
    stamp = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
    built = (
        f"Built {stamp} in {time.perf_counter() - t0:.1f} s by tdoa {me['versions'].get('tdoa')} "
        f"at git {str(me.get('git_sha') or 'unknown')[:12]}"
    )
    report = Report(
        title="TDOA swarm localisation: reproduction report",
        built=built,
        results_dir=str(results_dir),
        banner=tuple(banner),
        missing=missing,
        claims=claims,
        sections=sections,
        errata_md=errata,
        provenance=provenance,
        performance=perf,
        performance_note=perf_note,
        definitions=DEFINITIONS,
        faults=fault_table(studies, sweep_faults(results_dir)),
        fault_notes=FAULT_NOTES,
        screenshots=tuple(p.relative_to(out).as_posix() for p in sorted((out / "screenshots").glob("*.png"))),
    )
    index = out / "index.html"
    markdown = render_markdown(report, out, root)
    atomic_write_bytes(out / "report.md", markdown.encode("utf-8"))
    atomic_write_bytes(index, render_html(report, out, root, markdown).encode("utf-8"))
    return index
