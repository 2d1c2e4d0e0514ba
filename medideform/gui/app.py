"""The main window: it builds its parts, wires them together and turns session events into views.

The window never computes: the session does, on worker threads for anything long (weights,
loading, export, the volume curve) and in a separate process for video. Session events are
marshalled onto the GUI thread through :class:`SessionBridge`. The window's parts, each given
what it uses in its constructor, share only a :class:`~medideform.gui.state.WindowState`:

- :class:`~medideform.gui.status.StatusPanel`: weights state, progress bar, Cancel, the one task;
- :class:`~medideform.gui.files.FileController`: open, save, recent files, control points;
- :class:`~medideform.gui.exports.ExportController`: frame, series, animation, video;
- :class:`~medideform.gui.learn_action.LearnController`: learn a motion from a series;
- :class:`~medideform.gui.autosave.Autosaver`: the autosave slot and crash restore;
- :class:`~medideform.gui.curve.CurveController`: the plot's curve, measured on a worker;
- :class:`~medideform.gui.frames.FramePresenter`: the frame at the timeline's time;
- :class:`~medideform.gui.editing.EditController`: modes, undo, redo, Esc, keyframes;
- :class:`~medideform.gui.actions.WindowActions`: the actions, menus and toolbar;
- :class:`~medideform.gui.views.WindowViews`: the 3D view, timeline and docks, and their layout.

Starting the window (``run``, ``create_app``, ``default_mesh``) is in :mod:`medideform.gui.launch`.
"""

from __future__ import annotations

import logging
import os
from typing import TYPE_CHECKING, Any

import numpy as np
from PyQt5 import QtCore, QtGui, QtWidgets

from medideform.gui.actions import WindowActions
from medideform.gui.autosave import Autosaver
from medideform.gui.bridge import SessionBridge
from medideform.gui.curve import CurveController
from medideform.gui.editing import EditController
from medideform.gui.errors import ErrorReporter, setup_logging, usable_state_dir
from medideform.gui.exports import ExportController
from medideform.gui.files import FileController, local_files
from medideform.gui.frames import FramePresenter
from medideform.gui.launch import (  # noqa: F401 - importable from here, as they always were
    autosave_interval_s,
    create_app,
    default_mesh,
    run,
)
from medideform.gui.learn_action import LearnController
from medideform.gui.state import WindowState
from medideform.gui.status import StatusPanel
from medideform.gui.views import WindowViews, loaded_message
from medideform.gui.workers import KernelWarmup, TaskWorker, WeightsController

if TYPE_CHECKING:
    from medideform.io.mesh_report import MeshReport
    from medideform.session import Session

log = logging.getLogger("medideform.gui")


class MainWindow(QtWidgets.QMainWindow):
    """The medideform window.

    Parameters
    ----------
    session : Session, optional
        The session to show (a new one by default).
    interactive : bool
        False in tests and ``--screenshot`` runs: no modal dialog ever blocks (errors go to the
        status bar and the log; a crash-restore offer becomes a status message). Given to the
        parts at construction (each keeps its own ``interactive``).
    """

    def __init__(self, session: Session | None = None, interactive: bool = True) -> None:
        super().__init__()
        from medideform.session import Session

        self.session = s = session if session is not None else Session()
        # The heartbeat's ejection fraction is solved on workers (the curve controller), never
        # by a frame drawn on this thread; until then the motion plays a provisional contraction.
        s.solve_on_demand = False
        self.interactive = interactive
        self.state = st = WindowState()
        # A broken state folder costs the autosave, never the window (one warning, shown later).
        self.state_dir, state_warning = usable_state_dir()
        self.log_path = setup_logging(self.state_dir)
        ini = str(self.state_dir / "settings.ini")
        self.settings = QtCore.QSettings(ini, QtCore.QSettings.IniFormat)
        self.errors = errors = ErrorReporter(self, interactive=interactive)
        errors.shown.connect(lambda m: self.statusBar().showMessage(m, 10000))
        self.setWindowTitle("medideform")
        self.setAcceptDrops(True)
        self.resize(1400, 860)
        self._docks_sized = False

        self.bridge = SessionBridge(self, guard=lambda: not self._closing)
        self.views = v = WindowViews(s, self)
        vp, tl = v.viewport, v.timeline
        # The views under the names the event wiring and the tests use.
        self.viewport, self.timeline, self.plot = vp, tl, v.plot
        self.points_dock, self.motion_dock = v.points_dock, v.motion_dock
        self.weights = WeightsController(s, self)
        self.status = StatusPanel(self.statusBar(), self.weights, errors, self)
        self.files = FileController(
            s, st, vp, self.status, errors, self.settings, v.report_view, self, interactive
        )
        self.exports = ex = ExportController(
            s, vp, tl, self.status, errors, self.files.save_to, self.state_dir, self, interactive
        )
        self.learn = LearnController(
            st, self.status, errors, self.settings, self.files.open_path, self
        )
        self.curve = CurveController(s, st, vp, self.plot, errors, self)
        self.frames = FramePresenter(s, st, vp, tl, v.plot, errors, lambda: ex.recording)
        self.edit = EditController(s, vp, tl, self.status, errors, self.frames.show_time, self)
        self.warmup = KernelWarmup(self.status.message, st, self)
        self.autosaver = Autosaver(
            s, st, self.files, errors, self.status, self.state_dir,
            [state_warning] if state_warning else [], autosave_interval_s(), self, interactive,
        )  # fmt: skip
        self.acts = WindowActions(self)
        # The names the event wiring (_connect, _on_event) uses; the parts do the work.
        self.weights_label = self.status.weights_label
        self.act_undo, self.act_redo = self.acts.undo, self.acts.redo
        self.show_time = self.frames.show_time
        self._plot_points = self.frames.plot_points
        self._start_curve = self.curve.start
        self.record_keyframe = self.edit.record_keyframe
        self.import_controls_dialog = self.files.import_controls_dialog
        self.export_controls_dialog = self.files.export_controls_dialog
        self._weights_started = self.status.weights_started
        self._weights_progress = self.status.set_progress
        self._weights_stopped = self.status.weights_stopped
        self._connect()
        self.files.loadStarting.connect(self._load_starting)
        self.files.loadFinished.connect(self._load_finished)
        self.files.saved.connect(self.autosaver.drop_adopted)
        QtCore.QTimer.singleShot(0, self.autosaver.report_state_warnings)
        self.motion_dock.refresh_motions()
        self._update_enabled()
        self.status.report_skipped(s.motion_problems)

    def _connect(self) -> None:
        p, link = self.session.parts, self.bridge.connect
        link(p.mesh.loaded, self._mesh_loaded)
        link(p.controls.changed, self._controls_changed)
        link(p.weights.state_changed, self._weights_state)
        link(p.motion.changed, self._motion_changed)
        link(p.ejection.calibrated, self._replay)
        link(p.history.changed, self._history_changed)
        link(p.pose.changed, self._pose_changed)
        self.viewport.selectionChanged.connect(self.points_dock.select)
        self.viewport.message.connect(lambda m: self.statusBar().showMessage(m, 8000))
        self.points_dock.selectionChanged.connect(self.viewport.select)
        self.points_dock.failed.connect(self.errors.report)
        self.points_dock.importRequested.connect(self.import_controls_dialog)
        self.points_dock.exportRequested.connect(self.export_controls_dialog)
        self.motion_dock.failed.connect(self.errors.report)
        self.motion_dock.keyframeRequested.connect(self.record_keyframe)
        self.timeline.timeChanged.connect(self.show_time)
        self.timeline.playingChanged.connect(self._playing_changed)
        self.weights.started.connect(self._weights_started)
        self.weights.progress.connect(self._weights_progress)
        self.weights.ready.connect(self._weights_ready)
        self.weights.failed.connect(self._weights_failed)
        self.weights.stopped.connect(self._weights_stopped)

    # ------------------------------------------------------------------ session signals
    def _controls_changed(self, _reason: str, _indices: list) -> None:
        self.dirty = True
        if self._loading is None:
            self.viewport.update_controls()

    def _weights_state(self, state: str, _key: str) -> None:
        if state == "stale":
            self._curve_key = ""
            self.weights_label.setText("Weights: out of date")
            if self._loading is None:
                self.weights.schedule()

    def _motion_changed(self, _name: str | None, _params: dict) -> None:
        self.dirty = True
        self.timeline.set_period(self.session.period)
        self._replay()

    def _replay(self, *_calibration: Any) -> None:
        # The motion changed, or the heartbeat's controls were solved for the mesh's ejection
        # fraction: replay and re-measure (the curve restarts when its worker finishes).
        self._curve_key = ""
        self._start_curve()
        if not self.timeline.playing:
            self.show_time(self.timeline.t)

    def _history_changed(self, can_undo: bool, can_redo: bool) -> None:
        self.act_undo.setEnabled(can_undo)
        self.act_redo.setEnabled(can_redo)

    def _pose_changed(self, _indices: list) -> None:
        if self.viewport.mode == "deform":
            self.viewport.show_pose()
            if self.session.weights_ready and self.viewport.full_current:
                self._plot_points(np.array(self.viewport.mesh.points), None)

    # ------------------------------------------------------------------ state the wiring uses
    @property
    def dirty(self) -> bool:
        """Unsaved changes (``state.dirty``)."""
        return self.state.dirty

    @dirty.setter
    def dirty(self, value: bool) -> None:
        self.state.dirty = value

    @property
    def _closing(self) -> bool:
        return self.state.closing

    @property
    def _loading(self) -> bool | None:
        """True while a file loads, else None."""
        return True if self.state.loading else None

    @property
    def _curve_key(self) -> str:
        return self.curve.key

    @_curve_key.setter
    def _curve_key(self, key: str) -> None:
        self.curve.key = key

    @property
    def _curve(self) -> TaskWorker | None:
        """The curve's running worker (bench/bench_gui.py waits for it)."""
        return self.curve.worker

    # ------------------------------------------------------------------ weights
    def _weights_ready(self) -> None:
        if self.state.closing:
            return
        self.status.weights_ready(len(self.session.controls.points))
        self.plot.note = ""
        self.curve.start()
        self.frames.show_time(self.timeline.t)

    def _weights_failed(self, exc: BaseException) -> None:
        self.status.weights_failed()
        self.plot.note = "no weights"
        self.plot.update()
        self.errors.report(exc)

    def _playing_changed(self, on: bool) -> None:
        if on and self.viewport.mode == "deform":
            self.edit.set_mode("select")
        self.viewport.set_live(self.frames.live())  # paused: full detail at once

    def play(self, on: bool = True) -> None:
        self.timeline.set_playing(on)

    # ------------------------------------------------------------------ loads
    def open_path(self, path: str | os.PathLike, **options: Any) -> bool:
        """Open a file in the background (:meth:`FileController.open_path`'s options)."""
        return self.files.open_path(path, **options)

    @property
    def loading(self) -> bool:
        return self.state.loading

    @property
    def first_frame_s(self) -> float | None:
        """Seconds from the last open's request to its first animated frame."""
        return self.state.first_frame_s

    def _load_starting(self) -> None:
        self.timeline.set_playing(False)
        self.weights.cancel()
        self.viewport.set_mode("select")
        self.acts.modes["select"].setChecked(True)
        self._update_enabled()

    def _load_finished(self, play: bool) -> None:
        s, tl = self.session, self.timeline
        if s.has_mesh:
            self.views.refresh()
            if s.weights_ready:
                self._weights_ready()
            else:
                self.weights.start_now()
            moment = self.state.time_after_load
            if moment is not None:  # --time: show that moment of the cycle, paused
                tl.set_playing(False)
                tl.seek(float(moment))
            elif play:
                tl.seek(0.0)
                tl.set_playing(True)
        self._update_enabled()

    def _mesh_loaded(self, report: MeshReport) -> None:
        s, camera = self.session, self.state.camera_after_load
        self.views.show_mesh(report, self.state.warnings)
        if s.camera:
            self.viewport.set_camera_state(s.camera)
        elif camera:
            self.viewport.camera_preset(camera)
            self.acts.show_camera(camera)
        name = s.mesh_path.name if s.mesh_path is not None else "mesh"
        self.setWindowTitle(f"{name} - medideform")
        self.statusBar().showMessage(loaded_message(name, report), 10000)
        self.state.dirty = False
        self._update_enabled()

    def _update_enabled(self) -> None:
        s = self.session
        self.acts.update_enabled(s.has_mesh and not self.state.loading, s.can_undo, s.can_redo)

    # ------------------------------------------------------------------ the window itself
    def dragEnterEvent(self, e: QtGui.QDragEnterEvent) -> None:  # noqa: N802 - Qt API
        if local_files(e.mimeData()):
            e.acceptProposedAction()

    def dropEvent(self, e: QtGui.QDropEvent) -> None:  # noqa: N802 - Qt API
        files = local_files(e.mimeData())
        if files:
            e.acceptProposedAction()
            self.files.open_path(files[0])

    def showEvent(self, e: QtGui.QShowEvent) -> None:  # noqa: N802 - Qt API
        super().showEvent(e)
        if not self._docks_sized:
            self._docks_sized = True
            QtCore.QTimer.singleShot(0, self.views.size_docks)

    def closeEvent(self, e: QtGui.QCloseEvent) -> None:  # noqa: N802 - Qt API
        if not (self.exports.may_stop_recording() and self.files.may_discard()):
            e.ignore()
            return
        self.shutdown()
        e.accept()

    def shutdown(self) -> None:
        """Stop timers and workers, remove the running marker (a clean exit), close VTK."""
        if self.state.closing:
            return
        self.state.closing = True
        self.timeline.set_playing(False)
        self.autosaver.timer.stop()
        self.weights.enabled = False  # nothing may start a computation from now on
        self.weights.cancel()
        workers = (self.status, self.curve, self.files)
        for part in workers:
            part.stop()
        self.weights.wait(30000)
        for part in workers:
            part.wait(30000)
        self.warmup.wait()
        self.exports.wait_recording()
        self.bridge.close()
        self.autosaver.stop()
        self.viewport.close()
