"""Sweep executors: Dask (2-worker LocalCluster on loopback) against local processes (run with `nox -s bench`).

Target (issue 7): on a 200-episode sweep, identical results and Dask's overhead <= 20% of the
wall time. The sweep: Table 1 scenario, M in {3, 4} x sigma0 in {1, 3, 10, 30} m, the planned
policy, 25 runs per point = 200 episodes of 10 steps, in 50 chunks of 4 episodes (M = 5, 6 cost
5-10x more per step: the planner's 3^M candidate grid).

Both executors are started once (start-up timed apart: pool or cluster until every worker has
imported tdoa), then the sweep runs on each in alternation, 3 rounds: the machine is shared, so
alternating and taking the minimum keeps other load out of the comparison. Recorded in
``benchmark.extra_info`` (no timed asserts): start-up and per-round sweep times [s] of both, and
Dask's overhead as a share of its wall time, ``1 - t_processes / t_dask``, from the minima (the
target) and from the medians. The benchmark's own timing is Dask's sweep.
"""

from __future__ import annotations

import importlib.util
import itertools
import statistics
import time

import pandas as pd
import pytest

from tdoa.executors import DaskExecutor, ProcessExecutor
from tdoa.sweep import TIMING_COLUMNS, SweepSpec, _Chunk, _run_chunk, run_sweep

SPEC = SweepSpec(
    name="bench",
    policies=("planned",),
    n_runs=25,
    seed=0,
    n_steps=10,
    grid={"M": [3, 4], "noise.sigma0": [1.0, 3.0, 10.0, 30.0]},
)
WORKERS = 2
ROUNDS = 3


def _start(ex) -> float:
    """Seconds until every worker has run a task (and so imported tdoa.sweep)."""
    t0 = time.perf_counter()
    list(ex.map(_run_chunk, [_Chunk(0, ())] * 2 * WORKERS))
    return time.perf_counter() - t0


@pytest.mark.skipif(importlib.util.find_spec("distributed") is None, reason='needs pip install "tdoa[dask]"')
def test_sweep_dask_vs_processes(benchmark, tmp_path):
    """200 episodes, alternately on 2 local processes and a 2-worker Dask LocalCluster: same frame, overhead."""
    times = {"processes": [], "dask": []}
    frames = {}
    rounds = itertools.count()
    with ProcessExecutor(WORKERS) as procs, DaskExecutor(workers=WORKERS) as dask:
        startup = {"processes": _start(procs), "dask": _start(dask)}

        def sweep(name, ex, i):
            t0 = time.perf_counter()
            res = run_sweep(SPEC, tmp_path / f"{name}{i}", executor=ex, progress=False)
            times[name].append(time.perf_counter() - t0)
            frames[name] = res.results.drop(columns=list(TIMING_COLUMNS))

        def setup():
            i = next(rounds)
            sweep("processes", procs, i)
            return (i,), {}

        benchmark.pedantic(lambda i: sweep("dask", dask, i), setup=setup, rounds=ROUNDS, iterations=1)
    pd.testing.assert_frame_equal(frames["dask"], frames["processes"])
    p, d = times["processes"], times["dask"]
    benchmark.extra_info.update(
        episodes=len(frames["dask"]) // SPEC.n_steps,
        identical_results=True,
        processes_startup_s=startup["processes"],
        dask_startup_s=startup["dask"],
        processes_sweep_s=p,
        dask_sweep_s=d,
        dask_overhead_min=1.0 - min(p) / min(d),
        dask_overhead_median=1.0 - statistics.median(p) / statistics.median(d),
        dask_overhead_first_run_with_startup=1.0 - (startup["processes"] + p[0]) / (startup["dask"] + d[0]),
    )
