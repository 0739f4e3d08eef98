"""Machine-speed calibration (run with `nox -s bench`; skipped in the normal test run).

This project's 2-core VM drifts by up to ~2x in speed between runs (the same pure-Python loop
measured 1.5 s and 2.7 s an hour apart), which moves every other benchmark by as much. Two fixed
workloads record how fast the machine was during the benchmark run, so that numbers from
different runs can be compared: divide a benchmark's median by the calibration's, run to run.
"""

from __future__ import annotations

import numpy as np


def python_loop(n: int = 200_000) -> int:
    """The pure-Python workload: a fixed integer loop."""
    s = 0
    for i in range(n):
        s += i * i
    return s


_SMALL = np.random.default_rng(0).normal(size=(81, 10, 4))


def numpy_small_ops() -> np.ndarray:
    """The numpy workload: 200 small operations on a fixed (81, 10, 4) array."""
    x = _SMALL
    for _ in range(50):
        x = np.sqrt(x * x + 1.0)
        x = x - x.mean(axis=-1, keepdims=True)
    return x


def test_calibration_python_loop(benchmark):
    """A pure-Python integer loop (the interpreter's speed: most of the scalar estimator code)."""
    assert benchmark(python_loop) == sum(i * i for i in range(200_000))


def test_calibration_numpy_small_ops(benchmark):
    """200 small numpy operations on (81, 10, 4) arrays (the planner's batched evaluations are made of these)."""
    out = benchmark(numpy_small_ops)
    assert out.shape == _SMALL.shape and np.isfinite(out).all()
