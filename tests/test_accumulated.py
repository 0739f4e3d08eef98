"""The accumulated refinement of a static emitter's track: the maximum of the summed likelihood of many snapshots
(:func:`tdoa.estimators.likelihood.accumulated_ml`), the older snapshots' second-order expansion
(:func:`~tdoa.estimators.likelihood.snapshot_expansion`) and the tracker that uses them.

Checked against an independent optimiser (scipy on the per-snapshot likelihood), central differences, the exact
fixed-point property of the expansion, a Monte Carlo of the estimate's error against its own covariance and the
Cramér-Rao bound of all the snapshots, and the tracker's own bookkeeping.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.optimize import minimize

from tdoa.estimators.ekf import EKFConfig
from tdoa.estimators.likelihood import ACCUMULATED_DECREMENT, accumulated_ml, neg_log_likelihood, snapshot_expansion
from tdoa.estimators.result import range_test
from tdoa.fim import fim
from tdoa.measurement import simulate_tdoa
from tdoa.noise import paper_noise
from tdoa.scenario import paper_scenario
from tdoa.simulate import run_episode
from tdoa.tracker import ACCUMULATE_WINDOW, accumulated_refinement, judged_restart

NOISE = paper_noise()
SQUARE = np.array([[0.0, 0.0], [400.0, 0.0], [400.0, 400.0], [0.0, 400.0]])


def _pass(distance: float, n: int, step: float = 60.0) -> np.ndarray:
    """(n, 4, 2) sensors: the 400 m square flying past the emitter at the origin, ``distance`` m out, ``step`` m per
    snapshot (the bearing sweeps, so the snapshots' valleys cross)."""
    return np.array([SQUARE + [-distance, -1500.0 + step * j] for j in range(n)])


def _snapshots(S: np.ndarray, x: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    return np.array([simulate_tdoa(s, x, NOISE, rng=rng) for s in S])


def _total(p, Z, S):
    """Reference: the summed negative log-likelihood and its score from the per-snapshot public function."""
    f, g = 0.0, np.zeros(2)
    for z, s in zip(Z, S, strict=True):
        out = neg_log_likelihood(z, s, NOISE, 0, float(p[0]), float(p[1]))
        f, g = f + out[0], g + np.array(out[1])
    return f, g


def _central_hessian(fun, p, h):
    H = np.empty((2, 2))
    for i in range(2):
        e = np.zeros(2)
        e[i] = h
        H[:, i] = (fun(p + e)[1] - fun(p - e)[1]) / (2.0 * h)
    return 0.5 * (H + H.T)


@pytest.mark.parametrize(("distance", "n"), [(4000.0, 30), (1500.0, 10)])
def test_accumulated_ml_matches_an_independent_optimiser(distance, n):
    """From a quarter of a bound standard deviation off (the tracker starts from its prediction, the previous
    step's optimum), the optimum agrees with scipy's BFGS on the per-snapshot likelihood to
    1e-3 standard deviations, and the covariance with the inverse of a central-difference Hessian of that sum to
    1e-3 (the forward-difference step of 1e-3 m against standard deviations of metres and more). From 3 standard
    deviations off the observed information is not positive definite on the way, and it declines (None)."""
    rng = np.random.default_rng(3)
    S = _pass(distance, n)
    Z = _snapshots(S, np.zeros(2), rng)
    sd_bound = np.sqrt(np.trace(np.linalg.inv(sum(fim(s, np.zeros(2), NOISE) for s in S))))
    start = 0.25 * sd_bound * np.array([0.8, -0.6])
    assert accumulated_ml(Z, S, NOISE, 0, 12.0 * start) is None
    pos, cov, l_sum = accumulated_ml(Z, S, NOISE, 0, start)
    ref = minimize(_total, start, args=(Z, S), jac=True, method="BFGS", options={"gtol": 1e-10})
    sd = np.sqrt(np.linalg.eigvalsh(cov).min())
    assert np.linalg.norm(pos - ref.x) <= 1e-3 * sd
    assert l_sum == pytest.approx(ref.fun, abs=ACCUMULATED_DECREMENT)  # l before the last step: within dec / 2
    C_ref = np.linalg.inv(_central_hessian(lambda p: _total(p, Z, S), ref.x, 1e-2 * sd))
    np.testing.assert_allclose(cov, C_ref, rtol=1e-3, atol=1e-3 * np.abs(C_ref).max())


def test_snapshot_expansion_is_the_taylor_expansion():
    """``Pi`` is the snapshot's Hessian and ``h = Pi a - g`` at the expansion point, to 1e-4 of central
    differences; at a sensor the quadratic is returned unchanged."""
    rng = np.random.default_rng(5)
    s = SQUARE + [-2000.0, 300.0]
    z = simulate_tdoa(s, np.zeros(2), NOISE, rng=rng)
    a = np.array([40.0, -25.0])
    p11, p12, p22, h1, h2 = snapshot_expansion(None, z, s, NOISE, 0, a)

    def one(p):
        f, g = neg_log_likelihood(z, s, NOISE, 0, float(p[0]), float(p[1]))
        return f, np.array(g)

    H = _central_hessian(one, a, 0.5)
    g = one(a)[1]
    np.testing.assert_allclose([[p11, p12], [p12, p22]], H, rtol=1e-4, atol=1e-4 * np.abs(H).max())
    np.testing.assert_allclose([h1, h2], H @ a - g, rtol=1e-4, atol=1e-4 * np.abs(H @ a).max())
    q = (1.0, 0.5, 2.0, 3.0, -1.0)
    assert snapshot_expansion(q, z, s, NOISE, 0, s[2]) == q


def test_expanded_snapshots_about_the_optimum_keep_it():
    """Older snapshots replaced by their expansions about the full sum's optimum leave the optimum where it was (the
    expansions' gradients there are the snapshots' own): the windowed estimate equals the full one to 1e-3
    standard deviations, and its covariance the full one to 1% (the Hessians agree at the point; the difference is
    the forward-difference stencil's)."""
    rng = np.random.default_rng(11)
    S = _pass(3000.0, 40)
    Z = _snapshots(S, np.zeros(2), rng)
    full, C_full, _ = accumulated_ml(Z, S, NOISE, 0, np.array([80.0, 40.0]))
    q = None
    for z, s in zip(Z[:25], S[:25], strict=True):
        q = snapshot_expansion(q, z, s, NOISE, 0, full)
    win, C_win, _ = accumulated_ml(Z[25:], S[25:], NOISE, 0, np.array([80.0, 40.0]), q)
    sd = np.sqrt(np.linalg.eigvalsh(C_full).min())
    assert np.linalg.norm(win - full) <= 1e-3 * sd
    np.testing.assert_allclose(C_win, C_full, rtol=1e-2)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_accumulated_ml_is_efficient_and_honest_by_monte_carlo(seed):
    """30 snapshots of a pass 3 km out, 300 draws: the mean NEES of the truth against the estimate's own covariance
    is 2 within 4 standard errors, and the RMSE is within 10% of sqrt(tr CRLB) of all 30 snapshots (the bound is
    the summed J1 + J2 at the truth; 300 draws give the RMSE a relative standard error of ~3%)."""
    rng = np.random.default_rng(seed)
    S = _pass(3000.0, 30)
    J = sum(fim(s, np.zeros(2), NOISE) for s in S)
    bound = np.trace(np.linalg.inv(J))
    nees, se2 = [], []
    for _ in range(300):
        Z = _snapshots(S, np.zeros(2), rng)
        pos, cov, _ = accumulated_ml(Z, S, NOISE, 0, rng.multivariate_normal(np.zeros(2), np.linalg.inv(J)))
        nees.append(pos @ np.linalg.solve(cov, pos))
        se2.append(pos @ pos)
    nees = np.array(nees)
    assert abs(nees.mean() - 2.0) <= 4.0 * nees.std(ddof=1) / np.sqrt(nees.size), nees.mean()
    assert np.sqrt(np.mean(se2) / bound) == pytest.approx(1.0, abs=0.1)


def test_accumulate_needs_a_static_emitter_without_process_noise():
    with pytest.raises(ValueError, match=r"accumulate=True needs a static emitter.*motion='cv'"):
        EKFConfig(motion="cv", accumulate=True)
    with pytest.raises(ValueError, match=r"position_var=1\.0"):
        EKFConfig(position_var=1.0, accumulate=True)
    with pytest.raises(ValueError, match="accumulate must be True or False; got 'yes'"):
        EKFConfig(accumulate="yes")
    assert paper_scenario().ekf.accumulate
    assert not paper_scenario(emitter="cv").ekf.accumulate
    assert not paper_scenario(preset="paper").ekf.accumulate
    assert paper_scenario(3).ekf.accumulate and paper_scenario(5).ekf.accumulate


def test_refinement_declines_in_the_far_field():
    """One snapshot at the Table 1 start: the summed likelihood's covariance fails the range test, so the
    tracker keeps its own update (None)."""
    from tdoa.estimators.ekf import TrackState

    rng = np.random.default_rng(0)
    S = _pass(11000.0, 1)
    Z = _snapshots(S, np.zeros(2), rng)
    track = TrackState(np.array([300.0, 100.0]), 1e6 * np.eye(2))
    assert accumulated_refinement(track, (Z, S), None, S[0], paper_scenario()) is None


def test_tracker_keeps_the_window_and_its_track_is_the_summed_likelihood_maximum():
    """In a default-method episode the tracker holds at most ACCUMULATE_WINDOW snapshots, and at every step whose
    status is "accumulated" its track is accumulated_ml of those snapshots and their expansion, started from the
    prediction (recomputed here from the recorded snapshots); the same seed gives the same episode."""
    import tdoa.simulate as sim
    import tdoa.tracker as trk

    sc = dataclasses.replace(paper_scenario(), n_steps=60)
    seen = []
    real = trk.track_step

    def spy(tracker, fix, z, X, pts, scenario):
        out = real(tracker, fix, z, X, pts, scenario)
        seen.append((tracker, out, z.copy(), X.copy()))
        return out

    mp = pytest.MonkeyPatch()
    mp.setattr(sim, "track_step", spy)
    try:
        ep = run_episode(sc, "planned", rng=np.random.default_rng(4))
    finally:
        mp.undo()
    again = run_episode(sc, "planned", rng=np.random.default_rng(4))
    np.testing.assert_array_equal(ep.ekf_mean, again.ekf_mean)
    checked = 0
    for before, out, z, X in seen:
        snaps = out.tracker.snapshots
        assert snaps is None or snaps[0].shape[0] <= ACCUMULATE_WINDOW
        if out.status != "accumulated":
            continue
        # only out of the threshold region: the prediction's own covariance passes the range test
        assert before.track is not None
        assert range_test(X, *before.prediction.position.tolist(), before.prediction.position_covariance) is None
        Z = np.concatenate([before.snapshots[0], z[None]])
        S = np.concatenate([before.snapshots[1], X[None]])
        pos, cov, _ = accumulated_ml(Z, S, sc.noise, sc.ref, before.prediction.position, before.arrival)
        np.testing.assert_array_equal(out.tracker.track.position, pos)
        np.testing.assert_array_equal(out.tracker.track.P, cov)
        checked += 1
    assert checked >= 20


def test_a_restart_is_judged_by_the_snapshots():
    """20 snapshots of a pass 3 km out: a restart at a point 600 m off (a wrong fix) is declined in favour of the
    track near the emitter (returned as given); a restart at the emitter from a track 600 m off stands, refined on
    the snapshots."""
    from tdoa.estimators.ekf import TrackState

    rng = np.random.default_rng(2)
    S = _pass(3000.0, 20)
    Z = _snapshots(S, np.zeros(2), rng)
    sc = paper_scenario()
    good = TrackState(np.array([20.0, -10.0]), 400.0 * np.eye(2))
    bad = TrackState(np.array([-450.0, 400.0]), 400.0 * np.eye(2))
    best, restarted = judged_restart(bad, good, (Z, S), S[-1], sc)
    assert not restarted and best is good
    best, restarted = judged_restart(good, bad, (Z, S), S[-1], sc)
    expected = accumulated_refinement(good, (Z, S), None, S[-1], sc)
    assert restarted and expected is not None
    np.testing.assert_array_equal(best.position, expected.position)


def test_a_first_fix_collapsed_among_the_sensors_is_not_refined():
    """Seed 1, run 27 of the 50-run cell: the first global fix lies among the sensors, 10.9 km from the emitter.
    Refined there to one snapshot's local curvature, whose range test passes for a point inside the aperture, the
    track reported NEES 2.8e5 with status "accumulated". With the refinement waiting for the prediction's range
    test, the far field is carried by the posterior update: no step of the run is refined before step 10, and no
    refined step is off by more than 100 (measured: at most 41, while the track crosses from the far field; the
    chi2_2 99.9% point is 13.8)."""
    rng = np.random.default_rng(np.random.SeedSequence(1).spawn(28)[27])
    ep = run_episode(paper_scenario(), "planned", rng=rng)
    assert ep.ekf_status[0] == "initialised" and np.hypot(*(ep.fix[0] - ep.truth[0])) > 10_000.0
    refined = ep.ekf_status == "accumulated"
    assert refined.any() and not refined[:10].any()
    assert np.nanmax(ep.nees[refined]) < 100.0
