"""Honest statuses: no far-field fix is OK many sigmas off, the checks do not flag good near-field fixes,
and the Chan-Ho fix says when it depends on the reference sensor."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tdoa import DistanceDependentNoise, paper_noise, simulate_tdoa, tdoa_mean, uaa
from tdoa.estimators.closed_form import localize_closed_form
from tdoa.estimators.ml import localize_ml
from tdoa.estimators.result import CHI2_2_999, FAR_D2, Status
from tdoa.estimators.sdp import localize_sdp
from tdoa.paper import TABLE1_EMITTER, TABLE1_UAV_START

NOISE = paper_noise()
S1, E1 = np.array(TABLE1_UAV_START), np.array(TABLE1_EMITTER)
#: M = 4 with two sensors 85 m apart, sigma0 = 1 m: Chan-Ho with reference 0 is > 1 km off in ~60% of draws.
CLOSE_PAIR = np.array([[-561.0, 566.0], [-623.0, 624.0], [-474.0, 15.0], [-1933.0, -26.0]])
CLOSE_EMITTER = np.array([1886.0, -858.0])
CLOSE_NOISE = DistanceDependentNoise.from_sigma0(1.0, 1000.0)
ESTIMATORS = {"closed_form": localize_closed_form, "sdp": localize_sdp, "ml": localize_ml}


def nees(res, truth):
    err = res.position - truth
    return float(err @ np.linalg.solve(res.covariance, err))


@pytest.mark.parametrize("name", ["closed_form", "sdp"])
@pytest.mark.parametrize("seed", range(3))
def test_ok_mean_only_fixes_ten_sigma_off_are_rare_at_the_table1_start(name, seed):
    """Table 1 start, 100 snapshots per seed: at most 1 OK closed-form/SDP fix with an error above
    10 sqrt(tr covariance) (before the checks: ~85 of 100).

    The goodness-of-fit confidence set of the threshold test holds the true emitter in 99.9% of
    snapshots, so a fix 10 sigma from the truth is OK in at most 0.1% of them: 2 or more of 100 has
    probability below 0.5% (binomial). Measured: 0 of 1200 (calibration below); without that set,
    21 / 24 of 1200 (snapshots a point inside the swarm fits exactly, which the likelihood ratio
    alone lets through).
    """
    bad = 0
    for z in simulate_tdoa(S1, E1, NOISE, rng=np.random.default_rng(200 + seed), size=100):
        res = ESTIMATORS[name](z, S1, NOISE)
        bad += res.ok and np.linalg.norm(res.position - E1) > 10.0 * math.sqrt(np.trace(res.covariance))
    assert bad <= 1


@pytest.mark.parametrize("name", list(ESTIMATORS))
def test_near_field_fixes_are_ok_and_calibrated(name):
    """UAA of M = 4 at 3 km around the emitter, 300 snapshots: at most 1% flagged (chi-square false alarms are
    0.1%), and at most 1% of the OK fixes have NEES above the chi2_2 99.9% point."""
    s = uaa(4, 3000.0)
    results = [
        ESTIMATORS[name](z, s, NOISE)
        for z in simulate_tdoa(s, np.zeros(2), NOISE, rng=np.random.default_rng(9), size=300)
    ]
    ok = [r for r in results if r.ok]
    assert len(ok) >= 297
    assert sum(nees(r, np.zeros(2)) > CHI2_2_999 for r in ok) <= 3


def test_a_far_emitter_that_fits_the_data_makes_a_near_fix_threshold():
    """Noiseless TDOAs of an emitter 300-990 m from each of 4 sensors (paper noise, 1% of the range beyond
    1 km): with the default max_range (30 km) every estimator says THRESHOLD, and the dense oracle finds
    a point more than 10 km away whose residual is within the chi2_3 99.9% point; told the emitter is
    within 2 km of the sensors, the same fix is OK."""
    from .oracle import goodness_of_fit_reach
    from .test_estimators_contract import random_geometry

    rng = np.random.default_rng(4000)
    s, e = random_geometry(rng, 4, near=990.0)
    z = tdoa_mean(s, e)
    for name, fn in ESTIMATORS.items():
        res = fn(z, s, NOISE)
        assert res.status is Status.THRESHOLD and "goodness-of-fit" in res.detail, (name, res.detail)
        np.testing.assert_allclose(res.position, e, atol=1e-3)
        d2, far = goodness_of_fit_reach(z, s, NOISE, res.position, res.covariance, 30000.0)
        assert d2 > FAR_D2 and np.linalg.norm(far - e) > 10000.0
        assert fn(z, s, NOISE, max_range=2000.0).ok, name


def test_chan_ho_says_when_the_reference_matters():
    """Close-pair M = 4 geometry: every closed-form fix more than 1 km off is non-OK, and most of those say
    REFERENCE_DEPENDENT; the ML's fix does not depend on the reference (1e-6 of its sigma)."""
    Zs = simulate_tdoa(CLOSE_PAIR, CLOSE_EMITTER, CLOSE_NOISE, rng=np.random.default_rng(3), size=100)
    far = [localize_closed_form(z, CLOSE_PAIR, CLOSE_NOISE) for z in Zs]
    far = [r for r in far if np.linalg.norm(r.position - CLOSE_EMITTER) > 1000.0]
    assert len(far) >= 30  # the premise: Chan-Ho with reference 0 fails often here
    assert not any(r.ok for r in far)
    assert sum(r.status is Status.REFERENCE_DEPENDENT for r in far) >= 0.8 * len(far)
    for z in Zs[:5]:
        a = localize_ml(z, CLOSE_PAIR, CLOSE_NOISE)
        zf = np.insert(z, 0, 0.0)
        b = localize_ml(np.delete(zf - zf[2], 2), CLOSE_PAIR, CLOSE_NOISE, ref=2)
        assert np.linalg.norm(a.position - b.position) <= 1e-6 * math.sqrt(np.trace(a.covariance))


def test_every_result_carries_both_bounds_and_names_its_own():
    """bound is "J1" for the mean-only estimators and "J1+J2" for ML; crlb_full <= crlb_j1 (J2 >= 0) in trace."""
    z = simulate_tdoa(S1, E1, NOISE, rng=np.random.default_rng(0))
    for name, fn in ESTIMATORS.items():
        res = fn(z, S1, NOISE)
        assert res.bound == ("J1+J2" if name == "ml" else "J1")
        assert np.trace(res.crlb_full) <= np.trace(res.crlb_j1) * (1 + 1e-12)
        np.testing.assert_array_equal(res.covariance, res.crlb_full if name == "ml" else res.crlb_j1)


GEOMETRIES = {
    "table1_start": (S1, E1, NOISE),
    "uaa_3km": (uaa(4, 3000.0), np.zeros(2), NOISE),
    "close_pair": (CLOSE_PAIR, CLOSE_EMITTER, CLOSE_NOISE),
}


def calibration(n: int, seeds: list[int]) -> list[dict]:
    """Per geometry and estimator: statuses, OK fixes with NEES > chi2_2 99.9% or error > 10 sigma, and
    "good" fixes (NEES <= 13.82 under their own covariance) flagged non-OK, over ``n`` snapshots per seed."""
    rows = []
    for g, (s, e, noise) in GEOMETRIES.items():
        Zs = [simulate_tdoa(s, e, noise, rng=np.random.default_rng(seed), size=n) for seed in seeds]
        for name, fn in ESTIMATORS.items():
            res = [fn(z, s, noise) for Z in Zs for z in Z]
            n_ees = [nees(r, e) if np.isfinite(r.covariance).all() else math.inf for r in res]
            ok = [r.ok for r in res]
            big = [np.linalg.norm(r.position - e) > 10.0 * math.sqrt(np.trace(r.covariance)) for r in res]
            good = [v <= CHI2_2_999 for v in n_ees]
            codes = [r.status.code for r in res]
            rows.append({
                "geometry": g, "estimator": name, "n": len(res), "n_ok": sum(ok),
                "ok_nees_above": sum(o and v > CHI2_2_999 for o, v in zip(ok, n_ees, strict=True)),
                "ok_10_sigma_off": sum(o and b for o, b in zip(ok, big, strict=True)),
                "n_good": sum(good), "good_flagged": sum(gd and not o for gd, o in zip(good, ok, strict=True)),
                "statuses": {c: codes.count(c) for c in sorted(set(codes))},
            })  # fmt: skip
    return rows


if __name__ == "__main__":  # python -m tests.test_estimators_status N SEEDS, e.g. 400 0,1,2
    import sys

    for row in calibration(int(sys.argv[1]), [int(v) for v in sys.argv[2].split(",")]):
        print(row, flush=True)
