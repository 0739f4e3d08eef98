"""The contract every single-snapshot estimator keeps: input errors, degenerate geometries, exactness."""

from __future__ import annotations

import numpy as np
import pytest

from tdoa import ConstantNoise, DistanceDependentNoise, crlb_trace, fim, simulate_tdoa, tdoa_mean
from tdoa.estimators.closed_form import localize_closed_form
from tdoa.estimators.ml import localize_ml
from tdoa.estimators.result import FAR_D2, EstimateResult, EstimationError, Status
from tdoa.estimators.sdp import localize_sdp

from .oracle import goodness_of_fit_reach

NOISE = DistanceDependentNoise.from_sigma0(10.0, 1000.0)
ESTIMATORS = {"closed_form": localize_closed_form, "sdp": localize_sdp, "ml": localize_ml}
SENSORS = np.array([[1800.0, 300.0], [-400.0, 2200.0], [-2600.0, -700.0], [600.0, -1500.0]])
EMITTER = np.array([150.0, -80.0])
Z = tdoa_mean(SENSORS, EMITTER)


def random_geometry(rng, M, *, spread=3000.0, near=None):
    """Sensors and emitter with every sensor pair >= 300 m apart and the emitter >= 300 m from each,
    and J1 (the TDOA-only information) condition number <= 1e6, so exactness is well posed."""
    while True:
        if near is None:
            s = rng.uniform(-spread, spread, (M, 2))
            e = rng.uniform(-spread, spread, 2)
        else:  # every sensor within `near` of the emitter
            e = rng.uniform(-1000.0, 1000.0, 2)
            ang, rad = rng.uniform(0, 2 * np.pi, M), rng.uniform(300.0, near, M)
            s = e + rad[:, None] * np.stack([np.cos(ang), np.sin(ang)], -1)
        d = np.linalg.norm(s[:, None] - s[None], axis=-1) + np.eye(M) * 1e9
        if d.min() < 300.0 or np.linalg.norm(s - e, axis=1).min() < 300.0:
            continue
        if np.linalg.cond(fim(s, e, NOISE, variance_term=False)) <= 1e6:
            return s, e


# --------------------------------------------------------------------------- bad input

BAD_INPUTS = [
    ({"sensors": np.zeros((4, 3))}, "sensors"),
    ({"sensors": np.array([[0.0, 0.0], [1.0, np.nan], [2.0, 5.0], [4.0, 1.0]])}, "sensors"),
    ({"sensors": SENSORS[:2], "z": Z[:1]}, "sensors"),
    ({"sensors": np.stack([SENSORS, SENSORS])}, "sensors"),
    ({"z": Z[:2]}, "z"),
    ({"z": np.array([1.0, np.inf, 2.0])}, "z"),
    ({"z": Z[None, :]}, "z"),
    ({"z": "abc"}, "z"),
    ({"ref": 4}, "ref"),
    ({"ref": 1.5}, "ref"),
    ({"noise": "paper"}, "noise"),
]


@pytest.mark.parametrize("name", ESTIMATORS)
@pytest.mark.parametrize(("change", "param"), BAD_INPUTS)
def test_bad_input_is_a_value_error_naming_the_parameter(name, change, param):
    """Malformed input raises ValueError at entry, and the message names the offending parameter."""
    args = {"z": Z, "sensors": SENSORS, "noise": NOISE, "ref": 0} | change
    with pytest.raises(ValueError, match=rf"^{param}\b"):
        ESTIMATORS[name](args["z"], args["sensors"], args["noise"], ref=args["ref"])


@pytest.mark.parametrize(
    ("name", "kwargs", "param"),
    [
        ("closed_form", {"hint": [1.0, 2.0, 3.0]}, "hint"),
        ("closed_form", {"min_aperture": -1.0}, "min_aperture"),
        ("ml", {"min_aperture": float("nan")}, "min_aperture"),
        ("closed_form", {"max_range": 0.0}, "max_range"),
        ("sdp", {"max_range": float("inf")}, "max_range"),
        ("sdp", {"max_range": True}, "max_range"),
        ("sdp", {"hint": [np.nan, 0.0]}, "hint"),
        ("sdp", {"reweight": -1}, "reweight"),
        ("sdp", {"backend": "mosek"}, "backend"),
        ("sdp", {"prox": -1.0}, "prox"),
        ("ml", {"x0": [0.0]}, "x0"),
        ("ml", {"max_iter": 0}, "max_iter"),
        ("ml", {"xtol": 0.0}, "xtol"),
        ("ml", {"method": "bfgs"}, "method"),
        ("closed_form", {"throw": None}, "throw"),
        ("ml", {"throw": "yes"}, "throw"),
        ("sdp", {"throw": 1}, "throw"),
        ("sdp", {"polish_steps": 0}, "polish_steps"),
        ("ml", {"xtol": True}, "xtol"),
    ],
)
def test_bad_keyword_is_a_value_error_naming_it(name, kwargs, param):
    """Each estimator's own knobs are validated at entry too."""
    with pytest.raises(ValueError, match=rf"^{param}\b"):
        ESTIMATORS[name](Z, SENSORS, NOISE, **kwargs)


# --------------------------------------------------------------------------- degenerate geometry

LINE = np.array([[0.0, 0.0], [1000.0, 0.0], [2500.0, 0.0], [4000.0, 0.0]])
DEGENERATE = {
    "collinear, emitter off the line": (LINE, np.array([1500.0, 2000.0]), {Status.AMBIGUOUS}),
    "collinear, emitter on the baseline extension": (LINE, np.array([6000.0, 0.0]), {Status.ILL_CONDITIONED}),
    "collinear M=3, emitter on the extension": (LINE[:3], np.array([-3000.0, 0.0]), {Status.ILL_CONDITIONED}),
    "collinear, emitter on the line between sensors": (LINE, np.array([1800.0, 0.0]), {Status.ILL_CONDITIONED}),
    "sensors coincident within 1 m": (
        np.array([[0.0, 0.0], [0.5, 0.0], [0.5, 0.5], [0.0, 0.5]]) + 200.0,
        np.array([1000.0, 300.0]),
        {Status.ILL_CONDITIONED},
    ),
}


@pytest.mark.parametrize("name", ESTIMATORS)
@pytest.mark.parametrize("case", DEGENERATE)
def test_degenerate_noiseless_geometry_is_a_status(name, case):
    """A degenerate but well-formed geometry returns the expected non-OK status: no exception, no silent NaN."""
    s, e, expected = DEGENERATE[case]
    res = ESTIMATORS[name](tdoa_mean(s, e), s, NOISE)
    assert isinstance(res, EstimateResult)
    assert res.status in expected, (res.status, res.detail)
    assert not res.ok
    assert np.isfinite(res.position).all() or res.candidates.shape == (0, 2)
    if res.status is Status.AMBIGUOUS:  # the candidates are mirror images across the sensors' line (y = 0)
        a, b = res.candidates
        np.testing.assert_allclose(a, b * [1.0, -1.0], rtol=0, atol=1e-9)
        # closed form / SDP: exact; ML: its noiseless offset (log det pull, test_estimators_ml) is
        # well inside the bound, sqrt(tr CRLB) = 117 m here
        tol = 1e-6 if name != "ml" else float(np.sqrt(crlb_trace(s, e, NOISE)))
        assert np.linalg.norm(res.candidates - e, axis=1).min() <= tol


@pytest.mark.parametrize("name", ESTIMATORS)
@pytest.mark.parametrize("case", DEGENERATE)
def test_degenerate_noisy_geometry_is_never_ok(name, case):
    """With noise the degenerate layouts still give a non-OK status for 20 draws (collinear: ambiguous or on-line)."""
    s, e, _ = DEGENERATE[case]
    Zs = simulate_tdoa(s, e, NOISE, rng=np.random.default_rng(7), size=20)
    for z in Zs:
        res = ESTIMATORS[name](z, s, NOISE)
        assert not res.ok, (res.position, res.detail)
        assert res.status is not Status.OK


@pytest.mark.parametrize("name", ESTIMATORS)
def test_throw_raises_estimation_error_carrying_the_result(name):
    """throw=True turns a non-OK status into EstimationError whose .result is the full result."""
    s, e, _ = DEGENERATE["sensors coincident within 1 m"]
    with pytest.raises(EstimationError, match="ill_conditioned") as info:
        ESTIMATORS[name](tdoa_mean(s, e), s, NOISE, throw=True)
    assert info.value.result.status is Status.ILL_CONDITIONED
    assert info.value.result.estimator == name
    ok = ESTIMATORS[name](Z, SENSORS, NOISE, throw=True)  # an OK result is returned, not raised
    assert ok.ok


def test_m3_on_a_baseline_extension_is_flagged_by_the_tdoa_only_estimators():
    """M = 3, emitter on the extension of a baseline: J1 is singular there, so closed form and SDP say so."""
    s, e = np.array([[0.0, 0.0], [1000.0, 0.0], [500.0, 900.0]]), np.array([3000.0, 0.0])
    assert float(crlb_trace(s, e, NOISE, variance_term=False)) == np.inf  # the premise: J1 singular
    for name in ("closed_form", "sdp"):
        res = ESTIMATORS[name](tdoa_mean(s, e), s, NOISE)
        assert res.status is Status.ILL_CONDITIONED, (name, res.detail)


def test_m4_with_three_sensors_on_the_emitters_line_is_flagged():
    """M = 4 with three sensors on a ray through the emitter (J1 singular): exact closed form, ILL_CONDITIONED."""
    # Step 1 is rank-deficient there and is solved on its line of solutions.
    s, e = np.array([[0.0, 0.0], [1000.0, 0.0], [2000.0, 0.0], [500.0, 900.0]]), np.array([3000.0, 0.0])
    for ref in range(4):
        z = tdoa_mean(s, e, ref=ref)
        cf = localize_closed_form(z, s, NOISE, ref=ref)
        assert cf.status is Status.ILL_CONDITIONED
        np.testing.assert_allclose(cf.position, e, atol=1e-6)
        assert localize_sdp(z, s, NOISE, ref=ref).status is Status.ILL_CONDITIONED


# --------------------------------------------------------------------------- noiseless exactness


def assert_ok_unless_a_far_point_fits(res, z, s, noise, ref, max_range):
    """OK, or THRESHOLD by the goodness-of-fit set with the dense oracle agreeing that a point more than
    10 sigma (of the reported covariance) away fits the TDOAs at the 99.9% level (no false flag).

    The converse is not asserted: the engine reads the set off its search grid (64 x 24), which can miss
    the tip of a curved valley that the oracle's 720 x 400 grid sees (2 of the 75 M >= 4 layouts here, 15 and
    18 sigma; the exact fix is right either way)."""
    if res.status is Status.THRESHOLD and "goodness-of-fit" in res.detail:
        d2, _ = goodness_of_fit_reach(z, s, noise, res.position, res.covariance, max_range, ref=ref)
        assert d2 > FAR_D2, (d2, res.detail)
    else:
        assert res.status is Status.OK, res.detail


@pytest.mark.parametrize("M", range(3, 9))
@pytest.mark.parametrize("seed", range(5))
def test_closed_form_and_sdp_are_exact_on_noiseless_data(M, seed):
    """Noiseless z: closed form within 1e-6 m and SDP within 1e-3 m of the emitter, M = 3..8, random ref."""
    # 1e-6 m at a km scale is 1e-9 relative, a thousand times above rounding amplified by the J1
    # condition number (<= 1e6 by construction); 1e-3 m is the SDP target of issue 3 (the rank-one
    # rounding reaches ~1e-8 m). M = 3 may have two exact roots: the truth must be one candidate
    # and hint must select it.
    rng = np.random.default_rng(100 * M + seed)
    s, e = random_geometry(rng, M)
    ref = int(rng.integers(M))
    z = tdoa_mean(s, e, ref=ref)
    # M = 3 has no residual degree of freedom: the threshold checks may say the range is weakly determined.
    # max_range: the emitter is known to lie within the layout's square (|coordinates| <= 3 km); beyond a
    # few km the noise level (1% of the range) lets a far emitter explain these TDOAs too
    # (test_estimators_status::test_a_far_emitter_that_fits_the_data_makes_a_near_fix_threshold).
    for fn, tol in ((localize_closed_form, 1e-6), (localize_sdp, 1e-3)):
        res = fn(z, s, NOISE, ref=ref, hint=e, max_range=2.0 * 3000.0)
        if M > 3:
            assert_ok_unless_a_far_point_fits(res, z, s, NOISE, ref, 2.0 * 3000.0)
        else:
            assert res.status in {Status.OK, Status.AMBIGUOUS, Status.THRESHOLD}, res.detail
        assert np.linalg.norm(res.position - e) <= tol
        assert np.linalg.norm(res.candidates - e, axis=1).min() <= tol


@pytest.mark.parametrize("M", range(3, 9))
@pytest.mark.parametrize("seed", range(5))
@pytest.mark.parametrize("regime", ["constant noise", "all ranges within r0"])
def test_ml_is_exact_on_noiseless_data_where_the_variance_is_flat(M, seed, regime):
    """Noiseless z: ML (default start) within 1e-6 m of the emitter, M = 3..8, where d sigma^2/dr = 0."""
    # Only there is the truth a stationary point of the full likelihood: beyond r0 the log det
    # term pulls it away (test_estimators_ml::test_noiseless_far_field_ml_is_offset_by_the_log_det_pull).
    rng = np.random.default_rng(1000 * M + seed)
    if regime == "constant noise":
        noise, (s, e), known = ConstantNoise(10.0), random_geometry(rng, M), 2.0 * 3000.0
    else:
        noise, (s, e), known = NOISE, random_geometry(rng, M, near=990.0), 2.0 * 990.0
    ref = int(rng.integers(M))
    # max_range: where the emitter is known to be (test_closed_form_and_sdp_are_exact_on_noiseless_data)
    z = tdoa_mean(s, e, ref=ref)
    res = localize_ml(z, s, noise, ref=ref, max_range=known)
    if M > 3:
        assert_ok_unless_a_far_point_fits(res, z, s, noise, ref, known)
    else:
        assert res.status in {Status.OK, Status.AMBIGUOUS, Status.THRESHOLD}, res.detail
    assert np.linalg.norm(res.candidates - e, axis=1).min() <= 1e-6
