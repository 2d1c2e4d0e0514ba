"""The timeline: play / pause, loop, speed, scrub over one cycle of the motion.

Playback is driven by a ``QTimer`` on the GUI thread (rendering must stay there); time advances
by the wall-clock time elapsed times the speed, so a slow frame never slows the motion down, it
only drops frames. The measured frames per second are shown next to the slider.
"""

from __future__ import annotations

import time

from PyQt5 import QtCore, QtWidgets

#: Timer interval: the display refreshes at most this often.
FRAME_INTERVAL_MS = 15
SLIDER_STEPS = 1000
SPEEDS = (0.1, 0.25, 0.5, 1.0, 2.0, 4.0)
#: Frames per second are averaged over this many seconds.
FPS_WINDOW_S = 1.0
#: While playing, the slider and the time label follow at most this often (seconds): every
#: repaint of a widget beside the 3D view costs the window's composition under software GL.
PANEL_INTERVAL_S = 0.1


class Timeline(QtWidgets.QWidget):
    """Play / pause / loop / speed / scrub.

    Signals
    -------
    timeChanged(float)   the current time in seconds (0 <= t < period)
    playingChanged(bool)
    """

    timeChanged = QtCore.pyqtSignal(float)
    playingChanged = QtCore.pyqtSignal(bool)

    def __init__(self, parent: QtWidgets.QWidget | None = None) -> None:
        super().__init__(parent)
        self.period = 1.0
        self.t = 0.0
        self.speed = 1.0
        self._last = 0.0
        self._frames: list[float] = []
        self.fps = 0.0
        self.frames_shown = 0
        self._panel_last = 0.0
        self._timer = QtCore.QTimer(self)
        self._timer.setInterval(FRAME_INTERVAL_MS)
        self._timer.setTimerType(QtCore.Qt.PreciseTimer)
        self._timer.timeout.connect(self._tick)

        lay = QtWidgets.QHBoxLayout(self)
        lay.setContentsMargins(6, 2, 6, 2)
        self.play_button = QtWidgets.QToolButton(self)
        self.play_button.setCheckable(True)
        self.play_button.setToolTip("Play / pause (Space)")
        self.play_button.setIcon(self.style().standardIcon(QtWidgets.QStyle.SP_MediaPlay))
        self.play_button.toggled.connect(self.set_playing)
        lay.addWidget(self.play_button)
        self.loop_box = QtWidgets.QCheckBox("Loop", self)
        self.loop_box.setChecked(True)
        self.loop_box.setToolTip("Start the cycle again at its end")
        lay.addWidget(self.loop_box)
        self.speed_box = QtWidgets.QComboBox(self)
        for s in SPEEDS:
            self.speed_box.addItem(f"{s:g}x", s)
        self.speed_box.setCurrentIndex(SPEEDS.index(1.0))
        self.speed_box.setToolTip("Playback speed (1x = real time)")
        self.speed_box.currentIndexChanged.connect(
            lambda _i: setattr(self, "speed", float(self.speed_box.currentData()))
        )
        lay.addWidget(self.speed_box)
        self.slider = QtWidgets.QSlider(QtCore.Qt.Horizontal, self)
        self.slider.setRange(0, SLIDER_STEPS - 1)
        self.slider.setToolTip("Scrub through one cycle")
        self.slider.valueChanged.connect(self._scrubbed)
        lay.addWidget(self.slider, 1)
        self.time_label = QtWidgets.QLabel(self)
        self.time_label.setMinimumWidth(150)
        lay.addWidget(self.time_label)
        self._show_time()

    @property
    def playing(self) -> bool:
        return self._timer.isActive()

    def set_period(self, period: float) -> None:
        self.period = max(float(period), 1e-6)
        self.t = self.t % self.period
        self._show_time()

    def set_playing(self, on: bool) -> None:
        on = bool(on)
        if on == self.playing:
            return
        if on:
            self._last = time.perf_counter()
            self._frames.clear()
            self._timer.start()
        else:
            self._timer.stop()
            self._sync_slider()  # it lagged by up to PANEL_INTERVAL_S while playing
        self.play_button.blockSignals(True)
        self.play_button.setChecked(on)
        self.play_button.blockSignals(False)
        icon = QtWidgets.QStyle.SP_MediaPause if on else QtWidgets.QStyle.SP_MediaPlay
        self.play_button.setIcon(self.style().standardIcon(icon))
        self.playingChanged.emit(on)

    def toggle(self) -> None:
        self.set_playing(not self.playing)

    def seek(self, t: float) -> None:
        """Go to time ``t`` seconds (wrapped into the cycle) and show it."""
        self.t = float(t) % self.period
        self._sync_slider()
        self.timeChanged.emit(self.t)

    def step(self, dt: float) -> None:
        """Advance by ``dt`` seconds of motion time, as one playback tick does."""
        t = self.t + dt
        if t >= self.period and not self.loop_box.isChecked():
            self.t = 0.0
            self.set_playing(False)
        else:
            self.t = t % self.period
        now = time.perf_counter()
        if not self.playing or now - self._panel_last >= PANEL_INTERVAL_S:
            self._panel_last = now
            self._sync_slider()
        self.timeChanged.emit(self.t)

    def _tick(self) -> None:
        now = time.perf_counter()
        dt = (now - self._last) * self.speed
        self._last = now
        self._frames.append(now)
        while self._frames and now - self._frames[0] > FPS_WINDOW_S:
            self._frames.pop(0)
        if len(self._frames) > 1:
            self.fps = (len(self._frames) - 1) / (self._frames[-1] - self._frames[0])
        self.frames_shown += 1
        self.step(dt)

    def _sync_slider(self) -> None:
        self.slider.blockSignals(True)
        self.slider.setValue(int(self.t / self.period * SLIDER_STEPS) % SLIDER_STEPS)
        self.slider.blockSignals(False)
        self._show_time()

    def _scrubbed(self, value: int) -> None:
        self.t = value / SLIDER_STEPS * self.period
        self._show_time()
        self.timeChanged.emit(self.t)

    def _show_time(self) -> None:
        fps = f"  {self.fps:4.0f} fps" if self.playing and self.fps else ""
        self.time_label.setText(f"{self.t:6.3f} / {self.period:.3f} s{fps}")
