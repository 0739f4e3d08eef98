"""§5.4, Fig 7: a moving emitter. Constant velocity from x_t(1) = [0, 50/√2, 0, 50/√2] (eq 60-61).

The emitter flies north-east at 50 m/s; the EKF runs the constant-velocity model (4 states,
white-noise acceleration Q, :class:`tdoa.estimators.ekf.EKFConfig`); the constraints are
those of §5.2, taken to the estimate. Policies: the paper's CRLB-driven planner (posterior objective
with the CV prediction, SDP fixes), the straight-line baseline, and this suite's default method (``suite``:
the trajectory planner, which predicts the emitter along its plan from the filter's velocity, with
global-ML acquisition; no far-field transit, which for a moving emitter arrives too late), on common random
numbers.

Writes ``OUT/dynamic_emitter/``: ``results.parquet``, ``config.json``, ``manifest.json`` and
``dynamic_emitter.rrd``.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

from tdoa.scenario import Scenario, paper_scenario

from ._cli import Arm, study_main

STUDY = "dynamic_emitter"
POLICIES = ("planned", "straight", "suite")
RUNS = 50
STEPS = 150

DESCRIPTION = """# Dynamic emitter (paper §5.4, Fig 7)

**Setup.** M = 4 UAVs from the Table 1 start; the emitter starts at the origin and flies
at 50 m/s on a straight line heading 45° (x_t(1) = [0, 50/√2, 0, 50/√2], eq 60-61);
distance-dependent noise and every constraint as in §5.2; constant-velocity EKF.
Policies: `planned` (the paper's), `straight`, and `suite` (this suite's default method: the
trajectory planner predicting the emitter from the filter's velocity); {runs} Monte Carlo runs ×
{steps} steps, seed {seed}.

**What to look at.**
- *map* (north up): Fig 7a — the emitter's track (black trail) with the grey circle R_l
  around it, and the swarm (U0..U3) following it; the EKF estimate (magenta) with its 95%
  covariance ellipse.
- *RMSE over runs*: Fig 7b — the paper: planned tracking stays "high and stable" compared
  with straight-line paths. In each policy's paler colour, √(mean tr B_k): the track bound of a
  uniformly moving emitter with unknown velocity (none at step 1, one snapshot says nothing of it).
"""


def scenario() -> Scenario:
    """§5.4: the Table 1 scenario with the constant-velocity emitter and EKF, the paper's planner."""
    return paper_scenario(emitter="cv", preset="paper")


def arms() -> list[Arm]:
    """Planned and straight-line on the §5.4 scenario, and this suite's default method (suite)."""
    suite = paper_scenario(emitter="cv")
    return [
        Arm("default", scenario(), ("planned", "straight")),
        Arm("suite", suite, ("planned",), rename={"planned": "suite"}),
    ]


def main(argv: Sequence[str] | None = None) -> int:
    """Run the study (``python -m studies.dynamic_emitter --help``)."""
    return study_main(STUDY, __doc__, arms, DESCRIPTION, runs=RUNS, steps=STEPS, argv=argv)


if __name__ == "__main__":
    sys.exit(main())
