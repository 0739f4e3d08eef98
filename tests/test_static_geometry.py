"""§3, Figs 1-2: the Tr J surface, the optimal layouts, the CRLB maps, and the static_geometry study."""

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

from studies import static_geometry as study
from tdoa import ConstantNoise, crlb_trace, equal_range_eta, equal_range_min_crlb_trace, fim, paper_noise, uaa
from tdoa.paper import TABLE1_R_L, TABLE1_UAV_START
from tdoa.static_geometry import (
    crlb_map,
    equal_range_sensors,
    numeric_optimum,
    optimal_geometry,
    pixel_grid,
    trace_surface,
)

NOISE = paper_noise()  # = paper_scenario().noise: sigma0 = 10 m, r0 = 1000 m, beta = 1e-4
_NEXT_TO_PYTHON = Path(sys.executable).with_name("rerun")
RERUN_CLI = str(_NEXT_TO_PYTHON) if _NEXT_TO_PYTHON.exists() else shutil.which("rerun")


# --- Figure 1 ---------------------------------------------------------------------------------


@pytest.mark.parametrize("variance_term", [True, False])
@pytest.mark.parametrize("step", [1.0, 4.0])
def test_surface_maximum_at_120_120_equals_closed_form(variance_term, step):
    """The unique grid maximum of Tr J is at A = B = 120 deg, with the UAA's value M eta1 (eq 35)."""
    s = trace_surface(NOISE, r=2000.0, step_deg=step, variance_term=variance_term)
    assert s.argmax_deg == (120.0, 120.0)
    eta1, _ = equal_range_eta(3, 2000.0, NOISE.beta, variance_term=variance_term)
    assert s.max_value == pytest.approx(3 * eta1, rel=1e-12)
    top = np.nanmax(s.trace)
    assert np.count_nonzero(s.trace >= top * (1 - 1e-12)) == 1  # one grid point at the top


def test_surface_domain_and_values():
    """NaN exactly where A + B > 360 deg; elsewhere Tr J of the general FIM at bearings (0, A, A + B)."""
    s = trace_surface(NOISE, r=2000.0, step_deg=10.0)
    a, b = np.meshgrid(s.A_deg, s.B_deg, indexing="ij")
    assert np.array_equal(np.isnan(s.trace), a + b > 360.0)
    i, j = 5, 17  # A = 50, B = 170
    theta = np.radians([0.0, 50.0, 220.0])
    J = fim(equal_range_sensors(theta, 2000.0), np.zeros(2), NOISE)
    assert s.trace[i, j] == pytest.approx(J[0, 0] + J[1, 1], rel=1e-13)


def test_surface_j1_and_j1_j2_differ_beyond_r0():
    s = trace_surface(NOISE, r=2000.0, step_deg=10.0)
    s1 = trace_surface(NOISE, r=2000.0, step_deg=10.0, variance_term=False)
    ok = np.isfinite(s.trace)
    assert np.all(s.trace[ok] > s1.trace[ok])  # J2 adds information everywhere


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"r": 2000.0, "step_deg": 7.0}, "step_deg must divide 360"),
        ({"r": 2000.0, "step_deg": 180.0}, "step_deg must divide 360"),
        ({"r": 2000.0, "step_deg": -1.0}, "step_deg must be a finite number > 0"),
        ({"r": 0.0}, "r must be a finite number > 0"),
    ],
)
def test_surface_rejects_bad_input(kwargs, match):
    with pytest.raises(ValueError, match=match):
        trace_surface(NOISE, **kwargs)


def test_surface_rejects_bad_noise():
    with pytest.raises(ValueError, match="noise must be a noise model"):
        trace_surface("paper", r=2000.0)


# --- Figure 2 ---------------------------------------------------------------------------------


@pytest.mark.parametrize("M", [3, 4, 5])
def test_uaa_at_r_l_beats_random_layouts(M):
    """At R_l the UAA's tr CRLB is the closed-form minimum and no random equal-range layout is below it."""
    g = optimal_geometry(M, TABLE1_R_L, NOISE)
    # at r = r0 the r <= r0 branch holds: constant sigma0^2, no J2 -> 4 sigma0^2 / M
    assert g.crlb_trace == pytest.approx(4 * NOISE.sigma0**2 / M, rel=1e-12)
    assert g.bound == pytest.approx(g.crlb_trace, rel=1e-12)
    beta_at_r = NOISE.sigma0**2 / TABLE1_R_L**2
    assert g.bound == pytest.approx(equal_range_min_crlb_trace(M, TABLE1_R_L, beta_at_r, variance_term=False))
    assert np.allclose(np.hypot(*(g.sensors - g.emitter).T), TABLE1_R_L, rtol=1e-11)
    theta = np.random.default_rng(10 + M).uniform(0.0, 2 * np.pi, (20_000, M))
    random = crlb_trace(equal_range_sensors(theta, g.r), np.zeros(2), NOISE)
    assert random.min() >= g.crlb_trace * (1 - 1e-12)


@pytest.mark.parametrize("M", [3, 4, 5])
def test_uaa_beyond_r0_matches_corrected_eq30(M):
    """Beyond r0 (J2 active) the UAA's value is 4 / (M eta1) and random layouts do not beat it."""
    g = optimal_geometry(M, 2000.0, NOISE)
    assert g.crlb_trace == pytest.approx(equal_range_min_crlb_trace(M, 2000.0, NOISE.beta), rel=1e-12)
    assert g.bound == pytest.approx(g.crlb_trace, rel=1e-12)
    theta = np.random.default_rng(20 + M).uniform(0.0, 2 * np.pi, (20_000, M))
    assert crlb_trace(equal_range_sensors(theta, 2000.0), np.zeros(2), NOISE).min() >= g.crlb_trace * (1 - 1e-12)


@pytest.mark.parametrize("M", [3, 4, 5])
def test_numeric_optimum_finds_the_uaa_value(M):
    g = optimal_geometry(M, TABLE1_R_L, NOISE)
    value, theta = numeric_optimum(M, TABLE1_R_L, NOISE, rng=np.random.default_rng(M), n_starts=4)
    assert value >= g.crlb_trace * (1 - 1e-10)
    assert value == pytest.approx(g.crlb_trace, rel=1e-7)
    gaps = np.diff(np.sort(theta), append=np.sort(theta)[0] + 2 * np.pi)
    assert np.allclose(gaps, 2 * np.pi / M, atol=1e-3)  # the optimum found is a UAA


def test_range_equal_to_r0_stays_on_the_inner_branch():
    """uaa(5, r0, theta0=0) puts one sensor 1 ulp beyond r0 (J2 on); optimal_geometry does not."""
    raw = float(crlb_trace(uaa(5, 1000.0), np.zeros(2), NOISE))
    g = optimal_geometry(5, 1000.0, NOISE, theta0=0.0)
    assert raw != pytest.approx(80.0, rel=1e-9)
    assert g.crlb_trace == pytest.approx(80.0, rel=1e-12)


def test_optimal_geometry_constant_noise_and_rotation():
    g = optimal_geometry(4, 3000.0, ConstantNoise(5.0), theta0=0.3, emitter=(100.0, -50.0))
    assert g.crlb_trace == pytest.approx(4 * 25.0 / 4, rel=1e-12)
    assert g.bound == pytest.approx(g.crlb_trace, rel=1e-12)


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda: optimal_geometry(2, 1000.0, NOISE), "M must be an integer >= 3"),
        (lambda: optimal_geometry(4, -1.0, NOISE), "r must be a finite number > 0"),
        (lambda: optimal_geometry(4, 1000.0, NOISE, emitter=[[0, 0]]), "emitter must be one point"),
        (lambda: numeric_optimum(4, 1000.0, NOISE, rng=0), "rng must be a numpy.random.Generator"),
        (lambda: numeric_optimum(4, 1000.0, NOISE, rng=np.random.default_rng(), n_starts=0), "n_starts"),
    ],
)
def test_geometry_rejects_bad_input(call, match):
    with pytest.raises(ValueError, match=match):
        call()


# --- CRLB maps --------------------------------------------------------------------------------


@pytest.mark.parametrize("layout", ["cluster", "uaa"])
@pytest.mark.parametrize("variance_term", [True, False])
def test_map_equals_pointwise_crlb_trace(layout, variance_term):
    sensors = TABLE1_UAV_START if layout == "cluster" else optimal_geometry(4, TABLE1_R_L, NOISE).sensors
    x = pixel_grid(0.0, 15_000.0, 60)
    y = pixel_grid(500.0, 12_000.0, 40)
    m = crlb_map(sensors, NOISE, x=x, y=y, variance_term=variance_term)
    assert m.crlb_trace.shape == (40, 60)
    rng = np.random.default_rng(3)
    for k, j in zip(rng.integers(0, 40, 12), rng.integers(0, 60, 12), strict=True):
        e = np.array([x[j], y[k]])
        ref = float(crlb_trace(sensors, e, NOISE, variance_term=variance_term))
        # the batched and the scalar kernel round differently; inverting J amplifies that by
        # its condition number (up to ~1e8 for J1 alone in the far field)
        lam = np.linalg.eigvalsh(fim(sensors, e, NOISE, variance_term=variance_term))
        assert m.crlb_trace[k, j] == pytest.approx(ref, rel=max(1e-12, 1e-15 * lam[1] / lam[0]))


def test_map_is_inf_on_a_sensor_and_where_singular():
    """A grid point on a sensor (range 0) and a singular FIM both give +inf, without warnings."""
    sensors = np.array([[0.0, 0.0], [1000.0, 0.0], [2000.0, 0.0]])  # collinear
    x = np.array([-500.0, 0.0, 3000.0])
    y = np.array([0.0, 800.0])
    m = crlb_map(sensors, ConstantNoise(10.0), x=x, y=y)
    assert np.isposinf(m.crlb_trace[0, 1])  # on sensor 0
    assert np.isposinf(m.crlb_trace[0, 2])  # on the sensors' line: J singular
    assert np.isfinite(m.crlb_trace[1]).all()


def test_pixel_grid_cell_centres():
    x = pixel_grid(0.0, 15_000.0, 400)
    assert x[0] == pytest.approx(-14_962.5) and x[-1] == pytest.approx(14_962.5)
    assert np.allclose(np.diff(x), 75.0)


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda: pixel_grid(0.0, 1000.0, 1), "n must be an integer >= 2"),
        (lambda: pixel_grid(0.0, -1.0, 10), "half_width must be a finite number > 0"),
        (lambda: pixel_grid(np.nan, 1.0, 10), "center must be a finite coordinate"),
        (lambda: crlb_map(TABLE1_UAV_START, NOISE, x=[1.0, 0.0], y=[0.0]), "x must be strictly increasing"),
        (lambda: crlb_map(TABLE1_UAV_START, NOISE, x=[0.0], y=[[0.0]]), "y must be a non-empty 1-D"),
        (lambda: crlb_map(TABLE1_UAV_START[:2], NOISE, x=[0.0], y=[0.0]), "at least 3 sensors"),
        (lambda: crlb_map(np.stack([TABLE1_UAV_START] * 2), NOISE, x=[0.0], y=[0.0]), "one layout"),
    ],
)
def test_map_rejects_bad_input(call, match):
    with pytest.raises(ValueError, match=match):
        call()


# --- the study --------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def smoke_runs(tmp_path_factory) -> tuple[Path, Path]:
    """The study in smoke mode, twice with the same seed."""
    folders = []
    for name in ("a", "b"):
        out = tmp_path_factory.mktemp(f"static_{name}")
        assert study.main(["--smoke", "--headless", "--seed", "2", "--out", str(out)]) == 0
        folders.append(out / study.STUDY)
    return folders[0], folders[1]


def test_study_writes_the_four_files(smoke_runs):
    folder, _ = smoke_runs
    for name in ("results.parquet", "config.json", "manifest.json", "static_geometry.rrd"):
        assert (folder / name).is_file(), name
    man = json.loads((folder / "manifest.json").read_text())
    assert man["seed"] == 2 and man["smoke"] is True and man["study"] == "static_geometry"
    assert man["wall_time_s"] < 10.0
    assert man["checks"]["trj_surface_M3"]["argmax_deg"] == [120.0, 120.0]
    config = json.loads((folder / "config.json").read_text())
    assert config["R_l"] == TABLE1_R_L and config["M_values"] == [3, 4, 5]
    assert config["noise"]["type"] == "DistanceDependentNoise" and config["noise"]["r0"] == 1000.0
    assert config["trj_surface"]["step_deg"] == study.SMOKE.surface_step_deg
    assert config["crlb_map"]["x"]["n"] == study.SMOKE.map_cells
    assert (folder / "static_geometry.rrd").stat().st_size < 20e6


def test_results_schema(smoke_runs):
    folder, _ = smoke_runs
    df = pd.read_parquet(folder / "results.parquet")
    assert list(df.columns) == ["panel", "layout", "M", "sensor", "x", "y", "value"]
    assert all(isinstance(v, str) for v in df["panel"]) and all(isinstance(v, str) for v in df["layout"])
    for col in ("M", "sensor"):
        assert pd.api.types.is_integer_dtype(df[col]), col
    for col in ("x", "y", "value"):
        assert df[col].dtype == np.float64, col
    layouts = {p: set(g["layout"]) for p, g in df.groupby("panel")}
    assert layouts == {
        "trj_surface": {"M3", "M3_j1"},
        "optimal_geometry": {"M3", "M4", "M5"},
        "crlb_map": {"cluster", "uaa"},
    }
    n_grid = round(360 / study.SMOKE.surface_step_deg) + 1
    cells = study.SMOKE.map_cells
    sizes = df.groupby(["panel", "layout"]).size().to_dict()
    assert sizes == {
        ("trj_surface", "M3"): n_grid**2,
        ("trj_surface", "M3_j1"): n_grid**2,
        ("optimal_geometry", "M3"): 3,
        ("optimal_geometry", "M4"): 4,
        ("optimal_geometry", "M5"): 5,
        ("crlb_map", "cluster"): cells**2,
        ("crlb_map", "uaa"): cells**2,
    }
    geo = df[df["panel"] == "optimal_geometry"]
    assert (df.loc[df["panel"] != "optimal_geometry", "sensor"] == -1).all()
    for layout, g in geo.groupby("layout"):
        M = int(layout[1:])
        assert (g["M"] == M).all() and sorted(g["sensor"]) == list(range(M))
        assert g["value"].nunique() == 1
        assert g["value"].iloc[0] == pytest.approx(4 * NOISE.sigma0**2 / M, rel=1e-12)
        assert np.allclose(np.hypot(g["x"], g["y"]), TABLE1_R_L, rtol=1e-11)
    surf = df[df["panel"] == "trj_surface"]
    assert (surf["M"] == 3).all()
    assert np.array_equal(surf["value"].isna(), surf["x"] + surf["y"] > 360.0)
    top = surf.loc[surf.groupby("layout")["value"].idxmax()]
    assert (top["x"] == 120.0).all() and (top["y"] == 120.0).all()
    maps = df[df["panel"] == "crlb_map"]
    assert (maps["M"] == 4).all()  # both layouts have four sensors
    assert (maps["value"] > 0).all()
    row = maps[maps["layout"] == "cluster"].iloc[1234]
    ref = float(crlb_trace(TABLE1_UAV_START, np.array([row["x"], row["y"]]), NOISE))
    assert row["value"] == pytest.approx(ref, rel=1e-12)


def _chunks(rrd: Path):
    return RrdReader(rrd).stream().to_chunks()


def test_recording_entity_paths(smoke_runs):
    folder, _ = smoke_runs
    rrd = folder / "static_geometry.rrd"
    chunks = _chunks(rrd)
    paths = {c.entity_path for c in chunks}
    expected = {"/description"}
    for s in ("M3", "M3_j1"):
        expected |= {f"/trj_surface/{s}/{e}" for e in ("image", "argmax", "axes")}
    for M in (3, 4, 5):
        expected |= {f"/optimal_geometry/M{M}/{e}" for e in ("sensors", "emitter", "bearings", "range")}
    for g in ("cluster", "uaa"):
        expected |= {f"/crlb_map/{g}/{e}" for e in ("image", "sensors", "emitter", "axes")}
    assert expected <= paths, sorted(expected - paths)
    assert all(c.is_static for c in chunks)  # no log_time, no log_tick
    (bp,) = RrdReader(rrd).blueprints()
    assert bp.application_id == "tdoa_static_geometry"

    df = pd.read_parquet(folder / "results.parquet")
    for c in chunks:
        if c.entity_path == "/optimal_geometry/M5/sensors":
            logged = np.array(c.to_record_batch().column("Points2D:positions").to_pylist()[0])
    g = df[(df["panel"] == "optimal_geometry") & (df["layout"] == "M5")].sort_values("sensor")
    np.testing.assert_allclose(logged, np.c_[g["x"], -g["y"]], atol=1e-3)  # north up: y flipped, float32
    for c in chunks:
        if c.entity_path == "/crlb_map/uaa/image":
            fmt = c.to_record_batch().column("Image:format").to_pylist()[0][0]
            assert (fmt["width"], fmt["height"]) == (study.SMOKE.map_cells, study.SMOKE.map_cells)


def test_rrd_verify(smoke_runs):
    folder, _ = smoke_runs
    out = subprocess.run(
        [RERUN_CLI, "rrd", "verify", str(folder / "static_geometry.rrd")], capture_output=True, text=True
    )
    assert out.returncode == 0, out.stderr


def test_same_inputs_same_recording(smoke_runs):
    a, b = smoke_runs
    out = subprocess.run(
        [RERUN_CLI, "rrd", "compare", str(a / "static_geometry.rrd"), str(b / "static_geometry.rrd")],
        capture_output=True,
        text=True,
    )
    assert out.returncode == 0, out.stderr[-4000:]


def test_help_says_runs_and_steps_are_ignored(capsys):
    with pytest.raises(SystemExit):
        study.main(["--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "ignored: this study has no Monte Carlo runs" in text
