r"""The planning objective, eq (51): ``ln f`` of a batch of candidate plans, a pure function of their waypoints.

At the emitter *estimate*, over the sampled waypoints of the horizon (:mod:`~tdoa.planner.horizon`;
H = 1 is the paper's next waypoint), with ``J_h`` the FIM (J1 + J2, or J1 alone) of the swarm at
sampled step h and weights ``w_h`` the steps each sample stands for:

* ``objective="posterior"`` (the paper): ``f = tr (sum_h w_h J_h)^-1`` for ``k <= crlb_steps``, else
  ``f = tr (P_pred^-1 + sum_h w_h J_h)^-1`` (eq 43);
* ``objective="crlb"``: ``f = tr (sum_h w_h J_h / sum_h w_h)^-1`` at every step, the bound of the
  geometry itself (the posterior trusts an EKF covariance that is often far too small while the
  track is wrong, and once P is small it is nearly flat in the geometry).

The planner minimises ``ln f``: f spans 5-9 decades along an episode. ``ln f = +inf`` where J is singular.
"""

from __future__ import annotations

import numpy as np

from ..fim import fim_batched, fim_units, unit_arrays
from .config import PlannerConfig
from .horizon import horizon_emitter, horizon_schedule
from .policy import PlanningState

__all__ = [
    "horizon_units",
    "log_objective_from_fim",
    "log_objective_from_units",
    "horizon_log_objective",
    "log_objective",
]


def horizon_units(Z: np.ndarray, state: PlanningState, config: PlannerConfig):
    """``(u_x, u_y, w, c or None)`` of :func:`~tdoa.fim.unit_arrays` (sensor axis first) at waypoints ``Z``
    relative to the emitter (``x + i y``, e.g. :func:`~tdoa.planner.horizon.horizon_relative`)."""
    dx = np.ascontiguousarray(Z.real)
    dy = np.ascontiguousarray(Z.imag)
    r = dx * dx
    r += dy * dy
    np.sqrt(r, out=r)
    return unit_arrays(dx, dy, r, state.noise, config.variance_term)


def log_objective_from_fim(J11, J12, J22, state: PlanningState, config: PlannerConfig) -> np.ndarray:
    """``ln f`` (...) from the FIM components ``(..., n)`` at the n sampled horizon steps."""
    n = J11.shape[-1]
    posterior = config.objective == "posterior"
    if n > 1:  # information summed over the steps the samples stand for
        w = horizon_schedule(state, config)[1]
        if not posterior:  # the mean over the horizon
            w = w / w.sum()
        J11, J12, J22 = J11 @ w, J12 @ w, J22 @ w
    else:
        J11, J12, J22 = J11[..., 0], J12[..., 0], J22[..., 0]
    if posterior and state.P_pred is not None and state.k > config.crlb_steps:
        P = state.P_pred
        det_p = P[0, 0] * P[1, 1] - P[0, 1] ** 2
        J11 = J11 + P[1, 1] / det_p
        J22 = J22 + P[0, 0] / det_p
        J12 = J12 - P[0, 1] / det_p
    det = J11 * J22 - J12 * J12
    tr = J11 + J22
    regular = det > 1e-13 * (tr * tr)  # (tr/det is then positive)
    out = np.divide(tr, det, out=np.full(det.shape, np.inf), where=regular)
    return np.log(out, out=out)


def log_objective_from_units(units, state: PlanningState, config: PlannerConfig) -> np.ndarray:
    """``ln f`` (N,) from the unit arrays ``(u_x, u_y, w[, c])``, each ``(M, N, n)``, of :func:`horizon_units`."""
    J11, J12, J22 = fim_units(units[0], units[1], units[2], units[3] if len(units) == 4 else None)
    return log_objective_from_fim(J11, J12, J22, state, config)


def horizon_log_objective(W: np.ndarray, state: PlanningState, config: PlannerConfig) -> np.ndarray:
    """``ln f`` (...) for horizon waypoints ``W (..., n, M, 2)`` [m] (the ground frame) at the sampled steps."""
    emitter = horizon_emitter(state, config) if W.shape[-3] > 1 else state.estimate
    J11, J12, J22 = fim_batched(W, emitter, state.noise, config.variance_term, strict=False)
    return log_objective_from_fim(J11, J12, J22, state, config)


def log_objective(X: np.ndarray, state: PlanningState, config: PlannerConfig) -> np.ndarray:
    """``ln f`` (...) for next waypoints ``X (..., M, 2)`` alone (H = 1, the paper's objective)."""
    return horizon_log_objective(X[..., None, :, :], state, config)
