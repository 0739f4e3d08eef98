"""The reproduction report (tdoa.report): built from real smoke results where cheap, schema-exact synthetic
results for the rest; every figure is a referenced PNG, every claim has an allowed verdict, the HTML parses,
and missing studies give "not run" instead of a crash."""

from __future__ import annotations

import base64
import copy
import dataclasses
import html
import json
import re
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import studies
from studies.distance_rule import POLICIES as DISTANCE_RULE_POLICIES
from tdoa.estimators.efficiency import estimator_efficiency
from tdoa.fim import crlb_trace
from tdoa.geometry import uaa
from tdoa.io import manifest, save_results
from tdoa.metrics import orbit_onsets, rmse_per_step, uav_columns
from tdoa.noise import ConstantNoise
from tdoa.planner import formation_time
from tdoa.report import VERDICTS, build_report, load_studies, theory
from tdoa.report.__main__ import main as report_main
from tdoa.report.bootstrap import Interval, bootstrap, interval_verdict, median_ratio
from tdoa.report.claims import build_claims
from tdoa.report.claims_limits import SAFETY_STUDIES
from tdoa.report.claims_track import oracle_lost
from tdoa.report.data import scenarios_of
from tdoa.report.faults import fault_table, sweep_faults
from tdoa.report.figures_static import EFFICIENT_BAND, mse_ratio, target_bound
from tdoa.report.plotting import policy_color
from tdoa.report.provenance import SOURCES, bench_table, flatten
from tdoa.report.render import markdown_text
from tdoa.scenario import initial_positions, paper_scenario, scenario_to_dict
from tdoa.simulate import COLUMNS
from tdoa.sweep import FAULT_COLUMNS, FAULT_KINDS

R_L, V0 = 1000.0, 150.0

# --- schema-exact synthetic Monte Carlo results ----------------------------------------------------------------


def _episode(M: int, steps: int, *, moving: bool, decay: float, floor: float, scale: float, rng) -> dict:
    """UAVs fly straight at the emitter at v0, then orbit it on R_l (UAV1 reaches R_l at t ~ 63 s)."""
    k = np.arange(steps)
    vel = np.array([50 / np.sqrt(2), 50 / np.sqrt(2)]) if moving else np.zeros(2)
    truth = k[:, None] * vel
    start = initial_positions(M)
    rho0 = np.hypot(*start.T)
    phi0 = np.arctan2(start[:, 1], start[:, 0])
    rho = np.maximum(R_L, rho0[None, :] - V0 * k[:, None])
    arrive = (rho0 - R_L) / V0
    phi = phi0[None, :] + np.clip(k[:, None] - arrive[None, :], 0, None) * V0 / R_L
    uav = truth[:, None, :] + rho[..., None] * np.stack([np.cos(phi), np.sin(phi)], -1)
    err = scale * (1e4 * np.exp(-k / decay) + floor * (1 + 0.3 * np.abs(rng.standard_normal(steps))))
    ang = rng.uniform(0, 2 * np.pi, steps)
    est = truth + err[:, None] * np.stack([np.cos(ang), np.sin(ang)], -1)
    crlb = 1e9 * np.exp(-k / decay) + 100.0
    data = {
        "step": k + 1,
        "t": k.astype(float),
        "x_true": truth[:, 0],
        "y_true": truth[:, 1],
        "x_hat": est[:, 0],
        "y_hat": est[:, 1],
        "err": err,
        "x_fix": est[:, 0],
        "y_fix": est[:, 1],
        "fix_err": err,
        "crlb_trace": crlb,
        "crlb_trace_j1": 10 * crlb,
        "crlb_trace_est": crlb,
        "crlb_trace_track": crlb / (k + 1),
        "P_trace": 2 * crlb,
        "P_xx": crlb,
        "P_xy": 0.1 * crlb,
        "P_yy": crlb,
        "nees": np.full(steps, 2.0),
        "nis": np.full(steps, 2.0),
        "fim_eig_min": 1 / crlb,
        "fim_eig_max": 2 / crlb,
        **{f"margin_g{g}": np.full(steps, 100.0) for g in range(1, 5)},
        "margin_g1_true": np.full(steps, 100.0),
        "margin_g2_true": rho.min(axis=1) - R_L,
        "max_turn": np.full(steps, 0.2),
        "fix_status": np.full(steps, "ok"),
        "ekf_status": np.full(steps, "applied"),
        "plan_status": np.full(steps, "ok"),
        "log_objective": np.log(crlb),
        "t_estimate_s": np.full(steps, 0.005),
        "t_plan_s": np.full(steps, 0.003),
    }
    for i in range(M):
        data[f"x_uav{i}"], data[f"y_uav{i}"] = uav[:, i, 0], uav[:, i, 1]
        data[f"heading_uav{i}"] = phi[:, i] + np.pi / 2
    return data


_DECAY = {"planned": (10, 20), "planned_j1": (12, 30), "suite": (9, 15), "straight": (40, 300)}


def _save_mc(root: Path, study: str, arms: dict[str, tuple[int, tuple[str, ...]]], *, runs=2, steps=90, moving=False):
    """arms: scenario label -> (M, policies). planned errors fall faster and lower than straight; larger M lower."""
    rng = np.random.default_rng(0)
    frames, scen = [], {}
    for label, (M, pols) in arms.items():
        scen[label] = scenario_to_dict(paper_scenario(M, emitter="cv" if moving else "static"))
        for pol in pols:
            decay, floor = _DECAY[pol]
            for run in range(runs):
                ep = _episode(M, steps, moving=moving, decay=decay, floor=floor, scale=16 / M**2, rng=rng)
                frames.append(pd.DataFrame({"study": study, "policy": pol, "M": M, "run": run, **ep}))
    df = pd.concat(frames, ignore_index=True)
    base = [c for c in COLUMNS if c in df.columns]
    assert base == list(COLUMNS)  # the frame has every column of tdoa.simulate.COLUMNS, in order
    df = df[[*COLUMNS, *[c for c in df.columns if c not in COLUMNS]]]
    policies = {p: {"policy": p, "scenarios": [lab for lab, (_, ps) in arms.items() if p in ps]} for p in ("planned",)}
    config = {"study": study, "scenarios": scen, "policies": policies}
    meta = manifest(seed=0, wall_time_s=1.0, study=study, runs=runs, steps=steps, smoke=True)
    save_results(root / study, df, config, meta)


@pytest.fixture(scope="module")
def results(tmp_path_factory) -> Path:
    """Real smoke runs of angle_rule and static_geometry, the real efficiency sweep (tiny), the rest synthetic."""
    root = tmp_path_factory.mktemp("results")
    for name in ("angle_rule", "static_geometry"):
        assert studies.load(name).main(["--smoke", "--headless", "--out", str(root)]) == 0
    eff = estimator_efficiency(sigma0s=(1.0, 100.0), n_trials=3, seed=0, estimators=("closed_form", "sdp"))
    save_results(
        root / "estimator_efficiency", eff, {"study": "estimator_efficiency"}, manifest(seed=0, wall_time_s=0.1)
    )
    arms = {"default": (4, ("planned", "straight")), "j1_objective": (4, ("planned_j1",))}
    _save_mc(root, "distance_rule", {**arms, "suite": (4, ("suite",))}, runs=6)
    _save_mc(root, "swarm_size", {f"M{m}": (m, ("planned", "suite")) for m in (3, 4, 5)}, runs=6)
    dyn = {"default": (4, ("planned", "straight")), "suite": (4, ("suite",))}
    _save_mc(root, "dynamic_emitter", dyn, runs=6, moving=True)
    return root


@pytest.fixture(scope="module")
def built(results, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("report")
    bench = out.parent / "bench.json"
    bench.write_text(json.dumps({"benchmarks": [{"fullname": "t.py::test_planner_step", "stats": {"median": 1e-3}}]}))
    index = build_report(results, out, bench_json=bench)
    assert index == out / "index.html"
    return out


# --- HTML well-formedness -------------------------------------------------------------------------------------

_VOID = {"meta", "img", "br", "hr", "link", "input"}


class _Checker(HTMLParser):
    """Tag balance (every non-void element closed in order) and the data the tests look at."""

    def __init__(self):
        super().__init__(convert_charrefs=True)
        self.stack, self.errors, self.files, self.imgs, self.verdicts, self.ids = [], [], [], [], [], []
        self._in_verdict = False

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if "id" in a:
            self.ids.append(a["id"])
        if tag == "img" and "data-file" in a:
            self.files.append(a["data-file"])
        if tag == "img":
            self.imgs.append(a.get("src", ""))
        if tag == "strong" and "verdict" in (a.get("class") or "").split():
            self._in_verdict = True
        if tag not in _VOID:
            self.stack.append(tag)

    def handle_endtag(self, tag):
        if tag in _VOID:
            return
        if not self.stack or self.stack[-1] != tag:
            self.errors.append(f"</{tag}> closes {self.stack[-1:] or 'nothing'}")
            return
        self.stack.pop()

    def handle_data(self, data):
        if self._in_verdict:
            self.verdicts.append(data)
            self._in_verdict = False


def _parse(path: Path) -> _Checker:
    p = _Checker()
    p.feed(path.read_text(encoding="utf-8"))
    p.close()
    return p


# --- tests ----------------------------------------------------------------------------------------------------


def test_every_figure_is_a_png_referenced_in_html_and_markdown(built):
    html_text = (built / "index.html").read_text(encoding="utf-8")
    md = (built / "report.md").read_text(encoding="utf-8")
    pngs = sorted((built / "figures").glob("*.png"))
    assert len(pngs) >= 18  # every figure of the issue drew: Figs 1, 2, 4a-d, 5a-c, 6, 7a-b, efficiency, ablation
    p = _parse(built / "index.html")
    assert sorted(p.files) == sorted(f"figures/{f.name}" for f in pngs)
    embedded = {base64.b64decode(src.split(",", 1)[1]) for src in p.imgs if src.startswith("data:image/png;base64,")}
    for png in pngs:
        data = png.read_bytes()
        assert data.startswith(b"\x89PNG\r\n\x1a\n") and len(data) > 1000, png.name
        assert data in embedded, f"{png.name} not embedded in index.html"
        assert f"](figures/{png.name})" in md, f"{png.name} not referenced in report.md"
    for key in ("fig1_trj_surface", "fig2_optimal_geometry", "angle_rule_paths", "distance_rule_ablation",
                "swarm_size_rmse", "dynamic_emitter_paths", "estimator_efficiency", "distance_rule_consistency",
                "dynamic_emitter_consistency"):  # fmt: skip
        assert f"figures/{key}.png" in p.files, key
    assert "95% band of the median of n χ²₂ values" in md  # the consistency figures say what their band is
    assert "figure failed" not in html_text and "measurement failed" not in html_text
    assert not re.search(r"src=\"(https?:|file:|//)", html_text), "the page must not load anything external"


def test_html_parses_with_balanced_tags(built):
    p = _parse(built / "index.html")
    assert p.errors == []
    assert p.stack == []
    assert len(p.ids) == len(set(p.ids)), "duplicate element ids"
    for section in ("claims", "figures", "faults", "errata", "provenance", "performance", "definitions"):
        assert section in p.ids


def test_claims_have_allowed_verdicts_and_measured_values(results, built):
    claims = build_claims(load_studies(results))
    assert len({c.key for c in claims}) == len(claims)
    assert {c.verdict for c in claims} <= set(VERDICTS)
    by_key = {c.key: c for c in claims}
    for key in ("T1", "T2", "T3", "T4", "FIG1", "EQ37", "S51_SPREAD", "S52_ORBIT", "S53_M", "S54_TRACK", "ABL_J2"):
        assert key in by_key
    assert by_key["T2"].verdict == "false" and "+12%" in by_key["T2"].measured
    assert by_key["FIG1"].verdict == "holds with correction" and "(120°, 120°)" in by_key["FIG1"].measured
    # the synthetic §5.2 swarm reaches R_l at t = (10.8 km - 1 km) / 150 m/s ~ 65 s and then orbits
    assert by_key["S52_ORBIT"].verdict == "holds", by_key["S52_ORBIT"].measured
    assert by_key["S52_BEATS"].verdict == "holds" and by_key["ABL_J2"].verdict == "holds"
    assert by_key["S53_M"].verdict == "holds", by_key["S53_M"].measured
    assert [c.key for c in claims if c.verdict == "not run"] == []  # every study present, every claim measured
    p = _parse(built / "index.html")
    assert len(p.verdicts) == len(claims) and set(p.verdicts) <= set(VERDICTS)
    md = (built / "report.md").read_text(encoding="utf-8")
    assert md.count("| **") >= len(claims)
    assert "tests/theorems/test_theorem2_distance_rule.py" in md


def test_provenance_errata_and_performance_sections(built):
    md = (built / "report.md").read_text(encoding="utf-8")
    assert "planner.u_max" in md and "paper silent" in md and "noise.r0" in md
    assert "| (2) |" in md  # the errata table from reports/errata.md
    assert "test_planner_step" in md and "≤ 2 ms" in md
    html_text = (built / "index.html").read_text(encoding="utf-8")
    assert "<td>(2)</td>" in html_text


def test_every_saved_scenario_key_has_a_source():
    """Every key of a saved scenario (this suite's default and the paper preset) has a provenance entry; the new
    acquisition, initial covariance and planner strategy keys are marked as this suite's choices."""
    keys = set()
    for preset in ("suite", "paper"):
        keys |= {k for k in flatten(scenario_to_dict(paper_scenario(preset=preset))) if not k.endswith(".type")}
    assert keys <= set(SOURCES), sorted(keys - set(SOURCES))
    for key in ("acquire", "init_covariance", "planner.strategy", "ekf.variance_term"):
        assert key in keys and SOURCES[key][0] == "paper silent", key
    for key in ("acquire", "init_covariance", "planner.strategy"):
        assert "this suite's choice" in SOURCES[key][1], key
    assert "over-confident" not in SOURCES["ekf.variance_term"][1]


def test_missing_studies_give_not_run(results, tmp_path):
    """Missing, unreadable and UAV-less results: "not run" claims, "not run"/"not available" figures, no crash."""
    partial = tmp_path / "results"
    (partial / "static_geometry").mkdir(parents=True)
    for f in (results / "static_geometry").iterdir():
        (partial / "static_geometry" / f.name).write_bytes(f.read_bytes())
    (partial / "swarm_size").mkdir()
    (partial / "swarm_size" / "results.parquet").write_bytes(b"not a parquet file")
    df = pd.read_parquet(results / "distance_rule" / "results.parquet")
    df = df[[c for c in df.columns if "uav" not in c]]  # the frame before per-UAV columns existed
    save_results(partial / "distance_rule", df, json.loads((results / "distance_rule" / "config.json").read_text()), {})
    out = tmp_path / "out"
    build_report(partial, out, bench_json=tmp_path / "absent.json")
    claims = {c.key: c for c in build_claims(load_studies(partial))}
    for key in ("S51_SPREAD", "S51_DROP", "S51_BEATS", "S52_ORBIT", "S53_M", "S54_TRACK"):
        assert claims[key].verdict == "not run", key
    assert claims["S52_BEATS"].verdict == "holds"  # needs no UAV positions
    assert "unreadable" in claims["S53_M"].measured
    html_text = (out / "index.html").read_text(encoding="utf-8")
    md = (out / "report.md").read_text(encoding="utf-8")
    assert "Studies not run" in html_text and "Studies not run" in md
    for name in ("angle_rule", "swarm_size", "dynamic_emitter", "estimator_efficiency"):
        assert f"<code>{name}</code>" in html_text and f"`{name}`" in md
    assert "not run: no results folder" in html_text
    assert "not available: the results have no per-UAV columns" in html_text
    assert "nox -s bench" in md
    p = _parse(out / "index.html")
    assert p.errors == [] and p.stack == []
    assert sorted(p.files) == sorted(f"figures/{f.name}" for f in (out / "figures").glob("*.png"))
    expected = {"fig1_trj_surface", "fig2_optimal_geometry", "static_crlb_maps", "distance_rule_bounds"}
    drawn = {"distance_rule_rmse", "distance_rule_ablation", "distance_rule_consistency"}  # need no UAV positions
    assert drawn | expected == {Path(f).stem for f in p.files}


def test_numerical_faults_are_counted_per_study_and_policy(tmp_path):
    """Injected faults (3 solver_failed fixes in planned run 1, one singular EKF update in straight run 0) give
    exactly those counts in the report's fault table, 0 for every other kind; a sweep's faults.parquet adds its
    rows; studies not run say so; both the Markdown and the HTML page show the rows and each kind's meaning."""
    root = tmp_path / "results"
    _save_mc(root, "distance_rule", {"default": (4, ("planned", "straight"))}, steps=20)
    path = root / "distance_rule" / "results.parquet"
    df = pd.read_parquet(path)
    planned1 = df.index[(df.policy == "planned") & (df.run == 1)]
    df.loc[planned1[[2, 5, 9]], "fix_status"] = "solver_failed"
    df.loc[df.index[(df.policy == "straight") & (df.run == 0)][4], "ekf_status"] = "singular_fim"
    df.to_parquet(path, index=False)
    zero = dict.fromkeys(FAULT_COLUMNS, 0)
    sweep = pd.DataFrame([{"policy": "planned", "status": s, **zero} for s in ("ok", "failed")])
    sweep.loc[0, ["n_steps", "fix_failed", "n_faults"]] = [5, 2, 2]  # one episode with 2 failed fixes, one that raised
    (root / "sweeps" / "s1").mkdir(parents=True)
    sweep.to_parquet(root / "sweeps" / "s1" / "faults.parquet")
    table = fault_table(load_studies(root), sweep_faults(root))
    rows = {r[:2]: dict(zip(table.columns, r, strict=True)) for r in table.rows}
    planned, straight = rows["distance_rule", "planned"], rows["distance_rule", "straight"]
    assert (planned["runs"], planned["runs with a fault"], planned["steps"]) == (2, 1, 40)
    assert {k: planned[k] for k in FAULT_KINDS if planned[k]} == {"fix_failed": 3, "n_faults": 3}
    assert (straight["runs"], straight["runs with a fault"]) == (2, 1)
    assert {k: straight[k] for k in FAULT_KINDS if straight[k]} == {"ekf_singular": 1, "n_faults": 1}
    assert table.rows[-1] == ("sweep s1", "planned", 2, 2, 5, 2, 0, 0, 0, 0, 0, 0, 0, 0, 2)
    not_run = [r[:2] for r in table.rows if r[0] not in ("distance_rule", "sweep s1")]
    assert not_run == [(s, "not run (no results folder)") for s in ("angle_rule", "swarm_size", "dynamic_emitter")]

    out = tmp_path / "out"
    build_report(root, out, bench_json=tmp_path / "absent.json")
    md = (out / "report.md").read_text(encoding="utf-8")
    html_text = re.sub(r">\s+<", "><", (out / "index.html").read_text(encoding="utf-8"))
    assert "## Numerical faults" in md and '<a id="faults"></a></p><h2>Numerical faults</h2>' in html_text
    # policy, runs, runs with a fault, steps, then the kinds in FAULT_KINDS order (fix_failed first, n_faults last)
    planned_cells = ["planned", 2, 1, 40, 3, 0, 0, 0, 0, 0, 0, 0, 0, 3]
    straight_cells = ["straight", 2, 1, 40, 0, 0, 0, 1, 0, 0, 0, 0, 0, 1]
    for cells in (planned_cells, straight_cells):
        assert "| distance_rule | " + " | ".join(map(str, cells)) + " |" in md
        assert "<td>distance_rule</td>" + "".join(f"<td>{c}</td>" for c in cells) in html_text
    assert "| sweep s1 | planned | 2 | 2 | 5 | 2 |" in md
    for study in ("angle_rule", "swarm_size", "dynamic_emitter"):
        assert f"| {study} | not run (no results folder) |" in md
        assert f"<td>{study}</td><td>not run (no results folder)</td>" in html_text
    for kind, what in FAULT_KINDS.items():
        assert f"- `{kind}`: {markdown_text(what)}" in md
        assert f"<li><code>{kind}</code>: {html.escape(what, quote=False)}</li>" in html_text
    assert _parse(out / "index.html").errors == []


def test_cli_help_and_build(results, tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        report_main(["--help"])
    assert exc.value.code == 0
    assert "--results" in capsys.readouterr().out
    assert report_main(["--results", str(tmp_path / "none"), "--out", str(tmp_path / "o")]) == 0
    assert (tmp_path / "o" / "index.html").is_file() and (tmp_path / "o" / "report.md").is_file()


# --- the metrics the claims use -------------------------------------------------------------------------------


def _frame(uav: np.ndarray) -> pd.DataFrame:
    n = uav.shape[0]
    d = {"run": 0, "step": np.arange(1, n + 1), "t": np.arange(n, dtype=float), "x_true": 0.0, "y_true": 0.0}
    d |= {f"x_uav{i}": uav[:, i, 0] for i in range(uav.shape[1])} | {
        f"y_uav{i}": uav[:, i, 1] for i in range(uav.shape[1])
    }
    return pd.DataFrame(d)


def test_orbit_onset_detects_circling_not_a_straight_pass():
    """An approach then a circle on R_l from t = 63 s is an orbit onset at 63 s; a straight pass is none."""
    t = np.arange(120.0)
    r = np.maximum(R_L, 10_450.0 - V0 * t)  # reaches R_l at t = 63 s
    phi = np.pi + np.clip(t - 63.0, 0, None) * V0 / R_L
    circling = r[:, None] * np.stack([np.cos(phi), np.sin(phi)], -1)
    passing = np.stack([V0 * t - 9000.0, np.full_like(t, 950.0)], -1)  # crosses the annulus in a straight line
    on = orbit_onsets(_frame(np.stack([circling, passing], 1)), R_L)
    assert on.loc[on["uav"] == 0, "onset_t"].item() == 63.0
    assert np.isnan(on.loc[on["uav"] == 1, "onset_t"].item())


def test_rmse_and_column_conventions():
    df = pd.DataFrame({"policy": "p", "run": [0, 1, 0, 1], "step": [1, 1, 2, 2], "t": [0.0, 0, 1, 1],
                       "err": [3.0, 4.0, np.nan, 2.0]})  # fmt: skip
    rm = rmse_per_step(df)
    assert rm["rmse"].tolist() == pytest.approx([np.sqrt(12.5), 2.0]) and rm["n"].tolist() == [2, 1]
    assert [c[:2] for c in uav_columns(pd.DataFrame(columns=["uav0_x", "uav0_y", "uav1_x", "uav1_y"]))] == [
        ("uav0_x", "uav0_y"),
        ("uav1_x", "uav1_y"),
    ]
    bare = scenario_to_dict(paper_scenario())
    assert scenarios_of(bare) == {"default": bare}
    assert list(scenarios_of({"study": "s", "scenarios": {"M3": bare}, "policies": {}})) == ["M3"]
    assert scenarios_of({"study": "estimator_efficiency", "sigma0s": [1.0]}) == {}


def test_bench_table_absent_and_targets(tmp_path):
    table, note = bench_table(None)
    assert table is None and "nox -s bench" in note
    path = tmp_path / "b.json"
    path.write_text(json.dumps({"benchmarks": [
        {"fullname": "x::test_fim_batched_1e6_geometries[b]", "stats": {"median": 0.5},
         "extra_info": {"geometries_per_s_median": 2.5e6}},
        {"fullname": "x::test_sdp_resolve[clarabel]", "stats": {"median": 2e-3}, "extra_info": {"target_s": 1.5e-3}},
    ]}))  # fmt: skip
    table, note = bench_table(path)
    assert [r[3:] for r in table.rows] == [("≥ 2 M geometries/s", "yes"), ("≤ 1.5 ms", "no")]
    # a benchmark whose round is an episode compares its per-step figure (measured_s), not the round's median
    path.write_text(json.dumps({"benchmarks": [
        {"fullname": "x::test_closed_loop_fix_cost[ml]", "stats": {"median": 0.3},
         "extra_info": {"measured_s": 4.2e-4, "target_s": 5e-4}},
    ]}))  # fmt: skip
    table, _ = bench_table(path)
    assert table.rows == (("test_closed_loop_fix_cost[ml]", "300 ms", "420 µs", "≤ 500 µs", "yes"),)
    # a rate target without its rate recorded is not judged on the round's time
    path.write_text(json.dumps({"benchmarks": [
        {"fullname": "x::test_fim_batched_1e6_geometries", "stats": {"median": 0.5}, "extra_info": {}},
        {"fullname": "x::test_closed_loop_step", "stats": {"median": 0.3},
         "extra_info": {"measured_s": 2.5e-3, "target_s": 2e-3}},
    ]}))  # fmt: skip
    table, _ = bench_table(path)
    assert [r[2:] for r in table.rows] == [("not recorded", "≥ 2 M geometries/s", ""), ("2.5 ms", "≤ 2 ms", "no")]
    assert "Calibration at the start" not in note  # no calibration rows: nothing said


@pytest.mark.parametrize(
    ("end", "said"),
    [
        ((11.0e-3, 2.0e-3), "held within 1.2x"),  # 1.10x and 1.11x
        ((20.0e-3, 2.1e-3), "up to 2.00x slower at the end"),  # the python loop 2x, numpy 1.17x
        ((8.0e-3, 1.2e-3), "up to 1.50x faster at the end"),  # numpy 1.8 / 1.2 = 1.5x, the python loop 1.25x
    ],
)
def test_bench_note_compares_the_calibration_at_the_start_and_end_of_the_run(tmp_path, end, said):
    rows = [
        ("test_calibration_python_loop", 10.0e-3),
        ("test_calibration_numpy_small_ops", 1.8e-3),
        ("test_closed_loop_step", 0.2),
        ("test_calibration_end_python_loop", end[0]),
        ("test_calibration_end_numpy_small_ops", end[1]),
    ]
    path = tmp_path / "b.json"
    path.write_text(json.dumps({"benchmarks": [{"fullname": f"x::{n}", "stats": {"median": m}} for n, m in rows]}))
    _, note = bench_table(path)
    assert "Calibration at the start / end of this run: python loop 10 ms / " in note
    assert said in note, note


def _with_last_crlb(sd, values):
    """A copy of distance_rule whose suite rows at the last step have tr CRLB ``values`` (one per run)."""
    df = sd.df.copy()
    last = (df["step"] == df["step"].max()) & (df["policy"] == "suite")
    runs = df.loc[last, "run"].to_numpy()
    df.loc[last, "crlb_trace"] = np.asarray(values, float)[np.searchsorted(np.unique(runs), runs)]
    return dataclasses.replace(sd, df=df)


def _claim(studies_, key):
    return next(c for c in build_claims(studies_) if c.key == key)


def test_physical_limit_claim_compares_the_last_step_with_the_uaa_bound(results):
    """LIMIT_UAA: the 95% interval of the median tr CRLB of suite at the last step against 1.1x the UAA
    bound on R_l (100 m^2 for the Table 1 noise, M = 4): all runs at 105 m^2 hold, at 115 m^2 differ, half at 100
    and half at 130 m^2 (median 115, interval straddling 110) are inconclusive; without the policy: not run."""
    studies_ = load_studies(results)
    dr = studies_["distance_rule"]
    for values, verdict in (([105.0] * 6, "holds"), ([115.0] * 6, "differs"), ([100.0, 130.0] * 3, "inconclusive")):
        studies_["distance_rule"] = _with_last_crlb(dr, values)
        claim = _claim(studies_, "LIMIT_UAA")
        assert claim.verdict == verdict, claim.measured
        assert "UAA bound 100 m² = 110 m²" in claim.measured and "95% CI" in claim.measured
        assert "1.1 × bound" in claim.rule
    studies_["distance_rule"] = dataclasses.replace(dr, df=dr.df[dr.df["policy"] != "suite"])
    assert _claim(studies_, "LIMIT_UAA").verdict == "not run"


def test_a_verdict_that_changes_between_seeds_is_reported_as_such(results):
    """Extra seeds (results/seeds/<seed>/<study>/): the same verdict at every seed stands; a verdict that
    changes between seeds becomes "inconclusive across seeds", and every seed's interval is shown."""
    studies_ = load_studies(results)
    dr = _with_last_crlb(studies_["distance_rule"], [105.0] * 6)
    same = dataclasses.replace(dr, manifest={**dr.manifest, "seed": 1})
    other = dataclasses.replace(_with_last_crlb(dr, [150.0] * 6), manifest={**dr.manifest, "seed": 2})
    studies_["distance_rule"] = dataclasses.replace(dr, replicas=(same,))
    claim = _claim(studies_, "LIMIT_UAA")
    assert claim.verdict == "holds" and claim.seeds == (0, 1)
    studies_["distance_rule"] = dataclasses.replace(dr, replicas=(same, other))
    claim = _claim(studies_, "LIMIT_UAA")
    assert claim.verdict == "inconclusive across seeds" and claim.seeds == (0, 1, 2)
    assert "Seed 0 (holds)" in claim.measured and "Seed 2: differs, median tr CRLB" in claim.measured


def test_extra_seed_folders_are_loaded_as_replicas(results, tmp_path):
    """results/seeds/<seed>/<study>/ is attached to results/<study>/ as a replica; its manifest gives the seed."""
    root = tmp_path / "results"
    (root / "seeds" / "3").mkdir(parents=True)
    for dst in (root / "dynamic_emitter", root / "seeds" / "3" / "dynamic_emitter"):
        dst.mkdir()
        for f in (results / "dynamic_emitter").iterdir():
            (dst / f.name).write_bytes(f.read_bytes())
    meta = json.loads((root / "seeds" / "3" / "dynamic_emitter" / "manifest.json").read_text())
    (root / "seeds" / "3" / "dynamic_emitter" / "manifest.json").write_text(json.dumps({**meta, "seed": 3}))
    sd = load_studies(root)["dynamic_emitter"]
    assert [r.seed for r in sd.replicas] == [3] and sd.seed == 0
    track = _claim(load_studies(root), "S54_TRACK")
    assert track.seeds == (0, 3) and track.verdict == "holds"


def test_theorem_verdicts_follow_their_numbers(results, monkeypatch):
    """The theorem rows are computed, not fixed: if Theorem 2's +12% became -12% its verdict flips to holds;
    a reference dependence in Theorem 1, or a layout beating the UAA in Theorem 3, makes them false."""
    studies_ = load_studies(results)
    real = theory.theorem2_evidence()
    assert real.numbers["change"] == pytest.approx(0.12, abs=0.005)
    assert _claim(studies_, "T2").verdict == "false" and "+12%" in _claim(studies_, "T2").measured
    flipped = theory.Evidence({**real.numbers, "change": -0.12}, real.text.replace("+12%", "-12%"))
    monkeypatch.setattr(theory, "theorem2_evidence", lambda: flipped)
    assert _claim(studies_, "T2").verdict == "holds"
    t1 = theory.theorem1_evidence()
    monkeypatch.setattr(theory, "theorem1_evidence", lambda: theory.Evidence({**t1.numbers, "ref_spread": 1e-3}))
    assert _claim(studies_, "T1").verdict == "false"
    assert theory.theorem3_verdict({"random_min_ratio": 0.99, "bound_gap": 0.0, "printed_ratio": 2.0}) == "false"
    assert theory.figure1_verdict({"printed_unique_120": 1.0, "corrected_unique_120": 1.0}) == "holds"

    def broken():
        raise RuntimeError("engine broke")

    monkeypatch.setattr(theory, "theorem4_evidence", broken)
    t4 = _claim(studies_, "T4")
    assert t4.verdict == "not run" and "engine broke" in t4.measured


def test_every_row_shows_its_rule_and_every_simulated_row_an_interval(results, built):
    """No verdict without its rule in the table; each measured §5 row carries a 95% interval."""
    claims = build_claims(load_studies(results))
    md = (built / "report.md").read_text(encoding="utf-8")
    for c in claims:
        assert c.rule, c.key
        assert markdown_text(c.rule) in md, c.key
        if c.key.startswith(("S5", "ABL", "LIMIT")) and c.verdict != "not run":
            assert "95% CI" in c.measured, c.key
    html_text = (built / "index.html").read_text(encoding="utf-8")
    assert "MATH.md" not in md and "MATH.md" not in html_text


def test_bootstrap_interval_is_seeded_and_the_rule_has_three_outcomes():
    """Same runs, same interval; an interval below, across or above the threshold gives holds/inconclusive/differs."""
    rng = np.random.default_rng(0)
    a, b = rng.lognormal(0, 1, 40), rng.lognormal(0.5, 1, 40)
    one, two = bootstrap(median_ratio, a, b), bootstrap(median_ratio, a, b)
    assert one == two and one.lo < one.value < one.hi
    assert interval_verdict(Interval(0.5, 0.4, 0.9, 10), 1.0) == "holds"
    assert interval_verdict(Interval(1.0, 0.8, 1.2, 10), 1.0) == "inconclusive"
    assert interval_verdict(Interval(1.5, 1.1, 1.9, 10), 1.0) == "differs"
    assert interval_verdict(Interval(0.7, 0.6, 0.8, 10), 0.5, claimed="above") == "holds"
    # a paired comparison of identical arms is exactly 1 in every resample
    same = bootstrap(median_ratio, a, a)
    assert (same.lo, same.value, same.hi) == (1.0, 1.0, 1.0)


def test_screenshots_are_linked_when_present(results, tmp_path):
    """reports/out/screenshots/*.png (written by nox -s screenshots) get a Screenshots section, linked not embedded."""
    out = tmp_path / "out"
    (out / "screenshots").mkdir(parents=True)
    (out / "screenshots" / "report_1400.png").write_bytes(b"\x89PNG\r\n\x1a\n" + b"0" * 2000)
    build_report(tmp_path / "none", out, bench_json=tmp_path / "absent.json")
    md = (out / "report.md").read_text(encoding="utf-8")
    html_text = (out / "index.html").read_text(encoding="utf-8")
    assert "## Screenshots" in md and "](screenshots/report_1400.png)" in md
    assert 'src="screenshots/report_1400.png"' in html_text and 'href="#screenshots"' in html_text


def test_efficiency_each_estimator_against_its_own_bound():
    """Mean-only estimators are judged on CRLB(J1), the full-likelihood ML on CRLB(J1 + J2), as MSE ratios."""
    frame = pd.DataFrame({"estimator": ["sdp", "closed_form", "ml"], "rmse": [20.0, 20.0, 20.0],
                          "crlb_rmse": [10.0, 10.0, 10.0], "crlb_rmse_j1": [40.0, 40.0, 40.0]})  # fmt: skip
    assert mse_ratio(frame).tolist() == [0.25, 0.25, 4.0]
    assert [target_bound(e) for e in frame["estimator"]] == ["j1", "j1", "j1j2"]
    assert EFFICIENT_BAND == (0.5, 2.0)  # a factor 2 in MSE, not in RMSE


def _with_suite_reach(sd, reach, *, scale=1.0):
    """distance_rule with suite's tr CRLB 1e4 m^2 before step reach[run] and 100 m^2 from it on (None: never),
    its start layout scaled by ``scale`` about the emitter (a nearer start forms the UAA sooner)."""
    df = sd.df.copy()
    suite = df["policy"] == "suite"
    first = df["run"].map(lambda r: np.inf if reach[r] is None else reach[r])
    df.loc[suite, "crlb_trace"] = np.where(df.loc[suite, "step"] >= first[suite], 100.0, 1e4)
    config = copy.deepcopy(sd.config)
    for scen in config["scenarios"].values():
        scen["uav_start"] = [[scale * x, scale * y] for x, y in scen["uav_start"]]
    return dataclasses.replace(sd, df=df, config=config)


def test_formation_claim_compares_the_first_step_at_the_limit_with_the_formation_bound(results):
    """LIMIT_FORMATION: k* = first step with tr CRLB <= 1.2 x the UAA bound (never: K + 1 = 91), k_f = 1 +
    formation_time(start, pi/2 headings, emitter).steps; holds if the CI of median(k*) - k_f is <= 20, differs
    if above 20, else inconclusive."""
    studies_ = load_studies(results)
    dr = studies_["distance_rule"]
    scen = paper_scenario()
    for scale in (1.0, 0.5):
        k_f = 1 + formation_time(scale * scen.start_positions, np.full(4, np.pi / 2), np.zeros(2), scen.planner).steps
        if scale == 1.0:  # the paper's start: K + 1 - k_f <= 20, so even never reaching the limit holds
            assert 91 - k_f <= 20
            cases = [([k_f + 5] * 6, "holds"), ([None] * 6, "holds")]
        else:
            assert 91 - k_f > 25
            cases = [([k_f + 15] * 6, "holds"), ([k_f + 25] * 6, "differs"), ([None] * 6, "differs"),
                     ([k_f + 10, None] * 3, "inconclusive")]  # fmt: skip
        for reach, verdict in cases:
            studies_["distance_rule"] = _with_suite_reach(dr, dict(enumerate(reach)), scale=scale)
            claim = _claim(studies_, "LIMIT_FORMATION")
            assert claim.verdict == verdict, (scale, reach, claim.measured)
            assert f"k_f = {k_f} " in claim.measured and "95% CI" in claim.measured
            assert "K + 1" in claim.rule
    studies_["distance_rule"] = dataclasses.replace(dr, df=dr.df[dr.df["policy"] != "suite"])
    assert _claim(studies_, "LIMIT_FORMATION").verdict == "not run"


def test_swarm_limit_claim_needs_every_M_within_its_uaa_bound(results):
    """S53_LIMIT: per M the CI of suite's median tr CRLB at step K against 1.1 x tr CRLB of a UAA of M on R_l
    (400/M m^2 for the Table 1 noise); all M at 1.05 x hold, one M at 1.15 x differs."""
    studies_ = load_studies(results)
    sw = studies_["swarm_size"]
    bounds = {M: crlb_trace(uaa(M, 1000.0), np.zeros(2), paper_scenario(M).noise) for M in (3, 4, 5)}
    for M, b in bounds.items():
        assert b == pytest.approx(400.0 / M, rel=1e-4)  # 400/M from J1 alone; J2 moves it below 1e-4
    for factors, verdict in (({3: 1.05, 4: 1.05, 5: 1.05}, "holds"), ({3: 1.05, 4: 1.15, 5: 1.05}, "differs")):
        df = sw.df.copy()
        last = (df["step"] == df["step"].max()) & (df["policy"] == "suite")
        df.loc[last, "crlb_trace"] = df.loc[last, "M"].map({m: f * bounds[m] for m, f in factors.items()})
        studies_["swarm_size"] = dataclasses.replace(sw, df=df)
        claim = _claim(studies_, "S53_LIMIT")
        assert claim.verdict == verdict, claim.measured
        assert all(f"M = {m}: median tr CRLB" in claim.measured for m in (3, 4, 5))
    studies_["swarm_size"] = dataclasses.replace(sw, df=sw.df[sw.df["policy"] != "suite"])
    assert _claim(studies_, "S53_LIMIT").verdict == "not run"


def test_moving_limit_and_suite_tracking_claims_of_the_dynamic_emitter(results):
    """S54_LIMIT: the LIMIT_UAA rule on dynamic_emitter (the UAA bound about the moving emitter is the static
    one, 100 m^2, since the CRLB depends only on the geometry relative to it). S54_SUITE: the tracking-window
    median error ratio suite/planned, paired by run; the synthetic suite errors decay faster (holds), swapped
    errors give the reciprocal ratio (differs)."""
    studies_ = load_studies(results)
    dyn = studies_["dynamic_emitter"]
    for values, verdict in (([105.0] * 6, "holds"), ([115.0] * 6, "differs")):
        studies_["dynamic_emitter"] = _with_last_crlb(dyn, values)
        claim = _claim(studies_, "S54_LIMIT")
        assert claim.verdict == verdict and "UAA bound 100 m² = 110 m²" in claim.measured, claim.measured
    studies_["dynamic_emitter"] = dyn
    claim = _claim(studies_, "S54_SUITE")
    assert claim.verdict == "holds" and "ratio suite/planned" in claim.measured, claim.measured
    assert "median over runs (suite) / median over runs (planned)" in claim.rule
    df = dyn.df.copy()
    df["policy"] = df["policy"].map({"suite": "planned", "planned": "suite"}).fillna(df["policy"])
    studies_["dynamic_emitter"] = dataclasses.replace(dyn, df=df)
    assert _claim(studies_, "S54_SUITE").verdict == "differs"


def test_safety_claim_counts_every_violation_of_the_default_method(results):
    """SAFETY: a count over every suite run of distance_rule (with its seeds), swarm_size and dynamic_emitter:
    none holds; one step inside R_l of the truth, one pair closer than c_l or one turn above u_max differs; the
    paper's planner is counted but does not decide."""
    studies_ = load_studies(results)
    claim = _claim(studies_, "SAFETY")
    assert claim.verdict == "holds", claim.measured
    assert claim.measured.startswith("suite: 0 steps inside R_l") and claim.runs == 6
    u_max = paper_scenario().planner.u_max
    sw = studies_["swarm_size"]
    for column, value, text in (
        ("margin_g2_true", -1.0, "suite: 1 steps inside R_l of the true emitter (in 1 runs)"),
        ("margin_g4", -1.0, "1 UAV-pair steps closer than c_l"),
        ("max_turn", u_max * (1 + 1e-6), "1 turns above u_max"),
    ):
        df = sw.df.copy()
        row = df.index[(df["policy"] == "suite") & (df["run"] == 2)][40]
        df.loc[row, column] = value
        studies_["swarm_size"] = dataclasses.replace(sw, df=df)
        claim = _claim(studies_, "SAFETY")
        assert claim.verdict == "differs" and text in claim.measured, claim.measured
    df = sw.df.copy()
    df.loc[df["policy"] == "planned", "margin_g2_true"] = -1.0
    df.loc[df["policy"] == "suite", "max_turn"] = u_max  # exactly u_max is allowed
    studies_["swarm_size"] = dataclasses.replace(sw, df=df)
    claim = _claim(studies_, "SAFETY")
    assert claim.verdict == "holds" and "The paper's planner (reported only): " in claim.measured
    assert "fan transit" not in claim.measured  # no no_fan arm in these results: no counts claimed for it
    dr = studies_["distance_rule"]
    no_fan = dr.df[dr.df["policy"] == "suite"].assign(policy="no_fan")
    no_fan.loc[no_fan.index[40], "margin_g2_true"] = -1.0
    studies_["distance_rule"] = dataclasses.replace(dr, df=pd.concat([dr.df, no_fan], ignore_index=True))
    claim = _claim(studies_, "SAFETY")  # the no_fan arm is reported, it does not decide
    assert claim.verdict == "holds", claim.measured
    assert "fan transit (the no_fan arm, reported only; distance_rule seed 0): 1 steps inside R_l (in 1 runs)" in (
        claim.measured
    ), claim.measured


def test_safety_claim_counts_a_run_once_and_by_its_swarm_size(results):
    """SAFETY counts episodes: runs of different swarm sizes with the same run index are different runs, and an
    episode that two studies both fly is counted once, its steps too. The fixture draws swarm_size's M = 4 suite runs
    at the same point of its random stream as distance_rule's suite runs, so they are equal, as in the real studies
    (swarm_size's M = 4 cell is distance_rule's seed 0)."""
    studies_ = load_studies(results)
    sw, dr = studies_["swarm_size"], studies_["distance_rule"]
    suite_rows = sum(int((studies_[n].df["policy"] == "suite").sum()) for n in SAFETY_STUDIES)
    twins = sw.df[(sw.df["policy"] == "suite") & (sw.df["M"] == 4)]
    dr_suite = dr.df[dr.df["policy"] == "suite"]
    np.testing.assert_array_equal(twins["err"].to_numpy(), dr_suite["err"].to_numpy())
    runs_text = r"over (\d+) steps of (\d+) distinct runs"
    steps, runs = map(int, re.search(runs_text, _claim(studies_, "SAFETY").measured).groups())
    assert steps == suite_rows - len(twins)
    df = sw.df.copy()
    suite = df["policy"] == "suite"
    for M in (3, 5):  # run 2 of two swarm sizes: two runs, not one
        df.loc[df.index[suite & (df["M"] == M) & (df["run"] == 2)][40], "margin_g2_true"] = -1.0
    studies_["swarm_size"] = dataclasses.replace(sw, df=df)
    claim = _claim(studies_, "SAFETY")
    assert "suite: 2 steps inside R_l of the true emitter (in 2 runs)" in claim.measured, claim.measured
    copy = dr.df.assign(M=99)  # distance_rule's episodes again, under another label: the same outcomes
    studies_["swarm_size"] = dataclasses.replace(sw, df=pd.concat([df, copy], ignore_index=True))
    assert _claim(studies_, "SAFETY").measured == claim.measured
    row = copy.index[copy["policy"] == "suite"][40]
    copy.loc[row, "err"] += 1.0  # that run is a different episode now
    n = int(((copy["policy"] == "suite") & (copy["run"] == copy.loc[row, "run"])).sum())
    studies_["swarm_size"] = dataclasses.replace(sw, df=pd.concat([df, copy], ignore_index=True))
    final = re.search(runs_text, _claim(studies_, "SAFETY").measured).groups()
    assert tuple(map(int, final)) == (steps + n, runs + 1)


def test_every_study_policy_has_its_own_colour():
    """The policies the studies save (planned, straight, planned_j1, suite, horizon) get fixed, distinct colours,
    and a policy without a fixed colour never takes one of theirs."""
    fixed = [policy_color(p) for p in DISTANCE_RULE_POLICIES]
    assert len(set(fixed)) == len(DISTANCE_RULE_POLICIES)
    assert policy_color("suite", 3) == policy_color("suite", 0)  # the same colour whatever the drawing order
    assert not {policy_color("other", j) for j in range(10)} & set(fixed)


def test_efficiency_mse_ratio_counts_every_fix_against_its_own_bound():
    """The efficiency figure's MSE is over every finite fix (rmse_all), not the few 'ok' ones, and each
    estimator is divided by its own bound: J1 for the mean-only estimators, J1 + J2 for ML."""
    from tdoa.report.figures_static import mse_ratio

    frame = pd.DataFrame(
        {
            "estimator": ["sdp", "ml"],
            "rmse": [10.0, 10.0],  # over 'ok' fixes only: must not be used
            "rmse_all": [200.0, 60.0],
            "crlb_rmse": [50.0, 50.0],  # sqrt tr CRLB(J1 + J2)
            "crlb_rmse_j1": [400.0, 400.0],  # sqrt tr CRLB(J1)
        }
    )
    np.testing.assert_allclose(mse_ratio(frame), [(200.0 / 400.0) ** 2, (60.0 / 50.0) ** 2], rtol=1e-15)


def test_consistency_claim_judges_the_acquisition_nees_against_the_chi2_band(results):
    """TRACK_NEES: NEES 1 over steps 2-30 in every suite run holds, 20 differs, half of the runs at 1 and half at
    20 (median straddling 7.38) is inconclusive; steps outside 2-30 do not count."""
    studies_ = load_studies(results)
    dr = studies_["distance_rule"]
    for per_run, verdict in (([1.0] * 6, "holds"), ([20.0] * 6, "differs"), ([1.0, 20.0] * 3, "inconclusive")):
        df = dr.df.copy()
        suite = df["policy"] == "suite"
        df.loc[suite, "nees"] = df.loc[suite, "run"].map(dict(enumerate(per_run)))
        df.loc[suite & (df["step"] > 30), "nees"] = 1e6  # outside the window
        studies_["distance_rule"] = dataclasses.replace(dr, df=df)
        claim = _claim(studies_, "TRACK_NEES")
        assert claim.verdict == verdict, claim.measured
        assert "median NEES over steps 2–30" in claim.measured


def test_lost_track_claim_counts_long_blocks_above_200_m_after_step_30(results):
    """TRACK_LOST: one suite run 300 m off over steps 31-41 (11 steps) differs, over 31-40 (10 steps) or before
    step 31 holds; the consistent count only counts the block when 300 m exceeds 3 sqrt(tr P)."""
    studies_ = load_studies(results)
    dr = studies_["distance_rule"]
    for steps, p_trace, verdict, consistent in (
        (range(31, 42), 100.0, "differs", 1),
        (range(31, 42), 1e5, "differs", 0),
        (range(31, 41), 100.0, "holds", 0),
        (range(10, 31), 100.0, "holds", 0),
    ):
        df = dr.df.copy()
        suite = df["policy"] == "suite"
        df.loc[suite, "err"] = 1.0
        df.loc[suite, "P_trace"] = p_trace
        df.loc[suite & (df["run"] == 2) & df["step"].isin(list(steps)), "err"] = 300.0
        studies_["distance_rule"] = dataclasses.replace(dr, df=df)
        claim = _claim(studies_, "TRACK_LOST")
        assert claim.verdict == verdict, claim.measured
        n = 1 if verdict == "differs" else 0
        assert claim.measured.startswith(f"{n} of 6 runs above 200 m"), claim.measured
        assert f"√tr P)) {consistent} of 6" in claim.measured, claim.measured


def test_lost_track_claim_reports_the_no_fan_arm_beside_the_default(results):
    """TRACK_LOST: with a ``no_fan`` arm in the frame (the default method without its far-field transit) the row's
    first sentence (the one the across-seeds row keeps for every seed) adds its literal count and the bound
    estimator's on its paths; the verdict stays the default method's. Without it, no such clause."""
    studies_ = load_studies(results)
    dr = studies_["distance_rule"]
    assert "far-field fan transit" not in _claim(studies_, "TRACK_LOST").measured
    df = dr.df.copy()
    df.loc[df["policy"] == "suite", "err"] = 1.0
    no_fan = df[df["policy"] == "suite"].assign(policy="no_fan")
    no_fan.loc[no_fan["run"].isin([1, 4]) & no_fan["step"].between(31, 45), "err"] = 500.0
    studies_["distance_rule"] = dataclasses.replace(dr, df=pd.concat([df, no_fan], ignore_index=True))
    claim = _claim(studies_, "TRACK_LOST")
    assert claim.verdict == "holds", claim.measured
    assert "; without the far-field fan transit" in claim.measured.split(". ")[0], claim.measured
    assert "the method loses 2 of 6 runs by the literal rule" in claim.measured, claim.measured
    assert "an estimator at the track bound on those paths would lose" in claim.measured, claim.measured


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_bound_claim_holds_at_the_bound_and_differs_three_times_off(results, seed):
    """TRACK_BOUND (and §5.4's): errors drawn at the bound (e ~ N(0, tr B / 2 I_2), so E err^2 = tr B) hold in
    every window; the same errors against a bound 9x smaller (RMSE 3x off) differ; no column: not run."""
    studies_ = load_studies(results)
    rng = np.random.default_rng(seed)
    for study, key in (("distance_rule", "TRACK_BOUND"), ("dynamic_emitter", "S54_TRACK_BOUND")):
        sd = studies_[study]
        df = sd.df.copy()
        suite = df["policy"] == "suite"
        B = 1e4 * np.exp(-df.loc[suite, "step"].to_numpy() / 20.0) + 1.0
        df.loc[suite, "crlb_trace_track"] = B
        df.loc[suite, "err"] = np.hypot(*rng.normal(0.0, np.sqrt(B / 2.0), (2, B.size)))
        for scale, verdict in ((1.0, "holds"), (1 / 9, "differs")):
            df2 = df.copy()
            df2.loc[suite, "crlb_trace_track"] = scale * B
            studies_[study] = dataclasses.replace(sd, df=df2)
            claim = _claim(studies_, key)
            assert claim.verdict == verdict, claim.measured
            assert claim.measured.count("steps ") == 3, claim.measured  # 31-50, 51-70, 71-90 of the 90-step frames
        studies_[study] = dataclasses.replace(sd, df=df.drop(columns="crlb_trace_track"))
        assert _claim(studies_, key).verdict == "not run"
        studies_[study] = sd


def test_oracle_lost_count_is_zero_for_a_tiny_bound_and_every_run_for_a_huge_one(results):
    """An estimator at the track bound is never lost when the noise is 1 cm (bound ~1e-4 m^2) and always lost when
    it is 10 km: the share of its error records counted lost is 0 in every run, then 1 in every run; the TRACK_LOST
    text reports that expected count."""
    studies_ = load_studies(results)
    dr = studies_["distance_rule"]
    g = dr.df[dr.df["policy"] == "suite"].sort_values(["run", "step"])
    tiny = oracle_lost(g, dataclasses.replace(paper_scenario(), noise=ConstantNoise(0.01)))
    huge = oracle_lost(g, dataclasses.replace(paper_scenario(), noise=ConstantNoise(1e4)))
    np.testing.assert_array_equal(tiny, np.zeros(6))
    np.testing.assert_array_equal(huge, np.ones(6))
    config = copy.deepcopy(dr.config)
    for label in config["scenarios"]:  # the synthetic policy table does not name suite's scenario: any is used
        config["scenarios"][label] = scenario_to_dict(dataclasses.replace(paper_scenario(), noise=ConstantNoise(1e4)))
    studies_["distance_rule"] = dataclasses.replace(dr, config=config)
    claim = _claim(studies_, "TRACK_LOST")
    assert "track bound (any estimator fusing every snapshot so far) would count 6 (95% CI 6–6" in claim.measured, (
        claim.measured
    )
