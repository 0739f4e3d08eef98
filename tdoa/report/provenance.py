"""Provenance tables (studies, package versions, every parameter) and the benchmark table.

Parameters are the scenarios of each study's ``config.json`` flattened to dotted keys
(``planner.u_max``); each key gets a source: ``paper`` (with the place), ``paper silent``
(a default this suite chose where the paper gives nothing; docs/math.md, "What the paper
leaves unspecified") or ``implementation`` (a solver or filter detail outside the paper's model).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from .data import StudyData, settings_of
from .fmt import num
from .model import Table

__all__ = ["SOURCES", "flatten", "parameter_table", "settings_table", "study_table", "versions_table", "bench_table"]

_P, _S, _I = "paper", "paper silent", "implementation"
_TABLE1 = ("planner.v0", "planner.T", "planner.u_max", "planner.R_h", "planner.R_l", "planner.c_h", "planner.c_l")

#: dotted key -> (kind, where / why).
SOURCES: dict[str, tuple[str, str]] = {
    **{k: (_P, "Table 1") for k in (*_TABLE1, "planner.gamma", "noise.snr0_db")},
    "name": (_I, "scenario label"),
    "uav_start": (_P, "§5 start (M = 4); M ≠ 4 is this suite's choice (paper silent)"),
    "heading_start": (_P, "§5: π/2 (north)"),
    "emitter_start": (_P, "Table 1; §5.4 x_t(1) = [0, 50/√2, 0, 50/√2]"),
    "emitter_accel_std": (_S, "§5.4 v(k) of eq (60) unspecified; 0 = straight line"),
    "noise.type": (_P, "§5.1 distance-independent; §5.2–5.4 eq (5)–(6)"),
    "noise.sigma": (_S, "§5.1 gives no value; σ = 10 m"),
    "noise.a": (_S, "never given; a/SNR0 = 100 m² (σ0 = 10 m)"),
    "noise.r0": (_S, "never given; r0 = R_l = 1000 m"),
    "planner.crlb_steps": (_P, "eq (51): tr J⁻¹ for k ≤ 3, then tr P"),
    "planner.variance_term": (_P, "eq (51) uses J = J1 + J2 (false: the J1-only ablation)"),
    "planner.constraints": (_P, "§5.1 turn rate only; §5.2 all of eq (52)–(56)"),
    "planner.turn_handling": (_I, "box bounds; 'clip' = the paper's Step 4"),
    "planner.viability": (_I, "viability wall (not in the paper)"),
    "planner.grid_levels": (_I, "interior-point grid levels"),
    "planner.refine_levels": (_I, "coordinate refinement lattice (0 = off)"),
    "planner.refine_sweeps": (_I, "coordinate refinement sweeps"),
    "planner.objective": (_S, "posterior = eq (51) (the paper preset); crlb = tr (mean over the horizon of J)⁻¹"),
    "planner.horizon": (_S, "planning horizon in steps (the paper: 1)"),
    "planner.horizon_stride": (_I, "steps between sampled horizon points"),
    "planner.horizon_max": (_I, "horizon extended to the steps the farthest UAV needs to reach R_l"),
    "planner.continuation": (_I, "path beyond R_l inside the horizon: orbit along the circle or project onto it"),
    "planner.orbit": (_I, "co-rotation rule near R_l (ccw, cw or none; not in the paper)"),
    "planner.orbit_zone": (_I, "width outside R_l where the co-rotation rule applies (none: 2ρ)"),
    "planner.range_sigma": (_I, "range margins widened by this many std of the predicted estimate"),
    "planner.range_margin_cap": (_I, "cap of that widening [m]"),
    "planner.max_iter": (_I, "L-BFGS-B refinement iterations (0 = off)"),
    "planner.transit": (_I, "far-field transit (fan: the suite's, static emitter; none: off; not in the paper)"),
    "planner.transit_angle": (_I, "the fan's outer UAVs fly this far off the estimated bearing [rad]"),
    "planner.transit_rtol": (_I, "the fan hands over once σ along the range < this × the estimate's distance"),
    "ekf.motion": (_P, "§3.2 static / §5.4 constant velocity (eq 60–61)"),
    "ekf.dt": (_P, "eq (61): ΔT = 1 s"),
    "ekf.update": (_S, "how the SDP fix feeds the EKF: eq (40) read as a position fix with covariance J⁻¹"),
    "ekf.variance_term": (
        _S,
        "the fix's covariance R in the filter: true = (J1 + J2)⁻¹, this suite's default "
        "(it assumes a/SNR0 known exactly); false = J1⁻¹, the paper preset",
    ),
    "ekf.fix_r_at": (_S, "where the fix covariance is evaluated"),
    "ekf.accumulate": (
        _S,
        "static emitter: the track moves to the maximum of the summed likelihood of its snapshots (20 exact, "
        "older ones expanded to second order) once the prediction and the refined covariance pass the range test "
        "(not in the paper)",
    ),
    "ekf.position_var": (_S, "EKF Q (static emitter)"),
    "ekf.accel_var": (_S, "EKF Q (constant velocity)"),
    "ekf.init_velocity_std": (_S, "EKF initial P (velocity)"),
    "ekf.init_inflation": (_S, "EKF initial P"),
    "init_std": (_S, "EKF initial P (position)"),
    "estimator": (
        _P,
        "§3.2: SDP (the paper preset); ml, the full-likelihood ML from the filter's prediction, is this suite's choice",
    ),
    "acquire": (
        _S,
        "fix before a track exists: global_ml, the global ML search of the full likelihood (this "
        "suite's choice); estimator, as while tracking (the paper preset: the SDP throughout)",
    ),
    "init_covariance": (
        _S,
        "EKF initial position covariance: likelihood, the second moment of the snapshot's "
        "normalised likelihood about the fix (this suite's choice); fix, the fix's reported "
        "covariance; fixed, init_std² I (the paper preset)",
    ),
    "planner.strategy": (
        _S,
        "trajectory, multi-step heading sequences to a UAA on R_l (this suite's choice); "
        "barrier, the one-step / horizon barrier planner (the paper preset, horizon 1)",
    ),
    "sdp_reweight": (_I, "extra SDP solves with Σ at the latest fix"),
    "n_steps": (_S, "episode length not stated"),
    "ref": (_P, "§4: UAV1 is the reference"),
    "gate": (_S, "chi-square gate of the fix innovation"),
    "max_fix_range": (_I, "fixes farther than R_h from the swarm are not used"),
    "reinit_after": (_S, "track restart after rejected fixes"),
    "ambiguous_fixes": (_S, "M = 3: a two-root fix is used once a track picks the root"),
}


def flatten(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested dicts to dotted keys; lists of points to a compact string."""
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten(v, key + "."))
        else:
            out[key] = v
    return out


def _show(key: str, v: Any) -> str:
    if isinstance(v, list):
        if v and all(isinstance(p, list) for p in v):
            return "; ".join("(" + ", ".join(num(c, 5) for c in p) + ")" for p in v)
        if v and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
            return ", ".join(num(x, 6) for x in v)
        return ", ".join(str(x) for x in v) if v else "(none)"
    if isinstance(v, bool) or v is None or isinstance(v, str):
        return str(v)
    if isinstance(v, float) and key.endswith(("u_max", "heading_start")):
        return f"{num(v, 6)} rad ({math.degrees(v):.4g}°)"
    return num(v, 6)


def parameter_table(studies: dict[str, StudyData]) -> Table:
    """One row per parameter; values grouped by the scenarios that share them."""
    values: dict[str, dict[str, list[str]]] = {}
    for sd in studies.values():
        for label, scen in sd.scenarios.items():
            where = sd.name if label == "default" else f"{sd.name}/{label}"
            for key, v in flatten(scen).items():
                if key.endswith(".type") and key != "noise.type":
                    continue
                values.setdefault(key, {}).setdefault(_show(key, v), []).append(where)
    rows = []
    for key in sorted(values, key=lambda k: (k.count("."), k)):
        groups = values[key]
        if len(groups) == 1:
            cell = next(iter(groups))
        else:
            cell = " | ".join(f"{v} [{', '.join(w)}]" for v, w in groups.items())
        kind, note = SOURCES.get(key, ("study setting", ""))
        rows.append((key, cell, kind, note))
    caption = (
        "Every parameter of every saved scenario (config.json). Source “paper silent”: the paper gives no value and "
        "this suite chose the default (docs/math.md, “What the paper leaves unspecified”); “implementation”: a "
        "detail of the solver or filter outside the paper's model."
    )
    return Table(("parameter", "value [SI]", "source", "note"), tuple(rows), caption)


def settings_table(studies: dict[str, StudyData]) -> Table:
    """Study-level settings of the studies without scenarios (grids, σ0 sweeps, ...), and the policy table."""
    rows = []
    for sd in studies.values():
        for key, v in flatten(settings_of(sd.config)).items():
            rows.append((sd.name, key, _show(key, v)))
        pols = sd.config.get("policies") if isinstance(sd.config, dict) else None
        if isinstance(pols, dict):
            for name, entry in pols.items():
                rows.append((sd.name, f"policies.{name}", json.dumps(entry, sort_keys=True)))
    return Table(("study", "setting", "value"), tuple(rows), "Study settings outside the scenarios (config.json).")


def _text(v: Any) -> str:
    return "" if v is None else str(v)


def study_table(studies: dict[str, StudyData]) -> Table:
    """One row per study: status, runs, steps, seed, smoke, wall time, git SHA, cores, policies."""
    rows = []
    for sd in studies.values():
        m = sd.manifest
        pols = sd.config.get("policies") if isinstance(sd.config, dict) else None
        if sd.ok and "policy" in sd.df.columns:
            pol_text = ", ".join(dict.fromkeys(sd.df["policy"].astype(str)))
        else:
            pol_text = ", ".join(pols) if isinstance(pols, dict) else ""
        rows.append(
            (
                sd.name,
                sd.spec.section,
                "ok" if sd.ok else f"not run ({sd.reason})",
                _text(m.get("runs", sd.runs if sd.ok else None)),
                _text(m.get("steps")),
                _text(m.get("seed")),
                _text(m.get("smoke")),
                num(m.get("wall_time_s"), 3, "s") if m.get("wall_time_s") is not None else "",
                str(m.get("git_sha") or "")[:12],
                _text(m.get("cores")),
                pol_text,
            )
        )
    cols = ("study", "paper", "status", "runs", "steps", "seed", "smoke", "wall time", "git SHA", "cores", "policies")
    return Table(cols, tuple(rows), "Manifests (tdoa.io.manifest) of the saved results.")


def versions_table(studies: dict[str, StudyData]) -> Table:
    """Package versions, Python and platform recorded by the manifests (differences listed per study)."""
    seen: dict[str, dict[str, list[str]]] = {}
    for sd in studies.values():
        m = sd.manifest
        items = dict(m.get("versions") or {})
        items.update({"python": m.get("python"), "platform": m.get("platform")})
        for pkg, ver in items.items():
            if ver is not None or m:
                seen.setdefault(pkg, {}).setdefault(str(ver), []).append(sd.name)
    rows = []
    for pkg, groups in seen.items():
        cell = next(iter(groups)) if len(groups) == 1 else "; ".join(f"{v} [{', '.join(s)}]" for v, s in groups.items())
        rows.append((pkg, cell))
    return Table(("package", "version"), tuple(rows), "Versions at the time each study ran.")


# benchmark name prefix -> (a rate from extra_info, else None for the time measured, target text, target value,
# larger is better). The time measured is extra_info["measured_s"] where a benchmark's round is not the unit its
# target counts (an episode for a per-step target), else the round's median.
_TARGETS = {
    "test_fim_batched_1e6_geometries": ("geometries_per_s_median", "≥ 2 M geometries/s", 2e6, True),
    "test_crlb_trace_batched_1e6_geometries": ("geometries_per_s_median", "≥ 2 M geometries/s", 2e6, True),
    "test_fim_single_geometry": (None, "≤ 30 µs", 30e-6, False),
    "test_crlb_trace_single_geometry": (None, "≤ 30 µs", 30e-6, False),
    "test_planner_step": (None, "≤ 2 ms", 2e-3, False),
    "test_monte_carlo_50x150x2": (None, "≤ 60 s", 60.0, False),
}


def _seconds(s: float) -> str:
    for scale, unit in ((1.0, "s"), (1e-3, "ms"), (1e-6, "µs")):
        if abs(s) >= scale or unit == "µs":
            return f"{s / scale:.3g} {unit}"
    return f"{s:g} s"  # pragma: no cover


#: Calibration workloads timed at the start and at the end of a benchmark run (tests/benchmarks).
_CALIBRATION = (
    ("python loop", "test_calibration_python_loop", "test_calibration_end_python_loop"),
    ("numpy small ops", "test_calibration_numpy_small_ops", "test_calibration_end_numpy_small_ops"),
)
#: End / start calibration ratio beyond which the report says the machine changed speed during the run.
DRIFT_RATIO = 1.2


def calibration_drift(medians: dict[str, float]) -> str:
    """What the calibration at the start and at the end of a run says about the machine's speed during it
    (``medians``: benchmark name -> median [s]); "" without both."""
    parts, ratios = [], []
    for label, start, end in _CALIBRATION:
        a, b = medians.get(start, math.nan), medians.get(end, math.nan)
        if math.isfinite(a) and math.isfinite(b) and a > 0.0:
            parts.append(f"{label} {_seconds(a)} / {_seconds(b)}")
            ratios.append(b / a)
    if not parts:
        return ""
    worst = max(ratios, key=lambda r: max(r, 1.0 / r))
    text = f"Calibration at the start / end of this run: {', '.join(parts)}. "
    if max(worst, 1.0 / worst) > DRIFT_RATIO:
        how = "slower" if worst > 1.0 else "faster"
        return text + (f"The machine ran up to {max(worst, 1.0 / worst):.2f}x {how} at the end: benchmarks late in "
                       "the run read that much off those early in it (the files run in name order).")  # fmt: skip
    return text + f"The machine's speed held within {DRIFT_RATIO:g}x during the run."


def bench_table(path: Path | None) -> tuple[Table | None, str]:
    """The benchmark table from a pytest-benchmark JSON, or None and how to produce one."""
    how = "No benchmark results: run `nox -s bench` (writes reports/bench/latest.json), then rebuild the report."
    if path is None or not Path(path).is_file():
        return None, how
    try:
        data = json.loads(Path(path).read_text())
        benches = data["benchmarks"]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        return None, f"{path} unreadable ({type(exc).__name__}). {how}"
    rows, medians = [], {}
    for b in benches:
        name = str(b.get("fullname") or b.get("name", "?")).split("::")[-1]
        median = medians[name] = float(b.get("stats", {}).get("median", math.nan))
        extra = b.get("extra_info") or {}
        base = name.split("[")[0]
        field_, target, goal, bigger = _TARGETS.get(base, (None, "", None, False))
        if "target_s" in extra:
            target, goal, bigger = f"≤ {_seconds(float(extra['target_s']))}", float(extra["target_s"]), False
        elif "target_us" in extra:
            target, goal, bigger = f"≤ {extra['target_us']:g} µs", float(extra["target_us"]) * 1e-6, False
        if field_ is not None:  # a rate: compared only if the benchmark recorded it
            value = float(extra.get(field_, math.nan))
            shown = f"{value / 1e6:.3g} M/s" if math.isfinite(value) else "not recorded"
            goal = goal if math.isfinite(value) else None
        else:
            value = float(extra.get("measured_s", median))
            shown = _seconds(value)
        meets = "" if goal is None else ("yes" if (value >= goal if bigger else value <= goal) else "no")
        rows.append((name, _seconds(median), shown, target, meets))
    commit = data.get("commit_info") or {}
    note = (
        f"pytest-benchmark JSON {path}, {data.get('datetime', '?')}, commit {str(commit.get('id', '?'))[:12]}"
        + (" (dirty tree)" if commit.get("dirty") else "")
        + f", {data.get('machine_info', {}).get('cpu', {}).get('count', '?')} cores. "
        "Targets: the benchmarks' extra_info, else the README's performance table. The calibration rows "
        "(fixed workloads) say how fast the machine was: this VM's speed drifts ~2x between runs."
    )
    drift = calibration_drift(medians)
    note = f"{note} {drift}" if drift else note
    table = Table(("benchmark", "median", "measured", "target", "meets"), tuple(rows), note)
    return table, note
