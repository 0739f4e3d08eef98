"""CRLB-driven path planning (paper §4, eq 49-59) and baseline policies."""

from .barrier import BarrierPlanner
from .baselines import GridPlanner, StraightLinePolicy
from .config import CONSTRAINTS, PlannerConfig
from .objective import (
    PlanningState,
    barrier_objective,
    corotation_ok,
    horizon_log_objective,
    horizon_waypoints,
    log_objective,
    margins,
    next_positions,
    range_buffer,
    viability_margin,
)
from .policy import PlanResult, PlanStatus, Policy
from .trajectory import TrajectoryPlanner, TrajectorySettings

__all__ = [
    "CONSTRAINTS",
    "BarrierPlanner",
    "GridPlanner",
    "PlanResult",
    "PlanStatus",
    "PlannerConfig",
    "PlanningState",
    "Policy",
    "StraightLinePolicy",
    "TrajectoryPlanner",
    "TrajectorySettings",
    "barrier_objective",
    "corotation_ok",
    "horizon_log_objective",
    "horizon_waypoints",
    "log_objective",
    "margins",
    "next_positions",
    "range_buffer",
    "viability_margin",
]
