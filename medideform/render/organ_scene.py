"""The one scene builder: an organ, its rest-pose ghost, control points, labels and heat map on
any pyvista plotter (the window's ``QtInteractor`` or the recorder's off-screen ``Plotter``).

The organ is one actor whose points are updated in place each frame (stale normals would shade
the rest pose, so normals are recomputed), with two mappers: the full mesh and an optional
level-of-detail proxy on a subset of its vertices. Control points are two glyph actors (free:
spheres with labels; hull: cubes joined by the hull box). Every colour, size and placement comes
from :mod:`medideform.render.style`, so the window and a video look the same. No Qt here.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pyvista as pv
import vtkmodules.vtkRenderingFreeType  # noqa: F401 - text rendering's factories
import vtkmodules.vtkRenderingOpenGL2  # noqa: F401 - the OpenGL mappers' factories
from numpy.typing import ArrayLike, NDArray
from vtkmodules.vtkCommonCore import vtkLookupTable
from vtkmodules.vtkFiltersSources import vtkLineSource
from vtkmodules.vtkRenderingAnnotation import vtkScalarBarActor
from vtkmodules.vtkRenderingCore import vtkActor, vtkPolyDataMapper, vtkTextActor

from medideform.core.normals import NormalsMaker
from medideform.render import style
from medideform.render.glyphs import ControlGlyphs, material


def vtk_faces(faces: NDArray[np.int64]) -> NDArray[np.int64]:
    """pyvista's flat cell array ``[3, a, b, c, 3, ...]`` of (M, 3) triangles."""
    return np.hstack([np.full((len(faces), 1), 3, dtype=np.int64), faces]).ravel()


class _Surface:
    """A triangle mesh drawn by the organ actor: points, normals and heat written in place."""

    def __init__(self, lut: vtkLookupTable) -> None:
        self.data = pv.PolyData()
        self.mapper = vtkPolyDataMapper()
        self.mapper.SetInputData(self.data)
        self.mapper.SetLookupTable(lut)
        self.mapper.SetScalarModeToUsePointFieldData()
        self.mapper.ScalarVisibilityOff()
        self.rest = np.zeros((0, 3))
        self._normals: NormalsMaker | None = None

    def build(self, points: NDArray, faces: NDArray, rgb: NDArray[np.uint8] | None) -> None:
        p = pv.PolyData(points.copy(), vtk_faces(faces))
        self._normals = NormalsMaker(faces, len(points))
        p.point_data["Normals"] = self._normals(points)
        p.point_data["displacement"] = np.zeros(len(points), dtype=np.float32)
        if rgb is not None:  # several organs, each in its colour
            p.point_data["organ_rgb"] = rgb
        self.data.ShallowCopy(p)
        self.data.point_data.active_normals_name = "Normals"
        self.rest = points.copy()
        # numpy views of the VTK arrays: writing them is the whole per-frame update.
        self.points = self.data.points
        self.normals = self.data.point_data["Normals"]
        self.heat = self.data.point_data["displacement"]

    def show(self, points: NDArray, heat: bool) -> NDArray | None:
        """Move to ``points``; returns the displacements (mm) when ``heat``."""
        self.points[:] = points
        self._normals(points, out=self.normals)
        self.data.GetPoints().Modified()
        self.data.GetPointData().GetNormals().Modified()
        if not heat:
            return None
        d = np.linalg.norm(points - self.rest, axis=1)
        self.heat[:] = d
        self.data.GetPointData().GetArray("displacement").Modified()
        return d

    def color_by(self, heat: bool) -> None:
        m = self.mapper
        if heat:
            m.SetColorModeToMapScalars()
            m.SelectColorArray("displacement")
            m.ScalarVisibilityOn()
        elif "organ_rgb" in self.data.point_data:
            m.SetColorModeToDirectScalars()
            m.SelectColorArray("organ_rgb")
            m.ScalarVisibilityOn()
        else:
            m.ScalarVisibilityOff()


class OrganScene:
    """The organ scene's actors on ``plotter``; empty until :meth:`set_mesh`.

    Parameters
    ----------
    plotter : pyvista.Plotter or pyvistaqt.QtInteractor
        Its renderer receives the actors; its background and lights are set to the style's.
    """

    def __init__(self, plotter: Any) -> None:
        self.plotter = plotter
        self.renderer = plotter.renderer
        plotter.set_background(style.BACKGROUND[0], top=style.BACKGROUND[1])
        plotter.remove_all_lights()
        {"light kit": plotter.enable_lightkit, "three lights": plotter.enable_3_lights}[
            style.LIGHTING
        ]()
        self.heatmap = False
        self.heat_max = 0.0
        self.fixed_heat = False
        self.diag = 1.0
        self.center = np.zeros(3)
        self._lut = pv.LookupTable(cmap=style.HEAT_CMAP)
        self.full = _Surface(self._lut)
        self.proxy = _Surface(self._lut)
        self.proxy_rows: NDArray[np.int64] | None = None
        self.organ_actor = vtkActor()
        self.organ_actor.SetMapper(self.full.mapper)
        prop = self.organ_actor.GetProperty()
        prop.SetColor(*style.ORGAN_COLOR)
        material(prop, style.ORGAN_MATERIAL)
        self.organ_actor.VisibilityOff()
        self.renderer.AddActor(self.organ_actor)
        self._build_ghost()
        self.controls = ControlGlyphs(self.renderer)
        self.free_actor, self.hull_actor = self.controls.free_actor, self.controls.hull_actor
        self.box_actor, self.label_actor = self.controls.box_actor, self.controls.label_actor
        self._build_overlays()

    # ------------------------------------------------------------------ actors
    def _build_ghost(self) -> None:
        self.ghost_mesh = pv.PolyData()
        mapper = vtkPolyDataMapper()
        mapper.SetInputData(self.ghost_mesh)
        self.ghost_actor = vtkActor()
        self.ghost_actor.SetMapper(mapper)
        self.ghost_actor.GetProperty().SetColor(*style.GHOST_COLOR)
        self.ghost_actor.GetProperty().SetOpacity(style.GHOST_OPACITY)
        self.ghost_actor.PickableOff()
        self.ghost_actor.VisibilityOff()
        self.renderer.AddActor(self.ghost_actor)

    def _build_overlays(self) -> None:
        self._line_src = vtkLineSource()
        mapper = vtkPolyDataMapper()
        mapper.SetInputConnection(self._line_src.GetOutputPort())
        self.line_actor = vtkActor()
        self.line_actor.SetMapper(mapper)
        lp = self.line_actor.GetProperty()
        lp.SetColor(*style.LINE_COLOR)
        lp.SetLineWidth(style.LINE_WIDTH_PX)
        lp.SetRenderLinesAsTubes(True)
        self.line_actor.PickableOff()
        self.line_actor.VisibilityOff()
        self.renderer.AddActor(self.line_actor)

        bar = self.scalar_bar = vtkScalarBarActor()
        b = style.HEAT_BAR
        bar.SetLookupTable(self._lut)
        bar.SetTitle(style.HEAT_TITLE)
        bar.SetOrientationToHorizontal()
        bar.SetPosition(*b["position"])
        bar.SetWidth(b["size"][0])
        bar.SetHeight(b["size"][1])
        bar.SetNumberOfLabels(b["labels"])
        bar.SetLabelFormat(b["fmt"])
        bar.UnconstrainedFontSizeOn()
        for tp, px in (
            (bar.GetTitleTextProperty(), "title"),
            (bar.GetLabelTextProperty(), "label"),
        ):
            tp.SetColor(*style.TEXT_COLOR)
            tp.SetFontSize(b[f"{px}_font_px"])
            tp.SetItalic(False)
        bar.VisibilityOff()
        self.renderer.AddViewProp(bar)

        self.time_actor = vtkTextActor()
        tp = self.time_actor.GetTextProperty()
        tp.SetColor(*style.TEXT_COLOR)
        tp.SetVerticalJustificationToTop()
        coord = self.time_actor.GetPositionCoordinate()
        coord.SetCoordinateSystemToNormalizedViewport()
        coord.SetValue(*style.TIME_POSITION)
        self.time_actor.VisibilityOff()
        self.renderer.AddViewProp(self.time_actor)

    # ------------------------------------------------------------------ the mesh
    def set_mesh(
        self, points: ArrayLike, faces: ArrayLike, point_colors: ArrayLike | None = None
    ) -> None:
        """Show a new rest mesh (its ghost too); drops any proxy and the heat range."""
        pts = np.array(points, dtype=np.float64)
        tri = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
        rgb = None if point_colors is None else np.asarray(point_colors, dtype=np.uint8)
        self.faces = tri
        self.full.build(pts, tri, rgb)
        self.ghost_mesh.ShallowCopy(pv.PolyData(pts.copy(), vtk_faces(tri)))
        self.set_proxy(None, None)
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        self.center = (lo + hi) / 2
        self.diag = float(np.linalg.norm(hi - lo)) or 1.0
        self.controls.set_size(self.diag)
        self.heat_max, self.fixed_heat = 0.0, False
        self._color_by()
        self.organ_actor.VisibilityOn()

    @property
    def mesh(self) -> pv.PolyData:
        """The full organ mesh (its points are the shown frame's)."""
        return self.full.data

    def set_proxy(self, rows: NDArray[np.int64] | None, faces: NDArray[np.int64] | None) -> None:
        """A level-of-detail proxy on the mesh's vertices ``rows`` with triangles ``faces``
        indexing ``rows`` (None: no proxy)."""
        self.use_proxy(False)
        self.proxy_rows = None if rows is None else np.asarray(rows, dtype=np.int64)
        if rows is None:
            self.proxy.data.ShallowCopy(pv.PolyData())
            return
        rgb = self.full.data.point_data.get("organ_rgb")
        self.proxy.build(self.full.rest[rows], faces, None if rgb is None else rgb[rows])
        self._color_by()

    @property
    def detail(self) -> str:
        """``"proxy"`` or ``"full"``: what the organ actor draws now."""
        return "proxy" if self.organ_actor.GetMapper() is self.proxy.mapper else "full"

    def use_proxy(self, on: bool) -> None:
        """Draw the proxy (when there is one) or the full mesh."""
        mapper = self.proxy.mapper if on and self.proxy_rows is not None else self.full.mapper
        if self.organ_actor.GetMapper() is not mapper:
            self.organ_actor.SetMapper(mapper)

    def show_points(self, points: NDArray[np.float64], proxy: bool = True) -> None:
        """Move the organ's vertices to ``points`` (N, 3) in place: normals and heat map follow,
        and the proxy's (``proxy``), which then stays current for camera drags."""
        self._heat(self.full.show(points, self.heatmap))
        if proxy and self.proxy_rows is not None:
            self.show_proxy_points(points[self.proxy_rows])

    def show_proxy_points(self, points: NDArray[np.float64]) -> None:
        """Move the proxy's vertices to ``points`` (K, 3), the mesh's ``proxy_rows``."""
        self._heat(self.proxy.show(points, self.heatmap))

    # ------------------------------------------------------------------ looks
    def _heat(self, d: NDArray | None) -> None:
        if d is None:
            return
        if not self.fixed_heat and len(d):  # until the cycle is measured: the largest so far
            top = float(d.max())
            if top > self.heat_max:
                self.heat_max = top
                self._heat_range()

    def _heat_range(self) -> None:
        top = self.heat_max or 1.0
        for s in (self.full, self.proxy):
            s.mapper.SetScalarRange(0.0, top)

    def set_heat_max(self, mm: float | None) -> None:
        """Fix the top of the heat map's colour range (mm); 0 or None: the largest seen."""
        self.heat_max = float(mm) if mm and np.isfinite(mm) and mm > 0 else 0.0
        self.fixed_heat = self.heat_max > 0
        self._heat_range()

    def _color_by(self) -> None:
        for s in (self.full, self.proxy):
            s.color_by(self.heatmap)

    def set_heatmap(self, on: bool) -> None:
        """Colour by displacement from rest (mm) with a colour bar, or by organ."""
        self.heatmap = bool(on)
        self._color_by()
        self.scalar_bar.SetVisibility(self.heatmap)
        if self.heatmap and self.full.data.n_points:
            self.show_points(np.array(self.full.points, dtype=np.float64), proxy=False)
            if self.proxy_rows is not None:
                self.show_proxy_points(np.array(self.proxy.points, dtype=np.float64))
        self._heat_range()

    def set_ghost(self, on: bool) -> None:
        """Show the rest pose translucent."""
        self.ghost_actor.SetVisibility(bool(on) and self.full.data.n_points > 0)
        # Order-independent translucency adds full-view passes that cost ~40 ms a frame in
        # software GL. Only the ghost (a surface seen through itself) needs it; it is the one
        # translucent prop.
        self.renderer.SetUseOIT(bool(on))

    def set_time_text(self, text: str | None, frame_height: int = 720) -> None:
        """The burned-in time in the upper-left corner of a ``frame_height`` high view (None:
        none)."""
        self.time_actor.GetTextProperty().SetFontSize(style.time_font_px(frame_height))
        self.time_actor.SetVisibility(text is not None)
        if text is not None:
            self.time_actor.SetInput(text)

    # ------------------------------------------------------------------ controls
    def set_controls(
        self,
        points: ArrayLike,
        is_hull: ArrayLike,
        labels: list[str] | None = None,
        *,
        show_hull: bool = True,
        show_free: bool = True,
    ) -> None:
        """Draw the control points (see :meth:`ControlGlyphs.set_controls`)."""
        self.controls.set_controls(
            points, is_hull, labels, show_hull=show_hull, show_free=show_free
        )

    @property
    def shown_controls(self) -> NDArray[np.float64] | None:
        """The control points as drawn now (n, 3), hidden ones included; None before any."""
        return self.controls.points

    def fit_points(self) -> NDArray[np.float64]:
        """What a camera preset frames: the rest organ and the shown control points."""
        return np.vstack([self.full.rest, self.controls.visible_points()])

    # ------------------------------------------------------------------ view line
    def set_view_line(self, a: NDArray, b: NDArray) -> None:
        """Show the segment from ``a`` to ``b`` (the view-line placement's line)."""
        self._line_src.SetPoint1(*a)
        self._line_src.SetPoint2(*b)
        self.line_actor.VisibilityOn()

    def clear_view_line(self) -> None:
        self.line_actor.VisibilityOff()

    # ------------------------------------------------------------------ camera
    def camera_preset(self, name: str, fit_points: NDArray[np.float64], aspect: float) -> None:
        """Look from preset ``name`` so ``fit_points`` fill the view (style's margin)."""
        self.set_camera_state(style.fit_camera(name, fit_points, aspect))

    def set_camera_state(self, state: dict) -> None:
        """Apply a stored camera (position, focal_point, view_up[, view_angle, parallel_scale]).

        Raises KeyError, TypeError or ValueError when ``state`` is malformed."""
        position = [float(v) for v in state["position"]]
        focal = [float(v) for v in state["focal_point"]]
        up = [float(v) for v in state["view_up"]]
        if len(position) != 3 or len(focal) != 3 or len(up) != 3:
            raise ValueError("camera vectors need 3 numbers")
        cam = self.renderer.GetActiveCamera()
        cam.SetPosition(*position)
        cam.SetFocalPoint(*focal)
        cam.SetViewUp(*up)
        if "view_angle" in state:
            cam.SetViewAngle(float(state["view_angle"]))
        if "parallel_scale" in state:
            cam.SetParallelScale(float(state["parallel_scale"]))
        self.renderer.ResetCameraClippingRange()
        # pyvista's first show() would otherwise replace a camera it did not set itself.
        self.plotter.camera_set = True

    def camera_state(self) -> dict:
        """The current camera as the plain dict sessions store."""
        cam = self.renderer.GetActiveCamera()
        return {
            "position": list(cam.GetPosition()),
            "focal_point": list(cam.GetFocalPoint()),
            "view_up": list(cam.GetViewUp()),
            "view_angle": float(cam.GetViewAngle()),
            "parallel_scale": float(cam.GetParallelScale()),
        }
