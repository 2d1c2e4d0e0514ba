"""Undo/redo as a list of immutable snapshots of the editable state.

Snapshots are small (the control points and the motion settings, never the mesh or weights),
so storing whole states is simpler and safer than recording inverse operations.
"""

from __future__ import annotations

from typing import Generic, TypeVar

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
