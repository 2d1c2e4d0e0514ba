"""File > Learn motion from series...: fit a learned motion on a worker, then play it.

The fit runs through :func:`medideform.learn.run.learn` in a :class:`TaskWorker`, as the
window's one background task (progress and Cancel in the status bar); on success the motion
file is written atomically and frame 0 of the series is opened with the learned motion and its
own controls.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

from PyQt5 import QtCore, QtWidgets

from medideform.gui.errors import ErrorReporter
from medideform.gui.state import WindowState
from medideform.gui.status import StatusPanel
from medideform.gui.workers import TaskWorker

SERIES_FILTER = "Frames or a ParaView collection (*.vtk *.vtp *.vtu *.stl *.ply *.obj *.off *.pvd)"


class LearnController(QtCore.QObject):
    """File > Learn motion from series.

    Parameters
    ----------
    state : WindowState
        Whether a file is loading (no fit starts then).
    status : StatusPanel
        Runs the fit as the window's one task (progress, Cancel, messages).
    errors : ErrorReporter
        Where a refused or failed fit is said.
    settings : QSettings
        The folder the dialog starts in.
    open_path : callable
        Opens frame 0 with the learned motion (the file controller's ``open_path``).
    parent : QWidget
        The window (parent of the dialogs).
    """

    def __init__(
        self,
        state: WindowState,
        status: StatusPanel,
        errors: ErrorReporter,
        settings: QtCore.QSettings,
        open_path: Callable[..., bool],
        parent: QtWidgets.QWidget,
    ) -> None:
        super().__init__(parent)
        self.state = state
        self.status = status
        self.errors = errors
        self.settings = settings
        self.open_path = open_path
        self.parent_widget = parent

    def learn_motion_dialog(self) -> None:
        start = str(self.settings.value("last_dir", str(Path.home())))
        paths, _ = QtWidgets.QFileDialog.getOpenFileNames(
            self.parent_widget,
            "Learn motion: choose the frames of one cycle (or a .pvd)",
            start,
            SERIES_FILTER,
        )
        if not paths:
            return
        first = Path(paths[0])
        out, _ = QtWidgets.QFileDialog.getSaveFileName(
            self.parent_widget,
            "Save the learned motion",
            str(first.parent / f"{first.stem}_motion.json"),
            "Learned motion (*.json)",
        )
        if out:
            self.learn_motion_from(paths, out)

    def learn_motion_from(
        self, paths: list[str | os.PathLike], out: str | os.PathLike
    ) -> TaskWorker | None:
        """Fit the series ``paths`` on a worker, write ``out``, then open frame 0 with it."""
        from medideform.cli.learn import check_out
        from medideform.io.atomic import write_text_atomic
        from medideform.learn.motionfile import dumps
        from medideform.learn.run import learn
        from medideform.learn.series import series_paths

        if self.status.task is not None or self.state.loading:
            self.status.message("Another task is still running.", 4000)
            return None
        out = Path(out)
        try:
            frames = series_paths(paths)
            check_out(out, frames)
        except Exception as exc:
            self.errors.report(exc)
            return None

        def fn(progress):
            result = learn(frames, progress=lambda _phase, done, total: progress(done, total))
            write_text_atomic(out, dumps(result.document))
            return result

        worker = TaskWorker(fn, self)
        worker.succeeded.connect(lambda result: self._learned(frames[0], out, result))
        return self.status.run_task(worker, "learning %v/%m", 0, "Learning cancelled.")

    def _learned(self, frame0: Path, out: Path, result) -> None:
        mean, mx = result.fit.worst()
        self.status.message(
            f"Learned {len(result.series.paths)} frames with {result.fit.n_free} free controls: "
            f"worst frame mean error {100 * mean:.2f} %, max {100 * mx:.2f} % of the diagonal; "
            f"wrote {out.name}",
            15000,
        )
        # Frame 0 is the rest mesh the motion was fitted on; its controls come with the motion.
        self.open_path(
            frame0, motion="learned", motion_params={"file": str(out)}, suggested=True, play=True
        )
