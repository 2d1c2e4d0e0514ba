"""File > Learn motion from series...: fit a learned motion on a worker, then play it.

A mixin of :class:`medideform.gui.app.MainWindow` (uses its session, progress bar, status
bar, error reporter and ``open_path``). The fit runs through :func:`medideform.learn.run.learn`
in a :class:`TaskWorker` with progress and cancel; on success the motion file is written
atomically and frame 0 of the series is opened with the learned motion and its own controls.
"""

from __future__ import annotations

import os
from pathlib import Path

from PyQt5 import QtWidgets

from medideform.gui.workers import TaskWorker

SERIES_FILTER = "Frames or a ParaView collection (*.vtk *.vtp *.vtu *.stl *.ply *.obj *.off *.pvd)"


class LearnActions:
    """The window's learn-from-series action."""

    def learn_motion_dialog(self) -> None:
        start = str(self.settings.value("last_dir", str(Path.home())))
        paths, _ = QtWidgets.QFileDialog.getOpenFileNames(
            self, "Learn motion: choose the frames of one cycle (or a .pvd)", start, SERIES_FILTER
        )
        if not paths:
            return
        first = Path(paths[0])
        out, _ = QtWidgets.QFileDialog.getSaveFileName(
            self,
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

        if self._task is not None or self.loading:
            self.statusBar().showMessage("Another task is still running.", 4000)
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
        worker.progress.connect(self._task_progress)
        worker.succeeded.connect(lambda result: self._learned(frames[0], out, result))
        worker.failed.connect(self.errors.report)
        worker.cancelled.connect(lambda: self.statusBar().showMessage("Learning cancelled.", 5000))
        worker.finished.connect(self._task_finished)
        self._task = worker
        self.progress.setRange(0, 0)
        self.progress.setFormat("learning %v/%m")
        self._busy(True)
        worker.start()
        return worker

    def _learned(self, frame0: Path, out: Path, result) -> None:
        mean, mx = result.fit.worst()
        self.statusBar().showMessage(
            f"Learned {len(result.series.paths)} frames with {result.fit.n_free} free controls: "
            f"worst frame mean error {100 * mean:.2f} %, max {100 * mx:.2f} % of the diagonal; "
            f"wrote {out.name}",
            15000,
        )
        # Frame 0 is the rest mesh the motion was fitted on; its controls come with the motion.
        self.open_path(
            frame0, motion="learned", motion_params={"file": str(out)}, suggested=True, play=True
        )
