"""Scenarios (Table 1 and variants) and the results files."""

from __future__ import annotations

import dataclasses
import json
import os

import numpy as np
import pandas as pd
import pytest

from tdoa import ConstantNoise, paper_noise
from tdoa.io import load_results, manifest, save_results
from tdoa.paper import TABLE1_UAV_START
from tdoa.scenario import (
    Scenario,
    initial_positions,
    paper_scenario,
    replace_planner,
    scenario_from_dict,
    scenario_to_dict,
)


def test_paper_scenario_is_table1():
    """paper_scenario(): the §5 start, heading north, static emitter at the origin, Table 1 planner values."""
    sc = paper_scenario()
    np.testing.assert_array_equal(sc.start_positions, TABLE1_UAV_START)
    assert sc.heading_start == pytest.approx(np.pi / 2)
    assert sc.emitter_start == (0.0, 0.0, 0.0, 0.0) and sc.emitter_motion == "static"
    p = sc.planner
    assert (p.v0, p.T, p.R_h, p.R_l, p.c_l, p.c_h, p.gamma) == (150.0, 1.0, 30e3, 1e3, 200.0, 15e3, 1e-8)
    assert p.u_max == pytest.approx(np.deg2rad(15.0))
    assert p.crlb_steps == 3 and p.variance_term
    assert sc.noise == paper_noise() and sc.n_steps == 150 and sc.ref == 0


def test_dynamic_emitter_scenario():
    """emitter='cv': x_t(1) = [0, 50/sqrt2, 0, 50/sqrt2] and a constant-velocity EKF (§5.4)."""
    sc = paper_scenario(emitter="cv")
    v = 50.0 / np.sqrt(2.0)
    assert sc.emitter_start == pytest.approx((0.0, v, 0.0, v)) and sc.emitter_motion == "cv"
    assert sc.ekf.motion == "cv"


@pytest.mark.parametrize("M", [3, 4, 5, 6, 7, 8])
def test_initial_positions_respect_the_constraints(M):
    """The chosen starts for other M keep the square, and every pair is at least c_l = 200 m apart."""
    X = initial_positions(M)
    assert X.shape == (M, 2)
    np.testing.assert_array_equal(X[: min(M, 4)], TABLE1_UAV_START[: min(M, 4)])
    i, j = np.triu_indices(M, 1)
    assert np.hypot(*(X[i] - X[j]).T).min() > 200.0


@pytest.mark.parametrize(
    "sc",
    [paper_scenario(), paper_scenario(5, noise=ConstantNoise(10.0)), paper_scenario(3, emitter="cv")],
)
def test_scenario_round_trips_through_json(sc):
    """scenario_to_dict is JSON-ready, records every default, and scenario_from_dict inverts it."""
    data = json.loads(json.dumps(scenario_to_dict(sc)))
    assert data["planner"]["u_max"] == sc.planner.u_max and "gamma" in data["planner"]
    assert scenario_from_dict(data) == sc


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (dict(uav_start=((0.0, 0.0), (1.0, 1.0))), "uav_start must be M >= 3"),
        (dict(emitter_start=(0.0, 0.0)), "emitter_start must be a finite state"),
        (dict(estimator="music"), "estimator must be one of"),
        (dict(n_steps=0), "n_steps must be an integer >= 1"),
        (dict(ref=7), r"ref must be an integer in \[0, 4\)"),
        (dict(init_std=-1.0), "init_std must be a finite number > 0"),
        (dict(init_covariance="crlb"), "init_covariance must be one of"),
        (dict(gate=0.0), "gate must be a finite chi-square threshold > 0"),
        (dict(noise="loud"), "noise must be a noise model"),
        (dict(gate="13.8"), "gate must be a finite chi-square threshold > 0; got '13.8'"),
        (dict(heading_start=None), r"heading_start must be a finite angle \[rad\]; got None"),
        (dict(uav_start=(("a", "b"),) * 4), "uav_start must be M >= 3"),
        (dict(n_steps=5.0), "n_steps must be an integer >= 1; got 5.0"),
        (dict(planner={}), "planner must be a PlannerConfig; got {}"),
        (dict(ekf=None), "ekf must be an EKFConfig; got None"),
    ],
)
def test_bad_scenario(kwargs, match):
    """Invalid scenario fields raise ValueError naming the field."""
    with pytest.raises(ValueError, match=match):
        dataclasses.replace(Scenario(), **kwargs)


def test_results_round_trip_and_are_atomic(tmp_path):
    """save_results writes parquet + config + manifest, load_results reads them back, no temp files remain."""
    df = pd.DataFrame({"policy": ["planned", "straight"], "step": [1, 1], "err": [1.5, np.nan]})
    config = scenario_to_dict(paper_scenario())
    man = manifest(seed=7, wall_time_s=1.25, study="unit")
    save_results(tmp_path / "out", df, config, man)
    back, cfg, m = load_results(tmp_path / "out")
    pd.testing.assert_frame_equal(back, df)
    assert cfg == json.loads(json.dumps(config))
    assert m["seed"] == 7 and m["study"] == "unit" and m["versions"]["numpy"] == np.__version__
    assert m["cores"] >= 1
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["config.json", "manifest.json", "results.parquet"]
    mask = os.umask(0)
    os.umask(mask)
    assert ((tmp_path / "out" / "config.json").stat().st_mode & 0o777) == 0o666 & ~mask  # not mkstemp's 0600


def test_bad_scenario_data():
    """scenario_from_dict names what is missing or unknown instead of a bare KeyError or TypeError."""
    data = scenario_to_dict(paper_scenario())
    with pytest.raises(ValueError, match=r"missing \['noise'\], unknown \[\]"):
        scenario_from_dict({k: v for k, v in data.items() if k != "noise"})
    with pytest.raises(ValueError, match=r"missing \[\], unknown \['bogus'\]"):
        scenario_from_dict(data | {"bogus": 1})
    with pytest.raises(ValueError, match=r"noise type must be one of .* got 'Loud'"):
        scenario_from_dict(data | {"noise": data["noise"] | {"type": "Loud"}})


def test_numpy_scalars_are_numbers():
    """numpy scalars (np.arange, np.linspace) are accepted where Python numbers are, and stored as Python numbers, so
    the scenario still serialises to JSON."""
    sc = dataclasses.replace(Scenario(), n_steps=np.int64(20), gate=np.float32(9.21), ref=np.int32(1))
    assert (type(sc.n_steps), type(sc.gate), type(sc.ref)) == (int, float, int)
    assert sc.n_steps == 20 and sc.gate == pytest.approx(9.21) and sc.ref == 1
    json.dumps(scenario_to_dict(sc))
    planner = dataclasses.replace(sc.planner, u_max=np.float32(0.1), grid_levels=np.int64(5))
    assert (type(planner.u_max), type(planner.grid_levels)) == (float, int)


def test_bad_sdp_reweight():
    """sdp_reweight must be a non-negative integer."""
    with pytest.raises(ValueError, match="sdp_reweight must be an integer >= 0"):
        dataclasses.replace(Scenario(), sdp_reweight=-1)


def test_replace_planner_changes_only_the_named_planner_fields():
    """replace_planner: a new scenario whose PlannerConfig differs in the named fields only (the original unchanged),
    validated as PlannerConfig validates; an unknown field or a bad value is an error naming it."""
    sc = paper_scenario()
    out = replace_planner(sc, transit=None, c_l=250.0)
    assert out.planner.transit is None and out.planner.c_l == 250.0 and sc.planner.transit == "fan"
    assert out.planner == dataclasses.replace(sc.planner, transit=None, c_l=250.0)
    assert dataclasses.replace(out, planner=sc.planner) == sc
    with pytest.raises(ValueError, match="transit_rtol"):
        replace_planner(sc, transit_rtol=2.0)
    with pytest.raises(TypeError, match="no_such_field"):
        replace_planner(sc, no_such_field=1)
