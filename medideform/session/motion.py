"""The session's motion: the plugin registry, the motion chosen, its parameters, sampling in time.

The parameters live in the undo snapshot with the controls (one history for both); this part
validates them through the plugin and says when they change.
"""

from __future__ import annotations

import copy
import math
from typing import Any

import numpy as np
from numpy.typing import NDArray
from psygnal import Signal

from medideform.core.motion import Motion
from medideform.errors import MedideformError, MotionError
from medideform.limits import MAX_FRAMES
from medideform.session.history import SessionHistory, Snapshot

#: Period used for timelines when no motion is chosen, in seconds.
DEFAULT_PERIOD_S = 1.0
#: Most frames one animation or export samples (cycles x period x fps, or --frames).
#: The motion ``Session.add_keyframe`` records poses into (it has the ``record`` hook).
RECORDING_MOTION = "keyframes"


def validated(motion: Motion, params: dict) -> dict:
    """``motion.validate(params)``; any refusal is a ``MotionError`` (one line)."""
    try:
        return dict(motion.validate(params))
    except MedideformError as exc:
        if isinstance(exc, MotionError):
            raise
        raise MotionError(str(exc)) from exc


class SessionMotion:
    """The motion chosen (by name, from the plugins discovered) and its parameters.

    Signals
    -------
    changed(name, params)
        The motion or a parameter changed (``name`` None: no motion); ``params`` a copy.
    """

    changed = Signal(object, dict)

    def __init__(self, history: SessionHistory) -> None:
        self._history = history
        self._table: dict[str, Motion] | None = None
        self._problems: list = []

    # ------------------------------------------------------------------ registry
    def table(self) -> dict[str, Motion]:
        """The motions that loaded, by name (discovered once, on first use)."""
        if self._table is None:
            from medideform.plugins import discover_motions

            found, problems = discover_motions()
            self._table = dict(found)
            self._problems = list(problems)
        return self._table

    @property
    def problems(self) -> list:
        """The plugins that were skipped (``PluginProblem``: name, reason, source)."""
        self.table()
        return list(self._problems)

    def unavailable(self, name: str) -> str | None:
        """Why the motion ``name`` cannot be used (one line), or None if it can."""
        from medideform.plugins import unavailable_reason

        table = self.table()
        motion = table.get(name)
        if motion is not None:
            return motion.stopped
        return unavailable_reason(name, table, self._problems)

    def get(self, name: str) -> Motion:
        table = self.table()
        if name not in table:
            raise MotionError(self.unavailable(name))
        return table[name]

    # ------------------------------------------------------------------ the choice
    @property
    def current(self) -> Motion | None:
        name = self._history.current.motion_name
        return None if name is None else self.get(name)

    @property
    def params(self) -> dict:
        """A copy of the current motion's validated parameters."""
        return copy.deepcopy(self._history.current.motion_params)

    def announce(self, state: Snapshot | None = None) -> None:
        st = self._history.current if state is None else state
        self.changed.emit(st.motion_name, copy.deepcopy(st.motion_params))

    def _commit(self, name: str | None, params: dict, tag: str = "") -> None:
        st = self._history.current
        self._history.commit(st.but(motion_name=name, motion_params=params, tag=tag))
        self.announce()
        if not self._history.dragging:
            self._history.announce()

    def choose(self, name: str | None, params: dict | None = None) -> None:
        """Choose a motion (``None``: none) with ``params`` overriding its defaults (one step)."""
        if name is None:
            self._commit(None, {})
        else:
            self._commit(name, validated(self.get(name), dict(params or {})))

    def set_param(self, key: str, value: Any) -> None:
        """Change one parameter (consecutive edits of the same key are one undo step)."""
        motion = self.current
        if motion is None:
            raise MotionError("choose a motion before setting its parameters")
        params = dict(self._history.current.motion_params)
        params[key] = value
        st = self._history.current
        self._commit(st.motion_name, validated(motion, params), tag=f"param:{key}")

    def record(self, t: float, pose: NDArray[np.float64]) -> None:
        """Record ``pose`` at ``t`` into the recording motion (chosen if another is); one step."""
        motion = self.get(RECORDING_MOTION)
        st = self._history.current
        params = dict(st.motion_params) if st.motion_name == motion.name else {}
        try:
            full = motion.record(params, float(t), pose)
        except MotionError:
            raise
        except MedideformError as exc:
            raise MotionError(str(exc)) from exc
        self._commit(motion.name, full)

    # ------------------------------------------------------------------ time
    @property
    def period(self) -> float:
        """Seconds per cycle of the current motion (``DEFAULT_PERIOD_S`` without one)."""
        motion = self.current
        if motion is None:
            return DEFAULT_PERIOD_S
        return float(motion.period(self._history.current.motion_params))

    def positions(self, st: Snapshot, t: float, params: dict) -> NDArray[np.float64]:
        """(n, 3) controls of ``st`` at time ``t`` played with ``params`` (rest without motion)."""
        cp = st.controls
        if st.motion_name is None:
            return np.array(cp.points)
        pos = self.get(st.motion_name).positions(
            np.array(cp.points), np.array(cp.is_hull), float(t), params
        )
        pos = np.asarray(pos, dtype=np.float64)
        if pos.shape != cp.points.shape:
            raise MotionError(
                f"motion {st.motion_name!r} returned {pos.shape} positions for "
                f"{len(cp.points)} controls"
            )
        return pos

    def frame_times(
        self, fps: float = 30, cycles: float = 1.0, frames: int | None = None
    ) -> NDArray[np.float64]:
        """(F,) frame times in seconds: frame 0 is t = 0 (rest), the loop end is excluded.

        Without ``frames`` the count is ``round(cycles * period * fps)``; with it exactly
        ``frames`` samples span the ``cycles`` uniformly, so the video loops seamlessly.
        """
        if not (fps > 0 and math.isfinite(fps)):
            raise MedideformError(f"fps must be a positive number, got {fps}")
        if not (cycles > 0 and math.isfinite(cycles)):
            raise MedideformError(f"cycles must be a positive number, got {cycles}")
        period = self.period
        duration = cycles * period
        if frames is None:
            wanted = duration * fps
            if not wanted <= MAX_FRAMES:
                raise MedideformError(
                    f"{cycles:g} cycles x {period:g} s x {fps:g} fps would be {wanted:,.0f} "
                    f"frames; the limit is {MAX_FRAMES:,}: lower the frame rate or the cycles"
                )
            n = max(1, int(round(wanted)))
        else:
            n = int(frames)
            if not 1 <= n <= MAX_FRAMES:
                raise MedideformError(f"frames must be from 1 to {MAX_FRAMES:,}, got {frames}")
        return np.arange(n, dtype=np.float64) * (duration / n)
