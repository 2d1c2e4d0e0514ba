"""The 3D view: organ, rest-pose ghost, hull and free control points, the selected point's handle.

One ``QtInteractor`` holds the scene. The organ is one actor whose points are updated in place
each frame. Control points are drawn by two glyph actors (hull: grey cubes joined by the hull
box; free: orange spheres with labels) and only the *selected* point carries a draggable
``vtkSphereWidget`` - one widget, whatever the number of points (many widgets are slow and
quirky). A click (press and release without moving) picks; a press-and-drag rotates as usual.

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
from collections import defaultdict
from typing import Any

import numpy as np
import pyvista as pv
import vtk
from numpy.typing import NDArray
from PyQt5 import QtCore, QtWidgets
from pyvistaqt import QtInteractor

from medideform.render.lod import vertex_subset_proxy
from medideform.render.scene import HEAT_CMAP, HEAT_TITLE, NormalsMaker, organ_point_colors

log = logging.getLogger("medideform.gui")

ORGAN_COLOR = (0.80, 0.30, 0.27)
GHOST_COLOR = (0.75, 0.78, 0.85)
HULL_COLOR = (0.55, 0.58, 0.62)
FREE_COLOR = (1.00, 0.62, 0.10)
HANDLE_COLOR = (0.20, 0.80, 1.00)
LINE_COLOR = (1.00, 0.95, 0.20)
BACKGROUND_TOP = (0.16, 0.18, 0.22)
BACKGROUND_BOTTOM = (0.05, 0.06, 0.08)
#: A press and release closer than this many pixels is a click, not a rotation.
CLICK_SLOP_PX = 4
#: A click within this many pixels of a control point selects it.
SELECT_RADIUS_PX = 14
#: A view-line click must be within this many pixels of the drawn line.
LINE_PICK_PX = 16
#: Rays closer to parallel than this (sin of the angle) cannot fix a depth: rotate first.
MIN_RAY_ANGLE_SIN = 0.02
#: Glyph sizes as fractions of the organ's bounding-box diagonal.
FREE_RADIUS_FRAC = 0.012
HULL_SIZE_FRAC = 0.02
HANDLE_RADIUS_FRAC = 0.02
MODES = ("select", "surface", "viewline", "deform")
#: OpenGL renderer names of software rasterizers (no anti-aliasing there: it costs the frame rate).
SOFTWARE_GL = ("llvmpipe", "softpipe", "SwiftShader", "Software Rasterizer")
#: name -> (direction from the organ centre to the camera, view up), LPS: L=+x, P=+y, S=+z.
CAMERA_PRESETS: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]] = {
    "anterior": ((0, -1, 0), (0, 0, 1)),
    "posterior": ((0, 1, 0), (0, 0, 1)),
    "left": ((1, 0, 0), (0, 0, 1)),
    "right": ((-1, 0, 0), (0, 0, 1)),
    "superior": ((0, 0, 1), (0, -1, 0)),
    "inferior": ((0, 0, -1), (0, -1, 0)),
}
#: Meshes with more vertices than this get a level-of-detail proxy while playing or dragging:
#: under software GL a 100k-vertex frame costs ~100 ms to draw, a proxy of a few thousand ~15.
LOD_MIN_VERTICES = 20_000
#: Vertices of the proxy (a subset of the mesh's: its rows of W deform it exactly).
LOD_TARGET_VERTICES = 6_000
#: The render window asks for more than this many frames per second while the user drags the
#: camera or a handle (VTK's interactor "desired update rate"; at rest it asks for ~0.0001).
INTERACTIVE_RATE = 1.0
#: Hull points are in binary corner order (bit 0 = x, 1 = y, 2 = z): edges join corners one bit apart.
HULL_EDGES = [(a, a | (1 << b)) for a in range(8) for b in range(3) if not a & (1 << b)]


def _faces_vtk(faces: NDArray[np.int64]) -> NDArray[np.int64]:
    return np.hstack([np.full((len(faces), 1), 3, dtype=np.int64), faces]).ravel()


def closest_on_line_to_ray(o1: NDArray, d1: NDArray, o2: NDArray, d2: NDArray) -> NDArray | None:
    """Point of line ``o1 + s d1`` closest to line ``o2 + t d2`` (unit ``d``); None if parallel."""
    w = o1 - o2
    b = float(d1 @ d2)
    denom = 1.0 - b * b
    if denom < MIN_RAY_ANGLE_SIN**2:
        return None
    s = (b * float(d2 @ w) - float(d1 @ w)) / denom
    return o1 + s * d1


class Viewport(QtWidgets.QWidget):
    """The 3D view of a session.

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

    def __init__(self, session: Any, parent: QtWidgets.QWidget | None = None) -> None:
        super().__init__(parent)
        self.session = session
        # No multi-sampling: with software GL (llvmpipe: remote desktops, VMs, CI) 4x MSAA makes
        # every frame ~3x slower; on a GPU, FXAA (switched on at first show) smooths the edges.
        # auto_update=False: pyvistaqt otherwise re-renders 5 times a second whatever happens,
        # ~100 ms each at 100k vertices in software GL; we render when something changed.
        self.plotter = QtInteractor(self, multi_samples=0, auto_update=False)
        self._fxaa_checked = False
        lay = QtWidgets.QVBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.addWidget(self.plotter)
        self.plotter.set_background(BACKGROUND_BOTTOM, top=BACKGROUND_TOP)
        self.plotter.add_axes(xlabel="L", ylabel="P", zlabel="S")
        self.renderer = self.plotter.renderer

        self.mode = "select"
        self.surface_offset = 0.0
        self.selected = -1
        self.show_hull = True
        self.heatmap = False
        self.ghost = False
        self._diag = 1.0
        self._center = np.zeros(3)
        self._shown_controls: NDArray[np.float64] | None = None
        self._heat_max = 0.0
        self._fixed_heat = False
        self._dragging = False
        self._drag_cancelled = False
        self._drag_start: NDArray[np.float64] | None = None
        self._press: tuple[int, int] | None = None
        self._drag_since_press = False
        self._line: tuple[NDArray, NDArray] | None = None  # view line: origin, unit direction
        self._locator_dirty = True
        self.software_gl = False
        # Level of detail: ``live`` is set by the window while the motion plays; the proxy is
        # drawn then and while VTK interacts (camera or handle drags), the full mesh otherwise.
        self.lod_enabled = True  # False: always full detail (the benchmark compares both)
        self.lod_min_vertices = LOD_MIN_VERTICES
        self.lod_target_vertices = LOD_TARGET_VERTICES
        self.proxy_rows: NDArray[np.int64] | None = None
        self.live = False
        self._stale_controls: NDArray[np.float64] | None = None  # full mesh behind the proxy
        self._full_pending = False
        #: CPU seconds spent per stage (deform, normals, glyphs, render) and frames drawn:
        #: the benchmark reads them to split a frame's time.
        self.cpu: defaultdict[str, float] = defaultdict(float)

        self._build_scene()
        # Clicks are watched at the Qt level: VTK's interactor style grabs the focus on a press,
        # so VTK observers of the interactor never see the matching release.
        self.plotter.installEventFilter(self)

    # ------------------------------------------------------------------ scene
    def _build_scene(self) -> None:
        self.mesh = pv.PolyData()
        self.proxy = pv.PolyData()
        self._lut = pv.LookupTable(cmap=HEAT_CMAP)
        self._mapper = self._organ_mapper(self.mesh)
        self._proxy_mapper = self._organ_mapper(self.proxy)
        self.organ_actor = vtk.vtkActor()
        self.organ_actor.SetMapper(self._mapper)
        prop = self.organ_actor.GetProperty()
        prop.SetColor(*ORGAN_COLOR)
        prop.SetInterpolationToGouraud()
        prop.SetSpecular(0.25)
        prop.SetSpecularPower(20)
        self.organ_actor.VisibilityOff()
        self.renderer.AddActor(self.organ_actor)

        self.ghost_mesh = pv.PolyData()
        gm = vtk.vtkPolyDataMapper()
        gm.SetInputData(self.ghost_mesh)
        self.ghost_actor = vtk.vtkActor()
        self.ghost_actor.SetMapper(gm)
        self.ghost_actor.GetProperty().SetColor(*GHOST_COLOR)
        self.ghost_actor.GetProperty().SetOpacity(0.18)
        self.ghost_actor.VisibilityOff()
        self.renderer.AddActor(self.ghost_actor)
        self._order_independent_translucency()

        self._free_pd = pv.PolyData()
        self._hull_pd = pv.PolyData()
        self._sphere_src = vtk.vtkSphereSource()
        self._sphere_src.SetThetaResolution(16)
        self._sphere_src.SetPhiResolution(12)
        self._cube_src = vtk.vtkCubeSource()
        self.free_actor = self._glyph_actor(self._free_pd, self._sphere_src, FREE_COLOR)
        self.hull_actor = self._glyph_actor(self._hull_pd, self._cube_src, HULL_COLOR)
        self._box_pd = pv.PolyData()
        bm = vtk.vtkPolyDataMapper()
        bm.SetInputData(self._box_pd)
        self.box_actor = vtk.vtkActor()
        self.box_actor.SetMapper(bm)
        self.box_actor.GetProperty().SetColor(*HULL_COLOR)
        self.box_actor.GetProperty().SetOpacity(0.5)
        self.box_actor.PickableOff()
        self.renderer.AddActor(self.box_actor)

        self._labels = vtk.vtkLabeledDataMapper()
        self._labels.SetInputData(self._free_pd)
        self._labels.SetLabelModeToLabelFieldData()
        self._labels.SetFieldDataName("labels")
        tp = self._labels.GetLabelTextProperty()
        tp.SetColor(1, 1, 1)
        tp.SetFontSize(13)
        tp.SetBold(True)
        tp.ShadowOn()
        self.label_actor = vtk.vtkActor2D()
        self.label_actor.SetMapper(self._labels)
        self.renderer.AddActor(self.label_actor)

        self._line_src = vtk.vtkLineSource()
        lm = vtk.vtkPolyDataMapper()
        lm.SetInputConnection(self._line_src.GetOutputPort())
        self.line_actor = vtk.vtkActor()
        self.line_actor.SetMapper(lm)
        lp = self.line_actor.GetProperty()
        lp.SetColor(*LINE_COLOR)
        lp.SetLineWidth(3)
        lp.SetRenderLinesAsTubes(True)
        self.line_actor.PickableOff()
        self.line_actor.VisibilityOff()
        self.renderer.AddActor(self.line_actor)

        self.scalar_bar = vtk.vtkScalarBarActor()
        self.scalar_bar.SetLookupTable(self._lut)
        self.scalar_bar.SetTitle(HEAT_TITLE)
        self.scalar_bar.SetNumberOfLabels(4)
        self.scalar_bar.SetMaximumWidthInPixels(80)
        self.scalar_bar.SetMaximumHeightInPixels(300)
        self.scalar_bar.VisibilityOff()
        self.renderer.AddViewProp(self.scalar_bar)

        self.picker = vtk.vtkCellPicker()
        self.picker.SetTolerance(1e-4)
        self.picker.PickFromListOn()
        self.picker.AddPickList(self.organ_actor)
        self._locator = vtk.vtkStaticCellLocator()

        self.handle = vtk.vtkSphereWidget()
        self.handle.SetInteractor(self.plotter.iren.interactor)
        self.handle.SetRepresentationToSurface()
        self.handle.ScaleOff()
        self.handle.GetSphereProperty().SetColor(*HANDLE_COLOR)
        self.handle.GetSelectedSphereProperty().SetColor(1.0, 1.0, 1.0)
        self.handle.SetPhiResolution(16)
        self.handle.SetThetaResolution(24)
        self.handle.AddObserver("StartInteractionEvent", self._drag_begin)
        self.handle.AddObserver("InteractionEvent", self._drag_move)
        self.handle.AddObserver("EndInteractionEvent", self._drag_end)
        # Every render (ours, the interactor's, a Qt expose) first picks the level of detail.
        self.plotter.ren_win.AddObserver("StartEvent", self._choose_detail)

    def _organ_mapper(self, data: pv.PolyData) -> vtk.vtkPolyDataMapper:
        mapper = vtk.vtkPolyDataMapper()
        mapper.SetInputData(data)
        mapper.SetLookupTable(self._lut)
        mapper.SetScalarModeToUsePointFieldData()
        mapper.SelectColorArray("displacement")
        mapper.ScalarVisibilityOff()
        return mapper

    def _glyph_actor(
        self, pd: pv.PolyData, src: vtk.vtkAlgorithm, color: tuple[float, float, float]
    ) -> vtk.vtkActor:
        mapper = vtk.vtkGlyph3DMapper()
        mapper.SetInputData(pd)
        mapper.SetSourceConnection(src.GetOutputPort())
        mapper.ScalingOff()
        mapper.OrientOff()
        actor = vtk.vtkActor()
        actor.SetMapper(mapper)
        actor.GetProperty().SetColor(*color)
        actor.PickableOff()
        self.renderer.AddActor(actor)
        return actor

    # ------------------------------------------------------------------ session -> scene
    def load_mesh(self) -> None:
        """Rebuild the organ and ghost from the session's rest mesh; reset the camera."""
        s = self.session
        pts = np.array(s.rest_points, dtype=np.float64)
        faces = np.asarray(s.faces, dtype=np.int64)
        self._faces = faces
        fresh = pv.PolyData(pts.copy(), _faces_vtk(faces))
        # Normals are recomputed every frame (shading a moving organ with rest normals looks
        # wrong); the incidence built once makes that ~10x cheaper than a scatter.
        self._normals = NormalsMaker(faces, len(pts))
        fresh.point_data["Normals"] = self._normals(pts)
        fresh.point_data.active_normals_name = "Normals"
        fresh.point_data["displacement"] = np.zeros(len(pts), dtype=np.float32)
        rgb = organ_point_colors(s.organs, len(pts))
        self._organ_colors = rgb is not None
        if rgb is not None:  # several organs from one label map, each in its colour
            fresh.point_data["organ_rgb"] = rgb
        self.mesh.ShallowCopy(fresh)
        self.mesh.point_data.active_normals_name = "Normals"
        self._build_proxy(pts, faces)
        ghost = pv.PolyData(pts.copy(), _faces_vtk(faces))
        self.ghost_mesh.ShallowCopy(ghost)
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        self._center = (lo + hi) / 2
        self._diag = float(np.linalg.norm(hi - lo)) or 1.0
        self._sphere_src.SetRadius(FREE_RADIUS_FRAC * self._diag)
        h = HULL_SIZE_FRAC * self._diag
        self._cube_src.SetXLength(h)
        self._cube_src.SetYLength(h)
        self._cube_src.SetZLength(h)
        self.handle.SetRadius(HANDLE_RADIUS_FRAC * self._diag)
        self._color_by()
        self.organ_actor.VisibilityOn()
        self.ghost_actor.SetVisibility(self.ghost)
        self._locator_dirty = True
        self._heat_max = 0.0
        self._fixed_heat = False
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
        self._shown_controls = pts
        hull = np.asarray(cp.is_hull, dtype=bool)
        free_pd = pv.PolyData(pts[~hull].copy()) if (~hull).any() else pv.PolyData()
        labels = vtk.vtkStringArray()
        labels.SetName("labels")
        for lab, h in zip(cp.labels, hull, strict=False):
            if not h:
                labels.InsertNextValue(str(lab))
        free_pd.GetPointData().AddArray(labels)
        self._free_pd.ShallowCopy(free_pd)
        self._hull_pd.ShallowCopy(pv.PolyData(pts[hull].copy()) if hull.any() else pv.PolyData())
        if hull.sum() == 8:
            hp = pts[hull]
            lines = np.array([[2, a, b] for a, b in HULL_EDGES]).ravel()
            box = pv.PolyData(hp.copy())
            box.lines = lines
            self._box_pd.ShallowCopy(box)
        else:
            self._box_pd.ShallowCopy(pv.PolyData())
        for a in (self.hull_actor, self.box_actor):
            a.SetVisibility(self.show_hull)
        if self.selected >= len(pts):
            self.select(-1)
        elif self.selected >= 0 and not self._dragging:
            self.handle.SetCenter(*pts[self.selected])
        self.render()

    # ------------------------------------------------------------------ level of detail
    def _build_proxy(self, pts: NDArray[np.float64], faces: NDArray[np.int64]) -> None:
        """The proxy topology, once per mesh: vertex-subset clustering of the rest shape."""
        self.proxy_rows = None
        self._stale_controls = None
        self.proxy.ShallowCopy(pv.PolyData())
        self.organ_actor.SetMapper(self._mapper)
        if len(pts) <= self.lod_min_vertices:
            return
        rows, tri = vertex_subset_proxy(pts, faces, self.lod_target_vertices)
        if len(rows) == 0 or len(rows) >= len(pts) or not len(tri):
            return
        self.proxy_rows = rows
        self._proxy_normals = NormalsMaker(tri, len(rows))
        p = pv.PolyData(pts[rows].copy(), _faces_vtk(tri))
        p.point_data["Normals"] = self._proxy_normals(pts[rows])
        p.point_data["displacement"] = np.zeros(len(rows), dtype=np.float32)
        if "organ_rgb" in self.mesh.point_data:  # each organ keeps its colour in the proxy
            p.point_data["organ_rgb"] = np.asarray(self.mesh.point_data["organ_rgb"])[rows]
        self.proxy.ShallowCopy(p)
        self.proxy.point_data.active_normals_name = "Normals"
        self._proxy_rest = pts[rows].copy()
        log.info(
            "level-of-detail proxy: %d of %d vertices, %d triangles", len(rows), len(pts), len(tri)
        )

    @property
    def detail(self) -> str:
        """``"proxy"`` or ``"full"``: what the organ actor draws now."""
        return "proxy" if self.organ_actor.GetMapper() is self._proxy_mapper else "full"

    @property
    def full_current(self) -> bool:
        """The full mesh shows the latest frame (False while only the proxy followed it)."""
        return self._stale_controls is None

    def set_live(self, on: bool) -> None:
        """The motion plays (proxy) or stops (full detail at once)."""
        self.live = bool(on)
        if not self.live:
            self.full_detail()

    def full_detail(self) -> None:
        """Draw the full mesh now, deforming it first if only the proxy followed the motion."""
        self._full_pending = False
        if self._stale_controls is not None and self.session.weights_ready:
            controls, self._stale_controls = self._stale_controls, None
            try:
                self.show_points(self.session.deformed_points(controls))
            except ValueError:  # the controls changed count meanwhile: the next frame redraws
                pass
        self._stale_controls = None
        self.render()

    def show_deformed(
        self, controls: NDArray[np.float64], live: bool | None = None
    ) -> NDArray[np.float64] | None:
        """Deform the organ by ``controls`` through the session.

        Live (default: :attr:`live`) with a proxy, only the proxy's rows are deformed and drawn
        and None is returned; otherwise the full mesh is, and its (N, 3) points are returned.
        """
        live = self.live if live is None else live
        s = self.session
        t0 = time.perf_counter()
        if live and self.lod_enabled and self.proxy_rows is not None:
            pts = s.deformed_points(controls, rows=self.proxy_rows)
            self.cpu["deform"] += time.perf_counter() - t0
            self._show_proxy_points(pts)
            self._stale_controls = np.array(controls, dtype=np.float64)
            return None
        pts = s.deformed_points(controls)
        self.cpu["deform"] += time.perf_counter() - t0
        self.show_points(pts)
        return pts

    def _show_proxy_points(self, points: NDArray[np.float64]) -> None:
        t0 = time.perf_counter()
        p = self.proxy
        p.points[:] = points
        p.point_data["Normals"][:] = self._proxy_normals(points)
        if self.heatmap:
            p.point_data["displacement"][:] = self._heat(points, self._proxy_rest)
        p.GetPoints().Modified()
        p.Modified()
        self.cpu["normals"] += time.perf_counter() - t0

    def _heat(self, points: NDArray[np.float64], rest: NDArray[np.float64]) -> NDArray[np.float64]:
        d = np.linalg.norm(points - rest, axis=1)
        if not self._fixed_heat:  # until the cycle is measured: the largest seen so far
            self._heat_max = max(self._heat_max, float(d.max()) if len(d) else 0.0)
        rng = (0.0, self._heat_max or 1.0)
        self._mapper.SetScalarRange(*rng)
        self._proxy_mapper.SetScalarRange(*rng)
        return d

    def _choose_detail(self, *_args: Any) -> None:
        """Before each render: the proxy while live, dragging, or while the full mesh lags."""
        if self.proxy_rows is None:
            return
        if not self.lod_enabled:
            self.organ_actor.SetMapper(self._mapper)
            return
        interacting = self.plotter.ren_win.GetDesiredUpdateRate() > INTERACTIVE_RATE
        proxy = self.live or interacting or self._stale_controls is not None
        mapper = self._proxy_mapper if proxy else self._mapper
        if self.organ_actor.GetMapper() is not mapper:
            self.organ_actor.SetMapper(mapper)
        if not (self.live or interacting or self._dragging):
            self._catch_up()  # a drag just ended: after this render, not inside it

    def show_points(self, points: NDArray[np.float64]) -> None:
        """Move the organ's vertices to ``points`` (N, 3) in place: normals and heat map follow
        (and the proxy's, which stays current for camera drags)."""
        m = self.mesh
        if m.n_points != len(points):
            return
        t0 = time.perf_counter()
        m.points[:] = points
        m.point_data["Normals"][:] = self._normals(points)
        if self.heatmap:
            m.point_data["displacement"][:] = self._heat(points, self.ghost_mesh.points)
        m.GetPoints().Modified()
        m.Modified()
        self._locator_dirty = True
        self._stale_controls = None
        self.cpu["normals"] += time.perf_counter() - t0
        if self.proxy_rows is not None:
            self._show_proxy_points(points[self.proxy_rows])

    def render(self) -> None:
        """Render now (on the GUI thread)."""
        if not self._fxaa_checked and self.plotter.isVisible():
            self._fxaa_checked = True
            caps = self.plotter.ren_win.ReportCapabilities() or ""
            self.software_gl = any(k in caps for k in SOFTWARE_GL)
            if caps and not self.software_gl:
                self.renderer.UseFXAAOn()
        t0 = time.perf_counter()
        self.plotter.ren_win.Render()
        self.cpu["render"] += time.perf_counter() - t0
        self.cpu["renders"] += 1

    # ------------------------------------------------------------------ look
    def set_show_hull(self, on: bool) -> None:
        self.show_hull = bool(on)
        for a in (self.hull_actor, self.box_actor):
            a.SetVisibility(self.show_hull)
        if self.selected >= 0 and self.session.controls.is_hull[self.selected] and not on:
            self.select(-1)
        self.render()

    def _color_by(self) -> None:
        """The heat map's displacement, else each organ's colour, else the one organ colour
        (on the full mesh and its level-of-detail proxy alike)."""
        for mapper in (self._mapper, self._proxy_mapper):
            if self.heatmap:
                mapper.SetColorModeToMapScalars()
                mapper.SelectColorArray("displacement")
                mapper.ScalarVisibilityOn()
            elif getattr(self, "_organ_colors", False):
                mapper.SetColorModeToDirectScalars()
                mapper.SelectColorArray("organ_rgb")
                mapper.ScalarVisibilityOn()
            else:
                mapper.ScalarVisibilityOff()

    def set_heatmap(self, on: bool) -> None:
        self.heatmap = bool(on)
        self._color_by()
        self.scalar_bar.SetVisibility(self.heatmap)
        if self.heatmap and self.mesh.n_points:
            if self._stale_controls is not None:
                self._show_proxy_points(np.array(self.proxy.points))
            else:
                self.show_points(np.array(self.mesh.points))
        self.render()

    def set_heat_max(self, mm: float) -> None:
        """Top of the heat map's colour range: the cycle's largest displacement (fixed, so the
        colours mean the same millimetres in every frame)."""
        self._heat_max = float(mm) if mm and np.isfinite(mm) else 0.0
        self._fixed_heat = self._heat_max > 0
        self._mapper.SetScalarRange(0.0, self._heat_max or 1.0)
        self._proxy_mapper.SetScalarRange(0.0, self._heat_max or 1.0)

    def set_ghost(self, on: bool) -> None:
        self.ghost = bool(on)
        self.ghost_actor.SetVisibility(self.ghost and self.mesh.n_points > 0)
        self._order_independent_translucency()
        self.render()

    def _order_independent_translucency(self) -> None:
        # VTK's order-independent translucency adds full-view passes that cost ~40 ms a frame
        # in software GL. Only the ghost (a surface seen through itself) needs it; the one other
        # translucent prop, the hull box's lines, blends the same without it.
        self.renderer.SetUseOIT(bool(self.ghost))

    def camera_preset(self, name: str) -> None:
        """Look at the organ from ``name`` (anterior, posterior, left, right, superior, inferior)."""
        direction, up = CAMERA_PRESETS[name]
        cam = self.renderer.GetActiveCamera()
        cam.SetFocalPoint(*self._center)
        cam.SetPosition(*(self._center + np.asarray(direction, float) * 3.0 * self._diag))
        cam.SetViewUp(*up)
        self.renderer.ResetCamera()
        self.renderer.ResetCameraClippingRange()
        self.render()

    def camera_state(self) -> dict:
        cam = self.renderer.GetActiveCamera()
        return {
            "position": list(cam.GetPosition()),
            "focal_point": list(cam.GetFocalPoint()),
            "view_up": list(cam.GetViewUp()),
            "view_angle": cam.GetViewAngle(),
        }

    def set_camera_state(self, state: dict | None) -> None:
        if not state:
            return
        try:
            cam = self.renderer.GetActiveCamera()
            cam.SetPosition(*state["position"])
            cam.SetFocalPoint(*state["focal_point"])
            cam.SetViewUp(*state["view_up"])
            if "view_angle" in state:
                cam.SetViewAngle(float(state["view_angle"]))
            self.renderer.ResetCameraClippingRange()
        except (KeyError, TypeError, ValueError):
            log.warning("ignored a malformed camera in the session")
        self.render()

    # ------------------------------------------------------------------ modes & selection
    def set_mode(self, mode: str) -> None:
        if mode not in MODES:
            raise ValueError(f"unknown mode {mode!r}")
        if self._dragging:
            self.cancel_drag()
        if self.mode == "deform" and mode != "deform":
            self.reset_pose()
        self.mode = mode
        if mode != "viewline":
            self.clear_view_line()
        hints = {
            "select": "Click a point to select it; drag its handle to move it (Esc cancels).",
            "surface": "Click on the organ to place a point (offset along the normal).",
            "viewline": "Click a pixel: its view ray becomes a line; rotate, then click on the line.",
            "deform": "Drag a point's handle: the organ follows live. Leave the mode to reset.",
        }
        self.message.emit(hints[mode])

    def select(self, index: int) -> None:
        """Select control ``index`` (-1: none); the selected point carries the drag handle."""
        s = self.session
        n = len(s.controls.points) if s.has_mesh else 0
        index = int(index) if 0 <= int(index) < n else -1
        changed = index != self.selected
        self.selected = index
        if index < 0:
            self.handle.Off()
        else:
            pts = self._shown_controls if self._shown_controls is not None else s.controls.points
            self.handle.SetCenter(*pts[index])
            self.handle.On()
        self.render()
        if changed:
            self.selectionChanged.emit(index)

    # ------------------------------------------------------------------ geometry helpers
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
        """VTK cell pick on the organ at display (x, y): the hit point and outward unit normal."""
        if not self.mesh.n_points:
            return None
        if self.detail == "proxy" or self._stale_controls is not None:
            # Cells are picked on the full mesh (its faces give the normal): catch it up.
            live, self.live = self.live, False
            self.full_detail()
            self.live = live
        if self._locator_dirty:
            self._locator.SetDataSet(self.mesh)
            self._locator.BuildLocator()
            self.picker.RemoveAllLocators()
            self.picker.AddLocator(self._locator)
            self._locator_dirty = False
        if not self.picker.Pick(float(x), float(y), 0.0, self.renderer):
            return None
        cell = self.picker.GetCellId()
        if cell < 0:
            return None
        p = np.array(self.picker.GetPickPosition())
        pts = np.asarray(self.mesh.points)
        a, b, c = pts[self._faces[cell]]
        n = np.cross(b - a, c - a)
        n /= np.linalg.norm(n) or 1.0
        return p, n

    def nearest_control(self, x: float, y: float) -> int:
        """Index of the shown control point within SELECT_RADIUS_PX of (x, y), or -1."""
        pts = self._shown_controls
        if pts is None or not len(pts):
            return -1
        hull = np.asarray(self.session.controls.is_hull, dtype=bool)
        best, best_d = -1, SELECT_RADIUS_PX
        for i, p in enumerate(pts):
            if hull[i] and not self.show_hull:
                continue
            px, py = self.world_to_display(p)
            d = float(np.hypot(px - x, py - y))
            if d <= best_d:
                best, best_d = i, d
        return best

    def _line_display_distance(self, x: float, y: float) -> float:
        o, d = self._line
        ext = 2.0 * self._diag
        a = np.array(self.world_to_display(o + d * max(0.0, float((self._center - o) @ d) - ext)))
        b = np.array(self.world_to_display(o + d * (float((self._center - o) @ d) + ext)))
        q = np.array([x, y])
        ab = b - a
        t = float(np.clip((q - a) @ ab / (ab @ ab or 1.0), 0.0, 1.0))
        return float(np.linalg.norm(q - (a + t * ab)))

    # ------------------------------------------------------------------ clicks
    def handle_click(self, x: float, y: float) -> str | None:
        """What a click at display (x, y) does in the current mode (the mouse calls this too).

        Returns
        -------
        str or None
            ``"selected"``, ``"placed"``, ``"line"`` (a view line was drawn) or None.
        """
        s = self.session
        if not s.has_mesh:
            return None
        if self.mode in ("select", "deform"):
            i = self.nearest_control(x, y)
            if i >= 0 or self.mode == "select":
                self.select(i)
            return "selected" if i >= 0 else None
        if self.mode == "surface":
            hit = self.pick_surface(x, y)
            if hit is None:
                self.message.emit("No organ under the cursor: click on the surface.")
                return None
            p, n = hit
            return self._place(p + self.surface_offset * n)
        # viewline
        if self._line is None:
            self.set_view_line(*self.ray(x, y))
            self.message.emit(
                "Now rotate the view and click on the yellow line to place the point."
            )
            return "line"
        if self._line_display_distance(x, y) > LINE_PICK_PX:
            self.message.emit("Click on the yellow line (rotate first) - or press Esc to drop it.")
            return None
        o2, d2 = self.ray(x, y)
        p = closest_on_line_to_ray(*self._line, o2, d2)
        if p is None:
            self.message.emit("Rotate the view first: along the line itself the depth is unknown.")
            return None
        self.clear_view_line()
        return self._place(p)

    def _place(self, xyz: NDArray) -> str:
        i = self.session.add_control(np.asarray(xyz, dtype=np.float64))
        self.placed.emit(int(i))
        self.select(int(i))
        return "placed"

    def set_view_line(self, origin: NDArray, direction: NDArray) -> None:
        """Show the 3D line ``origin + s direction`` (clipped to around the organ)."""
        o = np.asarray(origin, float)
        d = np.asarray(direction, float)
        d = d / (np.linalg.norm(d) or 1.0)
        self._line = (o, d)
        s0 = float((self._center - o) @ d)
        ext = 2.0 * self._diag
        self._line_src.SetPoint1(*(o + d * max(0.0, s0 - ext)))
        self._line_src.SetPoint2(*(o + d * (s0 + ext)))
        self.line_actor.VisibilityOn()
        self.render()

    @property
    def view_line(self) -> tuple[NDArray, NDArray] | None:
        return self._line

    def clear_view_line(self) -> None:
        self._line = None
        self.line_actor.VisibilityOff()

    def eventFilter(self, obj: QtCore.QObject, ev: QtCore.QEvent) -> bool:  # noqa: N802 - Qt API
        if obj is self.plotter and ev.type() in (
            QtCore.QEvent.MouseButtonPress,
            QtCore.QEvent.MouseButtonRelease,
        ):
            if ev.button() == QtCore.Qt.LeftButton:
                if ev.type() == QtCore.QEvent.MouseButtonPress:
                    self._press = (ev.x(), ev.y())
                    self._drag_since_press = False
                else:
                    self._released(ev.x(), ev.y())
        return False

    def qt_to_display(self, x: float, y: float) -> tuple[float, float]:
        """Qt widget pixel (origin top-left, logical) -> VTK display pixel (bottom-left, device)."""
        scale = self.plotter.devicePixelRatioF()
        return x * scale, (self.plotter.height() - y - 1) * scale

    def _released(self, x: int, y: int) -> None:
        if self._press is None:
            return
        x0, y0 = self._press
        self._press = None
        if self._drag_since_press or abs(x - x0) > CLICK_SLOP_PX or abs(y - y0) > CLICK_SLOP_PX:
            return
        try:
            self.handle_click(*self.qt_to_display(x, y))
        except Exception as exc:  # an event filter must not raise: route to the excepthook
            import sys

            sys.excepthook(type(exc), exc, exc.__traceback__)

    # ------------------------------------------------------------------ dragging
    @property
    def dragging(self) -> bool:
        return self._dragging

    def _drag_begin(self, *_args: Any) -> None:
        if self.selected < 0:
            return
        self._dragging = True
        self._drag_cancelled = False
        self._drag_since_press = True
        base = (
            self._shown_controls
            if self._shown_controls is not None
            else self.session.controls.points
        )
        self._drag_start = np.array(base, dtype=np.float64)
        if self.mode != "deform":
            self.session.begin_drag()

    def _drag_move(self, *_args: Any) -> None:
        if not self._dragging or self._drag_cancelled:
            return
        self.drag_to(np.array(self.handle.GetCenter()))

    def drag_to(self, xyz: NDArray) -> None:
        """Move the selected point to ``xyz`` as part of the current drag (the widget calls this)."""
        i = self.selected
        if i < 0:
            return
        xyz = np.asarray(xyz, dtype=np.float64)
        if self.mode == "deform":
            self.session.set_pose([i], xyz.reshape(1, 3))  # its "pose" event redraws the organ
        else:
            self.session.move_control(i, xyz)

    def show_pose(self) -> None:
        """Deform the organ by the session's pose (deform mode: live while dragging)."""
        s = self.session
        if s.weights_ready:
            # While the handle moves, the proxy follows; the drag's end restores full detail.
            self.show_deformed(s.pose, live=self.live or self._dragging)
        else:
            self.message.emit("Weights are still computing: the organ follows once they are ready.")
        self.update_controls(s.pose)

    def _drag_end(self, *_args: Any) -> None:
        if not self._dragging:
            return
        self._dragging = False
        self._catch_up()
        if self._drag_cancelled:
            self._drag_cancelled = False
            return
        if self.mode != "deform":
            self.session.end_drag(commit=True)

    def _catch_up(self) -> None:
        """After a drag drawn with the proxy: full detail once the events in hand are done."""
        if self._stale_controls is not None and not self.live and not self._full_pending:
            self._full_pending = True
            QtCore.QTimer.singleShot(0, self.full_detail)

    def begin_drag(self) -> None:
        """Start a drag of the selected point as the widget's press does (for scripted use)."""
        self._drag_begin()

    def end_drag(self) -> None:
        """Finish a drag as the widget's release does."""
        self._drag_end()

    def cancel_drag(self) -> bool:
        """Esc: undo the drag in progress (the point goes back); True if there was one."""
        if not self._dragging:
            return False
        self._drag_cancelled = True
        self._dragging = False
        if self.mode == "deform":
            self.session.set_pose(list(range(len(self._drag_start))), self._drag_start)
        else:
            self.session.end_drag(commit=False)
        if self.selected >= 0 and self._drag_start is not None:
            self.handle.SetCenter(*self._drag_start[self.selected])
        self.message.emit("Move cancelled.")
        self.render()
        return True

    def reset_pose(self) -> None:
        """Drop the hand-made pose: the organ goes back to its rest shape."""
        if self.session.has_mesh:
            self.session.reset_pose()

    def close(self) -> bool:  # noqa: D102 - pyvistaqt interactors must be closed explicitly
        # Detach the handle first: a vtkSphereWidget collected after its interactor is gone
        # removes its observers from freed memory.
        self.handle.Off()
        self.handle.RemoveAllObservers()
        self.handle.SetInteractor(None)
        self.plotter.removeEventFilter(self)
        self.picker.RemoveAllLocators()
        self.plotter.close()
        return super().close()
