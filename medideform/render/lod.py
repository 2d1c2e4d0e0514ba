"""Level-of-detail proxy of a triangle mesh whose vertices are a subset of the mesh's.

A proxy drawn while the motion plays (or the view is dragged) must move exactly like the full
mesh at its vertices, so its vertices are *rows* of the mesh: the deformation of the proxy is
``W[rows] @ controls``, no resampling. VTK's quadric clustering with ``UseInputPoints`` does
this: every occupied bin of a uniform grid keeps one of its input vertices (the one with the
smallest quadric error) and the triangles joining three different bins survive.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

#: Bins along the longest side tried first; the count is then scaled once towards the target.
FIRST_DIVISIONS = 32
#: Divisions along any side stay within these bounds (a degenerate or huge request).
MIN_DIVISIONS, MAX_DIVISIONS = 4, 512


def _cluster(
    points: NDArray[np.float64], faces: NDArray[np.int64], divisions: int
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    import pyvista as pv
    from vtkmodules.vtkCommonDataModel import vtkStaticPointLocator
    from vtkmodules.vtkFiltersCore import vtkQuadricClustering

    mesh = pv.PolyData(points, np.hstack([np.full((len(faces), 1), 3), faces]).ravel())
    q = vtkQuadricClustering()
    q.SetInputData(mesh)
    # Cubic bins: the longest side gets ``divisions``, the others proportionally fewer.
    extent = np.ptp(points, axis=0)
    side = float(extent.max()) or 1.0
    n = [int(np.clip(round(divisions * e / side), 1, MAX_DIVISIONS)) for e in extent]
    q.AutoAdjustNumberOfDivisionsOff()
    q.SetNumberOfDivisions(*n)
    q.SetUseInputPoints(True)
    q.Update()
    out = pv.wrap(q.GetOutput())
    if out.n_points == 0:
        return np.zeros(0, np.int64), np.zeros((0, 3), np.int64)
    # The output points are copies of input points (rounded to float32 at worst): the nearest
    # input point is the one copied.
    loc = vtkStaticPointLocator()
    loc.SetDataSet(mesh)
    loc.BuildLocator()
    rows = np.fromiter(
        (loc.FindClosestPoint(p) for p in np.asarray(out.points, dtype=float)),
        dtype=np.int64,
        count=out.n_points,
    )
    tri = out.faces.reshape(-1, 4)
    tri = tri[tri[:, 0] == 3][:, 1:]
    return rows, np.asarray(tri, dtype=np.int64)


def vertex_subset_proxy(
    points: ArrayLike, faces: ArrayLike, target_vertices: int
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """A coarse triangle mesh on a subset of ``points``, with about ``target_vertices`` vertices.

    Parameters
    ----------
    points : (N, 3) float
        The mesh's vertices (the rest shape: the proxy topology is built once).
    faces : (M, 3) int
        Its triangles.
    target_vertices : int
        The proxy's size to aim at (within a factor of about 1.3).

    Returns
    -------
    rows : (K,) int64
        Indices into ``points`` of the proxy's vertices, distinct and sorted.
    proxy_faces : (L, 3) int64
        The proxy's triangles, indexing ``rows`` (vertex ``j`` of the proxy is ``points[rows[j]]``).
    """
    p = np.ascontiguousarray(points, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    divisions = FIRST_DIVISIONS
    rows, tri = _cluster(p, f, divisions)
    if len(rows):
        # On a surface the kept vertices grow as the square of the divisions: one correction.
        scaled = int(round(divisions * np.sqrt(target_vertices / len(rows))))
        scaled = int(np.clip(scaled, MIN_DIVISIONS, MAX_DIVISIONS))
        if scaled != divisions:
            rows, tri = _cluster(p, f, scaled)
    # Sorted and distinct rows (two bins may keep one vertex), each used by a triangle (a bin
    # whose triangles all collapsed keeps a lone vertex): gathering W's rows reads in order.
    tri = rows[tri]
    tri = tri[(tri[:, 0] != tri[:, 1]) & (tri[:, 1] != tri[:, 2]) & (tri[:, 0] != tri[:, 2])]
    used, inverse = np.unique(tri, return_inverse=True)
    return used.astype(np.int64), inverse.reshape(-1, 3).astype(np.int64)
