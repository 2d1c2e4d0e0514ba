"""The window's file actions: open (in the background), recent files, drag and drop, sessions,
control-point files, exports (frame, series and animation on a worker) and the video recorder.

A mixin of :class:`medideform.gui.app.MainWindow`: it uses the window's session, status bar,
error reporter, progress bar and settings.
"""

from __future__ import annotations

import logging
import os
import time
from pathlib import Path
from typing import Any

from PyQt5 import QtGui, QtWidgets

from medideform.core.errors import MedideformError
from medideform.core.inputs import check_regular_file
from medideform.formats import CONTROLS_SUFFIX, SESSION_SUFFIX
from medideform.gui.record_dialog import RecordDialog
from medideform.gui.workers import TaskWorker

log = logging.getLogger("medideform.gui")

MAX_RECENT = 8
MESH_FILTER = (
    "Meshes (*.stl *.STL *.vtp *.vtk *.obj *.ply *.off);;"
    "Label maps (*.nii *.nii.gz *.nrrd *.seg.nrrd *.mha *.mhd);;Sessions (*.mdf.json);;"
    "All files (*)"
)


class FileActions:
    """Open / save / import / export / record, for the main window."""

    def open_path(
        self,
        path: str | os.PathLike,
        *,
        motion: str | None = None,
        suggested: bool = False,
        play: bool = False,
        motion_params: dict | None = None,
        restored: tuple[Any, Path | None] | None = None,
        load_options: dict | None = None,
    ) -> bool:
        """Open a mesh, a session (.mdf.json) or control points (.mrk.json) in the background.

        Returns False if another load is still running or the path is not a readable regular
        file (said in a dialog). ``motion`` (with ``motion_params``), ``suggested`` and ``play``
        are applied once the mesh is in (the command line's defaults). ``restored`` is
        (slot, origin) for an autosave. ``load_options`` go to ``Session.open_mesh`` (a label
        map's ``labels``, ``target_vertices``, ``label_table``); a label map of several labels
        opened without them asks which organs to make first.
        """
        path = Path(path)
        if self._loading is not None:
            self.statusBar().showMessage("Still loading the previous file…", 4000)
            return False
        try:  # a FIFO would block the loader for ever, /dev/zero fill the memory
            check_regular_file(path, "the file")
        except MedideformError as exc:
            self.errors.report(exc, "Cannot open")
            return False
        name = path.name.lower()
        if name.endswith(CONTROLS_SUFFIX) or name.endswith(".fcsv"):
            if self._guard(self.session.import_controls, path) is not False:
                self.statusBar().showMessage(f"Imported control points from {path.name}.", 5000)
            return True
        is_session = name.endswith(SESSION_SUFFIX)
        from medideform.io.labelmaps import is_labelmap

        if is_labelmap(path) and not (load_options or {}).get("labels") and self.interactive:
            return self._choose_labels(
                path,
                dict(
                    motion=motion,
                    suggested=suggested,
                    play=play,
                    motion_params=motion_params,
                    load_options=load_options,
                ),
            )
        self.timeline.set_playing(False)
        self.weights.cancel()
        self.viewport.set_mode("select")
        self.mode_actions["select"].setChecked(True)
        self._open_t0 = time.perf_counter()
        self.first_frame_s = None
        s = self.session

        def fn(_progress: Any) -> list[str]:
            warnings = []
            if is_session:
                warnings = s.open_session(path)
            else:
                s.open_mesh(path, **(load_options or {}))
            if motion is not None:
                s.set_motion(motion, motion_params)
            if suggested:
                s.use_suggested_controls()
            return list(warnings or [])

        worker = TaskWorker(fn, self)
        worker.succeeded.connect(lambda w: self._opened(path, is_session, w, play, restored))
        worker.failed.connect(self._open_failed)
        worker.finished.connect(self._open_finished)
        self._loading = worker
        self.progress.setRange(0, 0)
        self.progress.setFormat("loading")
        self._busy(True, cancel=False)
        self.weights_label.setText(f"Loading {path.name}…")
        self._update_enabled()
        worker.start()
        return True

    def _choose_labels(self, path: Path, open_kwargs: dict) -> bool:
        """Read the label map's labels on a worker, then ask which to open (one label: no
        question)."""
        from medideform.io.labelmaps import read_labelmap

        table = (open_kwargs.get("load_options") or {}).get("label_table")
        worker = TaskWorker(lambda _progress: read_labelmap(path, label_table=table), self)

        def read(labelmap) -> None:
            if len(labelmap.segments) == 1:
                names = [labelmap.segments[0].label]
            else:
                from medideform.gui.label_dialog import LabelDialog

                dialog = LabelDialog(labelmap, self)
                self.label_dialog = dialog  # tests drive it
                if dialog.exec_() != QtWidgets.QDialog.Accepted or not dialog.chosen():
                    self.statusBar().showMessage(f"Did not open {path.name}.", 4000)
                    return
                names = dialog.chosen()
            options = dict(open_kwargs.pop("load_options") or {}, labels=names)
            self.open_path(path, load_options=options, **open_kwargs)

        worker.succeeded.connect(read)
        worker.failed.connect(lambda msg: self.errors.report(msg, "Cannot open"))
        self.statusBar().showMessage(f"Reading the labels of {path.name}…")
        worker.start()
        self._label_reader = worker  # kept alive until it finishes
        return True

    def _opened(
        self,
        path: Path,
        is_session: bool,
        warnings: list[str],
        play: bool,
        restored: tuple[Any, Path | None] | None = None,
    ) -> None:
        self.warnings = warnings
        self.session_path = path if is_session else None
        self.last_loaded = str(path)
        self.dirty = False
        if restored is not None:  # an autosave: it belongs to its project, never to the slot
            self._restored(*restored)
        else:
            self._add_recent(path)
        for w in warnings:
            self.errors.report(w) if self.interactive else log.warning("%s", w)
            self.statusBar().showMessage(w, 10000)
        if warnings:
            self.report_view.appendPlainText("\n".join(warnings))
        self._pending_play = play

    def _open_failed(self, exc: BaseException) -> None:
        self.open_error = self.errors.report(exc, "Cannot open")
        self.openFailed.emit(self.open_error)
        self.weights_label.setText("Weights: -" if not self.session.has_mesh else "")

    def _open_finished(self) -> None:
        if self._open_t0 is not None:
            log.info("open finished %.2f s after the request", time.perf_counter() - self._open_t0)
        w, self._loading = self._loading, None
        if w is not None:
            w.wait()  # finished is emitted just before the thread really ends
            w.deleteLater()
        self._hide_progress()
        s = self.session
        if s.has_mesh:
            # Events queued while loading are processed by now; draw the state once more.
            self.viewport.update_controls()
            self.points_dock.refresh()
            self.motion_dock.refresh()
            self.timeline.set_period(s.period)
            if s.weights_ready:
                self._weights_ready()
            else:
                self.weights.start_now()
            moment = getattr(self, "_time_after_load", None)
            if moment is not None:  # --time: show that moment of the cycle, paused
                self.timeline.set_playing(False)
                self.timeline.seek(float(moment))
            elif getattr(self, "_pending_play", False):
                self.timeline.seek(0.0)
                self.timeline.set_playing(True)
        self._pending_play = False
        self._update_enabled()

    @property
    def loading(self) -> bool:
        return self._loading is not None

    def open_dialog(self) -> None:
        start = str(self.settings.value("last_dir", str(Path.home())))
        path, _ = QtWidgets.QFileDialog.getOpenFileName(
            self, "Open mesh or session", start, MESH_FILTER
        )
        if path:
            self.settings.setValue("last_dir", str(Path(path).parent))
            self.open_path(path)

    def _add_recent(self, path: Path) -> None:
        recent = [str(path.resolve())] + [
            p for p in self.recent_files() if p != str(path.resolve())
        ]
        self.settings.setValue("recent", recent[:MAX_RECENT])
        self._fill_recent()

    def recent_files(self) -> list[str]:
        v = self.settings.value("recent", [])
        if isinstance(v, str):
            v = [v]
        return [str(p) for p in (v or [])]

    def _fill_recent(self) -> None:
        self.recent_menu.clear()
        files = self.recent_files()
        for p in files:
            self.recent_menu.addAction(Path(p).name, lambda p=p: self.open_path(p)).setToolTip(p)
        self.recent_menu.setEnabled(bool(files))

    def dragEnterEvent(self, e: QtGui.QDragEnterEvent) -> None:  # noqa: N802 - Qt API
        if e.mimeData().hasUrls() and any(u.isLocalFile() for u in e.mimeData().urls()):
            e.acceptProposedAction()

    def dropEvent(self, e: QtGui.QDropEvent) -> None:  # noqa: N802 - Qt API
        files = [u.toLocalFile() for u in e.mimeData().urls() if u.isLocalFile()]
        if files:
            e.acceptProposedAction()
            self.open_path(files[0])

    def _save_to(self, path: Path) -> Path:
        self.session.camera = self.viewport.camera_state()
        return self.session.save_session(path)

    def save_session_to(self, path: str | os.PathLike) -> bool:
        """Save the session to ``path`` (``.mdf.json`` appended if missing)."""
        path = Path(path)
        if not path.name.lower().endswith(SESSION_SUFFIX):
            path = path.with_name(path.name + SESSION_SUFFIX)
        if self._guard(self._save_to, path) is False:
            return False
        self.session_path = path
        self.dirty = False
        self._drop_adopted()  # a restored session is safe in its project now
        self._add_recent(path)
        self.statusBar().showMessage(f"Saved {path}", 5000)
        return True

    def save(self) -> None:
        if self.session_path is None:
            self.save_as()
        else:
            self.save_session_to(self.session_path)

    def save_as(self) -> None:
        if not self.session.has_mesh:
            return
        start = self.session_path or (
            self.session.mesh_path.with_suffix("").with_suffix(SESSION_SUFFIX)
        )
        path, _ = QtWidgets.QFileDialog.getSaveFileName(
            self, "Save session", str(start), "Sessions (*.mdf.json)"
        )
        if path:
            self.save_session_to(path)

    def import_controls_dialog(self) -> None:
        path, _ = QtWidgets.QFileDialog.getOpenFileName(
            self,
            "Import control points",
            str(self._default_dir()),
            "3D Slicer markups (*.mrk.json);;CSV (*.csv);;All files (*)",
        )
        if path:
            self.open_path(path) if path.lower().endswith(CONTROLS_SUFFIX) else self._guard(
                self.session.import_controls, path
            )

    def export_controls_dialog(self) -> None:
        path, _ = QtWidgets.QFileDialog.getSaveFileName(
            self,
            "Export control points",
            str(self._default_dir() / "controls.mrk.json"),
            "3D Slicer markups (*.mrk.json)",
        )
        if path and self._guard(self.session.export_controls, path) is not False:
            self.statusBar().showMessage(f"Wrote {path}", 5000)

    def _default_dir(self) -> Path:
        mp = self.session.mesh_path if self.session.has_mesh else None
        return mp.parent if mp is not None else Path.home()

    def export_frame_to(self, path: str | os.PathLike) -> bool:
        """Write the mesh as shown now: the pose in deform mode, else the motion at the time."""
        s = self.session
        if self.viewport.mode == "deform" or s.motion is None:
            t = None
        else:
            t = self.timeline.t
        if self._guard(s.export_mesh, Path(path), t) is False:
            return False
        self.statusBar().showMessage(f"Wrote {path}", 5000)
        return True

    def export_frame_dialog(self) -> None:
        path, _ = QtWidgets.QFileDialog.getSaveFileName(
            self,
            "Export current frame",
            str(self._default_dir() / "frame.stl"),
            "STL (*.stl);;VTP (*.vtp);;PLY (*.ply);;OBJ (*.obj)",
        )
        if path:
            self.export_frame_to(path)

    def export_series_to(
        self, directory: str | os.PathLike, fmt: str = "vtp", fps: float = 30, cycles: float = 1.0
    ) -> TaskWorker | None:
        """Write one mesh per frame on a worker with progress; returns the worker."""
        s = self.session
        if self._task is not None:
            self.statusBar().showMessage("An export is already running.", 4000)
            return None
        try:
            times = s.frame_times(fps=fps, cycles=cycles)
            if not s.weights_ready:
                raise ValueError("weights are still computing; export once they are ready")
        except Exception as exc:
            self.errors.report(exc)
            return None
        return self._start_export(
            lambda progress: s.export_series(Path(directory), fmt, times, progress),
            len(times),
            lambda files: f"Wrote {len(files)} files to {directory}",
            8000,
        )

    def _start_export(self, fn, total: int, done_text, shown_ms: int) -> TaskWorker:
        """Run an export ``fn(progress)`` on a worker with the status bar's progress and Cancel;
        ``done_text(result)`` is the message shown for ``shown_ms`` when it finishes."""
        worker = TaskWorker(fn, self)
        worker.progress.connect(self._task_progress)
        worker.succeeded.connect(lambda res: self.statusBar().showMessage(done_text(res), shown_ms))
        worker.failed.connect(self.errors.report)
        worker.cancelled.connect(lambda: self.statusBar().showMessage("Export cancelled.", 5000))
        worker.finished.connect(self._task_finished)
        self._task = worker
        self.progress.setRange(0, total)
        self.progress.setValue(0)
        self.progress.setFormat("export %v/%m")
        self._busy(True)
        worker.start()
        return worker

    def _task_progress(self, done: int, total: int) -> None:
        self.progress.setRange(0, max(total, 1))
        self.progress.setValue(done)

    def _task_finished(self) -> None:
        w, self._task = self._task, None
        if w is not None:
            w.wait()  # finished is emitted just before the thread really ends
            w.deleteLater()
        if not self.weights.busy:
            self._busy(False)

    def export_series_dialog(self) -> None:
        d = QtWidgets.QFileDialog.getExistingDirectory(
            self, "Export frame series into folder", str(self._default_dir())
        )
        if not d:
            return
        fmt, ok = QtWidgets.QInputDialog.getItem(
            self,
            "Frame series",
            "Format (VTP comes with a .pvd for ParaView):",
            ["vtp", "stl"],
            0,
            False,
        )
        if ok:
            self.export_series_to(d, fmt)

    def export_animation_to(
        self, path: str | os.PathLike, fps: float = 30, cycles: float = 1.0
    ) -> TaskWorker | None:
        """Write the motion as a .glb (morph targets) or an offline .html page, on a worker."""
        from medideform.share import GLB_SUFFIXES, export_animation

        s = self.session
        path = Path(path)
        if self._task is not None:
            self.statusBar().showMessage("An export is already running.", 4000)
            return None
        try:
            if not s.has_mesh:
                raise ValueError("open a mesh first")
            times = s.frame_times(fps=fps, cycles=cycles)
            if not s.weights_ready:
                raise ValueError("weights are still computing; export once they are ready")
        except Exception as exc:
            self.errors.report(exc)
            return None
        as_glb = path.suffix.lower() in GLB_SUFFIXES
        return self._start_export(
            lambda progress: export_animation(
                s,
                times,
                glb=path if as_glb else None,
                html=None if as_glb else path,
                progress=progress,
            ),
            len(times),
            lambda res: f"Wrote {path} ({res[1].summary()})",
            15000,
        )

    def export_animation_dialog(self) -> None:
        path, chosen = QtWidgets.QFileDialog.getSaveFileName(
            self,
            "Export animation",
            str(self._default_dir() / "animation.glb"),
            "glTF binary with morph targets (*.glb);;Web page that plays offline (*.html)",
        )
        if not path:
            return
        if Path(path).suffix.lower() not in (".glb", ".html", ".htm"):
            path += ".html" if "html" in chosen else ".glb"
        self.export_animation_to(path)

    def show_record_dialog(self) -> RecordDialog | None:
        if not self.session.has_mesh:
            self.errors.report("Open a mesh first.")
            return None
        if self.record_dialog is None:
            cache = self.session.cache_dir
            self.record_dialog = RecordDialog(
                self._save_to, self._default_dir(), self, work_dir=self.state, cache_dir=cache
            )
            self.record_dialog.failed.connect(self.errors.report)
            self.record_dialog.recorded.connect(
                lambda p: self.statusBar().showMessage(f"Recorded {p}", 10000)
            )
        self.record_dialog.heatmap.setChecked(self.viewport.heatmap)
        self.record_dialog.ghost.setChecked(self.viewport.ghost)
        self.record_dialog.show()
        self.record_dialog.raise_()
        return self.record_dialog
