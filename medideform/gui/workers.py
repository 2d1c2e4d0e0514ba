"""Background work for the window: weights (debounced, cancellable), kernel warm-up, long tasks.

Everything here runs the session's own methods on a ``QThread`` and reports back through Qt
signals, which Qt queues onto the GUI thread; no GUI object is touched from a worker.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from PyQt5 import QtCore

from medideform.core.errors import CancelledError, MedideformError
from medideform.errors import Cancelled
from medideform.gui.state import WindowState

if TYPE_CHECKING:
    from medideform.session import Session

log = logging.getLogger("medideform.gui")

#: Quiet time after the last control edit before weights recompute (a drag sends many edits).
DEBOUNCE_MS = 300
#: Progress signals are throttled to this interval so the GUI thread is not flooded.
PROGRESS_INTERVAL_S = 0.05


class TaskWorker(QtCore.QThread):
    """Runs ``fn(progress)`` on a thread; ``progress(done, total) -> bool`` (False = cancel).

    Signals
    -------
    progress(int, int)  done / total
    succeeded(object)   the return value
    failed(object)      the exception (a MedideformError carries the one-line message)
    cancelled()
    """

    progress = QtCore.pyqtSignal(int, int)
    succeeded = QtCore.pyqtSignal(object)
    failed = QtCore.pyqtSignal(object)
    cancelled = QtCore.pyqtSignal()

    def __init__(
        self, fn: Callable[[Callable[[int, int], bool]], Any], parent: QtCore.QObject | None = None
    ) -> None:
        super().__init__(parent)
        self._fn = fn
        self._cancel = False
        self._last_emit = 0.0
        self.result: Any = None
        self.error: BaseException | None = None
        self.was_cancelled = False

    def cancel(self) -> None:
        """Ask the task to stop at its next progress report."""
        self._cancel = True

    def _progress(self, done: int, total: int) -> bool:
        now = time.monotonic()
        if done >= total or now - self._last_emit >= PROGRESS_INTERVAL_S:
            self._last_emit = now
            self.progress.emit(int(done), int(total))
        return not self._cancel

    def run(self) -> None:  # noqa: D401 - QThread entry point
        try:
            self.result = self._fn(self._progress)
        except (Cancelled, CancelledError):
            self.was_cancelled = True
            self.cancelled.emit()
            return
        except BaseException as exc:  # reported on the GUI thread, never lost
            if self._cancel and not isinstance(exc, MedideformError):
                self.was_cancelled = True
                self.cancelled.emit()
                return
            self.error = exc
            self.failed.emit(exc)
            return
        if self._cancel:
            self.was_cancelled = True
            self.cancelled.emit()
        else:
            self.succeeded.emit(self.result)


class WeightsController(QtCore.QObject):
    """Keeps the session's weights up to date in the background.

    Call :meth:`schedule` whenever the controls changed: after ``DEBOUNCE_MS`` of quiet the
    weights are computed on a worker; a newer edit cancels a running computation and restarts it.
    A result computed for controls that have changed since is discarded (``weights_key``).

    Signals
    -------
    started()            a computation began
    progress(int, int)   done / total points
    ready()              weights installed
    failed(object)       exception (e.g. OutsideHullError) - shown to the user
    stopped(str)         cancelled by the user / superseded; the string says which
    """

    started = QtCore.pyqtSignal()
    progress = QtCore.pyqtSignal(int, int)
    ready = QtCore.pyqtSignal()
    failed = QtCore.pyqtSignal(object)
    stopped = QtCore.pyqtSignal(str)

    def __init__(
        self,
        session: Session,
        parent: QtCore.QObject | None = None,
        debounce_ms: int = DEBOUNCE_MS,
    ) -> None:
        super().__init__(parent)
        self.session = session
        self._timer = QtCore.QTimer(self)
        self._timer.setSingleShot(True)
        self._timer.setInterval(debounce_ms)
        self._timer.timeout.connect(self.start_now)
        self._worker: TaskWorker | None = None
        self._key: str | None = None
        self._restart = False
        self.enabled = True
        self.last_seconds: float | None = None
        self._t0 = 0.0

    @property
    def busy(self) -> bool:
        """True while a computation runs or is scheduled."""
        return self._worker is not None or self._timer.isActive()

    def schedule(self) -> None:
        """Recompute after the debounce interval (restarting the interval on every call)."""
        if not self.enabled:
            return
        self._timer.start()

    def start_now(self) -> None:
        """Start computing now; supersedes a running computation."""
        self._timer.stop()
        s = self.session
        if not self.enabled or not s.has_mesh or s.weights_ready:
            return
        if self._worker is not None:
            self._restart = True
            self._worker.cancel()
            return
        try:
            s.check_inside()  # cheap, and an edit that left vertices outside fails at once
            job = s.weights_job()  # an immutable snapshot: the worker touches no session state
        except Exception as exc:
            self.failed.emit(exc)
            return
        self._key = job.key
        worker = TaskWorker(job.run, self)
        worker.progress.connect(self.progress)
        worker.finished.connect(lambda w=worker: self._finished(w))
        self._worker = worker
        self._restart = False
        self._t0 = time.perf_counter()
        self.started.emit()
        worker.start()

    def cancel(self) -> None:
        """The user's cancel: stop now and do not restart until the next edit."""
        self._timer.stop()
        self._restart = False
        if self._worker is not None:
            self._worker.cancel()

    def wait(self, ms: int = 60000) -> bool:
        """Block until a running worker ends (used at exit); True if none is left."""
        if self._worker is not None:
            return self._worker.wait(ms)
        return True

    def _finished(self, worker: TaskWorker) -> None:
        self._worker = None
        worker.wait()  # finished is emitted just before the thread really ends
        worker.deleteLater()
        restart = self._restart
        self._restart = False
        if worker.was_cancelled:
            self.stopped.emit("superseded" if restart else "cancelled")
        elif worker.error is not None:
            if not restart:
                self.failed.emit(worker.error)
        else:
            self.last_seconds = time.perf_counter() - self._t0
            W = worker.result
            s = self.session
            # install_weights discards a result whose controls changed while it was computed.
            if W is not None and not s.weights_ready:
                s.install_weights(self._key, W)
            if s.weights_ready:
                self.ready.emit()
            else:
                restart = True
        if restart:
            self.start_now()


def start_warmup(parent: QtCore.QObject, on_done: Callable[[float], None]) -> TaskWorker:
    """Compile the weights kernel in the background (numba caches it on disk for next time)."""

    def fn(_progress: Callable[[int, int], bool]) -> float:
        from medideform.core import warmup

        t0 = time.perf_counter()
        warmup()
        return time.perf_counter() - t0

    worker = TaskWorker(fn, parent)
    worker.succeeded.connect(on_done)
    worker.failed.connect(lambda exc: log.warning("kernel warm-up failed: %s", exc))
    worker.start()
    return worker


class KernelWarmup(QtCore.QObject):
    """The weights kernel compiled (or loaded from numba's cache) at start, with status messages.

    Parameters
    ----------
    say : callable
        ``say(text, ms)`` shows a status message for ``ms`` milliseconds (0: until the next).
    state : WindowState
        ``closing``: no message once the window shuts down.
    parent : QObject
        The window.
    """

    def __init__(
        self, say: Callable[[str, int], None], state: WindowState, parent: QtCore.QObject
    ) -> None:
        super().__init__(parent)
        self.say = say
        self.state = state
        self.worker: TaskWorker | None = None

    def start(self) -> None:
        """Compile the weights kernel in the background, with a status message."""
        from medideform.core.celestial import kernels_cached

        if kernels_cached():
            self.say("Loading the weights kernel…", 0)
        else:
            self.say("Weights kernel: compiling (first run only)…", 0)
        self.worker = start_warmup(self, self._done)

    def _done(self, secs: float) -> None:
        log.info("kernel warm-up %.2f s", secs)
        if not self.state.closing:
            self.say(f"Weights kernel ready ({secs:.1f} s).", 5000)

    def wait(self) -> None:
        """Wait for the compile to end, however long it takes (at exit): it cannot be
        cancelled, and a QThread destroyed while it runs aborts the process (signal 6)."""
        if self.worker is not None:
            self.worker.wait()
