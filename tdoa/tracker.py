"""The closed loop's tracker (paper §4 Step 3): which fix feeds the EKF, the innovation gate, the track's life.

One call of :func:`track_step` per step takes the step's fix (an
:class:`~tdoa.estimators.result.EstimateResult`) and the tracker's carried state
(:class:`Tracker`) and returns the next state with what happened (:class:`TrackStep`):

* a fix is *usable* if its status is in :data:`USABLE_FIX` (or AMBIGUOUS once a track
  exists, with ``scenario.ambiguous_fixes == "track"``), finite, and within
  ``scenario.max_fix_range`` of the swarm's centroid;
* the first usable fix starts the track (:func:`~tdoa.estimators.ekf.ekf_init`) with the
  covariance ``scenario.init_covariance`` names (the fix's own, or ``init_std^2 I``);
* afterwards each step updates the prediction ``x_{k|k-1}`` (eq 38-42); in fix mode a fix
  whose normalised innovation squared (NIS, below) exceeds ``scenario.gate`` is not used;
  ``scenario.reinit_after`` such rejections in a row restart the track at the latest fix;
* with ``EKFConfig.fix_r_at == "posterior"``, a threshold-region fix that passes the gate is not used
  as a point: the track becomes the moments of the prediction times the snapshot's full likelihood
  (:func:`~tdoa.estimators.ekf.condition_on_position`). For M >= 4 on a polar grid
  (:func:`~tdoa.estimators.likelihood.posterior_moments`); where that declines (a prediction among the
  sensors) the fix updates with its spread as ``R``. For M = 3 an exactly determined snapshot's
  likelihood has two equal peaks, the second often among or beside the sensors, and its spread under
  a flat prior spans both and the far field, so as ``R`` it would make the filter ignore its fixes:
  the polar grid serves only beyond :data:`FAR_APERTURES` apertures from the sensors' centroid (the
  disc it leaves out then holds none of the posterior), and nearer (or where it declines) a grid along
  the posterior's axes (:func:`~tdoa.estimators.likelihood.posterior_moments_cartesian`);
* with ``EKFConfig.accumulate`` (a static emitter) the tracker keeps the latest ``ACCUMULATE_WINDOW``
  snapshots exact and older ones as their second-order expansion about the track, and the maximum of their
  summed likelihood from the prediction, with the inverse observed information as its covariance
  (:func:`accumulated_refinement`), replaces the update once the prediction's covariance passes the range
  test and wherever the refined covariance passes it too (in the far field, and at a track's start, the
  update above stands: one snapshot's local curvature misstates a fix collapsed among the sensors); a
  restart keeps the snapshots, drops the expansion and is judged against the snapshots
  (:func:`judged_restart`);
* the state carries the prediction ``x_{k+1|k}``: the policy plans with its covariance at
  step k and the filter updates it at step k+1 (one prediction per step).

The NIS of a fix is ``nu^T S^-1 nu`` with the innovation ``nu = fix - H x_{k|k-1}`` and
``S = H P_{k|k-1} H^T + R``, ``R = J^-1`` as the fix update uses it (``EKFConfig.fix_r_at``,
``EKFConfig.variance_term``), or a threshold-region fix's
likelihood spread (:func:`fix_r`, ``EKFConfig.fix_r_at`` ``"likelihood"`` or ``"posterior"``); for a consistent
filter it is chi-square with 2 dof.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .estimators.ekf import (
    EKFStep,
    TrackState,
    UpdateStatus,
    condition_on_position,
    ekf_init,
    predict_state,
    update_state,
)
from .estimators.likelihood import (
    accumulated_ml,
    accumulated_nll,
    polar_moments,
    posterior_moments,
    posterior_moments_cartesian,
    snapshot_expansion,
)
from .estimators.result import EstimateResult, Status, range_test
from .fim import fim_points, inverse_2x2
from .geometry import centroid_aperture
from .scenario import Scenario

__all__ = [
    "USABLE_FIX",
    "USABLE_STATUS",
    "Tracker",
    "TrackStep",
    "accumulated_refinement",
    "bound_r",
    "fix_nis",
    "fix_r",
    "judged_restart",
    "likelihood_spread",
    "track_step",
]

#: M = 3: the prediction's distance from the sensors' centroid, in apertures, beyond which the posterior update takes
#: the polar grid (the far field: the disc it leaves out holds none of the posterior); nearer, the Cartesian grid.
FAR_APERTURES = 3.0
#: ``EKFConfig.accumulate``: snapshots kept exact in the summed likelihood; older ones enter it expanded to second
#: order about the estimate when they leave (:func:`~tdoa.estimators.likelihood.snapshot_expansion`).
ACCUMULATE_WINDOW = 20
#: Polar grid of :func:`likelihood_spread`: bearings and log-spaced ranges about the sensors' centroid.
SPREAD_ANGLES, SPREAD_RANGES = 33, 81
#: Half-width of its bearing span, in bearing standard deviations of the likelihood (full-circle first pass).
SPREAD_SIGMAS = 5.0
#: The first pass (the bearing spread and the ranges that hold the weight) takes every SPREAD_COARSE-th range.
SPREAD_COARSE = 3
#: The second pass skips the ranges beyond the first pass's outermost ranges whose share of the weight exceeds
#: this, plus one coarse step each side (a second moment about the fix from the skipped share is below
#: SPREAD_TAIL x max_fix_range^2, 1 m^2 at 30 km).
SPREAD_TAIL = 1e-9

#: Fix statuses whose position feeds the EKF (INACCURATE: the solver met only reduced tolerances).
USABLE_FIX = ("ok", "inaccurate")
#: The same statuses as members (a set test, where the per-step loop would otherwise build each code string).
USABLE_STATUS = frozenset(s for s in Status if s.code in USABLE_FIX)


@dataclass(frozen=True, eq=False)
class Tracker:
    """What the tracker carries from step k to step k+1.

    Attributes
    ----------
    track : TrackState or None
        The EKF state ``x_{k|k}, P_{k|k}`` (None until the first usable fix).
    prediction : TrackState or None
        ``x_{k+1|k}, P_{k+1|k}`` (eq 38-39) of ``track``.
    estimate : ndarray (2,) or None
        The emitter position the policy plans against: the track's, or before it exists the
        latest usable fix (None before any).
    rejected : int
        Consecutive usable fixes the filter could not take (gated, or a singular FIM).
    snapshots : (ndarray (n, M-1), ndarray (n, M, 2)) or None
        With ``EKFConfig.accumulate``: the range differences and sensor positions of the latest
        ``ACCUMULATE_WINDOW`` snapshots since the first track began (None before it, or without ``accumulate``).
    arrival : (float, float, float, float, float) or None
        The older snapshots' second-order expansions, ``1/2 x^T Pi x - h^T x`` as ``(Pi11, Pi12, Pi22, h1, h2)``
        (:func:`~tdoa.estimators.likelihood.snapshot_expansion`).
    """

    track: TrackState | None = None
    prediction: TrackState | None = None
    estimate: np.ndarray | None = None
    rejected: int = 0
    snapshots: tuple[np.ndarray, np.ndarray] | None = None
    arrival: tuple[float, float, float, float, float] | None = None


@dataclass(frozen=True, eq=False)
class TrackStep:
    """Result of :func:`track_step`: the new tracker state and what this step did.

    Attributes
    ----------
    tracker : Tracker
    status : str
        ``no_track``, ``initialised``, ``reinitialised``, ``gated``, ``accumulated`` (the accumulated
        refinement took the step), ``restart_declined`` (a restart the snapshots did not support, with
        ``EKFConfig.accumulate``) or the update's :class:`~tdoa.estimators.ekf.UpdateStatus` in lower case
        (``applied``, ...).
    nis : float
        NIS of the fix against the prediction (NaN where no innovation was formed: no track,
        an unusable fix, the tdoa update mode, or an infinite R).
    """

    tracker: Tracker
    status: str
    nis: float


def bound_r(pred: TrackState, fix_position: np.ndarray, sensors: np.ndarray, scenario: Scenario) -> np.ndarray | None:
    """Eq (40)'s ``R = J^-1`` (2, 2) [m^2] at the fix if ``EKFConfig.fix_r_at == "fix"``, else at the prediction (J2 as
    ``EKFConfig.variance_term``); None where it is infinite (a sensor on the point or a singular J: no information).

    ``sensors (M, 2)`` [m] are the step's UAV positions.
    """
    ax, ay = fix_position.tolist() if scenario.ekf.fix_r_at == "fix" else pred.position.tolist()
    try:
        r11, r12, r22 = inverse_2x2(*fim_points(sensors.tolist(), ax, ay, scenario.noise, scenario.ekf.variance_term))
    except ValueError:  # a sensor on the point
        return None
    if not (math.isfinite(r11) and math.isfinite(r12) and math.isfinite(r22)):
        return None
    return np.array([[r11, r12], [r12, r22]])


def fix_nis(pred: TrackState, fix_position: np.ndarray, R: np.ndarray) -> float:
    """NIS of a fix with covariance ``R`` (2, 2) [m^2] against the prediction (module docstring)."""
    px, py = pred.position.tolist()
    fx, fy = fix_position.tolist()
    (r11, r12), (_, r22) = R.tolist()
    (p11, p12), (_, p22) = pred.position_covariance.tolist()
    s11, s12, s22 = p11 + r11, p12 + r12, p22 + r22
    n1, n2 = fx - px, fy - py
    det = s11 * s22 - s12 * s12
    return (s22 * n1 * n1 - 2.0 * s12 * n1 * n2 + s11 * n2 * n2) / det


def fix_r(
    pred: TrackState, R: np.ndarray, fix: EstimateResult, z: np.ndarray, X: np.ndarray, scenario: Scenario
) -> np.ndarray | None:
    """The likelihood spread that replaces eq (40)'s ``R`` for a fix while the filter is in the threshold region.

    With ``scenario.ekf.fix_r_at == "likelihood"``: :func:`likelihood_spread` of the fix if the
    bound ``R`` (2, 2) at the prediction fails the estimators' range test
    (:func:`~tdoa.estimators.result.range_test`: a range standard deviation above ``RANGE_RTOL``
    of the prediction's distance from the sensors plus the aperture), or if the prediction's own
    covariance fails it and so does the fix's bound at the fix; else None (keep ``R``).
    ``z (M-1,)`` is the snapshot, ``X (M, 2)`` the sensors.

    Why: eq (40)'s ``R`` is the error a fix would have if the emitter were at the prediction, the
    hypothesis the innovation gate tests. Where the noise level carries the range
    (``sigma(r) = sqrt(beta) r``) the bound along the range scales as ``r^2``, so across one
    standard deviation it changes by ``(1 +- sigma_r / r)^2``; beyond ``RANGE_RTOL`` the fixes of an
    emitter there spread along a skewed likelihood valley that ``J^-1`` misstates, and averaging
    them with ``J^-1`` weights makes the filter's covariance shrink faster than its error. Below it
    the likelihood is near-Gaussian and its moment is ``J^-1``. The regime is judged at the
    prediction: a confidently wrong fix (a spurious minimum inside the swarm, with a small bound of
    its own) must not switch the filter to trusting it. But a prediction that is itself uncertain
    in range (a track just started from such a spurious minimum, with its wide likelihood spread)
    says little about where the emitter is; then a fix in the threshold region at its own position
    keeps the spread too, or the bound at the wrong near point would make the filter trust a
    far-field fix as if it were near (docs/filter.md: a track locked kilometres off, confidently).
    """
    if scenario.ekf.fix_r_at not in ("likelihood", "posterior"):
        return None
    px, py = pred.position.tolist()
    if range_test(X, px, py, R) is None:
        if range_test(X, px, py, pred.position_covariance) is None:
            return None
        fx, fy = fix.position.tolist()
        if range_test(X, fx, fy, fix.crlb_full if scenario.ekf.variance_term else fix.crlb_j1) is None:
            return None
    C = likelihood_spread(z, X, fix, scenario)
    (c11, c12), (_, c22) = C.tolist()
    return C if c11 > 0.0 and c11 * c22 - c12 * c12 > 0.0 else None


def _usable(fix: EstimateResult, X: np.ndarray, has_track: bool, scenario: Scenario) -> bool:
    fx, fy = fix.position.tolist()
    (cx, cy), _ = centroid_aperture(X)
    usable = fix.status in USABLE_STATUS or (
        fix.status is Status.AMBIGUOUS and has_track and scenario.ambiguous_fixes == "track"
    )
    return usable and math.isfinite(fx) and math.isfinite(fy) and math.hypot(fx - cx, fy - cy) <= scenario.max_fix_range


def _can_start(fix: EstimateResult, scenario: Scenario) -> bool:
    """Whether a usable fix can start a track: with ``init_covariance="fix"`` its covariance must be finite, SPD."""
    if scenario.init_covariance == "fixed":
        return True
    (c11, c12), (c21, c22) = fix.covariance.tolist()
    finite = math.isfinite(c11) and math.isfinite(c12) and math.isfinite(c22) and c12 == c21
    return finite and c11 > 0.0 and c11 * c22 - c12 * c12 > 0.0


def likelihood_spread(z: np.ndarray, sensors: np.ndarray, fix: EstimateResult, scenario: Scenario) -> np.ndarray:
    """Second moment ``E[(x - x_fix)(x - x_fix)^T]`` [m^2] (2, 2) of the normalised likelihood ``exp(-l(x))``.

    ``l`` is the full negative log-likelihood of the snapshot ``z`` (eq 2-4, with the ``1/2 log det
    Sigma(x)`` term), taken under a flat prior on the disc of radius ``scenario.max_fix_range``
    about the sensors' centroid. In the far field the likelihood is a long, skewed valley along
    the bearing, and the local bound at the fix (``fix.covariance``) misstates it by the factor by
    which the bound changes along the valley; the moment is what the fix's error spreads over.
    Computed on polar grids about the centroid with ``SPREAD_RANGES`` ranges log-spaced from a
    quarter of the aperture to ``max_fix_range`` (area element ``r^2 d(log r) d theta``): first
    over the full circle (``SPREAD_ANGLES`` bearings, every ``SPREAD_COARSE``-th range: it sizes the
    bearing span and finds the ranges that hold the weight), then over ``SPREAD_SIGMAS`` bearing
    standard deviations of that first pass about the fix's bearing, ``SPREAD_ANGLES`` bearings, and
    the ranges with a share above ``SPREAD_TAIL`` (:func:`~tdoa.estimators.likelihood.polar_moments`).
    """
    (cx, cy), aperture = centroid_aperture(sensors)
    R = scenario.max_fix_range
    rad = np.geomspace(min(0.25 * aperture, 0.1 * R), R, SPREAD_RANGES)
    fx, fy = fix.position.tolist()
    th_hat = math.atan2(fy - cy, fx - cx)
    args = (z, sensors, scenario.noise, scenario.ref, (cx, cy))
    th = th_hat + np.linspace(-math.pi, math.pi, SPREAD_ANGLES, endpoint=False)
    m_th, _, _, _, p_r = polar_moments(*args, th, th_hat, rad[::SPREAD_COARSE], (fx, fy))
    half = min(math.pi, SPREAD_SIGMAS * math.sqrt(m_th) + 2.0 * math.pi / SPREAD_ANGLES)
    held = np.flatnonzero(p_r > SPREAD_TAIL)
    lo = max(0, (int(held[0]) - 1) * SPREAD_COARSE) if held.size else 0
    hi = min(SPREAD_RANGES, (int(held[-1]) + 1) * SPREAD_COARSE + 1) if held.size else SPREAD_RANGES
    bearings = th_hat + np.linspace(-half, half, SPREAD_ANGLES)
    _, sxx, sxy, syy, _ = polar_moments(*args, bearings, th_hat, rad[lo:hi], (fx, fy))
    return np.array([[sxx, sxy], [sxy, syy]])


def _posterior(z: np.ndarray, X: np.ndarray, pred: TrackState, scenario: Scenario) -> tuple | None:
    """The threshold-region update's position posterior (module docstring), or None to update with the spread."""
    args = (z, X, scenario.noise, scenario.ref, pred.position, pred.position_covariance)
    if X.shape[0] >= 4:
        return posterior_moments(*args)
    (cx, cy), aperture = centroid_aperture(X)
    px, py = pred.position.tolist()
    post = posterior_moments(*args) if math.hypot(px - cx, py - cy) >= FAR_APERTURES * aperture else None
    return post if post is not None else posterior_moments_cartesian(*args)


def accumulated_refinement(
    start: TrackState,
    snapshots: tuple[np.ndarray, np.ndarray],
    arrival: tuple[float, float, float, float, float] | None,
    X: np.ndarray,
    scenario: Scenario,
) -> TrackState | None:
    """The track at the maximum of the summed likelihood of ``snapshots`` (``(Z (n, M-1), S (n, M, 2))``) and the
    older snapshots' expansion ``arrival``, with the inverse observed information as covariance
    (:func:`~tdoa.estimators.likelihood.accumulated_ml`, Newton's method from ``start``); None where that does not
    converge, or its covariance fails the range test (:func:`~tdoa.estimators.result.range_test` against the
    sensors ``X (M, 2)``).

    Why: a static emitter without process noise has one position, and every snapshot's likelihood of it is exact;
    the sum is the joint likelihood of all the data, so its maximum is the estimate the data support, where a
    recursion that summarises the past by one Gaussian keeps only an approximation of it. Where the sum's own
    curvature still leaves the range nearly unobservable (the far field) its inverse would not describe the error,
    and the recursion's update is kept.
    """
    Z, S = snapshots
    out = accumulated_ml(Z, S, scenario.noise, scenario.ref, start.position, arrival)
    if out is None:
        return None
    position, cov, _ = out
    if range_test(X, *position.tolist(), cov) is not None:
        return None
    return TrackState(position, cov, start.k)


def judged_restart(
    new: TrackState, old: TrackState, snapshots: tuple[np.ndarray, np.ndarray], X: np.ndarray, scenario: Scenario
) -> tuple[TrackState, bool]:
    """A restart checked against the data: of the restarted track ``new`` and the track it replaces ``old`` (its
    prediction for this step), each refined on the exact ``snapshots`` alone where :func:`accumulated_refinement`
    succeeds, compared by their summed ``-log`` likelihood over them: ``(new refined, True)`` if the new one's is
    not higher, else ``(old, False)`` (as given: the caller refines it with the older snapshots' expansion).

    Why: the gate restarts a track on a run of fixes that disagree with it, which a run of wrong fixes can do as
    well; the snapshots say which position they support. The older snapshots' expansion is left out of the
    comparison: it was taken about the old track, and far from it a quadratic says nothing about the likelihood
    (the caller drops it when the restart stands, and keeps it, with the old track, when the restart is declined).
    """
    Z, S = snapshots
    scored = []
    for start in (new, old):
        refined = accumulated_refinement(start, snapshots, None, X, scenario)
        track = start if refined is None else refined
        scored.append((accumulated_nll(Z, S, scenario.noise, scenario.ref, track.position), track))
    (l_new, t_new), (l_old, _) = scored
    return (t_new, True) if l_new <= l_old else (old, False)


def _appended(
    snapshots: tuple[np.ndarray, np.ndarray] | None, z: np.ndarray, X: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``snapshots`` (None: none yet) with the snapshot ``(z, X)`` appended."""
    if snapshots is None:
        return z[None, :].copy(), X[None, :, :].copy()
    return np.concatenate([snapshots[0], z[None, :]]), np.concatenate([snapshots[1], X[None, :, :]])


def _start(
    fix: EstimateResult, z: np.ndarray, X: np.ndarray, scenario: Scenario, spread: np.ndarray | None = None
) -> TrackState:
    """A new track at the fix with the covariance ``scenario.init_covariance`` names (``spread``: the
    fix's :func:`likelihood_spread` if already computed)."""
    if scenario.init_covariance == "fixed":
        C = scenario.init_std**2 * np.eye(2)
    elif scenario.init_covariance == "likelihood":
        C = likelihood_spread(z, X, fix, scenario) if spread is None else spread
    else:
        C = fix.covariance
    return ekf_init(fix.position, C, scenario.ekf)


def track_step(
    tracker: Tracker,
    fix: EstimateResult,
    z: np.ndarray,
    X: np.ndarray,
    scenario: Scenario,
) -> TrackStep:
    """One step of the tracker: gate and update with this step's fix (or z), then predict (module docstring).

    ``z (M-1,)`` is the step's TDOA snapshot (the tdoa update mode), ``X (M, 2)`` the sensors; both come from
    the loop itself, so nothing is re-validated.
    """
    ekf = scenario.ekf
    track, rejected, estimate = tracker.track, tracker.rejected, tracker.estimate
    snapshots, arrival = tracker.snapshots, tracker.arrival
    fix_ok = _usable(fix, X, track is not None, scenario)
    nis = math.nan
    if ekf.accumulate and track is not None:
        snapshots = _appended(snapshots, z, X)
    refined = None  # the accumulated refinement (module docstring), where it took the step
    if track is None:
        if fix_ok and _can_start(fix, scenario):
            track, status = _start(fix, z, X, scenario), "initialised"
            if ekf.accumulate:
                snapshots = _appended(snapshots, z, X)
        else:
            status = "no_track"
    else:
        pred = tracker.prediction
        use = fix_ok
        R = spread = None
        if fix_ok and ekf.update == "fix":
            R = bound_r(pred, fix.position, X, scenario)
            spread = None if R is None else fix_r(pred, R, fix, z, X, scenario)
            R = R if spread is None else spread
            if R is not None:  # None: no information, the update skips the fix, so the gate passes it
                nis = fix_nis(pred, fix.position, R)
                use = nis <= scenario.gate
        if fix_ok and not use:
            rejected += 1
        if rejected >= scenario.reinit_after and _can_start(fix, scenario):  # the track lost the emitter: restart
            track, status, rejected = _start(fix, z, X, scenario, spread), "reinitialised", 0
        else:
            if ekf.accumulate and range_test(X, *pred.position.tolist(), pred.position_covariance) is None:
                # out of the threshold region: the summed likelihood, refined from the prediction, replaces the update
                refined = accumulated_refinement(pred, snapshots, arrival, X, scenario)
            meas = z if ekf.update == "tdoa" else (fix.position if use else None)
            post = None  # the threshold-region posterior update (module docstring)
            if refined is None and meas is not None and spread is not None and ekf.fix_r_at == "posterior":
                post = _posterior(z, X, pred, scenario)
            if refined is not None:
                step = EKFStep(refined, UpdateStatus.APPLIED)
            elif post is not None:
                step = EKFStep(condition_on_position(pred, *post), UpdateStatus.APPLIED)
            elif meas is None:
                step = EKFStep(pred, UpdateStatus.NO_MEASUREMENT)
            else:
                step = update_state(pred, ekf, X, scenario.noise, scenario.ref, meas, R=R)
            track = step.state
            if fix_ok and not use:
                status = "gated"
            else:
                status = "accumulated" if refined is not None else step.status.name.lower()
            if refined is not None:  # the data were used; a gated fix still counts towards a restart
                rejected = 0 if use else rejected
            elif step.applied:
                rejected = 0
            elif use:  # a usable fix the filter cannot take (singular FIM at the prediction)
                rejected += 1
    if ekf.accumulate and status == "reinitialised":  # judged on the exact snapshots
        track, restarted = judged_restart(track, tracker.prediction, snapshots, X, scenario)
        if restarted:  # the expansion about the old track is dropped
            arrival = None
        else:  # the old track stands, refined as any step's
            refined = accumulated_refinement(track, snapshots, arrival, X, scenario)
            track, status = (track if refined is None else refined), "restart_declined"
    if ekf.accumulate and track is not None and snapshots[0].shape[0] > ACCUMULATE_WINDOW:
        # the oldest snapshot leaves the exact sum, expanded about the track
        arrival = snapshot_expansion(arrival, snapshots[0][0], snapshots[1][0], scenario.noise, scenario.ref,
                                     track.position)  # fmt: skip
        snapshots = (snapshots[0][1:], snapshots[1][1:])
    if track is not None:
        estimate, prediction = track.position, predict_state(track, ekf)
    else:  # no track yet: plan against the latest usable fix (or keep the last estimate)
        prediction = None
        if fix_ok:
            estimate = np.asarray(fix.position, dtype=float)
    return TrackStep(Tracker(track, prediction, estimate, rejected, snapshots, arrival), status, nis)
