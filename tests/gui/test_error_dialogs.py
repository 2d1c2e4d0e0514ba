"""Errors inside the window: a load error is a dialog that stays until the user dismisses it,
FIFOs and devices are refused before a loader starts, a scripted run that cannot open its file
exits 2 with one line."""

from __future__ import annotations

import gc
import os
import subprocess
import sys
from pathlib import Path

import pytest
from PyQt5 import QtCore, QtWidgets


@pytest.fixture
def interactive_window(qtbot, state_dir, tmp_path):
    from medideform.gui.app import MainWindow
    from medideform.session import Session

    win = MainWindow(Session(cache_dir=tmp_path / "cache"), interactive=True)
    win.resize(1000, 700)
    win.show()
    qtbot.waitExposed(win)
    yield win
    if win.errors.dialog is not None:
        win.errors.dialog.done(QtWidgets.QMessageBox.Ok)
    win.state.dirty = False  # no "save before quitting?" question at teardown
    win.shutdown()
    win.close()
    win.deleteLater()
    QtCore.QCoreApplication.sendPostedEvents(None, QtCore.QEvent.DeferredDelete)
    gc.collect()


def test_a_load_error_stays_until_dismissed(qtbot, interactive_window, tmp_path):
    win = interactive_window
    bad = tmp_path / "broken.stl"
    bad.write_bytes(b"solid x\nfacet normal 0 0 1\n outer loop\n vertex 1 2\n")
    assert win.open_path(bad)
    qtbot.waitUntil(lambda: not win.loading, timeout=60_000)
    qtbot.waitUntil(lambda: win.errors.dialog is not None, timeout=10_000)
    box = win.errors.dialog
    assert "broken.stl" in box.text() and "\n" not in box.text()
    # The status bar forgets after a few seconds; the dialog does not, whatever comes next.
    qtbot.wait(1500)
    win.errors.report("a later, unrelated problem")
    assert win.errors.dialog is box and box.isVisible()
    assert box.text().splitlines() == [win.errors.messages[-2], "a later, unrelated problem"]
    qtbot.mouseClick(box.button(QtWidgets.QMessageBox.Ok), QtCore.Qt.LeftButton)
    qtbot.waitUntil(lambda: win.errors.dialog is None, timeout=5_000)


@pytest.mark.parametrize("kind", ["fifo", "device", "folder"])
def test_fifos_devices_and_folders_are_refused_in_a_dialog(
    qtbot, interactive_window, tmp_path, kind
):
    win = interactive_window
    path = {"fifo": tmp_path / "pipe.vtk", "device": Path("/dev/zero"), "folder": tmp_path}[kind]
    if kind == "fifo":
        os.mkfifo(path)
    assert not win.open_path(path)  # refused at once: no loader thread ever blocks on it
    assert not win.loading
    box = win.errors.dialog
    assert box is not None and "not a regular file" in box.text()


def test_a_session_whose_keyframes_path_is_a_fifo_opens_with_one_warning(
    qtbot, window, liver, tmp_path
):
    from gui_helpers import open_and_wait

    open_and_wait(qtbot, window, liver)
    fifo = tmp_path / "keys.json"
    os.mkfifo(fifo)
    window.session.set_motion("keyframes")
    session = tmp_path / "k.mdf.json"
    assert window.files.save_session_to(session)
    text = session.read_text().replace('"keyframes": []', f'"keyframes": "{fifo}"')
    assert str(fifo) in text
    session.write_text(text)
    assert window.open_path(session)
    qtbot.waitUntil(lambda: not window.loading, timeout=60_000)
    # The session opens (motion parameters reset) with one warning line saying why.
    assert window.session.has_mesh and window.session.motion.name == "keyframes"
    (msg,) = [w for w in window.state.warnings if "keys.json" in w]
    assert "pipe (FIFO), not a regular file" in msg and "\n" not in msg


def test_a_scripted_run_that_cannot_open_its_file_exits_2(tmp_path):
    bad = tmp_path / "broken.stl"
    bad.write_bytes(b"solid x\nfacet normal 0 0 1\n outer loop\n vertex 1 2\n")
    env = dict(os.environ, MEDIDEFORM_STATE_DIR=str(tmp_path / "state"))
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "medideform",
            "gui",
            str(bad),
            "--screenshot",
            str(tmp_path / "shot.png"),
            "--quit-after",
            "60",
        ],
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
    )
    assert out.returncode == 2, out.stderr
    errors = [ln for ln in out.stderr.splitlines() if ln.startswith("medideform: error:")]
    assert len(errors) == 1 and "broken.stl" in errors[0] and "Traceback" not in out.stderr
    assert not (tmp_path / "shot.png").exists()
