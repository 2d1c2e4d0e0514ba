"""``medideform gui`` refuses what it cannot show before any window opens: one line on stderr,
exit 2 (real subprocesses; the checks need no display, so none of these ever opens a window)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

LIVER = Path(__file__).resolve().parents[1] / "data" / "meshes" / "liver_sofa.vtk"


def gui(
    *args: str, env: dict | None = None, drop: tuple[str, ...] = ()
) -> subprocess.CompletedProcess:
    e = {k: v for k, v in os.environ.items() if k not in drop}
    e.update(env or {})
    return subprocess.run(
        [sys.executable, "-m", "medideform", "gui", *args],
        capture_output=True,
        text=True,
        timeout=120,
        env=e,
    )


def one_error_line(out: subprocess.CompletedProcess) -> str:
    assert out.returncode == 2, (out.returncode, out.stderr)
    lines = out.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("medideform: error: "), out.stderr
    assert "Traceback" not in out.stderr and out.stdout == ""
    return lines[0]


@pytest.fixture
def inputs(tmp_path: Path) -> dict[str, Path]:
    fifo = tmp_path / "pipe.vtk"
    os.mkfifo(fifo)
    blocker = tmp_path / "plain.txt"
    blocker.write_text("x")
    loop = tmp_path / "loop.vtk"
    loop.symlink_to(loop)
    return {
        "missing": tmp_path / "nope.vtk",
        "fifo": fifo,
        "device": Path("/dev/zero"),
        "folder": tmp_path,
        "not_a_dir": blocker / "liver.vtk",
        "symlink_loop": loop,
    }


EXPECTED = {
    "missing": "does not exist",
    "fifo": "is a pipe (FIFO), not a regular file",
    "device": "is a device, not a regular file",
    "folder": "is a folder, not a regular file",
    "not_a_dir": "Not a directory",
    "symlink_loop": "Too many levels of symbolic links",
}


@pytest.mark.parametrize("case", sorted(EXPECTED))
def test_a_bad_file_is_refused_before_the_window(inputs, case):
    line = one_error_line(gui(str(inputs[case])))
    assert EXPECTED[case] in line and str(inputs[case].name) in line


def test_a_misspelt_motion_is_refused_with_a_suggestion():
    line = one_error_line(gui(str(LIVER), "--motion", "heartbeet"))
    assert "unknown motion 'heartbeet' (did you mean 'heartbeat'?)" in line
    assert "available: breathing, heartbeat, keyframes, learned, stomach" in line


def test_a_broken_plugin_motion_says_why(tmp_path):
    (tmp_path / "broken.py").write_text("raise RuntimeError('needs a licence file')\n")
    line = one_error_line(
        gui(str(LIVER), "--motion", "broken", env={"MEDIDEFORM_PLUGIN_PATH": str(tmp_path)})
    )
    assert "motion 'broken' could not be loaded: RuntimeError: needs a licence file" in line


@pytest.mark.parametrize(
    "args, fragment",
    [
        (
            ["--size", "100000x100000"],
            "--size 100000x100000: width and height must be from 200 to 8192",
        ),
        (["--size", "big"], "use WIDTHxHEIGHT"),
        (["--size", "10x10"], "must be from 200"),
        (["--quit-after", "nan"], "--quit-after nan: give a positive number of seconds"),
        (["--quit-after", "inf"], "--quit-after inf"),
        (["--quit-after", "0"], "--quit-after 0"),
        (["--quit-after", "1e12"], "up to 86400"),
        (["--time", "nan"], "--time nan"),
    ],
)
def test_sizes_and_times_are_checked_like_the_cli(args, fragment):
    assert fragment in one_error_line(gui(str(LIVER), *args))


def test_no_display_says_how_to_get_one():
    line = one_error_line(gui(str(LIVER), drop=("DISPLAY", "WAYLAND_DISPLAY", "QT_QPA_PLATFORM")))
    assert "there is no display (DISPLAY is not set)" in line
    assert "xvfb-run -a medideform gui" in line


def test_a_display_that_is_gone_is_caught_before_qt_aborts():
    line = one_error_line(
        gui(str(LIVER), env={"DISPLAY": ":987"}, drop=("WAYLAND_DISPLAY", "QT_QPA_PLATFORM"))
    )
    assert "the display :987 does not accept connections" in line and "xvfb-run" in line
