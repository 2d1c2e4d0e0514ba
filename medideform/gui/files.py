"""The window's files: open (in the background), recent files, sessions and control points.

:class:`FileController` opens a mesh, a session or control points on a worker and says when a
load starts and ends (signals the window turns into view updates); it saves sessions and reads
and writes control-point files. :class:`RecentFiles` is the File > Open recent menu. Exports
and the video recorder are in :mod:`medideform.gui.exports`.
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from PyQt5 import QtCore, QtWidgets

from medideform.core.errors import MedideformError
from medideform.core.inputs import check_regular_file
from medideform.formats import CONTROLS_SUFFIX, SESSION_SUFFIX
from medideform.gui.errors import ErrorReporter
from medideform.gui.state import WindowState
from medideform.gui.status import StatusPanel
from medideform.gui.workers import TaskWorker

if TYPE_CHECKING:
    from medideform.gui.viewport import Viewport
    from medideform.session import Session

log = logging.getLogger("medideform.gui")

MAX_RECENT = 8
MESH_FILTER = (
    "Meshes (*.stl *.STL *.vtp *.vtk *.obj *.ply *.off);;"
    "Label maps (*.nii *.nii.gz *.nrrd *.seg.nrrd *.mha *.mhd);;Sessions (*.mdf.json);;"
    "All files (*)"
)


def default_dir(session: Session) -> Path:
    """Where file dialogs start: the mesh's folder, else the home folder."""
    mp = session.mesh_path if session.has_mesh else None
    return mp.parent if mp is not None else Path.home()


def local_files(mime: QtCore.QMimeData) -> list[str]:
    """The local files a drag carries (drag and drop onto the window opens the first)."""
    return [u.toLocalFile() for u in mime.urls() if u.isLocalFile()] if mime.hasUrls() else []


class RecentFiles:
    """File > Open recent: the last ``MAX_RECENT`` files opened or saved, kept in the settings.

    Parameters
    ----------
    settings : QSettings
        Where the list is kept.
    open_path : callable
        Called with the path the user picks.
    parent : QWidget
        The menu's parent.
    """

    def __init__(
        self,
        settings: QtCore.QSettings,
        open_path: Callable[[str], object],
        parent: QtWidgets.QWidget,
    ) -> None:
        self.settings = settings
        self.open_path = open_path
        self.menu = QtWidgets.QMenu("Open &recent", parent)
        self.fill()

    def files(self) -> list[str]:
        v = self.settings.value("recent", [])
        if isinstance(v, str):
            v = [v]
        return [str(p) for p in (v or [])]

    def add(self, path: Path) -> None:
        here = str(path.resolve())
        recent = [here] + [p for p in self.files() if p != here]
        self.settings.setValue("recent", recent[:MAX_RECENT])
        self.fill()

    def fill(self) -> None:
        self.menu.clear()
        files = self.files()
        for p in files:
            self.menu.addAction(Path(p).name, lambda p=p: self.open_path(p)).setToolTip(p)
        self.menu.setEnabled(bool(files))


class LabelChooser(QtCore.QObject):
    """Which organs of a label map to open: its labels read on a worker, then a dialog (one
    label: no question).

    Parameters
    ----------
    status : StatusPanel
        Status messages.
    errors : ErrorReporter
        Where a label map that cannot be read is said.
    parent : QWidget
        The window (parent of the dialog).
    """

    def __init__(self, status: StatusPanel, errors: ErrorReporter, parent: QtWidgets.QWidget):
        super().__init__(parent)
        self.status = status
        self.errors = errors
        self.parent_widget = parent
        #: The dialog on screen while the organs are chosen (tests drive it).
        self.dialog: QtWidgets.QDialog | None = None
        self._reader: TaskWorker | None = None

    def choose(
        self, path: Path, table: str | os.PathLike | None, chosen: Callable[[list[str]], None]
    ) -> None:
        """Read ``path``'s labels (names from ``table`` if given), ask, then ``chosen(names)``."""
        from medideform.io.labelmaps import read_labelmap

        worker = TaskWorker(lambda _progress: read_labelmap(path, label_table=table), self)

        def read(labelmap) -> None:
            if len(labelmap.segments) == 1:
                chosen([labelmap.segments[0].label])
                return
            from medideform.gui.label_dialog import LabelDialog

            self.dialog = dialog = LabelDialog(labelmap, self.parent_widget)
            if dialog.exec_() != QtWidgets.QDialog.Accepted or not dialog.chosen():
                self.status.message(f"Did not open {path.name}.", 4000)
                return
            chosen(dialog.chosen())

        worker.succeeded.connect(read)
        worker.failed.connect(lambda msg: self.errors.report(msg, "Cannot open"))
        self.status.message(f"Reading the labels of {path.name}…")
        worker.start()
        self._reader = worker  # kept alive until it finishes


class FileController(QtCore.QObject):
    """Open (on a worker), save and the control-point files, for the window.

    Parameters
    ----------
    session : Session
        What is opened and saved.
    state : WindowState
        Shared with the window's other parts: ``path``, ``dirty``, ``loading`` and the open's
        ``warnings``, ``last_loaded``, ``opened_at``.
    viewport : Viewport
        Its camera is saved with the session.
    status : StatusPanel
        The status bar (loading progress, messages).
    errors : ErrorReporter
        Where a file that cannot be opened or written is said.
    settings : QSettings
        The last folder and the recent files.
    report : QPlainTextEdit
        The mesh report, which gets the open's warnings.
    parent : QWidget
        The window (parent of the dialogs).
    interactive : bool
        False: no dialog (a label map needs its labels given).

    Signals
    -------
    loadStarting()   a load begins (``state.loading`` is set): stop what shows the old mesh
    loadFinished(bool)  the load ended, ``state.loading`` is clear (True: play once shown)
    openFailed(str)  a file could not be opened (the one-line message)
    saved()          the session was saved to its file
    """

    loadStarting = QtCore.pyqtSignal()
    loadFinished = QtCore.pyqtSignal(bool)
    openFailed = QtCore.pyqtSignal(str)
    saved = QtCore.pyqtSignal()

    def __init__(
        self,
        session: Session,
        state: WindowState,
        viewport: Viewport,
        status: StatusPanel,
        errors: ErrorReporter,
        settings: QtCore.QSettings,
        report: QtWidgets.QPlainTextEdit,
        parent: QtWidgets.QWidget,
        interactive: bool = True,
    ) -> None:
        super().__init__(parent)
        self.session = session
        self.state = state
        self.viewport = viewport
        self.status = status
        self.errors = errors
        self.settings = settings
        self.report = report
        self.parent_widget = parent
        self.interactive = interactive
        self.recent = RecentFiles(settings, self.open_path, parent)
        #: The last open's one-line error, if it failed.
        self.open_error: str | None = None
        self.labels = LabelChooser(status, errors, parent)
        self._loader: TaskWorker | None = None
        self._pending_play = False

    # ------------------------------------------------------------------ open
    def open_path(
        self,
        path: str | os.PathLike,
        *,
        motion: str | None = None,
        suggested: bool = False,
        play: bool = False,
        motion_params: dict | None = None,
        on_opened: Callable[[], None] | None = None,
        load_options: dict | None = None,
    ) -> bool:
        """Open a mesh, a session (.mdf.json) or control points (.mrk.json) in the background.

        Returns False if another load is still running or the path is not a readable regular
        file (said in a dialog). ``motion`` (with ``motion_params``), ``suggested`` and ``play``
        are applied once the mesh is in (the command line's defaults). ``on_opened`` replaces
        adding the file to the recent files once it is in (an autosave: it belongs to its
        project, never to its slot). ``load_options`` go to ``Session.open_mesh`` (a label
        map's ``labels``, ``target_vertices``, ``label_table``); a label map of several labels
        opened without them asks which organs to make first.
        """
        path = Path(path)
        if self.state.loading:
            self.status.message("Still loading the previous file…", 4000)
            return False
        try:  # a FIFO would block the loader for ever, /dev/zero fill the memory
            check_regular_file(path, "the file")
        except MedideformError as exc:
            self.errors.report(exc, "Cannot open")
            return False
        name = path.name.lower()
        if name.endswith(CONTROLS_SUFFIX) or name.endswith(".fcsv"):
            if self.errors.guard(self.session.import_controls, path) is not False:
                self.status.message(f"Imported control points from {path.name}.", 5000)
            return True
        is_session = name.endswith(SESSION_SUFFIX)
        from medideform.io.labelmaps import is_labelmap

        if is_labelmap(path) and not (load_options or {}).get("labels") and self.interactive:

            def chosen(names: list[str]) -> None:
                options = dict(load_options or {}, labels=names)
                again = dict(motion=motion, suggested=suggested, play=play)
                self.open_path(path, **again, motion_params=motion_params, load_options=options)

            self.labels.choose(path, (load_options or {}).get("label_table"), chosen)
            return True
        s = self.session

        def fn(_progress: Callable[[int, int], bool]) -> list[str]:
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

        self.state.opened_at = time.perf_counter()
        self.state.first_frame_s = None
        worker = TaskWorker(fn, self)
        worker.succeeded.connect(lambda w: self._opened(path, is_session, w, play, on_opened))
        worker.failed.connect(self._open_failed)
        worker.finished.connect(self._open_finished)
        self._loader = worker
        self.state.loading = True
        self.loadStarting.emit()
        self.status.spin("loading", cancel=False)
        self.status.weights_label.setText(f"Loading {path.name}…")
        worker.start()
        return True

    def _opened(
        self,
        path: Path,
        is_session: bool,
        warnings: list[str],
        play: bool,
        on_opened: Callable[[], None] | None,
    ) -> None:
        st = self.state
        st.warnings = warnings
        st.path = path if is_session else None
        st.last_loaded = str(path)
        st.dirty = False
        if on_opened is not None:
            on_opened()
        else:
            self.recent.add(path)
        for w in warnings:
            self.errors.report(w) if self.interactive else log.warning("%s", w)
            self.status.message(w, 10000)
        if warnings:
            self.report.appendPlainText("\n".join(warnings))
        self._pending_play = play

    def _open_failed(self, exc: BaseException) -> None:
        self.open_error = self.errors.report(exc, "Cannot open")
        self.openFailed.emit(self.open_error)
        self.status.weights_label.setText("Weights: -" if not self.session.has_mesh else "")

    def _open_finished(self) -> None:
        if self.state.opened_at is not None:
            took = time.perf_counter() - self.state.opened_at
            log.info("open finished %.2f s after the request", took)
        w, self._loader = self._loader, None
        self.state.loading = False
        if w is not None:
            w.wait()  # finished is emitted just before the thread really ends
            w.deleteLater()
        self.status.hide_progress()
        play, self._pending_play = self._pending_play, False
        self.loadFinished.emit(play)

    def open_dialog(self) -> None:
        start = str(self.settings.value("last_dir", str(Path.home())))
        path, _ = QtWidgets.QFileDialog.getOpenFileName(
            self.parent_widget, "Open mesh or session", start, MESH_FILTER
        )
        if path:
            self.settings.setValue("last_dir", str(Path(path).parent))
            self.open_path(path)

    def stop(self) -> None:
        """Ask a running load to stop (at exit)."""
        if self._loader is not None:
            self._loader.cancel()

    def wait(self, ms: int) -> None:
        if self._loader is not None:
            self._loader.wait(ms)

    # ------------------------------------------------------------------ save
    def save_to(self, path: Path) -> Path:
        """Write the session with the camera as shown to ``path`` (the autosave's and the
        recorder's save too); raises what the writer raises."""
        self.session.camera = self.viewport.camera_state()
        return self.session.save_session(path)

    def save_session_to(self, path: str | os.PathLike) -> bool:
        """Save the session to ``path`` (``.mdf.json`` appended if missing)."""
        path = Path(path)
        if not path.name.lower().endswith(SESSION_SUFFIX):
            path = path.with_name(path.name + SESSION_SUFFIX)
        if self.errors.guard(self.save_to, path) is False:
            return False
        self.state.path = path
        self.state.dirty = False
        self.saved.emit()
        self.recent.add(path)
        self.status.message(f"Saved {path}", 5000)
        return True

    def save(self) -> None:
        if self.state.path is None:
            self.save_as()
        else:
            self.save_session_to(self.state.path)

    def save_as(self) -> None:
        if not self.session.has_mesh:
            return
        start = self.state.path or (
            self.session.mesh_path.with_suffix("").with_suffix(SESSION_SUFFIX)
        )
        path, _ = QtWidgets.QFileDialog.getSaveFileName(
            self.parent_widget, "Save session", str(start), "Sessions (*.mdf.json)"
        )
        if path:
            self.save_session_to(path)

    def may_discard(self) -> bool:
        """True if unsaved changes may go (at quit): there are none, nobody to ask (not
        interactive), or the user saved or discarded them."""
        if not (self.interactive and self.state.dirty and self.session.has_mesh):
            return True
        box = QtWidgets.QMessageBox
        r = box.question(
            self.parent_widget,
            "Unsaved changes",
            "Save the session before quitting?",
            box.Save | box.Discard | box.Cancel,
        )
        if r == box.Save:
            self.save()
            return not self.state.dirty
        return r != box.Cancel

    # ------------------------------------------------------------------ control points
    def import_controls_dialog(self) -> None:
        path, _ = QtWidgets.QFileDialog.getOpenFileName(
            self.parent_widget,
            "Import control points",
            str(default_dir(self.session)),
            "3D Slicer markups (*.mrk.json);;CSV (*.csv);;All files (*)",
        )
        if not path:
            return
        if path.lower().endswith(CONTROLS_SUFFIX):
            self.open_path(path)
        else:
            self.errors.guard(self.session.import_controls, path)

    def export_controls_dialog(self) -> None:
        path, _ = QtWidgets.QFileDialog.getSaveFileName(
            self.parent_widget,
            "Export control points",
            str(default_dir(self.session) / "controls.mrk.json"),
            "3D Slicer markups (*.mrk.json)",
        )
        if path and self.errors.guard(self.session.export_controls, path) is not False:
            self.status.message(f"Wrote {path}", 5000)
