"""Parameter sweeps: a grid (or list) of overrides on a study's scenario, chunked, checkpointed, resumable.

A :class:`SweepSpec` (:mod:`tdoa.sweep_config`: the keys, TOML loading and validation) names
a base scenario (:data:`BASES`), the policies, the Monte Carlo size and seed, and the
parameter points: the cartesian product of ``grid`` (first key slowest), or the explicit
``points``, each merged over the ``fixed`` overrides. Keys are dotted (:data:`KEYS`: ``M``,
``start_distance``, ``noise.sigma0``, the closed loop's settings :data:`SCENARIO_KEYS` such as
``gate``, and every PlannerConfig field as ``planner.<field>``), SI units, degrees only in
``planner.u_max_deg``. ``tdoa sweep CONFIG.toml`` is :func:`sweep_main`.

**Tasks and seeds.** One episode = one (point, policy, run); run r of every point and
policy uses child r of ``SeedSequence(seed).spawn(runs)``, so a point's rows are exactly
``run_monte_carlo(point_scenario, policies, n_runs=runs, seed=seed)`` (common random
numbers across policies and points). Episodes are numbered point-major, then policy,
then run, and cut into chunks of ``chunk_size`` consecutive episodes; one chunk is one
executor task (:mod:`tdoa.executors`), so results never depend on the executor.

**Files** (``out_dir``)::

    sweep.json             the spec, chunk size and spec hash (written first; resume checks it)
    chunks/chunk-NNNNN.parquet   one per finished chunk: its rows, faults in the file metadata
    chunks/index.json      the finished chunk ids (rewritten after each chunk)
    results.parquet        at the end: every row, ``point`` + one column per swept key + the
                           run_monte_carlo columns, in episode order
    faults.parquet         one row per episode: status ok/failed, error, fault counts
    config.json, manifest.json   every point's full scenario; versions, seed, wall time

Every file is written atomically (temporary file + ``os.replace``) by the calling process,
never by a worker. **Resume** (``resume=True``) re-reads ``sweep.json`` (refusing a different
spec), keeps every chunk file present and computes only the missing ones; the final files
are assembled from the chunk files alone, so they are identical to an uninterrupted run's
(apart from :data:`TIMING_COLUMNS`, wall-clock measurements). Ctrl-C (or SIGTERM in the CLI)
stops the workers, keeps the finished chunks and raises :class:`SweepInterrupted`.

**Faults.** An exception inside an episode is caught in the worker: the episode is recorded
as ``failed`` with its message (no rows) and the sweep goes on. Numerical faults are counted
per episode from the status columns (:func:`fault_counts`).
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import io
import json
import shlex
import signal
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from numbers import Integral
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from . import simulate
from .executors import EXECUTORS, make_executor, quiet_cluster_logs, require_dask
from .io import atomic_write_bytes, manifest, save_results
from .scenario import Scenario, scenario_to_dict
from .sweep_config import (
    BASES,
    KEYS,
    MAX_EPISODES,
    MAX_POINTS,
    SCENARIO_KEYS,
    SweepConfigError,
    SweepSpec,
    json_value,
    load_sweep_toml,
    point_scenario,
    spec_from_dict,
    sweep_problems,
    validate_sweep,
)

__all__ = [
    "BASES",
    "KEYS",
    "SCENARIO_KEYS",
    "TIMING_COLUMNS",
    "SweepSpec",
    "SweepConfigError",
    "SweepInterrupted",
    "SweepOutcome",
    "validate_sweep",
    "sweep_problems",
    "spec_from_dict",
    "load_sweep_toml",
    "point_scenario",
    "run_sweep",
    "fault_counts",
    "FAULT_COLUMNS",
    "FAULT_KINDS",
    "sweep_main",
    "sweep_from_args",
    "add_sweep_arguments",
    "fault_summary",
    "OneLineParser",
    "MAX_POINTS",
    "MAX_EPISODES",
]

#: Columns that hold wall-clock timings: the only ones that differ between two runs of a sweep.
TIMING_COLUMNS = ("t_estimate_s", "t_plan_s")
FORMAT = 1


class SweepInterrupted(KeyboardInterrupt):
    """Ctrl-C / SIGTERM during :func:`run_sweep`; the finished chunks are on disk."""

    def __init__(self, out_dir: Path, done: int, total: int) -> None:
        self.out_dir, self.done, self.total = Path(out_dir), done, total
        super().__init__(f"interrupted: {done} of {total} chunks saved in {self.out_dir / 'chunks'}")


# ---------------------------------------------------------------- faults


def fault_counts(frame: pd.DataFrame) -> dict[str, int]:
    """Per-episode fault counts from one episode's frame (``fix_status``, ``ekf_status``,
    ``plan_status``, ``crlb_trace``, ``err``): ``n_steps`` and, per kind of :data:`FAULT_KINDS`,
    the number of steps with that fault; ``n_faults`` sums the numerical ones."""
    fix, ekf, plan = frame["fix_status"], frame["ekf_status"], frame["plan_status"]
    tracked = ekf != "no_track"
    out = {
        "n_steps": len(frame),
        "fix_failed": int((~fix.isin((*simulate.USABLE_FIX, "ambiguous"))).sum()),
        "fix_inaccurate": int((fix == "inaccurate").sum()),
        "fix_ambiguous": int((fix == "ambiguous").sum()),
        "ekf_singular": int(ekf.isin(("singular_fim", "sensor_at_prediction")).sum()),
        "track_restarts": int((ekf == "reinitialised").sum()),
        "plan_failed": int(plan.isin(("refinement_failed", "clipped_infeasible")).sum()),
        "plan_recovering": int((plan == "recovering").sum()),
        "crlb_nonfinite": int((~np.isfinite(frame["crlb_trace"].to_numpy(float))).sum()),
        "err_nonfinite": int((~np.isfinite(frame["err"].to_numpy(float)) & tracked.to_numpy()).sum()),
    }
    numerical = ("fix_failed", "ekf_singular", "plan_failed", "crlb_nonfinite", "err_nonfinite")
    out["n_faults"] = sum(out[k] for k in numerical)
    return out


FAULT_COLUMNS = (
    "n_steps fix_failed fix_inaccurate fix_ambiguous ekf_singular track_restarts plan_failed plan_recovering "
    "crlb_nonfinite err_nonfinite n_faults"
).split()

#: What each fault kind of :func:`fault_counts` counts (steps of an episode); the report's explanations.
FAULT_KINDS = {
    "fix_failed": "no usable per-step fix: fix_status other than ok/inaccurate/ambiguous (solver_failed, "
    "ill_conditioned, not_converged, inconsistent)",
    "fix_inaccurate": "the fix solver met only its reduced tolerances (fix_status inaccurate; the fix is still used)",
    "fix_ambiguous": "two exact roots (M = 3): the fix is the root nearest the track, used once a track exists "
    "(Scenario.ambiguous_fixes); geometry, not a numerical fault",
    "ekf_singular": "EKF update skipped: singular FIM, or a sensor at the predicted position",
    "track_restarts": "EKF track re-initialised from a fix (ekf_status reinitialised)",
    "plan_failed": "planner refinement failed, or the paper's Step 4 clip left a constraint violated",
    "plan_recovering": "no admissible heading set: the planner flew its least-violating one (recovering)",
    "crlb_nonfinite": "tr CRLB at the true emitter not finite (singular FIM for the UAV geometry)",
    "err_nonfinite": "NaN/inf position error while a track exists",
    "n_faults": "sum of the numerical faults (fix_failed, ekf_singular, plan_failed, crlb_nonfinite, err_nonfinite)",
}


# ---------------------------------------------------------------- chunks and the worker


@dataclass(frozen=True)
class _Episode:
    point: int
    params: tuple[tuple[str, Any], ...]  # swept key -> value (the result's parameter columns)
    scenario: Scenario
    policy: str
    run: int
    seed: np.random.SeedSequence
    study: str


@dataclass(frozen=True)
class _Chunk:
    chunk_id: int
    episodes: tuple[_Episode, ...]


def _run_chunk(task: _Chunk) -> tuple[int, pd.DataFrame, list[dict[str, Any]]]:
    """Worker: run a chunk's episodes; an exception in one becomes a ``failed`` fault row."""
    frames, faults = [], []
    for ep in task.episodes:
        ids = {"point": ep.point, **dict(ep.params), "policy": ep.policy, "run": ep.run}
        try:
            episode = simulate.run_episode(ep.scenario, ep.policy, rng=np.random.default_rng(ep.seed))
            frame = simulate.episode_frame(episode, scenario=ep.scenario, study=ep.study, policy=ep.policy, run=ep.run)
        except Exception as exc:  # one failed trial never kills the sweep
            msg = " ".join(f"{type(exc).__name__}: {exc}".split())
            faults.append({**ids, "status": "failed", "error": msg, **dict.fromkeys(FAULT_COLUMNS, 0)})
            continue
        faults.append({**ids, "status": "ok", "error": "", **fault_counts(frame)})
        cols = {"point": np.full(len(frame), ep.point)}
        cols.update({k: [v] * len(frame) for k, v in ep.params if k != "M"})
        frames.append(pd.concat([pd.DataFrame(cols), frame], axis=1))
    frame = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()
    return task.chunk_id, frame, faults


def _chunk_path(out: Path, chunk_id: int) -> Path:
    return out / "chunks" / f"chunk-{chunk_id:05d}.parquet"


def _chunk_bytes(frame: pd.DataFrame, faults: list[dict], chunk_id: int, spec_hash: str) -> bytes:
    table = pa.Table.from_pandas(frame, preserve_index=False)
    meta = {"chunk_id": chunk_id, "spec_hash": spec_hash, "faults": faults}
    table = table.replace_schema_metadata({**(table.schema.metadata or {}), b"tdoa.sweep": json.dumps(meta).encode()})
    buf = io.BytesIO()
    pq.write_table(table, buf)
    return buf.getvalue()


def _read_chunk(path: Path) -> tuple[pd.DataFrame, dict[str, Any]]:
    table = pq.read_table(path)
    meta = json.loads(table.schema.metadata[b"tdoa.sweep"])
    return table.to_pandas(), meta


def _canonical(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"))


@dataclass(frozen=True)
class SweepOutcome:
    """What :func:`run_sweep` produced (the files are in ``out_dir``)."""

    results: pd.DataFrame
    faults: pd.DataFrame
    out_dir: Path
    n_chunks: int
    n_computed: int  # chunks computed by this call (the rest were on disk)
    wall_time_s: float


def _episodes(spec: SweepSpec) -> list[_Episode]:
    seeds = np.random.SeedSequence(spec.seed).spawn(spec.n_runs)
    swept, fixed = spec.swept_keys, dict(spec.fixed)
    out = []
    base = point_scenario(spec, fixed)
    for i, ov in enumerate(spec.overrides()):
        sc = point_scenario(spec, {**fixed, **ov})
        params = tuple((k, _column(json_value(k, ov[k]) if k in ov else _current(k, base))) for k in swept)
        for policy in spec.policies:
            out += [_Episode(i, params, sc, policy, r, seeds[r], spec.name) for r in range(spec.n_runs)]
    return out


def _column(value: Any) -> Any:
    """A swept value as a result cell: name lists joined by commas (``planner.constraints``), None as "none"."""
    if isinstance(value, (list, tuple)):
        return ",".join(value)
    return "none" if value is None else value


def _current(key: str, sc: Scenario) -> Any:
    """The base value of a key a point does not set (explicit points with differing keys)."""
    if key == "M":
        return sc.M
    if key == "start_distance":
        return float(np.hypot(*(sc.start_positions.mean(axis=0) - [sc.emitter_start[0], sc.emitter_start[2]])))
    if key == "noise.sigma0":
        return float(getattr(sc.noise, "sigma0", getattr(sc.noise, "sigma", np.nan)))
    if key.startswith("noise."):
        return float(getattr(sc.noise, key[6:], np.nan))
    if key == "planner.u_max_deg":
        return float(np.rad2deg(sc.planner.u_max))
    if key.startswith("planner."):
        return getattr(sc.planner, key[8:])
    return getattr(sc, key)


def _prepare(spec: SweepSpec, out: Path, resume: bool, chunk_size: int | None) -> dict[str, Any]:
    """Check ``out`` against the spec (no writes); return what ``sweep.json`` holds or will hold."""
    saved_path = out / "sweep.json"
    if saved_path.exists():
        if not resume:
            raise SweepConfigError(
                [f"--out = {str(out)!r}: already holds a sweep (sweep.json); allowed: --resume, or a new folder"]
            )
        saved = json.loads(saved_path.read_text())
        diff = [k for k in spec.to_dict() if spec.to_dict()[k] != saved["spec"].get(k)]
        if chunk_size is not None and chunk_size != saved["chunk_size"]:
            diff.append(f"chunk_size {saved['chunk_size']} -> {chunk_size}")
        if diff:
            raise SweepConfigError(
                [
                    f"--resume into {str(out)!r}: a different sweep is there (differs: {', '.join(diff)[:60]}); "
                    "allowed: the interrupted run's config and options, or a new --out"
                ]
            )
        return saved
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise SweepConfigError(
            [f"--out = {str(out)!r}: exists and is not an empty folder or a sweep; allowed: a new or empty folder"]
        )
    cs = 4 if chunk_size is None else chunk_size
    if isinstance(cs, bool) or not isinstance(cs, Integral) or cs < 1:
        raise SweepConfigError([f"--chunk-size = {cs!r}: not an integer >= 1; allowed: integer --chunk-size >= 1"])
    body = {"spec": spec.to_dict(), "chunk_size": cs}
    return {"format": FORMAT, **body, "spec_hash": hashlib.sha256(_canonical(body).encode()).hexdigest()[:16]}


#: The files a sweep writes in its folder (each through a temporary ``.NAME.*.tmp`` beside it).
OWN_FILES = ("sweep.json", "results.parquet", "faults.parquet", "config.json", "manifest.json")


def _remove_temporaries(out: Path) -> list[Path]:
    """Delete the temporary files a killed run of this sweep may have left (a kill between the
    write and the rename of :func:`tdoa.io.atomic_write_bytes`): ``.NAME.*.tmp`` of
    :data:`OWN_FILES` in ``out``, and of the chunk files and ``index.json`` in ``out/chunks``."""
    found = [t for name in OWN_FILES for t in out.glob(f".{name}.*.tmp")]
    found += list((out / "chunks").glob(".chunk-*.parquet.*.tmp")) + list((out / "chunks").glob(".index.json.*.tmp"))
    for tmp in found:
        tmp.unlink(missing_ok=True)
    return found


def _done_chunks(out: Path, spec_hash: str, n_chunks: int) -> set[int]:
    """Chunk ids whose file exists, reads and belongs to this sweep."""
    done = set()
    for cid in range(n_chunks):
        path = _chunk_path(out, cid)
        if not path.exists():
            continue
        try:
            meta = json.loads(pq.read_schema(path).metadata[b"tdoa.sweep"])
        except Exception:  # unreadable (not one of ours, or damaged outside this program): recompute
            print(f"tdoa sweep: {path} is unreadable; recomputing it", file=sys.stderr)
            continue
        if meta.get("spec_hash") != spec_hash or meta.get("chunk_id") != cid:
            raise SweepConfigError([f"{path}: belongs to another sweep; allowed: only this sweep's chunk files"])
        done.add(cid)
    return done


def _write_index(out: Path, state: dict, done: set[int], n_chunks: int) -> None:
    index = {"spec_hash": state["spec_hash"], "n_chunks": n_chunks, "done": sorted(done)}
    atomic_write_bytes(out / "chunks" / "index.json", (json.dumps(index) + "\n").encode())


def _assemble(out: Path, spec: SweepSpec, n_chunks: int) -> tuple[pd.DataFrame, pd.DataFrame]:
    frames, faults = [], []
    for cid in range(n_chunks):
        frame, meta = _read_chunk(_chunk_path(out, cid))
        if len(frame):
            frames.append(frame)
        faults += meta["faults"]
    params = [k for k in spec.swept_keys if k != "M"]
    if frames:
        df = pd.concat(frames, ignore_index=True)
        uav = [c for i in range(int(df["M"].max())) for c in (f"x_uav{i}", f"y_uav{i}", f"heading_uav{i}")]
        df = df[["point", *params, *simulate.COLUMNS, *uav]]
    else:
        df = pd.DataFrame(columns=["point", *params, *simulate.COLUMNS])
    fdf = pd.DataFrame(faults, columns=["point", *spec.swept_keys, "policy", "run", "status", "error", *FAULT_COLUMNS])
    return df, fdf


def run_sweep(
    spec: SweepSpec,
    out_dir: str | Path,
    *,
    executor: Any = None,
    resume: bool = False,
    chunk_size: int | None = None,
    progress: bool = True,
) -> SweepOutcome:
    """Run (or finish, ``resume=True``) a sweep into ``out_dir``; see the module docstring for the files.

    ``executor``: None (local processes), ``"serial"``, ``"processes"``, ``"dask"`` or an
    :class:`tdoa.executors.Executor` (not closed here). ``chunk_size``: episodes per chunk
    (default 4; on resume, the saved one). Raises :class:`SweepConfigError` before writing
    anything when the spec or ``out_dir`` is unusable, :class:`SweepInterrupted` on Ctrl-C.
    """
    t0 = time.perf_counter()
    validate_sweep(spec)
    out = Path(out_dir)
    state = _prepare(spec, out, resume, chunk_size)
    cs = state["chunk_size"]
    episodes = _episodes(spec)
    chunks = [tuple(episodes[i : i + cs]) for i in range(0, len(episodes), cs)]
    own = executor is None or isinstance(executor, str)
    ex = make_executor(executor)
    if type(ex).__name__ == "DaskExecutor":
        require_dask()
    if not (out / "sweep.json").exists():  # first, so that a folder with chunks always says what they are
        atomic_write_bytes(out / "sweep.json", (json.dumps(state, indent=2) + "\n").encode())
    (out / "chunks").mkdir(exist_ok=True)
    _remove_temporaries(out)
    done = _done_chunks(out, state["spec_hash"], len(chunks))
    todo = [_Chunk(cid, chunks[cid]) for cid in range(len(chunks)) if cid not in done]
    _write_index(out, state, done, len(chunks))
    bar = _bar(progress, sum(len(c.episodes) for c in todo), spec.name)
    try:
        with contextlib.closing(ex.map_unordered(_run_chunk, todo)) as results:
            for _, (cid, frame, faults) in results:
                atomic_write_bytes(_chunk_path(out, cid), _chunk_bytes(frame, faults, cid, state["spec_hash"]))
                done.add(cid)
                _write_index(out, state, done, len(chunks))
                if bar is not None:
                    bar.update(len(chunks[cid]))
    except KeyboardInterrupt:
        _remove_temporaries(out)  # an interrupt between a temporary file's creation and its rename
        raise SweepInterrupted(out, len(done), len(chunks)) from None
    finally:
        if bar is not None:
            bar.close()
        if own:
            ex.close()
    df, fdf = _assemble(out, spec, len(chunks))
    wall = time.perf_counter() - t0
    points = [
        {"point": i, "overrides": {k: json_value(k, v) for k, v in ov.items()}, "scenario": scenario_to_dict(sc)}
        for i, ov in enumerate(spec.overrides())
        for sc in [point_scenario(spec, {**dict(spec.fixed), **ov})]
    ]
    config = {"sweep": spec.to_dict(), "chunk_size": cs, "points": points}
    man = manifest(
        seed=spec.seed,
        wall_time_s=wall,
        executor=repr(ex),
        n_episodes=len(episodes),
        n_chunks=len(chunks),
        chunks_computed=len(todo),
        resumed=bool(resume and len(todo) < len(chunks)),
        failed_episodes=int((fdf["status"] == "failed").sum()),
    )
    save_results(out, df, config, man)
    atomic_write_bytes(out / "faults.parquet", fdf.to_parquet(index=False))
    return SweepOutcome(df, fdf, out, len(chunks), len(todo), wall)


def _bar(enabled: bool, total: int, desc: str):
    if not (enabled and sys.stderr.isatty()):
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="episode")


def fault_summary(faults: pd.DataFrame) -> str:
    """One line: failed episodes and the numerical fault counts (steps) over the sweep."""
    failed = faults[faults["status"] == "failed"]
    counts = ", ".join(f"{k} {int(faults[k].sum())}" for k in FAULT_COLUMNS[1:-1] if int(faults[k].sum()))
    first = f" (first: point {failed['point'].iloc[0]}, {failed['error'].iloc[0][:120]})" if len(failed) else ""
    return f"{len(failed)} of {len(faults)} episodes failed{first}; fault steps: {counts or 'none'}"


# ---------------------------------------------------------------- command line


#: Description of ``tdoa sweep`` (its --help).
DESCRIPTION = (
    "Run a parameter sweep from a TOML config: a [grid] or [[points]] of overrides on a study's scenario, "
    "checkpointed in chunks (rerun with --resume after Ctrl-C or a crash). Exit codes: 0 done, 2 bad input "
    f"(nothing written), 130 interrupted, 1 executor failure. At most {MAX_POINTS:,} points and "
    f"{MAX_EPISODES:,} episodes (points x policies x runs) per sweep. Sweepable keys: {', '.join(KEYS)}."
)


def add_sweep_arguments(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Add the options of ``tdoa sweep`` to ``p`` (its own parser, or the ``tdoa`` CLI's subparser)."""
    p.add_argument("config", type=Path, help="the sweep's TOML file (e.g. studies/sweeps/example.toml)")
    p.add_argument("--out", type=Path, default=None, help="output folder (default results/sweeps/NAME)")
    p.add_argument("--executor", choices=EXECUTORS, default="processes", help="where episodes run (processes)")
    p.add_argument("--scheduler", default=None, help="Dask scheduler tcp://HOST:PORT (default: a LocalCluster)")
    p.add_argument("--workers", type=int, default=None, help="local processes or LocalCluster workers (cores)")
    p.add_argument("--resume", action="store_true", help="continue an interrupted sweep in --out")
    p.add_argument("--runs", type=int, default=None, help="Monte Carlo runs per point and policy (config's)")
    p.add_argument("--seed", type=int, default=None, help="root seed (config's)")
    p.add_argument("--steps", type=int, default=None, help="episode length (config's, else 150)")
    p.add_argument("--chunk-size", type=int, default=None, help="episodes per checkpoint chunk (4)")
    p.add_argument("--progress", action=argparse.BooleanOptionalAction, default=True, help="progress bar")
    return p


class OneLineParser(argparse.ArgumentParser):
    """An :class:`argparse.ArgumentParser` whose usage errors are one line on stderr and exit 2
    (``PROG: error: MESSAGE (see PROG --help)``), not the usage block."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {' '.join(message.split())} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    """The parser of ``tdoa sweep`` run on its own (``python -m tdoa.sweep``)."""
    return add_sweep_arguments(OneLineParser(prog="tdoa sweep", description=DESCRIPTION))


def _resume_hint(args: argparse.Namespace, out: Path) -> str:
    """The command that resumes this sweep, shell-quoted (:func:`shlex.join`): it pastes as is."""
    parts = ["tdoa", "sweep", str(args.config), "--out", str(out)]
    for flag in ("runs", "seed", "steps", "chunk_size"):
        if getattr(args, flag) is not None:
            parts += [f"--{flag.replace('_', '-')}", str(getattr(args, flag))]
    if args.executor != "processes":
        parts += ["--executor", args.executor]
    if args.scheduler:
        parts += ["--scheduler", args.scheduler]
    return shlex.join([*parts, "--resume"])


def _sigterm(signum, frame):
    raise KeyboardInterrupt


def sweep_main(argv: Sequence[str] | None = None) -> int:
    """``tdoa sweep CONFIG.toml [options]`` on its own parser; see :func:`sweep_from_args`."""
    return sweep_from_args(build_parser().parse_args(argv))


def sweep_from_args(args: argparse.Namespace) -> int:
    """Run ``tdoa sweep`` from parsed options: 0 done, 2 bad input (nothing written), 130 interrupted,
    1 when the executor failed (a worker or the cluster died; the finished chunks are kept)."""
    try:
        spec = load_sweep_toml(args.config, runs=args.runs, seed=args.seed, steps=args.steps)
        if args.workers is not None and args.workers < 1:
            raise SweepConfigError(
                [f"--workers = {args.workers}: not an integer >= 1; allowed: integer --workers >= 1 (default: cores)"]
            )
        if args.scheduler is not None and args.executor != "dask":
            raise SweepConfigError(
                [f"--scheduler = {args.scheduler!r}: needs --executor dask; allowed: --executor dask --scheduler URL"]
            )
        executor = make_executor(args.executor, scheduler=args.scheduler, workers=args.workers)
        if args.executor == "dask":
            require_dask()
    except (ValueError, ImportError) as exc:
        for line in str(exc).splitlines():
            print(f"tdoa sweep: error: {line}", file=sys.stderr)
        return 2
    out = args.out if args.out is not None else Path("results") / "sweeps" / spec.name

    def fail(code: int, lines: list[str]) -> int:
        executor.close()  # first: a cluster's shutdown messages come before ours, the resume hint last
        quiet_cluster_logs()  # and nothing after it: the process exits, a late event-loop callback stays silent
        for line in lines:
            print(line, file=sys.stderr)
        return code

    previous = signal.signal(signal.SIGTERM, _sigterm)
    try:
        outcome = run_sweep(
            spec, out, executor=executor, resume=args.resume, chunk_size=args.chunk_size, progress=args.progress
        )
    except SweepConfigError as exc:
        return fail(2, [f"tdoa sweep: error: {line}" for line in exc.problems])
    except KeyboardInterrupt as exc:
        what = str(exc) if isinstance(exc, SweepInterrupted) else "interrupted"
        return fail(130, [f"tdoa sweep: {what}; resume with: {_resume_hint(args, out)}"])
    except Exception as exc:  # a worker or the cluster died (episode errors never get here)
        msg = " ".join(f"{type(exc).__name__}: {exc}".split())
        return fail(1, [f"tdoa sweep: failed: {msg}; finished chunks are kept; resume with: {_resume_hint(args, out)}"])
    finally:
        signal.signal(signal.SIGTERM, previous)
        executor.close()
    n_ep = len(outcome.faults)
    print(
        f"tdoa sweep: wrote {out / 'results.parquet'} ({len(outcome.results)} rows, {n_ep} episodes, "
        f"{outcome.n_computed} of {outcome.n_chunks} chunks computed, {outcome.wall_time_s:.1f} s)"
    )
    print(f"tdoa sweep: {fault_summary(outcome.faults)}")
    return 0


if __name__ == "__main__":
    from tdoa.sweep import sweep_main as _main  # the importable module, so workers unpickle tdoa.sweep names

    raise SystemExit(_main())
