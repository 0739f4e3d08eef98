"""Executors (tdoa/executors.py): the map contracts, and identical sweep results on serial, processes and Dask."""

from __future__ import annotations

import builtins
import dataclasses
import importlib.util
import logging

import pandas as pd
import pytest

from tdoa.executors import (
    CLUSTER_LOGGERS,
    DaskExecutor,
    Executor,
    ProcessExecutor,
    SerialExecutor,
    make_executor,
    quiet_cluster_logs,
)
from tdoa.scenario import paper_scenario
from tdoa.simulate import run_monte_carlo
from tdoa.sweep import TIMING_COLUMNS, SweepSpec, run_sweep

HAVE_DASK = importlib.util.find_spec("distributed") is not None
needs_dask = pytest.mark.skipif(not HAVE_DASK, reason='dask.distributed not installed (pip install "tdoa[dask]")')

#: 2 points x 2 policies x 2 runs = 8 episodes of 6 steps, chunks of 3 (the last one short).
SPEC = SweepSpec(
    name="exec", policies=("planned", "straight"), n_runs=2, seed=3, n_steps=6, grid={"noise.sigma0": [1.0, 10.0]}
)


def _negate(x: int) -> int:
    return -x


@pytest.fixture(scope="module")
def procs():
    """One 2-process pool for the module (starting one costs seconds)."""
    with ProcessExecutor(2) as ex:
        yield ex


@pytest.mark.parametrize("kind", ["serial", "processes"])
def test_map_keeps_task_order_and_map_unordered_covers_every_task(kind, procs):
    """``map`` yields in task order; ``map_unordered`` yields every (index, result) pair once."""
    ex = SerialExecutor() if kind == "serial" else procs
    assert isinstance(ex, Executor)
    assert list(ex.map(_negate, range(7))) == [-i for i in range(7)]
    assert sorted(ex.map_unordered(_negate, [5, 6, 7])) == [(0, -5), (1, -6), (2, -7)]
    assert list(ex.map(_negate, [])) == []


def test_process_executor_survives_an_abandoned_map(procs):
    """Stopping early (as on Ctrl-C) terminates the pool; the next call starts a fresh one."""
    gen = procs.map_unordered(_negate, range(20))
    next(gen)
    gen.close()
    assert list(procs.map(_negate, [1, 2])) == [-1, -2]


def test_executors_plug_into_run_monte_carlo():
    """Every executor has ``map``, so run_monte_carlo accepts it; same frame as executor='serial'."""
    sc = paper_scenario(3)
    sc = dataclasses.replace(sc, n_steps=3)
    a = run_monte_carlo(sc, ("straight",), n_runs=2, seed=1, executor="serial", progress=False)
    b = run_monte_carlo(sc, ("straight",), n_runs=2, seed=1, executor=SerialExecutor(), progress=False)
    pd.testing.assert_frame_equal(a.drop(columns=list(TIMING_COLUMNS)), b.drop(columns=list(TIMING_COLUMNS)))


@pytest.mark.parametrize(
    ("args", "kwargs", "match"),
    [
        (("threads",), {}, "executor must be one of"),
        (("processes",), {"scheduler": "tcp://h:8786"}, "needs executor 'dask'"),
        (("dask",), {"scheduler": "h:8786"}, "scheduler must be an address"),
        (("processes",), {"workers": 0}, "workers must be an integer >= 1"),
        ((object(),), {}, "executor must be one of"),
    ],
)
def test_make_executor_rejects_bad_input(args, kwargs, match):
    with pytest.raises(ValueError, match=match):
        make_executor(*args, **kwargs)


def test_missing_dask_says_how_to_install(monkeypatch):
    """Without dask.distributed the first task fails with the pip command (no import at construction)."""
    real = builtins.__import__

    def fake(name, *args, **kwargs):
        if name == "distributed" or name.startswith("distributed."):
            raise ImportError("No module named 'distributed'")
        return real(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", fake)
    ex = DaskExecutor()
    with pytest.raises(ImportError, match=r'pip install "tdoa\[dask\]"'):
        list(ex.map(_negate, [1]))


def _sweep(tmp_path, name, executor):
    out = run_sweep(SPEC, tmp_path / name, executor=executor, chunk_size=3, progress=False)
    return out.results.drop(columns=list(TIMING_COLUMNS)), out.faults


@pytest.fixture(scope="module")
def serial_result(tmp_path_factory):
    return _sweep(tmp_path_factory.mktemp("serial"), "s", "serial")


def test_processes_match_serial(tmp_path, serial_result, procs):
    """Local processes give the serial sweep's DataFrame exactly (all but the wall-clock columns)."""
    df, faults = _sweep(tmp_path, "p", procs)
    pd.testing.assert_frame_equal(df, serial_result[0])
    pd.testing.assert_frame_equal(faults, serial_result[1])
    assert len(df) == 8 * 6


@needs_dask
def test_dask_local_cluster_matches_serial(tmp_path, serial_result):
    """A 2-worker Dask LocalCluster on loopback gives the serial sweep's DataFrame exactly; closing it leaves
    this process's cluster loggers at the levels they had."""
    loggers = [logging.getLogger(name) for name in CLUSTER_LOGGERS]
    with DaskExecutor(workers=2) as ex:
        df, faults = _sweep(tmp_path, "d", ex)
        assert ex.workers == 2
        levels = [logger.level for logger in loggers]
    assert [logger.level for logger in loggers] == levels
    pd.testing.assert_frame_equal(df, serial_result[0])
    pd.testing.assert_frame_equal(faults, serial_result[1])


def test_quiet_cluster_logs_silences_the_shutdown_loggers():
    """After quiet_cluster_logs, distributed's and tornado's event-loop loggers pass CRITICAL records only (the
    traceback of a callback that fails while a cluster stops is an ERROR of tornado.application)."""
    loggers = [logging.getLogger(name) for name in CLUSTER_LOGGERS]
    levels = [logger.level for logger in loggers]
    try:
        quiet_cluster_logs()
        assert "tornado.application" in CLUSTER_LOGGERS
        assert not any(logger.isEnabledFor(logging.ERROR) for logger in loggers)
        assert all(logger.isEnabledFor(logging.CRITICAL) for logger in loggers)
    finally:
        for logger, level in zip(loggers, levels, strict=True):
            logger.setLevel(level)
