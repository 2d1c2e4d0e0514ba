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
    about 1 ms on a 100k-vertex mesh, against 12 ms for the sparse-product numpy version
    it replaced (frame export and playback shade every frame with these).

    Parameters
    ----------
    faces : (M, 3) int
    n_points : int
    """

    def __init__(self, faces: ArrayLike, n_points: int) -> None:
        self._faces = np.ascontiguousarray(faces, dtype=np.int64)
        self._n_points = int(n_points)
        self._scratch = np.zeros((self._n_points, 3))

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
