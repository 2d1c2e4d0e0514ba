"""The volume curve of the plot: one cycle measured on a worker, and the heartbeat's calibration.

The curve is measured once per (weights, motion, parameters); playing then only moves the
plot's cursor. A heartbeat first solves its controls for the mesh's ejection fraction on a
worker (the session's "ejection" event clears the key, so the curve follows).
"""

from __future__ import annotations

import json
import logging
from typing import TYPE_CHECKING

import numpy as np
from PyQt5 import QtCore

from medideform.gui.errors import ErrorReporter
from medideform.gui.plot import VolumePlot
from medideform.gui.state import WindowState
from medideform.gui.workers import TaskWorker

if TYPE_CHECKING:
    from medideform.gui.viewport import Viewport
    from medideform.session import Session

log = logging.getLogger("medideform.gui")

#: Samples per cycle of the volume curve in the plot.
CURVE_SAMPLES = 60


class CurveController(QtCore.QObject):
    """Keeps the plot's curve (and the heat map's range) in step with the session's motion.

    Parameters
    ----------
    session : Session
        Measured on the worker (``metrics_rows``, ``calibration_job``).
    state : WindowState
        ``closing``: no new worker starts then.
    viewport : Viewport
        Gets the cycle's largest displacement as its heat map's range.
    plot : VolumePlot
        Shows the curve and the ejection fraction's note.
    errors : ErrorReporter
        Where a failed calibration is said.
    parent : QObject
        The window.
    """

    def __init__(
        self,
        session: Session,
        state: WindowState,
        viewport: Viewport,
        plot: VolumePlot,
        errors: ErrorReporter,
        parent: QtCore.QObject,
    ) -> None:
        super().__init__(parent)
        self.session = session
        self.state = state
        self.viewport = viewport
        self.plot = plot
        self.errors = errors
        #: What the shown curve was measured for; "" once it is out of date.
        self.key = ""
        #: The running measurement or calibration, or None.
        self.worker: TaskWorker | None = None

    def invalidate(self) -> None:
        """The curve is out of date: the next :meth:`start` measures it again."""
        self.key = ""

    def start(self) -> None:
        """Compute the volume curve over one cycle on a worker (when weights are ready)."""
        s = self.session
        if self.state.closing or not s.has_mesh or not s.weights_ready or self.worker is not None:
            return
        job = s.calibration_job()
        if job is not None:
            # Solve the heartbeat for the mesh's ejection fraction off this thread first; its
            # "ejection" event clears the key, so the curve follows when this worker ends.
            self.key = ""
            # Cancellable between measurements: closing the window never waits for a whole solve.
            worker = TaskWorker(
                lambda progress: ("calibration", job.key, job.run(lambda: progress(0, 1))), self
            )
            worker.succeeded.connect(self._done)
            worker.failed.connect(self.errors.report)
            worker.finished.connect(self._finished)
            self.worker = worker
            worker.start()
            return
        key = (
            s.weights_key()
            + json.dumps(s.motion_params, sort_keys=True, default=str)
            + str(s.motion)
        )
        if key == self.key:
            return
        self.key = key
        period = s.period
        times = np.arange(CURVE_SAMPLES) * (period / CURVE_SAMPLES)
        heartbeat = s.requested_ejection_fraction() is not None

        def fn(progress) -> tuple:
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
        worker.succeeded.connect(self._done)
        worker.finished.connect(self._finished)
        self.worker = worker
        worker.start()

    def _done(self, result: tuple) -> None:
        if result[0] == "calibration":
            self.session.install_calibration(result[1], result[2])
            return
        key, period, vals, ef, heat_max = result
        log.info("volume curve ready")
        if key != self.key:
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

    def _finished(self) -> None:
        w, self.worker = self.worker, None
        if w is not None:
            w.wait()  # finished is emitted just before the thread really ends
            w.deleteLater()
        if not self.key and not self.state.closing:
            self.start()

    def stop(self) -> None:
        """Ask the running worker to stop (at exit)."""
        if self.worker is not None:
            self.worker.cancel()

    def wait(self, ms: int) -> None:
        if self.worker is not None:
            self.worker.wait(ms)
