"""A small live plot of the volume change over one cycle (QPainter; no plotting library).

The curve over a whole cycle comes from the session's metrics, computed on a worker when the
weights or the motion change; while playing, the window adds each shown frame's value, so the
curve also fills in live. A cursor marks the current time; for the heartbeat the ejection
fraction produced is shown next to the one requested.
"""

from __future__ import annotations

import numpy as np
from PyQt5 import QtCore, QtGui, QtWidgets

#: Live samples are binned into this many slots per cycle.
LIVE_BINS = 240
CURVE_COLOR = QtGui.QColor(255, 140, 60)
LIVE_COLOR = QtGui.QColor(255, 200, 120)
CURSOR_COLOR = QtGui.QColor(90, 200, 255)
MARGIN = 34


class VolumePlot(QtWidgets.QWidget):
    """Volume change (%) against time over one cycle."""

    def __init__(self, parent: QtWidgets.QWidget | None = None) -> None:
        super().__init__(parent)
        self.setMinimumSize(260, 150)
        self.period = 1.0
        self.times = np.zeros(0)
        self.values = np.zeros(0)
        self.live = np.full(LIVE_BINS, np.nan)
        self.cursor = 0.0
        self.current: float | None = None
        self.title = "volume change"
        self.note = ""
        self.ylabel = "%"

    def clear(self, period: float | None = None, note: str = "") -> None:
        if period is not None:
            self.period = max(float(period), 1e-6)
        self.times = np.zeros(0)
        self.values = np.zeros(0)
        self.live[:] = np.nan
        self.current = None
        self.note = note
        self.update()

    def set_curve(self, times: np.ndarray, values: np.ndarray) -> None:
        self.times = np.asarray(times, dtype=float)
        self.values = np.asarray(values, dtype=float)
        self.update()

    def add_sample(self, t: float, value: float | None) -> None:
        self.cursor = float(t)
        self.current = value
        if value is not None and np.isfinite(value):
            k = int((t % self.period) / self.period * LIVE_BINS) % LIVE_BINS
            self.live[k] = value
        self.update()

    @property
    def has_curve(self) -> bool:
        return len(self.times) > 1

    def set_cursor(self, t: float) -> None:
        """Move the cursor; with a full curve, the current value is read off it."""
        self.cursor = float(t)
        if self.has_curve:
            self.current = float(np.interp(self.cursor % self.period, self.times, self.values))
        self.update()

    def _range(self) -> tuple[float, float]:
        vals = [v for v in (self.values, self.live[np.isfinite(self.live)]) if len(v)]
        if not vals:
            return -1.0, 1.0
        allv = np.concatenate(vals)
        lo, hi = float(min(allv.min(), 0.0)), float(max(allv.max(), 0.0))
        if hi - lo < FLAT_RANGE:  # no motion: rounding noise, not a curve to magnify
            return -1.0, 1.0
        pad = 0.1 * (hi - lo)
        return lo - pad, hi + pad

    def paintEvent(self, _event: QtGui.QPaintEvent) -> None:  # noqa: N802 - Qt API
        p = QtGui.QPainter(self)
        p.setRenderHint(QtGui.QPainter.Antialiasing)
        pal = self.palette()
        p.fillRect(self.rect(), pal.color(QtGui.QPalette.Base))
        w, h = self.width(), self.height()
        x0, x1, y0, y1 = MARGIN, w - 8, 20, h - 18
        lo, hi = self._range()

        def X(t: float) -> float:
            return x0 + (x1 - x0) * (t / self.period)

        def Y(v: float) -> float:
            return y1 - (y1 - y0) * (v - lo) / (hi - lo)

        text = pal.color(QtGui.QPalette.Text)
        p.setPen(QtGui.QPen(text.darker(150) if text.lightness() > 128 else text.lighter(250), 1))
        p.drawRect(QtCore.QRectF(x0, y0, x1 - x0, y1 - y0))
        p.drawLine(QtCore.QPointF(x0, Y(0.0)), QtCore.QPointF(x1, Y(0.0)))
        p.setPen(text)
        font = p.font()
        font.setPointSizeF(max(7.0, font.pointSizeF() * 0.85))
        p.setFont(font)
        p.drawText(QtCore.QPointF(4, y0 + 8), axis_label(hi, hi - lo))
        p.drawText(QtCore.QPointF(4, y1), axis_label(lo, hi - lo))
        p.drawText(QtCore.QPointF(x0, h - 4), "0 s")
        p.drawText(QtCore.QPointF(x1 - 40, h - 4), f"{self.period:.2f} s")
        cur = "" if self.current is None else f"   now {self.current:+.1f} %"
        p.drawText(QtCore.QPointF(x0, 14), f"{self.title} ({self.ylabel}){cur}")
        if self.note:  # bottom right, where the curves of both motions leave room
            fm = p.fontMetrics()
            p.drawText(QtCore.QPointF(x1 - 6 - fm.horizontalAdvance(self.note), y1 - 6), self.note)

        if len(self.times) > 1:
            path = QtGui.QPainterPath(QtCore.QPointF(X(self.times[0]), Y(self.values[0])))
            for t, v in zip(self.times[1:], self.values[1:], strict=False):
                path.lineTo(X(t), Y(v))
            p.setPen(QtGui.QPen(CURVE_COLOR, 2))
            p.drawPath(path)
        ok = np.isfinite(self.live)
        if ok.any():
            p.setPen(QtGui.QPen(LIVE_COLOR, 3))
            for k in np.flatnonzero(ok):
                t = (k + 0.5) / LIVE_BINS * self.period
                p.drawPoint(QtCore.QPointF(X(t), Y(self.live[k])))
        p.setPen(QtGui.QPen(CURSOR_COLOR, 1.5))
        xc = X(self.cursor % self.period)
        p.drawLine(QtCore.QPointF(xc, y0), QtCore.QPointF(xc, y1))
        p.end()


#: A plotted range smaller than this (percent) is rounding noise: the axis shows -1..+1.
FLAT_RANGE = 1e-6


def axis_label(value: float, span: float) -> str:
    """An axis end with as many decimals as the plotted range needs (a breathing organ's volume
    changes by tenths of a percent: "+0.4", not "+0"; a heartbeat's by tens: "-66")."""
    import math

    decimals = 0 if span >= 10 or span <= 0 else min(3, 1 - math.floor(math.log10(span)))
    text = f"{value:+.{decimals}f}"
    return "0" if float(text) == 0 else text
