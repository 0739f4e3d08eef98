"""§5.2, Fig 5: the distance rule with the angle rule. Distance-dependent noise, all constraints.

Range noise grows with the UAV-emitter distance (eq 5-6), so the planner trades angular
spread (Theorem 3) against closing in (Theorem 2, true for J1), inside the range,
communication and collision limits of eq (53)-(56). Six policies on common random
numbers: the paper's method, the one-step CRLB-driven planner with the objective J1 + J2 and SDP fixes
(``planned``); the same planner with the J1-only objective (``planned_j1``: the ablation; J2 is the
range information carried by the noise level, docs/math.md); the straight-line baseline
(``straight``); this suite's default method (``suite``, ``paper_scenario()``: the far-field fan transit of
:mod:`tdoa.planner.transit`, which spreads the swarm across the bearing until the range is resolved, then the
multi-step trajectory planner of :class:`tdoa.planner.TrajectoryPlanner`; global-ML acquisition and the
filter of the default scenario), which reaches the physical limit (a UAA on R_l); the same method without the
transit (``no_fan``: ``PlannerConfig(transit=None)``, the trajectory planner from the first step); and the
20-step horizon barrier planner with the same estimation and transit (``horizon``: ``strategy="barrier"``),
the one-heading-per-UAV look-ahead that cannot plan arrival phases.

Writes ``OUT/distance_rule/``: ``results.parquet``, ``config.json``, ``manifest.json`` and
``distance_rule.rrd``.
"""

from __future__ import annotations

import dataclasses
import sys
from collections.abc import Sequence

from tdoa.planner import PlannerConfig
from tdoa.scenario import Scenario, paper_scenario, replace_planner

from ._cli import Arm, study_main

STUDY = "distance_rule"
POLICIES = ("planned", "straight", "planned_j1", "suite", "horizon", "no_fan")
RUNS = 50
STEPS = 150

DESCRIPTION = """# Distance rule and angle rule (paper §5.2, Fig 5)

**Setup.** M = 4 UAVs from the paper's Table 1 start, static emitter at the origin,
distance-dependent range noise (σ0 = 10 m at r ≤ r0 = 1 km, SNR0 = 30 dB, eq 6), every
constraint of eq (52)-(56) (u_max 15°/step, R_l = 1 km, R_h = 30 km, c_l = 200 m,
c_h = 15 km). Policies on common random numbers: `planned` (objective J1 + J2, the paper),
`planned_j1` (objective J1 only: the ablation), `straight` (pursuit, then loiter on R_l),
`suite` (this suite's default method: the far-field fan transit, in which the two outer UAVs fly 40° either
side of the estimated bearing until the range is resolved, then the multi-step trajectory planner to a UAA on
R_l; global-ML acquisition), `no_fan` (the suite's method without the transit: the trajectory planner from the
first step), `horizon` (the 20-step horizon barrier planner behind the same transit, with the suite's
estimation);
{runs} Monte Carlo runs × {steps} steps, seed {seed}.

**What to look at.**
- *map* (north up, one scale for all): run 0 of each policy — UAV trails (U0..U3 =
  the paper's UAV1..UAV4), the true emitter (black) inside the grey circle R_l, the EKF
  estimate (magenta) with its 95% covariance ellipse, the SDP fix (grey). The paper: UAVs
  first spread in angle, then close in; UAV1 starts to orbit the emitter on R_l at about t = 63 s.
- *bearings θ_i*: Fig 5b.
- *RMSE over runs* (log10 and linear tabs): Fig 5c — planned below straight-line; the
  ablation shows what the J2 term of the objective does to the path and the error. Beside each
  policy's RMSE, in its paler colour, √(mean tr B_k): the track bound, the Cramér–Rao bound
  from every snapshot so far along the run's path (the suite's filter follows it from the far field).
- *margins*: g1..g4 of eq (53)-(56) against the estimate; negative means violated.
"""


def scenario() -> Scenario:
    """§5.2: the Table 1 scenario (distance-dependent noise, all constraints) with the paper's planner."""
    return paper_scenario(preset="paper")


def arms() -> list[Arm]:
    """The paper's planner (planned, straight), its J1-only ablation (planned_j1), this suite's default
    method (suite: the far-field fan, then the trajectory planner), the same without the fan (no_fan) and the
    horizon barrier planner behind the fan on the suite's estimation (horizon)."""
    base = scenario()
    j1 = dataclasses.replace(base, planner=PlannerConfig.paper(variance_term=False))
    suite = paper_scenario()
    no_fan = replace_planner(suite, transit=None)
    horizon = replace_planner(suite, strategy="barrier")
    return [
        Arm("default", base, ("planned", "straight")),
        Arm("j1_objective", j1, ("planned",), rename={"planned": "planned_j1"}),
        Arm("suite", suite, ("planned",), rename={"planned": "suite"}),
        Arm("horizon_planner", horizon, ("planned",), rename={"planned": "horizon"}),
        Arm("no_transit", no_fan, ("planned",), rename={"planned": "no_fan"}),
    ]


def main(argv: Sequence[str] | None = None) -> int:
    """Run the study (``python -m studies.distance_rule --help``)."""
    return study_main(STUDY, __doc__, arms, DESCRIPTION, runs=RUNS, steps=STEPS, argv=argv)


if __name__ == "__main__":
    sys.exit(main())
