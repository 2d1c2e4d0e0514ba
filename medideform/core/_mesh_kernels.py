"""numba kernels of the per-frame mesh measures: vertex normals and enclosed volume, and the
series writer's one pass over a frame (finiteness, displacement, a copy).

The measures are one pass over the faces of a fixed-topology mesh. The numpy versions gather
nine (M,) arrays and build a dozen temporaries per call (12 ms for the normals, 10 ms for the
volume of a 100k-vertex mesh here); these loops read each vertex where it lies and keep the
running sums in registers (the volume about 1 ms, the normals 2-3 ms: they scatter into three
vertices per face, which a mesh whose vertex order has little locality, like a decimated one,
makes a cache miss each), which is what lets a 100k-vertex frame be written and measured in a
few milliseconds.
"""

from __future__ import annotations

import functools
import threading

import numpy as np
from numba import njit

#: Vertex indices of the faces the normals kernel takes (half the bytes of int64; meshes have
#: far fewer than 2**32 vertices, and NormalsMaker checks).
FACE_INDEX = np.uint32


@njit(cache=True, nogil=True)
def vertex_normals_kernel(points, faces, acc, out):  # pragma: no cover - compiled
    """Area-weighted unit vertex normals of ``points`` (N, 3) float64 into ``out`` (N, 3)
    float32 (a zero normal where no face with area touches the vertex). ``faces`` (M, 3) holds
    valid vertex indices (checked by the caller: none is negative or >= N). ``acc`` is an
    (N, 3) float32 scratch array, overwritten: reused across calls, it costs no fresh pages.

    The scatter over a mesh's vertices is the whole cost (each face adds to three vertices
    scattered in memory), so the running sums are float32: half the bytes the scatter touches,
    which keeps more of them in cache (10-15% faster at 100k vertices) and changes the unit
    normals by about 1e-7, float32's own rounding. The edge vectors and their cross product
    are float64, so a mesh far from the origin loses nothing in the differences. Indices are
    taken as unsigned, which spares the negative-index wrap-around of every access.
    """
    n = points.shape[0]
    acc[:] = 0.0
    for f in range(faces.shape[0]):
        a = np.uint64(faces[f, 0])
        b = np.uint64(faces[f, 1])
        c = np.uint64(faces[f, 2])
        ax, ay, az = points[a, 0], points[a, 1], points[a, 2]
        ux = points[b, 0] - ax
        uy = points[b, 1] - ay
        uz = points[b, 2] - az
        vx = points[c, 0] - ax
        vy = points[c, 1] - ay
        vz = points[c, 2] - az
        # Twice the face's area along its normal: the area weighting comes for free.
        nx = np.float32(uy * vz - uz * vy)
        ny = np.float32(uz * vx - ux * vz)
        nz = np.float32(ux * vy - uy * vx)
        acc[a, 0] += nx
        acc[a, 1] += ny
        acc[a, 2] += nz
        acc[b, 0] += nx
        acc[b, 1] += ny
        acc[b, 2] += nz
        acc[c, 0] += nx
        acc[c, 1] += ny
        acc[c, 2] += nz
    # One division per vertex, not three, on flat views: LLVM vectorizes this loop then
    # (0.50 -> 0.15 ms at 100k vertices).
    a = acc.reshape(-1)
    o = out.reshape(-1)
    for v in range(n):
        x = np.float64(a[3 * v])
        y = np.float64(a[3 * v + 1])
        z = np.float64(a[3 * v + 2])
        length2 = x * x + y * y + z * z
        inv = 1.0 / np.sqrt(length2) if length2 > 0.0 else 1.0
        o[3 * v] = x * inv
        o[3 * v + 1] = y * inv
        o[3 * v + 2] = z * inv


@njit(cache=True, nogil=True)
def faces_by_lowest_vertex_kernel(faces, n_points):  # pragma: no cover - compiled
    """The rows of ``faces`` (M, 3) int64, each kept as it is (its orientation too), reordered
    by their lowest vertex index (a counting sort, stable), as :data:`FACE_INDEX`.

    For :func:`vertex_normals_kernel`: one of each face's three scattered accesses then walks
    the arrays in order, which makes the pass about 15% faster on a mesh whose vertex order
    has little locality (a decimated one); the sort costs about one pass.
    """
    m = faces.shape[0]
    start = np.zeros(n_points + 1, dtype=np.int64)
    key = np.empty(m, dtype=np.int64)
    for f in range(m):
        k = min(faces[f, 0], faces[f, 1], faces[f, 2])
        key[f] = k
        start[k + 1] += 1
    for v in range(n_points):
        start[v + 1] += start[v]
    out = np.empty((m, 3), dtype=FACE_INDEX)
    for f in range(m):
        j = start[key[f]]
        start[key[f]] += 1
        out[j, 0] = faces[f, 0]
        out[j, 1] = faces[f, 1]
        out[j, 2] = faces[f, 2]
    return out


@njit(cache=True, nogil=True)
def frame_arrays_kernel(points, rest, disp, copy):  # pragma: no cover - compiled
    """One pass over a frame's (N, 3) float64 ``points`` for the series writer: returns True
    when every coordinate is finite, and fills ``disp`` (N, 3) with ``points - rest`` and
    ``copy`` (N, 3) with ``points``; an output with no rows is skipped (then ``rest`` may be
    empty too). The three numpy passes it replaces (``isfinite``, ``subtract``, ``copyto``)
    read the frame three times: 0.9 ms a 100k-vertex frame against about 0.4 ms.
    """
    n = points.shape[0]
    finite = True
    if disp.shape[0] == n and copy.shape[0] == n:
        for v in range(n):
            for k in range(3):
                x = points[v, k]
                finite &= np.isfinite(x)
                copy[v, k] = x
                disp[v, k] = x - rest[v, k]
    elif disp.shape[0] == n:
        for v in range(n):
            for k in range(3):
                x = points[v, k]
                finite &= np.isfinite(x)
                disp[v, k] = x - rest[v, k]
    elif copy.shape[0] == n:
        for v in range(n):
            for k in range(3):
                x = points[v, k]
                finite &= np.isfinite(x)
                copy[v, k] = x
    else:
        for v in range(n):
            for k in range(3):
                finite &= np.isfinite(points[v, k])
    return finite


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


#: Held while :func:`compile_all` runs: a second thread asking waits for the first's result
#: instead of loading the kernels again beside it.
_COMPILE_LOCK = threading.Lock()


def compile_all() -> None:
    """Compile every kernel here into numba's cache (or load it from there), once per process:
    for a set-up step, so the first window's normals and metrics do not wait for the compiler
    (~5 s), and for the mesh's loading (about 0.5 s from the cache), so the first frame does
    not. Thread-safe: see :func:`medideform.metrics.preload_kernels`."""
    with _COMPILE_LOCK:
        _compile_all()


@functools.cache
def _compile_all() -> None:
    points = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    faces = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]], dtype=np.int64)
    vertex_normals_kernel(
        points,
        faces_by_lowest_vertex_kernel(faces, 4),
        np.zeros((4, 3), dtype=np.float32),
        np.empty((4, 3), dtype=np.float32),
    )
    signed_volumes_kernel(points, faces, np.zeros(4, dtype=np.int64), 1)
    signed_volumes_frames_kernel(
        np.ascontiguousarray(points[:, None, :]), faces, np.zeros(4, dtype=np.int64), 1
    )
    displacement_stats_kernel(points, points)
    # One signature whichever outputs are skipped (they are empty arrays, not None).
    frame_arrays_kernel(points, points, np.empty((4, 3)), np.empty((4, 3)))
