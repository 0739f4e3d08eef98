"""``python -m tdoa.report``: build the reproduction report from saved results."""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from .build import build_report


def main(argv: Sequence[str] | None = None) -> int:
    """Parse the arguments, build the report, print where it went."""
    parser = argparse.ArgumentParser(
        prog="python -m tdoa.report",
        description="Build reports/out/index.html (self-contained) and report.md from saved study results; "
        "never simulates. Missing studies are reported as not run.",
    )
    parser.add_argument("--results", type=Path, default=Path("results"), help="results folder (default results/)")
    parser.add_argument("--out", type=Path, default=Path("reports/out"), help="output folder (default reports/out/)")
    parser.add_argument(
        "--bench",
        type=Path,
        default=Path("reports/bench/latest.json"),
        help="pytest-benchmark JSON from `nox -s bench` (default reports/bench/latest.json; skipped if absent)",
    )
    parser.add_argument(
        "--errata", type=Path, default=None, help="errata Markdown (default: the checkout's reports/errata.md)"
    )
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    index = build_report(args.results, args.out, bench_json=args.bench, errata_md=args.errata)
    print(f"report: wrote {index} and {index.with_name('report.md')} in {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
