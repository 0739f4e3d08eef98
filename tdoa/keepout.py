r"""Keep-out hypotheses: emitter positions the data cannot rule out besides the filter's estimate.

The planner keeps R_l (eq 54, widened by its robust buffer) of the tracker's estimate. When the
filter has lost the emitter (an estimate kilometres off with a small covariance, a wrong root of an
exactly determined M = 3 fix, a gate that rejects the correct fixes), the estimate's buffer says
nothing about where the emitter is, and the swarm can fly into R_l of the true emitter while it
keeps R_l of the estimate. The fixes say where the data put the emitter, so the loop keeps, besides
the estimate, a short list of *hypotheses* (:attr:`~tdoa.planner.PlanningState.keep_out`):

* a root of an AMBIGUOUS fix (``fix.candidates``: the two roots of an exactly determined M = 3
  fix, which fit the data equally, so no residual test can choose) becomes a hypothesis when the
  estimate does not explain it: its squared Mahalanobis distance from the estimate under
  ``C_fix + P`` (the fix's covariance, the track's) exceeds the 99.9% point of chi-square with 2 dof.
  An unambiguous fix adds none: the gate and the restart rule deal with it, and as a hypothesis
  it would put the planner into recovery on fixes the filter is right to reject;
* a hypothesis stays while the current snapshot cannot rule it out: the likelihood ratio
  ``2 (l(h) - l_min)`` of the snapshot ``z`` (``l`` the negative log-likelihood of eq 2-4,
  ``l_min`` its least value over the fix, the estimate and the hypotheses) is below the same
  99.9% point; with a moving emitter it moves with the track's velocity between steps;
* at most :data:`MAX_HYPOTHESES`, the newest.

No hypothesis is needed while the filter is consistent, so the list is empty then and costs the
planner nothing.
"""

from __future__ import annotations

import numpy as np

from .estimators.likelihood import neg_log_likelihood_grid
from .estimators.result import EstimateResult, Status, chi2_999
from .scenario import Scenario
from .tracker import Tracker

__all__ = ["MAX_HYPOTHESES", "CHI2_2DOF_999", "update_keep_out"]

#: The most hypotheses kept (the newest); each costs the planner one more distance per waypoint.
MAX_HYPOTHESES = 8
#: 99.9% point of chi-square with 2 dof: the test for "explained by the estimate" and "ruled out".
CHI2_2DOF_999 = chi2_999(2)


def _unexplained(points: np.ndarray, fix: EstimateResult, tracker: Tracker) -> np.ndarray:
    """The rows of ``points (K, 2)`` (the fix's roots) that the track's estimate does not explain (module docstring)."""
    track = tracker.track
    if track is None or tracker.estimate is None or points.shape[0] == 0:
        return points[:0]
    S = np.asarray(fix.covariance, dtype=float) + track.position_covariance
    det = S[0, 0] * S[1, 1] - S[0, 1] * S[1, 0]
    if not (np.isfinite(S).all() and det > 0.0 and S[0, 0] > 0.0):
        return points[:0]
    d = points - tracker.estimate
    q = (S[1, 1] * d[:, 0] ** 2 - (S[0, 1] + S[1, 0]) * d[:, 0] * d[:, 1] + S[0, 0] * d[:, 1] ** 2) / det
    return points[np.isfinite(points).all(axis=1) & (q > CHI2_2DOF_999)]


def update_keep_out(
    previous: np.ndarray,
    fix: EstimateResult,
    z: np.ndarray,
    sensors: np.ndarray,
    tracker: Tracker,
    scenario: Scenario,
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
    """
    if fix.status is Status.AMBIGUOUS:
        roots = np.asarray(fix.candidates, dtype=float).reshape(-1, 2)
        pts = np.concatenate([previous, _unexplained(roots, fix, tracker)])
    else:
        pts = previous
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
