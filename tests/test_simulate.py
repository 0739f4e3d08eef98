"""The closed loop (run_episode) and the Monte Carlo runner."""

from __future__ import annotations

import dataclasses
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pandas as pd
import pytest

from tdoa.dynamics import wrap_angle
from tdoa.scenario import paper_scenario, replace_planner
from tdoa.simulate import COLUMNS, run_episode, run_monte_carlo

SHORT = dataclasses.replace(paper_scenario(), n_steps=12)


def test_episode_arrays_and_frame_columns():
    """An episode stacks one entry per step; the Monte Carlo frame has the documented columns in order."""
    ep = run_episode(SHORT, "planned", rng=np.random.default_rng(0))
    assert ep.uav.shape == (12, 4, 2) and ep.headings.shape == (12, 4) and ep.truth.shape == (12, 2)
    np.testing.assert_array_equal(ep.uav[0], SHORT.start_positions)
    df = run_monte_carlo(SHORT, ("planned", "straight"), n_runs=2, seed=1, executor="serial", progress=False)
    assert list(df.columns[: len(COLUMNS)]) == list(COLUMNS)
    assert {f"x_uav{i}" for i in range(4)} <= set(df.columns)
    assert len(df) == 2 * 2 * 12
    assert list(df.policy.unique()) == ["planned", "straight"]


@pytest.mark.parametrize("emitter", ["static", "cv"])
def test_track_bound_column_is_the_bound_of_the_recorded_snapshots(emitter):
    """crlb_trace_track is the trace of the track bound (no prior) from the frame's own UAV and emitter positions,
    under the true motion: the summed snapshot information (static, from step 1), the CV recursion (infinite at
    step 1, finite after); it never exceeds the one-snapshot bound and never rises for a static emitter."""
    from tdoa import fim
    from tdoa.track_bound import TrackModel, track_bound_trace

    scen = dataclasses.replace(paper_scenario(emitter=emitter), n_steps=12)
    df = run_monte_carlo(scen, ("planned",), n_runs=1, seed=3, executor="serial", progress=False)
    S = np.stack([df[[f"x_uav{i}", f"y_uav{i}"]].to_numpy() for i in range(4)], 1)
    J = fim(S, df[["x_true", "y_true"]].to_numpy(), scen.noise)
    model = TrackModel("static") if emitter == "static" else TrackModel("cv", 1.0, 0.0)
    got = df["crlb_trace_track"].to_numpy()
    np.testing.assert_allclose(got, track_bound_trace(J, model), rtol=1e-12)
    if emitter == "static":
        np.testing.assert_allclose(got[0], df["crlb_trace"].iloc[0], rtol=1e-9)
        assert (np.diff(got) <= 1e-12 * got[1:]).all()
    else:
        assert np.isinf(got[0]) and np.isfinite(got[1:]).all()
    assert (got[1:] <= df["crlb_trace"].to_numpy()[1:] * (1 + 1e-9)).all()


def test_waypoints_follow_eq50_and_the_turn_limit():
    """x_i(k+1) = x_i(k) + v0 T (cos u, sin u), and |u_i(k) - u_i(k-1)| <= u_max at every step."""
    ep = run_episode(SHORT, "planned", rng=np.random.default_rng(2))
    cfg = SHORT.planner
    step = ep.uav[1:] - ep.uav[:-1]
    expected = cfg.v0 * cfg.T * np.stack([np.cos(ep.headings[:-1]), np.sin(ep.headings[:-1])], -1)
    np.testing.assert_allclose(step, expected, rtol=0, atol=1e-9)  # positions ~1e4 m: rounding ~1e-12 m
    prev = np.vstack([np.full(4, SHORT.heading_start), ep.headings[:-1]])
    assert np.abs(wrap_angle(ep.headings - prev)).max() <= cfg.u_max + 1e-12
    np.testing.assert_allclose(ep.turn, np.abs(wrap_angle(ep.headings - prev)).max(axis=1))


def test_true_range_margin_is_against_the_emitter_at_the_next_step():
    """margins_true[:, 1] = min_i |x_i(k+1) - x_t(k+1)| - R_l at every step, the last one included (the
    emitter's state at step n + 1 follows eq 60 from step n); checked on the moving emitter of §5.4."""
    scen = dataclasses.replace(paper_scenario(emitter="cv", preset="paper"), n_steps=6)
    ep = run_episode(scen, "straight", rng=np.random.default_rng(0))
    cfg = scen.planner
    nxt = ep.uav[-1] + cfg.v0 * cfg.T * np.stack([np.cos(ep.headings[-1]), np.sin(ep.headings[-1])], -1)
    uav_next = np.concatenate([ep.uav[1:], nxt[None]])
    v = np.array([scen.emitter_start[1], scen.emitter_start[3]])
    truth_next = ep.truth + cfg.T * v  # constant velocity, no process noise
    expected = np.sqrt(((uav_next - truth_next[:, None, :]) ** 2).sum(-1)).min(axis=1) - cfg.R_l
    np.testing.assert_allclose(ep.margins_true[:, 1], expected, rtol=0, atol=1e-6)


def test_same_seed_same_frame_for_any_executor():
    """The frame depends on the seed only: serial, threads and local processes give identical frames."""
    kw = dict(n_runs=3, seed=11, progress=False)
    serial = run_monte_carlo(SHORT, ("planned", "straight"), executor="serial", **kw)
    with ThreadPoolExecutor(2) as pool:
        threads = run_monte_carlo(SHORT, ("planned", "straight"), executor=pool, **kw)
    procs = run_monte_carlo(SHORT, ("planned", "straight"), **kw)
    timing = [c for c in serial.columns if c.startswith("t_") and c.endswith("_s")]
    for other in (threads, procs):
        pd.testing.assert_frame_equal(serial.drop(columns=timing), other.drop(columns=timing))
    different = run_monte_carlo(SHORT, ("planned",), executor="serial", n_runs=3, seed=12, progress=False)
    planned = serial[serial.policy == "planned"]
    assert not np.allclose(different.x_fix.to_numpy(), planned.x_fix.to_numpy(), equal_nan=True)


def test_runs_share_random_numbers_across_policies():
    """Run r of every policy draws the same first TDOA snapshot (common random numbers), so step 1 agrees."""
    df = run_monte_carlo(SHORT, ("planned", "straight"), n_runs=2, seed=5, executor="serial", progress=False)
    first = df[df.step == 1].set_index(["policy", "run"])
    np.testing.assert_array_equal(first.loc["planned"].x_fix.to_numpy(), first.loc["straight"].x_fix.to_numpy())


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (dict(n_runs=0), "n_runs must be an integer >= 1"),
        (dict(seed=-1), "seed must be a non-negative integer"),
        (dict(policies=("planned", "teleport")), "policy must be one of"),
        (dict(policies=("planned", "planned")), "policies must have distinct names"),
        (dict(policies="planned"), r"policies must be a non-empty sequence .* got 'planned'"),
        (dict(policies=()), r"policies must be a non-empty sequence .* got \(\)"),
        (dict(executor="threads"), "executor must be None, 'serial' or an executor with a map method; got 'threads'"),
    ],
)
def test_monte_carlo_bad_input(kwargs, match):
    """Bad Monte Carlo arguments raise ValueError before any work."""
    args = dict(policies=("planned",), n_runs=1, seed=0, progress=False) | kwargs
    with pytest.raises(ValueError, match=match):
        run_monte_carlo(SHORT, args.pop("policies"), **args)


def test_monte_carlo_takes_numpy_counts():
    """n_runs from numpy (np.int64) is an integer like any other."""
    df = run_monte_carlo(SHORT, ("straight",), n_runs=np.int64(1), seed=np.int64(0), executor="serial", progress=False)
    assert df.run.unique().tolist() == [0]


def test_episode_bounds_equal_the_public_crlb():
    """The per-step bounds recorded by run_episode are tdoa.crlb_trace at the truth (J1 + J2, and J1 alone) and at
    the estimate, and fim_eig the eigenvalues of tdoa.fim at the truth (rel 1e-9)."""
    # The loop's scalar kernel and the batched one sum in different orders; J1 alone at the far-field
    # start has a condition number of ~1e6, which turns rounding into ~1e-12 relative differences.
    from tdoa import crlb_trace, fim

    ep = run_episode(SHORT, "straight", rng=np.random.default_rng(4))
    noise = SHORT.noise
    np.testing.assert_allclose(ep.crlb_true, crlb_trace(ep.uav, ep.truth, noise), rtol=1e-9)
    np.testing.assert_allclose(ep.crlb_true_j1, crlb_trace(ep.uav, ep.truth, noise, variance_term=False), rtol=1e-9)
    est = ep.ekf_mean
    ok = np.isfinite(est).all(axis=1)
    assert ok.sum() >= 6
    np.testing.assert_allclose(ep.crlb_est[ok], crlb_trace(ep.uav[ok], est[ok], noise), rtol=1e-9)
    np.testing.assert_allclose(ep.fim_eig, np.linalg.eigvalsh(fim(ep.uav, ep.truth, noise)), rtol=1e-9)


def test_loop_draw_equals_simulate_tdoa():
    """draw_tdoa (the loop's per-step draw on checked inputs) consumes the generator exactly as simulate_tdoa."""
    from tdoa.measurement import draw_tdoa, simulate_tdoa

    s = np.random.default_rng(3).uniform(-1e4, 1e4, (5, 2))
    for ref in range(5):
        a = simulate_tdoa(s, np.array([10.0, -20.0]), SHORT.noise, ref=ref, rng=np.random.default_rng(ref))
        b = draw_tdoa(s, np.array([10.0, -20.0]), SHORT.noise, ref, np.random.default_rng(ref))
        np.testing.assert_array_equal(a, b)


def test_ambiguous_fixes_feed_the_filter_only_with_a_track():
    """M = 3: a two-root (AMBIGUOUS) fix is the root nearest the track's estimate; with ambiguous_fixes="track"
    the filter takes it once a track exists (through the innovation gate), with "drop" never."""
    base = dataclasses.replace(paper_scenario(3, preset="paper"), n_steps=80)
    eps = {m: run_episode(dataclasses.replace(base, ambiguous_fixes=m), "planned", rng=np.random.default_rng(0))
           for m in ("track", "drop")}  # fmt: skip
    for mode, ep in eps.items():
        amb = ep.fix_status == "ambiguous"
        assert amb.sum() >= 5, mode  # the case occurs on this run
        if mode == "drop":
            assert set(ep.ekf_status[amb]) <= {"no_measurement", "no_track"}
        else:
            assert ((ep.ekf_status == "applied") & amb).sum() >= 5
    with pytest.raises(ValueError, match="ambiguous_fixes must be 'track' or 'drop'"):
        dataclasses.replace(base, ambiguous_fixes="nearest")


def test_nees_and_nis_columns_recompute_from_the_recorded_track():
    """nees = e^T P^-1 e of the recorded estimate and covariance against the truth; nis = nu^T S^-1 nu of the fix
    against the previous step's track (static model, Q = 0: the prediction is the previous posterior) with
    S = P + J^-1 at the prediction (the filter's information model), for every step whose fix was gated or
    applied (rel 1e-9). R = J^-1 throughout (fix_r_at="prediction"; tests/test_tracker.py checks the spread R)."""
    from tdoa import fim

    scen = dataclasses.replace(SHORT, ekf=dataclasses.replace(SHORT.ekf, fix_r_at="prediction"))
    for seed in (0, 1):
        ep = run_episode(scen, "planned", rng=np.random.default_rng(seed))
        e = ep.ekf_mean - ep.truth
        has = np.isfinite(ep.ekf_mean).all(axis=1)
        nees = np.einsum("ki,kij,kj->k", e[has], np.linalg.inv(ep.ekf_cov[has]), e[has])
        np.testing.assert_allclose(ep.nees[has], nees, rtol=1e-9)
        assert np.isnan(ep.nees[~has]).all()
        formed = np.flatnonzero(np.isin(ep.ekf_status, ["applied", "gated"]))
        assert len(formed) >= 5 and formed.min() >= 1
        for k in formed:
            pred, P = ep.ekf_mean[k - 1], ep.ekf_cov[k - 1]
            S = P + np.linalg.inv(fim(ep.uav[k], pred, SHORT.noise, variance_term=SHORT.ekf.variance_term))
            nu = ep.fix[k] - pred
            np.testing.assert_allclose(ep.nis[k], nu @ np.linalg.solve(S, nu), rtol=1e-9)
        assert (ep.nis[ep.ekf_status == "applied"] <= SHORT.gate).all()
        assert (ep.nis[ep.ekf_status == "gated"] > SHORT.gate).all()
        assert np.isnan(ep.nis[np.isin(ep.ekf_status, ["no_track", "initialised"])]).all()


class _Recording:
    """A policy that keeps every PlanningState it is given and flies straight."""

    name = "recording"

    def __init__(self, scenario):
        from tdoa.planner import StraightLinePolicy

        self.inner, self.states = StraightLinePolicy(scenario.planner), []

    def plan(self, state):
        self.states.append(state)
        return self.inner.plan(state)


@pytest.mark.parametrize("seed", [0, 1])
def test_policy_gets_the_cv_track_velocity(seed):
    """§5.4: with a constant-velocity track the policy gets its velocity estimate (the recorded one) and the
    track's velocity covariance, none before the track exists; the static filter never passes one (and records
    NaN)."""
    for emitter in ("cv", "static"):
        sc = dataclasses.replace(paper_scenario(emitter=emitter), n_steps=40)
        rec = _Recording(sc)
        ep = run_episode(sc, rec, rng=np.random.default_rng(seed))
        has_track = np.isfinite(ep.ekf_mean).all(axis=1)
        states = {s.k: s for s in rec.states}
        for k, s in states.items():
            if emitter == "static" or not has_track[k - 1]:
                assert s.velocity is None and s.velocity_covariance is None
                assert np.isnan(ep.ekf_velocity[k - 1]).all()
            else:
                np.testing.assert_array_equal(s.velocity, ep.ekf_velocity[k - 1])
                P = s.velocity_covariance  # the track's velocity block: symmetric, positive definite
                assert P.shape == (2, 2) and P[0, 1] == P[1, 0] and np.linalg.eigvalsh(P).min() > 0
        assert len(states) >= 35 and (emitter == "static" or has_track.sum() >= 35)


def test_m3_track_refines_from_its_prediction_after_a_gated_fix(monkeypatch):
    """M = 3, default method: once a track exists, every step's fix is the local refinement from the prediction (the
    root nearest it), also right after a gated fix, where an M >= 4 loop searches globally. The global search would
    pick between the two roots by 1/2 log det Sigma alone, and a wrong root restarts an accurate track kilometres
    off. Checked against ml_fix recomputed from the tracker's prediction at every such step, on a run with gated
    fixes to check (seed 0, run 31 of the 50-run cell: five steps after a gated fix, in the far field and late;
    gated fixes at steps 3, 4, 6, 7 and 69). The run was found on the trajectory planner's paths (no transit), so
    the test flies those: transit=None. (The default's episode of this run is the same, bit for bit: the track
    starts among the sensors, and the fan flies no step of it.)"""
    import tdoa.simulate as sim
    from tdoa.estimators.ml import ml_fix

    sc = paper_scenario(3)
    sc = replace_planner(sc, transit=None)
    seen = []
    track_step = sim.track_step

    def spy(tracker, fix, z, X, scenario):
        if tracker.track is not None and tracker.rejected > 0:
            local = ml_fix(z, X, scenario.noise, scenario.ref, tracker.prediction.position, start="local", checks=False)
            seen.append(np.abs(fix.position - local.position).max())
        return track_step(tracker, fix, z, X, scenario)

    monkeypatch.setattr(sim, "track_step", spy)
    run_episode(sc, "planned", rng=np.random.default_rng(np.random.SeedSequence(0).spawn(32)[31]))
    assert len(seen) >= 4
    assert max(seen) <= 1e-9
