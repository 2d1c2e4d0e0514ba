"""The level-of-detail proxy: a coarse mesh on a subset of a real mesh's vertices."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyvista as pv

from medideform.render.lod import vertex_subset_proxy

COLON = Path(__file__).resolve().parents[1] / "data" / "meshes" / "colon_GCA_100k.vtk"


def test_proxy_of_the_colon_is_a_coarse_mesh_on_its_own_vertices() -> None:
    mesh = pv.read(COLON).extract_surface(algorithm="dataset_surface").triangulate()
    pts = np.asarray(mesh.points, dtype=np.float64)
    faces = mesh.faces.reshape(-1, 4)[:, 1:]
    rows, tri = vertex_subset_proxy(pts, faces, 5_000)
    assert 3_500 < len(rows) < 7_000 < len(pts)
    assert np.all(np.diff(rows) > 0) and rows[0] >= 0 and rows[-1] < len(pts)
    assert tri.shape[1] == 3 and tri.min() >= 0 and tri.max() < len(rows)
    assert np.all((tri[:, 0] != tri[:, 1]) & (tri[:, 1] != tri[:, 2]) & (tri[:, 0] != tri[:, 2]))
    # Every proxy vertex is used, and the proxy spans the organ: same bounds within 2 %.
    assert len(np.unique(tri)) == len(rows)
    ext = np.ptp(pts, axis=0)
    assert np.all(np.abs(pts[rows].min(0) - pts.min(0)) < 0.02 * ext)
    assert np.all(np.abs(pts[rows].max(0) - pts.max(0)) < 0.02 * ext)

    # Its surface area is close to the mesh's (a coarse copy, not a crumpled one).
    def area(p, f):
        return (
            0.5
            * np.linalg.norm(
                np.cross(p[f[:, 1]] - p[f[:, 0]], p[f[:, 2]] - p[f[:, 0]]), axis=1
            ).sum()
        )

    assert abs(area(pts[rows], tri) / area(pts, faces) - 1) < 0.1
