"""The paper's §5 claims on small Monte Carlo runs, where they are robust (full scale: the studies and the report).

Each fixture runs the study's own scenario (``studies.<name>``) for a few runs x 150 steps,
so a change in the engine that breaks a claim fails here, not only in the report.
Robust statistics (medians over runs and steps) are used where a single lost track would
decide a mean over 4-6 runs. The headline claims (planned vs straight, the J1 + J2 vs J1
objective ablation, the physical limit) are judged at three seeds by the report's own rules
(:mod:`tdoa.report.claims_sim`, 95% bootstrap intervals), through the same multi-seed path
the report uses (:attr:`tdoa.report.data.StudyData.replicas`).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from studies import angle_rule, distance_rule, dynamic_emitter, swarm_size
from studies._cli import StudyArgs, run_arms
from tdoa.metrics import orbit_onsets, spread_index
from tdoa.report.claims_sim import LIMIT_MARGIN, simulation_claims
from tdoa.report.data import STUDIES, StudyData

N_RUNS = 4
STEPS = 150
SEEDS = (0, 1, 2)
HEADLINE_RUNS = 6


def _run(study, arms, *, seed=11, runs=N_RUNS, config=False):
    args = StudyArgs(runs=runs, steps=STEPS, seed=seed, out=None, smoke=False, executor=None, rerun=None)
    df, cfg, _ = run_arms(study, arms, args, progress=False)
    return (df, cfg) if config else df


def _late_median_error(df: pd.DataFrame, by: str = "policy") -> pd.Series:
    return df[df.step >= 20].groupby(by).err.median()


@pytest.fixture(scope="module")
def angle():
    from studies._cli import Arm

    return _run("angle_rule", [Arm("default", angle_rule.scenario(), angle_rule.POLICIES)])


@pytest.fixture(scope="module")
def distance_seeds() -> dict[int, StudyData]:
    """distance_rule's arms that the headline claims read (planned, straight, planned_j1, suite, no_fan; not the
    horizon planner), HEADLINE_RUNS runs x 150 steps at each of SEEDS, as the report loads it (seed in the manifest)."""
    out = {}
    arms = [arm for arm in distance_rule.arms() if arm.label != "horizon_planner"]
    for seed in SEEDS:
        df, cfg = _run("distance_rule", arms, seed=seed, runs=HEADLINE_RUNS, config=True)
        out[seed] = StudyData(STUDIES["distance_rule"], Path("distance_rule"), df, cfg, {"seed": seed})
    return out


@pytest.fixture(scope="module")
def distance(distance_seeds):
    return distance_seeds[0].df


def _headline(distance_seeds, key):
    """The report's claim ``key`` at each seed alone, and across the three seeds (replicas)."""
    studies = {name: StudyData(spec, Path(name), None, reason="not in this test") for name, spec in STUDIES.items()}
    per_seed = {}
    for seed, sd in distance_seeds.items():
        studies["distance_rule"] = sd
        per_seed[seed] = next(c for c in simulation_claims(studies) if c.key == key)
    first, *rest = distance_seeds.values()
    studies["distance_rule"] = dataclasses.replace(first, replicas=tuple(rest))
    return per_seed, next(c for c in simulation_claims(studies) if c.key == key)


def _ratio(claim) -> float:
    """The point estimate of the first ratio in a claim's measured text ("... ratio a/b = 0.123 (95% CI ...")."""
    return float(claim.measured.split(" = ", 1)[1].split(" ", 1)[0])


def _combined(per_seed) -> str:
    votes = {c.verdict for c in per_seed.values()}
    return votes.pop() if len(votes) == 1 else "inconclusive across seeds"


def test_headline_planned_beats_straight_at_three_seeds(distance_seeds):
    """§5.2 headline, by the report's rule (tracking-window median error ratio planned/straight, paired 95% CI):
    at 6 runs per seed the point ratio is <= 0.2 at every seed (measured 0.008-0.065: a 3x margin) and no seed
    finds planned worse (differs); whether the interval clears 1 depends on the seed at this run count (a lost
    planned track widens it), and the three-seed row then says "inconclusive across seeds"."""
    per_seed, combined = _headline(distance_seeds, "S52_BEATS")
    for seed, claim in per_seed.items():
        assert claim.verdict in ("holds", "inconclusive"), (seed, claim.measured)
        assert _ratio(claim) <= 0.2, (seed, claim.measured)
    assert combined.verdict == _combined(per_seed) and combined.seeds == SEEDS


def test_headline_ablation_at_three_seeds(distance_seeds):
    """Ablation headline (J1 + J2 objective vs J1 objective, tracking-window median error ratio, paired 95% CI):
    at 6 runs per seed the interval contains 1 at every seed (measured points 0.76-0.99): the J2 term of the
    objective makes no difference detectable at this run count, so the row is "inconclusive" at each seed and
    across seeds; the point ratio stays within [0.5, 2]."""
    per_seed, combined = _headline(distance_seeds, "ABL_J2")
    for seed, claim in per_seed.items():
        assert claim.verdict == "inconclusive", (seed, claim.measured)
        assert 0.5 <= _ratio(claim) <= 2.0, (seed, claim.measured)
    assert combined.verdict == "inconclusive"


def test_headline_physical_limit_at_three_seeds(distance_seeds):
    """Physical limit, rule: per run tr CRLB (J1 + J2, truth) at step 150 of the default method (suite), against
    LIMIT_MARGIN x tr CRLB of a UAA of M = 4 on R_l (100 m² for the Table 1 noise), i.e. 110 m². Asserted on the
    pooled 18 runs of the three seeds (6 each): the 95% bootstrap CI of the median is <= 110 m²; and at each seed
    the LIMIT_UAA row does not differ (its CI is not wholly above 110 m²) and its median is <= 110 m².

    Margin: at 50 runs at each of seeds 0-2 (``tdoa study distance_rule --runs 50 --seed S``) no suite run (the
    default: the far-field fan, then the trajectory planner) ended above 110 m²: all 150 at 102.6-102.7 m² (the
    same without the transit, no_fan: 102.5-102.8 m²). A track lost in the hand-over and recovered late can end
    above 110 m²; one such run among 6 makes that seed's 6-run CI straddle 110 m² (inconclusive), and the pooled
    median's CI passes 110 m² only if about half of the 18 resampled runs are such runs.

    Re-deriving the margin for a new planner: run ``tdoa study distance_rule --runs 50 --seed S`` for S = 0, 1, 2
    (extra seeds under results/seeds/S/), read the LIMIT_UAA row (the CI of each seed), and set LIMIT_MARGIN in
    tdoa/report/claims_sim.py to a round value above the largest upper CI end over the seeds divided by 100 m²."""
    from tdoa.report.bootstrap import bootstrap, median_of

    assert LIMIT_MARGIN == 1.1
    per_seed, _ = _headline(distance_seeds, "LIMIT_UAA")
    assert all(c.verdict in ("holds", "inconclusive") for c in per_seed.values()), {s: c.measured for s, c in
                                                                                     per_seed.items()}  # fmt: skip
    finals = []
    for sd in distance_seeds.values():
        last = sd.df[(sd.df.policy == "suite") & (sd.df.step == sd.df.step.max())]
        assert last.crlb_trace.median() <= 110.0
        finals.extend(last.crlb_trace.tolist())
    assert len(finals) == 3 * HEADLINE_RUNS
    assert bootstrap(median_of, np.array(finals)).hi <= 110.0


@pytest.fixture(scope="module")
def sizes():
    return _run("swarm_size", swarm_size.arms())


@pytest.fixture(scope="module")
def dynamic():
    return _run("dynamic_emitter", [arm for arm in dynamic_emitter.arms() if arm.label == "default"])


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
    """§5.3, Fig 6: steady-state error (median over runs and steps 100-150) falls with M: M = 5 < M = 4 < M = 3, for
    the paper's method (the ``planned`` arms, as the report's S53_M row judges it). This suite's arms are not part
    of the claim: their late errors (~1-2 m) follow track bounds that differ across M by less than the spread of
    4 runs."""
    paper = sizes[sizes.policy == "planned"]
    late = paper[paper.step >= 100].groupby("M").err.median()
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
