"""Where the view's pixels are in 3D: projections, view rays, organ picks, the nearest control
point and the view-line placement's line (the paper's method, section 6).

Display coordinates are VTK's: pixels from the bottom-left corner of the view.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from vtkmodules.vtkCommonDataModel import vtkStaticCellLocator
from vtkmodules.vtkRenderingCore import vtkCellPicker

from medideform.render.organ_scene import OrganScene

#: A click within this many pixels of a control point selects it.
SELECT_RADIUS_PX = 14
#: A view-line click must be within this many pixels of the drawn line.
LINE_PICK_PX = 16
#: Rays closer to parallel than this (sin of the angle) cannot fix a depth: rotate first.
MIN_RAY_ANGLE_SIN = 0.02
#: The view line reaches this many organ diagonals either side of the organ's centre.
LINE_EXTENT_DIAGS = 2.0


def closest_on_line_to_ray(o1: NDArray, d1: NDArray, o2: NDArray, d2: NDArray) -> NDArray | None:
    """Point of line ``o1 + s d1`` closest to line ``o2 + t d2`` (unit ``d``); None if parallel."""
    w = o1 - o2
    b = float(d1 @ d2)
    denom = 1.0 - b * b
    if denom < MIN_RAY_ANGLE_SIN**2:
        return None
    s = (b * float(d2 @ w) - float(d1 @ w)) / denom
    return o1 + s * d1


class ViewPicker:
    """Geometry of the view of ``scene``: what a pixel shows and where a point shows.

    Parameters
    ----------
    scene : OrganScene
        Its renderer and camera, its full organ mesh and the shown control points.
    """

    def __init__(self, scene: OrganScene) -> None:
        self.scene = scene
        self.renderer = scene.renderer
        self.picker = vtkCellPicker()
        self.picker.SetTolerance(1e-4)
        self.picker.PickFromListOn()
        self.picker.AddPickList(scene.organ_actor)
        self._locator = vtkStaticCellLocator()
        self._located = -1  # modification time of the points the locator was built on
        self.line: tuple[NDArray, NDArray] | None = None  # view line: origin, unit direction

    def world_to_display(self, xyz: NDArray) -> tuple[float, float]:
        """Pixel (VTK display coordinates, origin bottom-left) where world point ``xyz`` shows."""
        r = self.renderer
        r.SetWorldPoint(float(xyz[0]), float(xyz[1]), float(xyz[2]), 1.0)
        r.WorldToDisplay()
        x, y, _ = r.GetDisplayPoint()
        return x, y

    def ray(self, x: float, y: float) -> tuple[NDArray, NDArray]:
        """The view ray through display pixel (x, y): origin on the near plane, unit direction."""
        r = self.renderer
        out = []
        for z in (0.0, 1.0):
            r.SetDisplayPoint(float(x), float(y), z)
            r.DisplayToWorld()
            w = np.array(r.GetWorldPoint(), dtype=np.float64)
            out.append(w[:3] / w[3])
        d = out[1] - out[0]
        return out[0], d / (np.linalg.norm(d) or 1.0)

    def pick_surface(self, x: float, y: float) -> tuple[NDArray, NDArray] | None:
        """Cell pick on the full organ mesh (the caller makes it current) at display (x, y):
        the hit point and the outward unit normal of the hit triangle."""
        mesh = self.scene.mesh
        if not mesh.n_points:
            return None
        mtime = mesh.GetPoints().GetMTime()
        if mtime != self._located:  # a new mesh or a new frame: cells moved
            self._locator.SetDataSet(mesh)
            self._locator.BuildLocator()
            self.picker.RemoveAllLocators()
            self.picker.AddLocator(self._locator)
            self._located = mtime
        if not self.picker.Pick(float(x), float(y), 0.0, self.renderer):
            return None
        cell = self.picker.GetCellId()
        if cell < 0:
            return None
        p = np.array(self.picker.GetPickPosition())
        a, b, c = np.asarray(mesh.points)[self.scene.faces[cell]]
        n = np.cross(b - a, c - a)
        n /= np.linalg.norm(n) or 1.0
        return p, n

    def nearest_control(self, x: float, y: float, hull: NDArray[np.bool_], show_hull: bool) -> int:
        """Index of the shown control point within SELECT_RADIUS_PX of (x, y), or -1."""
        pts = self.scene.shown_controls
        if pts is None or not len(pts):
            return -1
        best, best_d = -1, SELECT_RADIUS_PX
        for i, p in enumerate(pts):
            if hull[i] and not show_hull:
                continue
            px, py = self.world_to_display(p)
            d = float(np.hypot(px - x, py - y))
            if d <= best_d:
                best, best_d = i, d
        return best

    # ------------------------------------------------------------------ the view line
    def _line_ends(self, o: NDArray, d: NDArray) -> tuple[NDArray, NDArray]:
        s0 = float((self.scene.center - o) @ d)
        ext = LINE_EXTENT_DIAGS * self.scene.diag
        return o + d * max(0.0, s0 - ext), o + d * (s0 + ext)

    def set_line(self, origin: NDArray, direction: NDArray) -> None:
        """Show the 3D line ``origin + s direction`` (clipped to around the organ)."""
        o = np.asarray(origin, float)
        d = np.asarray(direction, float)
        d = d / (np.linalg.norm(d) or 1.0)
        self.line = (o, d)
        self.scene.set_view_line(*self._line_ends(o, d))

    def clear_line(self) -> None:
        self.line = None
        self.scene.clear_view_line()

    def near_line(self, x: float, y: float) -> bool:
        """Display (x, y) is within LINE_PICK_PX of the drawn view line."""
        a, b = (np.array(self.world_to_display(e)) for e in self._line_ends(*self.line))
        q = np.array([x, y])
        ab = b - a
        t = float(np.clip((q - a) @ ab / (ab @ ab or 1.0), 0.0, 1.0))
        return float(np.linalg.norm(q - (a + t * ab))) <= LINE_PICK_PX

    def point_on_line(self, x: float, y: float) -> NDArray | None:
        """The view line's point closest to the view ray through (x, y); None if parallel."""
        return closest_on_line_to_ray(*self.line, *self.ray(x, y))
