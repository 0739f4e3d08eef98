"""The paper preset and the horizon planner choose bit-identical headings on the 450 pinned benchmark states.

The states and the expected headings are ``tests/data/planner_pin.npz``, written by ``python -m tests.planner_pin``
(see that module) before the planner package was restructured: this test pins the planner's behaviour through
any refactor of its code.
"""

from __future__ import annotations

import numpy as np
import pytest

from tdoa.planner import BarrierPlanner

from .planner_pin import configs, load


@pytest.fixture(scope="module")
def pinned():
    return load()


@pytest.mark.parametrize("name", ["paper", "horizon", "paper_free", "horizon_free"])
def test_headings_are_bit_identical_to_the_pin(pinned, name):
    """Every pinned state gives exactly the stored headings and status."""
    states, d = pinned
    assert len(states) == 450
    planner = BarrierPlanner(configs()[name])
    got = [planner.plan(s) for s in states]
    np.testing.assert_array_equal(np.stack([r.headings for r in got]), d[f"{name}_headings"])
    np.testing.assert_array_equal(np.array([r.status.code for r in got]), d[f"{name}_status"])
