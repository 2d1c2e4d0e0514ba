"""The window's exports: the frame shown, a frame series and the animation (on a worker, with
progress and Cancel), and the video recorder's dialog."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from PyQt5 import QtCore, QtWidgets

from medideform.formats import SERIES_FORMATS
from medideform.gui.errors import ErrorReporter
from medideform.gui.files import default_dir
from medideform.gui.record_dialog import RecordDialog
from medideform.gui.status import StatusPanel
from medideform.gui.timeline import Timeline
from medideform.gui.workers import TaskWorker

if TYPE_CHECKING:
    from medideform.gui.viewport import Viewport
    from medideform.session import Session


class ExportController(QtCore.QObject):
    """Exports of what the window shows, and the recorder.

    Parameters
    ----------
    session : Session
        What is exported.
    viewport : Viewport
        Its mode (deform: the pose is exported) and its heat map and ghost options.
    timeline : Timeline
        The time of the frame shown.
    status : StatusPanel
        Runs the export as the window's one task (progress, Cancel, messages).
    errors : ErrorReporter
        Where a refused or failed export is said.
    save_to : callable
        Writes the session to a path (the recorder records a saved copy of it).
    work_dir : Path
        The recorder's working folder (the state folder).
    parent : QWidget
        The window (parent of the dialogs).
    interactive : bool
        False: never a question (a recording is stopped at quit).
    """

    def __init__(
        self,
        session: Session,
        viewport: Viewport,
        timeline: Timeline,
        status: StatusPanel,
        errors: ErrorReporter,
        save_to: Callable[[Path], Path],
        work_dir: Path,
        parent: QtWidgets.QWidget,
        interactive: bool = True,
    ) -> None:
        super().__init__(parent)
        self.session = session
        self.viewport = viewport
        self.timeline = timeline
        self.status = status
        self.errors = errors
        self.save_to = save_to
        self.work_dir = work_dir
        self.parent_widget = parent
        self.interactive = interactive
        #: The recorder's dialog once opened (it stays for the next recording).
        self.record_dialog: RecordDialog | None = None

    @property
    def recording(self) -> bool:
        """A video is being recorded."""
        return self.record_dialog is not None and self.record_dialog.running

    def export_frame_to(self, path: str | os.PathLike) -> bool:
        """Write the mesh as shown now: the pose in deform mode, else the motion at the time."""
        s = self.session
        if self.viewport.mode == "deform" or s.motion is None:
            t = None
        else:
            t = self.timeline.t
        if self.errors.guard(s.export_mesh, Path(path), t) is False:
            return False
        self.status.message(f"Wrote {path}", 5000)
        return True

    def export_frame_dialog(self) -> None:
        path, _ = QtWidgets.QFileDialog.getSaveFileName(
            self.parent_widget,
            "Export current frame",
            str(default_dir(self.session) / "frame.stl"),
            "STL (*.stl);;VTP (*.vtp);;PLY (*.ply);;OBJ (*.obj)",
        )
        if path:
            self.export_frame_to(path)

    def _frame_times(self, fps: float, cycles: float) -> np.ndarray | None:
        """The export's frame times, or None once the reason it cannot run is reported."""
        s = self.session
        if self.status.task is not None:
            self.status.message("An export is already running.", 4000)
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
        return times

    def _start(self, fn, total: int, done_text, shown_ms: int) -> TaskWorker:
        """Run an export ``fn(progress)`` as the window's task; ``done_text(result)`` is the
        message shown for ``shown_ms`` when it finishes."""
        worker = TaskWorker(fn, self)
        worker.succeeded.connect(lambda res: self.status.message(done_text(res), shown_ms))
        return self.status.run_task(worker, "export %v/%m", total, "Export cancelled.")

    def export_series_to(
        self, directory: str | os.PathLike, fmt: str = "vtp", fps: float = 30, cycles: float = 1.0
    ) -> TaskWorker | None:
        """Write one mesh per frame on a worker with progress; returns the worker."""
        s = self.session
        times = self._frame_times(fps, cycles)
        if times is None:
            return None
        return self._start(
            lambda progress: s.export_series(Path(directory), fmt, times, progress),
            len(times),
            lambda files: f"Wrote {len(files)} files to {directory}",
            8000,
        )

    def export_series_dialog(self) -> None:
        d = QtWidgets.QFileDialog.getExistingDirectory(
            self.parent_widget, "Export frame series into folder", str(default_dir(self.session))
        )
        if not d:
            return
        fmt, ok = QtWidgets.QInputDialog.getItem(
            self.parent_widget,
            "Frame series",
            "Format (VTP comes with a .pvd for ParaView; VTKHDF is one file, ParaView 5.12+):",
            list(SERIES_FORMATS),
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
        times = self._frame_times(fps, cycles)
        if times is None:
            return None
        as_glb = path.suffix.lower() in GLB_SUFFIXES
        return self._start(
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
            self.parent_widget,
            "Export animation",
            str(default_dir(self.session) / "animation.glb"),
            "glTF binary with morph targets (*.glb);;Web page that plays offline (*.html)",
        )
        if not path:
            return
        if Path(path).suffix.lower() not in (".glb", ".html", ".htm"):
            path += ".html" if "html" in chosen else ".glb"
        self.export_animation_to(path)

    # ------------------------------------------------------------------ video
    def show_record_dialog(self) -> RecordDialog | None:
        if not self.session.has_mesh:
            self.errors.report("Open a mesh first.")
            return None
        if self.record_dialog is None:
            self.record_dialog = RecordDialog(
                self.save_to,
                default_dir(self.session),
                self.parent_widget,
                work_dir=self.work_dir,
                cache_dir=self.session.cache_dir,
            )
            self.record_dialog.failed.connect(self.errors.report)
            self.record_dialog.recorded.connect(
                lambda p: self.status.message(f"Recorded {p}", 10000)
            )
        self.record_dialog.heatmap.setChecked(self.viewport.heatmap)
        self.record_dialog.ghost.setChecked(self.viewport.ghost)
        self.record_dialog.show()
        self.record_dialog.raise_()
        return self.record_dialog

    def may_stop_recording(self) -> bool:
        """At quit: stop a recording unless the user wants it to go on (True: it is stopped)."""
        if not self.recording:
            return True
        if self.interactive:
            box = QtWidgets.QMessageBox
            r = box.question(
                self.parent_widget, "Recording", "A video is being recorded. Stop it and quit?"
            )
            if r != box.Yes:
                return False
        self.record_dialog.cancel()
        return True

    def wait_recording(self, ms: int = 10000) -> None:
        """Wait up to ``ms`` for the recorder's process to end (at exit)."""
        if self.record_dialog is not None and self.record_dialog.job is not None:
            self.record_dialog.job.proc.waitForFinished(ms)
