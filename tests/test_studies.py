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
from tdoa.rerun_log import series_names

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
    assert config["study"] == name and set(config["policies"]) == set(module.POLICIES)
    assert set(df["policy"]) == set(module.POLICIES) and set(df["study"]) == {name}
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
            centre, run.loc[step, ["x_hat", "y_hat"]].to_numpy(dtype=float), rtol=1e-5, atol=1e-3
        )


def test_efficiency_study(smoke):
    folder, _ = smoke["estimator_efficiency"]
    df = pd.read_parquet(folder / "results.parquet")
    assert set(df["geometry"]) == {"table1_start", "uaa_3km"} and set(df["estimator"]) == {"sdp", "closed_form", "ml"}
    chunks = _chunks(folder / "estimator_efficiency.rrd")
    rows = {}
    for c in chunks:
        if c.entity_path == "/efficiency/uaa_3km/ml" and not c.is_static:
            b = c.to_record_batch()
            rows.update(zip(b.column("sigma0_mm").to_pylist(), b.column("Scalars:scalars").to_pylist(), strict=True))
    sel = df[(df.geometry == "uaa_3km") & (df.estimator == "ml")].sort_values("sigma0")
    assert sorted(rows) == [round(s * 1000) for s in sel["sigma0"]]
    np.testing.assert_allclose([rows[k][0] for k in sorted(rows)], sel["efficiency_ratio"], rtol=1e-12)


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
