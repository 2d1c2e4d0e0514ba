"""The window's parts on a real window: the autosaver, the file controller, the one background
task, the edit controller and the recent-files menu."""

from __future__ import annotations

import hashlib
import json

import numpy as np
from gui_helpers import open_and_wait
from PyQt5 import QtCore


def test_autosaver_writes_its_slot_and_clears_it(qtbot, window, liver) -> None:
    open_and_wait(qtbot, window, liver)
    saver, s = window.autosaver, window.session
    assert not window.state.dirty and saver.autosave() is None  # nothing changed: no write
    s.add_control(s.rest_points.mean(axis=0), label="tumour")
    assert window.state.dirty  # the session's "controls" event reached the shared state
    path = saver.autosave()
    assert path == saver.slot.session and path.is_file()
    assert not window.state.dirty
    saved = json.loads(path.read_text(encoding="utf-8"))  # another reader: plain JSON
    assert "tumour" in json.dumps(saved)
    record = json.loads((saver.slot.path / "running.json").read_text(encoding="utf-8"))
    assert record["mesh"] == str(s.mesh_path) and record["origin"] is None
    assert saver.autosave() is None  # saved already
    slot = saver.slot.path
    saver.stop()  # a clean exit deletes the slot
    assert not slot.exists() and saver.slot is None


def test_file_controller_saves_next_to_never_over_the_mesh(qtbot, window, liver) -> None:
    open_and_wait(qtbot, window, liver)
    before = hashlib.sha256(liver.read_bytes()).hexdigest()
    saved = []
    window.files.saved.connect(lambda: saved.append(True))
    # A session named like the mesh gets the session suffix: it lands beside the mesh.
    assert window.files.save_session_to(liver)
    out = liver.with_name(liver.name + ".mdf.json")
    assert out.is_file() and window.state.path == out and saved == [True]
    assert window.files.recent.files()[0] == str(out.resolve())
    # Exporting the frame over the opened mesh is refused, in one line, and the mesh is intact.
    assert not window.exports.export_frame_to(liver)
    assert "refusing to overwrite the input" in window.errors.messages[-1]
    assert hashlib.sha256(liver.read_bytes()).hexdigest() == before
    # The saved session reads back in a new session with the same controls.
    from medideform.session import Session

    again = Session(cache_dir=False)
    again.open_session(out)
    np.testing.assert_allclose(again.controls.points, window.session.controls.points)


def test_one_background_task_at_a_time(qtbot, window, liver, tmp_path) -> None:
    open_and_wait(qtbot, window, liver, motion="breathing", suggested=True)
    qtbot.waitUntil(lambda: window.session.weights_ready and not window.weights.busy)
    first = window.exports.export_series_to(tmp_path / "a", "vtp", fps=4, cycles=1.0)
    assert first is not None and window.status.task is first
    assert window.status.cancel_button.isEnabled()
    # The first export's end is handled on this thread: until then every other task waits.
    assert window.exports.export_series_to(tmp_path / "b", "vtp", fps=4) is None
    assert "already running" in window.statusBar().currentMessage()
    assert window.learn.learn_motion_from([liver, liver], tmp_path / "m.json") is None
    assert "Another task" in window.statusBar().currentMessage()
    qtbot.waitUntil(lambda: window.status.task is None, timeout=60_000)
    frames = len(window.session.frame_times(fps=4, cycles=1.0))
    assert len(list((tmp_path / "a").glob("*.vtp"))) == frames
    assert not (tmp_path / "b").exists()
    assert not window.status.cancel_button.isEnabled()


def test_curve_controller_measures_again_when_the_motion_changes(qtbot, window, liver) -> None:
    open_and_wait(qtbot, window, liver, motion="breathing", suggested=True)
    curve = window.curve

    def measured() -> bool:
        return curve.worker is None and bool(curve.key) and len(window.plot.values) > 0

    qtbot.waitUntil(measured, timeout=60_000)
    key, before = curve.key, np.ptp(window.plot.values)
    assert before > 0.1  # breathing changes the enclosed volume (%)
    window.motion_dock.set_param("excursion", 2 * window.session.motion_params["excursion"])
    qtbot.waitUntil(lambda: measured() and curve.key != key, timeout=60_000)
    assert np.ptp(window.plot.values) > 1.5 * before  # twice the excursion: a larger change


def test_edit_controller_mode_buttons_follow(qtbot, window, liver) -> None:
    assert not window.acts.save.isEnabled() and not window.acts.modes["deform"].isEnabled()
    open_and_wait(qtbot, window, liver, motion="breathing", suggested=True)
    assert window.acts.save.isEnabled() and window.acts.modes["deform"].isEnabled()
    window.play(True)
    window.edit.set_mode("deform")  # the pose is edited with the motion paused
    assert window.acts.modes["deform"].isChecked() and not window.timeline.playing
    assert window.viewport.mode == "deform"
    window.acts.modes["select"].trigger()
    assert window.viewport.mode == "select" and window.acts.modes["select"].isChecked()


def test_recent_files_keep_the_newest_eight(qtbot, tmp_path) -> None:
    from PyQt5 import QtWidgets

    from medideform.gui.files import MAX_RECENT, RecentFiles

    parent = QtWidgets.QWidget()
    qtbot.addWidget(parent)
    settings = QtCore.QSettings(str(tmp_path / "s.ini"), QtCore.QSettings.IniFormat)
    opened = []
    recent = RecentFiles(settings, opened.append, parent)
    assert recent.files() == [] and not recent.menu.isEnabled()
    paths = [tmp_path / f"m{i}.stl" for i in range(MAX_RECENT + 2)]
    for p in paths:
        recent.add(p)
    recent.add(paths[3])  # opened again: first, not twice
    expected = [str(paths[3].resolve())] + [
        str(p.resolve()) for p in reversed(paths) if p != paths[3]
    ][: MAX_RECENT - 1]
    assert recent.files() == expected
    # Read back through a new settings object: the list survives a restart.
    again = QtCore.QSettings(str(tmp_path / "s.ini"), QtCore.QSettings.IniFormat)
    assert RecentFiles(again, opened.append, parent).files() == expected
    actions = recent.menu.actions()
    assert [a.text() for a in actions] == [p.rsplit("/", 1)[1] for p in expected]
    actions[1].trigger()
    assert opened == [expected[1]]
