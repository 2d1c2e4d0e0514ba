"""The main window: viewport, timeline, docks, menus; it turns user actions into Session calls.

The window never computes: the session does, on worker threads for anything long (weights,
loading, export, the volume curve) and in a separate process for video. Session events are
marshalled onto the GUI thread through :class:`SessionBridge`.
"""

from __future__ import annotations

import json
import logging
import os
import time
from pathlib import Path
from typing import Any

import numpy as np
from PyQt5 import QtCore, QtGui, QtWidgets

from medideform.gui.autosave import AUTOSAVE_S, AutosaveMixin
from medideform.gui.bridge import SessionBridge
from medideform.gui.errors import ErrorReporter, setup_logging, usable_state_dir
from medideform.gui.files import SESSION_SUFFIX, FileActions
from medideform.gui.learn_action import LearnActions
from medideform.gui.motion_dock import MotionDock
from medideform.gui.plot import VolumePlot
from medideform.gui.points_dock import PointsDock
from medideform.gui.record_dialog import RecordDialog
from medideform.gui.timeline import PANEL_INTERVAL_S, Timeline
from medideform.gui.viewport import CAMERA_PRESETS, Viewport
from medideform.gui.workers import TaskWorker, WeightsController, start_warmup

log = logging.getLogger("medideform.gui")

APP_NAME = "medideform"
#: Share of the window width the docks get at first show (at least DOCK_MIN_WIDTH pixels).
DOCK_WIDTH_FRACTION = 0.32
DOCK_MIN_WIDTH = 360
#: ``--screenshot`` waits at most this much longer than ``--quit-after`` for loading and weights.
SCREENSHOT_MAX_WAIT_S = 120.0
#: Samples per cycle of the volume curve in the plot.
CURVE_SAMPLES = 60


class MainWindow(FileActions, LearnActions, AutosaveMixin, QtWidgets.QMainWindow):
    """The medideform window.

    Parameters
    ----------
    session : Session, optional
        The session to show (a new one by default).
    interactive : bool
        False in tests and ``--screenshot`` runs: no modal dialog ever blocks (errors go to the
        status bar and the log; a crash-restore offer becomes a status message).
    """

    #: A file could not be opened (the one-line message); the dialog shows it too.
    openFailed = QtCore.pyqtSignal(str)

    def __init__(self, session: Any = None, interactive: bool = True) -> None:
        super().__init__()
        self.open_error: str | None = None
        from medideform.session import Session

        self.session = session if session is not None else Session()
        # The heartbeat's ejection fraction is solved on workers (_start_curve), never by a
        # frame drawn on this thread; until then the motion plays a provisional contraction.
        self.session.solve_on_demand = False
        self.interactive = interactive
        # A broken state folder costs the autosave, never the window (one warning, shown later).
        self.state, state_warning = usable_state_dir()
        self.autosave_enabled = state_warning is None
        self.state_warnings: list[str] = [state_warning] if state_warning else []
        self.log_path = setup_logging(self.state)
        self.settings = QtCore.QSettings(
            str(self.state / "settings.ini"), QtCore.QSettings.IniFormat
        )
        self.errors = ErrorReporter(self, interactive=interactive)
        self.errors.shown.connect(lambda m: self.statusBar().showMessage(m, 10000))
        self.setWindowTitle("medideform")
        self.setAcceptDrops(True)
        self.resize(1400, 860)
        self.session_path: Path | None = None
        self.dirty = False
        self._loading: TaskWorker | None = None
        self._task: TaskWorker | None = None
        self._curve: TaskWorker | None = None
        self._curve_key = ""
        self._warmup: TaskWorker | None = None
        self.first_frame_s: float | None = None
        self._open_t0: float | None = None
        self.last_loaded: str | None = None
        self.warnings: list[str] = []
        self._closing = False
        self._cursor_last = 0.0

        self.bridge = SessionBridge(self, guard=lambda: not self._closing)
        self.viewport = Viewport(self.session, self)
        self.timeline = Timeline(self)
        central = QtWidgets.QWidget(self)
        lay = QtWidgets.QVBoxLayout(central)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.setSpacing(0)
        lay.addWidget(self.viewport, 1)
        lay.addWidget(self.timeline)
        self.setCentralWidget(central)

        self.points_dock = PointsDock(self.session, self)
        self.motion_dock = MotionDock(self.session, self)
        self.plot = VolumePlot(self)
        self.plot_dock = QtWidgets.QDockWidget("Volume", self)
        self.plot_dock.setObjectName("PlotDock")
        self.plot_dock.setWidget(self.plot)
        self.report_view = QtWidgets.QPlainTextEdit(self)
        self.report_view.setReadOnly(True)
        self.report_view.setPlaceholderText("Open a mesh: its loading report appears here.")
        self.report_dock = QtWidgets.QDockWidget("Mesh report", self)
        self.report_dock.setObjectName("ReportDock")
        self.report_dock.setWidget(self.report_view)
        right = QtCore.Qt.RightDockWidgetArea
        self.addDockWidget(right, self.motion_dock)
        self.addDockWidget(right, self.points_dock)
        self.addDockWidget(right, self.plot_dock)
        self.tabifyDockWidget(self.points_dock, self.report_dock)
        self.points_dock.raise_()

        self.weights = WeightsController(self.session, self)
        self._build_status()
        self._build_actions()
        self._connect()
        self.record_dialog: RecordDialog | None = None

        self.autosave_timer = QtCore.QTimer(self)
        self.autosave_timer.setInterval(int(autosave_interval_s() * 1000))
        self.autosave_timer.timeout.connect(self.autosave)
        self.autosave_timer.start()
        self._start_autosave()
        QtCore.QTimer.singleShot(0, self.report_state_warnings)
        self.motion_dock.refresh_motions()
        self._update_enabled()
        skipped = self.session.motion_problems
        if skipped:  # say why a motion is missing from the list (details in the log)
            for problem in skipped:
                log.warning("motion plugin skipped: %s", problem)
            self.statusBar().showMessage(
                f"{len(skipped)} motion plugin(s) skipped: {skipped[0].name}: {skipped[0].reason}",
                15000,
            )

    # ------------------------------------------------------------------ construction
    def _build_status(self) -> None:
        sb = self.statusBar()
        self.weights_label = QtWidgets.QLabel("No mesh", self)
        self.progress = QtWidgets.QProgressBar(self)
        self.progress.setMaximumWidth(220)
        self.progress.setTextVisible(True)
        self.cancel_button = QtWidgets.QToolButton(self)
        self.cancel_button.setText("Cancel")
        self.cancel_button.setToolTip("Stop the computation in progress")
        self.cancel_button.clicked.connect(self.cancel_work)
        self._busy(False)
        sb.addPermanentWidget(self.weights_label)
        sb.addPermanentWidget(self.progress)
        sb.addPermanentWidget(self.cancel_button)

    def _busy(self, on: bool, cancel: bool = True) -> None:
        """Progress bar and Cancel stay in the status bar (idle = empty): showing and hiding them
        would re-layout the window and force a costly re-render of the 3D view."""
        if not on:
            self.progress.setRange(0, 1)
            self.progress.setValue(0)
            self.progress.setFormat("")
        self.cancel_button.setEnabled(on and cancel)

    def _action(
        self, text: str, slot: Any, shortcut: Any = None, tip: str = "", checkable: bool = False
    ) -> QtWidgets.QAction:
        a = QtWidgets.QAction(text, self)
        if shortcut is not None:
            if isinstance(shortcut, (list, tuple)):
                a.setShortcuts([QtGui.QKeySequence(s) for s in shortcut])
            else:
                a.setShortcut(QtGui.QKeySequence(shortcut))
        if tip:
            a.setStatusTip(tip)
            a.setToolTip(tip)
        a.setCheckable(checkable)
        a.triggered.connect(slot)
        self.addAction(a)
        return a

    def _build_actions(self) -> None:
        st = self.style()
        A = self._action
        self.act_open = A(
            "&Open mesh or session…",
            self.open_dialog,
            QtGui.QKeySequence.Open,
            "Open a surface mesh (STL, VTP, VTK, OBJ, PLY, OFF) or a .mdf.json session",
        )
        self.act_open.setIcon(st.standardIcon(QtWidgets.QStyle.SP_DialogOpenButton))
        self.act_save = A(
            "&Save session",
            self.save,
            QtGui.QKeySequence.Save,
            "Save mesh reference, controls, motion and camera (.mdf.json)",
        )
        self.act_save.setIcon(st.standardIcon(QtWidgets.QStyle.SP_DialogSaveButton))
        self.act_save_as = A("Save session &as…", self.save_as, "Ctrl+Shift+S")
        self.act_import = A("&Import control points…", self.import_controls_dialog)
        self.act_export_controls = A("E&xport control points…", self.export_controls_dialog)
        self.act_export_frame = A(
            "Export current &frame…",
            self.export_frame_dialog,
            "Ctrl+E",
            "Write the mesh as shown (deformed) to STL/VTP/PLY/OBJ",
        )
        self.act_export_series = A(
            "Export frame &series…",
            self.export_series_dialog,
            "Ctrl+Shift+E",
            "One mesh per frame (+ .pvd for ParaView)",
        )
        self.act_export_animation = A(
            "Export &animation (glTF, web page)…",
            self.export_animation_dialog,
            None,
            "The motion as one .glb with morph targets (Blender, PowerPoint, AR) or one "
            "self-contained .html page that plays offline",
        )
        self.act_record = A(
            "&Record video…", self.show_record_dialog, "Ctrl+R", "Record the motion as MP4 or GIF"
        )
        self.act_record.setIcon(st.standardIcon(QtWidgets.QStyle.SP_DialogYesButton))
        self.act_learn = A(
            "&Learn motion from series…",
            self.learn_motion_dialog,
            None,
            "Fit a motion to a measured series of meshes (one cycle of cine MRI "
            "or 4D CT surfaces) and play it on frame 0",
        )
        self.act_restore = A("Restore &autosave", self.restore_autosave)
        self.act_quit = A("&Quit", self.close, QtGui.QKeySequence.Quit)
        self.act_undo = A("&Undo", self.undo, "Ctrl+Z", "Undo the last edit")
        self.act_undo.setIcon(st.standardIcon(QtWidgets.QStyle.SP_ArrowBack))
        self.act_redo = A("&Redo", self.redo, ["Ctrl+Shift+Z", "Ctrl+Y"], "Redo")
        self.act_redo.setIcon(st.standardIcon(QtWidgets.QStyle.SP_ArrowForward))
        self.act_escape = A("Cancel drag / drop view line", self.escape, "Esc")
        self.act_delete = A(
            "&Delete point",
            self.points_dock.delete_selected,
            None,
            "Remove the selected free control point",
        )
        self.act_reset = A(
            "Reset to hull points",
            self.reset_controls,
            None,
            "Remove all free points; put the hull points back (undoable)",
        )
        self.act_compute = A("&Compute weights now", self.weights.start_now, "F5")
        self.act_cancel = A("Cancel computation", self.cancel_work)
        self.act_play = A("&Play / pause", self.timeline.toggle, "Space")

        self.mode_group = QtWidgets.QActionGroup(self)
        self.mode_actions: dict[str, QtWidgets.QAction] = {}
        for mode, text, key, tip in (
            ("select", "Select", "S", "Click a point to select; drag its handle to move it"),
            (
                "surface",
                "Surface",
                "A",
                "Click the organ to place a point, offset along the normal",
            ),
            (
                "viewline",
                "View line",
                "L",
                "Click: view ray becomes a line; rotate; click the line",
            ),
            ("deform", "Deform", "D", "Drag a point: the organ follows live"),
        ):
            a = A(text, lambda _c=False, m=mode: self.set_mode(m), key, tip, checkable=True)
            self.mode_group.addAction(a)
            self.mode_actions[mode] = a
        self.mode_actions["select"].setChecked(True)

        self.act_hull = A(
            "Hull",
            self.viewport.set_show_hull,
            "H",
            "Show the 8 hull points and their box",
            checkable=True,
        )
        self.act_hull.setChecked(True)
        self.act_heat = A(
            "Heat map",
            self.viewport.set_heatmap,
            None,
            "Colour the organ by its displacement from rest (mm)",
            checkable=True,
        )
        self.act_ghost = A(
            "Ghost",
            self.viewport.set_ghost,
            None,
            "Show the rest shape as a translucent surface",
            checkable=True,
        )
        self.camera_actions = {}
        for k, name in enumerate(CAMERA_PRESETS, start=1):
            self.camera_actions[name] = A(
                name.capitalize(),
                lambda _c=False, n=name: self.viewport.camera_preset(n),
                f"Ctrl+{k}",
                f"Look at the organ from {name}",
            )

        mb = self.menuBar()
        m = mb.addMenu("&File")
        m.addAction(self.act_open)
        self.recent_menu = m.addMenu("Open &recent")
        self._fill_recent()
        m.addAction(self.act_save)
        m.addAction(self.act_save_as)
        m.addSeparator()
        m.addAction(self.act_import)
        m.addAction(self.act_export_controls)
        m.addSeparator()
        m.addAction(self.act_export_frame)
        m.addAction(self.act_export_series)
        m.addAction(self.act_export_animation)
        m.addAction(self.act_record)
        m.addAction(self.act_learn)
        m.addSeparator()
        m.addAction(self.act_restore)
        m.addAction(self.act_quit)
        m = mb.addMenu("&Edit")
        for a in (self.act_undo, self.act_redo, self.act_escape, self.act_delete, self.act_reset):
            m.addAction(a)
        m.addSeparator()
        for a in self.mode_actions.values():
            m.addAction(a)
        m = mb.addMenu("&View")
        for a in (self.act_hull, self.act_heat, self.act_ghost):
            m.addAction(a)
        cm = m.addMenu("&Camera")
        for a in self.camera_actions.values():
            cm.addAction(a)
        m.addSeparator()
        for d in (self.points_dock, self.motion_dock, self.plot_dock, self.report_dock):
            m.addAction(d.toggleViewAction())
        m = mb.addMenu("&Animation")
        for a in (self.act_play, self.act_compute, self.act_cancel, self.act_record):
            m.addAction(a)
        m = mb.addMenu("&Help")
        m.addAction(A("Quick help", self.show_help, QtGui.QKeySequence.HelpContents))

        tb = self.addToolBar("Main")
        tb.setObjectName("MainToolbar")
        for a in (self.act_open, self.act_save, None, self.act_undo, self.act_redo, None):
            tb.addSeparator() if a is None else tb.addAction(a)
        tb.addWidget(QtWidgets.QLabel(" Place: "))
        for a in self.mode_actions.values():
            tb.addAction(a)
        tb.addWidget(QtWidgets.QLabel(" offset "))
        self.offset_box = QtWidgets.QDoubleSpinBox(self)
        self.offset_box.setRange(-1000.0, 1000.0)
        self.offset_box.setDecimals(1)
        self.offset_box.setSuffix(" mm")
        self.offset_box.setToolTip(
            "Surface placement: distance along the outward normal (negative = inside the organ)"
        )
        self.offset_box.valueChanged.connect(lambda v: setattr(self.viewport, "surface_offset", v))
        tb.addWidget(self.offset_box)
        tb.addSeparator()
        for a in (self.act_hull, self.act_heat, self.act_ghost):
            tb.addAction(a)
        self.camera_box = QtWidgets.QComboBox(self)
        self.camera_box.addItems([n.capitalize() for n in CAMERA_PRESETS])
        self.camera_box.setToolTip("Camera preset (LPS: left = +x, posterior = +y, superior = +z)")
        self.camera_box.activated.connect(
            lambda i: self.viewport.camera_preset(list(CAMERA_PRESETS)[i])
        )
        tb.addWidget(self.camera_box)
        tb.addSeparator()
        tb.addAction(self.act_record)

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

    def _mesh_loaded(self, report: Any) -> None:
        s = self.session
        self.viewport.load_mesh()
        if s.camera:
            self.viewport.set_camera_state(s.camera)
        elif getattr(self, "_camera_after_load", None):
            self.viewport.camera_preset(self._camera_after_load)
            self.camera_box.setCurrentIndex(list(CAMERA_PRESETS).index(self._camera_after_load))
        self.points_dock.refresh()
        self.motion_dock.refresh()
        self.timeline.set_period(s.period)
        self.plot.clear(s.period, "computing weights…")
        self.plot.title = "volume change" if s.is_closed else "mean displacement"
        self.plot.ylabel = "%" if s.is_closed else "mm"
        lines = report.lines() if hasattr(report, "lines") else [str(report)]
        name = s.mesh_path.name if s.mesh_path is not None else "mesh"
        self.report_view.setPlainText("\n".join([str(s.mesh_path), *lines, *self.warnings]))
        self.setWindowTitle(f"{name} - medideform")
        if report is not None and hasattr(report, "vertices"):
            self.statusBar().showMessage(
                f"Loaded {name}: {report.vertices:,} vertices, {report.faces:,} triangles, "
                f"{'closed' if report.closed else f'{report.holes} holes'}"
                + (" (normals flipped outward)" if getattr(report, "flipped", False) else ""),
                10000,
            )
        self.dirty = False
        self._update_enabled()

    # ------------------------------------------------------------------ frames
    def show_time(self, t: float) -> None:
        """Show the motion at time ``t``: organ, control glyphs, plot cursor."""
        s = self.session
        if self._closing or self._loading is not None or not s.has_mesh or self.viewport.dragging:
            return
        if self.viewport.mode == "deform" and not self.timeline.playing:
            self.plot.set_cursor(t)
            return
        cpu = self.viewport.cpu
        try:
            t0 = time.perf_counter()
            controls = s.controls_at(t)
            cpu["motion"] += time.perf_counter() - t0
            if s.weights_ready:
                # Playing: the viewport deforms and draws its level-of-detail proxy only.
                live = self._live()
                self.viewport.live = live  # a recording may have started: full detail then
                pts = self.viewport.show_deformed(controls, live=live)
                t0 = time.perf_counter()
                if self.plot.has_curve:
                    # The whole cycle is measured: no per-frame metrics; while playing the
                    # cursor moves at the timeline's panel rate (a repaint costs composition).
                    now = time.perf_counter()
                    if not live or now - self._cursor_last >= PANEL_INTERVAL_S:
                        self._cursor_last = now
                        self.plot.set_cursor(t)
                elif pts is not None:
                    self._plot_points(pts, t)
                cpu["metrics"] += time.perf_counter() - t0
            t0 = time.perf_counter()
            rendered = cpu["render"]
            self.viewport.update_controls(controls)
            cpu["glyphs"] += time.perf_counter() - t0 - (cpu["render"] - rendered)
        except Exception as exc:  # a broken motion must not spin an error per frame
            self.timeline.set_playing(False)
            self.errors.report(exc)
            return
        if self.first_frame_s is None and self._open_t0 is not None and s.weights_ready:
            self.first_frame_s = time.perf_counter() - self._open_t0
            log.info("first animated frame %.2f s after open", self.first_frame_s)

    def _plot_points(self, pts: np.ndarray, t: float | None) -> None:
        try:
            m = self.session.metrics(pts)
        except Exception:
            return
        v = m.get("volume_change_pct")
        if v is None:
            v = m.get("mean_displacement_mm")
        if t is None:
            self.plot.current = v
            self.plot.update()
        else:
            self.plot.add_sample(t, v)

    def _live(self) -> bool:
        """Frames are drawn with the level-of-detail proxy: playing, and no video recording
        (the video is drawn by another process at full detail; the window matches it then)."""
        recording = self.record_dialog is not None and self.record_dialog.running
        return self.timeline.playing and not recording

    def _playing_changed(self, on: bool) -> None:
        if on and self.viewport.mode == "deform":
            self.set_mode("select")
        self.viewport.set_live(self._live())  # paused: full detail at once
        if not on:
            self.timeline._show_time()

    def play(self, on: bool = True) -> None:
        self.timeline.set_playing(on)

    # ------------------------------------------------------------------ weights
    def _weights_started(self) -> None:
        self.weights_label.setText("Weights: computing…")
        self.progress.setRange(0, 0)
        self.progress.setFormat("weights %p%")
        self._busy(True)

    def _weights_progress(self, done: int, total: int) -> None:
        self.progress.setRange(0, max(total, 1))
        self.progress.setValue(done)

    def _weights_ready(self) -> None:
        if self._closing:
            return
        self._hide_progress()
        secs = self.weights.last_seconds
        log.info("weights ready (%s s computing)", None if secs is None else f"{secs:.2f}")
        n = len(self.session.controls.points)
        self.weights_label.setText(
            f"Weights: ready ({n} controls, {secs:.1f} s)" if secs is not None else "Weights: ready"
        )
        self.plot.note = ""
        self._start_curve()
        self.show_time(self.timeline.t)

    def _weights_failed(self, exc: BaseException) -> None:
        self._hide_progress()
        self.weights_label.setText("Weights: failed")
        self.plot.note = "no weights"
        self.plot.update()
        self.errors.report(exc)

    def _weights_stopped(self, why: str) -> None:
        if why == "cancelled":
            self._hide_progress()
            self.weights_label.setText("Weights: cancelled (F5 computes)")

    def _hide_progress(self) -> None:
        if self._task is None:
            self._busy(False)

    def cancel_work(self) -> None:
        """Cancel: the running export task if any, else the weights computation."""
        if self._task is not None:
            self._task.cancel()
        else:
            self.weights.cancel()

    def _start_curve(self) -> None:
        """Compute the volume curve over one cycle on a worker (when weights are ready)."""
        s = self.session
        if self._closing or not s.has_mesh or not s.weights_ready or self._curve is not None:
            return
        job = s.calibration_job()
        if job is not None:
            # Solve the heartbeat for the mesh's ejection fraction off this thread first; its
            # "ejection" event clears the key, so the curve follows when this worker ends.
            self._curve_key = ""
            worker = TaskWorker(lambda _progress: ("calibration", job.key, job.run()), self)
            worker.succeeded.connect(self._curve_done)
            worker.failed.connect(self.errors.report)
            worker.finished.connect(self._curve_finished)
            self._curve = worker
            worker.start()
            return
        key = (
            s.weights_key()
            + json.dumps(s.motion_params, sort_keys=True, default=str)
            + str(s.motion)
        )
        if key == self._curve_key:
            return
        self._curve_key = key
        period = s.period
        times = np.arange(CURVE_SAMPLES) * (period / CURVE_SAMPLES)
        heartbeat = s.requested_ejection_fraction() is not None

        def fn(progress: Any) -> tuple:
            rows = s.metrics_rows(times, progress)
            vals = [
                r["volume_change_pct"]
                if r["volume_change_pct"] is not None
                else r["mean_displacement_mm"]
                for r in rows
            ]
            ef = (
                (*s.ejection_fraction(), s.controls_ejection_fraction(), s.calibration)
                if heartbeat
                else (None, None, None, None)
            )
            heat_max = max((r["max_displacement_mm"] or 0.0) for r in rows) if rows else 0.0
            return key, period, np.asarray(vals, dtype=float), ef, heat_max

        worker = TaskWorker(fn, self)
        worker.succeeded.connect(self._curve_done)
        worker.finished.connect(self._curve_finished)
        self._curve = worker
        worker.start()

    def _curve_done(self, result: tuple) -> None:
        if result[0] == "calibration":
            self.session.install_calibration(result[1], result[2])
            return
        key, period, vals, ef, heat_max = result
        log.info("volume curve ready")
        if key != self._curve_key:
            return
        times = np.arange(len(vals)) * (period / len(vals))
        self.viewport.set_heat_max(heat_max)
        self.plot.clear(period)
        self.plot.set_curve(np.append(times, period), np.append(vals, vals[:1]))
        produced, requested, controls, calibration = ef
        if produced is not None:
            own = "" if controls is None else f", controls {100 * controls:.0f} %"
            reach = (
                ""
                if calibration is None or not calibration.limit
                else f"; the {'most' if calibration.limit == 'max' else 'least'} this mesh ejects"
            )
            self.plot.note = (
                f"ejection fraction {100 * produced:.0f} % "
                f"(asked {100 * requested:.0f} %{own}{reach})"
            )
        self.plot.update()

    def _curve_finished(self) -> None:
        w, self._curve = self._curve, None
        if w is not None:
            w.wait()  # finished is emitted just before the thread really ends
            w.deleteLater()
        if not self._curve_key and not self._closing:
            self._start_curve()

    # ------------------------------------------------------------------ editing
    def set_mode(self, mode: str) -> None:
        if mode == "deform":
            self.timeline.set_playing(False)
        self.viewport.set_mode(mode)
        self.mode_actions[mode].setChecked(True)
        if mode == "deform":
            self.viewport.show_pose()
        else:
            self.show_time(self.timeline.t)

    def undo(self) -> None:
        if self.viewport.dragging:
            return
        if not self.session.undo():
            self.statusBar().showMessage("Nothing to undo.", 3000)

    def redo(self) -> None:
        if self.viewport.dragging:
            return
        if not self.session.redo():
            self.statusBar().showMessage("Nothing to redo.", 3000)

    def escape(self) -> None:
        """Esc: cancel a drag in progress, else drop the view line."""
        if self.viewport.cancel_drag():
            return
        if self.viewport.view_line is not None:
            self.viewport.clear_view_line()
            self.viewport.render()
            self.statusBar().showMessage("View line dropped.", 3000)

    def reset_controls(self) -> None:
        self._guard(self.session.reset_controls)

    def record_keyframe(self) -> None:
        """Store the current pose at the timeline's time in the keyframes motion."""
        t = self.timeline.t
        if self._guard(self.session.add_keyframe, t) is not False:
            self.statusBar().showMessage(f"Keyframe recorded at {t:.3f} s.", 5000)

    def _guard(self, fn: Any, *args: Any, **kw: Any) -> Any:
        try:
            return fn(*args, **kw)
        except Exception as exc:
            self.errors.report(exc)
            return False

    # ------------------------------------------------------------------ misc
    def _update_enabled(self) -> None:
        has = self.session.has_mesh and self._loading is None
        for a in (
            self.act_save,
            self.act_save_as,
            self.act_import,
            self.act_export_controls,
            self.act_export_frame,
            self.act_export_series,
            self.act_export_animation,
            self.act_record,
            self.act_reset,
            self.act_compute,
            *self.mode_actions.values(),
        ):
            a.setEnabled(has)
        self.act_undo.setEnabled(has and self.session.can_undo)
        self.act_redo.setEnabled(has and self.session.can_redo)

    def set_look(
        self,
        camera: str | None = None,
        heatmap: bool = False,
        ghost: bool = False,
        hull: bool = True,
        time: float | None = None,
    ) -> None:
        """View options (the command line's --camera/--heatmap/--ghost/--hide-hull/--time)."""
        if time is not None:
            self._time_after_load = float(time)
        for act, on in ((self.act_heat, heatmap), (self.act_ghost, ghost), (self.act_hull, hull)):
            if act.isChecked() != bool(on):
                act.trigger()
        if camera:
            self._camera_after_load = camera
            if self.session.has_mesh:
                self.viewport.camera_preset(camera)

    def show_help(self) -> None:
        QtWidgets.QMessageBox.information(
            self,
            "medideform",
            (
                "Open a mesh (Ctrl+O or drop a file). The 8 grey cubes are hull points.\n"
                "Place points: On surface (A), View line (L) or type them in the table.\n"
                "Drag the selected point's blue handle; Esc cancels, Ctrl+Z undoes.\n"
                "Choose a motion, press Space to play, Ctrl+R to record a video."
            ),
        )

    def grab_window(self) -> QtGui.QPixmap:
        """The whole window as a pixmap, with the 3D view composited in (GL can grab black).

        The 3D view is captured at full detail, even while the motion plays."""
        live, self.viewport.live = self.viewport.live, False
        try:
            self.viewport.full_detail()
            return self._grab_window()
        finally:
            self.viewport.live = live

    def _grab_window(self) -> QtGui.QPixmap:
        pix = self.grab()
        img = self.viewport.plotter.screenshot(return_img=True)
        if img is not None:
            h, w = img.shape[:2]
            buf = np.ascontiguousarray(img[..., :3])
            qimg = QtGui.QImage(buf.data, w, h, 3 * w, QtGui.QImage.Format_RGB888).copy()
            pos = self.viewport.mapTo(self, QtCore.QPoint(0, 0))
            ratio = pix.devicePixelRatio() or 1.0
            target = QtCore.QRect(pos, self.viewport.size())
            painter = QtGui.QPainter(pix)
            painter.drawImage(
                QtCore.QRectF(target.x(), target.y(), target.width(), target.height()),
                qimg,
                QtCore.QRectF(0, 0, w, h),
            )
            painter.end()
            del ratio
        return pix

    def showEvent(self, e: QtGui.QShowEvent) -> None:  # noqa: N802 - Qt API
        super().showEvent(e)
        if not getattr(self, "_docks_sized", False):
            self._docks_sized = True
            QtCore.QTimer.singleShot(0, self._size_docks)

    def _size_docks(self) -> None:
        # The 3D view gets most of the width; the docks what their forms need.
        width = max(DOCK_MIN_WIDTH, int(self.width() * DOCK_WIDTH_FRACTION))
        self.resizeDocks([self.motion_dock], [width], QtCore.Qt.Horizontal)
        self.resizeDocks(
            [self.motion_dock, self.points_dock, self.plot_dock],
            [int(self.height() * f) for f in (0.48, 0.30, 0.22)],
            QtCore.Qt.Vertical,
        )

    def closeEvent(self, e: QtGui.QCloseEvent) -> None:  # noqa: N802 - Qt API
        if self.record_dialog is not None and self.record_dialog.running:
            if self.interactive:
                r = QtWidgets.QMessageBox.question(
                    self, "Recording", "A video is being recorded. Stop it and quit?"
                )
                if r != QtWidgets.QMessageBox.Yes:
                    e.ignore()
                    return
            self.record_dialog.cancel()
        if self.interactive and self.dirty and self.session.has_mesh:
            r = QtWidgets.QMessageBox.question(
                self,
                "Unsaved changes",
                "Save the session before quitting?",
                QtWidgets.QMessageBox.Save
                | QtWidgets.QMessageBox.Discard
                | QtWidgets.QMessageBox.Cancel,
            )
            if r == QtWidgets.QMessageBox.Cancel:
                e.ignore()
                return
            if r == QtWidgets.QMessageBox.Save:
                self.save()
                if self.dirty:
                    e.ignore()
                    return
        self.shutdown()
        e.accept()

    def shutdown(self) -> None:
        """Stop timers and workers, remove the running marker (a clean exit), close VTK."""
        if self._closing:
            return
        self._closing = True
        self.timeline.set_playing(False)
        self.autosave_timer.stop()
        self.weights.enabled = False  # nothing may start a computation from now on
        self.weights.cancel()
        for w in (self._task, self._curve, self._loading, self._warmup):
            if w is not None:
                w.cancel()
        self.weights.wait(30000)
        for w in (self._task, self._curve, self._loading):
            if w is not None:
                w.wait(30000)
        if self._warmup is not None:
            # A compile cannot be cancelled, and a QThread destroyed while it runs aborts the
            # process (signal 6): wait for it to end, however long a busy machine takes.
            self._warmup.wait()
        if self.record_dialog is not None and self.record_dialog.job is not None:
            self.record_dialog.job.proc.waitForFinished(10000)
        self.bridge.close()
        self._stop_autosave()
        self.viewport.close()

    def start_warmup(self) -> None:
        """Compile the weights kernel in the background, with a status message."""
        from medideform.core.celestial import kernels_cached

        if kernels_cached():
            self.statusBar().showMessage("Loading the weights kernel…")
        else:
            self.statusBar().showMessage("Weights kernel: compiling (first run only)…")

        def done(secs: float) -> None:
            log.info("kernel warm-up %.2f s", secs)
            if not self._closing:
                self.statusBar().showMessage(f"Weights kernel ready ({secs:.1f} s).", 5000)

        self._warmup = start_warmup(self, done)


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
    try:
        from medideform.datasets import synthetic_mesh_path

        return Path(synthetic_mesh_path("heart"))
    except ImportError:  # the datasets module not installed: the repository's copy
        import medideform

        return Path(medideform.__file__).resolve().parents[1] / "datasets_synthetic" / "heart.vtp"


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
    import sys

    app = create_app(sys.argv[:1])
    interactive = screenshot is None and quit_after is None
    from medideform.session import Session

    win = MainWindow(session=Session(**(session_options or {})), interactive=interactive)
    win.errors.install_excepthook()
    if size is not None:
        win.resize(*size)
    win.show()
    win.start_warmup()
    # A mesh opened with a motion gets that motion's suggested controls (as `animate` does).
    suggested = motion is not None and path is not None and not str(path).endswith(SESSION_SUFFIX)
    if path is None:
        path = str(default_mesh())
        motion = motion or "heartbeat"
        suggested = True
        play = True if play is None else play
    status = {"code": 0}
    if not interactive:

        def failed(msg: str) -> None:
            # A scripted run (--screenshot/--quit-after) that cannot open its file stops at once.
            if not win.session.has_mesh:
                print(f"medideform: error: {msg}", file=sys.stderr)
                status["code"] = 2
                win.close()
                app.quit()

        win.openFailed.connect(failed)

    def first_open() -> None:
        if not win.open_path(
            path, motion=motion, suggested=suggested, play=bool(play), load_options=load_options
        ):
            if not interactive and win.open_error is None:
                win.openFailed.emit(
                    win.errors.messages[-1] if win.errors.messages else "cannot open"
                )

    QtCore.QTimer.singleShot(0, first_open)
    QtCore.QTimer.singleShot(0, win.offer_restore)
    if look:
        win.set_look(**look)
    if quit_after is not None:
        deadline = time.monotonic() + float(quit_after) + SCREENSHOT_MAX_WAIT_S

        def finish() -> None:
            busy = win.loading or win.weights.busy or win._curve is not None
            if screenshot is not None and busy and time.monotonic() < deadline:
                # A screenshot shows the finished state: wait for the load and the weights.
                QtCore.QTimer.singleShot(250, finish)
                return
            if screenshot is not None:
                pix = win.grab_window()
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
