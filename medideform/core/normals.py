"""Area-weighted unit vertex normals of triangle meshes (numpy and scipy only).

Shared by the renderers (shading every frame) and the frame-series writer (a ``Normals`` array
in every VTP frame), so both show and store the same normals.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray


class NormalsMaker:
    """Area-weighted unit vertex normals of a fixed-topology mesh, fast for many frames.

    The vertex-face incidence is built once as a sparse matrix; each call is three 1-D
    gathers, a few products and one sparse product (about 10x faster than scattering with
    ``np.bincount`` on a 100k-vertex mesh).

    Parameters
    ----------
    faces : (M, 3) int
    n_points : int
    """

    def __init__(self, faces: ArrayLike, n_points: int) -> None:
        from scipy.sparse import csr_matrix

        f = np.asarray(faces, dtype=np.int64)
        self._cols = tuple(np.ascontiguousarray(f[:, k]) for k in range(3))
        m = len(f)
        rows = f.T.reshape(-1)
        cols = np.tile(np.arange(m), 3)
        self._incidence = csr_matrix((np.ones(3 * m), (rows, cols)), shape=(n_points, m))

    def __call__(self, points: ArrayLike, dtype: type = np.float32) -> NDArray:
        """(N, 3) unit normals (float32 unless ``dtype`` says otherwise) for vertex positions
        ``points`` (N, 3); a vertex on no or only degenerate triangles gets (0, 0, 0)."""
        p = np.asarray(points, dtype=np.float64)
        x, y, z = (np.ascontiguousarray(p[:, k]) for k in range(3))
        a, b, c = self._cols
        ux, uy, uz = x[b] - x[a], y[b] - y[a], z[b] - z[a]
        vx, vy, vz = x[c] - x[a], y[c] - y[a], z[c] - z[a]
        fn = np.empty((len(a), 3))
        fn[:, 0] = uy * vz - uz * vy
        fn[:, 1] = uz * vx - ux * vz
        fn[:, 2] = ux * vy - uy * vx
        n = self._incidence @ fn
        length = np.sqrt(np.einsum("ij,ij->i", n, n))[:, None]
        length[length == 0] = 1.0
        return (n / length).astype(dtype, copy=False)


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
    return NormalsMaker(faces, len(p))(p, dtype)
