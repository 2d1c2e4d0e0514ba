"""The control points' glyphs: free points as spheres with their labels, hull points as cubes
joined by the hull box; colours, sizes and label placement from :mod:`medideform.render.style`.
"""

from __future__ import annotations

import numpy as np
import pyvista as pv
import vtkmodules.vtkRenderingFreeType  # noqa: F401 - text rendering's factories
import vtkmodules.vtkRenderingOpenGL2  # noqa: F401 - the OpenGL mappers' factories
from numpy.typing import ArrayLike, NDArray
from vtkmodules.vtkCommonCore import vtkStringArray
from vtkmodules.vtkCommonExecutionModel import vtkAlgorithm
from vtkmodules.vtkFiltersSources import vtkCubeSource, vtkSphereSource
from vtkmodules.vtkRenderingCore import (
    vtkActor,
    vtkActor2D,
    vtkGlyph3DMapper,
    vtkPolyDataMapper,
    vtkProperty,
    vtkRenderer,
)
from vtkmodules.vtkRenderingLabel import vtkLabeledDataMapper

from medideform.render import style

#: Hull points are in binary corner order (bit 0 = x, 1 = y, 2 = z): edges join corners one bit
#: apart.
HULL_EDGES = [(a, a | (1 << b)) for a in range(8) for b in range(3) if not a & (1 << b)]


def material(prop: vtkProperty, values: dict[str, float]) -> None:
    """Apply a style material (ambient, diffuse, specular, specular_power), Gouraud shaded."""
    prop.SetAmbient(values["ambient"])
    prop.SetDiffuse(values["diffuse"])
    prop.SetSpecular(values["specular"])
    prop.SetSpecularPower(values["specular_power"])
    prop.SetInterpolationToGouraud()


class ControlGlyphs:
    """The control points drawn on ``renderer``: empty until :meth:`set_controls`."""

    def __init__(self, renderer: vtkRenderer) -> None:
        self.renderer = renderer
        self._free_pd = pv.PolyData()
        self._hull_pd = pv.PolyData()
        self._sphere_src = vtkSphereSource()
        self._sphere_src.SetThetaResolution(style.SPHERE_RESOLUTION[0])
        self._sphere_src.SetPhiResolution(style.SPHERE_RESOLUTION[1])
        self._cube_src = vtkCubeSource()
        self.free_actor = self._glyph_actor(self._free_pd, self._sphere_src, style.FREE_COLOR)
        self.hull_actor = self._glyph_actor(self._hull_pd, self._cube_src, style.HULL_COLOR)
        self._box_pd = pv.PolyData()
        mapper = vtkPolyDataMapper()
        mapper.SetInputData(self._box_pd)
        self.box_actor = vtkActor()
        self.box_actor.SetMapper(mapper)
        self.box_actor.GetProperty().SetColor(*style.HULL_BOX_COLOR)
        self.box_actor.PickableOff()
        self.renderer.AddActor(self.box_actor)
        self._labels = vtkLabeledDataMapper()
        self._labels.SetInputData(self._free_pd)
        self._labels.SetLabelModeToLabelFieldData()
        self._labels.SetFieldDataName("labels")
        tp = self._labels.GetLabelTextProperty()
        tp.SetColor(*style.TEXT_COLOR)
        tp.SetFontSize(style.LABEL_FONT_PX)
        tp.SetBold(True)
        tp.ShadowOn()
        {"left": tp.SetJustificationToLeft, "right": tp.SetJustificationToRight}[
            style.LABEL_JUSTIFICATION
        ]()
        {"bottom": tp.SetVerticalJustificationToBottom, "top": tp.SetVerticalJustificationToTop}[
            style.LABEL_VERTICAL
        ]()
        self.label_actor = vtkActor2D()
        self.label_actor.SetMapper(self._labels)
        self.renderer.AddActor(self.label_actor)
        self._key: tuple | None = None
        self.points: NDArray[np.float64] | None = None
        self._visible = np.zeros(0, dtype=bool)

    def set_size(self, diag: float) -> None:
        """Glyph sizes for an organ whose bounding box has diagonal ``diag`` (mm)."""
        self._sphere_src.SetRadius(style.FREE_RADIUS_FRAC * diag)
        h = style.HULL_SIZE_FRAC * diag
        self._cube_src.SetXLength(h)
        self._cube_src.SetYLength(h)
        self._cube_src.SetZLength(h)
        self._key = None

    def visible_points(self) -> NDArray[np.float64]:
        """(k, 3) the control points shown now."""
        if self.points is None:
            return np.zeros((0, 3))
        return self.points[self._visible]

    def _glyph_actor(self, pd: pv.PolyData, src: vtkAlgorithm, color: tuple) -> vtkActor:
        mapper = vtkGlyph3DMapper()
        mapper.SetInputData(pd)
        mapper.SetSourceConnection(src.GetOutputPort())
        mapper.ScalingOff()
        mapper.OrientOff()
        actor = vtkActor()
        actor.SetMapper(mapper)
        actor.GetProperty().SetColor(*color)
        material(actor.GetProperty(), style.GLYPH_MATERIAL)
        actor.PickableOff()
        self.renderer.AddActor(actor)
        return actor

    def set_controls(
        self,
        points: ArrayLike,
        is_hull: ArrayLike,
        labels: list[str] | None = None,
        *,
        show_hull: bool = True,
        show_free: bool = True,
    ) -> None:
        """Draw the control points at ``points`` (n, 3); hull ones when ``show_hull``, free ones
        (with ``labels``) when ``show_free``. Same count and kinds as before: moved in place."""
        pts = np.array(points, dtype=np.float64).reshape(-1, 3)
        hull = np.asarray(is_hull, dtype=bool).reshape(-1)
        same = self.points is not None and np.array_equal(pts, self.points)
        self.points = pts
        self._visible = (~hull & show_free) | (hull & show_hull)
        key = (hull.tobytes(), tuple(labels or ()))
        if key == self._key and same:
            pass  # nothing moved: no upload (glyph and label mappers redo work on Modified)
        elif key == self._key:
            # Only the positions moved (a frame of the motion): write them in place.
            self._free_pd.points[:] = pts[~hull]
            self._free_pd.GetPoints().Modified()
            if hull.any():
                self._hull_pd.points[:] = pts[hull]
                self._hull_pd.GetPoints().Modified()
                if len(self._box_pd.points) == 8:
                    self._box_pd.points[:] = pts[hull]
                    self._box_pd.GetPoints().Modified()
        else:
            self._key = key
            self._rebuild_controls(pts, hull, labels)
        free = bool(show_free and (~hull).any())
        self.free_actor.SetVisibility(free)
        self.label_actor.SetVisibility(free and labels is not None)
        for a in (self.hull_actor, self.box_actor):
            a.SetVisibility(bool(show_hull and hull.any()))

    def _rebuild_controls(self, pts: NDArray, hull: NDArray, labels: list[str] | None) -> None:
        free_pd = pv.PolyData(pts[~hull].copy()) if (~hull).any() else pv.PolyData()
        if labels is not None:
            arr = vtkStringArray()
            arr.SetName("labels")
            for lab, h in zip(labels, hull, strict=True):
                if not h:
                    arr.InsertNextValue(str(lab))
            free_pd.GetPointData().AddArray(arr)
        self._free_pd.ShallowCopy(free_pd)
        self._hull_pd.ShallowCopy(pv.PolyData(pts[hull].copy()) if hull.any() else pv.PolyData())
        if hull.sum() == 8:
            box = pv.PolyData(pts[hull].copy())
            box.lines = np.array([[2, a, b] for a, b in HULL_EDGES]).ravel()
            self._box_pd.ShallowCopy(box)
        else:
            self._box_pd.ShallowCopy(pv.PolyData())
