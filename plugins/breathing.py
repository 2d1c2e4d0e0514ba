"""Breathing: the organ rides on the diaphragm, down and slightly forward at inspiration.

Displacement follows Lujan's model, ``sin^(2n)`` of the phase: quick inspiration and
expiration around a flat rest at end-expiration. The excursion scales with the organ (about
15 mm for a 200 mm liver); sources in ``docs/motions.md``.
"""

from __future__ import annotations

import math

import numpy as np

from medideform.core.constants import HULL_MARGIN
from medideform.core.hull import hull_points
from medideform.core.motion import Parameter, axis_vector, cycle_phase
from medideform.placement import stand_off

NAME = "breathing"
TITLE = "Breathing (abdominal organ)"
DESCRIPTION = (
    "Quiet breathing at 15 breaths per minute: at inspiration the free controls move caudally "
    "(and a little anteriorly) by a fraction of the organ's size, with a pause at end-expiration "
    "(Lujan's cos^2n curve). Frame 0 is end-expiration. Axes are LPS: +z superior, -y anterior."
)

_AXES = ("+x", "-x", "+y", "-y", "+z", "-z")

PARAMETERS = [
    Parameter("rate", 15.0, 6.0, 40.0, "1/min", "Breaths per minute (quiet breathing 12-20)."),
    Parameter(
        "excursion",
        0.075,
        0.0,
        0.5,
        "",
        "Craniocaudal motion at end-inspiration as a fraction of the organ's largest size "
        "(0.075 = 15 mm for a 200 mm liver).",
    ),
    Parameter(
        "anterior_ratio",
        0.25,
        0.0,
        1.0,
        "",
        "Anterior motion as a fraction of the craniocaudal motion.",
    ),
    Parameter(
        "pause",
        2,
        1,
        4,
        "",
        "Exponent n of the cos^2n curve: larger = longer rest at end-expiration.",
        kind="int",
    ),
    Parameter(
        "superior_axis", "+z", kind="choice", choices=_AXES, help="Direction toward the head."
    ),
    Parameter(
        "anterior_axis", "-y", kind="choice", choices=_AXES, help="Direction toward the front."
    ),
]

#: Controls suggested by default (farthest-point samples of the mesh).
SUGGESTED_COUNT = 12
#: Suggested controls sit this factor farther from the centroid than their vertex: just outside
#: the surface the mesh follows them more (a 212 mm ellipsoid got 9.7 of 16 mm at 1.1, 7.6 at
#: 0.9), and a control exactly on a vertex would only pin that one vertex.
SURFACE_OFFSET = 1.2
#: Least distance from the surface, as a fraction of the control's vertex distance from the
#: centroid: 1.2x the distance of one vertex can still be within 2-7 mm of another where the
#: surface folds (2-ring roughness up to 0.12 of the displacement on the real liver).
SURFACE_MARGIN = 0.2


def period(params: dict) -> float:
    """Seconds per breath."""
    return 60.0 / float(params["rate"])


def check_params(params: dict) -> None:
    """The two axes must differ (one cannot breathe forward along the head-foot axis)."""
    if params["superior_axis"].lstrip("+-") == params["anterior_axis"].lstrip("+-"):
        raise ValueError("superior_axis and anterior_axis must be different axes")


def inspiration(phase: float, pause: int = 2) -> float:
    """Depth of inspiration in [0, 1] at a fraction ``phase`` of the breath (0 = end-expiration).

    Lujan's ``z0 - b cos^(2n)(pi t / T - phi)`` with the phase shifted so that the flat part,
    end-expiration, is at 0: ``sin^(2n)(pi phase)``.
    """
    return math.sin(math.pi * phase) ** (2 * pause)


def organ_size(rest_controls: np.ndarray, is_hull: np.ndarray) -> float:
    """Largest size of the organ, estimated from the controls alone.

    The default hull encloses the mesh's bounding box enlarged by ``HULL_MARGIN`` on each side,
    so the hull's extent gives the organ's; without hull points, the free controls' extent.
    """
    pts = rest_controls[is_hull] if is_hull.sum() >= 2 else rest_controls
    extent = float(np.ptp(pts, axis=0).max()) if len(pts) else 0.0
    return extent / (1 + 2 * HULL_MARGIN) if is_hull.sum() >= 2 else extent


def positions(rest_controls: np.ndarray, is_hull: np.ndarray, t: float, params: dict) -> np.ndarray:
    """Free controls shifted caudally and anteriorly by the breathing curve.

    Parameters
    ----------
    rest_controls : (n, 3) float64
    is_hull : (n,) bool
    t : float, seconds
    params : dict (validated)

    Returns
    -------
    (n, 3) float64
    """
    out = rest_controls.copy()
    depth = inspiration(cycle_phase(t, period(params)), int(params["pause"]))
    shift = (
        float(params["excursion"])
        * organ_size(rest_controls, is_hull)
        * (
            -axis_vector(params["superior_axis"])
            + float(params["anterior_ratio"]) * axis_vector(params["anterior_axis"])
        )
    )
    out[~is_hull] += depth * shift
    return out


def suggest_controls(mesh_points: np.ndarray) -> np.ndarray:
    """Controls spread over the organ, just outside its surface (farthest-point sampling).

    Parameters
    ----------
    mesh_points : (N, 3) float64

    Returns
    -------
    (k, 3) float64, k <= SUGGESTED_COUNT
    """
    pts = mesh_points
    # Start from the vertex farthest from the centroid: deterministic and order-independent.
    chosen = [int(np.argmax(np.linalg.norm(pts - pts.mean(axis=0), axis=1)))]
    dist = np.linalg.norm(pts - pts[chosen[0]], axis=1)
    for _ in range(min(SUGGESTED_COUNT, len(pts)) - 1):
        chosen.append(int(np.argmax(dist)))
        dist = np.minimum(dist, np.linalg.norm(pts - pts[chosen[-1]], axis=1))
    centre = pts.mean(axis=0)
    start = centre + SURFACE_OFFSET * (pts[chosen] - centre)
    margin = SURFACE_MARGIN * np.linalg.norm(pts[chosen] - centre, axis=1)
    hull = hull_points(pts)
    placed, clear = stand_off(start, centre, pts, margin, box=(hull.min(axis=0), hull.max(axis=0)))
    # A control the hull's box keeps too close to the surface would pull a dent: leave it out.
    return placed[clear]
