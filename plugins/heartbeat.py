"""Heartbeat: the left ventricle's cycle of ejection, relaxation, filling and the atrial kick.

The control points contract radially toward the long axis, the base descends toward a nearly
still apex, and the ventricle twists (apex against base). The timing follows the Wiggers
diagram; the numbers and their sources are in ``docs/motions.md``.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.special import betainc

from medideform.core.hull import hull_points
from medideform.core.motion import (
    Parameter,
    axis_vector,
    cycle_phase,
    principal_frame,
    rotate_about,
)
from medideform.placement import stand_off

NAME = "heartbeat"
TITLE = "Heartbeat (left ventricle)"
DESCRIPTION = (
    "A left-ventricular cycle: isovolumic contraction, rapid and slow ejection (systole about a "
    "third of the cycle at 72 bpm), isovolumic relaxation, rapid filling, diastasis and the atrial "
    "kick. The controls shorten from base to apex, contract toward the long axis and twist; by "
    "default the contraction is solved so that the mesh ejects the ejection fraction asked. "
    "Frame 0 is end-diastole."
)

#: The ejection fraction asked and whether the mesh or the controls must eject it: the program
#: solves the controls' value for a mesh basis and calls positions() with it (the contract's
#: EJECTION hook, plugins/README.md).
EJECTION = ("ejection_fraction", "ejection_basis")

PARAMETERS = [
    Parameter("rate", 72.0, 30.0, 200.0, "bpm", "Heart rate."),
    Parameter(
        "ejection_fraction",
        0.6,
        0.0,
        0.9,
        "",
        "Fraction of the end-diastolic volume ejected at end-systole (normal 0.52-0.72): by "
        "the mesh (ejection_basis mesh) or by the control points' configuration (controls).",
    ),
    Parameter(
        "ejection_basis",
        "mesh",
        kind="choice",
        choices=("mesh", "controls"),
        help="mesh: medideform solves the controls' contraction so that the mesh ejects "
        "ejection_fraction (a mesh without a volume falls back to the controls); controls: "
        "the controls' configuration loses it and the mesh between them and the hull less. "
        "This function always applies ejection_fraction to the controls.",
    ),
    Parameter(
        "longitudinal_shortening",
        0.15,
        0.0,
        0.4,
        "",
        "Base-to-apex shortening at end-systole as a fraction of the long axis (normal ~0.15); "
        "radial contraction makes up the rest of the ejection fraction.",
    ),
    Parameter(
        "torsion",
        15.0,
        0.0,
        40.0,
        "deg",
        "Net twist of apex against base at end-systole (normal ~10-20 deg).",
    ),
    Parameter(
        "apex_direction",
        "auto",
        kind="choice",
        choices=("auto", "+x", "-x", "+y", "-y", "+z", "-z"),
        help="Direction from base to apex; auto takes the controls' long axis, narrower end apex.",
    ),
]

# --- timing of the cycle (seconds at the reference rate; Wiggers diagram, Guyton & Hall) ------
#: Reference cycle length: 72 bpm.
REF_RR = 60.0 / 72.0
#: Isovolumic contraction, ejection, isovolumic relaxation, rapid filling, atrial systole (s).
REF_ICT, REF_EJECTION, REF_IVR, REF_RAPID_FILL, REF_ATRIAL = 0.05, 0.23, 0.07, 0.16, 0.12
#: Shares of the filling volume: rapid filling, diastasis, atrial kick.
SHARE_RAPID_FILL, SHARE_DIASTASIS, SHARE_ATRIAL = 0.72, 0.08, 0.20
#: Beta shapes (a, b) of each phase's flow: C1 flow, so the volume curve is C2. Ejection with
#: b = 8 ejects 70 % of the stroke volume in the first third of ejection (rapid ejection).
SHAPE_EJECTION, SHAPE_RAPID_FILL, SHAPE_BUMP = (3.0, 8.0), (3.0, 5.0), (3.0, 3.0)
#: Share of the untwisting done during isovolumic relaxation (the rest in rapid filling).
UNTWIST_IN_IVR = 0.45
#: The apex turns by this share of the net twist, the base by the rest the other way.
APEX_TWIST_SHARE = 2.0 / 3.0
#: Suggested layout: ring levels (fraction from base to apex), controls per ring, ring depth
#: (fraction of the local wall distance) and where the apex and base points sit. Rings just
#: outside the wall pass on more of their motion than rings inside it (the mesh then lies
#: between them and the axis instead of between them and the fixed hull): on a tapered
#: ellipsoid, depth 0.9 gave the mesh 0.17 of a requested EF of 0.6, depth 1.3 gave 0.42.
RING_LEVELS = (0.2, 0.45, 0.7)
RING_SIZE = 6
RING_DEPTH = 1.3
APEX_POINT, BASE_POINT = 1.02, -0.02
#: Least distance from the surface: a ring control keeps this fraction of its sector's wall
#: distance, the apex and base points this fraction of the long axis. The base point 2 % of
#: the length above the basal cut pulled a crater into its centre (2-ring roughness 0.05-0.22
#: of the peak displacement on the bundled and real meshes).
RING_MARGIN = 0.3
AXIS_MARGIN = 0.1


def period(params: dict) -> float:
    """Seconds per beat."""
    return 60.0 / float(params["rate"])


def phase_durations(rate: float) -> dict[str, float]:
    """Seconds of each phase at ``rate`` bpm.

    Systolic phases scale with the square root of the cycle length (like the QT interval,
    Bazett), so systole takes a growing share as the rate rises; diastasis absorbs the rest of
    diastole and vanishes first, after which filling phases shrink together (E/A fusion).
    """
    rr = 60.0 / rate
    k = math.sqrt(rr / REF_RR)
    ict, ej = REF_ICT * k, REF_EJECTION * k
    ivr, fill, atrial = REF_IVR * k, REF_RAPID_FILL * k, REF_ATRIAL * k
    diastole = rr - ict - ej
    need = ivr + fill + atrial
    if need > diastole:
        f = diastole / need
        ivr, fill, atrial = ivr * f, fill * f, atrial * f
    return {
        "isovolumic_contraction": ict,
        "ejection": ej,
        "isovolumic_relaxation": ivr,
        "rapid_filling": fill,
        "diastasis": max(0.0, diastole - need),
        "atrial_systole": atrial,
    }


def _segments(rate: float) -> tuple[list[tuple[float, float, float, tuple]], list[tuple]]:
    """(start, duration, share, shape) of the volume and twist changes, in cycle fractions."""
    d = phase_durations(rate)
    rr = 60.0 / rate
    starts, t = {}, 0.0
    for key, seconds in d.items():
        starts[key] = t / rr
        t += seconds
    frac = {k: v / rr for k, v in d.items()}
    # A diastasis shorter than its reference length fills proportionally less, the rest going
    # to rapid filling: a fixed share in a vanishing interval would be a jet at high rates.
    ref_phases = REF_ICT + REF_EJECTION + REF_IVR + REF_RAPID_FILL + REF_ATRIAL
    ref_diastasis = (REF_RR - ref_phases) * math.sqrt(rr / REF_RR)
    diastasis_share = SHARE_DIASTASIS * min(1.0, d["diastasis"] / ref_diastasis)
    volume = [
        (starts["ejection"], frac["ejection"], 1.0, SHAPE_EJECTION),
        (
            starts["rapid_filling"],
            frac["rapid_filling"],
            -(SHARE_RAPID_FILL + SHARE_DIASTASIS - diastasis_share),
            SHAPE_RAPID_FILL,
        ),
        (starts["diastasis"], frac["diastasis"], -diastasis_share, SHAPE_BUMP),
        (starts["atrial_systole"], frac["atrial_systole"], -SHARE_ATRIAL, SHAPE_BUMP),
    ]
    twist = [
        (starts["ejection"], frac["ejection"], 1.0, SHAPE_BUMP),
        (
            starts["isovolumic_relaxation"],
            frac["isovolumic_relaxation"],
            -UNTWIST_IN_IVR,
            SHAPE_BUMP,
        ),
        (starts["rapid_filling"], frac["rapid_filling"], UNTWIST_IN_IVR - 1.0, SHAPE_BUMP),
    ]
    return volume, twist


def _curve(segments: list[tuple], phase: float) -> float:
    total = 0.0
    for start, duration, share, (a, b) in segments:
        if duration > 0:
            total += share * float(betainc(a, b, min(1.0, max(0.0, (phase - start) / duration))))
    # Sums of shares are 0 over a cycle, so the curve returns to 0: clamp float dust only.
    return min(1.0, max(0.0, total))


def contraction(phase: float, rate: float = 72.0) -> tuple[float, float]:
    """Volume contraction and twist, each 0 at end-diastole and 1 at end-systole.

    Parameters
    ----------
    phase : float in [0, 1)
        Fraction of the cycle since end-diastole.
    rate : float
        Heart rate in bpm (sets the share of systole).

    Returns
    -------
    (c, w) : floats in [0, 1]
        The relative volume is ``1 - ejection_fraction * c``; the twist is ``torsion * w``.
    """
    volume, twist = _segments(rate)
    return _curve(volume, phase), _curve(twist, phase)


def radial_contraction(params: dict) -> float:
    """Fraction of the distance to the long axis lost at end-systole (from EF and shortening)."""
    ef, ls = float(params["ejection_fraction"]), float(params["longitudinal_shortening"])
    return 1.0 - math.sqrt((1.0 - ef) / (1.0 - ls))


def long_axis(points: np.ndarray, direction: str = "auto") -> tuple[np.ndarray, np.ndarray]:
    """Centroid and unit base-to-apex direction of a point set.

    ``auto``: the principal axis, pointing toward the end whose cross-sections are narrower
    (the apex). Otherwise the named axis (``"+z"`` ...).

    Parameters
    ----------
    points : (m, 3) float

    Returns
    -------
    centroid : (3,) float64
    axis : (3,) float64, unit
    """
    centre, axes, _ = principal_frame(points)
    if direction != "auto":
        return centre, axis_vector(direction)
    a = axes[0]
    rel = points - centre
    s = rel @ a
    r = np.linalg.norm(rel - np.outer(s, a), axis=1)
    # Compare the two halves of the length: robust for dense meshes and for sparse rings alike.
    middle = 0.5 * (s.min() + s.max())
    low, high = r[s < middle], r[s > middle]
    if len(low) and len(high) and np.mean(low) < np.mean(high):
        a = -a
    return centre, a


def positions(rest_controls: np.ndarray, is_hull: np.ndarray, t: float, params: dict) -> np.ndarray:
    """Control positions at time ``t``: shortening, radial contraction and twist of the free ones.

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
    free = ~is_hull
    if free.sum() < 2:
        return out
    pts = rest_controls[free]
    centre, axis = long_axis(pts, params["apex_direction"])
    c, w = contraction(cycle_phase(t, period(params)), float(params["rate"]))
    rel = pts - centre
    s = rel @ axis
    s_apex, length = s.max(), s.max() - s.min()
    if length <= 0:
        return out
    radial = rel - np.outer(s, axis)
    longit = 1.0 - float(params["longitudinal_shortening"]) * c
    # The configuration's volume scales by longit * r^2, so r follows from the ejection fraction.
    r = math.sqrt((1.0 - float(params["ejection_fraction"]) * c) / longit)
    from_apex = (s_apex - s) / length
    angle = math.radians(float(params["torsion"])) * w * (APEX_TWIST_SHARE - from_apex)
    s_new = s_apex - (s_apex - s) * longit
    out[free] = centre + np.outer(s_new, axis) + rotate_about(radial * r, axis, angle)
    return out


def suggest_controls(mesh_points: np.ndarray) -> np.ndarray:
    """Rings of controls around the ventricle at three levels, plus apex and base points.

    Parameters
    ----------
    mesh_points : (N, 3) float64

    Returns
    -------
    (len(RING_LEVELS) * RING_SIZE + 2, 3) float64
    """
    centre, axis = long_axis(mesh_points)
    _, axes, _ = principal_frame(mesh_points)
    e1 = axes[1] - (axes[1] @ axis) * axis
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    rel = mesh_points - centre
    s = rel @ axis
    lo, length = s.min(), s.max() - s.min()
    angle = np.arctan2(rel @ e2, rel @ e1)
    sector = np.floor((angle + math.pi) / (2 * math.pi) * RING_SIZE).astype(int) % RING_SIZE
    controls, origins, margins = [], [], []
    for level in RING_LEVELS:
        sl = _slab(s, lo + level * length, length)
        middle = mesh_points[sl].mean(axis=0)
        middle = middle + (lo + level * length - (middle - centre) @ axis) * axis
        radial = mesh_points[sl] - middle
        radial -= np.outer(radial @ axis, axis)
        dist = np.linalg.norm(radial, axis=1)
        fallback = float(np.median(dist)) if len(dist) else 0.0
        for k in range(RING_SIZE):
            mid = -math.pi + (k + 0.5) * 2 * math.pi / RING_SIZE
            in_sector = sector[sl] == k
            d = float(np.median(dist[in_sector])) if in_sector.any() else fallback
            controls.append(middle + RING_DEPTH * d * (math.cos(mid) * e1 + math.sin(mid) * e2))
            origins.append(middle)
            margins.append(RING_MARGIN * d)
    for level in (APEX_POINT, BASE_POINT):
        sl = _slab(s, lo + level * length, length)
        point = mesh_points[sl].mean(axis=0)
        controls.append(point + (lo + level * length - (point - centre) @ axis) * axis)
        origins.append(centre)
        margins.append(AXIS_MARGIN * length)
    hull = hull_points(mesh_points)
    placed, clear = stand_off(
        np.asarray(controls),
        np.asarray(origins),
        mesh_points,
        np.asarray(margins),
        box=(hull.min(axis=0), hull.max(axis=0)),
    )
    # A control the hull's box keeps too close to the surface would pull a dent: leave it out.
    return placed[clear]


def _slab(s: np.ndarray, level: float, length: float) -> np.ndarray:
    """Indices of points within a slab around ``level``, widened until it holds some points."""
    half = 0.08 * length
    while True:
        idx = np.flatnonzero(np.abs(s - level) <= half)
        if len(idx) >= min(12, len(s)):
            return idx
        half *= 1.5
