"""Keep-out hypotheses (tdoa.keepout): which roots become hypotheses, and when the data rule one out."""

from __future__ import annotations

import numpy as np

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
