"""Topology of a triangle mesh: edges, connected components, boundary loops (numpy + scipy).

The one home of these questions for the loader (cleaning, the mesh report) and the metrics
(is a mesh closed, which holes to cap, which faces form one body). Everything is vectorised:
an edge is one int64 key ``lo * n + hi``, components come from
:func:`scipy.sparse.csgraph.connected_components`, and boundary loops are ordered by pointer
jumping rather than by walking them one vertex at a time.

A *half-edge* is a face's corner edge as written: face ``(a, b, c)`` has ``a->b``, ``b->c`` and
``c->a``, in that order (index ``3 * face + corner``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import sparse
from scipy.sparse import csgraph


def _faces(faces: ArrayLike) -> NDArray[np.int64]:
    return np.asarray(faces, dtype=np.int64).reshape(-1, 3)


def half_edges(faces: ArrayLike) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Start and end vertex of every half-edge, ``(3M,)`` each, in face order.

    Parameters
    ----------
    faces : (M, 3) int
    """
    f = _faces(faces)
    return f.reshape(-1), np.roll(f, -1, axis=1).reshape(-1)


def _key_base(faces: NDArray[np.int64]) -> np.int64:
    return np.int64(faces.max() + 1) if faces.size else np.int64(1)


@dataclass(frozen=True)
class Edges:
    """The undirected edges of a triangle mesh and how many faces use each.

    Attributes
    ----------
    keys : (E, 2) int64
        Vertex pairs, smaller index first, sorted.
    use : (E,) int64
        Faces per edge: 1 on the boundary, 2 inside a manifold surface, more where non-manifold.
    face_edge : (M, 3) int64
        Edge id of each face's half-edges (``a->b``, ``b->c``, ``c->a``).
    """

    keys: NDArray[np.int64]
    use: NDArray[np.int64]
    face_edge: NDArray[np.int64]


def edges(faces: ArrayLike) -> Edges:
    """The undirected edges of ``faces`` (see :class:`Edges`).

    Parameters
    ----------
    faces : (M, 3) int
    """
    f = _faces(faces)
    a, b = half_edges(f)
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    base = _key_base(f)
    # One int64 key per edge: 1-D unique is several times faster than unique(axis=0).
    uniq, inverse, use = np.unique(lo * base + hi, return_inverse=True, return_counts=True)
    keys = np.column_stack([uniq // base, uniq % base])
    return Edges(keys, use.astype(np.int64), inverse.reshape(-1, 3).astype(np.int64))


def edge_counts(faces: ArrayLike) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Undirected and directed multiplicity of every half-edge of ``faces``.

    Parameters
    ----------
    faces : (M, 3) int

    Returns
    -------
    undirected : (3M,) int64
        For each half-edge, how many half-edges join its two vertices (either direction).
    directed : (3M,) int64
        For each half-edge, how many half-edges run the same direction.
    """
    f = _faces(faces)
    a, b = half_edges(f)
    n = _key_base(f)
    _, inv_u, cnt_u = np.unique(
        np.minimum(a, b) * n + np.maximum(a, b), return_inverse=True, return_counts=True
    )
    _, inv_d, cnt_d = np.unique(a * n + b, return_inverse=True, return_counts=True)
    return cnt_u[inv_u].astype(np.int64), cnt_d[inv_d].astype(np.int64)


def is_closed_oriented(faces: ArrayLike) -> bool:
    """True when every edge borders exactly two faces that traverse it in opposite directions.

    Parameters
    ----------
    faces : (M, 3) int
        Fewer than four faces never close a surface.
    """
    f = np.asarray(faces, dtype=np.int64)
    if f.ndim != 2 or f.shape[1] != 3 or len(f) < 4:
        return False
    if f.min() < 0:
        return False
    a, b = half_edges(f)
    n = _key_base(f)
    # One sort (not edge_counts' two uniques): each half-edge keyed by its undirected edge,
    # twice over, plus its direction. Closed and oriented means the sorted keys come in pairs
    # of one edge run both ways, and no edge appears in two pairs.
    key = np.sort((np.minimum(a, b) * n + np.maximum(a, b)) * 2 + (a > b))
    if len(key) % 2:
        return False
    first, second = key[0::2], key[1::2]
    return bool(
        np.all(first // 2 == second // 2)
        and np.all(first != second)
        and np.all(second[:-1] // 2 != first[1:] // 2)
    )


def used_mask(n_points: int, faces: ArrayLike) -> NDArray[np.bool_]:
    """(n_points,) True at each vertex some face references: ``np.unique(faces)`` as a mask,
    ~1 ms instead of a sort's ~60 ms at 100k vertices. Indices must lie in ``[0, n_points)``."""
    used = np.zeros(n_points, bool)
    used[_faces(faces).ravel()] = True
    return used


def vertex_components(n_points: int, faces: ArrayLike) -> NDArray[np.int64]:
    """Connected-component label of each vertex (components joined through shared vertices).

    Parameters
    ----------
    n_points : int
        Vertices; one no face uses is a component of its own.
    faces : (M, 3) int
    """
    f = _faces(faces)
    rows = np.concatenate([f[:, 0], f[:, 1]])
    cols = np.concatenate([f[:, 1], f[:, 2]])
    graph = sparse.coo_matrix(
        (np.ones(len(rows), dtype=np.int8), (rows, cols)), shape=(n_points, n_points)
    )
    return csgraph.connected_components(graph, directed=False)[1].astype(np.int64)


def face_components(faces: ArrayLike, n_points: int) -> NDArray[np.int64]:
    """Connected-component label of each face (components joined through shared vertices).

    Parameters
    ----------
    faces : (M, 3) int
    n_points : int
    """
    f = _faces(faces)
    return vertex_components(n_points, f)[f[:, 0]]


def count_components(n_points: int, faces: ArrayLike) -> int:
    """Connected pieces among the vertices the faces use (unused vertices are not counted)."""
    f = _faces(faces)
    if not f.size:
        return 0
    labels = vertex_components(n_points, f)[used_mask(n_points, f)]
    return int(np.count_nonzero(np.bincount(labels)))


def count_holes(faces: ArrayLike, e: Edges | None = None) -> int:
    """Connected pieces of the boundary (edges used by one face): a mesh's holes (``e``:
    ``edges(faces)``, when the caller has it)."""
    if e is None:
        e = edges(faces)
    boundary = e.keys[e.use == 1]
    if not len(boundary):
        return 0
    vs, inv = np.unique(boundary, return_inverse=True)
    inv = inv.reshape(-1, 2)
    graph = sparse.coo_matrix(
        (np.ones(len(inv), np.int8), (inv[:, 0], inv[:, 1])), shape=(len(vs), len(vs))
    )
    return int(csgraph.connected_components(graph, directed=False)[0])


def summary(n_points: int, faces: ArrayLike) -> tuple[int, int, int]:
    """Components, boundary loops (holes) and non-manifold edges of a triangle mesh."""
    f = _faces(faces)
    e = edges(f)
    return count_components(n_points, f), count_holes(f, e), int((e.use > 2).sum())


def boundary_loops(faces: ArrayLike) -> list[NDArray[np.int64]] | None:
    """The boundary loops of a manifold triangle mesh, each in the faces' winding direction.

    Loops come in the order their first boundary half-edge appears in ``faces``, each starting
    at that half-edge's start vertex.

    Parameters
    ----------
    faces : (M, 3) int

    Returns
    -------
    list of (k,) int64 vertex index arrays, or None
        ``[]`` for a closed mesh; ``None`` when the boundary is not a set of simple loops
        (a vertex where two boundary edges start, or a dangling edge).
    """
    f = _faces(faces)
    a, b = half_edges(f)
    undirected, _ = edge_counts(f)
    on_boundary = undirected == 1
    starts, ends = a[on_boundary], b[on_boundary]
    if not len(starts):
        return []
    order = np.argsort(starts, kind="stable")
    sorted_starts = starts[order]
    if np.any(sorted_starts[1:] == sorted_starts[:-1]):
        return None  # two boundary edges leave one vertex
    at = np.minimum(np.searchsorted(sorted_starts, ends), len(starts) - 1)
    if not np.array_equal(sorted_starts[at], ends) or len(np.unique(ends)) != len(ends):
        return None  # an edge ends where no boundary edge starts, or two end at one vertex
    nxt = order[at]  # half-edge i is followed by half-edge nxt[i]: a permutation
    m = len(starts)
    graph = sparse.coo_matrix((np.ones(m, np.int8), (np.arange(m), nxt)), shape=(m, m))
    n_loops, loop = csgraph.connected_components(graph, directed=False)
    # The head of each loop is its first half-edge in face order (np.unique's first index).
    _, head = np.unique(loop, return_index=True)
    # Rank each half-edge by its distance from the head (Wyllie's pointer jumping): follow
    # predecessors, cut at the heads, and double the step until every pointer is at a head.
    prev = np.empty(m, np.int64)
    prev[nxt] = np.arange(m)
    prev[head] = head
    rank = np.where(prev == np.arange(m), 0, 1)
    while np.any(prev != prev[prev]):
        rank, prev = rank + rank[prev], prev[prev]
    loop_order = np.argsort(head)  # loops by first appearance
    position = np.empty(n_loops, np.int64)
    position[loop_order] = np.arange(n_loops)
    ordered = np.lexsort((rank, position[loop]))
    sizes = np.bincount(position[loop], minlength=n_loops)
    return [chunk.astype(np.int64) for chunk in np.split(starts[ordered], np.cumsum(sizes)[:-1])]
