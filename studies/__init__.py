"""The paper's studies: one thin script per study, each runnable as ``python -m studies.<name>``.

No maths here: a study picks a scenario, policies and defaults from :mod:`tdoa`, and
:mod:`studies._cli` runs it, saves the results and writes the Rerun recording.
:data:`STUDIES` is the one registry (``tdoa study NAME``, ``tdoa reproduce``, the tests).
"""

from __future__ import annotations

import importlib
from types import ModuleType

#: Study name -> (paper section, one-line summary), in the order ``tdoa reproduce`` runs them.
STUDIES: dict[str, tuple[str, str]] = {
    "static_geometry": ("§3, Figs 1-2", "Tr J surface for M = 3, optimal geometries M = 3/4/5, tr CRLB heat maps"),
    "estimator_efficiency": ("§3.2", "SDP, closed form and ML against the CRLB over sigma0"),
    "angle_rule": ("§5.1, Fig 4", "constant noise, turn-rate limit only: planned vs straight-line"),
    "distance_rule": ("§5.2, Fig 5", "distance-dependent noise, all constraints; J1 + J2 vs J1-only objective"),
    "swarm_size": ("§5.3, Fig 6", "M = 3, 4, 5 UAVs"),
    "dynamic_emitter": ("§5.4, Fig 7", "constant-velocity emitter"),
}


def load(name: str) -> ModuleType:
    """The module of study ``name`` (its ``main(argv)`` runs it)."""
    if name not in STUDIES:
        raise ValueError(f"study must be one of {list(STUDIES)}; got {name!r}")
    return importlib.import_module(f"studies.{name}")
