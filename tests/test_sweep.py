"""Parameter sweeps (tdoa/sweep.py): bad input, determinism, checkpoint/resume, SIGKILL/SIGINT, failed trials."""

from __future__ import annotations

import dataclasses
import hashlib
import importlib.util
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from tdoa import simulate
from tdoa.planner import PlannerConfig
from tdoa.scenario import paper_scenario, replace_planner, scenario_problems, validate_scenario
from tdoa.sweep import (
    KEYS,
    SCENARIO_KEYS,
    TIMING_COLUMNS,
    SweepConfigError,
    SweepSpec,
    fault_counts,
    load_sweep_toml,
    point_scenario,
    run_sweep,
    sweep_main,
    validate_sweep,
)

ROOT = Path(__file__).resolve().parents[1]
CLI = [sys.executable, "-c", "from tdoa.sweep import sweep_main; raise SystemExit(sweep_main())"]
#: The same as run from a terminal's foreground: Ctrl-C raises KeyboardInterrupt even when this test process
#: inherited SIGINT ignored (a background job of a non-interactive shell), which Python passes on.
FOREGROUND = [
    sys.executable,
    "-c",
    "import signal; signal.signal(signal.SIGINT, signal.default_int_handler); " + CLI[2],
]


def _toml(top: dict | None = None, body: str = "") -> str:
    lines = {"name": '"bad"', "study": '"table1"', "policies": '["straight"]', "runs": "1", "seed": "0", "steps": "3"}
    lines.update(top or {})
    return "".join(f"{k} = {v}\n" for k, v in lines.items()) + body


def _files(folder: Path) -> dict[str, tuple[int, str]]:
    return {
        str(p.relative_to(folder)): (p.stat().st_mtime_ns, hashlib.sha256(p.read_bytes()).hexdigest())
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def _drop_timing(df: pd.DataFrame) -> pd.DataFrame:
    return df.drop(columns=list(TIMING_COLUMNS))


# ---------------------------------------------------------------- bad input: exit 2, one line, nothing written

G = "[grid]\n"
#: Nine keys of ten distinct valid values each: 10^9 points, to be counted, never built.
HUGE_GRID = "".join(
    f"{k} = {[float(v) for v in range(1, 11)]}\n"
    for k in ("noise.sigma0", "planner.gamma", "planner.range_sigma", "gate", "init_std", "emitter_accel_std",
              "planner.orbit_zone", "planner.range_margin_cap", "noise.r0")
)  # fmt: skip
BAD = [
    # (id, top-level overrides, tables, extra CLI args, substrings of one error line)
    ("unknown-top-key", {"runz": "3"}, "", [], ["runz: unknown key", "did you mean runs?"]),
    ("unknown-sweep-key", {}, G + "planner.vmax = [1.0]\n", [], ["grid.planner.vmax", "unknown key"]),
    ("key-without-prefix", {}, G + "sigma0 = [1.0]\n", [], ["grid.sigma0: unknown", "did you mean noise.sigma0?"]),
    (
        "u_max-without-deg",
        {},
        "[fixed]\nplanner.u_max = 20.0\n",
        [],
        ["fixed.planner.u_max: unknown", "did you mean planner.u_max_deg?"],
    ),
    ("typo-in-a-point", {}, "[[points]]\nplaner.horizon = 3\n", [], ["points[0].planer.horizon", "planner.horizon?"]),
    ("typo-in-nested-table", {}, "[grid.noise]\nsigma = [1.0]\n", [], ["grid.noise.sigma", "noise.sigma0?"]),
    ("sweep-key-at-top-level", {"M": "4"}, "", [], ["M: a sweep key at the top level", "[grid]"]),
    ("dotted-key-at-top-level", {"noise.sigma0": "3.0"}, "", [], ["noise: a sweep key at the top level"]),
    ("study-typo", {"study": '"table_1"'}, "", [], ["study = 'table_1'", "did you mean table1?"]),
    ("policy-typo", {"policies": '["planed"]'}, "", [], ["policies = ['planed']", "did you mean planned?"]),
    ("grid-not-a-table", {"grid": "3"}, "", [], ["grid = 3", "not a table"]),
    ("group-as-key", {}, G + "planner = [3]\n", [], ["grid.planner: a group of keys", "planner.u_max_deg"]),
    ("policies-empty", {"policies": "[]"}, "", [], ["policies = []", "non-empty list"]),
    ("runs-string", {"runs": '"2"'}, "", [], ["runs = '2'", "integer runs >= 1"]),
    ("points-not-tables", {"points": "[1, 2]"}, "", [], ["points = [1, 2]", "not an array of tables"]),
    ("point-empty", {}, "[[points]]\n[[points]]\nM = 3\n", [], ["points[0] = {}", "empty point"]),
    ("grid-1e9-points", {}, G + HUGE_GRID, [], ["grid: 1,000,000,000 points (10 x 10 x", "at most 10,000 points"]),
    ("points-over-max", {}, "[[points]]\nM = 4\n" * 10_001, [], ["points: 10,001 points", "at most 10,000"]),
    (
        "episodes-over-max",
        {"runs": "1001"},
        G + f"noise.sigma0 = {[float(v) for v in range(1, 1001)]}\n",
        [],
        ["runs = 1001: 1,000 points x 1 policies x 1,001 runs = 1,001,000 episodes", "at most 1,000,000 episodes"],
    ),
    ("chunk-size-zero", {}, "", ["--chunk-size", "0"], ["--chunk-size = 0", "integer --chunk-size >= 1"]),
    ("workers-zero", {}, "", ["--workers", "0"], ["--workers = 0", "integer --workers >= 1"]),
    ("seed-from-flag", {}, "", ["--seed", "-2"], ["--seed = -2", "integer --seed >= 0"]),
    ("M-below-3", {}, G + "M = [2, 3]\n", [], ["grid.M = 2", "3 <= M <= 8"]),
    ("M-above-8", {}, G + "M = [9]\n", [], ["grid.M = 9", "3 <= M <= 8"]),
    ("M-not-integer", {}, G + "M = [3.5]\n", [], ["grid.M = 3.5", "not an integer", "integer 3 <= M <= 8"]),
    ("M-string", {}, G + 'M = ["four"]\n', [], ["grid.M = 'four'", "not a number"]),
    ("sigma0-negative", {}, G + "noise.sigma0 = [-1.0]\n", [], ["grid.noise.sigma0 = -1.0", "0 < noise.sigma0"]),
    ("sigma0-nan", {}, G + "noise.sigma0 = [nan]\n", [], ["grid.noise.sigma0 = nan", "not finite"]),
    ("sigma0-inf", {}, "[fixed]\nnoise.sigma0 = inf\n", [], ["fixed.noise.sigma0 = inf", "not finite"]),
    ("sigma0-string", {}, G + 'noise.sigma0 = ["x", 1.0]\n', [], ["grid.noise.sigma0 = 'x'", "not a number"]),
    (
        "u_max-zero",
        {},
        G + "planner.u_max_deg = [0.0]\n",
        [],
        ["planner.u_max_deg = 0.0", "0 < planner.u_max_deg <= 180"],
    ),
    ("u_max-over-180", {}, G + "planner.u_max_deg = [181.0]\n", [], ["planner.u_max_deg = 181.0", "<= 180 [deg]"]),
    ("v0-zero", {}, G + "planner.v0 = [0.0]\n", [], ["grid.planner.v0 = 0.0", "0 < planner.v0"]),
    ("v0-negative", {}, "[[points]]\nplanner.v0 = -150.0\n", [], ["points[0].planner.v0 = -150.0", "[m/s]"]),
    ("T-zero", {}, G + "planner.T = [0]\n", [], ["grid.planner.T = 0", "0 < planner.T"]),
    (
        "turn-radius-beyond-R_h",
        {},
        "[fixed]\nplanner.u_max_deg = 0.1\n",
        [],
        ["planner.u_max_deg = 0.1: tightest turn radius", "planner.R_h = 30000 m", "planner.u_max_deg >= 0.2865"],
    ),
    ("c_l-above-start-pair", {}, "[fixed]\nplanner.c_l = 500.0\n", [], ["planner.c_l = 500 m", "planner.c_l <= 400.0"]),
    ("c_h-below-start-pair", {}, G + "planner.c_h = [300.0]\n", [], ["planner.c_h = 300 m", "planner.c_h >= 565.7"]),
    ("R_l-above-start", {}, G + "planner.R_l = [12000.0]\n", [], ["planner.R_l = 12000 m", "planner.R_l <= 1"]),
    ("R_h-below-start", {}, G + "planner.R_h = [5000.0]\n", [], ["planner.R_h = 5000 m", "planner.R_h >= 1"]),
    (
        "R_l-above-R_h",
        {},
        "[fixed]\nplanner.R_l = 40000.0\n",
        [],
        ["planner.R_l = 40000.0", "planner.R_l < planner.R_h"],
    ),
    ("c_l-above-c_h", {}, "[fixed]\nplanner.c_l = 2e4\n", [], ["planner.c_l = 20000.0", "planner.c_l < planner.c_h"]),
    ("start-inside-R_l", {}, G + "start_distance = [500.0]\n", [], ["start_distance=500.0", "planner.R_l = 1000 m"]),
    (
        "start-distance-zero",
        {},
        G + "start_distance = [0.0]\n",
        [],
        ["grid.start_distance = 0.0", "0 < start_distance"],
    ),
    ("runs-zero", {"runs": "0"}, "", [], ["runs = 0", "integer runs >= 1"]),
    ("runs-from-flag", {}, "", ["--runs", "-1"], ["--runs = -1", "integer --runs >= 1"]),
    ("seed-negative", {"seed": "-1"}, "", [], ["seed = -1", "integer seed >= 0"]),
    ("steps-zero", {"steps": "0"}, "", [], ["steps = 0", "integer steps >= 1"]),
    ("steps-float", {"steps": "2.5"}, "", [], ["steps = 2.5", "integer steps >= 1"]),
    ("policy-unknown", {"policies": '["planned", "teleport"]'}, "", [], ["'teleport'", "distinct names from"]),
    ("policies-not-list", {"policies": '"planned"'}, "", [], ["policies = 'planned'", "a list from"]),
    ("study-unknown", {"study": '"table9"'}, "", [], ["study = 'table9'", "one of ['table1'"]),
    ("name-not-plain", {"name": '"../x"'}, "", [], ["name = '../x'", "letters, digits"]),
    ("bool-wrong-type", {}, G + 'planner.variance_term = ["yes"]\n', [], ["variance_term = 'yes'", "true or false"]),
    ("choice-unknown", {}, G + 'planner.turn_handling = ["wiggle"]\n', [], ["'wiggle'", "one of ['bounds', 'clip']"]),
    ("estimator-unknown", {}, '[fixed]\nestimator = "magic"\n', [], ["fixed.estimator = 'magic'", "'closed_form'"]),
    ("grid-and-points", {}, G + "M = [3]\n[[points]]\nM = 4\n", [], ["grid and points", "not both"]),
    ("grid-duplicates", {}, G + "M = [3, 3]\n", [], ["grid.M = [3, 3]", "distinct values"]),
    ("grid-empty-list", {}, G + "M = []\n", [], ["grid.M = []", "non-empty list"]),
    ("grid-scalar", {}, G + "M = 3\n", [], ["grid.M = 3", "not a list"]),
    ("fixed-and-swept", {}, G + "M = [3]\n[fixed]\nM = 4\n", [], ["fixed.M = 4", "also swept"]),
    (
        "snr-constant-noise",
        {"study": '"angle_rule"'},
        G + "noise.snr0_db = [20.0]\n",
        [],
        ["snr0_db = 20.0", "constant"],
    ),
    (
        "snr-with-sigma0",
        {},
        "[[points]]\nnoise.sigma0 = 1.0\nnoise.snr0_db = 20.0\n",
        [],
        ["snr0_db = 20.0", "one of the"],
    ),
    ("horizon-zero", {}, G + "planner.horizon = [0, 5]\n", [], ["grid.planner.horizon = 0", "1 <= planner.horizon"]),
    ("horizon-float", {}, "[fixed]\nplanner.horizon = 2.5\n", [], ["planner.horizon = 2.5", "not an integer"]),
    (
        "refine_levels-one",
        {},
        "[fixed]\nplanner.refine_levels = 1\n",
        [],
        ["planner.refine_levels = 1", "rejected by PlannerConfig", "0 (off) or an integer >= 2"],
    ),
    ("grid_levels-one", {}, G + "planner.grid_levels = [1]\n", [], ["grid_levels = 1", "2 <= planner.grid_levels"]),
    ("objective-unknown", {}, G + 'planner.objective = ["mse"]\n', [], ["'mse'", "one of ['crlb', 'posterior']"]),
    ("orbit-unknown", {}, '[fixed]\nplanner.orbit = "up"\n', [], ["planner.orbit = 'up'", "'ccw', 'cw', 'none'"]),
    ("orbit-not-string", {}, "[fixed]\nplanner.orbit = 1\n", [], ["planner.orbit = 1", "not a string"]),
    ("continuation-unknown", {}, G + 'planner.continuation = ["stop"]\n', [], ["'stop'", "'orbit', 'project'"]),
    (
        "constraints-unknown",
        {},
        G + 'planner.constraints = [["comm", "walls"]]\n',
        [],
        ["planner.constraints = ['comm', 'walls']", "not allowed names", "distinct names from ['range_high'"],
    ),
    (
        "constraints-not-list",
        {},
        '[fixed]\nplanner.constraints = "comm"\n',
        [],
        ["planner.constraints = 'comm'", "not a list of names"],
    ),
    ("range_sigma-negative", {}, G + "planner.range_sigma = [-1.0]\n", [], ["-1.0", "0 <= planner.range_sigma"]),
    ("orbit_zone-string", {}, '[fixed]\nplanner.orbit_zone = "wide"\n', [], ["orbit_zone = 'wide'", "not a number"]),
    ("viability-int", {}, G + "planner.viability = [1]\n", [], ["planner.viability = 1", "true or false"]),
    ("max_iter-negative", {}, "[[points]]\nplanner.max_iter = -3\n", [], ["points[0].planner.max_iter = -3", "0 <="]),
    ("gate-zero", {}, G + "gate = [0.0, 9.0]\n", [], ["grid.gate = 0.0", "0 < gate"]),
    ("reinit_after-zero", {}, "[fixed]\nreinit_after = 0\n", [], ["reinit_after = 0", "1 <= reinit_after"]),
    ("sdp_reweight-float", {}, "[fixed]\nsdp_reweight = 1.5\n", [], ["sdp_reweight = 1.5", "not an integer"]),
    (
        "acquire-unknown",
        {},
        '[fixed]\nacquire = "sdp"\n',
        [],
        ["fixed.acquire = 'sdp'", "one of ['global_ml', 'estimator']"],
    ),
    ("acquire-typo", {}, '[fixed]\naquire = "estimator"\n', [], ["fixed.aquire: unknown", "did you mean acquire?"]),
    (
        "init_covariance-unknown",
        {},
        G + 'init_covariance = ["fix", "prior"]\n',
        [],
        ["grid.init_covariance = 'prior'", "one of ['likelihood', 'fix', 'fixed']"],
    ),
    ("init_cov-typo", {}, G + 'init_covariances = ["fix"]\n', [], ["did you mean init_covariance?"]),
    ("strategy-unknown", {}, '[fixed]\nplanner.strategy = "greedy"\n', [], ["'greedy'", "one of ['trajectory',"]),
    ("strategy-typo", {}, '[fixed]\nplanner.stratgy = "grid"\n', [], ["did you mean planner.strategy?"]),
    ("ambiguous-unknown", {}, '[fixed]\nambiguous_fixes = "keep"\n', [], ["'keep'", "one of ['track', 'drop']"]),
    ("accel-negative", {}, G + "emitter_accel_std = [-0.5]\n", [], ["-0.5", "0 <= emitter_accel_std"]),
    ("invalid-toml", {}, "[grid\nM = [3]\n", [], ["bad.toml", "not valid TOML"]),
    ("missing-config", None, "", [], ["no such file"]),
    ("scheduler-without-dask", {}, "", ["--scheduler", "tcp://127.0.0.1:8786"], ["--scheduler", "--executor dask"]),
]


@pytest.mark.parametrize(("top", "body", "cli", "expect"), [pytest.param(*c[1:], id=c[0]) for c in BAD])
def test_bad_input_exits_2_with_one_line_and_writes_nothing(tmp_path, capsys, top, body, cli, expect):
    """Each malformed sweep: exit code 2, exactly one line on stderr, under 200 characters, naming the key
    as the user wrote it, the value and the allowed range; nothing on stdout, no --out folder."""
    cfg = tmp_path / "bad.toml"
    if top is not None:
        cfg.write_text(_toml(top, body))
    out = tmp_path / "out"
    rc = sweep_main([str(cfg), "--out", str(out), "--executor", "serial", "--no-progress", *cli])
    captured = capsys.readouterr()
    lines = captured.err.splitlines()
    assert rc == 2
    assert len(lines) == 1, lines
    (line,) = lines
    assert line.startswith("tdoa sweep: error: ") and len(line) < 200, (len(line), line)
    assert all(e in line for e in expect) and "allowed" in line, line
    assert "planner.u_max " not in line  # the sweep key is planner.u_max_deg
    assert not out.exists() and captured.out == ""


BAD_INVOCATIONS = [
    # (id, arguments after the config path, substrings of the one line)
    ("runs-not-int", ["--runs", "abc"], ["argument --runs: invalid int value: 'abc'"]),
    ("chunk-size-not-int", ["--chunk-size", "1.5"], ["argument --chunk-size", "'1.5'"]),
    ("executor-unknown", ["--executor", "gpu"], ["argument --executor: invalid choice: 'gpu'"]),
    ("flag-unknown", ["--outdir", "x"], ["unrecognized arguments: --outdir x"]),
    ("flag-without-value", ["--seed"], ["argument --seed: expected one argument"]),
]


@pytest.mark.parametrize(("argv", "expect"), [pytest.param(*c[1:], id=c[0]) for c in BAD_INVOCATIONS])
def test_bad_invocation_exits_2_with_one_line(tmp_path, capsys, argv, expect):
    """A malformed command line: exit 2 and one line under 200 characters (no usage block), naming the flag."""
    cfg = tmp_path / "ok.toml"
    cfg.write_text(_toml())
    with pytest.raises(SystemExit) as info:
        sweep_main([str(cfg), "--out", str(tmp_path / "out"), *argv])
    captured = capsys.readouterr()
    assert info.value.code == 2
    (line,) = captured.err.splitlines()
    assert line.startswith("tdoa sweep: error: ") and len(line) < 200 and "--help" in line, line
    assert all(e in line for e in expect), line
    assert not (tmp_path / "out").exists() and captured.out == ""


def test_no_config_argument_through_the_tdoa_command():
    """`tdoa sweep` without its config: one line, exit 2 (the tdoa command's subparser errors are one line too)."""
    proc = subprocess.run([sys.executable, "-m", "tdoa", "sweep"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    (line,) = proc.stderr.splitlines()
    assert "the following arguments are required: config" in line and len(line) < 200


def test_a_1e9_point_grid_is_counted_not_built():
    """n_points multiplies the grid's lengths; validation refuses it before building any point."""
    spec = SweepSpec(grid={k: list(range(1, 11)) for k in ("noise.sigma0", "gate", "init_std")})
    assert spec.n_points == 1000 and sum(1 for _ in spec.iter_overrides()) == 1000
    huge = load_spec_text(_toml({}, G + HUGE_GRID))
    assert huge.n_points == 10**9


def load_spec_text(text: str) -> SweepSpec:
    """The SweepSpec of a TOML text, without validation (the grid as given)."""
    import tomllib

    from tdoa.sweep_config import _flatten

    data = tomllib.loads(text)
    return SweepSpec(grid=_flatten(data["grid"]), n_runs=data["runs"], policies=tuple(data["policies"]))


@pytest.mark.parametrize(
    ("name", "expect"),
    [
        ("sigma0", "noise.sigma0"),
        ("planner.u_max", "planner.u_max_deg"),
        ("planner.horizn", "planner.horizon"),
        ("u_max", "planner.u_max_deg"),
        ("noise.snr0", "noise.snr0_db"),
        ("reinit", "reinit_after"),
        ("planner.R_L", "planner.R_l"),
        ("completely_unrelated", None),
    ],
)
def test_did_you_mean(name, expect):
    from tdoa.sweep_config import did_you_mean

    assert did_you_mean(name, list(KEYS)) == expect


def test_bad_input_through_the_process_exit_code(tmp_path):
    """The same through a real process: exit status 2, nothing on stdout, no --out folder."""
    cfg = tmp_path / "bad.toml"
    cfg.write_text(_toml({}, G + "M = [2]\n"))
    proc = subprocess.run([*CLI, str(cfg), "--out", str(tmp_path / "out")], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.strip().splitlines() == [
        "tdoa sweep: error: grid.M = 2: out of range; allowed: integer 3 <= M <= 8"
    ]
    assert not (tmp_path / "out").exists()


def test_validate_scenario_accepts_every_paper_start_and_names_the_violated_limit():
    for M in range(3, 9):
        assert validate_scenario(paper_scenario(M)) is not None
    sc = paper_scenario(5)
    bad = replace_planner(sc, c_l=300.0)
    with pytest.raises(ValueError, match=r"planner.c_l = 300 m: UAV\d and UAV5 start 282.8 m apart"):
        validate_scenario(bad)
    loose = dataclasses.replace(sc.planner, u_max=float(np.deg2rad(0.2)), viability=False)
    assert scenario_problems(dataclasses.replace(sc, planner=loose, n_steps=150)) == []  # leaves R_h only later
    assert "tightest turn" in scenario_problems(dataclasses.replace(sc, planner=loose, n_steps=700))[0]


def test_every_problem_is_reported_at_once():
    spec = SweepSpec(n_runs=0, seed=-1, grid={"M": [2], "planner.v0": [0.0]})
    with pytest.raises(SweepConfigError) as info:
        validate_sweep(spec)
    assert len(info.value.problems) == 4


def test_out_folder_that_is_not_a_sweep_is_refused(tmp_path, capsys):
    cfg = tmp_path / "ok.toml"
    cfg.write_text(_toml())
    (tmp_path / "busy").mkdir()
    (tmp_path / "busy" / "notes.txt").write_text("mine")
    assert sweep_main([str(cfg), "--out", str(tmp_path / "busy"), "--executor", "serial"]) == 2
    assert "not an empty folder" in capsys.readouterr().err
    assert sorted(p.name for p in (tmp_path / "busy").iterdir()) == ["notes.txt"]


# ---------------------------------------------------------------- what a sweep computes


def test_example_config_is_valid():
    spec = load_sweep_toml(ROOT / "studies" / "sweeps" / "example.toml")
    assert spec.swept_keys == ["M", "noise.sigma0"] and len(spec.overrides()) == 6
    assert set(spec.swept_keys) <= set(KEYS)


def test_point_scenario_overrides():
    """Each key lands where documented: degrees to radians, sigma0 at fixed SNR0, start moved along the line."""
    spec = SweepSpec(n_steps=7)
    ov = {"M": 5, "noise.sigma0": 2.0, "planner.u_max_deg": 30, "planner.T": 2.0, "start_distance": 5000}
    sc = point_scenario(spec, ov)
    assert sc.M == 5 and sc.n_steps == 7 and sc.planner.T == sc.ekf.dt == 2.0
    assert sc.planner.u_max == pytest.approx(np.pi / 6) and sc.noise.sigma0 == pytest.approx(2.0)
    assert np.hypot(*sc.start_positions.mean(axis=0)) == pytest.approx(5000.0)
    base = point_scenario(spec, {"noise.snr0_db": 20.0})
    assert base.noise.sigma0 == pytest.approx(np.sqrt(1e5 / 100.0))  # a fixed, sigma0 = sqrt(a / SNR0)


def test_scenario_keys_set_the_scenario_fields_of_the_same_name():
    """gate, max_fix_range, reinit_after, init_std, sdp_reweight, ambiguous_fixes, emitter_accel_std,
    estimator, acquire and init_covariance each land in the point's Scenario (and nothing else moves)."""
    values = {
        "estimator": "sdp",
        "acquire": "estimator",
        "init_covariance": "fix",
        "sdp_reweight": 2,
        "gate": 9.21,
        "max_fix_range": 12_000.0,
        "reinit_after": 5,
        "init_std": 2_500.0,
        "ambiguous_fixes": "drop",
        "emitter_accel_std": 0.3,
    }
    assert set(values) == set(SCENARIO_KEYS)
    base = point_scenario(SweepSpec(), {})
    for key, value in values.items():
        sc = point_scenario(SweepSpec(), {key: value})
        assert getattr(sc, key) == value and getattr(base, key) != value
        assert dataclasses.replace(sc, **{key: getattr(base, key)}) == base


def test_every_planner_config_field_is_a_sweep_key():
    """The planner.* keys are the PlannerConfig fields (u_max in degrees), so a new field is sweepable at once."""
    fields = {f.name for f in dataclasses.fields(PlannerConfig)}
    assert {k[8:] for k in KEYS if k.startswith("planner.")} == fields - {"u_max"} | {"u_max_deg"}


def test_swept_planner_keys_reach_the_scenario(tmp_path):
    """A swept horizon and fixed orbit/constraints/objective land in each point's PlannerConfig, in config.json
    and in the result columns; a changed speed moves the default orbit zone 2 rho with it."""
    cfg = tmp_path / "p.toml"
    body = G + "planner.horizon = [1, 3]\nplanner.constraints = [['comm', 'collision'], []]\n"
    body += '[fixed]\nplanner.orbit = "none"\nplanner.objective = "posterior"\nplanner.refine_levels = 0\n'
    cfg.write_text(_toml({"steps": "2"}, body))
    spec = load_sweep_toml(cfg)
    planners = [point_scenario(spec, {**dict(spec.fixed), **ov}).planner for ov in spec.overrides()]
    assert [(p.horizon, p.constraints) for p in planners] == [
        (1, ("comm", "collision")),
        (1, ()),
        (3, ("comm", "collision")),
        (3, ()),
    ]
    assert {(p.orbit, p.objective, p.refine_levels) for p in planners} == {(None, "posterior", 0)}
    out = run_sweep(spec, tmp_path / "out", executor="serial", progress=False)
    saved = json.loads((tmp_path / "out" / "config.json").read_text())["points"]
    assert [pt["scenario"]["planner"]["horizon"] for pt in saved] == [1, 1, 3, 3]
    assert [pt["scenario"]["planner"]["constraints"] for pt in saved] == [["comm", "collision"], []] * 2
    cols = out.results.groupby("point")[["planner.horizon", "planner.constraints"]].first()
    assert cols.values.tolist() == [[1, "comm,collision"], [1, ""], [3, "comm,collision"], [3, ""]]
    fast = point_scenario(SweepSpec(), {"planner.v0": 300.0}).planner
    assert fast.orbit_zone == pytest.approx(2 * fast.turn_radius) and fast.orbit_zone > 2000.0


def test_points_rows_equal_run_monte_carlo_and_ignore_chunking(tmp_path):
    """A point's rows are run_monte_carlo(point scenario, seed) exactly; the chunk size changes nothing."""
    spec = SweepSpec(
        name="eq", policies=("straight",), n_runs=2, seed=4, n_steps=4, points=[{"M": 3}, {"M": 4, "noise.sigma0": 1.0}]
    )
    a = run_sweep(spec, tmp_path / "a", executor="serial", chunk_size=1, progress=False)
    b = run_sweep(spec, tmp_path / "b", executor="serial", chunk_size=3, progress=False)
    pd.testing.assert_frame_equal(_drop_timing(a.results), _drop_timing(b.results))
    assert list(a.results.columns[:2]) == ["point", "noise.sigma0"]
    assert a.results.groupby("point")["noise.sigma0"].first().tolist() == [10.0, 1.0]  # base value filled in
    for i, ov in enumerate(spec.overrides()):
        mc = simulate.run_monte_carlo(
            point_scenario(spec, ov), spec.policies, n_runs=2, seed=4, executor="serial", progress=False, study="eq"
        )
        part = a.results[a.results.point == i].drop(columns=["point", "noise.sigma0"]).dropna(axis=1, how="all")
        pd.testing.assert_frame_equal(
            _drop_timing(part.reset_index(drop=True)), _drop_timing(mc), check_dtype=False, check_column_type=False
        )
    assert (a.faults["status"] == "ok").all() and len(a.faults) == 4


def test_fault_counts_from_status_columns():
    frame = pd.DataFrame(
        {
            "fix_status": ["ok", "solver_failed", "inaccurate", "ill_conditioned", "ambiguous"],
            "ekf_status": ["no_track", "initialised", "singular_fim", "reinitialised", "applied"],
            "plan_status": ["no_estimate", "recovering", "ok", "refinement_failed", "ok"],
            "crlb_trace": [1.0, np.inf, 2.0, 3.0, 4.0],
            "err": [np.nan, 1.0, np.nan, 2.0, 3.0],
        }
    )
    c = fault_counts(frame)
    assert c["n_steps"] == 5
    assert (c["fix_failed"], c["fix_inaccurate"], c["ekf_singular"], c["track_restarts"]) == (2, 1, 1, 1)
    assert c["fix_ambiguous"] == 1  # a two-root M = 3 fix: counted, but not a numerical fault
    assert (c["plan_failed"], c["plan_recovering"], c["crlb_nonfinite"], c["err_nonfinite"]) == (1, 1, 1, 1)
    assert c["n_faults"] == 2 + 1 + 1 + 1 + 1


def test_a_failed_trial_is_counted_not_fatal(tmp_path, monkeypatch, capsys):
    """An exception inside one episode becomes a 'failed' row with its message; the others complete."""
    real, calls = simulate.run_episode, []

    def flaky(scenario, policy, *, rng):
        calls.append(policy)
        if len(calls) == 2:
            raise RuntimeError("injected solver crash")
        return real(scenario, policy, rng=rng)

    monkeypatch.setattr(simulate, "run_episode", flaky)
    cfg = tmp_path / "f.toml"
    cfg.write_text(_toml({"runs": "2", "steps": "2"}, G + "M = [3, 4]\n"))
    out = tmp_path / "out"
    assert sweep_main([str(cfg), "--out", str(out), "--executor", "serial", "--no-progress"]) == 0
    assert "1 of 4 episodes failed (first: point 0, RuntimeError: injected solver crash)" in capsys.readouterr().out
    faults = pd.read_parquet(out / "faults.parquet")
    bad = faults[faults.status == "failed"]
    assert bad[["point", "M", "run"]].values.tolist() == [[0, 3, 1]]
    assert bad["error"].iloc[0] == "RuntimeError: injected solver crash"
    df = pd.read_parquet(out / "results.parquet")
    assert sorted(set(zip(df.point, df.run, strict=True))) == [(0, 0), (1, 0), (1, 1)]


# ---------------------------------------------------------------- checkpoint and resume


@pytest.fixture
def finished(tmp_path):
    """A finished tiny sweep: its config, folder and the command that made it."""
    cfg = tmp_path / "tiny.toml"
    cfg.write_text(_toml({"steps": "2"}, G + "M = [3, 4]\n"))
    out = tmp_path / "out"
    argv = [str(cfg), "--out", str(out), "--executor", "serial", "--no-progress", "--chunk-size", "1"]
    assert sweep_main(argv) == 0
    return argv, out


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        ([], "already holds a sweep"),
        (["--resume", "--runs", "2"], "differs: runs"),
        (["--resume", "--seed", "9"], "differs: seed"),
        (["--resume", "--chunk-size", "2"], "chunk_size 1 -> 2"),
    ],
)
def test_refuses_to_mix_sweeps_in_one_folder(finished, capsys, extra, message):
    argv, out = finished
    before = _files(out)
    argv = argv[:-2] if "--chunk-size" in extra else argv  # drop the original --chunk-size 1
    capsys.readouterr()
    assert sweep_main([*argv, *extra]) == 2
    err = capsys.readouterr().err
    assert message in err and "allowed" in err and len(err.splitlines()) == 1
    assert _files(out) == before


def test_resume_of_a_finished_sweep_recomputes_nothing(finished, capsys):
    argv, out = finished
    chunks = {k: v for k, v in _files(out).items() if k.startswith("chunks/chunk-")}
    results = pd.read_parquet(out / "results.parquet")
    capsys.readouterr()
    assert sweep_main([*argv, "--resume"]) == 0
    assert "0 of 2 chunks computed" in capsys.readouterr().out
    assert {k: v for k, v in _files(out).items() if k.startswith("chunks/chunk-")} == chunks
    pd.testing.assert_frame_equal(pd.read_parquet(out / "results.parquet"), results)


#: 2 sizes x 2 policies x 3 runs = 12 episodes of 10 steps, one chunk each: long enough to interrupt.
LONG = _toml(
    {"name": '"kr"', "policies": '["planned", "straight"]', "runs": "3", "seed": "5", "steps": "10"}, G + "M = [3, 4]\n"
)
N_LONG = 12


def _start(cfg: Path, out: Path, *extra: str) -> subprocess.Popen:
    args = [*FOREGROUND, str(cfg), "--out", str(out), "--chunk-size", "1", "--workers", "2", "--no-progress", *extra]
    return subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)


def _wait_for_chunks(proc: subprocess.Popen, out: Path, n: int, timeout: float = 90.0) -> None:
    t0 = time.monotonic()
    while len(list((out / "chunks").glob("chunk-*.parquet"))) < n:
        assert proc.poll() is None, f"the sweep ended before {n} chunks: {proc.communicate()}"
        assert time.monotonic() - t0 < timeout, "no chunks appeared"
        time.sleep(0.02)


def _session(sid: int) -> list[int]:
    pids = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[3]) == sid and fields[0] != "Z":  # fields: state ppid pgrp session ...
            pids.append(int(stat.parent.name))
    return pids


def _wait_for_session_to_end(sid: int, timeout: float = 20.0) -> None:
    t0 = time.monotonic()
    while _session(sid):
        assert time.monotonic() - t0 < timeout, f"processes outlived the killed sweep: {_session(sid)}"
        time.sleep(0.1)


def _cleanup(proc: subprocess.Popen) -> None:
    try:
        os.killpg(proc.pid, signal.SIGKILL)  # the subprocess's own session: its workers too
    except ProcessLookupError:
        pass
    proc.communicate()


def test_sigkill_then_resume_loses_nothing_and_matches_an_uninterrupted_run(tmp_path):
    """Kill -9 mid-sweep, rerun with --resume: the chunks written before the kill are untouched, only the
    missing ones are computed, and results.parquet / faults.parquet equal an uninterrupted run's."""
    cfg = tmp_path / "kr.toml"
    cfg.write_text(LONG)
    out = tmp_path / "out"
    proc = _start(cfg, out)
    try:
        _wait_for_chunks(proc, out, 3)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        _cleanup(proc)
    assert proc.returncode == -signal.SIGKILL
    assert not (out / "results.parquet").exists()
    _wait_for_session_to_end(proc.pid)  # the orphaned workers notice and exit (they never write files)
    before = {k: v for k, v in _files(out).items() if k.startswith("chunks/chunk-")}
    assert 3 <= len(before) < N_LONG

    resumed = subprocess.run(
        [*CLI, str(cfg), "--out", str(out), "--chunk-size", "1", "--workers", "2", "--no-progress", "--resume"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert resumed.returncode == 0, resumed.stderr
    assert f"{N_LONG - len(before)} of {N_LONG} chunks computed" in resumed.stdout
    after = _files(out)
    assert {k: after[k] for k in before} == before  # same mtime and bytes

    ref = run_sweep(load_sweep_toml(cfg), tmp_path / "ref", executor="serial", chunk_size=1, progress=False)
    pd.testing.assert_frame_equal(_drop_timing(pd.read_parquet(out / "results.parquet")), _drop_timing(ref.results))
    pd.testing.assert_frame_equal(pd.read_parquet(out / "faults.parquet"), ref.faults)


HAVE_DASK = importlib.util.find_spec("distributed") is not None
EXECUTOR_ARGS = {
    "processes": [],
    "dask": pytest.param(
        ["--executor", "dask"],
        marks=pytest.mark.skipif(not HAVE_DASK, reason='dask.distributed not installed (pip install "tdoa[dask]")'),
    ),
}


@pytest.mark.parametrize("executor", list(EXECUTOR_ARGS.values()), ids=list(EXECUTOR_ARGS))
def test_sigint_stops_cleanly_keeps_chunks_and_resume_matches_an_uninterrupted_run(tmp_path, executor):
    """Ctrl-C (SIGINT to the process group) mid-sweep, with local processes or a 2-worker Dask LocalCluster:
    exit 130, no traceback, one line with the resume command, only whole chunk files; the printed command
    then finishes the sweep and its results equal an uninterrupted serial run's."""
    cfg = tmp_path / "kr.toml"
    cfg.write_text(LONG)
    out = tmp_path / "out"
    proc = _start(cfg, out, "--seed", "5", *executor)
    try:
        _wait_for_chunks(proc, out, 1)
        os.killpg(proc.pid, signal.SIGINT)  # as Ctrl-C in a terminal: the whole process group
        stdout, stderr = proc.communicate(timeout=30)
    finally:
        _cleanup(proc)
    assert proc.returncode == 130, (stdout, stderr)
    _wait_for_session_to_end(proc.pid)  # workers, forkserver / nanny and scheduler gone too
    assert "Traceback" not in stderr and stdout == ""
    (line,) = stderr.splitlines()
    assert line.startswith("tdoa sweep: interrupted: ") and f"chunks saved in {out / 'chunks'}" in line
    hint = f"tdoa sweep {cfg} --out {out} --seed 5 --chunk-size 1 {' '.join([*executor, '--resume'])}"
    assert line.endswith(f"resume with: {hint}")
    chunks = sorted((out / "chunks").glob("chunk-*.parquet"))
    assert 1 <= len(chunks) < N_LONG and not (out / "results.parquet").exists()
    assert not list((out / "chunks").glob(".*.tmp"))
    for path in chunks:  # whole files only: each reads, with its chunk's rows (10 steps of one episode)
        assert len(pd.read_parquet(path)) == 10, path.name

    resumed = subprocess.run(
        [*CLI, *hint.split()[2:], "--workers", "2", "--no-progress"], capture_output=True, text=True, timeout=120
    )
    assert resumed.returncode == 0, resumed.stderr
    assert f"{N_LONG - len(chunks)} of {N_LONG} chunks computed" in resumed.stdout
    ref = run_sweep(load_sweep_toml(cfg), tmp_path / "ref", executor="serial", chunk_size=1, progress=False)
    pd.testing.assert_frame_equal(_drop_timing(pd.read_parquet(out / "results.parquet")), _drop_timing(ref.results))
    pd.testing.assert_frame_equal(pd.read_parquet(out / "faults.parquet"), ref.faults)


def test_resume_command_after_ctrl_c_is_shell_quoted_and_pastes(tmp_path, monkeypatch, capsys):
    """Ctrl-C with ``--out "my sweeps/x"``: the printed command, split as a shell splits it (shlex), is the
    original invocation plus --resume, and running it finishes the sweep."""
    import shlex

    import tdoa.sweep as sweep_module

    cfg = tmp_path / "tiny config.toml"
    cfg.write_text(_toml({"steps": "2"}, G + "M = [3, 4]\n"))
    out = tmp_path / "my sweeps" / "x"
    argv = [str(cfg), "--out", str(out), "--executor", "serial", "--no-progress", "--chunk-size", "1"]
    real, calls = sweep_module._write_index, []

    def ctrl_c_after_the_first_chunk(*args):  # called once before the chunks, then after each
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        real(*args)

    monkeypatch.setattr(sweep_module, "_write_index", ctrl_c_after_the_first_chunk)
    assert sweep_main(argv) == 130
    (line,) = capsys.readouterr().err.splitlines()
    command = shlex.split(line.split("resume with: ", 1)[1])
    assert command[:2] == ["tdoa", "sweep"]
    assert command[2:] == [str(cfg), "--out", str(out), "--chunk-size", "1", "--executor", "serial", "--resume"]
    monkeypatch.setattr(sweep_module, "_write_index", real)
    assert sweep_main([*command[2:], "--no-progress"]) == 0
    assert "1 of 2 chunks computed" in capsys.readouterr().out


def test_resume_removes_every_temporary_file_it_owns(finished, capsys):
    """Temporary files a kill can leave (during a chunk, index, sweep.json or final write) are removed by
    --resume; files that are not the sweep's own are kept."""
    argv, out = finished
    ours = [
        out / "chunks" / ".index.json.k2j4h1.tmp",
        out / "chunks" / ".chunk-00001.parquet.a8f3bq.tmp",
        out / ".sweep.json.x1y2z3.tmp",
        out / ".results.parquet.0p9o8i.tmp",
        out / ".faults.parquet.abc123.tmp",
        out / ".config.json.qwerty.tmp",
        out / ".manifest.json.asdfgh.tmp",
    ]
    theirs = [out / "chunks" / ".notes.tmp", out / "README.txt"]
    for path in ours + theirs:
        path.write_bytes(b"partial")
    assert sweep_main([*argv, "--resume"]) == 0
    assert [p for p in ours if p.exists()] == []
    assert all(p.exists() for p in theirs)


def test_planner_strategy_key_selects_the_planner():
    """planner.strategy lands in the point's PlannerConfig, so a sweep can compare the planners."""
    base = point_scenario(SweepSpec(), {})
    for strategy in ("barrier", "grid"):
        sc = point_scenario(SweepSpec(), {"planner.strategy": strategy})
        assert sc.planner.strategy == strategy != base.planner.strategy
        assert dataclasses.replace(sc.planner, strategy=base.planner.strategy) == base.planner
