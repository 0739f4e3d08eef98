"""The tdoa command line."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from tdoa import cli
from tdoa.cli import main


def test_crlb_command_prints_table1_values(capsys):
    """`tdoa crlb` prints the Table 1 start bounds (2.9983e+07, 1.7034e+11, 1.3826e+09) and the UAA's 100 m^2."""
    assert main(["crlb"]) == 0
    out = capsys.readouterr().out
    for value in ("2.9983e+07", "1.7034e+11", "1.3826e+09", "1.0000e+02"):
        assert value in out


def test_bad_flag_value_exits_2_with_message():
    """A bad value gets one clear line naming it and exit code 2."""
    proc = subprocess.run([sys.executable, "-m", "tdoa", "crlb", "--sigma0", "-3"], capture_output=True, text=True)
    assert proc.returncode == 2
    assert "sigma0 must be a finite number > 0" in proc.stderr


def _recording(tmp_path: Path) -> Path:
    """A results folder holding an angle_rule recording (its content is not read by `tdoa view`)."""
    rrd = tmp_path / "angle_rule" / "angle_rule.rrd"
    rrd.parent.mkdir()
    rrd.write_bytes(b"")
    return rrd


def _no_spawn(*args, **kwargs):
    raise AssertionError(f"no viewer may be spawned here; got {args}")


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="a display is required only on Linux and the BSDs")
def test_view_without_a_display_prints_the_web_viewer_command(tmp_path, monkeypatch, capsys):
    """`tdoa view` with no display: exit 0 and one line holding `rerun --web-viewer PATH`, no viewer spawned."""
    rrd = _recording(tmp_path)
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(subprocess, "call", _no_spawn)
    assert main(["view", "angle_rule", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert out.count("\n") == 1 and "no display" in out
    assert f"--web-viewer {rrd}" in out


def test_view_without_rerun_prints_the_web_viewer_command(tmp_path, monkeypatch, capsys):
    """`tdoa view` with no `rerun` anywhere (display or not): exit 0, one line with the web-viewer command."""
    rrd = _recording(tmp_path)
    monkeypatch.setenv("DISPLAY", ":0")
    monkeypatch.setattr(cli, "_rerun_cli", lambda: None)
    monkeypatch.setattr(subprocess, "call", _no_spawn)
    assert main(["view", "angle_rule", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert out.count("\n") == 1 and "not installed" in out
    assert f"--web-viewer {rrd}" in out


@pytest.mark.skipif(sys.platform == "win32", reason="a shell-script stand-in for the viewer")
def test_view_with_a_display_runs_the_viewer(tmp_path, monkeypatch):
    """With a display and the viewer found, `tdoa view` runs it on the recording and returns its exit code."""
    rrd = _recording(tmp_path)
    fake = tmp_path / "bin" / "rerun"  # an executable `rerun` off PATH, as beside a venv's interpreter
    fake.parent.mkdir()
    fake.write_text("#!/bin/sh\n")
    fake.chmod(0o755)
    monkeypatch.setattr(cli, "_rerun_cli", lambda: str(fake))
    monkeypatch.setenv("DISPLAY", ":0")
    calls = []
    monkeypatch.setattr(subprocess, "call", lambda argv: calls.append(argv) or 7)
    assert main(["view", "angle_rule", "--out", str(tmp_path)]) == 7
    assert calls == [[str(fake), str(rrd)]]
