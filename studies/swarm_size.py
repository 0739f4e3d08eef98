"""§5.3, Fig 6: the number of UAVs, M = 3, 4, 5, on the §5.2 scenario (distance-dependent noise, all constraints).

The paper gives initial positions for M = 4 only. This suite's choice
(:func:`tdoa.scenario.initial_positions`): M = 3 keeps UAV1-UAV3 of the paper's 400 m
square, M = 5 adds a fifth UAV at the square's centre (283 m from each corner, above
c_l = 200 m). Every M runs the paper's planner (``planned``), the straight-line baseline on the paper's
estimation (``straight``) and this suite's default method (``suite``: the far-field fan transit, then the
trajectory planner, with global-ML acquisition) on the same seeds (common random numbers).

Writes ``OUT/swarm_size/``: ``results.parquet`` (the ``M`` column tells the swarm sizes
apart; series are named ``planned_M3``, ``straight_M3``, ``suite_M3`` ... in the recording), ``config.json``,
``manifest.json`` and ``swarm_size.rrd``.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

from tdoa.scenario import paper_scenario

from ._cli import Arm, study_main

STUDY = "swarm_size"
SIZES = (3, 4, 5)
POLICIES = ("planned", "straight", "suite")
RUNS = 50
STEPS = 150

DESCRIPTION = """# Swarm size M = 3, 4, 5 (paper §5.3, Fig 6)

**Setup.** The §5.2 scenario (distance-dependent noise σ0 = 10 m at r ≤ 1 km, all
constraints, static emitter at the origin) for M = 3, 4, 5 UAVs. Start layouts: the
paper's 400 m square for M = 4; its first three corners for M = 3; the square plus its
centre for M = 5 (this suite's choice; the paper gives only M = 4). Policies: the paper's
one-step CRLB-driven planner (`planned`), the straight-line baseline (`straight`: pursuit, then loiter
on R_l, with the paper's estimation) and this suite's default method (`suite`: the far-field fan
transit, in which the two outer UAVs fly 40° either side of the estimated bearing until the range is resolved,
then the multi-step trajectory planner); {runs} Monte Carlo runs × {steps} steps, seed {seed}, the same seeds
for every M.

**What to look at.**
- *RMSE over runs*: Fig 6 — the paper: "as M becomes larger, a lower and more stable
  RMSE is obtained".
- *map* (north up, one scale): run 0 for each M — UAV trails (U0, U1, ...), the emitter
  (black) inside the grey circle R_l; the bearings spread towards 120°, 90°, 72° spacing (UAA).
- *tr CRLB*: at the true emitter; the floor is the UAA on R_l = 1 km, 400/M m² at σ0 = 10 m.
"""


def arms() -> list[Arm]:
    """Per swarm size: the paper's planner and the straight line, and this suite's default method saved as ``suite``."""
    paper = [Arm(f"M{m}", paper_scenario(m, preset="paper"), ("planned", "straight")) for m in SIZES]
    suite = [Arm(f"M{m}_suite", paper_scenario(m), ("planned",), rename={"planned": "suite"}) for m in SIZES]
    return paper + suite


def main(argv: Sequence[str] | None = None) -> int:
    """Run the study (``python -m studies.swarm_size --help``)."""
    return study_main(STUDY, __doc__, arms, DESCRIPTION, runs=RUNS, steps=STEPS, argv=argv)


if __name__ == "__main__":
    sys.exit(main())
