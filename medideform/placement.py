"""Where suggested controls may stand: far enough off the surface that they cannot pull a dent.

A control close to the mesh dominates the weights of the few vertices next to it, so when it
moves differently from the controls around it those vertices follow it alone and the surface
gets a crater (or a pimple) the size of the gap. Standing each control off the surface by a
margin tied to the organ's local thickness spreads its pull over a patch at least that wide.
Used by the built-in motions' ``suggest_controls``; numpy and scipy only (it stays outside
``core``, which is numpy and numba).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

#: Each step moves a control this factor farther from its origin (5 %: fine enough that a
#: control stops close to its margin, coarse enough that few steps reach any margin).
STANDOFF_GROWTH = 1.05
#: Most steps (1.05^60 ~ 19x the starting distance: any organ's margin is reached first).
STANDOFF_STEPS = 60


def stand_off(
    controls: ArrayLike,
    origins: ArrayLike,
    mesh_points: ArrayLike,
    margin: ArrayLike,
    *,
    groups: ArrayLike | None = None,
    box: tuple[ArrayLike, ArrayLike] | None = None,
    growth: float = STANDOFF_GROWTH,
    max_steps: int = STANDOFF_STEPS,
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Controls pushed outward along the ray from their origin until each clears the mesh.

    Every control ends at least ``margin`` from every mesh vertex, unless the next step would
    leave ``box`` (then it keeps its last position inside and is reported as not clear, for
    the caller to drop). The controls of one group scale together about their origins, so a
    ring around one centre stays a ring of one radius.

    Parameters
    ----------
    controls : (m, 3) float
        Proposed positions, outside or on the surface.
    origins : (m, 3) float
        A point inside the organ per control (a centroid, a point on the centre line).
    mesh_points : (N, 3) float
        Vertices of the surface (dense enough that the nearest vertex stands for the surface).
    margin : (m,) or scalar float
        Smallest distance to the surface each control must keep, in mesh units.
    groups : (m,) int, optional
        Controls with the same label move by the same factor (default: each on its own).
    box : ((3,), (3,)) float, optional
        Lower and upper corners no control may cross (e.g. the hull's box).
    growth : float > 1
    max_steps : int

    Returns
    -------
    positions : (m, 3) float64
    clear : (m,) bool
        True where the control keeps its margin.
    """
    c = np.array(controls, dtype=np.float64).reshape(-1, 3)
    o = np.broadcast_to(np.asarray(origins, dtype=np.float64), c.shape)
    need = np.broadcast_to(np.asarray(margin, dtype=np.float64), (len(c),))
    label = (
        np.arange(len(c))
        if groups is None
        else np.unique(np.asarray(groups), return_inverse=True)[1].reshape(-1)
    )
    if len(c) == 0:
        return c, np.ones(0, dtype=bool)
    tree = cKDTree(np.asarray(mesh_points, dtype=np.float64))
    lo, hi = (
        (None, None)
        if box is None
        else (np.asarray(box[0], dtype=np.float64), np.asarray(box[1], dtype=np.float64))
    )
    active = np.ones(label.max() + 1, dtype=bool)
    for _ in range(max_steps):
        near, _ = tree.query(c)
        short = np.zeros_like(active)
        np.logical_or.at(short, label, near < need)
        move = active & short
        if not move.any():
            break
        step = move[label]
        trial = c.copy()
        trial[step] = o[step] + growth * (c[step] - o[step])
        if lo is not None:
            outside = np.zeros_like(active)
            np.logical_or.at(outside, label, np.any((trial < lo) | (trial > hi), axis=1))
            # A group that would leave the box stays where it is, for good.
            active &= ~(move & outside)
            step &= active[label]
        c[step] = trial[step]
    near, _ = tree.query(c)
    return c, near >= need
