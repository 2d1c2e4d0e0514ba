"""Starting the window: the QApplication, the default mesh, the command line's view options and
the scripted ``--screenshot`` / ``--quit-after`` runs (the ``medideform gui`` command)."""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

from PyQt5 import QtCore, QtWidgets

from medideform.formats import is_session_path
from medideform.gui.autosave import AUTOSAVE_S

if TYPE_CHECKING:
    from medideform.gui.app import MainWindow

APP_NAME = "medideform"
#: ``--screenshot`` waits at most this much longer than ``--quit-after`` for loading and weights.
SCREENSHOT_MAX_WAIT_S = 120.0


def autosave_interval_s() -> float:
    """``AUTOSAVE_S``, or ``MEDIDEFORM_AUTOSAVE_S`` when that is a sensible number of seconds."""
    try:
        value = float(os.environ.get("MEDIDEFORM_AUTOSAVE_S", "") or AUTOSAVE_S)
    except ValueError:
        return AUTOSAVE_S
    return value if 0.1 <= value <= 86400 else AUTOSAVE_S


def create_app(argv: list[str] | None = None) -> QtWidgets.QApplication:
    """The QApplication (reused if one exists), with the app's name set."""
    app = QtWidgets.QApplication.instance()
    if app is None:
        app = QtWidgets.QApplication(argv or [APP_NAME])
    app.setApplicationName(APP_NAME)
    app.setOrganizationName(APP_NAME)
    return app


def default_mesh() -> Path:
    """The synthetic heart the window opens when given no file."""
    from medideform.datasets import synthetic_mesh_path

    return synthetic_mesh_path("heart")


def set_look(
    win: MainWindow,
    camera: str | None = None,
    heatmap: bool = False,
    ghost: bool = False,
    hull: bool = True,
    time: float | None = None,
) -> None:
    """View options (the command line's --camera/--heatmap/--ghost/--hide-hull/--time)."""
    if time is not None:
        win.state.time_after_load = float(time)
    acts = win.acts
    for act, on in ((acts.heat, heatmap), (acts.ghost, ghost), (acts.hull, hull)):
        if act.isChecked() != bool(on):
            act.trigger()
    if camera:
        win.state.camera_after_load = camera
        if win.session.has_mesh:
            win.viewport.camera_preset(camera)


def run(
    path: str | None = None,
    *,
    motion: str | None = None,
    screenshot: str | None = None,
    quit_after: float | None = None,
    size: tuple[int, int] | None = None,
    play: bool | None = None,
    look: dict | None = None,
    session_options: dict | None = None,
    load_options: dict | None = None,
) -> int:
    """Open the window (the ``medideform gui`` command); returns the exit code.

    Without ``path`` the synthetic heart opens with its suggested controls and the heartbeat
    playing. ``screenshot`` saves the whole window after ``quit_after`` seconds, then quits.
    ``session_options`` go to the ``Session`` (``unit``, ``export_unit``, ``export_space``).
    """
    from medideform.gui.app import MainWindow
    from medideform.session import Session

    app = create_app(sys.argv[:1])
    interactive = screenshot is None and quit_after is None
    win = MainWindow(session=Session(**(session_options or {})), interactive=interactive)
    win.errors.install_excepthook()
    if size is not None:
        win.resize(*size)
    win.show()
    win.warmup.start()
    # A mesh opened with a motion gets that motion's suggested controls (as `animate` does).
    suggested = motion is not None and path is not None and not is_session_path(path)
    if path is None:
        path = str(default_mesh())
        motion = motion or "heartbeat"
        suggested = True
        play = True if play is None else play
    status = {"code": 0}

    def failed(msg: str) -> None:
        # A scripted run (--screenshot/--quit-after) that cannot open its file stops at once.
        if not win.session.has_mesh:
            print(f"medideform: error: {msg}", file=sys.stderr)
            status["code"] = 2
            win.close()
            app.quit()

    if not interactive:
        win.files.openFailed.connect(failed)

    def first_open() -> None:
        if not win.files.open_path(
            path, motion=motion, suggested=suggested, play=bool(play), load_options=load_options
        ):
            if not interactive and win.files.open_error is None:
                failed(win.errors.messages[-1] if win.errors.messages else "cannot open")

    QtCore.QTimer.singleShot(0, first_open)
    QtCore.QTimer.singleShot(0, win.autosaver.offer_restore)
    if look:
        set_look(win, **look)
    if quit_after is not None:
        deadline = time.monotonic() + float(quit_after) + SCREENSHOT_MAX_WAIT_S

        def finish() -> None:
            busy = win.loading or win.weights.busy or win.curve.worker is not None
            if screenshot is not None and busy and time.monotonic() < deadline:
                # A screenshot shows the finished state: wait for the load and the weights.
                QtCore.QTimer.singleShot(250, finish)
                return
            if screenshot is not None:
                pix = win.views.grab()
                out = Path(screenshot)
                out.parent.mkdir(parents=True, exist_ok=True)
                if not pix.save(str(out)):
                    print(f"medideform: error: could not write {out}", file=sys.stderr)
                    status["code"] = 2
            win.close()
            app.quit()

        QtCore.QTimer.singleShot(int(float(quit_after) * 1000), finish)
    app.exec_()
    win.shutdown()
    return status["code"]
