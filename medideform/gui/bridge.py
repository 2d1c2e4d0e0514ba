"""Session signals into the Qt world: each connection runs its slot on the GUI thread.

The session's parts emit psygnal signals on whatever thread changed them (a mesh opens on a
worker). A :class:`SessionBridge` relays each emission to its slot: at once when emitted on the
GUI thread (as a direct call, so the view is current when the session call returns), queued
through Qt's event loop otherwise (never blocking the worker, never touching widgets off the
GUI thread). It is a child of the widget it serves; when that widget goes, its connections go.
"""

from __future__ import annotations

import functools
import logging
from collections.abc import Callable
from typing import Any

from PyQt5 import QtCore

log = logging.getLogger("medideform.gui")


class SessionBridge(QtCore.QObject):
    """Connections from session signals to slots of ``parent`` (run on its thread).

    Parameters
    ----------
    parent : QObject
        The view; its connections are dropped when it is destroyed or ``close`` is called.
    guard : callable() -> bool, optional
        Slots run only while it returns True (a closing window ignores late signals).
    """

    _queued = QtCore.pyqtSignal(object)

    def __init__(self, parent: QtCore.QObject, guard: Callable[[], bool] | None = None) -> None:
        super().__init__(parent)
        self._guard = guard
        self._links: list[tuple[Any, Callable]] = []
        # Emitted from another thread, a signal to this GUI-thread object is queued by Qt.
        self._queued.connect(self._run)
        links = self._links
        self.destroyed.connect(lambda *_: _disconnect(links))

    def connect(self, signal: Any, slot: Callable[..., Any]) -> None:
        """Run ``slot(*args)`` on this object's thread for every emission of ``signal``."""

        def relay(*args: Any) -> None:
            call = functools.partial(slot, *args)
            if QtCore.QThread.currentThread() == self.thread():
                self._run(call)
            else:
                self._queued.emit(call)

        signal.connect(relay)
        self._links.append((signal, relay))

    def close(self) -> None:
        """Drop every connection (queued calls still pending are dropped too)."""
        _disconnect(self._links)

    def _run(self, call: functools.partial) -> None:
        if not self._links or (self._guard is not None and not self._guard()):
            return
        try:
            call()
        except Exception:  # a broken view must not corrupt the session or stop the others
            log.exception("session signal handler %s failed", call.func)


def _disconnect(links: list[tuple[Any, Callable]]) -> None:
    for signal, relay in links:
        signal.disconnect(relay, missing_ok=True)
    links.clear()
