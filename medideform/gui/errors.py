"""Error reporting for the window: one-line dialogs, and an excepthook that never shows a traceback.

A user-caused error (:class:`~medideform.core.errors.MedideformError`) is shown with its own
one-line message. Anything else is a bug: the user sees one line saying so and where the details
went; the traceback goes to the log file only. Dialogs are opened window-modal with ``open()``
(never ``exec_()``), so a dialog never blocks the event loop, playback or the tests.
"""

from __future__ import annotations

import logging
import os
import sys
import tempfile
import traceback
from collections.abc import Callable
from pathlib import Path
from types import TracebackType
from typing import Any

from PyQt5 import QtCore, QtWidgets

from medideform.core.errors import MedideformError

LOG_NAME = "medideform-gui.log"
#: Most messages one error dialog collects before the oldest scroll out.
MAX_DIALOG_LINES = 6
#: Environment variable that moves autosave, crash marker, settings and log (tests use it).
STATE_DIR_ENV = "MEDIDEFORM_STATE_DIR"

log = logging.getLogger("medideform.gui")


def configured_state_dir() -> Path:
    """Where autosave, settings and the log belong (``MEDIDEFORM_STATE_DIR`` or ~/.local/state)."""
    env = os.environ.get(STATE_DIR_ENV)
    return Path(env) if env else Path.home() / ".local" / "state" / "medideform"


def state_dir() -> Path:
    """The directory for autosave, crash marker, settings and the log (created on demand).

    Raises
    ------
    OSError
        It cannot be created (see :func:`usable_state_dir` for a folder that always works).
    """
    base = configured_state_dir()
    base.mkdir(parents=True, exist_ok=True)
    return base


def usable_state_dir() -> tuple[Path, str | None]:
    """The state folder if it can be written, else a private temporary one and a one-line warning.

    A corrupt, unreadable or read-only state folder must never stop the window from starting.
    """
    base = configured_state_dir()
    try:
        base.mkdir(parents=True, exist_ok=True)
        if not base.is_dir():
            raise NotADirectoryError(20, "Not a directory", str(base))
        with tempfile.NamedTemporaryFile(dir=base, prefix=".probe-"):
            pass
        os.listdir(base)
        return base, None
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
    try:
        fallback = Path(tempfile.mkdtemp(prefix="medideform-state-"))
    except OSError:
        fallback = Path(tempfile.gettempdir())
    return fallback, (
        f"The state folder {base} is unusable ({reason}): autosave is off for this "
        f"window; settings and the log go to {fallback}."
    )


#: The log file of this process once :func:`setup_logging` opened one.
_log_path: Path | None = None


class GuiLogHandler(logging.FileHandler):
    """The window's log file handler (told apart from handlers others added to the logger)."""


def setup_logging(state: Path | None = None) -> Path | None:
    """Send the GUI's log (and every unexpected traceback) to the state directory's log file.

    Returns the log file, or None if it cannot be written (the log then goes nowhere).
    """
    global _log_path
    try:
        path = (state if state is not None else state_dir()) / LOG_NAME
    except OSError:
        return None
    root = logging.getLogger("medideform")
    for h in list(root.handlers):
        if isinstance(h, GuiLogHandler) and Path(h.baseFilename) != path:
            root.removeHandler(h)  # the state directory moved (a new window in tests)
            h.close()
    if not any(isinstance(h, GuiLogHandler) for h in root.handlers):
        try:
            handler = GuiLogHandler(path, encoding="utf-8")
        except OSError:
            _log_path = None
            return None
        handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
        root.addHandler(handler)
        root.setLevel(logging.INFO)
    _log_path = path
    return path


def one_line(exc: BaseException | str) -> str:
    """The message a user sees: the first line of a project error, a short note for a bug."""
    if isinstance(exc, str):
        text = exc
    elif isinstance(exc, MedideformError):
        text = str(exc) or type(exc).__name__
    elif isinstance(exc, MemoryError):
        text = "Out of memory: try a smaller mesh (decimate it) or fewer control points."
    elif isinstance(exc, OSError) and exc.strerror:
        where = f": {exc.filename}" if exc.filename else ""
        text = f"{exc.strerror}{where}"
    else:
        where = f"Details are in {_log_path}" if _log_path else "No log file could be written"
        text = f"Unexpected error ({type(exc).__name__}); nothing was lost. {where}"
    lines = [ln.strip() for ln in text.strip().splitlines() if ln.strip()]
    return lines[0] if lines else type(exc).__name__


class ErrorReporter(QtCore.QObject):
    """Shows errors to the user; remembers the last ones so tests and the status bar can read them.

    Parameters
    ----------
    parent : QWidget
        The window the dialogs belong to.
    interactive : bool
        False in tests and ``--screenshot`` runs: no dialog at all, the message goes to the
        status bar and the log.
    """

    shown = QtCore.pyqtSignal(str)

    def __init__(self, parent: QtWidgets.QWidget, interactive: bool = True) -> None:
        super().__init__(parent)
        self._parent = parent
        self.interactive = interactive
        self.messages: list[str] = []
        self._box: QtWidgets.QMessageBox | None = None

    def report(self, exc: BaseException | str, title: str = "medideform") -> str:
        """Show ``exc`` as one line; log the traceback of anything that is not a user error."""
        msg = one_line(exc)
        if isinstance(exc, BaseException) and not isinstance(exc, MedideformError):
            log.error(
                "unexpected error: %s",
                "".join(traceback.format_exception(type(exc), exc, exc.__traceback__)),
            )
        else:
            log.info("user error: %s", msg)
        self.messages.append(msg)
        self.shown.emit(msg)
        if self.interactive:
            box = self._box
            if box is not None and box.isVisible():
                # The open dialog stays until the user dismisses it: a later error joins it
                # instead of replacing it (a load error must not vanish behind the next one).
                lines = box.text().split("\n")
                if msg not in lines:
                    box.setText("\n".join([*lines, msg][-MAX_DIALOG_LINES:]))
                return msg
            box = QtWidgets.QMessageBox(
                QtWidgets.QMessageBox.Warning, title, msg, QtWidgets.QMessageBox.Ok, self._parent
            )
            box.setWindowModality(QtCore.Qt.WindowModal)
            box.setAttribute(QtCore.Qt.WA_DeleteOnClose)
            box.destroyed.connect(self._forget_box)
            box.open()
            self._box = box
        return msg

    def guard(self, fn: Callable[..., Any], *args: Any, **kw: Any) -> Any:
        """``fn(*args, **kw)``, or False once what it raised is reported (a user action's call)."""
        try:
            return fn(*args, **kw)
        except Exception as exc:
            self.report(exc)
            return False

    def _forget_box(self) -> None:
        self._box = None

    @property
    def dialog(self) -> QtWidgets.QMessageBox | None:
        """The error dialog on screen, if any (it stays until the user presses OK)."""
        return self._box if self._box is not None and self._box.isVisible() else None

    def install_excepthook(self) -> None:
        """Route uncaught exceptions (e.g. raised inside a slot) to :meth:`report`."""
        previous = sys.excepthook

        def hook(
            etype: type[BaseException], value: BaseException, tb: TracebackType | None
        ) -> None:
            if issubclass(etype, KeyboardInterrupt):
                previous(etype, value, tb)
                return
            try:
                self.report(value)
            except Exception:  # the hook must never raise: fall back to the log only
                log.exception("error while reporting an error")

        sys.excepthook = hook
