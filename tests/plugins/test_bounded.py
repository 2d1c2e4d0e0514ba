"""Bounded plugins: a plugin that hangs, exits, crashes or raises KeyboardInterrupt on import is
reported by name and skipped; a motion stuck mid-cycle is stopped at its time limit; the
command line says why a requested motion is unavailable, in one line."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from motion_helpers import BUILTINS, GOOD, write

from medideform.core.motion import MotionContractError, MotionTimeoutError, time_limit_s
from medideform.errors import MotionError
from medideform.plugins import PLUGIN_PATH_ENV, PLUGIN_TIME_LIMIT_ENV, discover_motions, get_motion

#: A wobble whose positions() never returns in the second half of its cycle (check() samples
#: t = 0 and 0.37 of the period, so discovery accepts it).
STUCK_MID_CYCLE = GOOD.format(name="stuck").replace(
    "    out = rest_controls.copy()",
    "    if (t % PERIOD) > 0.5 * PERIOD:\n        while True:\n            pass\n"
    "    out = rest_controls.copy()",
)

HOSTILE = {
    "loops": "while True:\n    pass\n",
    "sleeps": "import time\ntime.sleep(3600)\n",
    "interrupts": "raise KeyboardInterrupt\n",
    "kills": "import os\nos._exit(7)\n",
    "segfaults": "import ctypes\nctypes.string_at(0)\n",
}


@pytest.fixture
def short_limits(monkeypatch):
    monkeypatch.setenv(PLUGIN_TIME_LIMIT_ENV, "4")
    monkeypatch.setenv("MEDIDEFORM_MOTION_TIMEOUT_S", "0.5")


def test_hostile_plugins_are_reported_and_the_rest_load(tmp_path, short_limits):
    folder = write(tmp_path / "mine", {**HOSTILE, "wobble": GOOD.format(name="wobble")})
    motions, problems = discover_motions([folder])
    assert set(motions) == BUILTINS | {"wobble"}
    by_name = {p.name: p.reason for p in problems}
    assert set(by_name) == set(HOSTILE)
    assert "took longer than 4 s" in by_name["loops"]
    assert "took longer than 4 s" in by_name["sleeps"]
    assert by_name["interrupts"].startswith("KeyboardInterrupt")
    assert "exit code 7" in by_name["kills"]
    assert "ended the process" in by_name["segfaults"]
    assert all("\n" not in r for r in by_name.values())
    # None of them was imported into this process.
    assert not [m for m in sys.modules if m.startswith("medideform_plugin_") and m[18:] in HOSTILE]


def test_a_plugins_own_keyboard_interrupt_is_a_failure_in_process_too(tmp_path, monkeypatch):
    """Should a plugin pass the child's check and then raise on the real import, it is still
    a reported failure (a plugin that behaves differently the second time)."""
    flag = tmp_path / "second"
    code = (
        f"import pathlib\np = pathlib.Path({str(flag)!r})\n"
        "if p.exists():\n    raise KeyboardInterrupt\np.write_text('x')\n"
        + GOOD.format(name="twice")
    )
    folder = write(tmp_path / "mine", {"twice": code})
    # The child creates the flag file and passes; the in-process import then raises.
    motions, problems = discover_motions([folder])
    assert "twice" not in motions
    assert [(p.name, p.reason.split(":")[0]) for p in problems] == [("twice", "KeyboardInterrupt")]


def test_a_motion_stuck_mid_cycle_is_stopped(tmp_path, short_limits):
    folder = write(tmp_path / "mine", {"stuck": STUCK_MID_CYCLE})
    motions, problems = discover_motions([folder])
    assert problems == [] and time_limit_s() == 0.5
    stuck = motions["stuck"]
    rest = np.array(
        [[x, y, z] for z in (-2, 2) for y in (-2, 2) for x in (-2, 2)] + [[0, 0, 0]], float
    )
    hull = np.arange(9) < 8
    assert stuck.positions(rest, hull, 0.1).shape == (9, 3)
    t0 = time.monotonic()
    with pytest.raises(
        MotionTimeoutError, match=r"positions\(\) ran longer than 0.5 s .*stuck\.py"
    ):
        stuck.positions(rest, hull, 2.0)
    assert time.monotonic() - t0 < 30  # stopped, not hung (a generous bound, not a benchmark)
    # From now on it fails at once, with the same message, at any time of the cycle.
    with pytest.raises(MotionTimeoutError, match="ran longer than"):
        stuck.positions(rest, hull, 0.1)


def test_a_motion_stuck_on_a_worker_thread_is_stopped(tmp_path, short_limits):
    folder = write(tmp_path / "mine", {"stuck": STUCK_MID_CYCLE})
    stuck = discover_motions([folder])[0]["stuck"]
    rest = np.array(
        [[x, y, z] for z in (-2, 2) for y in (-2, 2) for x in (-2, 2)] + [[0, 0, 0]], float
    )
    hull = np.arange(9) < 8
    caught: list[BaseException] = []

    def work() -> None:
        try:
            stuck.positions(rest, hull, 2.0)
        except BaseException as exc:  # noqa: BLE001 - the test inspects what arrived
            caught.append(exc)

    th = threading.Thread(target=work)
    th.start()
    th.join(60)
    assert not th.is_alive()
    assert len(caught) == 1 and isinstance(caught[0], MotionTimeoutError)


def test_get_motion_says_why_a_motion_is_unavailable(tmp_path, short_limits):
    folder = write(
        tmp_path / "mine", {**HOSTILE, "raises_on_import": "raise RuntimeError('no licence')\n"}
    )
    with pytest.raises(MotionError) as info:
        get_motion("loops", [folder])
    assert "motion 'loops' could not be loaded: took longer than 4 s" in str(info.value)
    assert "loops.py" in str(info.value)
    with pytest.raises(MotionError, match="could not be loaded: RuntimeError: no licence"):
        get_motion("raises_on_import", [folder])
    with pytest.raises(
        MotionError, match=r"unknown motion 'heartbeet' \(did you mean 'heartbeat'\?\)"
    ):
        get_motion("heartbeet", [folder])


def run_cli(
    *args: str, env: dict | None = None, timeout: float = 300
) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "medideform", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env={**os.environ, **(env or {})},
    )


def test_cli_motions_and_animate_survive_hostile_plugins(tmp_path):
    folder = write(
        tmp_path / "mine",
        {"loops": HOSTILE["loops"], "interrupts": HOSTILE["interrupts"], "stuck": STUCK_MID_CYCLE},
    )
    env = {
        PLUGIN_PATH_ENV: str(folder),
        PLUGIN_TIME_LIMIT_ENV: "4",
        "MEDIDEFORM_MOTION_TIMEOUT_S": "0.5",
    }
    out = run_cli("motions", env=env)
    assert out.returncode == 0, out.stderr
    assert "heartbeat" in out.stdout and "stuck" in out.stdout
    assert "loops: took longer than 4 s" in out.stderr
    assert "interrupts: KeyboardInterrupt" in out.stderr

    mesh = Path(__file__).resolve().parents[1] / "data" / "meshes" / "liver_sofa.vtk"
    out = run_cli("animate", str(mesh), "--motion", "loops", "--frames", "2", env=env)
    assert out.returncode == 2
    assert out.stderr.count("\n") == 1 and "Traceback" not in out.stderr
    assert "motion 'loops' could not be loaded: took longer than 4 s" in out.stderr

    series = tmp_path / "series"
    out = run_cli(
        "animate",
        str(mesh),
        "--motion",
        "stuck",
        "--frames",
        "4",
        "--controls",
        "auto",
        "--export-dir",
        str(series),
        "--cache-dir",
        str(tmp_path / "cache"),
        env=env,
    )
    assert out.returncode == 2, out.stderr
    errors = [ln for ln in out.stderr.splitlines() if ln.startswith("medideform: error:")]
    assert len(errors) == 1 and "Traceback" not in out.stderr
    assert out.stderr.splitlines()[-1] == errors[0]  # progress lines before, nothing after
    assert "positions() ran longer than 0.5 s" in errors[0]


def test_system_exit_from_positions_is_a_plugin_failure(tmp_path):
    code = GOOD.format(name="quitter").replace(
        "    out = rest_controls.copy()",
        "    if (t % PERIOD) > 2.0:\n        raise SystemExit(4)\n    out = rest_controls.copy()",
    )
    quitter = discover_motions([write(tmp_path / "mine", {"quitter": code})])[0]["quitter"]
    rest = np.array(
        [[x, y, z] for z in (-2, 2) for y in (-2, 2) for x in (-2, 2)] + [[0, 0, 0]], float
    )
    with pytest.raises(MotionContractError, match=r"positions\(\) raised SystemExit: 4"):
        quitter.positions(rest, np.arange(9) < 8, 2.5)
