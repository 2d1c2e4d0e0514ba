"""An off-screen organ scene for videos, updated in place frame after frame.

One plotter and one :class:`~medideform.render.organ_scene.OrganScene` (the window's scene
builder, so a video looks like the window) serve a whole animation: each frame writes new vertex
positions and normals into the same VTK arrays, no per-frame actor churn. The camera is fitted
once to the rest mesh and kept fixed, so the motion is visible rather than normalised away.
Directions are LPS; the presets and every colour are in :mod:`medideform.render.style`.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

# Re-exported: older callers import them from here.
from medideform.core.normals import NormalsMaker, vertex_normals  # noqa: F401
from medideform.limits import DEFAULT_FRAME_SIZE, MAX_FRAME_SIDE, MIN_FRAME_SIDE
from medideform.render.style import (  # noqa: F401
    BACKGROUND,
    CAMERA_PRESETS,
    FIT_MARGIN,
    FREE_COLOR,
    GHOST_COLOR,
    GHOST_OPACITY,
    HEAT_CMAP,
    HEAT_TITLE,
    HULL_COLOR,
    ORGAN_COLOR,
    ORGAN_PALETTE,
    VIEW_ANGLE_DEG,
    organ_point_colors,
)

#: Smallest and largest frame side in pixels.
MIN_SIZE, MAX_SIZE = MIN_FRAME_SIDE, MAX_FRAME_SIDE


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

    size: tuple[int, int] = DEFAULT_FRAME_SIZE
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
    labels : list of str, optional
        The controls' labels (drawn beside the free points, as in the window).
    point_colors : (N, 3) uint8, optional
        Each vertex's colour (a multi-organ mesh).
    """

    def __init__(
        self,
        rest_points: ArrayLike,
        faces: ArrayLike,
        options: SceneOptions | None = None,
        controls: ArrayLike | None = None,
        is_hull: ArrayLike | None = None,
        point_colors: ArrayLike | None = None,
        labels: Sequence[str] | None = None,
    ) -> None:
        if not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
            # Headless: go straight to EGL instead of letting VTK try X first and print a
            # "bad X server connection" warning on every run.
            os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
        import pyvista as pv

        from medideform.render.organ_scene import OrganScene

        self.options = opts = options or SceneOptions()
        self.size = check_size(opts.size)
        self._rest = np.array(rest_points, dtype=np.float64)
        self.plotter = pl = pv.Plotter(off_screen=True, window_size=list(self.size))
        pl.ren_win.SetMultiSamples(int(opts.multi_samples))
        self.scene = sc = OrganScene(pl)
        sc.set_mesh(self._rest, faces, point_colors)
        self.mesh = sc.mesh
        if opts.heatmap:
            sc.set_heat_max(opts.heat_max if opts.heat_max and opts.heat_max > 0 else 1.0)
            sc.set_heatmap(True)
        sc.set_ghost(opts.ghost)

        self._controls: tuple[NDArray[np.bool_], list[str] | None] | None = None
        if controls is not None:
            c = np.asarray(controls, dtype=np.float64).reshape(-1, 3)
            hull = np.zeros(len(c), bool) if is_hull is None else np.asarray(is_hull, bool)
            names = None if labels is None else [str(v) for v in labels]
            self._controls = (hull, names)
            self._show_controls(c)  # what is drawn joins the camera fit
        if opts.show_time:
            sc.set_time_text("", self.size[1])
        self.set_camera(opts.camera)
        self._rendered = False

    def _show_controls(self, points: NDArray[np.float64]) -> None:
        hull, names = self._controls
        opts = self.options
        self.scene.set_controls(
            points, hull, names, show_hull=opts.show_hull, show_free=opts.show_controls
        )

    def set_camera(self, camera: str | dict | None) -> None:
        """Fit the camera to the rest mesh from a preset direction, or apply a stored camera."""
        if isinstance(camera, dict):
            try:
                self.scene.set_camera_state(camera)
            except (KeyError, TypeError, ValueError):
                # A malformed stored camera must not stop a recording: fall back to a preset.
                camera = "anterior"
        if not isinstance(camera, dict):
            name = camera or "anterior"
            if name not in CAMERA_PRESETS:
                from medideform.errors import MedideformError

                raise MedideformError(
                    f"unknown camera {name!r}; choose one of: {', '.join(CAMERA_PRESETS)}"
                )
            w, h = self.size
            self.scene.camera_preset(name, self.scene.fit_points(), w / h)
        cam = self.plotter.camera
        cam.parallel_projection = bool(self.options.parallel)
        # Fixed generous clipping planes: the organ moves, and a per-frame reset would be
        # wasted work.
        dist = float(np.linalg.norm(np.subtract(cam.position, cam.focal_point)))
        r = self.scene.diag
        cam.clipping_range = (max(dist - 2.0 * r, 1e-3 * dist), dist + 2.0 * r)

    def camera_dict(self) -> dict:
        """The current camera as a plain dict (position, focal_point, view_up, view_angle)."""
        return self.scene.camera_state()

    # ------------------------------------------------------------------ per frame
    def update(
        self, points: ArrayLike, controls: ArrayLike | None = None, t: float | None = None
    ) -> None:
        """Show the mesh at ``points`` (N, 3) and the controls at ``controls`` (n, 3)."""
        p = np.asarray(points, dtype=np.float64)
        if p.shape != self._rest.shape:
            raise ValueError(f"points {p.shape} do not match the mesh {self._rest.shape}")
        self.scene.show_points(p)
        if controls is not None and self._controls is not None:
            self._show_controls(np.asarray(controls, dtype=np.float64).reshape(-1, 3))
        if t is not None and self.options.show_time:
            self.scene.set_time_text(time_label(t, self.options.speed), self.size[1])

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
            labels=session.controls.labels,
            point_colors=organ_point_colors(session.organs, len(session.rest_points)),
        )
