"""The paper's studies: one thin script per study, each runnable as ``python -m studies.<name>``.

No maths here: a study picks a scenario, policies and defaults from :mod:`tdoa`, and
:mod:`studies._cli` runs it, saves the results and writes the Rerun recording.
:data:`STUDIES` is the one registry (``tdoa study NAME``, ``tdoa reproduce``, the tests).
"""

from __future__ import annotations

import importlib
from types import ModuleType

#: Studies whose headline claims the report judges at several seeds: ``tdoa reproduce`` also runs them at
#: the next two seeds into ``OUT/seeds/<seed>/`` (the report reads those as replicas).
REPLICATED = ("distance_rule",)

#: Study name -> (paper section, one-line summary), in the order ``tdoa reproduce`` runs them.
STUDIES: dict[str, tuple[str, str]] = {
    "static_geometry": ("§3, Figs 1-2", "Tr J surface for M = 3, optimal geometries M = 3/4/5, tr CRLB heat maps"),
    "estimator_efficiency": ("§3.2", "SDP, closed form and ML against the CRLB over sigma0"),
    "angle_rule": ("§5.1, Fig 4", "constant noise, turn-rate limit only: planned vs straight-line"),
    "distance_rule": ("§5.2, Fig 5", "all constraints: the paper's method, its J1 ablation, the suite's"),
    "swarm_size": ("§5.3, Fig 6", "M = 3, 4, 5 UAVs: the paper's planner and the suite's"),
    "dynamic_emitter": ("§5.4, Fig 7", "constant-velocity emitter"),
}


def viewer_problem(env=None) -> str | None:
    """Why no native Rerun viewer can be spawned here, or None (:func:`studies._cli.viewer_problem`).

    Imported lazily: the study machinery (and rerun) loads only when a command needs it.
    """
    from ._cli import viewer_problem as problem

    return problem(env)


def open_hint(rrd) -> str:
    """One line saying how to open the recording ``rrd`` (:func:`studies._cli.open_hint`)."""
    from ._cli import open_hint as hint

    return hint(rrd)


def load(name: str) -> ModuleType:
    """The module of study ``name`` (its ``main(argv)`` runs it)."""
    if name not in STUDIES:
        raise ValueError(f"study must be one of {list(STUDIES)}; got {name!r}")
    return importlib.import_module(f"studies.{name}")
