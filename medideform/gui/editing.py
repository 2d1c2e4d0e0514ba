"""The Edit menu's actions: the viewport's mode, undo and redo, Esc, reset, keyframes."""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

from PyQt5 import QtCore

from medideform.gui.errors import ErrorReporter
from medideform.gui.status import StatusPanel
from medideform.gui.timeline import Timeline

if TYPE_CHECKING:
    from medideform.gui.viewport import Viewport
    from medideform.session import Session


class EditController(QtCore.QObject):
    """Turns the Edit menu and the mode buttons into viewport and session calls.

    Parameters
    ----------
    session : Session
        Undo, redo, reset and keyframes.
    viewport : Viewport
        Its mode, drag and view line.
    timeline : Timeline
        Stopped in deform mode; its time is the keyframe's.
    status : StatusPanel
        Status messages.
    errors : ErrorReporter
        Where a refused edit is said.
    show_time : callable
        Redraws the motion at a time (leaving deform mode shows the motion again).
    parent : QObject
        The window.

    Signals
    -------
    modeChanged(str)  the viewport's mode changed (the mode buttons follow)
    """

    modeChanged = QtCore.pyqtSignal(str)

    def __init__(
        self,
        session: Session,
        viewport: Viewport,
        timeline: Timeline,
        status: StatusPanel,
        errors: ErrorReporter,
        show_time: Callable[[float], None],
        parent: QtCore.QObject,
    ) -> None:
        super().__init__(parent)
        self.session = session
        self.viewport = viewport
        self.timeline = timeline
        self.status = status
        self.errors = errors
        self.show_time = show_time

    def set_mode(self, mode: str) -> None:
        """``select``, ``surface``, ``viewline`` or ``deform`` (the pose, motion paused)."""
        if mode == "deform":
            self.timeline.set_playing(False)
        self.viewport.set_mode(mode)
        self.modeChanged.emit(mode)
        if mode == "deform":
            self.viewport.show_pose()
        else:
            self.show_time(self.timeline.t)

    def undo(self) -> None:
        if self.viewport.dragging:
            return
        if not self.session.undo():
            self.status.message("Nothing to undo.", 3000)

    def redo(self) -> None:
        if self.viewport.dragging:
            return
        if not self.session.redo():
            self.status.message("Nothing to redo.", 3000)

    def escape(self) -> None:
        """Esc: cancel a drag in progress, else drop the view line."""
        if self.viewport.cancel_drag():
            return
        if self.viewport.view_line is not None:
            self.viewport.clear_view_line()
            self.viewport.render()
            self.status.message("View line dropped.", 3000)

    def reset_controls(self) -> None:
        self.errors.guard(self.session.reset_controls)

    def record_keyframe(self) -> None:
        """Store the current pose at the timeline's time in the keyframes motion."""
        t = self.timeline.t
        if self.errors.guard(self.session.add_keyframe, t) is not False:
            self.status.message(f"Keyframe recorded at {t:.3f} s.", 5000)
