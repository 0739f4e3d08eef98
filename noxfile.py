"""Sessions for the tdoa suite. ``nox -l`` lists them; ``nox -s NAME`` runs one.

The README's two commands are ``nox -s reproduce`` (the main job: every study, then the
report) and ``nox -s tests`` (the whole test suite). ``report`` rebuilds the report from
saved results; ``bench`` writes the benchmark JSON the report's performance table reads;
``screenshots`` renders the recordings and the report in headless Chromium.
"""

from __future__ import annotations

import os
import shutil

import nox

nox.options.default_venv_backend = "venv"
nox.options.reuse_venv = "yes"
nox.options.sessions = ["lint", "tests"]


@nox.session
def tests(session: nox.Session) -> None:
    """Run the whole test suite (theorem regression tests included; benchmarks skipped)."""
    session.install("-e", ".[test]")
    env = {"HYPOTHESIS_PROFILE": "ci" if os.environ.get("CI") else "dev"}
    session.run("pytest", *session.posargs, env=env)


@nox.session
def lint(session: nox.Session) -> None:
    """Check style and common bugs with ruff."""
    session.install("ruff>=0.6")
    session.run("ruff", "check", ".")
    session.run("ruff", "format", "--check", ".")


@nox.session
def bench(session: nox.Session) -> None:
    """Run the pytest-benchmark suite in tests/benchmarks and save JSON to reports/bench/."""
    session.install("-e", ".[test]")
    os.makedirs("reports/bench", exist_ok=True)
    session.run(
        "pytest",
        "tests/benchmarks",
        "-o",
        "addopts=",
        "--benchmark-only",
        "--benchmark-json=reports/bench/latest.json",
        "--benchmark-columns=min,median,mean,stddev,rounds",
        *session.posargs,
    )


BENCH_JSON = "reports/bench/latest.json"


def _bench_args() -> list[str]:
    """``--bench`` for the report's performance table when ``nox -s bench`` has written its JSON."""
    return ["--bench", BENCH_JSON] if os.path.exists(BENCH_JSON) else []


@nox.session
def reproduce(session: nox.Session) -> None:
    """The main job: every study of the paper at full scale into results/, then the report in reports/out/.

    ``nox -s reproduce -- --quick`` runs smoke-sized studies instead (seconds).
    """
    session.install("-e", ".")
    session.run("tdoa", "reproduce", *_bench_args(), *session.posargs)


@nox.session
def report(session: nox.Session) -> None:
    """The report alone, from the saved results in results/ (it never re-simulates)."""
    session.install("-e", ".")
    session.run("tdoa", "report", *_bench_args(), *session.posargs)


@nox.session
def screenshots(session: nox.Session) -> None:
    """PNGs of every results/*/*.rrd in the Rerun web viewer and of reports/out/index.html (desktop and narrow).

    Writes reports/out/screenshots/. Needs Debian's chromium and chromedriver on PATH
    (``apt-get install chromium chromium-driver``); skipped with a message without them.
    ``nox -s screenshots -- --wait 60`` gives the viewer longer to load (default 30 s, plus 12 s per MB);
    ``nox -s screenshots -- --only distance_rule report`` shoots just those (study names and ``report``).
    """
    missing = [name for name in ("chromium", "chromedriver") if shutil.which(name) is None]
    if "chromium" in missing and shutil.which("chromium-browser"):
        missing.remove("chromium")
    if missing:
        session.skip(f"{' and '.join(missing)} not found on PATH; on Debian: apt-get install chromium chromium-driver")
    session.install("-e", ".[screenshots]")
    session.run("python", "-m", "tdoa.screenshots", *session.posargs)
