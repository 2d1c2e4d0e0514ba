"""Nothing the user had is lost: autosave and crash restore, one-line errors, no tracebacks."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from gui_helpers import open_and_wait

CRASHING_RUN = textwrap.dedent("""
    import os, sys
    from PyQt5 import QtWidgets
    from medideform.gui.app import MainWindow, create_app
    from medideform.session import Session
    app = create_app()
    win = MainWindow(Session(cache_dir=sys.argv[2]), interactive=False)
    win.show()
    s = win.session
    s.open_mesh(sys.argv[1])
    lo, hi = s.rest_points.min(0), s.rest_points.max(0)
    if sys.argv[4]:
        win.files.save_session_to(sys.argv[4])  # the session has a project of its own
    s.add_control((lo + hi) / 2 + [1.0, 2.0, 3.0], label=sys.argv[3])
    assert win.state.dirty
    assert win.autosaver.autosave() is not None
    os._exit(3)  # a hard crash: no clean shutdown, the slot and its autosave stay
""")


def crash_with_autosave(
    state_dir: Path, mesh: Path, cache: Path, label: str = "tumour", project: Path | None = None
) -> subprocess.CompletedProcess:
    """A real window in another process that autosaves one edit and dies without cleaning up."""
    env = dict(os.environ, MEDIDEFORM_STATE_DIR=str(state_dir))
    proc = subprocess.run(
        [sys.executable, "-c", CRASHING_RUN, str(mesh), str(cache), label, str(project or "")],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 3, proc.stderr
    return proc


def test_crash_then_restore(qtbot, state_dir, liver, tmp_path):
    crash_with_autosave(state_dir, liver, tmp_path / "cache")
    slots = list((state_dir / "autosave").iterdir())
    assert len(slots) == 1 and (slots[0] / "running.json").exists()

    from medideform.gui.app import MainWindow
    from medideform.session import Session

    win = MainWindow(Session(cache_dir=tmp_path / "cache"), interactive=False)
    qtbot.addWidget(win)
    win.show()
    assert win.autosaver.restore_candidate == slots[0] / "session.mdf.json"
    win.autosaver.offer_restore()  # not interactive: a status message, never a blocking dialog
    assert "Restore autosave" in win.statusBar().currentMessage()
    assert win.autosaver.restore_autosave()
    qtbot.waitUntil(lambda: not win.loading, timeout=60_000)
    cp = win.session.controls
    assert len(cp.points) == 9 and cp.labels[-1] == "tumour"
    rest = np.asarray(win.session.rest_points)
    np.testing.assert_allclose(cp.points[-1], (rest.min(0) + rest.max(0)) / 2 + [1, 2, 3])
    # The restored work is unsaved and had no project: Save must ask, never write the slot.
    assert win.state.dirty and win.state.path is None
    win.shutdown()
    # A clean exit removes this window's slot and the restored one: the next launch offers nothing.
    assert list((state_dir / "autosave").iterdir()) == []
    again = MainWindow(Session(cache_dir=tmp_path / "cache"), interactive=False)
    qtbot.addWidget(again)
    assert again.autosaver.restore_candidate is None
    again.shutdown()


def test_bad_file_is_one_line_and_keeps_the_work(qtbot, window, liver, tmp_path):
    win = window
    open_and_wait(qtbot, win, liver)
    win.session.add_control(np.asarray(win.session.rest_points).mean(axis=0))
    bad = tmp_path / "broken.stl"
    bad.write_bytes(b"solid x\nfacet normal 0 0 1\n outer loop\n vertex 1 2\n")
    assert win.open_path(bad)
    qtbot.waitUntil(lambda: not win.loading, timeout=60_000)
    msg = win.errors.messages[-1]
    assert "\n" not in msg and "Traceback" not in msg and msg
    # The open mesh and its points are untouched.
    assert win.session.mesh_path.name == "liver.vtk"
    assert len(win.session.controls.points) == 9
    missing = tmp_path / "nope.vtk"
    win.open_path(missing)
    qtbot.waitUntil(lambda: not win.loading, timeout=60_000)
    assert "nope.vtk" in win.errors.messages[-1]


@pytest.mark.qt_no_exception_capture
def test_unexpected_error_logs_the_traceback_not_the_user(qtbot, window):
    win = window
    previous = sys.excepthook
    win.errors.install_excepthook()
    try:
        try:
            raise RuntimeError("internal detail the user should not see")
        except RuntimeError as exc:
            sys.excepthook(type(exc), exc, exc.__traceback__)
    finally:
        sys.excepthook = previous
    msg = win.errors.messages[-1]
    assert "internal detail" not in msg and "RuntimeError" in msg
    assert "medideform-gui.log" in msg
    log = Path(win.log_path).read_text()
    assert "Traceback" in log and "internal detail the user should not see" in log


def test_weights_cancel_and_recompute(qtbot, window, liver):
    """Cancel in the status bar stops the background computation; F5 computes again."""
    win, s = window, window.session
    open_and_wait(qtbot, win, liver)
    win.weights.enabled = False  # no debounced restart while we set up
    s.add_control(np.asarray(s.rest_points).mean(axis=0))
    win.weights.enabled = True
    assert not s.weights_ready
    win.weights.start_now()
    assert win.status.cancel_button.isEnabled()
    win.status.cancel_button.click()
    qtbot.waitUntil(lambda: not win.weights.busy, timeout=60_000)
    assert not s.weights_ready
    assert "cancelled" in win.status.weights_label.text()
    assert not win.status.cancel_button.isEnabled()
    win.acts.compute.trigger()
    qtbot.waitUntil(lambda: s.weights_ready and not win.weights.busy, timeout=240_000)
    assert s.weights.shape == (len(s.rest_points), 9)
    assert "ready" in win.status.weights_label.text()
