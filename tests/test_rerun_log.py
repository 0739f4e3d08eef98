"""The Rerun recording of a study, read back: entity paths, timelines, RMSE against the saved results."""

from __future__ import annotations

import dataclasses
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from rerun.chunk import RrdReader

from studies import _cli, angle_rule
from tdoa.rerun_log import log_study

#: The CLI of the installed rerun-sdk (next to this interpreter), else whichever is on PATH.
_NEXT_TO_PYTHON = Path(sys.executable).with_name("rerun")
RERUN_CLI = str(_NEXT_TO_PYTHON) if _NEXT_TO_PYTHON.exists() else shutil.which("rerun")


@pytest.fixture(scope="module")
def smoke_runs(tmp_path_factory) -> tuple[Path, Path]:
    """The angle_rule study in smoke mode, twice with the same seed, into two folders."""
    folders = []
    for name in ("a", "b"):
        out = tmp_path_factory.mktemp(name)
        assert angle_rule.main(["--smoke", "--headless", "--seed", "3", "--out", str(out)]) == 0
        folders.append(out / "angle_rule")
    return folders[0], folders[1]


def _chunks(rrd: Path):
    return RrdReader(rrd).stream().to_chunks()


def test_study_folder_layout(smoke_runs):
    folder, _ = smoke_runs
    for name in ("results.parquet", "config.json", "manifest.json", "angle_rule.rrd"):
        assert (folder / name).is_file(), name
    man = json.loads((folder / "manifest.json").read_text())
    assert (man["seed"], man["runs"], man["steps"]) == (3, _cli.SMOKE_RUNS, _cli.SMOKE_STEPS)
    config = json.loads((folder / "config.json").read_text())
    assert config["study"] == "angle_rule" and set(config["scenarios"]) == {"default"}
    assert config["scenarios"]["default"]["noise"]["type"] == "ConstantNoise"
    assert config["scenarios"]["default"]["planner"]["constraints"] == []
    assert config["policies"] == {p: {"policy": p, "scenarios": ["default"]} for p in angle_rule.POLICIES}
    df = pd.read_parquet(folder / "results.parquet")
    assert set(df["policy"]) == set(angle_rule.POLICIES)
    assert len(df) == len(angle_rule.POLICIES) * _cli.SMOKE_RUNS * _cli.SMOKE_STEPS


def test_entity_paths_and_timelines(smoke_runs):
    folder, _ = smoke_runs
    chunks = _chunks(folder / "angle_rule.rrd")
    paths = {c.entity_path for c in chunks}
    M = 4
    expected = {"/description"}
    for p in angle_rule.POLICIES:
        expected |= {f"/map/{p}/uav/{i}" for i in range(M)} | {f"/map/{p}/trail/{i}" for i in range(M)}
        expected |= {f"/map/{p}/{e}" for e in ("emitter", "emitter_trail", "ekf", "ekf_cov", "fix")}
        expected |= {f"/bearing/{p}/uav{i}" for i in range(M)}
        expected |= {f"/fim_eig/{p}/min", f"/fim_eig/{p}/max", f"/crlb_trace/{p}", f"/P_trace/{p}", f"/rmse/{p}"}
        expected |= {f"/rmse_log10/{p}"}
        expected |= {f"/margin/{p}/g{g}" for g in range(1, 5)}
    assert expected <= paths, sorted(expected - paths)

    temporal = [c for c in chunks if not c.is_static]
    assert {tuple(sorted(c.timeline_names)) for c in temporal} == {("sim_time", "step")}  # no log_time, no log_tick
    steps = set()
    for c in temporal:
        steps |= set(c.to_record_batch().column("step").to_pylist())
    assert steps == set(range(1, _cli.SMOKE_STEPS + 1))
    uav = pa_rows(chunks, "/map/planned/uav/0")
    assert [s for s, _ in uav] == list(range(1, _cli.SMOKE_STEPS + 1))

    (bp,) = RrdReader(folder / "angle_rule.rrd").blueprints()
    assert bp.application_id == "tdoa_angle_rule"


def pa_rows(chunks, path: str, component: str = "Points2D:positions") -> list[tuple[int, object]]:
    """(step, value) of the temporal rows logged at ``path``, sorted by step."""
    rows = []
    for c in chunks:
        if c.entity_path == path and not c.is_static:
            batch = c.to_record_batch()
            rows += list(zip(batch.column("step").to_pylist(), batch.column(component).to_pylist(), strict=True))
    return sorted(rows, key=lambda r: r[0])


def test_logged_rmse_equals_saved_results(smoke_runs):
    folder, _ = smoke_runs
    df = pd.read_parquet(folder / "results.parquet")
    chunks = _chunks(folder / "angle_rule.rrd")
    for policy in angle_rule.POLICIES:
        sel = df[df["policy"] == policy]
        expected = {}
        for step, err in sel.groupby("step")["err"]:
            e = err.to_numpy(dtype=float)
            e = e[np.isfinite(e)]
            if e.size:
                expected[int(step)] = float(np.sqrt(np.mean(e**2)))
        logged = {s: v[0] for s, v in pa_rows(chunks, f"/rmse/{policy}", "Scalars:scalars")}
        assert logged.keys() == expected.keys()
        np.testing.assert_allclose(
            [logged[s] for s in sorted(logged)], [expected[s] for s in sorted(logged)], rtol=1e-12
        )


def test_representative_run_positions(smoke_runs):
    folder, _ = smoke_runs
    df = pd.read_parquet(folder / "results.parquet")
    run = df[(df["policy"] == "straight") & (df["run"] == 0)].sort_values("step")
    rows = pa_rows(_chunks(folder / "angle_rule.rrd"), "/map/straight/uav/2")
    logged = np.array([v[0] for _, v in rows])
    expected = run[["x_uav2", "y_uav2"]].to_numpy() * [1.0, -1.0]  # display frame (x, -y): north up
    np.testing.assert_allclose(logged, expected, rtol=1e-6)  # float32 in Rerun


def test_log_study_rejects_bad_input(smoke_runs):
    import rerun as rr

    folder, _ = smoke_runs
    df = pd.read_parquet(folder / "results.parquet")
    rec = rr.RecordingStream("tdoa_test", recording_id="test", send_properties=False)
    rec.memory_recording()
    with pytest.raises(ValueError, match="representative_run"):
        log_study(rec, df, description_md="x", representative_run=99)
    with pytest.raises(ValueError, match="missing columns"):
        log_study(rec, df.drop(columns=["err"]), description_md="x")


def test_rrd_verify(smoke_runs):
    folder, _ = smoke_runs
    out = subprocess.run([RERUN_CLI, "rrd", "verify", str(folder / "angle_rule.rrd")], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr


def _content(rrd: Path) -> list[str]:
    """Every chunk's entity path, static flag and columns (row ids dropped), as sorted text: order-free."""
    rows = []
    for c in _chunks(rrd):
        batch = c.to_record_batch()
        cols = {n: batch.column(n).to_pylist() for n in batch.schema.names if n != "rerun.controls.RowId"}
        rows.append(repr((c.entity_path, c.is_static, sorted(cols.items()))))
    return sorted(rows)


def test_same_seed_same_recording(smoke_runs):
    """Same seed, same data: ``rrd compare --unordered``, and every chunk's content equal as a multiset.

    The order of chunks in the file is not part of the data (the Rerun data model is unordered, and
    the encoder's batching can reorder chunks under load), so the comparison ignores it; the
    multiset check shows the files hold the same chunks, row for row, and not merely the same
    store after a merge.
    """
    a, b = smoke_runs
    out = subprocess.run(
        [RERUN_CLI, "rrd", "compare", "--unordered", str(a / "angle_rule.rrd"), str(b / "angle_rule.rrd")],
        capture_output=True,
        text=True,
    )
    assert out.returncode == 0, out.stderr[-4000:]
    assert _content(a / "angle_rule.rrd") == _content(b / "angle_rule.rrd")


def test_compare_detects_a_changed_result(smoke_runs, tmp_path):
    """The same-seed check is not vacuous: a recording of slightly different errors compares unequal."""
    from tdoa.rerun_log import close_file_recording, open_file_recording, study_blueprint

    folder, _ = smoke_runs
    df = pd.read_parquet(folder / "results.parquet")
    (entry,) = RrdReader(folder / "angle_rule.rrd").recordings()
    df["err"] = df["err"] * 1.001
    rrd = tmp_path / "changed.rrd"
    config = json.loads((folder / "config.json").read_text())
    text = angle_rule.DESCRIPTION.format(sigma0=angle_rule.SIGMA0, runs=_cli.SMOKE_RUNS, steps=_cli.SMOKE_STEPS, seed=3)
    rec = open_file_recording(entry.application_id, entry.recording_id, rrd, study_blueprint(angle_rule.POLICIES))
    log_study(rec, df, config, description_md=text)
    close_file_recording(rec, rrd)
    compare = [RERUN_CLI, "rrd", "compare", "--unordered", str(folder / "angle_rule.rrd"), str(rrd)]
    assert subprocess.run(compare, capture_output=True).returncode != 0
    assert _content(folder / "angle_rule.rrd") != _content(rrd)


def _limit_config(config: dict, **changes) -> dict:
    """``config`` with its one scenario replaced by the paper scenario, a ring 1.2 R_l around the emitter."""
    from tdoa.geometry import uaa
    from tdoa.scenario import paper_scenario, scenario_to_dict

    base = paper_scenario()
    ring = tuple(map(tuple, uaa(4, 1.2 * base.planner.R_l, theta0=0.3)))
    sc = scenario_to_dict(dataclasses.replace(base, uav_start=ring, **changes))
    return {**config, "scenarios": {"default": sc}}


def test_uaa_limit_series_starts_at_the_formation_step(smoke_runs, tmp_path):
    """``crlb_trace/P/uaa`` holds tr CRLB of the UAA on R_l from step 1 + formation_time(start).steps on.

    The expected values come from the public pieces directly (formation_time, uaa, crlb_trace); the
    scenario starts close enough to R_l that the formation step falls inside the smoke run, so the
    check is not vacuous, and the angle_rule recording itself (no R_l) has no such series.
    """
    from tdoa.fim import crlb_trace
    from tdoa.geometry import uaa
    from tdoa.planner import formation_time
    from tdoa.rerun_log import LIMIT_NOTE, close_file_recording, open_file_recording, study_blueprint, uaa_limit
    from tdoa.scenario import paper_scenario, scenario_to_dict

    folder, _ = smoke_runs
    assert not any(c.entity_path.endswith("/uaa") for c in _chunks(folder / "angle_rule.rrd"))
    df = pd.read_parquet(folder / "results.parquet")
    config = _limit_config(json.loads((folder / "config.json").read_text()))
    sc = config["scenarios"]["default"]
    start = np.array(sc["uav_start"])
    emitter = np.array(sc["emitter_start"])[[0, 2]]
    base = paper_scenario()
    k_f = 1 + formation_time(start, np.full(4, sc["heading_start"]), emitter, base.planner).steps
    assert 1 < k_f <= _cli.SMOKE_STEPS
    limit = float(crlb_trace(uaa(4, base.planner.R_l, center=emitter), emitter, base.noise))

    rrd = tmp_path / "limit.rrd"
    rec = open_file_recording("tdoa_test", "limit", rrd, study_blueprint(angle_rule.POLICIES))
    log_study(rec, df, config, description_md="test")
    close_file_recording(rec, rrd)
    chunks = _chunks(rrd)
    for policy in angle_rule.POLICIES:
        rows = pa_rows(chunks, f"/crlb_trace/{policy}/uaa", "Scalars:scalars")
        assert [s for s, _ in rows] == list(range(k_f, _cli.SMOKE_STEPS + 1))
        np.testing.assert_allclose([v[0] for _, v in rows], limit, rtol=1e-12)
    (doc,) = [c for c in chunks if c.entity_path == "/description"]
    assert LIMIT_NOTE.strip() in str(doc.to_record_batch().column("TextDocument:text").to_pylist())

    # The paper's start is too far out to form the UAA within the smoke run: no series, no note.
    far = {**config, "scenarios": {"default": scenario_to_dict(base)}}
    assert uaa_limit(far, "planned", 4)[0] > _cli.SMOKE_STEPS
    rec = open_file_recording("tdoa_test", "far", tmp_path / "far.rrd", study_blueprint(angle_rule.POLICIES))
    log_study(rec, df, far, description_md="test")
    close_file_recording(rec, tmp_path / "far.rrd")
    chunks = _chunks(tmp_path / "far.rrd")
    assert not any(c.entity_path.endswith("/uaa") for c in chunks)
    (doc,) = [c for c in chunks if c.entity_path == "/description"]
    assert LIMIT_NOTE.strip() not in str(doc.to_record_batch().column("TextDocument:text").to_pylist())


def test_no_uaa_limit_for_a_moving_emitter(smoke_runs, tmp_path):
    """A moving emitter has no fixed layout to form: no ``crlb_trace/P/uaa`` series, no note."""
    from tdoa.rerun_log import uaa_limit

    folder, _ = smoke_runs
    config = json.loads((folder / "config.json").read_text())
    assert uaa_limit(_limit_config(config), "planned", 4) is not None
    assert uaa_limit(_limit_config(config, emitter_start=(0.0, 5.0, 0.0, 0.0)), "planned", 4) is None
    assert uaa_limit(_limit_config(config, emitter_accel_std=0.1), "planned", 4) is None
    assert uaa_limit(config, "planned", 4) is None  # angle_rule: no R_l


def test_logged_track_bound_equals_saved_results(smoke_runs):
    """rmse/P/bound is sqrt of the mean over runs of the frame's track bound (crlb_trace_track) at each step where
    it is finite, beside the RMSE it bounds."""
    folder, _ = smoke_runs
    df = pd.read_parquet(folder / "results.parquet")
    chunks = _chunks(folder / "angle_rule.rrd")
    for policy in angle_rule.POLICIES:
        mean = df[df["policy"] == policy].groupby("step")["crlb_trace_track"].mean()
        expected = {int(k): float(np.sqrt(v)) for k, v in mean.items() if np.isfinite(v)}
        logged = {s: v[0] for s, v in pa_rows(chunks, f"/rmse/{policy}/bound", "Scalars:scalars")}
        assert logged.keys() == expected.keys() and len(logged) > 0
        np.testing.assert_allclose(
            [logged[s] for s in sorted(logged)], [expected[s] for s in sorted(logged)], rtol=1e-12
        )


def test_every_series_of_the_largest_study_has_its_own_colour():
    """swarm_size records one series per (policy, M): 3 policies x 3 swarm sizes, so at least nine distinct colours."""
    from studies import swarm_size
    from tdoa.rerun_log import POLICY_COLORS

    n_series = len(swarm_size.POLICIES) * len(swarm_size.SIZES)
    assert n_series == 9
    assert len(set(POLICY_COLORS)) == len(POLICY_COLORS) >= n_series
