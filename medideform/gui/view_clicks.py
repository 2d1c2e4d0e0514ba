"""Clicks in the 3D view and what they do in each placement mode.

A click is a press and release without moving (a press-and-drag rotates as usual). Modes:

``select``    click near a point to select it.
``surface``   click on the organ: a point is placed on the surface, offset along the outward
              normal by the surface offset (negative = inside).
``viewline``  the paper's method (section 6): a first click turns the view ray through the pixel
              into a visible 3D line; rotate the view; a click near the line places the point at
              the line's closest point to the new click's ray.
``deform``    click near a point to select it (its handle then drags the pose).
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray
from PyQt5 import QtCore, QtWidgets

from medideform.gui.view_picking import ViewPicker

if TYPE_CHECKING:
    from medideform.session import Session

#: A press and release closer than this many pixels is a click, not a rotation.
CLICK_SLOP_PX = 4


class ClickFilter(QtCore.QObject):
    """Watches left clicks on ``widget`` (at the Qt level: VTK's interactor style grabs the focus
    on a press, so VTK observers of the interactor never see the matching release).

    Parameters
    ----------
    widget : QWidget
        The 3D view's interactor widget.
    on_click : callable
        ``on_click(x, y)`` with VTK display coordinates (origin bottom-left, device pixels).
    drags : callable
        How many handle drags have begun so far (a release after one is no click).
    """

    def __init__(
        self,
        widget: QtWidgets.QWidget,
        on_click: Callable[[float, float], Any],
        drags: Callable[[], int],
    ) -> None:
        super().__init__(widget)
        self.widget = widget
        self._on_click = on_click
        self._drags = drags
        self.press: tuple[int, int, int] | None = None
        widget.installEventFilter(self)

    def eventFilter(self, obj: QtCore.QObject, ev: QtCore.QEvent) -> bool:  # noqa: N802 - Qt API
        kind = ev.type()
        if obj is self.widget and kind in (ev.MouseButtonPress, ev.MouseButtonRelease):
            if ev.button() == QtCore.Qt.LeftButton:
                if kind == ev.MouseButtonPress:
                    self.press = (ev.x(), ev.y(), self._drags())
                else:
                    self._released(ev.x(), ev.y())
        return False

    def to_display(self, x: float, y: float) -> tuple[float, float]:
        """Qt widget pixel (origin top-left, logical) -> VTK display pixel (bottom-left, device)."""
        scale = self.widget.devicePixelRatioF()
        return x * scale, (self.widget.height() - y - 1) * scale

    def _released(self, x: int, y: int) -> None:
        if self.press is None:
            return
        x0, y0, drags = self.press
        self.press = None
        if self._drags() != drags or max(abs(x - x0), abs(y - y0)) > CLICK_SLOP_PX:
            return
        try:
            self._on_click(*self.to_display(x, y))
        except Exception as exc:  # an event filter must not raise: route to the excepthook
            sys.excepthook(type(exc), exc, exc.__traceback__)

    def close(self) -> None:
        self.widget.removeEventFilter(self)


class ClickPlacement:
    """What a click does in the current mode: select, or place a control point.

    Parameters
    ----------
    session : medideform.session.Session
        ``add_control`` places a point (one undo step).
    picking : ViewPicker
    view : Viewport
        Its mode, surface offset, selection, surface pick (at full detail), messages, render.
    """

    def __init__(self, session: Session, picking: ViewPicker, view: Any) -> None:
        self.session = session
        self.picking = picking
        self.view = view

    def click(self, x: float, y: float) -> str | None:
        """The click at display (x, y): ``"selected"``, ``"placed"``, ``"line"`` or None."""
        view = self.view
        if not self.session.has_mesh:
            return None
        if view.mode in ("select", "deform"):
            i = view.nearest_control(x, y)
            if i >= 0 or view.mode == "select":
                view.select(i)
            return "selected" if i >= 0 else None
        if view.mode == "surface":
            hit = view.pick_surface(x, y)
            if hit is None:
                view.message.emit("No organ under the cursor: click on the surface.")
                return None
            p, n = hit
            return self._place(p + view.surface_offset * n)
        return self._view_line_click(x, y)

    def _view_line_click(self, x: float, y: float) -> str | None:
        view, picking = self.view, self.picking
        if picking.line is None:
            picking.set_line(*picking.ray(x, y))
            view.render()
            view.message.emit(
                "Now rotate the view and click on the yellow line to place the point."
            )
            return "line"
        if not picking.near_line(x, y):
            view.message.emit("Click on the yellow line (rotate first) - or press Esc to drop it.")
            return None
        p = picking.point_on_line(x, y)
        if p is None:
            view.message.emit("Rotate the view first: along the line itself the depth is unknown.")
            return None
        picking.clear_line()
        return self._place(p)

    def _place(self, xyz: NDArray) -> str:
        i = int(self.session.add_control(np.asarray(xyz, dtype=np.float64)))
        self.view.placed.emit(i)
        self.view.select(i)
        return "placed"
