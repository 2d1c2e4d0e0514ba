"""The session's undo history: snapshots of the editable state, and the live drag.

A :class:`Snapshot` holds the controls and the motion settings (never the mesh or weights), so
storing whole states is simpler and safer than recording inverse operations.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field, replace
from typing import Generic, TypeVar

import numpy as np
from psygnal import Signal

from medideform.core.controls import ControlPoints

#: Undo steps kept; older ones are dropped.
MAX_UNDO_STEPS = 500

S = TypeVar("S")


class History(Generic[S]):
    """A linear undo history: ``states[index]`` is the current state.

    Parameters
    ----------
    initial : S
        The state at the bottom of the history (nothing to undo).
    limit : int
        Most undo steps kept.
    """

    def __init__(self, initial: S, limit: int = MAX_UNDO_STEPS) -> None:
        self._states: list[S] = [initial]
        self._index = 0
        self._limit = limit

    def reset(self, state: S) -> None:
        """Forget everything; ``state`` becomes the only one."""
        self._states = [state]
        self._index = 0

    def push(self, state: S) -> None:
        """Record ``state`` as the result of a new edit; the redo branch is discarded."""
        del self._states[self._index + 1 :]
        self._states.append(state)
        if len(self._states) > self._limit + 1:
            del self._states[0]
        self._index = len(self._states) - 1

    @property
    def current(self) -> S:
        return self._states[self._index]

    @property
    def can_undo(self) -> bool:
        return self._index > 0

    @property
    def can_redo(self) -> bool:
        return self._index < len(self._states) - 1

    def undo(self) -> S | None:
        """Step back; the state to restore, or ``None`` when there is nothing to undo."""
        if not self.can_undo:
            return None
        self._index -= 1
        return self._states[self._index]

    def redo(self) -> S | None:
        """Step forward; the state to restore, or ``None`` when there is nothing to redo."""
        if not self.can_redo:
            return None
        self._index += 1
        return self._states[self._index]


@dataclass(frozen=True)
class Snapshot:
    """One undo step: the controls (read-only arrays) and the motion settings."""

    controls: ControlPoints
    motion_name: str | None = None
    motion_params: dict = field(default_factory=dict)
    tag: str = ""  # lets consecutive edits of one parameter coalesce into one undo step

    def but(self, **changes) -> Snapshot:
        """A copy with ``changes`` (controls frozen, parameters deep-copied, tag reset)."""
        changes.setdefault("tag", "")
        if "controls" in changes:
            changes["controls"] = changes["controls"].frozen()
        changes["motion_params"] = copy.deepcopy(changes.get("motion_params", self.motion_params))
        return replace(self, **changes)


EMPTY = Snapshot(ControlPoints(np.zeros((0, 3))).frozen())


class SessionHistory:
    """The current snapshot, the undo/redo steps before and after it, and the drag in progress.

    Signals
    -------
    changed(can_undo, can_redo)
        After every recorded step, undo, redo and the end of a drag.
    """

    changed = Signal(bool, bool)

    def __init__(self) -> None:
        self.current: Snapshot = EMPTY
        self._steps: History[Snapshot] = History(EMPTY)
        self._drag_start: Snapshot | None = None

    @property
    def dragging(self) -> bool:
        return self._drag_start is not None

    @property
    def can_undo(self) -> bool:
        return self._drag_start is None and self._steps.can_undo

    @property
    def can_redo(self) -> bool:
        return self._drag_start is None and self._steps.can_redo

    def announce(self) -> None:
        """Emit ``changed`` with the current undo/redo availability."""
        self.changed.emit(self.can_undo, self.can_redo)

    def reset(self, state: Snapshot) -> None:
        """Forget every step (a new mesh or session); ``state`` is current. Emits nothing."""
        self.current = state
        self._steps.reset(state)
        self._drag_start = None

    def commit(self, new: Snapshot) -> None:
        """Make ``new`` current and record it as one step (unless a drag is live, which
        records one step at its end). Emits nothing: the session announces after its events."""
        self.current = new
        if self._drag_start is None:
            top = self._steps.current
            if new.tag and top.tag == new.tag and self._steps.can_undo:
                # Same parameter edited again (a slider): replace the step instead of piling up.
                self._steps.undo()
            self._steps.push(new)

    def undo(self) -> Snapshot | None:
        """Step back; the snapshot now current, or None (nothing to undo, or a drag is live)."""
        if not self.can_undo:
            return None
        self.current = self._steps.undo()
        return self.current

    def redo(self) -> Snapshot | None:
        """Step forward; the snapshot now current, or None."""
        if not self.can_redo:
            return None
        self.current = self._steps.redo()
        return self.current

    def begin_drag(self) -> None:
        """Start a live drag: commits until ``end_drag`` collapse into one step."""
        if self._drag_start is None:
            self._drag_start = self.current

    def end_drag(self, commit: bool = True) -> Snapshot | None:
        """Finish the drag. ``commit``: record one step (if anything moved) and return None;
        otherwise return the snapshot from before the drag, for the session to restore."""
        start = self._drag_start
        if start is None:
            return None
        self._drag_start = None
        if not commit:
            self.current = start
            return start
        if self.current is not start:
            self._steps.push(self.current)
        return None
