"""Every study's smoke run: folder layout, recording contents read back, RMSE against the saved results,
``rerun rrd verify``, same seed -> ``rerun rrd compare`` equal; and the ``tdoa`` commands around them."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from rerun.chunk import RrdReader

import studies
from studies import _cli
from tdoa.cli import main as tdoa_main
from tdoa.rerun_log import SIGMA0_LOG_TIMELINE, series_names

_NEXT_TO_PYTHON = Path(sys.executable).with_name("rerun")
RERUN_CLI = str(_NEXT_TO_PYTHON) if _NEXT_TO_PYTHON.exists() else shutil.which("rerun")

MONTE_CARLO = ("angle_rule", "distance_rule", "swarm_size", "dynamic_emitter")
SEED = 5


@pytest.fixture(scope="module")
def smoke(tmp_path_factory) -> dict[str, tuple[Path, Path]]:
    """Each study's smoke run twice with the same seed, into two result folders."""
    out = {}
    a, b = tmp_path_factory.mktemp("a"), tmp_path_factory.mktemp("b")
    for name in (*MONTE_CARLO, "estimator_efficiency"):
        for root in (a, b):
            assert studies.load(name).main(["--smoke", "--headless", "--seed", str(SEED), "--out", str(root)]) == 0
        out[name] = (a / name, b / name)
    return out


def _chunks(rrd: Path):
    return RrdReader(rrd).stream().to_chunks()


def _rows(chunks, path: str, component: str) -> dict[int, object]:
    rows = {}
    for c in chunks:
        if c.entity_path == path and not c.is_static:
            batch = c.to_record_batch()
            rows.update(zip(batch.column("step").to_pylist(), batch.column(component).to_pylist(), strict=True))
    return rows


@pytest.mark.parametrize("name", MONTE_CARLO)
def test_layout_config_and_rows(smoke, name):
    folder, _ = smoke[name]
    for f in ("results.parquet", "config.json", "manifest.json", f"{name}.rrd"):
        assert (folder / f).is_file(), f
    man = json.loads((folder / "manifest.json").read_text())
    assert (man["study"], man["seed"], man["runs"], man["steps"]) == (name, SEED, _cli.SMOKE_RUNS, _cli.SMOKE_STEPS)
    config = json.loads((folder / "config.json").read_text())
    module = studies.load(name)
    df = pd.read_parquet(folder / "results.parquet")
    # The result names the arms ask for (renames applied), whatever name the policy object carries.
    names = {arm.rename.get(p, p) for arm in module.arms() for p in arm.policies}
    assert set(module.POLICIES) <= names
    assert config["study"] == name and set(config["policies"]) == names
    assert set(df["policy"]) == names and set(df["study"]) == {name}
    per_policy = {p: len(v["scenarios"]) for p, v in config["policies"].items()}
    assert len(df) == sum(per_policy.values()) * _cli.SMOKE_RUNS * _cli.SMOKE_STEPS
    for scenario in config["scenarios"].values():
        assert scenario["n_steps"] == _cli.SMOKE_STEPS


def test_study_specific_settings(smoke):
    cfg = json.loads((smoke["distance_rule"][0] / "config.json").read_text())
    assert cfg["scenarios"]["default"]["planner"]["variance_term"] is True
    assert cfg["scenarios"]["j1_objective"]["planner"]["variance_term"] is False
    assert cfg["policies"]["planned_j1"] == {"policy": "planned", "scenarios": ["j1_objective"]}
    df = pd.read_parquet(smoke["swarm_size"][0] / "results.parquet")
    assert sorted(df["M"].unique()) == [3, 4, 5]
    assert df[df.M == 3]["x_uav3"].isna().all() and df[df.M == 5]["x_uav4"].notna().all()
    dyn = pd.read_parquet(smoke["dynamic_emitter"][0] / "results.parquet")
    run = dyn[(dyn.policy == "planned") & (dyn.run == 0)].sort_values("step")
    speed = np.hypot(np.diff(run.x_true), np.diff(run.y_true))
    np.testing.assert_allclose(speed, 50.0, rtol=1e-12)  # 50 m/s, T = 1 s (§5.4)


@pytest.mark.parametrize("name", MONTE_CARLO)
def test_recording_paths_timelines_and_rmse(smoke, name):
    folder, _ = smoke[name]
    df = pd.read_parquet(folder / "results.parquet")
    chunks = _chunks(folder / f"{name}.rrd")
    paths = {c.entity_path for c in chunks}
    series = series_names(df)
    for s in dict.fromkeys(series):
        M = int(df.loc[series == s, "M"].iloc[0])
        want = {f"/map/{s}/{e}" for e in ("emitter", "emitter_trail", "ekf", "ekf_cov", "fix")}
        want |= {f"/map/{s}/uav/{i}" for i in range(M)} | {f"/bearing/{s}/uav{i}" for i in range(M)}
        want |= {f"/rmse/{s}", f"/rmse_log10/{s}", f"/crlb_trace/{s}", f"/fim_eig/{s}/min", f"/P_trace/{s}"}
        assert want <= paths, sorted(want - paths)
        assert f"/map/{s}/uav/{M}" not in paths
        sel = df[series == s]
        expected = sel.groupby("step")["err"].apply(lambda e: float(np.sqrt(np.nanmean(e.to_numpy() ** 2))))
        logged = _rows(chunks, f"/rmse/{s}", "Scalars:scalars")
        assert sorted(logged) == list(range(1, _cli.SMOKE_STEPS + 1))
        np.testing.assert_allclose([logged[k][0] for k in sorted(logged)], expected.sort_index().to_numpy(), rtol=1e-12)
    temporal = [c for c in chunks if not c.is_static]
    assert {tuple(sorted(c.timeline_names)) for c in temporal} == {("sim_time", "step")}
    assert "/description" in paths


def test_covariance_ellipse_is_logged_around_the_estimate(smoke):
    folder, _ = smoke["distance_rule"]
    df = pd.read_parquet(folder / "results.parquet")
    run = df[(df.policy == "planned") & (df.run == 0)].set_index("step")
    strips = _rows(_chunks(folder / "distance_rule.rrd"), "/map/planned/ekf_cov", "LineStrips2D:strips")
    assert strips, "no covariance ellipses logged"
    for step, value in strips.items():
        outline = np.array(value[0], dtype=float)
        centre = outline[:-1].mean(axis=0)  # equally spaced parameter: the mean of the outline is the centre
        np.testing.assert_allclose(
            centre, run.loc[step, ["x_hat", "y_hat"]].to_numpy(dtype=float) * [1.0, -1.0], rtol=1e-5, atol=1e-3
        )


def test_efficiency_study(smoke):
    folder, _ = smoke["estimator_efficiency"]
    df = pd.read_parquet(folder / "results.parquet")
    assert set(df["geometry"]) == {"table1_start", "uaa_3km"} and set(df["estimator"]) == {"sdp", "closed_form", "ml"}
    chunks = _chunks(folder / "estimator_efficiency.rrd")
    rows, log_x = {}, {}
    for c in chunks:
        if c.entity_path == "/efficiency/uaa_3km/ml" and not c.is_static:
            b = c.to_record_batch()
            rows.update(zip(b.column("sigma0_mm").to_pylist(), b.column("Scalars:scalars").to_pylist(), strict=True))
            log_x.update(zip(b.column("sigma0_mm").to_pylist(), b.column(SIGMA0_LOG_TIMELINE).to_pylist(), strict=True))
    sel = df[(df.geometry == "uaa_3km") & (df.estimator == "ml")].sort_values("sigma0")
    assert sorted(rows) == [round(s * 1000) for s in sel["sigma0"]]
    assert [log_x[k] for k in sorted(rows)] == [round(1000 * np.log10(s * 1000)) for s in sel["sigma0"]]  # log axis
    np.testing.assert_allclose([rows[k][0] for k in sorted(rows)], sel["efficiency_ratio_all_target"], rtol=1e-12)
    # the log10 panel carries both bounds of the far field, one to two decades apart, and each estimator's RMSE
    far = df[df.geometry == "table1_start"]
    cells = far.drop_duplicates("sigma0").sort_values("sigma0")
    for path, want in (
        ("/rmse_log10/table1_start/crlb", np.log10(cells["crlb_rmse"])),
        ("/rmse_log10/table1_start/crlb_j1", np.log10(cells["crlb_rmse_j1"])),
        ("/rmse_log10/table1_start/ml", np.log10(far[far.estimator == "ml"].sort_values("sigma0")["rmse_all"])),
    ):
        got = {}
        for c in chunks:
            if c.entity_path == path and not c.is_static:
                b = c.to_record_batch()
                got.update(zip(b.column("sigma0_mm").to_pylist(), b.column("Scalars:scalars").to_pylist(), strict=True))
        assert sorted(got) == [round(s * 1000) for s in cells["sigma0"]], path
        np.testing.assert_allclose([got[k][0] for k in sorted(got)], want, rtol=1e-12, err_msg=path)
    assert (cells["crlb_rmse_j1"] > 5.0 * cells["crlb_rmse"]).all()  # why the panel is logarithmic (9x to 130x)


@pytest.mark.parametrize("name", (*MONTE_CARLO, "estimator_efficiency"))
def test_rrd_verify_and_same_seed_compare(smoke, name):
    a, b = smoke[name]
    out = subprocess.run([RERUN_CLI, "rrd", "verify", str(a / f"{name}.rrd")], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-2000:]
    out = subprocess.run(
        [RERUN_CLI, "rrd", "compare", str(a / f"{name}.rrd"), str(b / f"{name}.rrd")], capture_output=True, text=True
    )
    assert out.returncode == 0, out.stderr[-2000:]
    pd.testing.assert_frame_equal(
        pd.read_parquet(a / "results.parquet").drop(
            columns=["t_estimate_s", "t_plan_s", "median_solve_time_s"], errors="ignore"
        ),
        pd.read_parquet(b / "results.parquet").drop(
            columns=["t_estimate_s", "t_plan_s", "median_solve_time_s"], errors="ignore"
        ),
    )


def test_registry_lists_every_study_module():
    here = Path(studies.__file__).parent
    modules = {p.stem for p in here.glob("*.py") if not p.stem.startswith("_")}
    assert set(studies.STUDIES) == modules
    with pytest.raises(ValueError, match="study must be one of"):
        studies.load("nope")


@pytest.mark.parametrize("argv", [["study", "angle_rule", "--help"], ["reproduce", "--help"], ["view", "--help"]])
def test_cli_help(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        tdoa_main(argv)
    assert exc.value.code == 0
    assert "usage" in capsys.readouterr().out


def test_cli_view(smoke, capsys):
    root = smoke["angle_rule"][0].parent
    assert tdoa_main(["view", "angle_rule", "--out", str(root), "--print-only"]) == 0
    assert str(root / "angle_rule" / "angle_rule.rrd") in capsys.readouterr().out
    assert tdoa_main(["view", "nope", "--out", str(root)]) == 2
    assert tdoa_main(["view", "swarm_size", "--out", str(root / "empty")]) == 2
    assert "no recording" in capsys.readouterr().err


def test_cli_study_runs_a_study(tmp_path):
    code = tdoa_main(["study", "angle_rule", "--smoke", "--headless", "--steps", "3", "--out", str(tmp_path)])
    assert code == 0
    assert len(pd.read_parquet(tmp_path / "angle_rule" / "results.parquet")) == 2 * _cli.SMOKE_RUNS * 3


# ---------------------------------------------------------------- no viewer: saved, told how to open it, exit 0


@pytest.mark.parametrize(
    ("env", "platform", "reason"),
    [
        ({"PATH": "/nonexistent"}, "linux", "not on PATH"),
        ({"PATH": str(_NEXT_TO_PYTHON.parent)}, "linux", "no display"),
        ({"PATH": str(_NEXT_TO_PYTHON.parent), "DISPLAY": ":0"}, "linux", None),
        ({"PATH": str(_NEXT_TO_PYTHON.parent), "WAYLAND_DISPLAY": "wayland-0"}, "linux", None),
        ({"PATH": str(_NEXT_TO_PYTHON.parent)}, "darwin", None),  # macOS and Windows need no DISPLAY
    ],
)
def test_viewer_problem(env, platform, reason):
    if not _NEXT_TO_PYTHON.exists():
        pytest.skip("the rerun CLI is not next to this interpreter")
    problem = _cli.viewer_problem(env, platform)
    assert (problem is None) if reason is None else (reason in problem), problem


def _assert_told_how_to_open(text: str, rrd: Path) -> None:
    (line,) = [x for x in text.splitlines() if "no viewer opened" in x]
    assert str(rrd) in line and f" {rrd}`" in line and f"--web-viewer {rrd}`" in line, line


@pytest.mark.parametrize("missing", ["viewer", "display"])
def test_study_without_a_viewer_saves_says_how_to_open_and_exits_0(tmp_path, missing):
    """`tdoa study angle_rule` (a viewer asked for: no --headless) where none can be spawned: the recording
    is saved, one line says where and how to open it, no traceback, exit 0."""
    path = "/usr/bin:/bin" if missing == "viewer" else f"{_NEXT_TO_PYTHON.parent}:/usr/bin:/bin"
    env = {"PATH": path, "PYTHONPATH": str(Path(__file__).resolve().parents[1]), "HOME": str(tmp_path)}
    out = tmp_path / "out"
    proc = subprocess.run(
        [sys.executable, "-m", "tdoa", "study", "angle_rule", "--smoke", "--out", str(out)],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    rrd = out / "angle_rule" / "angle_rule.rrd"
    assert rrd.is_file()
    _assert_told_how_to_open(proc.stdout, rrd)
    assert ("not on PATH" if missing == "viewer" else "no display") in proc.stdout


def test_study_survives_a_viewer_that_fails_to_spawn(tmp_path, monkeypatch, capsys):
    """A viewer that looks available but fails in rr.script_setup (RuntimeError): saved, told, exit 0."""
    from studies import angle_rule

    def fail(*args, **kwargs):
        raise RuntimeError("Failed to find Rerun Viewer executable in PATH.")

    monkeypatch.setattr(_cli, "viewer_problem", lambda: None)
    monkeypatch.setattr(_cli.rr, "script_setup", fail)
    out = tmp_path / "my results"  # a space: the printed commands quote the path
    assert angle_rule.main(["--smoke", "--out", str(out)]) == 0
    rrd = out / "angle_rule" / "angle_rule.rrd"
    assert rrd.is_file()
    line = next(x for x in capsys.readouterr().out.splitlines() if "no viewer opened" in x)
    assert "Failed to find Rerun Viewer" in line and f"'{rrd}'`" in line and "--web-viewer" in line


# ---------------------------------------------------------------- framed maps


def test_map_frame_holds_every_series_path_emitter_and_the_R_l_circle(smoke):
    from tdoa.rerun_log import map_bounds, range_low_radius

    folder, _ = smoke["distance_rule"]
    df = pd.read_parquet(folder / "results.parquet")
    config = json.loads((folder / "config.json").read_text())
    (x0, x1), (y0, y1) = map_bounds(df, config)
    run0 = df[df.run == 0]
    r_l = range_low_radius(config, "planned", 4)
    assert r_l == config["scenarios"]["default"]["planner"]["R_l"] == 1000.0
    xs = np.concatenate([run0[f"x_uav{i}"] for i in range(4)] + [run0.x_true - r_l, run0.x_true + r_l])
    ys = -np.concatenate([run0[f"y_uav{i}"] for i in range(4)] + [run0.y_true - r_l, run0.y_true + r_l])
    assert x0 < xs.min() and xs.max() < x1 and y0 < ys.min() and ys.max() < y1
    # tight: the border is MAP_MARGIN of the extent (or 100 m), not a blind zoom-out
    for lo, hi, v in ((x0, x1, xs), (y0, y1, ys)):
        assert (hi - lo) <= (v.max() - v.min()) * 1.2 + 200.0
    circle = _rows(_chunks(folder / "distance_rule.rrd"), "/map/planned/range_low", "LineStrips2D:strips")
    step, strips = max(circle.items())
    ring = np.array(strips[0], dtype=float)
    truth = run0[run0.policy == "planned"].set_index("step").loc[step, ["x_true", "y_true"]].to_numpy(float)
    np.testing.assert_allclose(np.hypot(*(ring - truth * [1, -1]).T), r_l, rtol=1e-5)


def test_no_R_l_circle_where_the_range_constraint_is_off(smoke):
    """§5.1 runs with the turn-rate constraint only: no circle on its maps."""
    folder, _ = smoke["angle_rule"]
    paths = {c.entity_path for c in _chunks(folder / "angle_rule.rrd")}
    assert not any(p.endswith("/range_low") for p in paths)
    assert {"/map/planned/emitter", "/map/straight/emitter"} <= paths


def _blueprint_rows(rrd: Path) -> dict[str, list]:
    """Component column -> its values over the default blueprint's chunks."""
    reader = RrdReader(rrd)
    (bp,) = reader.blueprints()
    out: dict[str, list] = {}
    for c in reader.stream(store=bp).to_chunks():
        batch = c.to_record_batch()
        for name in batch.schema.names:
            if ":" in name:
                out.setdefault(name, []).extend(batch.column(name).to_pylist())
    return out


@pytest.mark.parametrize("name", MONTE_CARLO)
def test_blueprint_frames_every_map_and_collapses_the_side_panels(smoke, name):
    """One visual-bounds entry per map, each the frame of map_bounds; blueprint/selection/time panels collapsed."""
    import rerun.blueprint as rrb

    from tdoa.rerun_log import map_bounds

    folder, _ = smoke[name]
    df = pd.read_parquet(folder / "results.parquet")
    config = json.loads((folder / "config.json").read_text())
    rows = _blueprint_rows(folder / f"{name}.rrd")
    bounds = [v[0] for v in rows["VisualBounds2D:range"]]
    assert len(bounds) == len(set(series_names(df)))
    (x_range, y_range) = map_bounds(df, config)
    for b in bounds:
        np.testing.assert_allclose([b["x_range"], b["y_range"]], [x_range, y_range], rtol=1e-12)
    collapsed = rrb.components.PanelState.Collapsed.value
    states = rows["PanelBlueprint:state"] + rows["TimePanelBlueprint:state"]
    assert [s[0] for s in states] == [collapsed] * 3
