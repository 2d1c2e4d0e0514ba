"""The window's views and their layout: the 3D view over the timeline in the middle, the motion,
control-point, volume-plot and mesh-report docks on the right."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from PyQt5 import QtCore, QtGui, QtWidgets

from medideform.gui.motion_dock import MotionDock
from medideform.gui.plot import VolumePlot
from medideform.gui.points_dock import PointsDock
from medideform.gui.timeline import Timeline
from medideform.gui.viewport import Viewport

if TYPE_CHECKING:
    from medideform.io.mesh_report import MeshReport
    from medideform.session import Session

#: Share of the window width the docks get at first show (at least DOCK_MIN_WIDTH pixels).
DOCK_WIDTH_FRACTION = 0.32
DOCK_MIN_WIDTH = 360
#: Shares of the window height the motion, points and plot docks get at first show.
DOCK_HEIGHT_FRACTIONS = (0.48, 0.30, 0.22)


def loaded_message(name: str, report: MeshReport) -> str:
    """The status bar's line once a mesh is in: its size and whether it is closed."""
    return (
        f"Loaded {name}: {report.vertices:,} vertices, {report.faces:,} triangles, "
        f"{'closed' if report.closed else f'{report.holes} holes'}"
        + (" (normals flipped outward)" if report.flipped else "")
    )


class WindowViews:
    """Builds the views into ``win`` and brings them up to date when a mesh comes in.

    Parameters
    ----------
    session : Session
        What the views show.
    win : QMainWindow
        The window the views and docks are placed in.
    """

    def __init__(self, session: Session, win: QtWidgets.QMainWindow) -> None:
        self.session = session
        self.win = win
        self.viewport = Viewport(session, win)
        self.timeline = Timeline(win)
        central = QtWidgets.QWidget(win)
        lay = QtWidgets.QVBoxLayout(central)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.setSpacing(0)
        lay.addWidget(self.viewport, 1)
        lay.addWidget(self.timeline)
        win.setCentralWidget(central)
        self.points_dock = PointsDock(session, win)
        self.motion_dock = MotionDock(session, win)
        self.plot = VolumePlot(win)
        self.plot_dock = self._dock("Volume", "PlotDock", self.plot)
        self.report_view = QtWidgets.QPlainTextEdit(win)
        self.report_view.setReadOnly(True)
        self.report_view.setPlaceholderText("Open a mesh: its loading report appears here.")
        self.report_dock = self._dock("Mesh report", "ReportDock", self.report_view)
        right = QtCore.Qt.RightDockWidgetArea
        for dock in (self.motion_dock, self.points_dock, self.plot_dock):
            win.addDockWidget(right, dock)
        win.tabifyDockWidget(self.points_dock, self.report_dock)
        self.points_dock.raise_()

    def _dock(self, title: str, name: str, widget: QtWidgets.QWidget) -> QtWidgets.QDockWidget:
        dock = QtWidgets.QDockWidget(title, self.win)
        dock.setObjectName(name)
        dock.setWidget(widget)
        return dock

    @property
    def docks(self) -> tuple[QtWidgets.QDockWidget, ...]:
        """The docks in the View menu's order."""
        return (self.points_dock, self.motion_dock, self.plot_dock, self.report_dock)

    def size_docks(self) -> None:
        """The 3D view gets most of the width; the docks what their forms need."""
        win = self.win
        width = max(DOCK_MIN_WIDTH, int(win.width() * DOCK_WIDTH_FRACTION))
        win.resizeDocks([self.motion_dock], [width], QtCore.Qt.Horizontal)
        win.resizeDocks(
            [self.motion_dock, self.points_dock, self.plot_dock],
            [int(win.height() * f) for f in DOCK_HEIGHT_FRACTIONS],
            QtCore.Qt.Vertical,
        )

    def show_mesh(self, report: MeshReport, warnings: list[str]) -> None:
        """A new mesh is in: draw it, refresh the docks, reset the plot, show its report."""
        s = self.session
        self.viewport.load_mesh()
        self.points_dock.refresh()
        self.motion_dock.refresh()
        self.timeline.set_period(s.period)
        self.plot.clear(s.period, "computing weights…")
        self.plot.title = "volume change" if s.is_closed else "mean displacement"
        self.plot.ylabel = "%" if s.is_closed else "mm"
        self.report_view.setPlainText("\n".join([str(s.mesh_path), *report.lines(), *warnings]))

    def refresh(self) -> None:
        """Draw the session's state once more (events queued while loading are processed)."""
        self.viewport.update_controls()
        self.points_dock.refresh()
        self.motion_dock.refresh()
        self.timeline.set_period(self.session.period)

    def grab(self) -> QtGui.QPixmap:
        """The whole window as a pixmap, with the 3D view composited in (GL can grab black).

        The 3D view is captured at full detail, even while the motion plays."""
        vp = self.viewport
        live, vp.live = vp.live, False
        try:
            vp.full_detail()
            pix = self.win.grab()
            img = vp.plotter.screenshot(return_img=True)
        finally:
            vp.live = live
        if img is not None:
            h, w = img.shape[:2]
            buf = np.ascontiguousarray(img[..., :3])
            qimg = QtGui.QImage(buf.data, w, h, 3 * w, QtGui.QImage.Format_RGB888).copy()
            target = QtCore.QRect(vp.mapTo(self.win, QtCore.QPoint(0, 0)), vp.size())
            painter = QtGui.QPainter(pix)
            painter.drawImage(
                QtCore.QRectF(target.x(), target.y(), target.width(), target.height()),
                qimg,
                QtCore.QRectF(0, 0, w, h),
            )
            painter.end()
        return pix
