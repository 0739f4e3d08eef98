"""tdoa: TDOA localisation of a radio emitter by a UAV swarm with distance-dependent noise.

Reproduces and extends "Optimal Configuration and Path Planning for UAV Swarms
Using a Novel Localization Approach": the measurement model (eq 1-6), the exact
Fisher information and Cramér-Rao bound (eq 7-14, corrected), the equal-range
closed forms (eq 27-35, corrected; the printed forms in :mod:`tdoa.printed`) and
the posterior bound (eq 43-48); the SDP/closed-form/ML estimators and the EKF
(§3.2); the CRLB-driven path planner and its baselines (§4, eq 49-59); and the
closed-loop simulation with its Monte Carlo runner (§5).
"""

from . import printed
from .equal_range import (
    double_angle_reach,
    eq46_residuals,
    eq48_targets,
    equal_range_eta,
    equal_range_fim,
    equal_range_j1,
    equal_range_j2,
    equal_range_min_crlb_trace,
    equal_range_trace_fim,
    posterior_trace_bound,
)
from .estimators import (
    EKFConfig,
    EstimateResult,
    EstimationError,
    Status,
    TrackState,
    ekf_init,
    ekf_predict,
    ekf_step,
    ekf_update,
    estimator_efficiency,
    localize_closed_form,
    localize_ml,
    localize_sdp,
)
from .fim import SINGULAR_RTOL, crlb, crlb_trace, fim, posterior_covariance
from .geometry import bearings, covariance_ellipse, ranges, uaa, unit_vectors
from .measurement import difference_matrix, simulate_tdoa, tdoa_covariance, tdoa_mean
from .noise import ConstantNoise, DistanceDependentNoise, NoiseModel, paper_noise
from .planner import BarrierPlanner, GridPlanner, PlannerConfig, PlanningState, PlanResult, Policy, StraightLinePolicy
from .printed import (
    printed_eq27_j1,
    printed_eq28_j2,
    printed_eq29_eta,
    printed_eq29_fim,
    printed_eq30_bound,
    printed_eq35_trace_fim,
    printed_eq46_residuals,
    printed_eq48_targets,
)
from .scenario import Scenario, paper_scenario
from .simulate import Episode, run_episode, run_monte_carlo
from .static_geometry import (
    CrlbMap,
    OptimalGeometry,
    TraceSurface,
    crlb_map,
    numeric_optimum,
    optimal_geometry,
    trace_surface,
)
from .track_bound import TrackModel, efficient_track_errors, track_bound, track_bound_trace

__version__ = "0.1.0"

__all__ = [
    "BarrierPlanner",
    "CrlbMap",
    "OptimalGeometry",
    "TraceSurface",
    "covariance_ellipse",
    "crlb_map",
    "numeric_optimum",
    "optimal_geometry",
    "trace_surface",
    "EKFConfig",
    "Episode",
    "EstimateResult",
    "EstimationError",
    "GridPlanner",
    "PlanResult",
    "PlannerConfig",
    "PlanningState",
    "Policy",
    "Scenario",
    "Status",
    "StraightLinePolicy",
    "TrackState",
    "ekf_init",
    "ekf_predict",
    "ekf_step",
    "ekf_update",
    "estimator_efficiency",
    "localize_closed_form",
    "localize_ml",
    "localize_sdp",
    "paper_scenario",
    "run_episode",
    "run_monte_carlo",
    "SINGULAR_RTOL",
    "TrackModel",
    "efficient_track_errors",
    "track_bound",
    "track_bound_trace",
    "ConstantNoise",
    "DistanceDependentNoise",
    "NoiseModel",
    "bearings",
    "crlb",
    "crlb_trace",
    "difference_matrix",
    "double_angle_reach",
    "eq46_residuals",
    "eq48_targets",
    "equal_range_eta",
    "equal_range_fim",
    "equal_range_j1",
    "equal_range_j2",
    "equal_range_min_crlb_trace",
    "equal_range_trace_fim",
    "fim",
    "paper_noise",
    "posterior_covariance",
    "posterior_trace_bound",
    "printed",
    "printed_eq27_j1",
    "printed_eq28_j2",
    "printed_eq29_eta",
    "printed_eq29_fim",
    "printed_eq30_bound",
    "printed_eq35_trace_fim",
    "printed_eq46_residuals",
    "printed_eq48_targets",
    "ranges",
    "simulate_tdoa",
    "tdoa_covariance",
    "tdoa_mean",
    "uaa",
    "unit_vectors",
]
