"""The machine-speed calibration again, at the end of the benchmark run (the file sorts last).

The calibration at the start (test_bench_calibration.py) says how fast the machine was when the run began;
this VM can change speed within a run, so the same workloads at the end say whether it did. The report
compares the two (tdoa.report.provenance.bench_table): benchmarks from one run are comparable as measured
only where the two agree.
"""

from __future__ import annotations

import numpy as np

from tests.benchmarks.test_bench_calibration import numpy_small_ops, python_loop


def test_calibration_end_python_loop(benchmark):
    """The start's pure-Python integer loop."""
    assert benchmark(python_loop) == sum(i * i for i in range(200_000))


def test_calibration_end_numpy_small_ops(benchmark):
    """The start's 200 small numpy operations."""
    out = benchmark(numpy_small_ops)
    assert out.shape == (81, 10, 4) and np.isfinite(out).all()
