"""Validate and clean a raw polygon soup into one oriented triangle surface (numpy + scipy).

Order matters: indices and coordinates are validated before anything indexes with them (VTK
filters crash later on out-of-range faces); welding happens before degenerate/duplicate faces
are found (unwelded STL has none until welded); orientation runs on the welded mesh so shared
edges are visible.
"""

from __future__ import annotations

import numpy as np
from scipy import sparse
from scipy.sparse import csgraph
from scipy.spatial import cKDTree

from medideform.core.topology import edges, used_mask, vertex_components
from medideform.errors import MeshLoadError

#: Vertices closer than this fraction of the bounding-box diagonal are one vertex. Far below any
#: real edge length (1e-6 of a 300 mm organ is 0.3 um) but above float32 round-off.
WELD_TOLERANCE_REL = 1e-6
#: Faces with an area below (this x diagonal)^2 are degenerate (collinear or coincident corners).
DEGENERATE_AREA_REL = 1e-9
#: Coordinates beyond this magnitude are rejected: 1e9 mm is 1000 km, no organ in any unit; such
#: values come from corrupt files and ruin every later tolerance (squared distances overflow
#: float32 in the renderer).
MAX_ABS_COORDINATE = 1e9
#: An open patch is flipped when its signed volume about its centroid is below
#: -OPEN_FLIP_VOLUME_REL x diagonal^3, so a nearly flat sheet is left as it is.
OPEN_FLIP_VOLUME_REL = 1e-4


def fmt(n: int) -> str:
    return f"{n:,}"


def _count(n: int, one: str, many: str) -> str:
    return f"{fmt(n)} {one if n == 1 else many}"


def validate(
    points: np.ndarray, offsets: np.ndarray, conn: np.ndarray, n_other: int, name: str
) -> None:
    """Raise ``MeshLoadError`` unless the raw geometry is safe to index and worth cleaning.

    Parameters
    ----------
    points : (N, 3) float64
    offsets : (M + 1,) int64
    conn : (K,) int64
    """
    n = len(points)
    n_polys = len(offsets) - 1
    if n == 0:
        raise MeshLoadError(f"{name} contains no vertices")
    if conn.size:
        hi, lo = int(conn.max()), int(conn.min())
        if hi >= n:
            raise MeshLoadError(
                f"{name}: faces reference vertex {hi} but the file has {fmt(n)} vertices"
            )
        if lo < 0:
            raise MeshLoadError(
                f"{name}: faces reference a negative vertex index ({lo}); the file is corrupt"
            )
    bad = ~np.isfinite(points).all(axis=1)
    if bad.any():
        first = int(np.argmax(bad))
        raise MeshLoadError(
            f"{name} has {_count(int(bad.sum()), 'vertex', 'vertices')} with NaN or infinite "
            f"coordinates (first: vertex {first})"
        )
    biggest = float(np.abs(points).max())
    if biggest > MAX_ABS_COORDINATE:
        raise MeshLoadError(
            f"{name} has coordinates up to {biggest:.3g}, beyond {MAX_ABS_COORDINATE:.0e} "
            f"(no organ is that large in any unit); the file is corrupt or badly scaled"
        )
    sizes = np.diff(offsets)
    if n_polys == 0 or not (sizes >= 3).any():
        if n_other:
            raise MeshLoadError(
                f"{name} holds only lines or points ({fmt(n_other)} cells), no surface polygons"
            )
        raise MeshLoadError(
            f"{name} holds {_count(n, 'vertex', 'vertices')} but no polygons: it is a point "
            "cloud, not a surface"
        )


def triangulate(offsets: np.ndarray, conn: np.ndarray) -> tuple[np.ndarray, int]:
    """Fan-triangulate polygons; returns triangles and the count of cells with < 3 corners.

    Returns
    -------
    tris : (T, 3) int64
    n_short : int
    """
    sizes = np.diff(offsets)
    ntri = np.maximum(sizes - 2, 0)
    if np.all(sizes == 3):
        return conn.reshape(-1, 3).astype(np.int64), 0
    poly = np.repeat(np.arange(len(sizes)), ntri)
    j = np.arange(int(ntri.sum())) - np.repeat(np.cumsum(ntri) - ntri, ntri) + 1
    base = offsets[:-1][poly]
    tris = np.column_stack([conn[base], conn[base + j], conn[base + j + 1]]).astype(np.int64)
    return tris, int((sizes < 3).sum())


def diagonal(points: np.ndarray) -> float:
    return float(np.linalg.norm(points.max(axis=0) - points.min(axis=0))) if len(points) else 0.0


def used_vertices(tris: np.ndarray, n_points: int) -> np.ndarray:
    """The vertex indices ``tris`` references, sorted (``np.unique(tris)``, from
    :func:`~medideform.core.topology.used_mask`). Indices must lie in ``[0, n_points)``."""
    return np.flatnonzero(used_mask(n_points, tris))


def exact_clusters(pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows of ``pts`` (N, 3) float that are equal (as numbers: -0.0 equals 0.0) share a label.

    Returns the distinct rows and each row's label (an index into them), like
    ``np.unique(pts, axis=0, return_inverse=True)`` up to the order of the labels, which the
    caller does not rely on; a lexicographic argsort is about 3x faster than that.
    """
    if not len(pts):
        return pts[:0], np.zeros(0, np.int64)
    order = np.lexsort((pts[:, 2], pts[:, 1], pts[:, 0]))
    s = pts[order]
    new = np.empty(len(s), bool)
    new[0] = True
    np.any(s[1:] != s[:-1], axis=1, out=new[1:])
    label = np.empty(len(s), np.int64)
    label[order] = np.cumsum(new) - 1
    return s[new], label


def weld(
    points: np.ndarray, tris: np.ndarray, tol: float, used: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, int]:
    """Merge vertices closer than ``tol`` and drop unreferenced ones.

    Parameters
    ----------
    points : (N, 3) float64
    tris : (T, 3) int64
    tol : float
        Absolute merge distance.
    used : (K,) int64, optional
        ``used_vertices(tris, len(points))``, when the caller has it.

    Returns
    -------
    points : (N', 3) float64
        One vertex per cluster (its first member), in order of first appearance in the file.
    tris : (T, 3) int64
    n_merged : int
        Referenced vertices merged into another one.
    """
    if used is None:
        used = used_vertices(tris, len(points))
    pts = points[used]
    # Exact duplicates first (cheap, and the bulk for STL), then near ones with a KD-tree.
    uniq, cluster = exact_clusters(pts)
    if tol > 0 and len(uniq) > 1:
        pairs = cKDTree(uniq).query_pairs(tol, output_type="ndarray")
        if len(pairs):
            graph = sparse.coo_matrix(
                (np.ones(len(pairs), np.int8), (pairs[:, 0], pairs[:, 1])),
                shape=(len(uniq), len(uniq)),
            )
            cluster = csgraph.connected_components(graph, directed=False)[1][cluster]
    n_clusters = int(cluster.max()) + 1
    first = np.full(n_clusters, len(cluster), np.int64)
    np.minimum.at(first, cluster, np.arange(len(cluster)))
    order = np.argsort(first, kind="stable")
    rank = np.empty(n_clusters, np.int64)
    rank[order] = np.arange(n_clusters)
    remap = np.full(len(points), -1, np.int64)
    remap[used] = rank[cluster]
    return pts[first[order]], remap[tris], len(used) - n_clusters


def drop_bad_faces(
    points: np.ndarray, tris: np.ndarray, diag: float
) -> tuple[np.ndarray, int, int]:
    """Remove degenerate and duplicate triangles; returns triangles, n_degenerate, n_duplicate."""
    a, b, c = tris[:, 0], tris[:, 1], tris[:, 2]
    repeated = (a == b) | (b == c) | (a == c)
    cross = np.cross(points[b] - points[a], points[c] - points[a])
    area2 = np.einsum("ij,ij->i", cross, cross)
    degenerate = repeated | (area2 <= (2 * (DEGENERATE_AREA_REL * diag) ** 2) ** 2)
    tris = tris[~degenerate]
    key = np.sort(tris, axis=1)
    n = int(key.max()) + 1 if len(key) else 1
    if n <= 2_000_000:  # n**3 < 2**63: one int64 key per face, several times faster
        _, first = np.unique((key[:, 0] * n + key[:, 1]) * n + key[:, 2], return_index=True)
    else:
        _, first = np.unique(key, axis=0, return_index=True)
    keep = np.sort(first)
    return tris[keep], int(degenerate.sum()), len(tris) - len(keep)


def compact(points: np.ndarray, tris: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Drop unreferenced vertices, keeping the order of the rest."""
    used = used_mask(len(points), tris)
    if used.all():
        return points, tris, 0
    remap = np.cumsum(used) - 1
    return points[used], remap[tris], int((~used).sum())


def keep_largest(points: np.ndarray, tris: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Keep the component with the most faces; returns points, triangles, components dropped."""
    labels = vertex_components(len(points), tris)
    face_label = labels[tris[:, 0]]
    counts = np.bincount(face_label)
    if len(counts) <= 1:
        return points, tris, 0
    best = int(np.argmax(counts))
    p, t, _ = compact(points, tris[face_label == best])
    return p, t, int((counts > 0).sum()) - 1


def orient(points: np.ndarray, tris: np.ndarray) -> tuple[np.ndarray, int, bool]:
    """Make winding consistent across manifold edges, then point each patch outward.

    Returns
    -------
    tris : (T, 3) int64
    n_reoriented : int
        Faces whose winding disagreed with their patch.
    flipped : bool
        Whether any patch was turned inside out to face outward.
    """
    t = len(tris)
    e = edges(tris)
    flat_edge = e.face_edge.ravel()
    face_of = np.repeat(np.arange(t), 3)
    # Direction of each corner edge relative to its sorted key (True when a < b as written).
    forward = (tris < np.roll(tris, -1, axis=1)).ravel()
    manifold = e.use[flat_edge] == 2
    idx = np.flatnonzero(manifold)
    order = idx[np.argsort(flat_edge[idx], kind="stable")]
    f1, f2 = face_of[order[0::2]], face_of[order[1::2]]
    # Two faces agree when they traverse the shared edge in opposite directions.
    same_dir = forward[order[0::2]] == forward[order[1::2]]
    n_nodes = t + 1  # node t is a virtual root tied to one face per patch
    graph = sparse.coo_matrix(
        (
            np.concatenate([same_dir, same_dir]).astype(np.int8) + 1,
            (np.concatenate([f1, f2]), np.concatenate([f2, f1])),
        ),
        shape=(n_nodes, n_nodes),
    ).tocsr()
    n_patch, patch = csgraph.connected_components(graph[:t, :t], directed=False)
    roots = np.unique(patch, return_index=True)[1]
    root_edges = sparse.coo_matrix(
        (np.ones(len(roots), np.int8), (np.full(len(roots), t), roots)), shape=(n_nodes, n_nodes)
    )
    graph = (graph + root_edges + root_edges.T).tocsr()
    bfs, pred = csgraph.breadth_first_order(graph, t, directed=False, return_predecessors=True)
    nodes = bfs[1:]
    rel = np.asarray(graph[nodes, pred[nodes]]).ravel() - 1  # 1 where a flip is needed
    rel[pred[nodes] == t] = 0
    # Each face's flip is the parity of the flips on its tree path to the root: pointer
    # jumping (log2 of the tree's depth rounds) instead of a Python loop over the faces.
    up = np.full(n_nodes, t, np.int64)
    up[nodes] = pred[nodes]
    parity = np.zeros(n_nodes, np.int8)
    parity[nodes] = rel
    while np.any(up != t):
        parity ^= parity[up]
        up = up[up]
    flip = parity[:t].astype(bool)
    tris = tris.copy()
    tris[flip] = tris[flip][:, [0, 2, 1]]
    n_reoriented = int(min(flip.sum(), t - flip.sum()))

    # Outward: signed volume per patch (about the patch centroid, exact for closed patches).
    flipped_any = False
    vol = patch_volumes(points, tris, patch, n_patch)
    closed = patch_closed(tris, patch, n_patch, e)
    threshold = np.zeros(n_patch)
    if not closed.all():  # the open patches' sizes (a pass over every corner, ~70 ms at 100k)
        size = patch_diagonals(points, tris, patch, n_patch)
        threshold = np.where(closed, 0.0, OPEN_FLIP_VOLUME_REL * size**3)
    inward = vol < -threshold
    if inward.any():
        sel = inward[patch]
        tris[sel] = tris[sel][:, [0, 2, 1]]
        flipped_any = True
    return tris, n_reoriented, flipped_any


def patch_diagonals(
    points: np.ndarray, tris: np.ndarray, patch: np.ndarray, n_patch: int
) -> np.ndarray:
    """Bounding-box diagonal of each face patch."""
    lo = np.full((n_patch, 3), np.inf)
    hi = np.full((n_patch, 3), -np.inf)
    corner_patch = np.repeat(patch, 3)
    corners = points[tris.ravel()]
    np.minimum.at(lo, corner_patch, corners)
    np.maximum.at(hi, corner_patch, corners)
    return np.linalg.norm(hi - lo, axis=1)


def patch_volumes(
    points: np.ndarray, tris: np.ndarray, patch: np.ndarray, n_patch: int
) -> np.ndarray:
    """Signed volume of each face patch about its own centroid (divergence theorem)."""
    centre = np.zeros((n_patch, 3))
    counts = np.bincount(patch, minlength=n_patch).astype(np.float64)
    q = points[tris]  # (M, 3 corners, 3)
    face_centres = q.mean(axis=1)
    for d in range(3):
        centre[:, d] = np.bincount(
            patch, weights=face_centres[:, d], minlength=n_patch
        ) / np.maximum(counts, 1)
    q -= centre[0] if n_patch == 1 else centre[patch][:, None, :]
    (x0, y0, z0), (x1, y1, z1), (x2, y2, z2) = (q[:, k].T for k in range(3))
    # The triple product a . (b x c), written out: np.cross and einsum cost twice as much.
    v = (x0 * (y1 * z2 - z1 * y2) + y0 * (z1 * x2 - x1 * z2) + z0 * (x1 * y2 - y1 * x2)) / 6.0
    return np.bincount(patch, weights=v, minlength=n_patch)


def patch_closed(tris: np.ndarray, patch: np.ndarray, n_patch: int, e=None) -> np.ndarray:
    """Whether each patch has no boundary edge (``e``: ``edges(tris)``, or of the same faces
    in any winding, when the caller has it)."""
    if e is None:
        e = edges(tris)
    boundary_face = (e.use[e.face_edge] == 1).any(axis=1)
    open_count = np.bincount(patch[boundary_face], minlength=n_patch)
    return open_count == 0


def signed_volume(points: np.ndarray, tris: np.ndarray) -> float:
    """Signed enclosed volume (positive when the normals point outward); exact when closed."""
    c = points.mean(axis=0)
    a, b, cc = points[tris[:, 0]] - c, points[tris[:, 1]] - c, points[tris[:, 2]] - c
    return float(np.einsum("ij,ij->i", a, np.cross(b, cc)).sum() / 6.0)
