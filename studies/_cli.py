"""Arguments and the run-save-record sequence shared by every study script.

Each study declares its scenario, policies, defaults and description; :func:`run_study`
does the rest: Monte Carlo (:func:`tdoa.simulate.run_monte_carlo`), ``results.parquet`` +
``config.json`` + ``manifest.json`` (:mod:`tdoa.io`), then ``DIR/<study>/<study>.rrd``
(:mod:`tdoa.rerun_log`), and the live viewer chosen by Rerun's standard script arguments.

Where no viewer can be spawned (no ``rerun`` on PATH, no display), the study says so in
one line, with where the recording is and how to open it, and still exits 0.

The reproducible artefact is ``DIR/<study>/<study>.rrd`` (fixed recording id, no
``log_time``, no recording properties). Rerun's script arguments get a second, live copy
through ``rr.script_setup``: as in Rerun's own examples, a viewer is spawned unless
``--headless`` (or ``--connect``, ``--serve``, ``--save PATH``, ``--stdout``) is given.
That copy carries the recording properties ``rr.init`` sends (start time), so it is not
meant for ``rerun rrd compare``.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import shlex
import shutil
import sys
import time
import uuid
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import pandas as pd
import rerun as rr

from tdoa.executors import ProcessExecutor
from tdoa.io import manifest, save_results
from tdoa.rerun_log import (
    close_file_recording,
    log_study,
    map_bounds,
    open_file_recording,
    series_names,
    study_blueprint,
)
from tdoa.scenario import Scenario, scenario_to_dict
from tdoa.simulate import run_monte_carlo

__all__ = [
    "SMOKE_RUNS",
    "SMOKE_STEPS",
    "Arm",
    "StudyArgs",
    "build_parser",
    "parse_args",
    "open_hint",
    "record",
    "recording_id",
    "run_arms",
    "run_study",
    "study_main",
    "viewer_problem",
    "wants_spawn",
    "write_recording",
]

#: ``--smoke``: a tiny run that exercises the whole pipeline.
SMOKE_RUNS = 2
SMOKE_STEPS = 20


@dataclass(frozen=True)
class StudyArgs:
    """Resolved options of one study invocation."""

    runs: int
    steps: int
    seed: int
    out: Path
    smoke: bool
    executor: str | None  # None: local processes; "serial"
    rerun: argparse.Namespace  # Rerun's script arguments (--headless, --connect, --save, ...)


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1; got {text!r}")
    return value


def _seed(text: str) -> int:
    value = int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be a non-negative integer; got {text!r}")
    return value


def build_parser(prog: str, description: str, *, runs: int, steps: int) -> argparse.ArgumentParser:
    """The parser every study uses: its own options, then ``rr.script_add_args``."""
    parser = argparse.ArgumentParser(
        prog=prog, description=description, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--runs", type=_positive_int, default=None, help=f"Monte Carlo runs per policy (default {runs})"
    )
    parser.add_argument("--steps", type=_positive_int, default=None, help=f"steps per episode (default {steps})")
    parser.add_argument("--seed", type=_seed, default=0, help="root seed of SeedSequence (default 0)")
    parser.add_argument("--out", type=Path, default=Path("results"), help="output folder (default results/)")
    parser.add_argument(
        "--smoke",
        action="store_true",
        help=f"tiny run ({SMOKE_RUNS} runs x {SMOKE_STEPS} steps, serial) unless --runs/--steps are given",
    )
    parser.add_argument(
        "--executor",
        choices=("processes", "serial"),
        default=None,
        help="Monte Carlo executor (default: processes, one per core; serial with --smoke)",
    )
    rr.script_add_args(parser)
    parser.set_defaults(study_defaults=(runs, steps))
    return parser


def parse_args(parser: argparse.ArgumentParser, argv: Sequence[str] | None) -> StudyArgs:
    """Parse ``argv`` and fill the study's defaults (``--smoke`` shrinks those not given)."""
    ns = parser.parse_args(argv)
    runs, steps = ns.study_defaults
    if ns.smoke:
        runs, steps = SMOKE_RUNS, SMOKE_STEPS
    executor = ns.executor or ("serial" if ns.smoke else "processes")
    return StudyArgs(
        runs=ns.runs if ns.runs is not None else runs,
        steps=ns.steps if ns.steps is not None else steps,
        seed=ns.seed,
        out=ns.out,
        smoke=ns.smoke,
        executor=None if executor == "processes" else executor,
        rerun=ns,
    )


def recording_id(study: str, args: StudyArgs) -> str:
    """A recording id fixed by the study and its options, so equal inputs give equal recordings."""
    return str(uuid.uuid5(uuid.NAMESPACE_URL, f"tdoa/{study}?runs={args.runs}&steps={args.steps}&seed={args.seed}"))


def wants_live(ns: argparse.Namespace) -> bool:
    """Whether Rerun's script arguments ask for a viewer, a server, stdout or an extra file."""
    return bool(ns.stdout or ns.serve or ns.connect or ns.save is not None or not ns.headless)


def wants_spawn(ns: argparse.Namespace) -> bool:
    """Whether Rerun's script arguments ask for a native viewer to be spawned (no other sink given)."""
    return not (ns.stdout or ns.serve or ns.connect or ns.save is not None or ns.headless)


def viewer_problem(env: Mapping[str, str] | None = None, platform: str | None = None) -> str | None:
    """Why no native viewer can be spawned here (no ``rerun`` on PATH, no display), or None.

    ``rr.spawn`` looks the viewer up on PATH; on Linux and the BSDs its window needs an X11
    or Wayland display (``DISPLAY`` or ``WAYLAND_DISPLAY``).
    """
    env = os.environ if env is None else env
    platform = sys.platform if platform is None else platform
    if shutil.which("rerun", path=env.get("PATH", os.defpath)) is None:
        return "the Rerun viewer `rerun` is not on PATH"
    if platform.startswith(("linux", "freebsd", "openbsd", "netbsd")) and not (
        env.get("DISPLAY") or env.get("WAYLAND_DISPLAY")
    ):
        return "there is no display (DISPLAY and WAYLAND_DISPLAY are unset)"
    return None


def open_hint(rrd: Path) -> str:
    """How to open ``rrd``: the native viewer, or the web viewer in a browser (one line)."""
    beside = Path(sys.executable).with_name("rerun")
    cli = "rerun" if shutil.which("rerun") or not beside.exists() else str(beside)
    path = shlex.quote(str(rrd))
    return f"open it with `{shlex.quote(cli)} {path}`, or in a browser with `{shlex.quote(cli)} --web-viewer {path}`"


@dataclass(frozen=True)
class Arm:
    """One scenario and the policies run on it.

    ``rename`` maps a policy name to the name it gets in the results (the J1-only ablation
    runs ``planned`` on a scenario whose planner drops J2, saved as ``planned_j1``). Every
    arm draws run r from the r-th child of ``SeedSequence(seed)``: common random numbers.
    """

    label: str
    scenario: Scenario
    policies: tuple[str, ...]
    rename: Mapping[str, str] = field(default_factory=dict)


def run_arms(study: str, arms: Sequence[Arm], args: StudyArgs, *, progress: bool) -> tuple[pd.DataFrame, dict, float]:
    """Monte Carlo of every arm; the concatenated frame, the ``config.json`` content and the wall time [s]."""
    labels = [arm.label for arm in arms]
    if len(set(labels)) != len(labels):
        raise ValueError(f"arm labels must be unique; got {labels}")
    t0 = time.perf_counter()
    frames, scenarios = [], {}
    # One pool of local processes for every arm (None): its workers stay warm between arms.
    with contextlib.ExitStack() as stack:
        executor = args.executor if args.executor is not None else stack.enter_context(ProcessExecutor())
        for arm in arms:
            scenario = replace(arm.scenario, n_steps=args.steps)
            df = run_monte_carlo(
                scenario,
                arm.policies,
                n_runs=args.runs,
                seed=args.seed,
                executor=executor,
                progress=progress,
                study=study,
            )
            df["policy"] = df["policy"].map(lambda p, arm=arm: arm.rename.get(p, p))
            frames.append(df)
            scenarios[arm.label] = scenario_to_dict(scenario)
    wall = time.perf_counter() - t0
    df = pd.concat(frames, ignore_index=True)
    config = {"study": study, "scenarios": scenarios, "policies": _policy_table(arms)}
    return df, config, wall


def _policy_table(arms: Sequence[Arm]) -> dict:
    """Result policy name -> the policy class name and the arms (scenario labels) it ran on."""
    table: dict[str, dict] = {}
    for arm in arms:
        for p in arm.policies:
            entry = table.setdefault(arm.rename.get(p, p), {"policy": p, "scenarios": []})
            entry["scenarios"].append(arm.label)
    return table


def run_study(
    study: str,
    arms: Scenario | Sequence[Arm],
    policies: Sequence[str] = (),
    args: StudyArgs | None = None,
    *,
    description_md: str,
    progress: bool = True,
) -> Path:
    """Run, save and record one study into ``args.out / study``; returns that folder.

    ``arms`` is a sequence of :class:`Arm`, or one scenario run with ``policies``. The
    results are saved (atomically, :mod:`tdoa.io`) before the recording is written, so a
    failure while recording loses no simulation.
    """
    if args is None:
        raise ValueError("args must be the StudyArgs from parse_args")
    if isinstance(arms, Scenario):
        arms = [Arm("default", arms, tuple(policies))]
    df, config, wall = run_arms(study, arms, args, progress=progress)
    folder = args.out / study
    meta = manifest(seed=args.seed, wall_time_s=wall, study=study, runs=args.runs, steps=args.steps, smoke=args.smoke)
    save_results(folder, df, config, meta)
    write_recording(study, df, config, args, description_md=description_md)
    return folder


def study_main(
    study: str,
    doc: str,
    arms: Callable[[], Sequence[Arm]],
    description: str,
    *,
    runs: int,
    steps: int,
    argv: Sequence[str] | None,
    **fmt: object,
) -> int:
    """The ``main`` of a Monte Carlo study: parse ``argv``, run ``arms()``, save, record; exit code 0.

    ``description`` is formatted with ``runs``, ``steps``, ``seed`` and ``fmt``.
    """
    parser = build_parser(f"python -m studies.{study}", doc, runs=runs, steps=steps)
    args = parse_args(parser, argv)
    text = description.format(runs=args.runs, steps=args.steps, seed=args.seed, **fmt)
    folder = run_study(study, arms(), args=args, description_md=text, progress=not args.smoke)
    print(f"{study}: wrote {folder}")
    return 0


def write_recording(study: str, df: pd.DataFrame, config: dict, args: StudyArgs, *, description_md: str) -> Path:
    """``args.out/study/study.rrd`` of a Monte Carlo results frame (and the live copy Rerun's arguments ask for)."""
    names = list(dict.fromkeys(series_names(df).tolist()))
    blueprint = study_blueprint(names, map_bounds(df, config))
    return record(study, args, blueprint, lambda rec: log_study(rec, df, config, description_md=description_md))


def record(
    study: str, args: StudyArgs, blueprint, log: Callable[[rr.RecordingStream], None], *, rec_id: str | None = None
) -> Path:
    """Write ``args.out/study/study.rrd`` by calling ``log(rec)``, then the live copy if Rerun's arguments ask.

    The file recording has a recording id fixed by the study and its options
    (``rec_id``, default :func:`recording_id`), no ``log_time`` and no recording
    properties, so equal inputs give equal files. When a viewer is asked for but cannot be
    spawned (:func:`viewer_problem`), one line says where the file is and how to open it.
    """
    rec_id = recording_id(study, args) if rec_id is None else rec_id
    app_id = f"tdoa_{study}"
    rrd = args.out / study / f"{study}.rrd"
    rec = open_file_recording(app_id, rec_id, rrd, blueprint)
    log(rec)
    close_file_recording(rec, rrd)

    if not wants_live(args.rerun):
        return rrd
    problem = viewer_problem() if wants_spawn(args.rerun) else None
    if problem is None:
        try:
            live = rr.script_setup(args.rerun, app_id, recording_id=rec_id, default_blueprint=blueprint)
        except RuntimeError as exc:  # the viewer could not be spawned after all
            problem = " ".join(str(exc).split())[:120]
    if problem is not None:
        print(f"{study}: no viewer opened ({problem}); recording saved: {rrd}; {open_hint(rrd)}", flush=True)
        return rrd
    live.set_log_time_enabled(False)
    log(live)
    live.flush()
    rr.script_teardown(args.rerun)
    return rrd
