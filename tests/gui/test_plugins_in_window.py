"""Hostile plugins in the window: a plugin that hangs or raises KeyboardInterrupt on import is
reported and skipped (the window starts), and a motion stuck mid-cycle is stopped at its time
limit with one message while the window keeps working."""

from __future__ import annotations

import gc
import sys
from pathlib import Path

import pytest
from PyQt5 import QtCore

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "plugins"))
from motion_helpers import GOOD, write  # noqa: E402

STUCK = GOOD.format(name="stuck").replace(
    "    out = rest_controls.copy()",
    "    if (t % PERIOD) > 0.5 * PERIOD:\n        while True:\n            pass\n"
    "    out = rest_controls.copy()",
)


@pytest.fixture
def hostile(tmp_path, monkeypatch):
    folder = write(
        tmp_path / "plugins",
        {
            "stuck": STUCK,
            "hangs": "while True:\n    pass\n",
            "interrupts": "raise KeyboardInterrupt\n",
        },
    )
    monkeypatch.setenv("MEDIDEFORM_PLUGIN_PATH", str(folder))
    monkeypatch.setenv("MEDIDEFORM_PLUGIN_TIMEOUT_S", "4")
    monkeypatch.setenv("MEDIDEFORM_MOTION_TIMEOUT_S", "0.5")
    return folder


def test_hostile_plugins_do_not_stop_the_window(qtbot, hostile, state_dir, liver, tmp_path):
    from gui_helpers import open_and_wait

    from medideform.gui.app import MainWindow
    from medideform.session import Session

    win = MainWindow(Session(cache_dir=tmp_path / "cache"), interactive=False)
    try:
        win.show()
        qtbot.waitExposed(win)
        skipped = {p.name: p.reason for p in win.session.motion_problems}
        assert set(skipped) == {"hangs", "interrupts"}
        assert "took longer than 4 s" in skipped["hangs"]
        assert "motion plugin(s) skipped" in win.statusBar().currentMessage()
        assert "stuck" in win.session.motion_names()
        assert "hangs" in win.session.motion_unavailable("hangs")

        open_and_wait(qtbot, win, liver, motion="stuck", suggested=True)
        period = win.session.period
        win.timeline.seek(0.1 * period)  # fine in the first half of the cycle
        n_errors = len(win.errors.messages)
        win.timeline.seek(0.75 * period)  # stuck here: stopped after 0.5 s, one message
        qtbot.waitUntil(lambda: len(win.errors.messages) > n_errors, timeout=30_000)
        assert "positions() ran longer than 0.5 s" in win.errors.messages[-1]
        assert not win.timeline.playing
        # The window still works: another motion plays.
        win.session.set_motion("breathing")
        win.timeline.seek(0.3 * win.session.period)
        qtbot.wait(200)
        assert win.session.motion.name == "breathing"
    finally:
        win.shutdown()
        win.close()
        win.deleteLater()
        QtCore.QCoreApplication.sendPostedEvents(None, QtCore.QEvent.DeferredDelete)
        gc.collect()
