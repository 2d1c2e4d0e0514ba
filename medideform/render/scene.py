"""An off-screen pyvista scene of one organ, updated in place frame after frame.

One plotter and one mesh actor serve a whole animation: each frame writes new vertex positions
and freshly computed vertex normals into the same VTK arrays (stale normals would shade the rest
pose), so there is no per-frame actor churn. The camera is fitted once to the rest mesh and kept
fixed, so the motion is visible rather than normalised away.

Directions are LPS (x = patient's left, y = posterior, z = superior). An anterior view looks from
the front, i.e. the camera sits on the -y side looking towards +y with +z up, which puts the
patient's left on the right of the picture, as a clinician expects.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

# Re-exported: the viewport and older callers import them from here.
from medideform.core.normals import NormalsMaker, vertex_normals  # noqa: F401

#: Soft-tissue red of the organ surface (RGB 0..1).
ORGAN_COLOR = (0.83, 0.40, 0.38)
#: Colours of the organs of a multi-organ mesh without colours of their own (a label map's
#: segments usually carry theirs): tissue-like and far apart, the first one the organ colour.
ORGAN_PALETTE = (
    (0.83, 0.40, 0.38),
    (0.93, 0.78, 0.45),
    (0.45, 0.62, 0.85),
    (0.56, 0.78, 0.52),
    (0.80, 0.55, 0.80),
    (0.95, 0.60, 0.35),
    (0.55, 0.80, 0.80),
    (0.75, 0.70, 0.60),
)


def organ_point_colors(organs, n_points: int) -> NDArray[np.uint8] | None:
    """(N, 3) uint8 colour of every vertex of a multi-organ mesh (each organ its own colour:
    the segment's from its file, else the palette's), or None for a one-organ mesh."""
    if len(organs) < 2:
        return None
    rgb = np.zeros((n_points, 3), dtype=np.uint8)
    for k, organ in enumerate(organs):
        color = getattr(organ, "color", None) or ORGAN_PALETTE[k % len(ORGAN_PALETTE)]
        rgb[organ.vertex_start : organ.vertex_stop] = np.round(np.clip(color, 0, 1) * 255)
    return rgb


#: Free control points.
CONTROL_COLOR = (1.0, 0.85, 0.25)
#: Hull control points (when shown).
HULL_COLOR = (0.55, 0.75, 0.95)
#: Background gradient, bottom then top.
BACKGROUND = ((0.07, 0.08, 0.10), (0.27, 0.30, 0.36))
#: Rest-pose ghost colour and opacity.
GHOST_COLOR = (0.85, 0.88, 0.92)
GHOST_OPACITY = 0.18
#: Colormap and title of the displacement heat map.
HEAT_CMAP = "coolwarm"
HEAT_TITLE = "displacement (mm)"
#: Camera view angle (degrees) and the margin around the rest mesh's silhouette (room for the
#: motion, which usually stays within a few tenths of the organ's size).
VIEW_ANGLE_DEG = 30.0
FIT_MARGIN = 1.3
#: Control-point glyph radius as a fraction of the mesh's bounding-box diagonal.
CONTROL_RADIUS_FRACTION = 0.012
#: Smallest and largest frame side in pixels.
MIN_SIZE, MAX_SIZE = 16, 8192

#: Camera presets: (direction from the focal point to the camera, view-up), in LPS.
CAMERA_PRESETS: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]] = {
    "anterior": ((0.0, -1.0, 0.0), (0.0, 0.0, 1.0)),
    "posterior": ((0.0, 1.0, 0.0), (0.0, 0.0, 1.0)),
    "left": ((1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
    "right": ((-1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
    # Axial views keep anterior at the top of the picture.
    "superior": ((0.0, 0.0, 1.0), (0.0, -1.0, 0.0)),
    "inferior": ((0.0, 0.0, -1.0), (0.0, -1.0, 0.0)),
}


@dataclass
class SceneOptions:
    """How a recording looks.

    Attributes
    ----------
    size : (width, height) pixels, both even.
    heatmap : colour the surface by displacement from rest (mm), with a scalar bar.
    heat_max : top of the heat map's colour range in mm (``None``: fitted by the recorder).
    ghost : show the rest pose as a translucent surface.
    show_hull : show the 8 hull points (hidden by default: they sit far outside the organ).
    show_controls : show the free control points.
    camera : a preset name from ``CAMERA_PRESETS`` or a dict with position / focal_point /
        view_up (as the GUI stores it).
    parallel : parallel projection instead of perspective.
    show_time : write the time of each frame in a corner (the motion's time, in seconds).
    speed : playback speed of the recording; other than 1 it is written beside the time, so
        a label that runs ahead of or behind the video clock says why.
    multi_samples : MSAA samples for smoother edges; 0 by default because software OpenGL
        (headless machines) renders about 3x slower with 4 samples.
    """

    size: tuple[int, int] = (1280, 720)
    heatmap: bool = False
    heat_max: float | None = None
    ghost: bool = False
    show_hull: bool = False
    show_controls: bool = True
    camera: str | dict | None = "anterior"
    parallel: bool = False
    show_time: bool = True
    speed: float = 1.0
    multi_samples: int = 0
    color: tuple[float, float, float] = ORGAN_COLOR
    background: tuple = field(default=BACKGROUND)


def check_size(size: Sequence[int]) -> tuple[int, int]:
    """Validate a frame size: two even integers in range; returns ``(w, h)``."""
    from medideform.errors import MedideformError

    try:
        w, h = (int(v) for v in size)
    except (TypeError, ValueError):
        raise MedideformError(f"frame size must be WIDTHxHEIGHT, got {size!r}") from None
    for v in (w, h):
        if not MIN_SIZE <= v <= MAX_SIZE or v % 2:
            raise MedideformError(
                f"frame size {w}x{h} not allowed: width and height must be even numbers "
                f"from {MIN_SIZE} to {MAX_SIZE} (e.g. 1280x720)"
            )
    return w, h


def time_label(t: float, speed: float = 1.0) -> str:
    """The burned-in time: ``t = 1.25 s``, plus ``(2x speed)`` when not played in real time."""
    text = f"t = {t:.2f} s"
    return text if speed == 1 else f"{text} ({speed:g}x speed)"


def _vtk_faces(faces: NDArray[np.int64]) -> NDArray[np.int64]:
    return np.hstack([np.full((len(faces), 1), 3, dtype=np.int64), faces]).reshape(-1)


class OffscreenScene:
    """An off-screen render of one organ mesh that is updated in place.

    Parameters
    ----------
    rest_points : (N, 3) float
        Rest vertices: fit the camera and draw the ghost.
    faces : (M, 3) int
    options : SceneOptions, optional
    controls : (n, 3) float, optional
        Rest control points.
    is_hull : (n,) bool, optional
    """

    def __init__(
        self,
        rest_points: ArrayLike,
        faces: ArrayLike,
        options: SceneOptions | None = None,
        controls: ArrayLike | None = None,
        is_hull: ArrayLike | None = None,
        point_colors: ArrayLike | None = None,
    ) -> None:
        if not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
            # Headless: go straight to EGL instead of letting VTK try X first and print a
            # "bad X server connection" warning on every run.
            os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
        import pyvista as pv

        self.options = opts = options or SceneOptions()
        self.size = check_size(opts.size)
        self._rest = np.array(rest_points, dtype=np.float64)
        self._faces = np.asarray(faces, dtype=np.int64)
        diag = float(np.linalg.norm(np.ptp(self._rest, axis=0))) or 1.0
        self._diag = diag

        self.plotter = pl = pv.Plotter(
            off_screen=True, window_size=list(self.size), lighting="light kit"
        )
        bottom, top = opts.background
        pl.set_background(bottom, top=top)
        pl.ren_win.SetMultiSamples(int(opts.multi_samples))

        # float32 points: what the GPU gets anyway, so VTK skips a conversion per frame.
        self.mesh = pv.PolyData(self._rest.astype(np.float32), _vtk_faces(self._faces))
        self._normals = NormalsMaker(self._faces, len(self._rest))
        from vtkmodules.util.numpy_support import vtk_to_numpy

        self._points_view = vtk_to_numpy(self.mesh.GetPoints().GetData())
        self._set_normals(self._rest)
        kwargs = dict(
            smooth_shading=False, specular=0.35, specular_power=25.0, diffuse=0.85, ambient=0.12
        )
        if opts.heatmap:
            self.mesh.point_data["displacement_mm"] = np.zeros(len(self._rest), dtype=np.float32)
            self.mesh.point_data.active_scalars_name = "displacement_mm"
            heat_max = opts.heat_max if opts.heat_max and opts.heat_max > 0 else 1.0
            self.actor = pl.add_mesh(
                self.mesh,
                scalars="displacement_mm",
                cmap=HEAT_CMAP,
                clim=(0.0, heat_max),
                # Horizontal along the bottom: the organ sits in the middle, and the title has
                # room even in small frames.
                scalar_bar_args=dict(
                    title=HEAT_TITLE,
                    vertical=False,
                    position_x=0.3,
                    position_y=0.02,
                    height=0.12,
                    width=0.4,
                    fmt="%.1f",
                    color="white",
                    n_labels=3,
                    title_font_size=14,
                    label_font_size=12,
                ),
                **kwargs,
            )
        elif point_colors is not None:  # several organs, each in its colour
            self.mesh.point_data["organ_rgb"] = np.asarray(point_colors, dtype=np.uint8)
            self.actor = pl.add_mesh(self.mesh, scalars="organ_rgb", rgb=True, **kwargs)
        else:
            self.actor = pl.add_mesh(self.mesh, color=opts.color, **kwargs)
        # Gouraud over our own normals: the per-frame normals give smooth shading without
        # pyvista's smooth_shading, which would shade a private copy of the rest mesh.
        self.actor.prop.interpolation = "gouraud"

        if opts.ghost:
            ghost = pv.PolyData(self._rest.copy(), _vtk_faces(self._faces))
            pl.add_mesh(
                ghost,
                color=GHOST_COLOR,
                opacity=GHOST_OPACITY,
                smooth_shading=True,
                show_scalar_bar=False,
            )

        self._controls = None
        self._control_mask = None
        self._fit_points = self._rest
        if controls is not None:
            c = np.asarray(controls, dtype=np.float64).reshape(-1, 3)
            hull = (
                np.zeros(len(c), bool)
                if is_hull is None
                else np.asarray(is_hull, dtype=bool).reshape(-1)
            )
            mask = np.zeros(len(c), bool)
            if opts.show_controls:
                mask |= ~hull
            if opts.show_hull:
                mask |= hull
            if mask.any():
                self._control_mask = mask
                self._controls = pv.PolyData(c[mask].copy())
                colors = np.where(hull[mask][:, None], HULL_COLOR, CONTROL_COLOR)
                self._controls.point_data["rgb"] = (255 * colors).astype(np.uint8)
                radius = CONTROL_RADIUS_FRACTION * diag
                glyphs = self._controls.glyph(
                    geom=pv.Sphere(radius=radius), scale=False, orient=False
                )
                self._glyph_src_radius = radius
                self._glyph_actor = pl.add_mesh(
                    glyphs,
                    scalars="rgb",
                    rgb=True,
                    show_scalar_bar=False,
                    smooth_shading=True,
                    specular=0.4,
                )
                self._glyph_mesh = glyphs
                self._glyph_base = np.array(glyphs.points)
                # Each glyph vertex belongs to one control: index them once for fast updates.
                n_per = pv.Sphere(radius=radius).n_points
                self._glyph_owner = np.repeat(np.arange(int(mask.sum())), n_per)
                self._glyph_rest = c[mask].copy()
                # What is drawn should be in the picture: shown controls join the camera fit.
                self._fit_points = np.vstack([self._rest, self._glyph_rest])

        self._time_actor = None
        if opts.show_time:
            self._time_actor = pl.add_text(
                "", position="upper_left", font_size=11, color="white", name="time"
            )
        self.set_camera(opts.camera)
        self._rendered = False

    # ------------------------------------------------------------------ helpers
    def _set_normals(self, points: ArrayLike) -> None:
        from vtkmodules.util.numpy_support import numpy_to_vtk

        n = self._normals(points)
        pd = self.mesh.GetPointData()
        arr = pd.GetNormals()
        if arr is None or arr.GetNumberOfTuples() != len(n):
            vtk_arr = numpy_to_vtk(n, deep=True)
            vtk_arr.SetName("Normals")
            pd.SetNormals(vtk_arr)
        else:
            from vtkmodules.util.numpy_support import vtk_to_numpy

            vtk_to_numpy(arr)[:] = n
            arr.Modified()

    def set_camera(self, camera: str | dict | None) -> None:
        """Fit the camera to the rest mesh from a preset direction, or apply a stored camera."""
        cam = self.plotter.camera
        if isinstance(camera, dict):
            try:
                position = [float(v) for v in camera["position"]]
                focal = [float(v) for v in camera["focal_point"]]
                up = [float(v) for v in camera.get("view_up", camera.get("up", (0, 0, 1)))]
                if len(position) != 3 or len(focal) != 3 or len(up) != 3:
                    raise ValueError("camera vectors need 3 numbers")
            except (KeyError, TypeError, ValueError):
                # A malformed stored camera must not stop a recording: fall back to a preset.
                camera = "anterior"
            else:
                cam.position, cam.focal_point, cam.up = position, focal, up
                if "view_angle" in camera:
                    cam.view_angle = float(camera["view_angle"])
                if "parallel_scale" in camera:
                    cam.parallel_scale = float(camera["parallel_scale"])
        if not isinstance(camera, dict):
            name = camera or "anterior"
            if name not in CAMERA_PRESETS:
                from medideform.errors import MedideformError

                raise MedideformError(
                    f"unknown camera {name!r}; choose one of: {', '.join(CAMERA_PRESETS)}"
                )
            direction, up = (np.asarray(v, dtype=np.float64) for v in CAMERA_PRESETS[name])
            self._fit(direction, up)
        cam.parallel_projection = bool(self.options.parallel)
        self._fix_clipping()

    def _fit(self, direction: NDArray[np.float64], up: NDArray[np.float64]) -> None:
        """Place the camera along ``direction`` so the rest mesh, seen from there, fills the
        frame with a margin for the motion."""
        cam = self.plotter.camera
        right = np.cross(-direction, up)
        fit = self._fit_points
        box_centre = 0.5 * (fit.min(axis=0) + fit.max(axis=0))
        rel = fit - box_centre
        u, v, d = rel @ right, rel @ up, rel @ direction
        # Centre on the mesh as seen from this side, not on its 3D box.
        centre_shift = 0.5 * (u.max() + u.min()) * right + 0.5 * (v.max() + v.min()) * up
        half_w = FIT_MARGIN * 0.5 * float(np.ptp(u)) or 1.0
        half_h = FIT_MARGIN * 0.5 * float(np.ptp(v)) or 1.0
        w, h = self.size
        tan_v = np.tan(np.radians(VIEW_ANGLE_DEG / 2))
        tan_h = tan_v * w / h
        # The nearest part of the organ is d.max() closer to the camera than the focal plane.
        dist = max(half_w / tan_h, half_h / tan_v) + float(d.max())
        centre = box_centre + centre_shift
        cam.view_angle = VIEW_ANGLE_DEG
        cam.focal_point = tuple(centre)
        cam.position = tuple(centre + direction * dist)
        cam.up = tuple(up)
        cam.parallel_scale = max(half_h, half_w * h / w)

    def _fix_clipping(self) -> None:
        # Fixed generous clipping planes: the organ moves, and a per-frame reset would be
        # wasted work.
        cam = self.plotter.camera
        dist = float(np.linalg.norm(np.subtract(cam.position, cam.focal_point)))
        r = self._diag
        cam.clipping_range = (max(dist - 2.0 * r, 1e-3 * dist), dist + 2.0 * r)

    def camera_dict(self) -> dict:
        """The current camera as a plain dict (position, focal_point, view_up, view_angle)."""
        cam = self.plotter.camera
        return {
            "position": list(cam.position),
            "focal_point": list(cam.focal_point),
            "view_up": list(cam.up),
            "view_angle": float(cam.view_angle),
            "parallel_scale": float(cam.parallel_scale),
        }

    # ------------------------------------------------------------------ per frame
    def update(
        self, points: ArrayLike, controls: ArrayLike | None = None, t: float | None = None
    ) -> None:
        """Show the mesh at ``points`` (N, 3) and the controls at ``controls`` (n, 3)."""
        p = np.asarray(points, dtype=np.float64)
        if p.shape != self._rest.shape:
            raise ValueError(f"points {p.shape} do not match the mesh {self._rest.shape}")
        # Write straight into the VTK arrays and mark only them modified: marking the whole
        # polydata would make the mapper rebuild the triangle index buffer every frame.
        self._points_view[:] = p
        self.mesh.GetPoints().Modified()
        self._set_normals(p)
        if self.options.heatmap:
            d = np.linalg.norm(p - self._rest, axis=1).astype(np.float32)
            self.mesh.point_data["displacement_mm"][:] = d
            self.mesh.GetPointData().GetArray("displacement_mm").Modified()
        if controls is not None and self._controls is not None:
            c = np.asarray(controls, dtype=np.float64).reshape(-1, 3)[self._control_mask]
            offsets = (c - self._glyph_rest)[self._glyph_owner]
            self._glyph_mesh.points[:] = self._glyph_base + offsets
            self._glyph_mesh.GetPoints().Modified()
        if t is not None and self._time_actor is not None:
            self._time_actor.SetText(2, time_label(t, self.options.speed))

    def render(self) -> NDArray[np.uint8]:
        """Render and return the frame as (height, width, 3) uint8."""
        pl = self.plotter
        if not self._rendered:
            pl.show(auto_close=False)
            self._rendered = True
        pl.render()
        img = pl.screenshot(return_img=True)
        return np.ascontiguousarray(img[..., :3], dtype=np.uint8)

    def screenshot(self, path) -> None:
        """Render and save the frame as PNG."""
        import imageio.v3 as iio

        iio.imwrite(path, self.render())

    def close(self) -> None:
        """Release the render window."""
        try:
            self.plotter.close()
        except Exception:  # closing twice or at interpreter exit is harmless
            pass

    def __enter__(self) -> OffscreenScene:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @classmethod
    def from_session(cls, session, options: SceneOptions | None = None) -> OffscreenScene:
        """A scene of ``session``'s mesh and controls at rest."""
        return cls(
            session.rest_points,
            session.faces,
            options,
            controls=session.control_points,
            is_hull=session.is_hull,
            point_colors=organ_point_colors(session.organs, len(session.rest_points)),
        )
