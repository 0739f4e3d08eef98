"""The planner pin: the 450 benchmark planning states and the headings the planner chose for them.

``python -m tests.planner_pin`` (from the repository root) regenerates ``tests/data/planner_pin.npz``:
the planning states of three planned episodes of the Table 1 scenario (seeds 0, 1, 2, 150 steps each:
the states ``tests/benchmarks/test_bench_planner.py`` times), and for each the headings and status of
``BarrierPlanner(PlannerConfig.paper())`` and of ``BarrierPlanner(PlannerConfig())`` as the horizon
planner stood when the pin was written, each also with ``constraints=()`` (§5.1). The file was written
by the planner before its restructuring (commit 789406e). ``tests/test_planner_pin.py`` replays the
states and asserts the same headings bit for bit. Regenerate only on purpose: the file pins the planner.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tdoa.noise import DistanceDependentNoise
from tdoa.planner import BarrierPlanner, PlannerConfig, PlanningState

PATH = Path(__file__).parent / "data" / "planner_pin.npz"

#: The horizon planner as the default PlannerConfig() stood when the pin was written (Table 1, H = 20).
HORIZON = dict(
    horizon=20, horizon_stride=2, horizon_max=20, objective="crlb", orbit="ccw", range_sigma=3.0, refine_levels=11
)


def configs() -> dict[str, PlannerConfig]:
    """The pinned planner configurations by name."""
    return {
        "paper": PlannerConfig.paper(),
        "horizon": PlannerConfig(**HORIZON),
        # §5.1: the turn rate alone (no margin, no wall)
        "paper_free": PlannerConfig.paper(constraints=()),
        "horizon_free": PlannerConfig(**HORIZON, constraints=()),
    }


def record_states() -> list[PlanningState]:
    """The planning states of three planned episodes of the Table 1 scenario, as the closed loop passed them."""
    from tdoa.scenario import paper_scenario
    from tdoa.simulate import run_episode

    class Recorder:
        name = "planned"

        def __init__(self, config):
            self.planner, self.log = BarrierPlanner(config), []

        def plan(self, state):
            self.log.append(state)
            return self.planner.plan(state)

    sc = paper_scenario()
    out = []
    for seed in range(3):
        rec = Recorder(sc.planner)
        run_episode(sc, rec, rng=np.random.default_rng(seed))
        out.extend(rec.log)
    return out


def save(states: list[PlanningState], path: Path = PATH) -> None:
    """Write the states and the pinned configurations' headings and statuses."""
    noise = states[0].noise
    assert isinstance(noise, DistanceDependentNoise) and all(s.noise == noise for s in states)
    assert all(s.velocity is None for s in states)
    has_p = np.array([s.P_pred is not None for s in states])
    data = dict(
        k=np.array([s.k for s in states]),
        positions=np.stack([s.positions for s in states]),
        headings=np.stack([s.headings for s in states]),
        estimate=np.stack([s.estimate for s in states]),
        has_P=has_p,
        P_pred=np.stack([s.P_pred if s.P_pred is not None else np.full((2, 2), np.nan) for s in states]),
        noise=np.array([noise.a, noise.snr0_db, noise.r0]),
    )
    for name, cfg in configs().items():
        planner = BarrierPlanner(cfg)
        results = [planner.plan(s) for s in states]
        data[f"{name}_headings"] = np.stack([r.headings for r in results])
        data[f"{name}_status"] = np.array([r.status.code for r in results])
    np.savez_compressed(path, **data)


def load(path: Path = PATH) -> tuple[list[PlanningState], dict[str, np.ndarray]]:
    """The pinned states and the stored arrays."""
    with np.load(path) as f:
        d = {k: f[k] for k in f.files}
    a, snr0_db, r0 = d["noise"].tolist()
    noise = DistanceDependentNoise(a=a, snr0_db=snr0_db, r0=r0)
    states = [
        PlanningState(
            k=int(d["k"][n]),
            positions=d["positions"][n],
            headings=d["headings"][n],
            estimate=d["estimate"][n],
            P_pred=d["P_pred"][n] if d["has_P"][n] else None,
            noise=noise,
        )
        for n in range(len(d["k"]))
    ]
    return states, d


if __name__ == "__main__":
    save(record_states())
    print(f"wrote {PATH}")
