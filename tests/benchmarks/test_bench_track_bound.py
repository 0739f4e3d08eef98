"""Track-bound cost per recorded episode (run with `nox -s bench`; skipped in the normal test run).

``tdoa.simulate.episode_frame`` computes the frame column ``crlb_trace_track`` once per episode: the snapshot
FIMs of the 150 recorded geometries and the information sum (static) or recursion (constant velocity). The
benchmark records its cost next to a correctness check (the static bound against explicit inverses).
"""

from __future__ import annotations

import numpy as np
import pytest

from tdoa import fim
from tdoa.scenario import paper_scenario
from tdoa.track_bound import scenario_track_bound

RNG = np.random.default_rng(0)
SENSORS = RNG.uniform(-9000.0, 9000.0, (150, 4, 2))
TRUTH = RNG.uniform(-500.0, 500.0, (150, 2))


@pytest.mark.parametrize("emitter", ["static", "cv"])
def test_episode_track_bound(benchmark, emitter):
    """scenario_track_bound over one 150-step episode, M = 4."""
    sc = paper_scenario(emitter=emitter)
    scenario_track_bound(sc, SENSORS, TRUTH)  # warm-up
    out = benchmark(scenario_track_bound, sc, SENSORS, TRUTH)
    assert out.shape == (150,) and np.isfinite(out[1:]).all()
    if emitter == "static":
        C = np.cumsum(fim(SENSORS, TRUTH, sc.noise), axis=0)
        expected = np.trace(np.linalg.inv(C), axis1=1, axis2=2)
        assert np.abs(out / expected - 1).max() <= 1e-9
    benchmark.extra_info.update({"steps": 150, "median_s": benchmark.stats.stats.median})
