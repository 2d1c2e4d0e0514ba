"""``medideform motions``: the real console script, run as a user would."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from motion_helpers import BROKEN, GOOD, write

from medideform.cli import main

EXE = Path(sys.executable).with_name("medideform")


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([str(EXE), "motions", *args], capture_output=True, text=True, timeout=300)


def test_lists_every_motion_with_period_and_parameter_table():
    out = run()
    assert out.returncode == 0, out.stderr
    text = out.stdout
    for name, period in (
        ("breathing", "4"),
        ("heartbeat", "0.833"),
        ("keyframes", "4"),
        ("stomach", "20"),
    ):
        header = next(line for line in text.splitlines() if line.startswith(f"{name} - "))
        assert f"period {period} s" in header
    lines = text.splitlines()
    rate = next(line for line in lines if line.split()[:1] == ["rate"] and "bpm" in line)
    assert rate.split()[:4] == ["rate", "72", "30..200", "bpm"] and "Heart rate." in rate
    assert any(line.split()[:4] == ["torsion", "15", "0..40", "deg"] for line in lines)
    assert any(line.split()[:3] == ["superior_axis", "+z", "+x|-x|+y|-y|+z|-z"] for line in lines)
    assert sum(line.split()[:3] == ["amplitude", "1", "0..2"] for line in lines) == 5
    assert out.stderr == ""


def test_json_output_matches_the_motions():
    out = run("--json")
    data = json.loads(out.stdout)
    names = [m["name"] for m in data["motions"]]
    assert names == ["breathing", "heartbeat", "keyframes", "learned", "stomach"]
    heart = data["motions"][1]
    assert heart["period_s"] == 60 / 72
    rate = heart["parameters"][0]
    assert rate == {
        "name": "rate",
        "kind": "float",
        "default": 72.0,
        "minimum": 30.0,
        "maximum": 200.0,
        "unit": "bpm",
        "choices": [],
        "help": "Heart rate.",
    }
    assert data["problems"] == []


def test_plugin_dir_adds_motions_and_reports_broken_ones(tmp_path, capsys):
    folder = write(
        tmp_path / "mine", {"wobble": GOOD.format(name="wobble"), "raises": BROKEN["raises"]}
    )
    assert main(["motions", "--plugin-dir", str(folder)]) == 0
    captured = capsys.readouterr()
    assert "wobble - Wobble  (period 3 s at the defaults)" in captured.out
    assert "sway" in captured.out and "mm" in captured.out
    assert "Skipped plugins:" in captured.err
    assert "raises: motion 'raises': positions() raised RuntimeError: boom" in captured.err
