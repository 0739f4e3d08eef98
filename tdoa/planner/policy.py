"""The planning state a policy sees, the Policy protocol, and the result every policy returns."""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from ..noise import NoiseModel

__all__ = ["PlanningState", "PlanStatus", "PlanResult", "Policy"]


@dataclass(frozen=True)
class PlanningState:
    """What a policy knows at step k when it picks the headings for step k -> k+1.

    Attributes
    ----------
    k : int
        Time step (1-based, as in the paper).
    positions : ndarray (M, 2)
        Current waypoints x_i(k) [m].
    headings : ndarray (M,)
        Headings u_i(k-1) flown into the current waypoints [rad].
    estimate : ndarray (2,)
        Current emitter position estimate x_hat_t(k) [m].
    P_pred : ndarray (2, 2) or None
        Predicted position covariance P_{k+1|k} (posterior objective, robust margins; None: unknown).
    noise : NoiseModel
        The range-noise model the planner assumes.
    velocity : ndarray (2,) or None
        Emitter velocity estimate [m/s] (constant-velocity track); the planning horizon then
        moves the emitter along it. None (the default): a static emitter at the estimate.
    velocity_covariance : ndarray (2, 2) or None
        Covariance of ``velocity`` [m^2/s^2] (the track's); a planner that predicts the emitter
        along its horizon hedges with it. None: unknown.
    keep_out : ndarray (K, 2) or None
        Other emitter positions [m] the data cannot rule out (e.g. recent fixes the filter's
        estimate does not explain): a planner that honours them keeps every UAV at least as far
        from each as it keeps from the estimate against eq (54) (they move with the estimate's
        velocity). None (the default): the estimate alone.
    """

    k: int
    positions: np.ndarray
    headings: np.ndarray
    estimate: np.ndarray
    P_pred: np.ndarray | None
    noise: NoiseModel
    velocity: np.ndarray | None = None
    velocity_covariance: np.ndarray | None = None
    keep_out: np.ndarray | None = None


class PlanStatus(enum.Enum):
    """Outcome of one planning step; the value says what happened and what it means."""

    OK = "ok: the headings minimise the barrier objective among the candidates examined"
    RECOVERING = (
        "recovering: no admissible heading set keeps every active constraint; the headings returned "
        "minimise the total normalised violation"
    )
    CLIPPED_INFEASIBLE = (
        "clipped_infeasible: the paper's Step 4 clipped the optimal headings to the turn limit and the "
        "clipped headings violate a constraint; use turn_handling='bounds' to optimise within the limit"
    )
    TRANSIT = (
        "transit: the far-field fan (PlannerConfig.transit) flew these headings; the planner takes over once "
        "the range is resolved"
    )
    REFINEMENT_FAILED = (
        "refinement_failed: the local quasi-Newton refinement did not improve on the initial search; "
        "the best searched candidate is returned"
    )

    @property
    def code(self) -> str:
        """Short name for tables."""
        return self.name.lower()


@dataclass(frozen=True)
class PlanResult:
    """Headings for the next step and how they were found.

    Attributes
    ----------
    headings : ndarray (M,)
        u_i(k) [rad] to fly from x_i(k) to x_i(k+1).
    status : PlanStatus
    log_objective : float
        ln f of eq (51) at the chosen headings (+inf if undefined).
    n_evals : int
        Objective evaluations (candidate geometries) used.
    solve_time_s : float
        Wall time of the planning step.
    """

    headings: np.ndarray
    status: PlanStatus
    log_objective: float
    n_evals: int
    solve_time_s: float


@runtime_checkable
class Policy(Protocol):
    """A rule that maps a planning state to the next headings."""

    name: str

    def plan(self, state: PlanningState) -> PlanResult:
        """Pick the headings u(k) for the step k -> k+1."""
        ...
