"""Machine-speed calibration (run with `nox -s bench`; skipped in the normal test run).

This project's 2-core VM drifts by up to ~2x in speed between runs (the same pure-Python loop
measured 1.5 s and 2.7 s an hour apart), which moves every other benchmark by as much. Two fixed
workloads record how fast the machine was during the benchmark run, so that numbers from
different runs can be compared: divide a benchmark's median by the calibration's, run to run.
"""

from __future__ import annotations

import numpy as np


def _python_loop(n: int = 200_000) -> int:
    s = 0
    for i in range(n):
        s += i * i
    return s


def test_calibration_python_loop(benchmark):
    """A pure-Python integer loop (the interpreter's speed: most of the scalar estimator code)."""
    assert benchmark(_python_loop) == sum(i * i for i in range(200_000))


def test_calibration_numpy_small_ops(benchmark):
    """200 small numpy operations on (81, 10, 4) arrays (the planner's batched evaluations are made of these)."""
    a = np.random.default_rng(0).normal(size=(81, 10, 4))

    def work():
        x = a
        for _ in range(50):
            x = np.sqrt(x * x + 1.0)
            x = x - x.mean(axis=-1, keepdims=True)
        return x

    out = benchmark(work)
    assert out.shape == a.shape and np.isfinite(out).all()
