"""The recorder draws each organ of a multi-organ mesh in its colour, like the window."""

from __future__ import annotations

import numpy as np
import pyvista as pv

from medideform.io.labelmaps import Organ
from medideform.render.scene import OffscreenScene, SceneOptions, organ_point_colors


def test_two_organs_in_two_colours():
    a = pv.Sphere(radius=20, center=(-30, 0, 0)).triangulate()
    b = pv.Sphere(radius=20, center=(30, 0, 0)).triangulate()
    pts = np.vstack([a.points, b.points]).astype(np.float64)
    fa = a.faces.reshape(-1, 4)[:, 1:]
    fb = b.faces.reshape(-1, 4)[:, 1:] + a.n_points
    faces = np.vstack([fa, fb])
    # LPS: -x is the patient's right, so organ "a" (x = -30) is a right-sided organ.
    organs = [
        Organ("right", 1, 0, a.n_points, 0, len(fa), (1.0, 0.0, 0.0)),
        Organ("left", 2, a.n_points, len(pts), len(fa), len(faces), None),
    ]
    rgb = organ_point_colors(organs, len(pts))
    assert tuple(rgb[0]) == (255, 0, 0) and tuple(rgb[-1]) != (255, 0, 0)
    assert organ_point_colors(organs[:1], len(pts)) is None
    with OffscreenScene(
        pts, faces, SceneOptions(size=(320, 240), camera="anterior"), point_colors=rgb
    ) as scene:
        img = scene.render().astype(int)
    red = (img[..., 0] > 120) & (img[..., 1] < 60) & (img[..., 2] < 60)
    second = np.asarray(rgb[-1], int)
    close = np.abs(img - second).sum(axis=2) < 90
    assert red.sum() > 500 and close.sum() > 500
    # Anterior view, as a clinician faces the patient: the patient's right on the viewer's left.
    assert np.mean(np.nonzero(red)[1]) < np.mean(np.nonzero(close)[1])
