"""Synthetic organs (numpy only, seeded), a rig that animates them, and plugin sources for tests.

Named uniquely (not conftest) so the test folders need no __init__.py and no package here is
ever called ``plugins``.
"""

from __future__ import annotations

import textwrap
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from medideform.core import deform, hull_points, s_celestial_weights
from medideform.core.motion import Motion


def uv_sphere(n_theta: int = 20, n_phi: int = 40) -> tuple[np.ndarray, np.ndarray]:
    """Closed unit sphere: (N, 3) points and (F, 3) outward-wound triangles."""
    th = np.linspace(0, np.pi, n_theta + 1)[1:-1]
    ph = np.linspace(0, 2 * np.pi, n_phi, endpoint=False)
    T, P = np.meshgrid(th, ph, indexing="ij")
    ring = np.column_stack(
        [(np.sin(T) * np.cos(P)).ravel(), (np.sin(T) * np.sin(P)).ravel(), np.cos(T).ravel()]
    )
    pts = np.vstack([[0, 0, 1], ring, [0, 0, -1]])

    def idx(i: int, j: int) -> int:
        return 1 + i * n_phi + (j % n_phi)

    faces = [[0, idx(0, j), idx(0, j + 1)] for j in range(n_phi)]
    for i in range(n_theta - 2):
        for j in range(n_phi):
            a, b, c, d = idx(i, j), idx(i + 1, j), idx(i + 1, j + 1), idx(i, j + 1)
            faces += [[a, b, c], [a, c, d]]
    last = len(pts) - 1
    faces += [[idx(n_theta - 2, j), last, idx(n_theta - 2, j + 1)] for j in range(n_phi)]
    return pts, np.asarray(faces)


def enclosed_volume(points: np.ndarray, faces: np.ndarray) -> float:
    """Volume of a closed triangle mesh (divergence theorem), independent of the code under test."""
    a, b, c = points[faces[:, 0]], points[faces[:, 1]], points[faces[:, 2]]
    return abs(float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum()) / 6.0)


def ventricle() -> tuple[np.ndarray, np.ndarray]:
    """A left-ventricle-like closed surface: 90 mm long, tapering to the apex at -z."""
    p, f = uv_sphere()
    taper = 0.55 + 0.45 * (p[:, 2] + 1) / 2
    return np.column_stack([25 * taper * p[:, 0], 25 * taper * p[:, 1], 45 * p[:, 2]]), f


def liver_like() -> tuple[np.ndarray, np.ndarray]:
    """A 200 x 150 x 120 mm ellipsoid, slightly lumpy (seeded)."""
    p, f = uv_sphere()
    bump = 1 + 0.04 * np.random.default_rng(7).standard_normal(len(p))
    return p * np.array([100.0, 75.0, 60.0]) * bump[:, None], f


def j_stomach(n_u: int = 50, n_th: int = 20) -> tuple[np.ndarray, np.ndarray]:
    """A J-shaped tube: a vertical body descending, then a curve up to a narrow pylorus.

    Returns
    -------
    points : (n_u * n_th, 3)
    u : (n_u * n_th,) position along the true centre line, 0 at the fundus, 1 at the pylorus
    """
    u = np.linspace(0, 1, n_u)
    ang = np.clip((u - 0.45) / 0.55, 0, 1) * np.pi * 0.9
    cx = np.where(u < 0.45, 0.0, 60 * (1 - np.cos(ang)))
    cz = np.where(u < 0.45, 150 * (0.45 - u) / 0.45, -60 * np.sin(ang))
    centre = np.column_stack([cx, np.zeros_like(u), cz])
    radius = 45 - 30 * u
    tangent = np.gradient(centre, axis=0)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    th = np.linspace(0, 2 * np.pi, n_th, endpoint=False)
    pts = []
    for i in range(n_u):
        e1 = np.array([0, 1.0, 0]) - tangent[i, 1] * tangent[i]
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(tangent[i], e1)
        pts.append(centre[i] + radius[i] * (np.cos(th)[:, None] * e1 + np.sin(th)[:, None] * e2))
    return np.vstack(pts), np.repeat(u, n_th)


@dataclass
class Rig:
    """A mesh with hull + suggested controls and its weights: everything a motion needs."""

    motion: Motion
    points: np.ndarray
    controls: np.ndarray
    is_hull: np.ndarray
    weights: np.ndarray

    def controls_at(self, t: float, params: dict) -> np.ndarray:
        return self.motion.positions(self.controls, self.is_hull, t, params)

    def mesh_at(self, t: float, params: dict) -> np.ndarray:
        return deform(self.weights, self.controls_at(t, params))


def make_rig(motion: Motion, points: np.ndarray) -> Rig:
    suggested = motion.suggest_controls(points)
    hull = hull_points(points)
    if suggested is None:
        suggested = np.empty((0, 3))
    controls = np.vstack([hull, suggested])
    is_hull = np.r_[np.ones(len(hull), bool), np.zeros(len(suggested), bool)]
    return Rig(motion, points, controls, is_hull, s_celestial_weights(points, controls))


#: The organ each built-in motion is exercised on.
ORGANS = {
    "heartbeat": lambda: ventricle()[0],
    "stomach": lambda: j_stomach()[0],
    "breathing": lambda: liver_like()[0],
    "keyframes": lambda: liver_like()[0],
}


def keyframe_params(rig_controls: np.ndarray, is_hull: np.ndarray) -> dict:
    """Two poses: free controls pushed out at 1 s, pulled sideways at 2.5 s (period 4 s)."""
    centre = rig_controls[~is_hull].mean(axis=0)
    swell = rig_controls.copy()
    swell[~is_hull] = centre + 1.2 * (rig_controls[~is_hull] - centre)
    shift = rig_controls.copy()
    shift[~is_hull] += np.array([8.0, 0.0, -5.0])
    return {
        "period": 4.0,
        "keyframes": [
            {"t": 1.0, "positions": swell.tolist()},
            {"t": 2.5, "positions": shift.tolist()},
        ],
    }


BUILTINS = {"breathing", "heartbeat", "keyframes", "learned", "stomach"}

GOOD = """
import numpy as np
NAME = "{name}"
TITLE = "Wobble"
DESCRIPTION = "Free controls sway along x."
PERIOD = 3.0
PARAMETERS = [{{"name": "sway", "default": 2.0, "minimum": 0.0, "maximum": 10.0, "unit": "mm",
               "help": "Sway."}}]

def positions(rest_controls, is_hull, t, params):
    out = rest_controls.copy()
    out[~is_hull, 0] += params["sway"] * np.sin(2 * np.pi * t / PERIOD)
    return out
"""

BROKEN = {
    "syntax_error": "NAME = 'syntax_error'\ndef positions(:\n",
    "no_positions": "NAME = 'no_positions'\nTITLE = 'T'\nDESCRIPTION = 'D'\nPERIOD = 1.0\n",
    "wrong_shape": GOOD.format(name="wrong_shape").replace("return out", "return out[:2]"),
    "raises": GOOD.format(name="raises").replace(
        "out = rest_controls.copy()", "raise RuntimeError('boom')"
    ),
    "import_fails": "import numpy_that_does_not_exist\n",
    "exits": "raise SystemExit(3)\n",
    "bad_param": GOOD.format(name="bad_param").replace('"maximum": 10.0', '"maximum": 1.0'),
}

REASONS = {
    "syntax_error": "SyntaxError",
    "no_positions": "missing positions",
    "wrong_shape": "positions() returned shape (2, 3)",
    "raises": "positions() raised RuntimeError: boom",
    "import_fails": "ModuleNotFoundError",
    "exits": "SystemExit",
    "bad_param": "its default is invalid",
}


def write(folder: Path, files: dict[str, str]) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for stem, text in files.items():
        (folder / f"{stem}.py").write_text(textwrap.dedent(text), encoding="utf-8")
    return folder


def wave_delay(
    rig: Rig, u: np.ndarray, params: dict, samples: int = 20
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """When in the cycle each slice of the mesh contracts, in cycles, along a known centre line.

    Parameters
    ----------
    u : (N,) float, each vertex's position along the organ's true centre line (0 fundus, 1 pylorus)

    Returns
    -------
    levels : (L,) the distinct values of ``u``
    delay : (L,) phase of the first temporal harmonic of each slice's mean displacement, unwrapped
    peaks : (L,) largest mean displacement of each slice over the cycle
    """
    levels = np.unique(u)
    period = rig.motion.period(params)
    profiles = np.array(
        [
            [d[u == x].mean() for x in levels]
            for d in (
                np.linalg.norm(rig.mesh_at(k * period / samples, params) - rig.points, axis=1)
                for k in range(samples)
            )
        ]
    )
    harmonic = (profiles * np.exp(-2j * np.pi * np.arange(samples) / samples)[:, None]).sum(axis=0)
    return levels, -np.unwrap(np.angle(harmonic)) / (2 * np.pi), profiles.max(axis=0)
