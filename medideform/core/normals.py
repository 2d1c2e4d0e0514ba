"""Area-weighted unit vertex normals of triangle meshes (numpy and a numba kernel).

Shared by the renderers (shading every frame) and the frame-series writer (a ``Normals`` array
in every VTP frame), so both show and store the same normals.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray


class NormalsMaker:
    """Area-weighted unit vertex normals of a fixed-topology mesh, fast for many frames.

    Each call is one compiled pass over the faces (:mod:`medideform.core._mesh_kernels`):
    about 2-3 ms on a 100k-vertex mesh, against 12 ms for the sparse-product numpy version
    it replaced (frame export and playback shade every frame with these).

    Parameters
    ----------
    faces : (M, 3) int
        Vertex indices, each in ``[0, n_points)``.
    n_points : int

    Raises
    ------
    ValueError
        A face index is negative or not below ``n_points`` (the kernel does not check).
    """

    def __init__(self, faces: ArrayLike, n_points: int) -> None:
        from medideform.core._mesh_kernels import FACE_INDEX, faces_by_lowest_vertex_kernel

        f = np.asarray(faces)
        self._n_points = int(n_points)
        if f.ndim != 2 or f.shape[1] != 3 or not np.issubdtype(f.dtype, np.integer):
            raise ValueError(f"faces must be an (M, 3) integer array, got {f.shape} {f.dtype}")
        # The kernel indexes without bounds checks: a bad index would read or write outside
        # the arrays, so it is refused here, once per topology.
        if f.size and (int(f.min()) < 0 or int(f.max()) >= self._n_points):
            raise ValueError(f"face indices must lie in [0, {self._n_points})")
        if self._n_points > np.iinfo(FACE_INDEX).max:
            raise ValueError(f"{self._n_points} vertices are more than the kernel indexes")
        self._faces = faces_by_lowest_vertex_kernel(
            np.ascontiguousarray(f, dtype=np.int64), self._n_points
        )
        self._scratch = np.zeros((self._n_points, 3), dtype=np.float32)

    def __call__(
        self, points: ArrayLike, out: NDArray[np.float32] | None = None, dtype: type = np.float32
    ) -> NDArray:
        """(N, 3) unit normals (float32, or ``dtype``) for vertex positions ``points`` (N, 3); a
        vertex on no or only degenerate triangles gets (0, 0, 0).

        ``out``, an (N, 3) float32 C-contiguous array, receives them instead of a new array
        (a caller that writes them at once, like the series writer, saves fresh pages).
        """
        from medideform.core._mesh_kernels import vertex_normals_kernel

        p = np.ascontiguousarray(points, dtype=np.float64)
        if p.shape != (self._n_points, 3):
            raise ValueError(f"points must be ({self._n_points}, 3), got {p.shape}")
        if out is None:
            out = np.empty((len(p), 3), dtype=np.float32)
        elif out.shape != p.shape or out.dtype != np.float32 or not out.flags.c_contiguous:
            raise ValueError(f"out must be a C-contiguous ({self._n_points}, 3) float32 array")
        vertex_normals_kernel(p, self._faces, self._scratch, out)
        return out if dtype is np.float32 else out.astype(dtype)


def vertex_normals(points: ArrayLike, faces: ArrayLike, dtype: type = np.float32) -> NDArray:
    """Area-weighted unit vertex normals (for one frame; use ``NormalsMaker`` for many).

    Parameters
    ----------
    points : (N, 3) float
    faces : (M, 3) int
    dtype : float32 (what renderers and files take) or float64

    Returns
    -------
    (N, 3) ``dtype``; (0, 0, 0) for a vertex on no or only degenerate triangles
    """
    p = np.asarray(points, dtype=np.float64)
    return NormalsMaker(faces, len(p))(p, dtype=dtype)
