r"""Keep-out hypotheses: emitter positions the data cannot rule out besides the filter's estimate.

The planner keeps R_l (eq 54, widened by its robust buffer) of the tracker's estimate. When the
filter has lost the emitter (an estimate kilometres off with a small covariance, a wrong root of an
exactly determined M = 3 fix, a gate that rejects the correct fixes), the estimate's buffer says
nothing about where the emitter is, and the swarm can fly into R_l of the true emitter while it
keeps R_l of the estimate. The fixes say where the data put the emitter, so the loop keeps, besides
the estimate, a short list of *hypotheses* (:attr:`~tdoa.planner.PlanningState.keep_out`):

* a root of an AMBIGUOUS fix (``fix.candidates``: the two roots of an exactly determined M = 3
  fix, which fit its snapshot equally, so no residual test of that snapshot can choose) becomes a
  hypothesis when the estimate does not explain it (its squared Mahalanobis distance from the
  estimate under ``C_fix + P``, the fix's covariance plus the track's, exceeds the 99.9% point of
  chi-square with 2 dof) and the earlier snapshots do not rule it out against the estimate: the
  sensors have moved since, so the wrong root of this snapshot fits them badly, and
  ``2 sum_j (l_j(root) - l_j(x_hat))`` over the :data:`WINDOW` - 1 snapshots before it
  (:func:`window_log_ratio`) must be at most the same 99.9% point. A root the track explains
  adds nothing, nor one the recent data rule out: near an accurate track such a root can leave
  the planner no plan that keeps R_l of both, and its recovery then trades the estimate's R_l
  for the root's. An unambiguous fix adds none: the gate and the restart
  rule deal with it, and as a hypothesis it would put the planner into recovery on fixes the
  filter is right to reject;
* with M >= 4 (each snapshot over-determines a fix, so a snapshot can test a point), a usable fix
  becomes a hypothesis when the recent data rule out the whole region the track puts the emitter
  in: the fix localises the emitter (its largest standard deviation below R_l), lies outside the
  track's region ``(x_fix - x_hat)^T P^-1 (x_fix - x_hat) > range_sigma^2`` (the region the
  planner's robust buffer describes) while the estimate lies outside the fix's 99.9% region (under
  ``C_fix``), and the snapshots of the :data:`WINDOW` - 1 steps before it, which the fix did not
  use, prefer the fix to ``p``, the region's edge on the segment from the estimate to the fix (its point nearest
  the fix in the track's metric ``P^-1``, not in metres), by the likelihood ratio
  ``2 sum_j (l_j(p) - l_j(x_fix)) > chi2_2(99.9%)`` (:func:`window_log_ratio`; points moved back
  along the track's velocity for a moving emitter). This is a track that has lost the emitter
  while the fixes near it are weighed as far-field fixes or gated. Not with M = 3: an exactly
  determined fix fits any snapshot, half of them at the wrong root;
* a hypothesis stays while the current snapshot cannot rule it out: the likelihood ratio
  ``2 (l(h) - l_min)`` of the snapshot ``z`` (``l`` the negative log-likelihood of eq 2-4,
  ``l_min`` its least value over the fix, the estimate and the hypotheses) is below the same
  99.9% point; with a moving emitter it moves with the track's velocity between steps;
* at most :data:`MAX_HYPOTHESES`, the newest.

No hypothesis is needed while the filter is consistent, so the list is empty then and costs the
planner nothing.
"""

from __future__ import annotations

import math

import numpy as np

from .consistency import nees
from .estimators.likelihood import neg_log_likelihood_grid
from .estimators.result import EstimateResult, Status, chi2_999
from .planner.constraints import largest_variance
from .scenario import Scenario
from .tracker import USABLE_STATUS, Tracker

__all__ = ["MAX_HYPOTHESES", "CHI2_2DOF_999", "WINDOW", "window_log_ratio", "update_keep_out"]

#: The most hypotheses kept (the newest); each costs the planner one more distance per waypoint.
MAX_HYPOTHESES = 8
#: 99.9% point of chi-square with 2 dof: the test for "explained by the estimate" and "ruled out".
CHI2_2DOF_999 = chi2_999(2)
#: Snapshots the estimate is tested on against a fix: the fix's own and the WINDOW - 1 before it.
WINDOW = 5


def _unexplained(points: np.ndarray, fix: EstimateResult, tracker: Tracker, recent, scenario, shift) -> np.ndarray:
    """The rows of ``points (K, 2)`` (the fix's roots) that the track's estimate does not explain and the
    ``recent`` snapshots do not rule out against it (module docstring)."""
    track = tracker.track
    if track is None or tracker.estimate is None or points.shape[0] == 0:
        return points[:0]
    S = np.asarray(fix.covariance, dtype=float) + track.position_covariance
    if not (np.isfinite(S).all() and S[0, 0] * S[1, 1] - S[0, 1] * S[1, 0] > 0.0 and S[0, 0] > 0.0):
        return points[:0]
    finite = np.isfinite(points).all(axis=1)
    q = np.array([nees(p - tracker.estimate, S) if ok else np.nan for p, ok in zip(points, finite, strict=True)])
    new = points[finite & (q > CHI2_2DOF_999)]
    estimate = np.asarray(tracker.estimate, dtype=float)
    kept = [window_log_ratio(p, estimate, recent, scenario, shift) <= CHI2_2DOF_999 for p in new]
    return new[np.asarray(kept, dtype=bool)]


def window_log_ratio(
    a: np.ndarray,
    b: np.ndarray,
    history,
    scenario: Scenario,
    shift: np.ndarray | None = None,
) -> float:
    """``2 sum_j (l_j(a_j) - l_j(b_j))`` over earlier snapshots: how much better ``b`` explains them than ``a``.

    Parameters
    ----------
    a, b : ndarray (2,)
        Emitter positions [m] at the current step.
    history : sequence of (z_j (M-1,), sensors_j (M, 2))
        Earlier snapshots, oldest first; the last is one step before the current one.
    shift : ndarray (2,) or None
        Emitter displacement per step [m] (``T v``): snapshot ``j`` steps back is evaluated at
        ``a - j shift`` and ``b - j shift``. None: a static emitter.

    Returns
    -------
    float
        The log-likelihood ratio (``l`` of eq 2-4 per snapshot); 0 for no history, +inf where ``a``
        sits on a sensor of a snapshot.
    """
    total = 0.0
    step = np.zeros(2) if shift is None else np.asarray(shift, dtype=float)
    for lag, (zj, Xj) in enumerate(reversed(list(history)), start=1):
        pa, pb = np.asarray(a, dtype=float) - lag * step, np.asarray(b, dtype=float) - lag * step
        pts = np.stack([pa, pb])
        nll = neg_log_likelihood_grid(zj, Xj, scenario.noise, scenario.ref, pts[:, 0], pts[:, 1])
        total += 2.0 * float(nll[0] - nll[1])
    return total


def _rules_out_track(fix: EstimateResult, sensors: np.ndarray, tracker: Tracker, recent, scenario, shift) -> bool:
    """Whether a usable M >= 4 fix becomes a hypothesis because the ``recent`` snapshots rule out the track
    (module docstring)."""
    track = tracker.track
    if sensors.shape[0] < 4 or fix.status not in USABLE_STATUS or track is None or not len(recent):
        return False
    x, C = np.asarray(fix.position, dtype=float), np.asarray(fix.covariance, dtype=float)
    cfg = scenario.planner
    finite = all(map(math.isfinite, x.tolist())) and all(map(math.isfinite, C.ravel().tolist()))
    if not (finite and largest_variance(C) < cfg.R_l * cfg.R_l):
        return False
    estimate = np.asarray(tracker.estimate, dtype=float)
    d2, q = nees(estimate - x, C), nees(x - estimate, track.position_covariance)
    if not (math.isfinite(d2) and math.isfinite(q)):  # a singular covariance: no region to test against
        return False
    if not d2 > CHI2_2DOF_999:  # the estimate inside the fix's own region
        return False
    if not q > cfg.range_sigma**2:  # the fix inside the track's region
        return False
    edge = estimate + (x - estimate) * (cfg.range_sigma / np.sqrt(q))  # region edge towards the fix
    return window_log_ratio(edge, x, recent, scenario, shift) > CHI2_2DOF_999


def update_keep_out(
    previous: np.ndarray,
    fix: EstimateResult,
    z: np.ndarray,
    sensors: np.ndarray,
    tracker: Tracker,
    scenario: Scenario,
    history=(),
    shift: np.ndarray | None = None,
) -> np.ndarray:
    """The hypotheses ``(K, 2)`` [m] after step k (module docstring).

    Parameters
    ----------
    previous : ndarray (K0, 2)
        The hypotheses after step k-1, already moved to step k.
    fix : EstimateResult
        Step k's fix.
    z : ndarray (M-1,)
        Step k's TDOA snapshot, taken at ``sensors (M, 2)``.
    tracker : Tracker
        The tracker after step k's update (its estimate is what the planner keeps R_l of).
    scenario : Scenario
        Noise model and reference sensor of the snapshot.
    history : sequence of (z_j, sensors_j)
        The snapshots of the steps before k, oldest first (the last :data:`WINDOW` - 1 are used).
    shift : ndarray (2,) or None
        The track's emitter displacement per step ``T v`` [m] (None: static).
    """
    recent = list(history)[-(WINDOW - 1) :]
    if fix.status is Status.AMBIGUOUS:
        roots = np.asarray(fix.candidates, dtype=float).reshape(-1, 2)
        pts = np.concatenate([previous, _unexplained(roots, fix, tracker, recent, scenario, shift)])
    else:
        pts = previous
    if _rules_out_track(fix, sensors, tracker, recent, scenario, shift):
        pts = np.concatenate([pts, np.asarray(fix.position, dtype=float)[None]])
    if pts.shape[0] == 0:
        return pts
    ref_pts = [pts]
    if tracker.estimate is not None:
        ref_pts.append(np.asarray(tracker.estimate, dtype=float)[None])
    if np.isfinite(fix.position).all():
        ref_pts.append(np.asarray(fix.position, dtype=float)[None])
    ref_pts = np.concatenate(ref_pts)
    nll = neg_log_likelihood_grid(z, sensors, scenario.noise, scenario.ref, ref_pts[:, 0], ref_pts[:, 1])
    l_min = float(nll.min())
    keep = pts[2.0 * (nll[: pts.shape[0]] - l_min) <= CHI2_2DOF_999]
    return keep[-MAX_HYPOTHESES:]
