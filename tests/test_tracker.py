"""The closed loop's tracker: the likelihood spread that starts a track, checked against a dense grid and by NEES."""

from __future__ import annotations

import numpy as np
import pytest

from tdoa.estimators.likelihood import neg_log_likelihood_grid
from tdoa.estimators.ml import ml_fix
from tdoa.measurement import simulate_tdoa
from tdoa.scenario import paper_scenario
from tdoa.tracker import likelihood_spread

SC = paper_scenario()
SENSORS = SC.start_positions  # Table 1: a 400 m square ~11 km from the emitter


def _dense_spread(z, fix, R):
    """Oracle: the second moment about the fix of exp(-l) on a dense Cartesian grid over the disc of radius R."""
    c = SENSORS.mean(axis=0)
    g = np.linspace(-R, R, 1201)
    x, y = np.meshgrid(c[0] + g, c[1] + g)
    inside = np.hypot(x - c[0], y - c[1]) <= R
    nll = neg_log_likelihood_grid(z, SENSORS, SC.noise, SC.ref, x, y)
    w = np.where(inside, np.exp(-(nll - nll[inside & np.isfinite(nll)].min())), 0.0)
    w /= w.sum()
    ex, ey = x - fix[0], y - fix[1]
    return np.array([[(w * ex * ex).sum(), (w * ex * ey).sum()], [(w * ex * ey).sum(), (w * ey * ey).sum()]])


@pytest.mark.parametrize("emitter", [(0.0, 0.0), (4000.0, 7000.0)])
def test_likelihood_spread_matches_a_dense_grid(emitter):
    """The polar-grid moment equals a 1201^2 Cartesian integration to 10% in each principal std (the two grids
    resolve the likelihood valley differently: 50 m Cartesian cells against 33 x 81 polar ones)."""
    for seed in range(2):
        z = simulate_tdoa(SENSORS, np.array(emitter), SC.noise, rng=np.random.default_rng(seed))
        fix = ml_fix(z, SENSORS, SC.noise, SC.ref)
        got = likelihood_spread(z, SENSORS, fix, SC)
        ref = _dense_spread(z, fix.position, SC.max_fix_range)
        np.testing.assert_allclose(np.sqrt(np.linalg.eigvalsh(got)), np.sqrt(np.linalg.eigvalsh(ref)), rtol=0.10)


def test_likelihood_spread_is_an_honest_start():
    """Table 1 start, global ML fix: the NEES of the fix against its likelihood spread exceeds the chi-square(2)
    97.5% point (7.38) in at most 6% of 200 snapshots at each of 3 seeds (2.5% if honest; binomial sd 1.1%, so
    6% is 3 sd above), while against the local bound at the fix (fix.covariance) it does so in over 25%."""
    from tdoa.consistency import nees

    for seed in range(3):
        rng = np.random.default_rng(seed)
        over_spread = over_local = 0
        for _ in range(200):
            z = simulate_tdoa(SENSORS, np.zeros(2), SC.noise, rng=rng)
            fix = ml_fix(z, SENSORS, SC.noise, SC.ref)
            e = fix.position
            over_spread += nees(e, likelihood_spread(z, SENSORS, fix, SC)) > 7.38
            over_local += nees(e, fix.covariance) > 7.38
        assert over_spread <= 12 and over_local >= 50, (seed, over_spread, over_local)


def test_fix_r_uses_the_spread_only_in_the_threshold_region():
    """fix_r: None with fix_r_at="prediction" (the paper preset's), and with "posterior" (the default's) for a
    prediction in the near field; the fix's likelihood spread for a prediction at the Table 1 emitter 11 km from the
    swarm, where the bound there has a range sd above 10% of the range."""
    import dataclasses

    from tdoa.estimators.ekf import ekf_init
    from tdoa.geometry import uaa
    from tdoa.tracker import bound_r, fix_r

    assert paper_scenario().ekf.fix_r_at == "posterior" and paper_scenario(preset="paper").ekf.fix_r_at == "prediction"
    bound = dataclasses.replace(paper_scenario(), ekf=dataclasses.replace(paper_scenario().ekf, fix_r_at="prediction"))
    sc = paper_scenario()
    z = simulate_tdoa(SENSORS, np.zeros(2), SC.noise, rng=np.random.default_rng(0))
    fix = ml_fix(z, SENSORS, SC.noise, SC.ref, checks=False)
    pred = ekf_init(np.array([300.0, -200.0]), 1e6 * np.eye(2), sc.ekf)
    R = bound_r(pred, fix.position, SENSORS, sc)
    assert fix_r(pred, R, fix, z, SENSORS, bound) is None
    np.testing.assert_array_equal(fix_r(pred, R, fix, z, SENSORS, sc), likelihood_spread(z, SENSORS, fix, sc))
    near = uaa(4, 3000.0)
    z = simulate_tdoa(near, np.array([200.0, -100.0]), SC.noise, rng=np.random.default_rng(1))
    fix = ml_fix(z, near, SC.noise, SC.ref, checks=False)
    pred = ekf_init(np.array([210.0, -95.0]), 100.0 * np.eye(2), sc.ekf)
    assert fix_r(pred, bound_r(pred, fix.position, near, sc), fix, z, near, sc) is None


def test_an_uncertain_prediction_at_a_collapsed_point_keeps_the_spread_for_a_far_fix():
    """A track started inside the swarm (a collapsed first fix) with a wide covariance: the bound at that point
    passes the range test, but the prediction's own covariance and the next fix's bound at the fix (a far-field
    fix) do not, so fix_r gives the fix's spread; the same prediction with a small covariance keeps the bound (None)."""
    from tdoa.estimators.ekf import ekf_init
    from tdoa.estimators.result import range_test
    from tdoa.tracker import bound_r, fix_r

    sc = paper_scenario()
    z = simulate_tdoa(SENSORS, np.zeros(2), SC.noise, rng=np.random.default_rng(0))
    fix = ml_fix(z, SENSORS, SC.noise, SC.ref, checks=False)
    assert range_test(SENSORS, *fix.position, fix.crlb_full) is not None  # a threshold-region fix
    inside = SENSORS.mean(axis=0) + np.array([150.0, 100.0])
    for P0, spread in ((3.0e8, True), (100.0, False)):
        pred = ekf_init(inside, P0 * np.eye(2), sc.ekf)
        R = bound_r(pred, fix.position, SENSORS, sc)
        got = fix_r(pred, R, fix, z, SENSORS, sc)
        if spread:
            np.testing.assert_array_equal(got, likelihood_spread(z, SENSORS, fix, sc))
        else:
            assert got is None


def test_track_step_updates_with_the_spread_as_r():
    """With fix_r_at="likelihood" and the prediction in the threshold region, a fix updates
    the static filter as a textbook Kalman step with R = its likelihood spread (H = I: P+ = (P^-1 + R^-1)^-1,
    x+ = P+ (P^-1 x + R^-1 fix)), and its NIS uses it."""
    import dataclasses

    from tdoa.estimators.ekf import ekf_init, predict_state
    from tdoa.tracker import Tracker, track_step

    sc = dataclasses.replace(SC, ekf=dataclasses.replace(SC.ekf, fix_r_at="likelihood"))
    z = simulate_tdoa(SENSORS, np.zeros(2), SC.noise, rng=np.random.default_rng(2))
    fix = ml_fix(z, SENSORS, SC.noise, SC.ref, checks=False)  # as the loop calls it (it gates fixes itself)
    R = likelihood_spread(z, SENSORS, fix, sc)
    start = ekf_init(np.array([500.0, -300.0]), 4.0e6 * np.eye(2), sc.ekf)
    pred = predict_state(start, sc.ekf)
    out = track_step(Tracker(start, pred, start.position, 0), fix, z, SENSORS, sc)
    assert out.status == "applied"
    Pi, Ri = np.linalg.inv(pred.P), np.linalg.inv(R)
    P = np.linalg.inv(Pi + Ri)
    np.testing.assert_allclose(out.tracker.track.P, P, rtol=1e-9)
    np.testing.assert_allclose(out.tracker.track.x, P @ (Pi @ pred.x + Ri @ fix.position), rtol=1e-9)
    nu = fix.position - pred.x
    assert out.nis == pytest.approx(nu @ np.linalg.solve(pred.P + R, nu), rel=1e-12)
