"""The eight enclosing hull points and the inside-convex-hull test."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from medideform.core.constants import HULL_MARGIN, HULL_TOL


def hull_points(points: ArrayLike, margin: float = HULL_MARGIN) -> NDArray[np.float64]:
    """Eight corners of the axis-aligned bounding box of ``points``, enlarged by ``margin``.

    Parameters
    ----------
    points : (N, 3) float
        The mesh vertices.
    margin : float
        Enlargement of each side as a fraction of that side's length (a flat side uses the
        bounding-box diagonal instead, so the box never collapses).

    Returns
    -------
    (8, 3) float64
        Corners in binary order: bit 0 is x (min/max), bit 1 is y, bit 2 is z.
    """
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3 or len(p) == 0:
        raise ValueError(f"points must be a non-empty (N, 3) array, got shape {p.shape}")
    if margin <= 0 or not np.isfinite(margin):
        raise ValueError(f"margin must be positive, got {margin}")
    lo, hi = p.min(axis=0), p.max(axis=0)
    size = hi - lo
    diag = float(np.linalg.norm(size)) or 1.0
    pad = np.where(size > 1e-9 * diag, size, diag) * margin
    lo, hi = lo - pad, hi + pad
    corners = np.empty((8, 3))
    for k in range(8):
        corners[k] = [
            hi[0] if k & 1 else lo[0],
            hi[1] if k & 2 else lo[1],
            hi[2] if k & 4 else lo[2],
        ]
    return corners


def hull_facets(controls: ArrayLike) -> NDArray[np.float64]:
    """Facet planes of the convex hull of ``controls``.

    Parameters
    ----------
    controls : (n, 3) float, n >= 4, not all coplanar

    Returns
    -------
    (F, 4) float64
        Unit outward normal and offset per facet: ``n . x + d <= 0`` inside.
    """
    from scipy.spatial import ConvexHull, QhullError

    v = np.asarray(controls, dtype=np.float64)
    try:
        return np.ascontiguousarray(ConvexHull(v).equations)
    except QhullError as exc:
        raise ValueError(
            "the control points are flat or too few to enclose a volume; add points off their plane"
        ) from exc


def outside_hull_mask(points: ArrayLike, controls: ArrayLike) -> NDArray[np.bool_]:
    """True for each point not strictly inside the convex hull of ``controls``.

    Parameters
    ----------
    points : (N, 3) float
    controls : (n, 3) float, n >= 4, not all coplanar

    Returns
    -------
    (N,) bool
    """
    p = np.asarray(points, dtype=np.float64)
    v = np.asarray(controls, dtype=np.float64)
    eq = hull_facets(v)
    extent = float(np.linalg.norm(v.max(axis=0) - v.min(axis=0)))
    dist = p @ eq[:, :3].T + eq[:, 3]
    return (dist >= -HULL_TOL * extent).any(axis=1)
