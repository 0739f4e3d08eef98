"""The paper's §5 claims on small Monte Carlo runs, where they are robust (full scale: the studies and the report).

Each fixture runs the study's own scenario (``studies.<name>``) for a few runs x 150 steps,
so a change in the engine that breaks a claim fails here, not only in the report.
Robust statistics (medians over runs and steps) are used where a single lost track would
decide a mean over 4-6 runs; the report measures the paper's RMSE at 50 runs.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from studies import angle_rule, distance_rule, dynamic_emitter, swarm_size
from studies._cli import StudyArgs, run_arms
from tdoa.metrics import orbit_onsets, spread_index

N_RUNS = 4
STEPS = 150


def _run(study, arms) -> pd.DataFrame:
    args = StudyArgs(runs=N_RUNS, steps=STEPS, seed=11, out=None, smoke=False, executor=None, rerun=None)
    df, _, _ = run_arms(study, arms, args, progress=False)
    return df


def _late_median_error(df: pd.DataFrame, by: str = "policy") -> pd.Series:
    return df[df.step >= 20].groupby(by).err.median()


@pytest.fixture(scope="module")
def angle():
    from studies._cli import Arm

    return _run("angle_rule", [Arm("default", angle_rule.scenario(), angle_rule.POLICIES)])


@pytest.fixture(scope="module")
def distance():
    return _run("distance_rule", distance_rule.arms()[:1])


@pytest.fixture(scope="module")
def sizes():
    return _run("swarm_size", swarm_size.arms())


@pytest.fixture(scope="module")
def dynamic():
    from studies._cli import Arm

    return _run("dynamic_emitter", [Arm("default", dynamic_emitter.scenario(), dynamic_emitter.POLICIES)])


def _spread(df: pd.DataFrame) -> np.ndarray:
    """(runs, steps) spread index |sum_i exp(j theta_i)| / M."""
    return np.array([spread_index(run) for _, run in df.groupby("run")])


def test_5_1_uavs_spread_in_angle(angle):
    """§5.1, Fig 4b: under the planner |sum_i exp(j theta_i)| / M falls from ~1 (a tight cluster) towards 0 (a UAA)."""
    planned = _spread(angle[angle.policy == "planned"])
    start, end = np.median(planned[:, 0]), np.median(planned[:, -1])
    assert start > 0.99 and end < 0.3
    straight = _spread(angle[angle.policy == "straight"])
    assert np.median(straight[:, -1]) > end + 0.3  # the baseline stays more bunched


def test_5_1_planned_beats_straight(angle):
    med = _late_median_error(angle)
    assert med["planned"] < med["straight"], med


def test_5_2_a_uav_reaches_r_l_and_orbits(distance):
    """§5.2: some UAV closes to R_l and then circles the emitter (the paper: UAV1 at about t = 63 s)."""
    planned = distance[distance.policy == "planned"]
    onsets = orbit_onsets(planned, distance_rule.scenario().planner.R_l)
    per_run = onsets.groupby("run").onset_t.min()
    assert (per_run.notna()).sum() >= N_RUNS - 1, onsets
    assert per_run.min() >= 60.0  # 11 km at 150 m/s cannot be closed sooner than ~67 s


def test_5_2_planned_beats_straight(distance):
    med = _late_median_error(distance)
    assert med["planned"] < med["straight"]


def test_5_3_larger_swarm_lower_error(sizes):
    """§5.3, Fig 6: steady-state error (median over runs and steps 100-150) falls with M: M = 5 < M = 4 < M = 3."""
    late = sizes[sizes.step >= 100].groupby("M").err.median()
    assert late[5] < late[4] < late[3], late


def test_5_4_planned_tracks_better_than_straight(dynamic):
    med = _late_median_error(dynamic)
    assert med["planned"] < med["straight"], med


def test_claims_helpers_on_a_known_geometry():
    """The claim statistics on hand-made frames: a UAA has spread index 0; a UAV circling on R_l from t = 4 s orbits."""
    theta = np.deg2rad([0.0, 90.0, 180.0, 270.0])
    rows = {"policy": "p", "run": 0, "step": 1, "t": 0.0, "x_true": 0.0, "y_true": 0.0, "M": 4}
    for i, th in enumerate(theta):
        rows[f"x_uav{i}"], rows[f"y_uav{i}"] = 1000 * np.cos(th), 1000 * np.sin(th)
    assert spread_index(pd.DataFrame([rows]))[0] == pytest.approx(0.0, abs=1e-12)

    steps = np.arange(1, 61)
    phase = np.where(steps < 5, 0.0, (steps - 5) * 0.15)
    r = np.where(steps < 5, 3000.0 - 450.0 * (steps - 1), 1000.0)
    frame = pd.DataFrame(
        {"policy": "p", "run": 0, "step": steps, "t": steps - 1.0, "x_true": 0.0, "y_true": 0.0, "M": 1}
        | {"x_uav0": r * np.cos(phase), "y_uav0": r * np.sin(phase)}
    )
    onset = orbit_onsets(frame, 1000.0)
    assert onset.onset_t.iloc[0] == pytest.approx(4.0)
