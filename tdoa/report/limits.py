"""Physical limits of a saved closed-loop study, recomputed from its ``config.json`` scenario.

Two numbers bound what any planner can reach in the §5.2 scenario: the tr CRLB of a uniform
angular array (UAA) of the M UAVs on the lower range limit R_l (Theorem 3 with the range
constraint active; with the study's noise model), and the formation-time bound
(:func:`tdoa.planner.formation_time`): the fewest steps after the start in which every UAV can
reach its slot of such a UAA at speed v0 under the turn limit u_max. The closed loop's first row
(k = 1) is the start, so a UAA can first exist at step k = 1 + steps.
"""

from __future__ import annotations

import numpy as np

from ..fim import crlb_trace
from ..geometry import uaa
from ..planner import formation_time
from ..scenario import Scenario, scenario_from_dict
from .data import StudyData

__all__ = ["formation_step", "policy_scenario", "uaa_limit"]


def policy_scenario(sd: StudyData, policy: str = "suite", M: int | None = None) -> Scenario:
    """The first scenario with a noise model that ``policy`` ran on (config.json's policy table; else any),
    of ``M`` UAVs if given."""
    ran_on = (sd.config.get("policies") or {}).get(policy, {}).get("scenarios") or list(sd.scenarios)
    for label in ran_on:
        d = sd.scenarios.get(label, {})
        if isinstance(d.get("noise"), dict) and (M is None or len(d.get("uav_start", ())) == M):
            return scenario_from_dict(d)
    raise ValueError(f"no scenario with a noise model for policy {policy!r}" + (f" and M = {M}" if M else ""))


def uaa_limit(sd: StudyData, policy: str = "suite", M: int | None = None) -> float:
    """tr CRLB [m²] of a UAA of M sensors on R_l, for the scenario ``policy`` ran on (of ``M`` UAVs if given)."""
    scen = policy_scenario(sd, policy, M)
    return float(crlb_trace(uaa(scen.M, scen.planner.R_l), np.zeros(2), scen.noise))


def formation_step(sd: StudyData, policy: str = "suite") -> int:
    """First step k at which a UAA on R_l can exist: 1 + formation_time(start, heading_start, emitter).steps.

    The emitter is taken at its start position (the bound is defined for a static emitter).
    """
    scen = policy_scenario(sd, policy)
    headings = np.full(scen.M, float(scen.heading_start))
    emitter = np.array([scen.emitter_start[0], scen.emitter_start[2]])
    return 1 + int(formation_time(scen.start_positions, headings, emitter, scen.planner).steps)
