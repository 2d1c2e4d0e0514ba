"""A time limit around plugin code: a plugin stuck in a loop is stopped, reported and skipped.

Two mechanisms, one contract (:class:`TimeLimitExceeded` raised inside the guarded code):

- on the main thread, ``signal.setitimer`` (SIGALRM). It interrupts a pure-Python loop and a
  blocking call such as ``time.sleep``; the cost is four system calls per guarded call.
- on any other thread (the window's workers), a watchdog thread that raises the exception in
  the guarded thread with ``PyThreadState_SetAsyncExc``. It interrupts a Python loop between
  two bytecodes, not a single C call (a plugin blocked in ``time.sleep`` on a worker is only
  stopped when that call returns).

``TimeLimitExceeded`` derives from ``BaseException`` so that a plugin's ``except Exception``
cannot swallow it; a plugin that swallows even ``BaseException`` is still reported afterwards,
because the guard remembers that its limit passed. Stdlib only.
"""

from __future__ import annotations

import ctypes
import itertools
import math
import signal
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager

#: Seconds between re-raises while a stopped plugin keeps swallowing the exception.
REFIRE_S = 0.5


class TimeLimitExceeded(BaseException):  # noqa: N818 - it is raised inside plugin code
    """Raised inside guarded code whose time limit passed."""


_local = threading.local()


@contextmanager
def time_limit(seconds: float | None) -> Iterator[None]:
    """Run the ``with`` body under a limit of ``seconds`` (None, 0 or inf: no limit).

    Nested limits do not stack: the outermost one applies.

    Raises
    ------
    TimeLimitExceeded
        The body ran longer than ``seconds``.
    """
    if (
        seconds is None
        or not math.isfinite(seconds)
        or seconds <= 0
        or getattr(_local, "armed", False)
    ):
        yield
        return
    _local.armed = True
    try:
        if threading.current_thread() is threading.main_thread() and hasattr(signal, "setitimer"):
            with _alarm(seconds):
                yield
        else:
            with _watched(seconds):
                yield
    finally:
        _local.armed = False


def _raise_timeout(_signum: int, _frame: object) -> None:
    raise TimeLimitExceeded


@contextmanager
def _alarm(seconds: float) -> Iterator[None]:
    try:
        previous = signal.signal(signal.SIGALRM, _raise_timeout)
    except ValueError:  # not the main interpreter's main thread after all: use the watchdog
        with _watched(seconds):
            yield
        return
    t0 = time.monotonic()
    outer, _ = signal.setitimer(signal.ITIMER_REAL, seconds)
    stopped = False
    try:
        yield
    except TimeLimitExceeded:
        stopped = True
    finally:
        # The alarm may ring while the timer is being stopped: stopping is idempotent, retry.
        while True:
            try:
                signal.setitimer(signal.ITIMER_REAL, 0)
                signal.signal(signal.SIGALRM, previous)
                break
            except TimeLimitExceeded:
                stopped = True
        if outer > 0:  # someone else's alarm was running: give it back what is left
            signal.setitimer(signal.ITIMER_REAL, max(outer - (time.monotonic() - t0), 1e-3))
    if stopped:
        raise TimeLimitExceeded


class _Watchdog:
    """One daemon thread raising :class:`TimeLimitExceeded` in threads whose deadline passed."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._armed: dict[int, list] = {}  # token -> [thread id, next fire time, fired]
        self._tokens = itertools.count()
        self._thread: threading.Thread | None = None

    def arm(self, seconds: float) -> int:
        with self._cond:
            if self._thread is None or not self._thread.is_alive():
                self._thread = threading.Thread(
                    target=self._run, name="medideform-watchdog", daemon=True
                )
                self._thread.start()
            token = next(self._tokens)
            self._armed[token] = [threading.get_ident(), time.monotonic() + seconds, False]
            self._cond.notify()
            return token

    def disarm(self, token: int) -> bool:
        """Stop watching; True if the limit passed. Clears an exception not yet delivered."""
        with self._cond:
            entry = self._armed.pop(token, None)
            if entry is not None and entry[2]:
                _async_raise(entry[0], None)
            return entry is None or entry[2]

    def _run(self) -> None:
        with self._cond:
            while True:
                if not self._armed:
                    self._cond.wait()
                    continue
                now = time.monotonic()
                for entry in self._armed.values():
                    if entry[1] <= now:
                        _async_raise(entry[0], TimeLimitExceeded)
                        entry[1], entry[2] = now + REFIRE_S, True
                self._cond.wait(max(0.0, min(e[1] for e in self._armed.values()) - now))


def _async_raise(thread_id: int, exc: type[BaseException] | None) -> None:
    ctypes.pythonapi.PyThreadState_SetAsyncExc(
        ctypes.c_ulong(thread_id), ctypes.py_object(exc) if exc else None
    )


_watchdog = _Watchdog()


@contextmanager
def _watched(seconds: float) -> Iterator[None]:
    token = _watchdog.arm(seconds)
    stopped = False
    try:
        yield
    except TimeLimitExceeded:
        stopped = True
    finally:
        # The exception may land while disarming; disarm is idempotent, so try again.
        while True:
            try:
                stopped = _watchdog.disarm(token) or stopped
                break
            except TimeLimitExceeded:
                stopped = True
    if stopped:
        raise TimeLimitExceeded
