"""§5.1, Fig 4: the angle rule. Constant noise, turn-rate constraint only; planned vs straight-line.

With constant range noise the CRLB depends on the bearings alone (Theorem 3), so the
planned swarm should spread in angle around the emitter towards a uniform angular array,
while the straight-line baseline flies at the emitter in a tight cluster.

Writes ``OUT/angle_rule/``: ``results.parquet``, ``config.json``, ``manifest.json`` and
``angle_rule.rrd``.
"""

from __future__ import annotations

import dataclasses
import sys
from collections.abc import Sequence

from tdoa.noise import ConstantNoise
from tdoa.planner import PlannerConfig
from tdoa.scenario import Scenario, paper_scenario

from ._cli import Arm, study_main

STUDY = "angle_rule"
POLICIES = ("planned", "straight")
RUNS = 50
STEPS = 150
SIGMA0 = 10.0  # m, constant range noise (§5.1)

DESCRIPTION = """# Angle rule (paper §5.1, Fig 4)

**Setup.** M = 4 UAVs from the paper's Table 1 start, static emitter at the origin,
constant range noise σ = {sigma0:g} m (so the FIM depends on the bearings only),
turn-rate limit u_max only (no range or separation constraints). Policies: the
CRLB-driven planner (`planned`) and the straight-line baseline (`straight`);
{runs} Monte Carlo runs × {steps} steps, seed {seed}.

**What to look at.**
- *map* (north up, one scale for both maps): the representative run (run 0) of each
  policy — UAV waypoints and trails (U0..U3 = the paper's UAV1..UAV4), the true emitter
  (black), the EKF estimate (magenta) and the SDP fix (grey).
- *bearings θ_i*: Fig 4b — under `planned` the bearings of the emitter seen from the UAVs
  spread apart (towards 90° spacing for M = 4, Theorem 3); under `straight` they stay bunched.
- *RMSE over runs*: Fig 4d — planned should fall below straight-line.
- *FIM eigenvalues, tr CRLB, tr P, margins*: the representative run.
"""


def scenario() -> Scenario:
    """§5.1: the Table 1 scenario with constant noise and the turn-rate constraint only (the paper's planner)."""
    base = paper_scenario(noise=ConstantNoise(SIGMA0), preset="paper")
    return dataclasses.replace(base, planner=PlannerConfig.paper(constraints=()))


def arms() -> list[Arm]:
    """Planned and straight-line on the §5.1 scenario."""
    return [Arm("default", scenario(), POLICIES)]


def main(argv: Sequence[str] | None = None) -> int:
    """Run the study (``python -m studies.angle_rule --help``)."""
    return study_main(STUDY, __doc__, arms, DESCRIPTION, runs=RUNS, steps=STEPS, argv=argv, sigma0=SIGMA0)


if __name__ == "__main__":
    sys.exit(main())
