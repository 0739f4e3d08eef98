"""The screenshot tooling (tdoa/screenshots.py): the viewer's address, the skip without Chromium, the viewer
stopped with its child, and report screenshots at the stated widths (where Chromium is installed)."""

from __future__ import annotations

import os
import shutil
import struct
import sys
from pathlib import Path

import pytest

from tdoa import screenshots

HAVE_RERUN = Path(sys.executable).with_name("rerun").exists() or shutil.which("rerun") is not None
BROWSER, MISSING = screenshots.find_browser()


def test_recording_url_is_the_web_viewer_address_of_the_grpc_proxy():
    url = screenshots.recording_url(9091, 9878)
    assert url == "http://127.0.0.1:9091?url=rerun%2Bhttp%3A%2F%2Flocalhost%3A9878%2Fproxy"


def test_without_chromium_it_skips_with_a_message_and_exit_0(monkeypatch, capsys, tmp_path):
    monkeypatch.setattr(screenshots.shutil, "which", lambda name: None)
    assert screenshots.main(["--results", str(tmp_path), "--out", str(tmp_path / "png")]) == 0
    out = capsys.readouterr().out
    assert "skipped: chromium and chromedriver not found" in out and "apt-get install chromium" in out
    assert not (tmp_path / "png").exists()


def test_only_shoots_what_it_names_and_rejects_unknown_names(monkeypatch, capsys, tmp_path):
    """--only takes study names and 'report': a study alone leaves the report unshot, and a name that is
    neither is an error naming it and the valid names, before anything is shot."""
    results, report = tmp_path / "results", tmp_path / "index.html"
    for study in ("angle_rule", "swarm_size"):
        (results / study).mkdir(parents=True)
        (results / study / f"{study}.rrd").write_bytes(b"")
    report.write_text("<html></html>")
    shot = []
    monkeypatch.setattr(screenshots, "find_browser", lambda: (object(), None))
    monkeypatch.setattr(screenshots, "shoot_recordings", lambda b, rrds, out, wait_s: shot.extend(r.stem for r in rrds))
    monkeypatch.setattr(screenshots, "shoot_report", lambda b, html, out: shot.append("report"))
    common = ["--results", str(results), "--report", str(report), "--out", str(tmp_path / "png")]
    assert screenshots.main([*common, "--only", "swarm_size"]) == 0 and shot == ["swarm_size"]
    shot.clear()
    assert screenshots.main([*common, "--only", "report"]) == 0 and shot == ["report"]
    shot.clear()
    assert screenshots.main(common) == 0 and shot == ["angle_rule", "swarm_size", "report"]
    shot.clear()
    assert screenshots.main([*common, "--only", "swarm_size", "swarmsize"]) == 1 and shot == []
    err = capsys.readouterr().err
    assert "--only swarmsize: no such recording" in err and "angle_rule, swarm_size, report" in err


def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    return True


@pytest.mark.skipif(not HAVE_RERUN, reason="the rerun CLI is not installed")
def test_the_served_viewer_and_its_child_stop_on_exit(tmp_path):
    """`rerun` is a wrapper around the viewer binary: leaving the context stops both (the process group)."""
    import rerun as rr

    rrd = tmp_path / "tiny.rrd"
    rec = rr.RecordingStream("tdoa_test", recording_id="tiny", send_properties=False)
    rec.save(rrd)
    rec.log("p", rr.Points2D([[0.0, 0.0]]), static=True)
    rec.flush()
    rec.disconnect()
    with screenshots.serve_recording(rrd, web_port=9191, grpc_port=9978) as url:
        assert "9191" in url and screenshots.port_in_use(9191) and screenshots.port_in_use(9978)
        pgids = {os.getpgid(int(p.name)) for p in Path("/proc").glob("[0-9]*") if _cmdline_has(p, "9978")}
        assert pgids
    assert not any(_group_alive(g) for g in pgids)
    assert not screenshots.port_in_use(9191) and not screenshots.port_in_use(9978)


def _cmdline_has(proc: Path, text: str) -> bool:
    try:
        return text in (proc / "cmdline").read_bytes().decode(errors="replace")
    except OSError:
        return False


def _png_size(path: Path) -> tuple[int, int]:
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">II", head[16:24])


@pytest.mark.skipif(BROWSER is None, reason=f"headless Chromium unavailable: {MISSING}")
def test_report_screenshots_have_the_stated_widths_and_the_whole_page(tmp_path, capsys):
    html = tmp_path / "index.html"
    html.write_text("<html><body style='margin:0'>" + "<p>row</p>" * 200 + "</body></html>")
    pngs = screenshots.shoot_report(BROWSER, html, tmp_path / "png")
    assert [p.name for p in pngs] == ["report-desktop.png", "report-narrow.png"]
    for png, width in zip(pngs, screenshots.REPORT_WIDTHS.values(), strict=True):
        w, h = _png_size(png)
        assert w == width and h > 3000, (png.name, w, h)  # 200 paragraphs: the whole page, not one window
    assert "scrolls sideways" not in capsys.readouterr().out


@pytest.mark.skipif(BROWSER is None, reason=f"headless Chromium unavailable: {MISSING}")
def test_a_page_taller_than_one_capture_is_shot_in_distinct_tiles(tmp_path, capsys):
    """Past 8192 px one software-rendered capture repeats the page's top; the page comes in tiles instead,
    each at most TILE_HEIGHT, together as tall as the page, each showing its own part (the rows are numbered, so
    a tile that repeats another is byte-identical to it)."""
    html = tmp_path / "index.html"
    html.write_text("<html><body style='margin:0'>" + "".join(f"<p>row {i}</p>" for i in range(600)) + "</body></html>")
    pngs = screenshots.shoot_report(BROWSER, html, tmp_path / "png", widths={"desktop": 1500})
    assert [p.name for p in pngs] == ["report-desktop.png", "report-desktop-2.png", "report-desktop-3.png"]
    sizes = [_png_size(p) for p in pngs]
    assert all(w == 1500 and h <= screenshots.TILE_HEIGHT for w, h in sizes), sizes
    assert sizes[0][1] == sizes[1][1] == screenshots.TILE_HEIGHT
    assert sum(h for _, h in sizes) > 2 * screenshots.TILE_HEIGHT
    assert len({p.read_bytes() for p in pngs}) == 3
    assert "in 3 tiles" in capsys.readouterr().out
