"""numba kernels of the per-frame mesh measures: vertex normals and enclosed volume.

Both are one pass over the faces of a fixed-topology mesh. The numpy versions gather nine
(M,) arrays and build a dozen temporaries per call (12 ms for the normals, 10 ms for the
volume of a 100k-vertex mesh here); these loops read each vertex where it lies and keep the
running sums in registers (about 1 ms each), which is what lets a 100k-vertex frame be
written and measured in a few milliseconds.
"""

from __future__ import annotations

import functools

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def vertex_normals_kernel(points, faces, acc, out):  # pragma: no cover - compiled
    """Area-weighted unit vertex normals of ``points`` (N, 3) float64 into ``out`` (N, 3)
    float32 (a zero normal where no face with area touches the vertex). ``acc`` is an (N, 3)
    float64 scratch array, overwritten: reused across calls, it costs no fresh pages."""
    n = points.shape[0]
    acc[:] = 0.0
    for f in range(faces.shape[0]):
        a, b, c = faces[f, 0], faces[f, 1], faces[f, 2]
        ux = points[b, 0] - points[a, 0]
        uy = points[b, 1] - points[a, 1]
        uz = points[b, 2] - points[a, 2]
        vx = points[c, 0] - points[a, 0]
        vy = points[c, 1] - points[a, 1]
        vz = points[c, 2] - points[a, 2]
        # Twice the face's area along its normal: the area weighting comes for free.
        nx = uy * vz - uz * vy
        ny = uz * vx - ux * vz
        nz = ux * vy - uy * vx
        acc[a, 0] += nx
        acc[a, 1] += ny
        acc[a, 2] += nz
        acc[b, 0] += nx
        acc[b, 1] += ny
        acc[b, 2] += nz
        acc[c, 0] += nx
        acc[c, 1] += ny
        acc[c, 2] += nz
    for v in range(n):
        length = np.sqrt(acc[v, 0] ** 2 + acc[v, 1] ** 2 + acc[v, 2] ** 2)
        if length == 0.0:
            length = 1.0
        out[v, 0] = acc[v, 0] / length
        out[v, 1] = acc[v, 1] / length
        out[v, 2] = acc[v, 2] / length


@njit(cache=True, nogil=True)
def signed_volumes_kernel(points, faces, component, n_components):  # pragma: no cover
    """Signed enclosed volume of each face component, six times over (mesh units cubed x 6).

    Points are centred on their centroid first: the tetrahedra against the centre stay
    small, so the sum loses no precision far from the origin.
    """
    n = points.shape[0]
    cx = cy = cz = 0.0
    for v in range(n):
        cx += points[v, 0]
        cy += points[v, 1]
        cz += points[v, 2]
    cx /= n
    cy /= n
    cz /= n
    out = np.zeros(n_components)
    for f in range(faces.shape[0]):
        a, b, c = faces[f, 0], faces[f, 1], faces[f, 2]
        x0, y0, z0 = points[a, 0] - cx, points[a, 1] - cy, points[a, 2] - cz
        x1, y1, z1 = points[b, 0] - cx, points[b, 1] - cy, points[b, 2] - cz
        x2, y2, z2 = points[c, 0] - cx, points[c, 1] - cy, points[c, 2] - cz
        out[component[f]] += (
            x0 * (y1 * z2 - z1 * y2) + y0 * (z1 * x2 - x1 * z2) + z0 * (x1 * y2 - y1 * x2)
        )
    return out


@njit(cache=True, nogil=True)
def signed_volumes_frames_kernel(points, faces, component, n_components):  # pragma: no cover
    """:func:`signed_volumes_kernel` of many frames at once, vertex-major: ``points`` is
    (N, F, 3), so each face reads its three vertices' positions in every frame from three
    contiguous rows (the layout one matrix product gives for all frames). Returns (F, parts)."""
    n, n_frames = points.shape[0], points.shape[1]
    centre = np.zeros((n_frames, 3))
    for v in range(n):
        for f in range(n_frames):
            centre[f, 0] += points[v, f, 0]
            centre[f, 1] += points[v, f, 1]
            centre[f, 2] += points[v, f, 2]
    centre /= n
    out = np.zeros((n_frames, n_components))
    for k in range(faces.shape[0]):
        a, b, c = faces[k, 0], faces[k, 1], faces[k, 2]
        part = component[k]
        for f in range(n_frames):
            x0 = points[a, f, 0] - centre[f, 0]
            y0 = points[a, f, 1] - centre[f, 1]
            z0 = points[a, f, 2] - centre[f, 2]
            x1 = points[b, f, 0] - centre[f, 0]
            y1 = points[b, f, 1] - centre[f, 1]
            z1 = points[b, f, 2] - centre[f, 2]
            x2 = points[c, f, 0] - centre[f, 0]
            y2 = points[c, f, 1] - centre[f, 1]
            z2 = points[c, f, 2] - centre[f, 2]
            out[f, part] += (
                x0 * (y1 * z2 - z1 * y2) + y0 * (z1 * x2 - x1 * z2) + z0 * (x1 * y2 - y1 * x2)
            )
    return out


@njit(cache=True, nogil=True)
def displacement_stats_kernel(points, rest):  # pragma: no cover - compiled
    """(max, mean) Euclidean distance between matching rows of two (N, 3) arrays."""
    n = points.shape[0]
    top = 0.0
    total = 0.0
    for v in range(n):
        dx = points[v, 0] - rest[v, 0]
        dy = points[v, 1] - rest[v, 1]
        dz = points[v, 2] - rest[v, 2]
        d = np.sqrt(dx * dx + dy * dy + dz * dz)
        total += d
        if d > top:
            top = d
    return top, total / n


@functools.cache
def compile_all() -> None:
    """Compile every kernel here into numba's cache (or load it from there), once per process:
    for a set-up step, so the first window's normals and metrics do not wait for the compiler
    (~5 s), and for the mesh's loading (about 1 s from the cache), so the first frame does not."""
    points = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    faces = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]], dtype=np.int64)
    vertex_normals_kernel(points, faces, np.zeros((4, 3)), np.empty((4, 3), dtype=np.float32))
    signed_volumes_kernel(points, faces, np.zeros(4, dtype=np.int64), 1)
    signed_volumes_frames_kernel(
        np.ascontiguousarray(points[:, None, :]), faces, np.zeros(4, dtype=np.int64), 1
    )
    displacement_stats_kernel(points, points)
