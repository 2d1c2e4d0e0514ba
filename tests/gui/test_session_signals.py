"""The bridge from the session's psygnal signals to Qt: slots always run on the GUI thread,
at once when the session changes there, queued (never blocking) when a worker changes it."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np
import pytest
from PyQt5 import QtCore, QtWidgets

from medideform.gui.bridge import SessionBridge
from medideform.session import Session

#: Interval of the timer that measures the event loop while a worker opens meshes (a frame
#: at 30 fps is 33 ms; the gaps are printed, not asserted).
TICK_MS = 10


@pytest.fixture
def ball_path(tmp_path: Path) -> Path:
    """A closed sphere of a few hundred vertices (pyvista, an independent writer)."""
    import pyvista as pv

    path = tmp_path / "ball.vtp"
    pv.Sphere(radius=20.0, theta_resolution=16, phi_resolution=16).triangulate().clean().save(
        str(path)
    )
    return path


def test_slots_run_on_the_gui_thread_direct_or_queued(qtbot, ball_path):
    s = Session(cache_dir=False)
    view = QtWidgets.QWidget()
    qtbot.addWidget(view)
    bridge = SessionBridge(view)
    seen: list[tuple[str, threading.Thread]] = []
    bridge.connect(s.parts.mesh.loaded, lambda r: seen.append(("mesh", threading.current_thread())))
    bridge.connect(
        s.parts.controls.changed, lambda *a: seen.append(("controls", threading.current_thread()))
    )
    worker = threading.Thread(target=s.open_mesh, args=(ball_path,))
    worker.start()
    worker.join()
    assert seen == []  # queued: nothing ran on the worker
    qtbot.waitUntil(lambda: len(seen) == 2)
    main = threading.main_thread()
    assert seen == [("controls", main), ("mesh", main)]  # in emission order
    s.add_control(np.asarray(s.rest_points).mean(0))
    assert seen[-1] == ("controls", main)  # on the GUI thread: direct, done on return


def test_a_closed_or_deleted_view_hears_nothing(qtbot, ball_path):
    s = Session(cache_dir=False)
    s.open_mesh(ball_path)
    view = QtWidgets.QWidget()
    closing = [False]
    bridge = SessionBridge(view, guard=lambda: not closing[0])
    seen: list[list] = []
    bridge.connect(s.parts.pose.changed, seen.append)
    s.reset_pose()
    closing[0] = True
    s.reset_pose()
    assert len(seen) == 1  # the guard holds late signals back
    view.deleteLater()
    QtCore.QCoreApplication.sendPostedEvents(None, QtCore.QEvent.DeferredDelete)
    assert len(s.parts.pose.changed) == 0  # the view's connections left with it
    s.reset_pose()  # and emitting is safe


def test_the_event_loop_keeps_ticking_while_a_worker_opens_meshes(qtbot, ball_path):
    s = Session(cache_dir=False)
    view = QtWidgets.QWidget()
    qtbot.addWidget(view)
    bridge = SessionBridge(view)
    got: list[str] = []
    for sig in (s.parts.mesh.loaded, s.parts.controls.changed, s.parts.history.changed):
        bridge.connect(sig, lambda *a: got.append("x"))
    ticks: list[float] = []
    timer = QtCore.QTimer(view)
    timer.timeout.connect(lambda: ticks.append(time.perf_counter()))
    timer.start(TICK_MS)

    def work() -> None:
        for _ in range(5):
            s.open_mesh(ball_path)

    worker = threading.Thread(target=work)
    worker.start()
    qtbot.waitUntil(lambda: not worker.is_alive() and len(got) == 15, timeout=60000)
    timer.stop()
    gaps = np.diff(ticks) * 1000
    # A figure, not an assertion on time (the machine is shared): printed for the report.
    print(
        f"event-loop gaps while a worker opened 5 meshes: max {gaps.max():.1f} ms, "
        f"median {np.median(gaps):.1f} ms over {len(gaps)} ticks"
    )
    assert len(ticks) >= 2  # the loop ran while the worker did (nothing waited on it)
