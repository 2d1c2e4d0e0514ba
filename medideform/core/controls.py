"""Control points: the value the session edits and the control-point files hold.

A :class:`ControlPoints` is ``(points, labels, is_hull)`` in LPS millimetres. Its editing
methods (``added``, ``moved``, ``removed``, ``renamed``, ``labelled``) return a new value and
never change the one they are called on, so an undo snapshot can hold it as it is. Labels:
hull points ``H1..H8``; free points placed in the session ``P1, P2, ...`` (the lowest number
not in use); free points of a file without labels ``C1, C2, ...``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from medideform.core.errors import ControlsFileError, MedideformError
from medideform.core.labels import free_label, hull_label, hull_labels, next_free_label
from medideform.core.labels import free_labels as _free_labels

#: Hull points a mesh is wrapped in (the corners of its padded bounding box).
HULL_COUNT = 8
#: Fewest control points that can enclose a mesh (a tetrahedron).
MIN_CONTROLS = 4


def as_xyz(xyz: ArrayLike) -> NDArray[np.float64]:
    """One finite (x, y, z) as a (3,) float64 array."""
    p = np.asarray(xyz, dtype=np.float64).reshape(-1)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise MedideformError(f"a control point needs three finite coordinates, got {xyz!r}")
    return p


@dataclass
class ControlPoints:
    """Control points in LPS millimetres.

    Attributes
    ----------
    points : (n, 3) float64
        Positions.
    labels : list of str, length n
        Display labels (kept through files).
    is_hull : (n,) bool
        True for the automatically placed enclosing hull points.
    """

    points: NDArray[np.float64]
    labels: list[str] = field(default_factory=list)
    is_hull: NDArray[np.bool_] | None = None

    def __post_init__(self) -> None:
        pts = np.array(self.points, dtype=np.float64, copy=True)
        if pts.size == 0:
            pts = pts.reshape(0, 3)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise ControlsFileError(
                f"control points must be an (n, 3) array, got shape {pts.shape}"
            )
        if not np.isfinite(pts).all():
            bad = int(np.flatnonzero(~np.isfinite(pts).all(axis=1))[0])
            raise ControlsFileError(f"control point {bad + 1} has a non-finite coordinate")
        n = len(pts)
        labels = list(self.labels) if self.labels else _free_labels(n)
        if len(labels) != n:
            raise ControlsFileError(f"{len(labels)} labels for {n} control points")
        labels = [str(s) for s in labels]
        hull = np.zeros(n, dtype=bool) if self.is_hull is None else np.asarray(self.is_hull)
        if hull.shape != (n,):
            raise ControlsFileError(f"is_hull has shape {hull.shape}, expected ({n},)")
        self.points = pts
        self.labels = labels
        self.is_hull = hull.astype(bool, copy=True)

    @property
    def n(self) -> int:
        """Number of control points."""
        return len(self.points)

    @property
    def hull_indices(self) -> NDArray[np.intp]:
        """(h,) indices of the hull points, in order."""
        return np.flatnonzero(self.is_hull)

    @property
    def free_indices(self) -> NDArray[np.intp]:
        """(k,) indices of the free (user-placed) points, in order."""
        return np.flatnonzero(~self.is_hull)

    def copy(self) -> ControlPoints:
        """A deep copy."""
        return ControlPoints(self.points.copy(), list(self.labels), self.is_hull.copy())

    def with_hull(self, hull_pts: ArrayLike) -> ControlPoints:
        """A copy whose hull points are replaced by ``hull_pts`` (free points kept as they are).

        Parameters
        ----------
        hull_pts : (h, 3) float
            New hull positions, as many as there are hull points now. When there are none yet
            (a file of free points only), they are put first and labelled ``H1..Hh``.
        """
        h = np.asarray(hull_pts, dtype=np.float64)
        if h.ndim != 2 or h.shape[1] != 3:
            raise ControlsFileError(f"hull points must be an (h, 3) array, got shape {h.shape}")
        idx = self.hull_indices
        if len(idx) == 0:
            return ControlPoints.from_hull_and_free(h, self.points, free_labels=self.labels)
        if len(idx) != len(h):
            raise ControlsFileError(f"{len(h)} hull points given for {len(idx)} hull slots")
        out = self.copy()
        out.points[idx] = h
        if not np.isfinite(out.points).all():
            raise ControlsFileError("hull points must be finite")
        return out

    @classmethod
    def from_hull_and_free(
        cls,
        hull: ArrayLike,
        free: ArrayLike = (),
        *,
        free_labels: list[str] | None = None,
    ) -> ControlPoints:
        """Hull points first (labels ``H1..H8``), then free points (``C1..Ck`` unless given).

        Parameters
        ----------
        hull : (8, 3) float
        free : (k, 3) float
        free_labels : list of str, length k, optional
        """
        h = np.asarray(hull, dtype=np.float64).reshape(-1, 3)
        f = np.asarray(free, dtype=np.float64).reshape(-1, 3)
        labels = hull_labels(len(h))
        labels += list(free_labels) if free_labels else _free_labels(len(f))
        flags = np.r_[np.ones(len(h), bool), np.zeros(len(f), bool)]
        return cls(np.vstack([h, f]), labels, flags)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, ControlPoints):
            return NotImplemented
        return (
            self.points.shape == other.points.shape
            and bool(np.array_equal(self.points, other.points))
            and self.labels == other.labels
            and bool(np.array_equal(self.is_hull, other.is_hull))
        )

    # ------------------------------------------------------------------ editing (new values)
    def frozen(self) -> ControlPoints:
        """A copy whose arrays are read-only (what an undo snapshot holds)."""
        out = self.copy()
        out.points.setflags(write=False)
        out.is_hull.setflags(write=False)
        return out

    def check_index(self, i: int) -> int:
        """``i`` as an int, or MedideformError naming the valid range."""
        n = self.n
        i = int(i)
        if not 0 <= i < n:
            raise MedideformError(f"no control point {i}: there are {n} (0..{n - 1})")
        return i

    def next_label(self) -> str:
        """The first free-point label ``P1, P2, ...`` not in use."""
        return next_free_label(self.labels)

    def added(self, xyz: ArrayLike, label: str | None = None) -> ControlPoints:
        """A copy with one more free point at ``xyz`` (appended, labelled ``next_label()``)."""
        p = as_xyz(xyz)
        return ControlPoints(
            np.vstack([self.points, p]),
            [*self.labels, label or self.next_label()],
            np.r_[self.is_hull, False],
        )

    def moved(self, indices: Sequence[int], xyz: ArrayLike) -> ControlPoints:
        """A copy with the points ``indices`` at ``xyz`` ((k, 3), one row per index)."""
        idx = [self.check_index(i) for i in indices]
        p = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
        if len(p) != len(idx) or not np.all(np.isfinite(p)):
            raise MedideformError("give one finite (x, y, z) per moved control point")
        pts = self.points.copy()
        pts[idx] = p
        return ControlPoints(pts, list(self.labels), self.is_hull)

    def removed(self, i: int) -> ControlPoints:
        """A copy without free point ``i`` (a hull point cannot be removed)."""
        i = self.check_index(i)
        if self.is_hull[i]:
            raise MedideformError("hull points keep the mesh inside the controls; move it instead")
        keep = [k for k in range(self.n) if k != i]
        return ControlPoints(self.points[keep], [self.labels[k] for k in keep], self.is_hull[keep])

    def renamed(self, i: int, label: str) -> ControlPoints:
        """A copy where point ``i`` is labelled ``label`` (stripped, not empty)."""
        i = self.check_index(i)
        label = str(label).strip()
        if not label:
            raise MedideformError("a control point label cannot be empty")
        labels = list(self.labels)
        labels[i] = label
        return ControlPoints(self.points, labels, self.is_hull)

    def labelled(self) -> ControlPoints:
        """A copy whose empty labels are filled (hull ``H<k>``: its rank among the hull
        points; free ``P<k>``: its rank among the unlabelled free points), checked to hold
        enough points to enclose a mesh."""
        if self.n < MIN_CONTROLS:
            raise MedideformError(
                f"at least {MIN_CONTROLS} finite control points are needed to enclose the mesh"
            )
        labels, nfree = list(self.labels), 0
        hull = [bool(h) for h in self.is_hull]
        for k, label in enumerate(labels):
            if not label:
                if hull[k]:
                    labels[k] = hull_label(sum(hull[: k + 1]) - 1)
                else:
                    labels[k] = free_label(nfree)
                    nfree += 1
        return ControlPoints(self.points, labels, self.is_hull)
