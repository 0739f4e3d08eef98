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
from tdoa.estimators.likelihood import (
    ACCUMULATED_DECREMENT,
    accumulated_ml,
    neg_log_likelihood,
    neg_log_likelihood_grid,
    snapshot_expansion,
)
from tdoa.estimators.result import range_test
from tdoa.fim import fim
from tdoa.measurement import simulate_tdoa
from tdoa.noise import paper_noise
from tdoa.scenario import paper_scenario, replace_planner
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

    def spy(tracker, fix, z, X, scenario):
        out = real(tracker, fix, z, X, scenario)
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
    refined step is off by more than 100 (measured: first refined at step 16, NEES at most 41 at step 17, while the
    track crosses from the far field; the chi2_2 99.9% point is 13.8). The run was found on the trajectory
    planner's paths (no transit), so the test flies those: transit=None."""
    rng = np.random.default_rng(np.random.SeedSequence(1).spawn(28)[27])
    sc = paper_scenario()
    sc = replace_planner(sc, transit=None)
    ep = run_episode(sc, "planned", rng=rng)
    assert ep.ekf_status[0] == "initialised" and np.hypot(*(ep.fix[0] - ep.truth[0])) > 10_000.0
    refined = ep.ekf_status == "accumulated"
    assert refined.any() and not refined[:10].any()
    assert np.nanmax(ep.nees[refined]) < 100.0


def polar_sum(Z, S, centre, radius, n_bearings, n_ranges):
    """``(x, y, rad, L)``: ``sum_j l_j`` of the snapshots ``Z, S`` on a polar grid about ``centre``, ``n_bearings``
    bearings by ``n_ranges`` ranges ``rad`` log-spaced from 200 m to ``radius``."""
    th = np.linspace(-np.pi, np.pi, n_bearings, endpoint=False)
    rad = np.geomspace(200.0, radius, n_ranges)
    x, y = centre[0] + rad[:, None] * np.cos(th), centre[1] + rad[:, None] * np.sin(th)
    return x, y, rad, sum(neg_log_likelihood_grid(z, s, NOISE, 0, x, y) for z, s in zip(Z, S, strict=True))


def summed_likelihood_optimum(Z, S, centre, radius):
    """Independent global optimum of ``sum_j l_j`` (paper noise, reference 0; also used by ``tests.transit_study``):
    the sum on a polar grid about ``centre`` (360 bearings x 300 ranges out to ``radius``), then BFGS on the
    per-snapshot public likelihood from its lowest point."""
    x, y, _, L = polar_sum(Z, S, centre, radius, 360, 300)
    i = np.unravel_index(np.argmin(L), L.shape)
    res = minimize(_total, np.array([x[i], y[i]]), args=(Z, S), jac=True, method="BFGS", options={"gtol": 1e-9})
    return res.x, float(res.fun)


#: The most the older snapshots' expansion may cost the track in exact summed likelihood [nats]. On the trajectory
#: planner's paths (no transit), where the runs checked below were found: measured by ``python -m
#: tests.test_accumulated 0,1,2 50 no_fan`` over the 298 refined steps 30 and 40 of those runs, at most 0.025
#: (seed 2, run 15, step 30), a Mahalanobis distance of 0.21 in the track's own covariance; and by ``python -m
#: tests.transit_study globalml 50 0 no_fan M4`` (runs seeded ``default_rng([0, r])``) over steps 36 / 41 / 46, at
#: most 0.106 (run 31, step 36; 0.50 in the track's covariance; 0.121 at step 35, which the test checks). On the
#: default method's paths (the fan transit, then the trajectory planner) the expansion costs less: at most 0.015
#: over the 299 refined steps 30 and 40 (seed 2, run 15, step 30; ``python -m tests.test_accumulated 0,1,2 50``)
#: and at most 0.0018 over steps 36 / 41 / 46 (run 33, step 36; ``... globalml 50 0 40/0.03 M4``).
#: 0.25 nats allows a distance of about 0.7.
EXPANSION_NATS = 0.25


def run_stream(seed: int, run: int) -> np.random.Generator:
    """Run ``run``'s stream in ``run_monte_carlo(sc, ["planned"], seed=seed)`` (its spawned seed sequence)."""
    return np.random.default_rng(np.random.SeedSequence(seed).spawn(run + 1)[run])


def episode_with_snapshots(sc, rng):
    """A default-method episode of ``sc`` from ``rng`` and the snapshots it drew: ``(episode, Z (n, M-1), S (n, M, 2))``
    (also used by ``tests.transit_study``)."""
    import tdoa.simulate as sim

    snaps = []
    draw = sim.draw_tdoa

    def spy(X, x, noise, ref, rng):
        z = draw(X, x, noise, ref, rng)
        snaps.append((z, X.copy()))
        return z

    mp = pytest.MonkeyPatch()
    mp.setattr(sim, "draw_tdoa", spy)
    try:
        ep = run_episode(sc, "planned", rng=rng)
    finally:
        mp.undo()
    return ep, np.array([z for z, _ in snaps]), np.array([s for _, s in snaps])


@pytest.mark.parametrize(
    ("seed", "run", "transit"),
    [(1, 27, None), (2, 15, None), (0, 19, None), ([0, 31], None, None), (2, 15, "fan")],
    ids=["1-27", "2-15", "0-19", "rng[0,31]", "fan-2-15"],
)
def test_a_refined_track_is_the_global_maximum_of_every_snapshot_so_far(seed, run, transit):
    """Episodes of the default method's tracker (the first 50 steps; every refined step to ACCUMULATE_WINDOW, then
    every fifth), against an independent global search of the exact summed
    likelihood of all the snapshots so far (:func:`summed_likelihood_optimum`). While every snapshot is in the
    window (steps <= ACCUMULATE_WINDOW) a refined track is that optimum to 1e-4 of its smallest standard deviation
    (measured by ``python -m tests.test_accumulated 0,1,2 50`` at step 20: at most 1.3e-6 over the 105 of those 150
    runs refined there on the trajectory planner's paths, at most 1.4e-6 over 116 on the default's fan paths; at
    most 5.9e-7 on these runs): Newton's method from the prediction does not stop in a local optimum. Later, with
    the older snapshots as their expansion, the track's summed likelihood is within EXPANSION_NATS of the optimum's.
    The first four runs were found on the trajectory planner's paths (no transit), so the test flies those
    (transit=None); the fifth flies the default method's fan, seed 2 run 15 being the run whose expansion cost the
    most measured on those paths.
    Seed 1 run 27 is the run whose track is over-confident in the far field (NEES 25 at step 20): the track is the
    batch answer there too, so that NEES is the data's, not the filter's (docs/filter.md). Seed 2 run 15 and
    ``default_rng([0, 31])`` (``run`` None: seeded directly) are the runs whose expansion cost the most measured
    (EXPANSION_NATS)."""
    sc = dataclasses.replace(paper_scenario(), n_steps=50)
    sc = replace_planner(sc, transit=transit)
    rng = np.random.default_rng(seed) if run is None else run_stream(seed, run)
    ep, Z, S = episode_with_snapshots(sc, rng)
    refined = np.flatnonzero(ep.ekf_status == "accumulated")
    steps = [k for k in refined if k < ACCUMULATE_WINDOW or (k + 1) % 5 == 0]
    assert sum(k >= ACCUMULATE_WINDOW for k in steps) >= 3  # steps 25 ... 50 with the expansion
    for k in steps:
        best, l_best = summed_likelihood_optimum(Z[: k + 1], S[: k + 1], S[k].mean(axis=0), sc.max_fix_range)
        l_track = _total(ep.ekf_mean[k], Z[: k + 1], S[: k + 1])[0]
        assert l_track >= l_best - 1e-9, (k, l_track, l_best)  # the oracle finds the optimum
        if k < ACCUMULATE_WINDOW:
            sd_min = np.sqrt(np.linalg.eigvalsh(ep.ekf_cov[k]).min())
            assert np.linalg.norm(ep.ekf_mean[k] - best) <= 1e-4 * sd_min, k
        else:
            assert l_track - l_best <= EXPANSION_NATS, (k, l_track - l_best)


def _batch_posterior(Z, S, truth, centre, radius):
    """The exact posterior of a static emitter from the snapshots ``Z, S`` under a flat prior on the disc of
    ``radius`` about ``centre``: ``(level, mean, cov)``, ``level`` the truth's highest-density level (the posterior
    mass where the density exceeds the truth's; uniform on [0, 1] if the posterior is honest). A polar grid (720
    bearings x 700 ranges log-spaced from 200 m, area element ``r^2 d(log r) d theta``) for the level and the
    extent, then the moments on a 401 x 401 grid over +-6 standard deviations of the first pass."""
    x, y, rad, L = polar_sum(Z, S, centre, radius, 720, 700)
    l_truth = _total(truth, Z, S)[0]
    w = np.exp(-(L - L.min())) * rad[:, None] ** 2
    w /= w.sum()
    level = float(w[L < l_truth].sum())
    m = np.array([(w * x).sum(), (w * y).sum()])
    sd = np.sqrt((w * ((x - m[0]) ** 2 + (y - m[1]) ** 2)).sum())
    g = np.linspace(-6.0 * sd, 6.0 * sd, 401)
    x, y = np.meshgrid(m[0] + g, m[1] + g)
    L = sum(neg_log_likelihood_grid(z, s, NOISE, 0, x, y) for z, s in zip(Z, S, strict=True))
    w = np.exp(-(L - L.min()))
    w /= w.sum()
    m = np.array([(w * x).sum(), (w * y).sum()])
    dx, dy = x - m[0], y - m[1]
    cov = np.array([[(w * dx * dx).sum(), (w * dx * dy).sum()], [(w * dx * dy).sum(), (w * dy * dy).sum()]])
    return level, m, cov


def measure(seeds: list[int], n_runs: int, steps=(10, 20, 30, 40), no_fan: bool = False) -> None:
    """Print the default method's honesty against the exact batch posterior (docs/filter.md): over runs
    ``0..n_runs-1`` of each seed at ``steps``, the truth's highest-density level under the batch posterior (shares
    above 0.95 / 0.99 / 0.999, a Kolmogorov-Smirnov test of uniformity at each step) beside the track's NEES
    (shares above the chi2_2 95 / 99 / 99.9% points) and the NEES of the truth against the posterior's own mean and
    covariance; at refined steps the track's standard deviation over the posterior's and its distance from the
    posterior mean in posterior standard deviations, and how far the track is from the global optimum of the exact
    summed likelihood (:func:`summed_likelihood_optimum`; EXPANSION_NATS). Run it as
    ``python -m tests.test_accumulated SEEDS N_RUNS [no_fan]``; ``no_fan`` (``transit=None``) flies the trajectory
    planner from the first step instead of the default's far-field fan."""
    from scipy.stats import chi2, kstest

    sc = paper_scenario()
    if no_fan:
        sc = replace_planner(sc, transit=None)
    levels, nees, nees_post, ratio, offset, exact, expanded = [], [], [], [], [], [], []
    for seed in seeds:
        for run in range(n_runs):
            ep, Z, S = episode_with_snapshots(dataclasses.replace(sc, n_steps=max(steps)), run_stream(seed, run))
            for k in steps:
                level, m, cov = _batch_posterior(Z[:k], S[:k], ep.truth[0], S[k - 1].mean(axis=0), sc.max_fix_range)
                levels.append(level)
                nees.append(ep.nees[k - 1])
                e = ep.truth[0] - m
                nees_post.append(float(e @ np.linalg.solve(cov, e)))
                if ep.ekf_status[k - 1] == "accumulated":
                    sd = np.sqrt(np.trace(cov))
                    ratio.append(np.sqrt(np.trace(ep.ekf_cov[k - 1])) / sd)
                    offset.append(np.linalg.norm(ep.ekf_mean[k - 1] - m) / sd)
                    best, l_best = summed_likelihood_optimum(Z[:k], S[:k], S[k - 1].mean(axis=0), sc.max_fix_range)
                    if k <= ACCUMULATE_WINDOW:
                        sd_min = np.sqrt(np.linalg.eigvalsh(ep.ekf_cov[k - 1]).min())
                        exact.append(np.linalg.norm(ep.ekf_mean[k - 1] - best) / sd_min)
                    else:
                        expanded.append(_total(ep.ekf_mean[k - 1], Z[:k], S[:k])[0] - l_best)
    h, p, q_post = np.array(levels), chi2.cdf(np.array(nees), 2), chi2.cdf(np.array(nees_post), 2)
    print(f"{h.size} steps (seeds {seeds}, runs 0-{n_runs - 1}, steps {list(steps)})")
    print("batch posterior level of the truth above 0.95 / 0.99 / 0.999: "
          + " / ".join(f"{100 * (h > q).mean():.1f}%" for q in (0.95, 0.99, 0.999))
          + "; Kolmogorov-Smirnov p per step (independent runs) "
          + " / ".join(f"{kstest(h[i :: len(steps)], 'uniform').pvalue:.3f}" for i in range(len(steps))))  # fmt: skip
    print(
        "track NEES above the chi2_2 95 / 99 / 99.9% points: "
        + " / ".join(f"{100 * (p > q).mean():.1f}%" for q in (0.95, 0.99, 0.999))
    )
    shares = " / ".join(f"{100 * (q_post > q).mean():.1f}%" for q in (0.95, 0.99, 0.999))
    print(f"NEES of the truth against the batch posterior's own mean and covariance, same points: {shares}")
    r, o = np.array(ratio), np.array(offset)
    print(f"refined steps ({r.size}): track sd / posterior sd median {np.median(r):.3f} "
          f"(IQR {np.percentile(r, 25):.3f}-{np.percentile(r, 75):.3f}, range {r.min():.3f}-{r.max():.3f}); "
          f"track - posterior mean median {np.median(o):.2f} posterior sd")  # fmt: skip
    print(f"against the global optimum of the exact sum: {len(exact)} steps in the window, track off by at most "
          f"{max(exact, default=np.nan):.1e} of its smallest sd; {len(expanded)} steps with the expansion, at most "
          f"{max(expanded, default=np.nan):.3g} nats below it")  # fmt: skip


if __name__ == "__main__":  # python -m tests.test_accumulated SEEDS N_RUNS [no_fan], e.g. 0,1,2 50
    import sys

    if len(sys.argv) not in (3, 4) or sys.argv[3:] not in ([], ["no_fan"]):
        sys.exit("usage: python -m tests.test_accumulated SEEDS N_RUNS [no_fan]")
    measure([int(v) for v in sys.argv[1].split(",")], int(sys.argv[2]), no_fan=sys.argv[3:] == ["no_fan"])
