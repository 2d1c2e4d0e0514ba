"""The one look of the organ scene, shared by the window's view and the video recorder.

Colours (RGB 0..1), the organ's material, the lighting, the background, the camera presets (LPS)
and the placement of the labels, the time and the heat map's colour bar. Change a look here and
the window and the recorded videos change together.

Directions are LPS (x = patient's left, y = posterior, z = superior). An anterior view looks from
the front, i.e. the camera sits on the -y side looking towards +y with +z up, which puts the
patient's left on the right of the picture, as a clinician expects.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

# ---------------------------------------------------------------------- colours
#: Soft-tissue red of the organ surface.
ORGAN_COLOR = (0.83, 0.40, 0.38)
#: Colours of the organs of a multi-organ mesh without colours of their own (a label map's
#: segments usually carry theirs): tissue-like and far apart, the first one the organ colour.
ORGAN_PALETTE = (
    ORGAN_COLOR,
    (0.93, 0.78, 0.45),
    (0.45, 0.62, 0.85),
    (0.56, 0.78, 0.52),
    (0.80, 0.55, 0.80),
    (0.95, 0.60, 0.35),
    (0.55, 0.80, 0.80),
    (0.75, 0.70, 0.60),
)
#: Free control points (spheres with their labels).
FREE_COLOR = (1.00, 0.62, 0.10)
#: Hull control points (cubes joined by the hull box, when shown).
HULL_COLOR = (0.62, 0.65, 0.70)
#: The hull box's edges: the hull colour dimmed towards the background, opaque (a translucent
#: prop costs every frame a translucent render pass under software GL).
HULL_BOX_COLOR = (0.40, 0.43, 0.48)
#: The selected point's draggable handle, and its colour while dragged.
HANDLE_COLOR = (0.20, 0.80, 1.00)
HANDLE_ACTIVE_COLOR = (1.0, 1.0, 1.0)
#: The view line of the view-line placement mode, and its width in pixels.
LINE_COLOR = (1.00, 0.95, 0.20)
LINE_WIDTH_PX = 3
#: Rest-pose ghost colour and opacity.
GHOST_COLOR = (0.85, 0.88, 0.92)
GHOST_OPACITY = 0.18
#: Background gradient, bottom then top.
BACKGROUND = ((0.06, 0.07, 0.09), (0.22, 0.25, 0.30))
#: Colour of text drawn into the scene (labels, time, the colour bar).
TEXT_COLOR = (1.0, 1.0, 1.0)

# ---------------------------------------------------------------------- heat map
#: Colormap and title of the displacement heat map.
HEAT_CMAP = "coolwarm"
HEAT_TITLE = "displacement (mm)"
#: The colour bar: horizontal along the bottom (the organ sits in the middle, and the title
#: has room even in small frames); positions and sizes are fractions of the view.
HEAT_BAR = dict(
    position=(0.3, 0.02),
    size=(0.4, 0.12),
    labels=3,
    fmt="%.1f",
    title_font_px=14,
    label_font_px=12,
)

# ---------------------------------------------------------------------- surface and light
#: The organ's material (Gouraud shading over per-frame vertex normals).
ORGAN_MATERIAL = dict(ambient=0.12, diffuse=0.85, specular=0.30, specular_power=22.0)
#: The control glyphs' material.
GLYPH_MATERIAL = dict(ambient=0.15, diffuse=0.85, specular=0.40, specular_power=20.0)
#: pyvista's light kit (key, fill, two back lights and a head light; its default plotter
#: lighting), or "three lights": both the window's and the recorder's plotter get it
#: explicitly. Under software GL each light costs per pixel: the kit's five take ~11 ms more
#: CPU per 1000x720 frame than one head light (measured under llvmpipe).
LIGHTING = "light kit"
#: Glyph sizes as fractions of the organ's bounding-box diagonal.
FREE_RADIUS_FRAC = 0.012
HULL_SIZE_FRAC = 0.02
HANDLE_RADIUS_FRAC = 0.02
#: Sphere glyph resolution (theta, phi).
SPHERE_RESOLUTION = (16, 12)

# ---------------------------------------------------------------------- text placement
#: Control-point labels: drawn at their point, the text's lower-left corner there (so the
#: label sits up and to the right of its sphere), bold with a shadow over any background.
LABEL_FONT_PX = 13
LABEL_JUSTIFICATION = "left"
LABEL_VERTICAL = "bottom"
#: The recorder's burned-in time: in the upper-left corner (fractions of the view from its
#: lower-left), its font height a fraction of the frame's height (readable at any size).
TIME_POSITION = (0.01, 0.98)
TIME_FONT_FRACTION = 0.035
MIN_FONT_PX = 8


def time_font_px(frame_height: int) -> int:
    """Font size in pixels of the burned-in time in a frame ``frame_height`` pixels high."""
    return max(MIN_FONT_PX, round(TIME_FONT_FRACTION * frame_height))


# ---------------------------------------------------------------------- camera
#: name -> (direction from the organ centre to the camera, view up), LPS: L=+x, P=+y, S=+z.
CAMERA_PRESETS: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]] = {
    "anterior": ((0.0, -1.0, 0.0), (0.0, 0.0, 1.0)),
    "posterior": ((0.0, 1.0, 0.0), (0.0, 0.0, 1.0)),
    "left": ((1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
    "right": ((-1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
    # Axial views keep anterior at the top of the picture.
    "superior": ((0.0, 0.0, 1.0), (0.0, -1.0, 0.0)),
    "inferior": ((0.0, 0.0, -1.0), (0.0, -1.0, 0.0)),
}
#: Camera view angle (degrees) and the margin around the organ's silhouette (room for the
#: motion, which usually stays within a few tenths of the organ's size).
VIEW_ANGLE_DEG = 30.0
FIT_MARGIN = 1.3


def organ_point_colors(organs: Sequence[Any], n_points: int) -> NDArray[np.uint8] | None:
    """(N, 3) uint8 colour of every vertex of a multi-organ mesh (each organ its own colour:
    the segment's from its file, else the palette's), or None for a one-organ mesh.

    Parameters
    ----------
    organs : sequence of medideform.io.labelmaps.Organ
        Their vertex ranges and colours (``color`` None: the palette's).
    n_points : int
    """
    if len(organs) < 2:
        return None
    rgb = np.zeros((n_points, 3), dtype=np.uint8)
    for k, organ in enumerate(organs):
        color = organ.color or ORGAN_PALETTE[k % len(ORGAN_PALETTE)]
        rgb[organ.vertex_start : organ.vertex_stop] = np.round(np.clip(color, 0, 1) * 255)
    return rgb


def fit_camera(
    name: str, points: NDArray[np.float64], aspect: float
) -> dict[str, list[float] | float]:
    """The camera of preset ``name`` that frames ``points`` with :data:`FIT_MARGIN`.

    Parameters
    ----------
    name : str
        A key of :data:`CAMERA_PRESETS`.
    points : (N, 3) float64
        What must be in the picture (the rest organ and the shown control points).
    aspect : float
        Width over height of the view.

    Returns
    -------
    dict
        ``position``, ``focal_point``, ``view_up`` (LPS mm), ``view_angle`` (degrees) and
        ``parallel_scale`` (mm, for a parallel projection): the form sessions store.
    """
    direction, up = (np.asarray(v, dtype=np.float64) for v in CAMERA_PRESETS[name])
    right = np.cross(-direction, up)
    box_centre = 0.5 * (points.min(axis=0) + points.max(axis=0))
    rel = points - box_centre
    u, v, d = rel @ right, rel @ up, rel @ direction
    # Centre on the organ as seen from this side, not on its 3D box.
    centre = box_centre + 0.5 * (u.max() + u.min()) * right + 0.5 * (v.max() + v.min()) * up
    half_w = FIT_MARGIN * 0.5 * float(np.ptp(u)) or 1.0
    half_h = FIT_MARGIN * 0.5 * float(np.ptp(v)) or 1.0
    tan_v = np.tan(np.radians(VIEW_ANGLE_DEG / 2))
    tan_h = tan_v * aspect
    # The nearest part of the organ is d.max() closer to the camera than the focal plane.
    dist = max(half_w / tan_h, half_h / tan_v) + float(d.max())
    return {
        "position": list(centre + direction * dist),
        "focal_point": list(centre),
        "view_up": list(up),
        "view_angle": VIEW_ANGLE_DEG,
        "parallel_scale": max(half_h, half_w / aspect),
    }
