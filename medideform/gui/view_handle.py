"""The selected control point's draggable handle: one ``vtkSphereWidget``, whatever the number
of points (many widgets are slow and quirky), and the drag it drives.

In the edit modes a drag moves the rest control (one undo step, Esc cancels); in ``deform`` mode
it moves the session's *pose* (no undo step, the weights stay valid; keyframes record it).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray
from vtkmodules.vtkInteractionWidgets import vtkSphereWidget
from vtkmodules.vtkRenderingCore import vtkRenderWindowInteractor

from medideform.render import style

if TYPE_CHECKING:
    from medideform.session import Session


class HandleDrag:
    """The handle on the selected point and its drag.

    Parameters
    ----------
    session : medideform.session.Session
        Edits go through its methods (begin_drag / move_control / end_drag, set_pose).
    interactor : vtkRenderWindowInteractor
    shown_controls : callable
        The control points as drawn now (n, 3) (the pose in deform mode).
    mode : callable
        The view's current mode.
    on_end : callable
        Called when a drag ends or is cancelled (the view catches up its full detail).
    """

    def __init__(
        self,
        session: Session,
        interactor: vtkRenderWindowInteractor,
        shown_controls: Callable[[], NDArray[np.float64]],
        mode: Callable[[], str],
        on_end: Callable[[], None],
    ) -> None:
        self.session = session
        self._shown = shown_controls
        self._mode = mode
        self._on_end = on_end
        self.selected = -1
        self.dragging = False
        self.cancelled = False
        self.drags = 0  # drags begun so far: a release after one is no click
        self.start: NDArray[np.float64] | None = None
        w = self.widget = vtkSphereWidget()
        w.SetInteractor(interactor)
        w.SetRepresentationToSurface()
        w.ScaleOff()
        w.GetSphereProperty().SetColor(*style.HANDLE_COLOR)
        w.GetSelectedSphereProperty().SetColor(*style.HANDLE_ACTIVE_COLOR)
        w.SetPhiResolution(16)
        w.SetThetaResolution(24)
        w.AddObserver("StartInteractionEvent", self.begin)
        w.AddObserver("InteractionEvent", self._moved)
        w.AddObserver("EndInteractionEvent", self.end)

    def set_radius(self, radius: float) -> None:
        self.widget.SetRadius(radius)

    def place(self, index: int, points: NDArray[np.float64] | None) -> None:
        """Put the handle on point ``index`` of ``points`` (-1: hide it)."""
        self.selected = index
        if index < 0 or points is None:
            self.widget.Off()
        else:
            self.widget.SetCenter(*points[index])
            self.widget.On()

    def follow(self, points: NDArray[np.float64]) -> None:
        """The points were redrawn: the handle stays on its point (not while it drags it)."""
        if self.selected >= 0 and not self.dragging:
            self.widget.SetCenter(*points[self.selected])

    def begin(self, *_args: Any) -> None:
        """A press on the handle (or a scripted drag) starts moving the selected point."""
        if self.selected < 0:
            return
        self.dragging = True
        self.cancelled = False
        self.drags += 1
        self.start = np.array(self._shown(), dtype=np.float64)
        if self._mode() != "deform":
            self.session.begin_drag()

    def _moved(self, *_args: Any) -> None:
        if self.dragging and not self.cancelled:
            self.drag_to(np.array(self.widget.GetCenter()))

    def drag_to(self, xyz: NDArray) -> None:
        """Move the selected point to ``xyz`` as part of the current drag."""
        i = self.selected
        if i < 0:
            return
        xyz = np.asarray(xyz, dtype=np.float64)
        if self._mode() == "deform":
            self.session.set_pose([i], xyz.reshape(1, 3))  # its "pose" event redraws the organ
        else:
            self.session.move_control(i, xyz)

    def end(self, *_args: Any) -> None:
        """The release: the drag is one undo step (edit modes)."""
        if not self.dragging:
            return
        self.dragging = False
        self._on_end()
        if self.cancelled:
            self.cancelled = False
            return
        if self._mode() != "deform":
            self.session.end_drag(commit=True)

    def cancel(self) -> bool:
        """Esc: undo the drag in progress (the point goes back); True if there was one."""
        if not self.dragging:
            return False
        self.cancelled = True
        self.dragging = False
        if self._mode() == "deform":
            self.session.set_pose(list(range(len(self.start))), self.start)
        else:
            self.session.end_drag(commit=False)
        if self.selected >= 0:
            self.widget.SetCenter(*self.start[self.selected])
        self._on_end()
        return True

    def close(self) -> None:
        # Detach first: a vtkSphereWidget collected after its interactor is gone removes its
        # observers from freed memory.
        self.widget.Off()
        self.widget.RemoveAllObservers()
        self.widget.SetInteractor(None)
