"""Screenshots of the recordings (Rerun web viewer) and of the HTML report, in headless Chromium.

``python -m tdoa.screenshots`` (``nox -s screenshots``) writes, into ``reports/out/screenshots/``:

* ``<study>.png``: each ``results/<study>/<study>.rrd`` as the Rerun web viewer opens it
  (default blueprint, window 1600 x 1000), served by ``rerun --web-viewer`` one at a time;
* ``report-desktop.png`` (1500 px wide) and ``report-narrow.png`` (400 px wide): the whole
  page ``reports/out/index.html`` (up to 48000 px tall), in tiles of at most 8000 px
  (``report-desktop.png``, ``report-desktop-2.png``, ...: headless Chromium repeats the top of the
  page below 8192 px in one capture), with a note on stdout when the page is wider than the
  window, has no viewport meta tag for phones, or was cut.

It needs Debian's ``chromium`` and ``chromedriver`` (``apt-get install chromium chromium-driver``)
and selenium (``pip install "tdoa[screenshots]"``); without them it says what is missing and
exits 0 (skipped). The web viewer's WebAssembly takes tens of seconds to load in software
rendering, hence ``--wait`` (seconds after opening a recording, default 30), plus
:data:`WAIT_PER_MB` seconds per megabyte of the recording (the viewer streams it in after its
layout: a 3.2 MB recording still showed empty views after 30 s).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import quote

__all__ = [
    "REPORT_NAME",
    "REPORT_WIDTHS",
    "VIEWER_WINDOW",
    "Browser",
    "find_browser",
    "main",
    "port_in_use",
    "recording_url",
    "serve_recording",
    "shoot_recordings",
    "shoot_report",
]

#: Extra seconds the web viewer gets per megabyte of a recording, on top of ``wait_s``.
WAIT_PER_MB = 12.0
#: Window of the viewer screenshots [px]: (width, height).
VIEWER_WINDOW = (1600, 1000)
#: Report screenshots: file suffix -> window width [px].
REPORT_WIDTHS = {"desktop": 1500, "narrow": 400}
#: The ``--only`` name of the report.
REPORT_NAME = "report"
#: Tallest report page captured [px]; below it the page is cut (a note says so).
MAX_PAGE_HEIGHT = 48000
#: Tallest single capture [px]: software-rendered Chromium repeats the page's top past 8192 px.
TILE_HEIGHT = 8000


@dataclass(frozen=True)
class Browser:
    """Paths of the Chromium binary and of its chromedriver."""

    chromium: str
    chromedriver: str


def find_browser() -> tuple[Browser | None, str]:
    """Chromium, chromedriver and selenium, or ``None`` and what is missing (one sentence)."""
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    driver = shutil.which("chromedriver")
    missing = [name for name, path in (("chromium", chromium), ("chromedriver", driver)) if path is None]
    if missing:
        return None, (f"{' and '.join(missing)} not found on PATH; on Debian: apt-get install chromium chromium-driver")
    try:
        import selenium  # noqa: F401
    except ImportError:
        return None, 'selenium is not installed; pip install "tdoa[screenshots]"'
    return Browser(chromium, driver), ""


def _rerun_cli() -> str | None:
    beside = Path(sys.executable).with_name("rerun")
    return str(beside) if beside.exists() else shutil.which("rerun")


def recording_url(web_port: int, grpc_port: int) -> str:
    """The web viewer's address that opens what ``rerun --web-viewer --port grpc_port`` serves."""
    return f"http://127.0.0.1:{web_port}?url=" + quote(f"rerun+http://localhost:{grpc_port}/proxy", safe="")


def _wait_for_port(port: int, proc: subprocess.Popen, timeout: float) -> None:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if proc.poll() is not None:
            raise RuntimeError(f"the rerun web viewer exited with status {proc.returncode} before serving")
        with contextlib.suppress(OSError), socket.create_connection(("127.0.0.1", port), timeout=0.5):
            return
        time.sleep(0.2)
    raise RuntimeError(f"the rerun web viewer did not listen on port {port} within {timeout:g} s")


@contextlib.contextmanager
def serve_recording(rrd: Path, *, web_port: int = 9091, grpc_port: int = 9878) -> Iterator[str]:
    """Serve ``rrd`` with ``rerun --web-viewer`` and yield its URL; the viewer is stopped by its pid on exit."""
    cli = _rerun_cli()
    if cli is None:
        raise RuntimeError("the rerun CLI is not installed (pip install rerun-sdk)")
    for port in (web_port, grpc_port):
        if port_in_use(port):
            raise RuntimeError(f"port {port} is already in use; another viewer would answer in place of this one")
    args = [cli, "--web-viewer", "--web-viewer-port", str(web_port), "--port", str(grpc_port), str(rrd)]
    # A session of its own: the ``rerun`` entry point is a wrapper whose child is the viewer, and
    # stopping the session's process group (id = the wrapper's pid) stops both.
    proc = subprocess.Popen(
        args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL, start_new_session=True
    )
    try:
        _wait_for_port(web_port, proc, timeout=30.0)
        _wait_for_port(grpc_port, proc, timeout=30.0)
        yield recording_url(web_port, grpc_port)
    finally:
        _stop_group(proc)


def _stop_group(proc: subprocess.Popen) -> None:
    """SIGTERM, then SIGKILL, to the process group led by ``proc``; waits until its ports are free."""
    for sig in (signal.SIGTERM, signal.SIGKILL):
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, sig)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            continue
        t0 = time.monotonic()
        while _group_alive(proc.pid) and time.monotonic() - t0 < 10:
            time.sleep(0.1)
        if not _group_alive(proc.pid):
            return


def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    return True


def port_in_use(port: int) -> bool:
    """Whether something accepts TCP connections on 127.0.0.1:``port``."""
    with contextlib.suppress(OSError), socket.create_connection(("127.0.0.1", port), timeout=0.5):
        return True
    return False


@contextlib.contextmanager
def _driver(browser: Browser, width: int, height: int):
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = browser.chromium
    for arg in ("--headless=new", "--no-sandbox", "--enable-unsafe-swiftshader", "--use-angle=swiftshader"):
        options.add_argument(arg)
    options.add_argument(f"--window-size={width},{height}")
    driver = webdriver.Chrome(service=Service(browser.chromedriver), options=options)
    try:
        yield driver
    finally:
        driver.quit()


def shoot_recordings(
    browser: Browser, rrds: Sequence[Path], out_dir: Path, *, wait_s: float = 30.0, window=VIEWER_WINDOW
) -> list[Path]:
    """One PNG per recording, ``out_dir/<stem>.png``, as the web viewer shows it ``wait_s`` (plus
    :data:`WAIT_PER_MB` per megabyte of the file) after opening."""
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for rrd in rrds:
        png = out_dir / f"{rrd.stem}.png"
        with serve_recording(rrd) as url, _driver(browser, *window) as driver:
            driver.get(url)
            time.sleep(wait_s + WAIT_PER_MB * rrd.stat().st_size / 1e6)
            driver.save_screenshot(str(png))
        print(f"tdoa screenshots: {png} ({rrd})", flush=True)
        written.append(png)
    return written


def shoot_report(browser: Browser, html: Path, out_dir: Path, *, widths=REPORT_WIDTHS) -> list[Path]:
    """The whole report page at each width of ``widths``: ``out_dir/report-<name>.png``, and
    ``report-<name>-2.png``, ... for the parts of a page taller than :data:`TILE_HEIGHT`.

    Prints a warning line when the page is wider than the window (horizontal scrolling).
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for name, width in widths.items():
        for old in out_dir.glob(f"report-{name}-*.png"):  # tiles of a longer page shot before
            old.unlink()
        with _driver(browser, max(width, 800), 1000) as driver:
            # The viewport through DevTools: a headless window has a minimum width above 400 px.
            # Not mobile emulation: that lays out a page without a viewport meta tag 980 px wide.
            metrics = {"width": width, "height": 1000, "deviceScaleFactor": 1, "mobile": False}
            driver.execute_cdp_cmd("Emulation.setDeviceMetricsOverride", metrics)
            driver.get(html.resolve().as_uri())
            time.sleep(1.0)
            height = int(driver.execute_script("return document.documentElement.scrollHeight"))
            scroll_width = int(driver.execute_script("return document.documentElement.scrollWidth"))
            inner = int(driver.execute_script("return document.documentElement.clientWidth"))
            viewport_meta = bool(driver.execute_script("return !!document.querySelector('meta[name=viewport]')"))
            shown = min(max(height, 600), MAX_PAGE_HEIGHT)
            pngs = []
            for k, top in enumerate(range(0, shown, TILE_HEIGHT)):
                png = out_dir / (f"report-{name}.png" if k == 0 else f"report-{name}-{k + 1}.png")
                metrics["height"] = min(TILE_HEIGHT, shown - top)
                driver.execute_cdp_cmd("Emulation.setDeviceMetricsOverride", metrics)
                driver.set_window_size(max(width, 800), metrics["height"])
                driver.execute_script(f"window.scrollTo(0, {top})")
                time.sleep(0.5)
                driver.save_screenshot(str(png))
                pngs.append(png)
        wide = scroll_width > inner
        note = f"; page is {scroll_width} px wide in a {inner} px window (scrolls sideways)" if wide else ""
        if width < 800 and not viewport_meta:
            note += "; no <meta name=viewport>: phones lay it out 980 px wide and shrink it"
        if height > shown:
            note += f"; page is {height} px tall, cut at {shown} px"
        parts = f" in {len(pngs)} tiles" if len(pngs) > 1 else ""
        print(f"tdoa screenshots: {pngs[0]} ({html} at {width} px{parts}{note})", flush=True)
        written.extend(pngs)
    return written


def build_parser() -> argparse.ArgumentParser:
    """The parser of ``python -m tdoa.screenshots``."""
    p = argparse.ArgumentParser(prog="python -m tdoa.screenshots", description=__doc__.split("\n\n")[0])
    p.add_argument("--results", type=Path, default=Path("results"), help="folder of <study>/<study>.rrd (results/)")
    p.add_argument("--report", type=Path, default=Path("reports/out/index.html"), help="the HTML report")
    p.add_argument("--out", type=Path, default=Path("reports/out/screenshots"), help="PNG folder")
    wait_help = f"seconds the web viewer gets to load a recording (30), plus {WAIT_PER_MB:g} per MB of it"
    p.add_argument("--wait", type=float, default=30.0, help=wait_help)
    only_help = "what to shoot: study names and/or 'report' (default: every recording and the report)"
    p.add_argument("--only", nargs="+", default=None, metavar="NAME", help=only_help)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Shoot every recording and the report; 0 also when skipped (Chromium missing), 1 when nothing to shoot."""
    args = build_parser().parse_args(argv)
    browser, missing = find_browser()
    if browser is None:
        print(f"tdoa screenshots: skipped: {missing}", flush=True)
        return 0
    rrds = sorted(args.results.glob("*/*.rrd"))
    report = args.only is None or REPORT_NAME in args.only
    if args.only is not None:
        unknown = sorted(set(args.only) - {r.stem for r in rrds} - {REPORT_NAME})
        if unknown:
            known = ", ".join([*(r.stem for r in rrds), REPORT_NAME])
            print(f"tdoa screenshots: --only {' '.join(unknown)}: no such recording in {args.results} "
                  f"(expected some of: {known})", file=sys.stderr)  # fmt: skip
            return 1
        rrds = [r for r in rrds if r.stem in args.only]
    if not rrds and not (report and args.report.is_file()):
        print(f"tdoa screenshots: nothing to shoot: no {args.results}/*/*.rrd and no {args.report}", file=sys.stderr)
        return 1
    shoot_recordings(browser, rrds, args.out, wait_s=args.wait)
    if report and args.report.is_file():
        shoot_report(browser, args.report, args.out)
    elif report:
        print(f"tdoa screenshots: no report at {args.report} (tdoa report builds it); report not shot", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
