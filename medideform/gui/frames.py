"""The frame shown: the motion at the timeline's time drawn in the viewport, the plot's cursor."""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from medideform.gui.errors import ErrorReporter
from medideform.gui.plot import VolumePlot
from medideform.gui.state import WindowState
from medideform.gui.timeline import PANEL_INTERVAL_S, Timeline

if TYPE_CHECKING:
    from medideform.gui.viewport import Viewport
    from medideform.session import Session

log = logging.getLogger("medideform.gui")


class FramePresenter:
    """Draws the session's motion at a time: the organ, the control glyphs, the plot's cursor.

    Parameters
    ----------
    session : Session
        Samples the motion (``controls_at``) and measures a frame (``metrics``).
    state : WindowState
        ``closing`` and ``loading`` (nothing is drawn then); ``first_frame_s`` is set at the
        first animated frame after an open (``opened_at``).
    viewport : Viewport
        Draws the frame.
    timeline : Timeline
        Whether the motion plays.
    plot : VolumePlot
        Its cursor follows the time; without a measured curve, each frame adds a sample.
    errors : ErrorReporter
        A motion that fails stops playback and is said once.
    recording : callable
        True while a video is recorded (frames are drawn at full detail then).
    """

    def __init__(
        self,
        session: Session,
        state: WindowState,
        viewport: Viewport,
        timeline: Timeline,
        plot: VolumePlot,
        errors: ErrorReporter,
        recording: Callable[[], bool],
    ) -> None:
        self.session = session
        self.state = state
        self.viewport = viewport
        self.timeline = timeline
        self.plot = plot
        self.errors = errors
        self.recording = recording
        self._cursor_last = 0.0

    def live(self) -> bool:
        """Frames are drawn with the level-of-detail proxy: playing, and no video recording
        (the video is drawn by another process at full detail; the window matches it then)."""
        return self.timeline.playing and not self.recording()

    def show_time(self, t: float) -> None:
        """Show the motion at time ``t``: organ, control glyphs, plot cursor."""
        s, st, vp = self.session, self.state, self.viewport
        if st.closing or st.loading or not s.has_mesh or vp.dragging:
            return
        if vp.mode == "deform" and not self.timeline.playing:
            self.plot.set_cursor(t)
            return
        cpu = vp.cpu
        try:
            t0 = time.perf_counter()
            controls = s.controls_at(t)
            cpu["motion"] += time.perf_counter() - t0
            if s.weights_ready:
                # Playing: the viewport deforms and draws its level-of-detail proxy only.
                live = self.live()
                vp.live = live  # a recording may have started: full detail then
                pts = vp.show_deformed(controls, live=live)
                t0 = time.perf_counter()
                if self.plot.has_curve:
                    # The whole cycle is measured: no per-frame metrics; while playing the
                    # cursor moves at the timeline's panel rate (a repaint costs composition).
                    now = time.perf_counter()
                    if not live or now - self._cursor_last >= PANEL_INTERVAL_S:
                        self._cursor_last = now
                        self.plot.set_cursor(t)
                elif pts is not None:
                    self.plot_points(pts, t)
                cpu["metrics"] += time.perf_counter() - t0
            t0 = time.perf_counter()
            rendered = cpu["render"]
            vp.update_controls(controls)
            cpu["glyphs"] += time.perf_counter() - t0 - (cpu["render"] - rendered)
        except Exception as exc:  # a broken motion must not spin an error per frame
            self.timeline.set_playing(False)
            self.errors.report(exc)
            return
        if st.first_frame_s is None and st.opened_at is not None and s.weights_ready:
            st.first_frame_s = time.perf_counter() - st.opened_at
            log.info("first animated frame %.2f s after open", st.first_frame_s)

    def plot_points(self, pts: np.ndarray, t: float | None) -> None:
        """The plot's value for the mesh ``pts``: a sample at ``t``, or the current value."""
        try:
            m = self.session.metrics(pts)
        except Exception:
            return
        v = m.get("volume_change_pct")
        if v is None:
            v = m.get("mean_displacement_mm")
        if t is None:
            self.plot.current = v
            self.plot.update()
        else:
            self.plot.add_sample(t, v)
