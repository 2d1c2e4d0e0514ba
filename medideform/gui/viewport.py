"""The 3D view: organ, rest-pose ghost, hull and free control points, the selected point's handle.

One ``QtInteractor`` holds the scene, built by :class:`~medideform.render.organ_scene.OrganScene`
(the recorder's builder too, so a video looks like the window). The view is composed of pieces,
each in its module: :class:`~medideform.gui.view_lod.LevelOfDetail` (the proxy while playing or
dragging), :class:`~medideform.gui.view_picking.ViewPicker` (rays, picks, the view line),
:class:`~medideform.gui.view_handle.HandleDrag` (the one draggable handle on the selected point)
and :mod:`~medideform.gui.view_clicks` (clicks and what they do in each mode).

Modes
-----
``select``    click near a point to select it; drag its handle to move it (one undo step, Esc
              cancels).
``surface``   click on the organ: a point is placed on the surface, offset along the outward
              normal by :attr:`surface_offset` (negative = inside).
``viewline``  the paper's method (section 6): a first click turns the view ray through the pixel
              into a visible 3D line; rotate the view; a click near the line places the point at
              the line's closest point to the new click's ray.
``deform``    drag a point's handle and the organ follows live: the session's *pose* changes
              (no undo step, the weights stay valid; keyframes record it), the rest controls
              do not.

Display coordinates are VTK's: pixels from the bottom-left corner of the view.
"""

from __future__ import annotations

import logging
import time
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray
from PyQt5 import QtCore, QtWidgets
from pyvistaqt import QtInteractor

from medideform.gui.view_clicks import ClickFilter, ClickPlacement
from medideform.gui.view_handle import HandleDrag
from medideform.gui.view_lod import (
    LOD_MIN_VERTICES,
    LOD_TARGET_VERTICES,
    HoldWatch,
    LevelOfDetail,
)
from medideform.gui.view_picking import (
    LINE_PICK_PX,
    SELECT_RADIUS_PX,
    ViewPicker,
    closest_on_line_to_ray,
)
from medideform.render import style
from medideform.render.organ_scene import OrganScene
from medideform.render.style import CAMERA_PRESETS, organ_point_colors

if TYPE_CHECKING:
    from medideform.session import Session

log = logging.getLogger("medideform.gui")

__all__ = [
    "CAMERA_PRESETS",
    "LINE_PICK_PX",
    "LOD_MIN_VERTICES",
    "LOD_TARGET_VERTICES",
    "MODES",
    "SELECT_RADIUS_PX",
    "Viewport",
    "closest_on_line_to_ray",
]

MODES = ("select", "surface", "viewline", "deform")
HINTS = {
    "select": "Click a point to select it; drag its handle to move it (Esc cancels).",
    "surface": "Click on the organ to place a point (offset along the normal).",
    "viewline": "Click a pixel: its view ray becomes a line; rotate, then click on the line.",
    "deform": "Drag a point's handle: the organ follows live. Leave the mode to reset.",
}
#: The view gets a native window (see Viewport.__init__).
NATIVE_VIEW = True
#: OpenGL renderer names of software rasterizers (no anti-aliasing there: it costs the frame rate).
SOFTWARE_GL = ("llvmpipe", "softpipe", "SwiftShader", "Software Rasterizer")


def _lod(name: str) -> property:
    """A level-of-detail setting, read and written on the view (the window and tests do)."""
    return property(
        lambda self: getattr(self.lod, name), lambda self, v: setattr(self.lod, name, v)
    )


class Viewport(QtWidgets.QWidget):
    """The 3D view of a session: the scene, its level of detail, picks, the handle, modes.

    Parameters
    ----------
    session : medideform.session.Session
        Read for geometry; edits go through its methods (so every edit is one undo step).

    Signals
    -------
    selectionChanged(int)   selected control index, -1 for none
    message(str)            a short status-bar hint
    placed(int)             a control point was placed (its index)
    """

    selectionChanged = QtCore.pyqtSignal(int)
    message = QtCore.pyqtSignal(str)
    placed = QtCore.pyqtSignal(int)

    live = _lod("live")
    lod_enabled = _lod("enabled")
    lod_min_vertices = _lod("min_vertices")
    lod_target_vertices = _lod("target_vertices")
    lod_render_scale = _lod("render_scale")

    def __init__(self, session: Session, parent: QtWidgets.QWidget | None = None) -> None:
        super().__init__(parent)
        self.session = session
        # A native window of its own: Qt then composes the GL view inside it alone, not the whole
        # main window with every frame (under software GL that composition is a full-window
        # textured draw and copy), and the docks' repaints are plain raster flushes.
        self.setAttribute(QtCore.Qt.WA_NativeWindow, NATIVE_VIEW)
        # No multi-sampling: with software GL (llvmpipe: remote desktops, VMs, CI) 4x MSAA makes
        # every frame ~3x slower; on a GPU, FXAA (switched on at first show) smooths the edges.
        # auto_update=False: pyvistaqt otherwise re-renders 5 times a second whatever happens,
        # ~100 ms each at 100k vertices in software GL; we render when something changed.
        self.plotter = QtInteractor(self, multi_samples=0, auto_update=False)
        self._fxaa_checked = False
        self.software_gl = False
        lay = QtWidgets.QVBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.addWidget(self.plotter)
        self.plotter.add_axes(xlabel="L", ylabel="P", zlabel="S")
        self.renderer = self.plotter.renderer
        self.scene = sc = OrganScene(self.plotter)
        # The scene's actors and meshes live as long as the view (updated in place).
        self.mesh, self.proxy, self.ghost_mesh = sc.mesh, sc.proxy.data, sc.ghost_mesh
        self.organ_actor, self.ghost_actor = sc.organ_actor, sc.ghost_actor
        self.line_actor, self.scalar_bar = sc.line_actor, sc.scalar_bar
        self.hull_actor, self.box_actor = sc.hull_actor, sc.box_actor
        self._mapper = sc.full.mapper

        self.mode = "select"
        self.surface_offset = 0.0
        self.show_hull = True
        self.heatmap = False
        self.ghost = False
        self.picking = ViewPicker(sc)
        self.lod = LevelOfDetail(
            session,
            sc,
            self.plotter.ren_win,
            lambda: self.handle.dragging,
            self.render,
            self.plotter.iren.interactor,
            lambda: self.software_gl,
        )
        self._hold_watch = HoldWatch(self.plotter, self.lod)
        self.cpu = self.lod.cpu
        self.handle = HandleDrag(
            session,
            self.plotter.iren.interactor,
            self._shown_controls,
            lambda: self.mode,
            self.lod.catch_up,
        )
        self.clicks = ClickPlacement(session, self.picking, self)
        self._click_filter = ClickFilter(self.plotter, self.handle_click, lambda: self.handle.drags)

    def _shown_controls(self) -> NDArray[np.float64]:
        shown = self.scene.shown_controls
        return shown if shown is not None else self.session.controls.points

    # ------------------------------------------------------------------ session -> scene
    def load_mesh(self) -> None:
        """Rebuild the organ and ghost from the session's rest mesh; reset the camera."""
        s = self.session
        pts = np.array(s.rest_points, dtype=np.float64)
        faces = np.asarray(s.faces, dtype=np.int64)
        self.scene.set_mesh(pts, faces, organ_point_colors(s.organs, len(pts)))
        self.scene.set_heatmap(self.heatmap)
        self.lod.build(pts, faces)
        self.handle.set_radius(style.HANDLE_RADIUS_FRAC * self.scene.diag)
        self.scene.set_ghost(self.ghost)
        self.clear_view_line()
        self.select(-1)
        self.update_controls()
        self.camera_preset("anterior")

    def update_controls(self, positions: NDArray[np.float64] | None = None) -> None:
        """Redraw the control glyphs at ``positions`` (default: the session's rest controls)."""
        s = self.session
        if not s.has_mesh:
            return
        cp = s.controls
        if positions is None:
            positions = s.pose if self.mode == "deform" else cp.points
        pts = np.asarray(positions, dtype=np.float64)
        self.scene.set_controls(pts, cp.is_hull, list(cp.labels), show_hull=self.show_hull)
        if self.selected >= len(pts):
            self.select(-1)
        else:
            self.handle.follow(pts)
        self.render()

    @property
    def proxy_rows(self) -> NDArray[np.int64] | None:
        return self.scene.proxy_rows

    @property
    def detail(self) -> str:
        """``"proxy"`` or ``"full"``: what the organ actor draws now."""
        return self.scene.detail

    @property
    def full_current(self) -> bool:
        """The full mesh shows the latest frame (False while only the proxy followed it)."""
        return self.lod.full_current

    def set_live(self, on: bool) -> None:
        """The motion plays (proxy) or stops (full detail at once)."""
        self.lod.set_live(on)

    def full_detail(self) -> None:
        """Draw the full mesh now, deforming it first if only the proxy followed the motion."""
        self.lod.full_detail()

    def show_deformed(
        self, controls: NDArray[np.float64], live: bool | None = None
    ) -> NDArray[np.float64] | None:
        """Deform the organ by ``controls`` through the session.

        Live (default: :attr:`live`) with a proxy, only the proxy's rows are deformed and drawn
        and None is returned; otherwise the full mesh is, and its (N, 3) points are returned.
        """
        return self.lod.show_deformed(controls, self.live if live is None else live)

    def show_points(self, points: NDArray[np.float64]) -> None:
        """Move the organ's vertices to ``points`` (N, 3) in place (normals, heat map, proxy)."""
        self.lod.show_points(points)

    def render(self) -> None:
        """Render now (on the GUI thread)."""
        if not self._fxaa_checked and self.plotter.isVisible():
            self._fxaa_checked = True
            caps = self.plotter.ren_win.ReportCapabilities() or ""
            self.software_gl = any(k in caps for k in SOFTWARE_GL)
            if caps and not self.software_gl:
                self.renderer.UseFXAAOn()
        t0, p0, g0 = time.perf_counter(), time.process_time(), time.thread_time()
        self.plotter.ren_win.Render()
        cpu = self.cpu
        cpu["render"] += time.perf_counter() - t0
        cpu["render_process"] += time.process_time() - p0  # software GL's helper threads too
        cpu["render_thread"] += time.thread_time() - g0
        cpu["renders"] += 1

    # ------------------------------------------------------------------ look
    def set_show_hull(self, on: bool) -> None:
        self.show_hull = bool(on)
        if self.session.has_mesh:
            if self.selected >= 0 and self.session.controls.is_hull[self.selected] and not on:
                self.select(-1)
            self.update_controls(self.scene.shown_controls)
        self.render()

    def set_heatmap(self, on: bool) -> None:
        self.heatmap = bool(on)
        self.scene.set_heatmap(self.heatmap)
        self.render()

    def set_heat_max(self, mm: float) -> None:
        """Top of the heat map's colour range: the cycle's largest displacement (fixed, so the
        colours mean the same millimetres in every frame)."""
        self.scene.set_heat_max(mm)

    def set_ghost(self, on: bool) -> None:
        self.ghost = bool(on)
        self.scene.set_ghost(self.ghost)
        self.render()

    def camera_preset(self, name: str) -> None:
        """Look at the organ from preset ``name`` (LPS: anterior, posterior, left, right,
        superior, inferior), framing it and the shown control points."""
        if self.session.has_mesh:
            aspect = (self.plotter.width() or 1) / (self.plotter.height() or 1)
            self.scene.camera_preset(name, self.scene.fit_points(), aspect)
        self.render()

    def camera_state(self) -> dict:
        return self.scene.camera_state()

    def set_camera_state(self, state: dict | None) -> None:
        if not state:
            return
        try:
            self.scene.set_camera_state(state)
        except (KeyError, TypeError, ValueError):
            log.warning("ignored a malformed camera in the session")
        self.render()

    # ------------------------------------------------------------------ modes & selection
    def set_mode(self, mode: str) -> None:
        if mode not in MODES:
            raise ValueError(f"unknown mode {mode!r}")
        if self.dragging:
            self.cancel_drag()
        if self.mode == "deform" and mode != "deform":
            self.reset_pose()
        self.mode = mode
        if mode != "viewline":
            self.clear_view_line()
        self.message.emit(HINTS[mode])

    @property
    def selected(self) -> int:
        return self.handle.selected

    def select(self, index: int) -> None:
        """Select control ``index`` (-1: none); the selected point carries the drag handle."""
        s = self.session
        n = len(s.controls.points) if s.has_mesh else 0
        index = int(index) if 0 <= int(index) < n else -1
        changed = index != self.selected
        self.handle.place(index, self._shown_controls() if index >= 0 else None)
        self.render()
        if changed:
            self.selectionChanged.emit(index)

    # ------------------------------------------------------------------ geometry
    def world_to_display(self, xyz: NDArray) -> tuple[float, float]:
        """Pixel (VTK display coordinates, origin bottom-left) where world point ``xyz`` shows."""
        return self.picking.world_to_display(xyz)

    def ray(self, x: float, y: float) -> tuple[NDArray, NDArray]:
        """The view ray through display pixel (x, y): origin on the near plane, unit direction."""
        return self.picking.ray(x, y)

    def pick_surface(self, x: float, y: float) -> tuple[NDArray, NDArray] | None:
        """Cell pick on the organ at display (x, y): the hit point and outward unit normal."""
        if self.detail == "proxy" or not self.full_current:
            # Cells are picked on the full mesh (its faces give the normal): catch it up.
            live, self.live = self.live, False
            self.full_detail()
            self.live = live
        return self.picking.pick_surface(x, y)

    def nearest_control(self, x: float, y: float) -> int:
        """Index of the shown control point within SELECT_RADIUS_PX of (x, y), or -1."""
        hull = np.asarray(self.session.controls.is_hull, dtype=bool)
        return self.picking.nearest_control(x, y, hull, self.show_hull)

    # ------------------------------------------------------------------ clicks
    def handle_click(self, x: float, y: float) -> str | None:
        """What a click at display (x, y) does in the current mode (the mouse calls this too):
        ``"selected"``, ``"placed"``, ``"line"`` (a view line was drawn) or None."""
        return self.clicks.click(x, y)

    def set_view_line(self, origin: NDArray, direction: NDArray) -> None:
        """Show the 3D line ``origin + s direction`` (clipped to around the organ)."""
        self.picking.set_line(origin, direction)
        self.render()

    @property
    def view_line(self) -> tuple[NDArray, NDArray] | None:
        return self.picking.line

    def clear_view_line(self) -> None:
        self.picking.clear_line()

    # ------------------------------------------------------------------ dragging
    @property
    def dragging(self) -> bool:
        return self.handle.dragging

    def drag_to(self, xyz: NDArray) -> None:
        """Move the selected point to ``xyz`` as part of the current drag (as the widget does)."""
        self.handle.drag_to(xyz)

    def show_pose(self) -> None:
        """Deform the organ by the session's pose (deform mode: live while dragging)."""
        s = self.session
        if s.weights_ready:
            # While the handle moves, the proxy follows; the drag's end restores full detail.
            self.show_deformed(s.pose, live=self.live or self.dragging)
        else:
            self.message.emit("Weights are still computing: the organ follows once they are ready.")
        self.update_controls(s.pose)

    def begin_drag(self) -> None:
        """Start a drag of the selected point as the widget's press does (for scripted use)."""
        self.handle.begin()

    def end_drag(self) -> None:
        """Finish a drag as the widget's release does."""
        self.handle.end()

    def cancel_drag(self) -> bool:
        """Esc: undo the drag in progress (the point goes back); True if there was one."""
        if not self.handle.cancel():
            return False
        self.message.emit("Move cancelled.")
        self.render()
        return True

    def reset_pose(self) -> None:
        """Drop the hand-made pose: the organ goes back to its rest shape."""
        if self.session.has_mesh:
            self.session.reset_pose()

    def close(self) -> bool:  # noqa: D102 - pyvistaqt interactors must be closed explicitly
        self.handle.close()
        self._click_filter.close()
        self._hold_watch.close()
        self.picking.picker.RemoveAllLocators()
        self.plotter.close()
        return super().close()
