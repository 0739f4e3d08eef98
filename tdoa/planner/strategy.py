"""Which planner a configuration selects: ``config.search.strategy`` names a Policy class.

Each entry of :data:`PLANNERS` builds a :class:`~tdoa.planner.policy.Policy` from a
:class:`~tdoa.planner.config.PlannerConfig`; a new strategy adds its name to
``config.STRATEGIES`` and a builder here. ``config.transit`` puts the far-field transit
(:mod:`~tdoa.planner.transit`) in front of it.
"""

from __future__ import annotations

from collections.abc import Callable

from .barrier import BarrierPlanner
from .baselines import GridPlanner
from .config import STRATEGIES, PlannerConfig
from .policy import Policy
from .trajectory import TrajectoryPlanner
from .transit import FanTransit

__all__ = ["PLANNERS", "make_planner"]

#: Builder of each strategy's planner from the configuration.
PLANNERS: dict[str, Callable[[PlannerConfig], Policy]] = {
    "trajectory": TrajectoryPlanner,
    "barrier": BarrierPlanner,
    "grid": GridPlanner,
}
assert set(PLANNERS) == set(STRATEGIES)


def make_planner(config: PlannerConfig | None = None) -> Policy:
    """The planner ``config.strategy`` names, built from ``config`` (default: ``PlannerConfig()``), behind the
    far-field transit when ``config.transit`` names one."""
    config = PlannerConfig() if config is None else config
    planner = PLANNERS[config.strategy](config)
    return FanTransit(config, planner) if config.transit == "fan" else planner
