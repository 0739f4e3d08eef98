"""CRLB-driven path planning (paper §4, eq 49-59) and baseline policies.

Modules by role: :mod:`.config` (settings by kind, the ``paper()`` preset), :mod:`.policy` (planning
state, result, the Policy protocol), :mod:`.horizon` (the waypoints a plan is scored on),
:mod:`.objective` (eq 51), :mod:`.constraints` (eq 53-59 and the walls), :mod:`.scoring` (batches of
candidates at one state), :mod:`.search` (grid, recovery, coordinate refinement, polish),
:mod:`.barrier` and :mod:`.baselines` (the policies), :mod:`.transit` (the far-field fan in front of a
planner), :mod:`.strategy` (the planner a config selects), :mod:`.formation` (the formation-time bound).
"""

from .barrier import BarrierPlanner
from .baselines import GridPlanner, StraightLinePolicy
from .config import CONSTRAINTS, STRATEGIES, TRANSITS, PlannerConfig, Platform, Safety, Scoring, Search, Transit
from .constraints import corotation_ok, margins, range_buffer, viability_margin
from .formation import FormationBound, formation_time
from .horizon import horizon_waypoints, next_positions
from .objective import horizon_log_objective, log_objective
from .policy import PlanningState, PlanResult, PlanStatus, Policy
from .scoring import barrier_objective
from .strategy import make_planner
from .trajectory import TrajectoryPlanner, TrajectorySettings
from .transit import FanTransit

__all__ = [
    "CONSTRAINTS",
    "STRATEGIES",
    "TRANSITS",
    "BarrierPlanner",
    "FanTransit",
    "FormationBound",
    "GridPlanner",
    "PlanResult",
    "PlanStatus",
    "PlannerConfig",
    "Platform",
    "PlanningState",
    "Policy",
    "Safety",
    "Scoring",
    "Search",
    "StraightLinePolicy",
    "TrajectoryPlanner",
    "TrajectorySettings",
    "Transit",
    "barrier_objective",
    "corotation_ok",
    "formation_time",
    "horizon_log_objective",
    "horizon_waypoints",
    "log_objective",
    "make_planner",
    "margins",
    "next_positions",
    "range_buffer",
    "viability_margin",
]
