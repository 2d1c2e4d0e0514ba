"""The status bar's permanent part: the weights state, one progress bar and Cancel.

The progress bar serves the weights computation, a file load and the one background task (an
export or a learned-motion fit) the window runs at a time; Cancel stops that task, else the
weights.
"""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING

from PyQt5 import QtCore, QtWidgets

from medideform.gui.errors import ErrorReporter
from medideform.gui.workers import TaskWorker, WeightsController

if TYPE_CHECKING:
    from medideform.plugins import PluginProblem

log = logging.getLogger("medideform.gui")

#: Widest the progress bar gets, in pixels.
PROGRESS_WIDTH = 220


class StatusPanel(QtCore.QObject):
    """The weights label, the progress bar and Cancel, and the window's one background task.

    Parameters
    ----------
    bar : QStatusBar
        The window's status bar (the widgets are added to it; messages go to it).
    weights : WeightsController
        The weights computation Cancel stops when no task runs.
    errors : ErrorReporter
        Where a failed task is reported.
    parent : QWidget
        The window (owner of the widgets).
    """

    def __init__(
        self,
        bar: QtWidgets.QStatusBar,
        weights: WeightsController,
        errors: ErrorReporter,
        parent: QtWidgets.QWidget,
    ) -> None:
        super().__init__(parent)
        self.bar = bar
        self.weights = weights
        self.errors = errors
        #: The running export or fit (one at a time), or None.
        self.task: TaskWorker | None = None
        self.weights_label = QtWidgets.QLabel("No mesh", parent)
        self.progress = QtWidgets.QProgressBar(parent)
        self.progress.setMaximumWidth(PROGRESS_WIDTH)
        self.progress.setTextVisible(True)
        self.cancel_button = QtWidgets.QToolButton(parent)
        self.cancel_button.setText("Cancel")
        self.cancel_button.setToolTip("Stop the computation in progress")
        self.cancel_button.clicked.connect(self.cancel)
        self.busy(False)
        bar.addPermanentWidget(self.weights_label)
        bar.addPermanentWidget(self.progress)
        bar.addPermanentWidget(self.cancel_button)

    def message(self, text: str, ms: int = 0) -> None:
        """Show ``text`` in the status bar for ``ms`` milliseconds (0: until the next one)."""
        self.bar.showMessage(text, ms)

    def busy(self, on: bool, cancel: bool = True) -> None:
        """Progress bar and Cancel stay in the status bar (idle = empty): showing and hiding them
        would re-layout the window and force a costly re-render of the 3D view."""
        if not on:
            self.progress.setRange(0, 1)
            self.progress.setValue(0)
            self.progress.setFormat("")
        self.cancel_button.setEnabled(on and cancel)

    def spin(self, fmt: str, cancel: bool = True) -> None:
        """An indeterminate progress bar labelled ``fmt`` (Cancel enabled if ``cancel``)."""
        self.progress.setRange(0, 0)
        self.progress.setFormat(fmt)
        self.busy(True, cancel=cancel)

    def set_progress(self, done: int, total: int) -> None:
        self.progress.setRange(0, max(total, 1))
        self.progress.setValue(done)

    def hide_progress(self) -> None:
        """Idle again, unless the background task still shows its progress."""
        if self.task is None:
            self.busy(False)

    def cancel(self) -> None:
        """Cancel: the running task if any, else the weights computation."""
        if self.task is not None:
            self.task.cancel()
        else:
            self.weights.cancel()

    def report_skipped(self, problems: list[PluginProblem]) -> None:
        """Say why motions are missing from the list (the plugins skipped; details in the log)."""
        for problem in problems:
            log.warning("motion plugin skipped: %s", problem)
        if problems:
            first = problems[0]
            self.message(
                f"{len(problems)} motion plugin(s) skipped: {first.name}: {first.reason}", 15000
            )

    # ------------------------------------------------------------------ the background task
    def run_task(self, worker: TaskWorker, fmt: str, total: int, cancelled: str) -> TaskWorker:
        """Start ``worker`` as the window's one task, its progress shown as ``fmt`` of ``total``
        (0: indeterminate); failures are reported, ``cancelled`` is said when cancelled."""
        worker.progress.connect(self.set_progress)
        worker.failed.connect(self.errors.report)
        worker.cancelled.connect(lambda: self.message(cancelled, 5000))
        worker.finished.connect(self._task_finished)
        self.task = worker
        self.progress.setRange(0, total)
        self.progress.setValue(0)
        self.progress.setFormat(fmt)
        self.busy(True)
        worker.start()
        return worker

    def _task_finished(self) -> None:
        w, self.task = self.task, None
        if w is not None:
            w.wait()  # finished is emitted just before the thread really ends
            w.deleteLater()
        if not self.weights.busy:
            self.busy(False)

    def stop(self) -> None:
        """Ask the running task to stop (at exit)."""
        if self.task is not None:
            self.task.cancel()

    def wait(self, ms: int) -> None:
        if self.task is not None:
            self.task.wait(ms)

    # ------------------------------------------------------------------ weights
    def weights_started(self) -> None:
        self.weights_label.setText("Weights: computing…")
        self.spin("weights %p%")

    def weights_ready(self, n_controls: int) -> None:
        self.hide_progress()
        secs = self.weights.last_seconds
        log.info("weights ready (%s s computing)", None if secs is None else f"{secs:.2f}")
        self.weights_label.setText(
            f"Weights: ready ({n_controls} controls, {secs:.1f} s)"
            if secs is not None
            else "Weights: ready"
        )

    def weights_failed(self) -> None:
        self.hide_progress()
        self.weights_label.setText("Weights: failed")

    def weights_stopped(self, why: str) -> None:
        if why == "cancelled":
            self.hide_progress()
            self.weights_label.setText("Weights: cancelled (F5 computes)")
