"""The session's control points: the edits (each one undo step), the limits, the hand pose.

The value edited is :class:`~medideform.core.controls.ControlPoints` (its editing methods
return new values); this part checks the session's limits, records each edit in the history
and says what changed.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray
from psygnal import Signal

from medideform.core import OutsideHullError, hull_points, outside_hull_mask
from medideform.core.controls import HULL_COUNT, ControlPoints
from medideform.core.labels import free_labels
from medideform.errors import MedideformError, MotionError
from medideform.session.history import SessionHistory
from medideform.session.mesh import SessionMesh

#: Most control points a session holds (hull included): each adds a column to the weights and a
#: unit of work per vertex; 300k points once asked for 58 GiB.
MAX_CONTROLS = 2000


class SessionPose:
    """Hand-moved control positions ("deform by hand"): no undo step, the weights stay valid.

    Signals
    -------
    changed(indices)
        The posed positions of these controls changed.
    """

    changed = Signal(list)

    def __init__(self) -> None:
        self._pose: NDArray[np.float64] | None = None

    @property
    def is_set(self) -> bool:
        """True once controls were posed (until a reset or a change of the rest controls)."""
        return self._pose is not None

    def of(self, rest: NDArray[np.float64]) -> NDArray[np.float64]:
        """(n, 3) copy of the pose, ``rest`` (the rest controls) unless set."""
        return np.array(rest if self._pose is None else self._pose)

    def set(self, rest: NDArray[np.float64], indices: list[int], xyz: NDArray) -> None:
        pose = self.of(rest)
        pose[indices] = xyz
        self._pose = pose
        self.changed.emit(list(indices))

    def reset(self, n: int) -> None:
        """Back to the rest controls; announces all ``n`` controls."""
        self._pose = None
        self.changed.emit(list(range(n)))

    def forget(self) -> None:
        """Drop the pose silently (the rest controls it was made from changed)."""
        self._pose = None


class SessionControls:
    """Edits of the session's controls: one undo step each through ``history``.

    Parameters
    ----------
    mesh, history, pose : the session's parts
    on_change : callable(reason, indices)
        Called after every change of the rest controls, before the history is announced (the
        session makes the weights stale there).

    Signals
    -------
    changed(reason, indices)
        ``reason`` is "add", "move", "remove", "set", "undo" or "redo"; ``indices`` the controls
        concerned (all of them for "set", "undo", "redo").
    """

    changed = Signal(str, list)

    def __init__(
        self,
        mesh: SessionMesh,
        history: SessionHistory,
        pose: SessionPose,
        on_change: Callable[[str, list[int]], None],
    ) -> None:
        self._mesh = mesh
        self._history = history
        self._pose = pose
        self._on_change = on_change

    @property
    def value(self) -> ControlPoints:
        """The current controls (read-only arrays: copy before changing)."""
        return self._history.current.controls

    def announce(self, reason: str, indices: list[int]) -> None:
        """Say the rest controls changed: the pose goes, listeners and the session hear it."""
        # A pose belongs to the rest controls it was made from.
        self._pose.forget()
        self.changed.emit(reason, list(indices))
        self._on_change(reason, list(indices))

    def check_count(self, n: int) -> None:
        """MedideformError when ``n`` controls exceed ``MAX_CONTROLS`` (with the memory asked)."""
        if n <= MAX_CONTROLS:
            return
        need = ""
        if self._mesh.rest is not None:
            from medideform.io.outputs import format_bytes, matrix_bytes

            need = (
                f"; their weights for {len(self._mesh.rest)} vertices would need about "
                f"{format_bytes(matrix_bytes(len(self._mesh.rest), n))} of memory"
            )
        raise MedideformError(
            f"{n} control points are too many: the limit is "
            f"{MAX_CONTROLS} (hull points included){need}"
        )

    def _commit(self, cp: ControlPoints, reason: str, indices: list[int]) -> None:
        self.check_count(cp.n)
        self._history.commit(self._history.current.but(controls=cp))
        self.announce(reason, indices)
        if not self._history.dragging:
            self._history.announce()

    # ------------------------------------------------------------------ edits
    def add(self, xyz: ArrayLike, label: str | None = None) -> int:
        self._mesh.need()
        cp = self.value
        self._commit(cp.added(xyz, label), "add", [cp.n])
        return cp.n

    def move(self, indices: Sequence[int], xyz: ArrayLike) -> None:
        self._mesh.need()
        idx = [self.value.check_index(i) for i in indices]
        self._commit(self.value.moved(idx, xyz), "move", idx)

    def remove(self, i: int) -> None:
        i = self.value.check_index(i)
        self._commit(self.value.removed(i), "remove", [i])

    def rename(self, i: int, label: str) -> None:
        i = self.value.check_index(i)
        self._commit(self.value.renamed(i, label), "set", [i])

    def replace(self, cp: ControlPoints, reason: str = "set") -> None:
        """All controls become ``cp`` (empty labels filled: ``ControlPoints.labelled``)."""
        self._mesh.need()
        self.check_count(cp.n)
        cp = ControlPoints(cp.points, cp.labels, cp.is_hull).labelled()
        self._commit(cp, reason, list(range(cp.n)))

    def reset(self) -> None:
        """Back to the hull points only."""
        self._mesh.need()
        self._commit(
            ControlPoints.from_hull_and_free(hull_points(self._mesh.rest)),
            "set",
            list(range(HULL_COUNT)),
        )

    def suggested(self, motion) -> int:
        """Hull points plus ``motion``'s suggested free points (those inside the hull box), or
        the controls the motion brings; returns the free count."""
        self._mesh.need()
        rest = self._mesh.rest
        if motion is not None:
            own = motion.own_controls(self._history.current.motion_params)
            if own is not None:
                return self._own(motion, *own)
        hull = hull_points(rest)
        extra = np.zeros((0, 3))
        if motion is not None:
            suggested = motion.suggest_controls(np.array(rest))
            if suggested is not None:
                extra = np.asarray(suggested, dtype=np.float64).reshape(-1, 3)
        if len(extra):
            # A suggestion outside the hull box would make the weights fail: keep it inside.
            extra = extra[~outside_hull_mask(extra, hull)]
        labels = free_labels(len(extra))
        cp = ControlPoints.from_hull_and_free(hull, extra, free_labels=labels)
        self._commit(cp, "set", list(range(cp.n)))
        return len(extra)

    def _own(self, motion, points: NDArray, is_hull: NDArray, labels: list) -> int:
        # A learned motion brings the controls it was fitted with; they must enclose this mesh
        # (they do on the series' frame 0, not on another organ until it is transferred).
        rest = self._mesh.rest
        try:
            outside = int(outside_hull_mask(rest, points).sum())
        except ValueError as exc:
            raise MotionError(f"the motion's own control points are unusable: {exc}") from exc
        if outside:
            raise MotionError(
                f"{outside} of {len(rest)} mesh vertices lie outside the control points "
                f"that motion '{motion.name}' brings (it was made for another mesh); map it "
                "onto this mesh first with `medideform transfer`"
            )
        self.replace(ControlPoints(points, [s or "" for s in labels], is_hull))
        return int((~np.asarray(is_hull, dtype=bool)).sum())

    def check_inside(self) -> None:
        """Raise ``OutsideHullError`` when mesh vertices lie outside the controls' hull."""
        self._mesh.need()
        try:
            mask = outside_hull_mask(self._mesh.rest, self.value.points)
        except ValueError as exc:
            raise OutsideHullError(str(exc)) from exc
        n = int(mask.sum())
        if n:
            raise OutsideHullError(
                f"{n} of {len(mask)} mesh vertices lie outside the control points' hull; "
                "move the hull points outwards or reset the controls",
                np.flatnonzero(mask),
            )
