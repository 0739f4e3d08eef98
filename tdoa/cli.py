"""The ``tdoa`` command line: ``crlb``, ``study``, ``reproduce``, ``view``, ``report`` and ``sweep``.

``tdoa study NAME [options]`` runs one study of :data:`studies.STUDIES` (its options are
the study's own: ``tdoa study angle_rule --help``); ``tdoa reproduce [--quick]`` runs every
study, then builds the report; ``tdoa view NAME`` opens a study's recording in the Rerun
viewer; ``tdoa sweep CONFIG.toml`` runs a checkpointed parameter sweep (:mod:`tdoa.sweep`).
The study modules (and with them rerun) are imported only by the study commands.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from .fim import crlb_trace
from .geometry import uaa
from .noise import ConstantNoise, DistanceDependentNoise
from .paper import TABLE1_EMITTER, TABLE1_R_L, TABLE1_UAV_START
from .sweep import DESCRIPTION as SWEEP_DESCRIPTION
from .sweep import OneLineParser, add_sweep_arguments, sweep_from_args


def _cmd_crlb(args: argparse.Namespace) -> int:
    """Print tr CRLB for the paper's Table 1 start and for the best feasible layout."""
    noise = DistanceDependentNoise.from_sigma0(args.sigma0, args.r0, snr0_db=args.snr0_db)
    const = ConstantNoise(args.sigma0)
    best = uaa(4, TABLE1_R_L, center=TABLE1_EMITTER)
    rows = [
        ("Table 1 start, distance-dependent noise, J1 + J2", crlb_trace(TABLE1_UAV_START, TABLE1_EMITTER, noise)),
        (
            "Table 1 start, distance-dependent noise, J1 only",
            crlb_trace(TABLE1_UAV_START, TABLE1_EMITTER, noise, variance_term=False),
        ),
        ("Table 1 start, constant noise", crlb_trace(TABLE1_UAV_START, TABLE1_EMITTER, const)),
        ("UAA on R_l = 1000 m, distance-dependent noise, J1 + J2", crlb_trace(best, TABLE1_EMITTER, noise)),
    ]
    print(f"M = 4, emitter at (0, 0); sigma0 = {args.sigma0:g} m, r0 = {args.r0:g} m, SNR0 = {args.snr0_db:g} dB")
    print(f"beta = a/(SNR0 r0^2) = {noise.beta:.3e}")
    width = max(len(name) for name, _ in rows)
    print(f"{'geometry':<{width}}  {'tr CRLB [m^2]':>14}  {'RMSE bound [m]':>14}")
    for name, value in rows:
        value = float(value)
        print(f"{name:<{width}}  {value:>14.4e}  {np.sqrt(value):>14.1f}")
    return 0


def _studies():
    import studies

    return studies


def _cmd_study(args: argparse.Namespace) -> int:
    """Run one study with its own options."""
    return int(_studies().load(args.name).main(args.options) or 0)


def _cmd_reproduce(args: argparse.Namespace) -> int:
    """Every study (full scale, or ``--smoke`` with ``--quick``), then the report."""
    st = _studies()
    names = list(st.STUDIES)
    options = ["--headless", "--out", str(args.out), "--seed", str(args.seed)] + (["--smoke"] if args.quick else [])
    walls = {}
    # Every study at the root seed, then the replicated ones at the next two seeds (results/seeds/<seed>/),
    # so the report can say whether a headline verdict holds at every seed.
    jobs = [(name, args.seed, options) for name in names]
    for seed in (args.seed + 1, args.seed + 2):
        out = Path(args.out) / "seeds" / str(seed)
        extra = ["--headless", "--out", str(out), "--seed", str(seed)] + (["--smoke"] if args.quick else [])
        jobs += [(name, seed, extra) for name in st.REPLICATED]
    for name, seed, argv in jobs:
        label = name if seed == args.seed else f"{name} (seed {seed})"
        print(f"tdoa reproduce: {label} ({st.STUDIES[name][0]})", flush=True)
        t0 = time.perf_counter()
        code = int(st.load(name).main(argv) or 0)
        walls[label] = time.perf_counter() - t0
        if code:
            msg = f"tdoa reproduce: study {label} failed (exit {code}); the studies before it are saved"
            print(msg, file=sys.stderr)
            return code
    for name, wall in walls.items():
        print(f"  {name:<32} {wall:7.1f} s")
    if args.no_report:
        return 0
    from .report import build_report

    path = build_report(args.out, args.report_out, bench_json=_bench(args.bench))
    print(f"tdoa reproduce: report {path}")
    return 0


#: Where ``nox -s bench`` writes its JSON; used for the report's performance table when present.
BENCH_JSON = Path("reports/bench/latest.json")


def _bench(path: Path | None) -> Path | None:
    if path is not None:
        return path
    return BENCH_JSON if BENCH_JSON.is_file() else None


def _cmd_report(args: argparse.Namespace) -> int:
    """Build the report from saved results."""
    from .report import build_report

    path = build_report(args.results, args.out, bench_json=_bench(args.bench))
    print(f"tdoa report: wrote {path}")
    return 0


def _rerun_cli() -> str | None:
    beside = Path(sys.executable).with_name("rerun")
    return str(beside) if beside.exists() else shutil.which("rerun")


def _cmd_view(args: argparse.Namespace) -> int:
    """Open ``OUT/NAME/NAME.rrd`` in the Rerun viewer.

    Where no native viewer can open (no ``rerun`` on PATH, no display), one line says how to
    open the file, in a browser too (``rerun --web-viewer PATH``), and the exit code is 0: the
    recording is there, only the window is not (the studies say the same).
    """
    if args.name not in _studies().STUDIES:
        raise ValueError(f"study must be one of {list(_studies().STUDIES)}; got {args.name!r}")
    rrd = Path(args.out) / args.name / f"{args.name}.rrd"
    if not rrd.is_file():
        raise ValueError(f"no recording at {rrd}; run `tdoa study {args.name}` first (or pass --out)")
    from studies import open_hint, viewer_problem

    cli = _rerun_cli()
    if args.print_only and cli is not None:
        print(f"{cli} {rrd}")
        return 0
    if cli is None:
        problem = "the Rerun viewer `rerun` is not installed"
    else:  # the viewer found (maybe beside this interpreter, off PATH) counts as on PATH
        env = {**os.environ, "PATH": os.pathsep.join([str(Path(cli).parent), os.environ.get("PATH", "")])}
        problem = viewer_problem(env)
    if problem is not None:
        print(f"tdoa view: no viewer opened ({problem}); {open_hint(rrd)}")
        return 0
    return subprocess.call([cli, str(rrd)])


BENCH_HELP = "pytest-benchmark JSON for the performance table (default reports/bench/latest.json if present)"


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``tdoa`` command (usage errors: one line, exit 2; its subparsers too)."""
    parser = OneLineParser(prog="tdoa", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("crlb", help="print the CRLB of the paper's Table 1 geometry")
    p.add_argument("--sigma0", type=float, default=10.0, help="range std. dev. [m] at r <= r0 (default 10)")
    p.add_argument("--r0", type=float, default=TABLE1_R_L, help="noise knee r0 [m] (default 1000)")
    p.add_argument("--snr0-db", type=float, default=30.0, help="SNR0 [dB] (default 30)")
    p.set_defaults(func=_cmd_crlb)

    p = sub.add_parser(
        "study",
        help="run one study (tdoa study NAME --help for its options)",
        description="Run one study. Studies: angle_rule, distance_rule, swarm_size, dynamic_emitter, "
        "static_geometry, estimator_efficiency. Options after NAME go to the study "
        "(--runs, --steps, --seed, --out, --smoke, --executor, and Rerun's --headless/--connect/--save/...).",
    )
    p.add_argument("name", help="study name")
    p.add_argument("options", nargs=argparse.REMAINDER, help="the study's own options")
    p.set_defaults(func=_cmd_study)

    p = sub.add_parser("reproduce", help="run every study, then build the report")
    p.add_argument("--quick", action="store_true", help="smoke-sized studies (seconds, not minutes)")
    p.add_argument("--out", type=Path, default=Path("results"), help="results folder (default results/)")
    p.add_argument("--seed", type=int, default=0, help="root seed (default 0)")
    p.add_argument("--report-out", type=Path, default=Path("reports/out"), help="report folder (default reports/out)")
    p.add_argument("--bench", type=Path, default=None, help=BENCH_HELP)
    p.add_argument("--no-report", action="store_true", help="run the studies only")
    p.set_defaults(func=_cmd_reproduce)

    p = sub.add_parser("report", help="build the report from saved results")
    p.add_argument("--results", type=Path, default=Path("results"), help="results folder (default results/)")
    p.add_argument("--out", type=Path, default=Path("reports/out"), help="report folder (default reports/out)")
    p.add_argument("--bench", type=Path, default=None, help=BENCH_HELP)
    p.set_defaults(func=_cmd_report)

    p = sub.add_parser("view", help="open a study's recording in the Rerun viewer")
    p.add_argument("name", help="study name")
    p.add_argument("--out", type=Path, default=Path("results"), help="results folder (default results/)")
    p.add_argument("--print-only", action="store_true", help="print the viewer command instead of running it")
    p.set_defaults(func=_cmd_view)

    p = sub.add_parser(
        "sweep",
        help="run a parameter sweep from a TOML file (checkpointed; --resume continues it)",
        description=SWEEP_DESCRIPTION,  # one paragraph: wrapped to the terminal
    )
    add_sweep_arguments(p)
    p.set_defaults(func=sweep_from_args)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``tdoa`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except ValueError as exc:
        print(f"tdoa: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
