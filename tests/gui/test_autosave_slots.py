"""Autosave per window: each running window has its own locked slot; every slot whose owner is
gone is offered (pid + start time, so a reused pid does not hide a crash); a restored session
saves to its own project; a broken state folder never stops the window."""

from __future__ import annotations

import gc
import json
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from medideform.gui.autosave import process_start

#: What a window's autosave leaves behind when its process dies, made without Qt (fast): the
#: same slot, session file and owner record as Autosaver.autosave() writes (test_safety's
#: crash test does it with a real window).
CRASHED_OWNER = textwrap.dedent("""
    import os, sys
    from pathlib import Path
    from medideform.gui.autosave import AUTOSAVE_DIR, Slot
    from medideform.session import Session
    s = Session(cache_dir=sys.argv[2])
    s.open_mesh(sys.argv[1])
    project = Path(sys.argv[4]) if sys.argv[4] else None
    if project is not None:
        s.save_session(project)
    lo, hi = s.rest_points.min(0), s.rest_points.max(0)
    s.add_control((lo + hi) / 2, label=sys.argv[3])
    slot = Slot.create(Path(os.environ["MEDIDEFORM_STATE_DIR"]) / AUTOSAVE_DIR)
    s.save_session(slot.session)
    slot.write_record(project, s.mesh_path)
    os._exit(3)
""")


def crash_with_autosave(
    state_dir: Path, mesh: Path, cache: Path, label: str = "tumour", project: Path | None = None
) -> None:
    env = dict(os.environ, MEDIDEFORM_STATE_DIR=str(state_dir))
    proc = subprocess.run(
        [sys.executable, "-c", CRASHED_OWNER, str(mesh), str(cache), label, str(project or "")],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 3, proc.stderr


#: A window that autosaves one edit, says so, and then waits (alive) until it is killed.
LIVE_RUN = textwrap.dedent("""
    import sys
    from PyQt5 import QtCore
    from medideform.gui.app import MainWindow, create_app
    from medideform.session import Session
    app = create_app()
    win = MainWindow(Session(cache_dir=sys.argv[2]), interactive=False)
    win.show()
    s = win.session
    s.open_mesh(sys.argv[1])
    s.add_control(s.rest_points.mean(axis=0), label="alive")
    assert win.autosaver.autosave() is not None
    print("saved", flush=True)
    app.exec_()
""")


def close_window(win) -> None:
    """Shut down and delete now (as the window fixture does): VTK must not be torn down by a
    garbage collection inside a later test."""
    from PyQt5 import QtCore

    win.shutdown()
    win.close()
    win.deleteLater()
    QtCore.QCoreApplication.sendPostedEvents(None, QtCore.QEvent.DeferredDelete)
    gc.collect()


@pytest.fixture
def new_window(qtbot, tmp_path: Path):
    """Open windows as the user does (one after another); each is deleted at the end."""
    from medideform.gui.app import MainWindow
    from medideform.session import Session

    opened = []

    def make():
        win = MainWindow(Session(cache_dir=tmp_path / "cache"), interactive=False)
        win.show()
        qtbot.waitExposed(win)
        opened.append(win)
        return win

    yield make
    for win in opened:
        close_window(win)


def restore(qtbot, win, path: Path) -> None:
    assert win.autosaver.restore_autosave(path)
    qtbot.waitUntil(lambda: not win.loading, timeout=60_000)
    assert win.session.has_mesh, win.errors.messages


def test_two_crashed_windows_are_both_offered(qtbot, new_window, state_dir, liver, tmp_path):
    crash_with_autosave(state_dir, liver, tmp_path / "cache", label="first")
    crash_with_autosave(state_dir, liver, tmp_path / "cache", label="second")
    win = new_window()
    offered = win.autosaver.restore_candidates
    assert len(offered) == 2
    win.autosaver.offer_restore()
    assert "2 sessions ended unexpectedly" in win.statusBar().currentMessage()
    labels = set()
    for path in offered:
        restore(qtbot, win, path)
        labels.add(win.session.controls.labels[-1])
    assert labels == {"first", "second"}
    win.shutdown()
    assert list((state_dir / "autosave").iterdir()) == []


def test_a_running_window_keeps_its_slot_until_it_is_killed(
    qtbot, new_window, state_dir, liver, tmp_path
):
    env = dict(os.environ, MEDIDEFORM_STATE_DIR=str(state_dir))
    proc = subprocess.Popen(
        [sys.executable, "-c", LIVE_RUN, str(liver), str(tmp_path / "cache")],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    try:
        assert proc.stdout.readline().strip() == "saved"
        win = new_window()
        assert win.autosaver.restore_candidates == []  # its owner runs: not ours to take
        win.shutdown()
        proc.send_signal(signal.SIGKILL)
        proc.wait(60)
        win = new_window()
        assert len(win.autosaver.restore_candidates) == 1
        restore(qtbot, win, win.autosaver.restore_candidates[0])
        assert win.session.controls.labels[-1] == "alive"
        win.shutdown()
    finally:
        proc.kill()
        proc.wait()


def test_a_reused_pid_does_not_hide_a_crash(qtbot, new_window, state_dir, liver, tmp_path):
    """The dead owner's pid now belongs to a live process (here: this test) with another start
    time: the slot is still offered."""
    crash_with_autosave(state_dir, liver, tmp_path / "cache")
    (slot,) = (state_dir / "autosave").iterdir()
    record = json.loads((slot / "running.json").read_text())
    record["pid"] = os.getpid()
    assert record["start"] != process_start(os.getpid())
    (slot / "running.json").write_text(json.dumps(record))
    win = new_window()
    assert win.autosaver.restore_candidates == [slot / "session.mdf.json"]
    win.shutdown()


def test_save_after_restore_goes_to_the_project(qtbot, new_window, state_dir, liver, tmp_path):
    project = tmp_path / "work" / "liver.mdf.json"
    project.parent.mkdir()
    crash_with_autosave(state_dir, liver, tmp_path / "cache", label="late edit", project=project)
    assert "late edit" not in project.read_text()  # the edit after the save lives in the autosave
    win = new_window()
    (offered,) = win.autosaver.restore_candidates
    restore(qtbot, win, offered)
    assert win.state.path == project.resolve() and win.state.dirty
    win.files.save()
    assert "late edit" in project.read_text()
    assert not offered.exists()  # the restored slot is gone once its work is in the project
    win.autosaver.autosave()
    assert win.autosaver.slot.session != project
    win.shutdown()


def test_a_pid_no_process_can_have_is_one_warning(qtbot, new_window, state_dir, liver, tmp_path):
    crash_with_autosave(state_dir, liver, tmp_path / "cache")
    (slot,) = (state_dir / "autosave").iterdir()
    (slot / "running.json").write_text(json.dumps({"pid": 2**31, "start": 5}))
    win = new_window()
    qtbot.waitUntil(lambda: bool(win.errors.messages), timeout=10_000)
    assert len(win.errors.messages) == 1 and "2147483648" in win.errors.messages[0]
    assert win.autosaver.restore_candidates == [
        slot / "session.mdf.json"
    ]  # its owner is surely gone
    assert win.autosaver.enabled and win.autosaver.slot is not None
    win.shutdown()


def _broken_state(kind: str, tmp_path: Path) -> Path:
    if kind == "a file":
        path = tmp_path / "state"
        path.write_text("not a folder")
        return path
    if kind == "read-only":
        return Path("/proc")  # exists, and nobody (root included) can create files in it
    if kind == "autosave is a file":
        path = tmp_path / "state"
        path.mkdir()
        (path / "autosave").write_bytes(b"\x00garbage")
        return path
    path = tmp_path / "state"  # a slot with a corrupt record and no lock file
    (path / "autosave" / "junk").mkdir(parents=True)
    (path / "autosave" / "junk" / "running.json").write_bytes(b"\xff\xfe{{{")
    return path


@pytest.mark.parametrize("kind", ["a file", "read-only", "autosave is a file", "corrupt slot"])
def test_a_broken_state_folder_gives_one_warning_and_a_working_window(
    qtbot, new_window, tmp_path, monkeypatch, liver, kind
):
    from gui_helpers import open_and_wait

    state = _broken_state(kind, tmp_path)
    monkeypatch.setenv("MEDIDEFORM_STATE_DIR", str(state))
    win = new_window()
    qtbot.waitUntil(lambda: bool(win.errors.messages), timeout=10_000)
    assert len(win.errors.messages) == 1 and "\n" not in win.errors.messages[0]
    assert str(state) in win.errors.messages[0] or "junk" in win.errors.messages[0]
    open_and_wait(qtbot, win, liver)  # the window works
    win.session.add_control(win.session.rest_points.mean(axis=0))
    if kind == "corrupt slot":
        assert win.autosaver.enabled and win.autosaver.autosave() is not None
    else:
        assert not win.autosaver.enabled and win.autosaver.autosave() is None
        assert "autosave is off" in win.errors.messages[0].lower()
    win.shutdown()
    assert len(win.errors.messages) == 1


def test_a_stale_lock_file_alone_is_cleaned_up(qtbot, new_window, state_dir, tmp_path):
    """An orphan slot without an autosave (crashed before its first save) is removed."""
    crashed = state_dir / "autosave" / "123-456-0"
    crashed.mkdir(parents=True)
    (crashed / "lock").write_text("")
    (crashed / "running.json").write_text(json.dumps({"pid": 123, "start": 456}))
    win = new_window()
    assert win.autosaver.restore_candidates == [] and not crashed.exists()
    win.shutdown()
