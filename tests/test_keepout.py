"""Keep-out hypotheses (tdoa.keepout): which roots become hypotheses, and when the data rule one out."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from tdoa.estimators.ekf import TrackState
from tdoa.estimators.likelihood import neg_log_likelihood_grid
from tdoa.estimators.result import EstimateResult, Status
from tdoa.keepout import CHI2_2DOF_999, update_keep_out
from tdoa.measurement import draw_tdoa
from tdoa.scenario import paper_scenario
from tdoa.tracker import Tracker

SCEN = paper_scenario(3)
SENSORS = np.array([[0.0, 0.0], [1500.0, 0.0], [700.0, 1200.0]])
EMITTER = np.array([2500.0, 2000.0])
COV = np.diag([100.0, 100.0])


def _fix(position, candidates) -> EstimateResult:
    status = Status.AMBIGUOUS if len(candidates) > 1 else Status.OK
    return EstimateResult(np.asarray(position, float), COV, status, 0.0, "ml", candidates=np.asarray(candidates, float))


def _tracker(estimate) -> Tracker:
    track = TrackState(np.asarray(estimate, float), COV)
    return Tracker(track, None, track.x, 0)


def _snapshot(seed=0):
    return draw_tdoa(SENSORS, EMITTER, SCEN.noise, SCEN.ref, np.random.default_rng(seed))


def test_only_the_unexplained_root_of_an_ambiguous_fix_becomes_a_hypothesis():
    """A track at the wrong root W with the true root T among an ambiguous fix's roots: T (hundreds of sigma
    from W) is kept, W (the estimate itself) is not; an unambiguous fix far from the track adds nothing."""
    z = _snapshot()
    wrong = EMITTER + np.array([-3000.0, 500.0])
    keep = update_keep_out(np.zeros((0, 2)), _fix(wrong, [wrong, EMITTER]), z, SENSORS, _tracker(wrong), SCEN)
    np.testing.assert_array_equal(keep, EMITTER[None])
    keep = update_keep_out(np.zeros((0, 2)), _fix(EMITTER, [EMITTER]), z, SENSORS, _tracker(wrong), SCEN)
    assert keep.shape == (0, 2)
    keep = update_keep_out(np.zeros((0, 2)), _fix(wrong, [wrong, EMITTER]), z, SENSORS, Tracker(), SCEN)
    assert keep.shape == (0, 2)  # no track: nothing to explain the roots against


def test_a_root_the_earlier_snapshots_rule_out_against_the_estimate_is_no_hypothesis():
    """M = 3, an emitter 2.8 km beyond the sensors, whose snapshot has two likelihood peaks (the ML's AMBIGUOUS roots
    ``far``, on the emitter's side, and ``near``, by the sensors). A track at ``far`` explains it; ``near`` is
    unexplained, and without earlier snapshots it is kept. With four earlier snapshots of the emitter from sensors
    that have moved since, which prefer ``far`` to ``near`` by far more than the chi2(2) 99.9% point, it is not.
    A track at ``near`` keeps ``far`` whatever the history says: the earlier snapshots favour the hypothesis."""
    from tdoa.estimators.ml import ml_fix
    from tdoa.keepout import window_log_ratio
    from tdoa.measurement import tdoa_mean

    emitter = np.array([700.0, 4000.0])
    z = tdoa_mean(SENSORS, emitter, ref=SCEN.ref)
    fix = ml_fix(z, SENSORS, SCEN.noise, SCEN.ref, start="global", checks=False)
    assert fix.status is Status.AMBIGUOUS
    near, far = sorted(np.asarray(fix.candidates), key=lambda c: c[1])
    assert near[1] < 1500.0 < 2500.0 < far[1]
    rng = np.random.default_rng(8)
    moved = [SENSORS + np.array([250.0 * (j - 4), 100.0 * (j - 4)]) for j in range(4)]
    history = [(draw_tdoa(X, emitter, SCEN.noise, SCEN.ref, rng), X) for X in moved]
    assert window_log_ratio(near, far, history, SCEN) > CHI2_2DOF_999
    at_far, at_near = dataclasses.replace(fix, position=far), dataclasses.replace(fix, position=near)
    keep = update_keep_out(np.zeros((0, 2)), at_far, z, SENSORS, _tracker(far), SCEN)
    np.testing.assert_array_equal(keep, near[None])
    keep = update_keep_out(np.zeros((0, 2)), at_far, z, SENSORS, _tracker(far), SCEN, history)
    assert keep.shape == (0, 2)
    keep = update_keep_out(np.zeros((0, 2)), at_near, z, SENSORS, _tracker(near), SCEN, history)
    np.testing.assert_array_equal(keep, far[None])


def test_a_hypothesis_stays_until_the_snapshot_rules_it_out():
    """A previous hypothesis is kept while 2 (l(h) - l_min) of the current snapshot is below the chi2(2) 99.9%
    point and dropped above it; checked against the likelihood evaluated here."""
    z = _snapshot(1)
    near, far = EMITTER + np.array([5.0, -5.0]), EMITTER + np.array([0.0, -6000.0])
    fix = _fix(EMITTER, [EMITTER])
    keep = update_keep_out(np.array([near, far]), fix, z, SENSORS, _tracker(EMITTER), SCEN)
    pts = np.array([near, far, EMITTER, EMITTER])
    nll = neg_log_likelihood_grid(z, SENSORS, SCEN.noise, SCEN.ref, pts[:, 0], pts[:, 1])
    lr = 2.0 * (nll[:2] - nll.min())
    assert lr[0] < CHI2_2DOF_999 < lr[1]
    np.testing.assert_array_equal(keep, near[None])


def test_window_log_ratio_is_the_summed_snapshot_likelihood_ratio_along_the_shift():
    """2 sum_j (l_j(a - j s) - l_j(b - j s)) over the earlier snapshots (j = 1 for the newest), against the
    scalar likelihood of each snapshot; no history gives 0."""
    from tdoa.estimators.likelihood import neg_log_likelihood
    from tdoa.keepout import window_log_ratio

    rng = np.random.default_rng(3)
    sensors = [SENSORS + np.array([150.0 * j, 40.0 * j]) for j in range(4)]
    shift = np.array([30.0, -20.0])
    history = [(draw_tdoa(X, EMITTER - (4 - j) * shift, SCEN.noise, SCEN.ref, rng), X) for j, X in enumerate(sensors)]
    a, b = EMITTER + np.array([400.0, -300.0]), EMITTER
    want = 0.0
    for lag, (zj, Xj) in enumerate(reversed(history), start=1):
        la = neg_log_likelihood(zj, Xj, SCEN.noise, SCEN.ref, *(a - lag * shift), grad=False)[0]
        lb = neg_log_likelihood(zj, Xj, SCEN.noise, SCEN.ref, *(b - lag * shift), grad=False)[0]
        want += 2.0 * (la - lb)
    got = window_log_ratio(a, b, history, SCEN, shift)
    assert got == pytest.approx(want, rel=1e-12) and got > CHI2_2DOF_999
    assert window_log_ratio(a, b, [], SCEN) == 0.0


SCEN4 = paper_scenario(4)
SENSORS4 = EMITTER + 1500.0 * np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])


def _rule_case(estimate, P, fix_cov, sensors=SENSORS4, scenario=SCEN4, n_history=4, seed=5):
    """update_keep_out after a fix at the truth, with snapshots of the steps before drawn from the truth."""
    rng = np.random.default_rng(seed)
    M = sensors.shape[0]
    history = []
    for j in range(n_history):
        X = sensors + np.array([150.0 * (j - n_history), 60.0 * j])
        history.append((draw_tdoa(X, EMITTER, scenario.noise, scenario.ref, rng), X))
    z = draw_tdoa(sensors, EMITTER, scenario.noise, scenario.ref, rng)
    fix = EstimateResult(EMITTER.copy(), np.asarray(fix_cov, float), Status.OK, 0.0, "ml")
    track = TrackState(np.asarray(estimate, float), np.asarray(P, float))
    assert M == z.shape[0] + 1
    return update_keep_out(np.zeros((0, 2)), fix, z, sensors, Tracker(track, None, track.x, 0), scenario, history)


def test_a_localised_fix_becomes_a_hypothesis_when_the_recent_snapshots_rule_out_the_track():
    """M = 4: a track 800 m off with sigma 10 m (it has lost the emitter) and a fix at the truth with sigma 20 m:
    the four earlier snapshots prefer the fix to the track's 3 sigma point nearest it by far more than the
    chi2(2) 99.9% point, so the fix is kept out of. Nothing is added for a consistent track (10 m off, sigma 10 m),
    a far-field fix (sigma >= R_l), no earlier snapshots, or M = 3 (an exactly determined fix fits any snapshot)."""
    from tdoa.keepout import window_log_ratio

    off = EMITTER + np.array([800.0, 0.0])
    keep = _rule_case(off, 100.0 * np.eye(2), 400.0 * np.eye(2))
    np.testing.assert_array_equal(keep, EMITTER[None])
    rng = np.random.default_rng(5)
    history = [
        (draw_tdoa(SENSORS4 + np.array([150.0 * (j - 4), 60.0 * j]), EMITTER, SCEN4.noise, SCEN4.ref, rng),
         SENSORS4 + np.array([150.0 * (j - 4), 60.0 * j]))
        for j in range(4)
    ]  # fmt: skip
    edge = off + (EMITTER - off) * (SCEN4.planner.range_sigma / 80.0)  # 800 m at sigma 10 m: q = 80^2
    assert window_log_ratio(edge, EMITTER, history, SCEN4) > CHI2_2DOF_999
    assert _rule_case(EMITTER + np.array([10.0, 0.0]), 100.0 * np.eye(2), 400.0 * np.eye(2)).shape == (0, 2)
    assert _rule_case(off, 100.0 * np.eye(2), np.diag([1.1e6, 400.0])).shape == (0, 2)
    assert _rule_case(off, 100.0 * np.eye(2), 400.0 * np.eye(2), n_history=0).shape == (0, 2)
    three = SENSORS4[:3]
    assert _rule_case(off, 100.0 * np.eye(2), 400.0 * np.eye(2), sensors=three, scenario=SCEN).shape == (0, 2)
