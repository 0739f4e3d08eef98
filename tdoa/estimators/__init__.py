"""Emitter estimators: SDP relaxation, closed form (Chan-Ho), global ML and EKF tracking.

Every single-snapshot estimator returns an :class:`EstimateResult` whose ``status``
says whether (and why not) the fix can be used and whose ``covariance`` is the bound it
targets (``bound``: J1 for the mean-only closed form and SDP, J1 + J2 for the ML), with both
bounds attached; ``throw=True`` raises instead.

One call is one straight path: validate (:mod:`~tdoa.estimators.problem`), solve
(``solve_closed_form``, ``solve_sdp``, ``solve_ml``), score and build the result
(:func:`~tdoa.estimators.result.build_result`).
"""

from .closed_form import localize_closed_form
from .efficiency import default_geometries, estimator_efficiency
from .ekf import EKFConfig, EKFStep, TrackState, UpdateStatus, ekf_init, ekf_predict, ekf_step, ekf_update
from .ml import localize_ml
from .result import EstimateResult, EstimationError, Status
from .sdp import localize_sdp

__all__ = [
    "EKFConfig",
    "EKFStep",
    "EstimateResult",
    "EstimationError",
    "Status",
    "TrackState",
    "UpdateStatus",
    "default_geometries",
    "ekf_init",
    "ekf_predict",
    "ekf_step",
    "ekf_update",
    "estimator_efficiency",
    "localize_closed_form",
    "localize_ml",
    "localize_sdp",
]
