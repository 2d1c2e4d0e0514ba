"""A user's journey through the real window: open, place points three ways, drag, undo, compute,
play, deform, export, record, save and reopen. Outcomes are checked with independent readers
(VTK for meshes, imageio for video), never through the code under test."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest
import vtk
from gui_helpers import open_and_wait, wait_weights
from PyQt5 import QtCore
from PyQt5.QtTest import QTest

OFFSET_MM = 6.0


def _signed_distance(points: np.ndarray, faces: np.ndarray, q: np.ndarray) -> float:
    """Signed distance of ``q`` to the surface by VTK's implicit distance (positive outside)."""
    pts = vtk.vtkPoints()
    for p in points:
        pts.InsertNextPoint(*p)
    cells = vtk.vtkCellArray()
    for f in faces:
        cells.InsertNextCell(3, [int(i) for i in f])
    pd = vtk.vtkPolyData()
    pd.SetPoints(pts)
    pd.SetPolys(cells)
    dist = vtk.vtkImplicitPolyDataDistance()
    dist.SetInput(pd)
    return float(dist.EvaluateFunction(*q))


def _click(win, x: float, y: float) -> None:
    """A real left click on the 3D view at VTK display pixel (x, y) (origin bottom-left)."""
    w = win.viewport.plotter
    pos = QtCore.QPoint(int(round(x)), int(round(w.height() - 1 - y)))
    QTest.mouseClick(w, QtCore.Qt.LeftButton, QtCore.Qt.NoModifier, pos)


def _read_vtp(path: Path) -> np.ndarray:
    r = vtk.vtkXMLPolyDataReader()
    r.SetFileName(str(path))
    r.Update()
    out = r.GetOutput()
    from vtk.util.numpy_support import vtk_to_numpy

    return vtk_to_numpy(out.GetPoints().GetData()).astype(np.float64)


def test_journey(qtbot, window, liver, tmp_path):
    win, s, vp = window, window.session, window.viewport
    open_and_wait(qtbot, win, liver)
    assert len(s.controls.points) == 8 and all(s.controls.is_hull)
    assert vp.mesh.n_points == len(s.rest_points) == 5008
    assert "vertices" in win.views.report_view.toPlainText()
    assert win.points_dock.table.rowCount() == 8
    rest = np.array(s.rest_points)
    diag = float(np.linalg.norm(rest.max(0) - rest.min(0)))

    # 1. On the surface with an offset, through a real mouse click and VTK's cell picker.
    win.edit.set_mode("surface")
    win.acts.offset_box.setValue(OFFSET_MM)
    centre = rest.mean(axis=0)
    x, y = vp.world_to_display(centre)
    hit = vp.pick_surface(x, y)
    assert hit is not None
    _click(win, x, y)
    qtbot.waitUntil(lambda: len(s.controls.points) == 9, timeout=5000)
    p_surface = s.controls.points[8]
    d = _signed_distance(rest, np.asarray(s.faces), p_surface)
    assert abs(d - OFFSET_MM) < 0.25 * OFFSET_MM, d
    assert not s.controls.is_hull[8] and vp.selected == 8

    # Undo / redo through the shortcuts.
    win.activateWindow()
    qtbot.waitUntil(win.isActiveWindow, timeout=5000)
    QTest.keyClick(win, QtCore.Qt.Key_Z, QtCore.Qt.ControlModifier)
    assert len(s.controls.points) == 8
    QTest.keyClick(win, QtCore.Qt.Key_Z, QtCore.Qt.ControlModifier | QtCore.Qt.ShiftModifier)
    assert len(s.controls.points) == 9
    np.testing.assert_allclose(s.controls.points[8], p_surface)

    # 2. The view-line method: click a pixel, rotate, click on the line.
    win.edit.set_mode("viewline")
    target = centre + np.array([0.0, 0.0, 0.15 * diag])
    _click(win, *vp.world_to_display(target))  # a real mouse click on the pixel
    assert vp.view_line is not None and vp.line_actor.GetVisibility()
    # Clicking again without rotating is refused (the depth is unknown along the ray).
    cam = vp.renderer.GetActiveCamera()
    cam.Azimuth(70)
    vp.renderer.ResetCameraClippingRange()
    vp.render()
    assert vp.handle_click(5, 5) is None  # far from the line: nothing placed
    assert len(s.controls.points) == 9
    _click(win, *vp.world_to_display(target))  # and a real click on the line
    assert len(s.controls.points) == 10
    # Mouse pixels are integers: the point is within a pixel's worth of the target.
    np.testing.assert_allclose(s.controls.points[9], target, atol=0.01 * diag)
    assert vp.view_line is None
    # Through the same slot with exact (sub-pixel) positions, the line method is exact.
    s.undo()
    vp.handle_click(*vp.world_to_display(target))
    cam.Azimuth(-40)
    vp.renderer.ResetCameraClippingRange()
    vp.render()
    assert vp.handle_click(*vp.world_to_display(target)) == "placed"
    np.testing.assert_allclose(s.controls.points[9], target, atol=1e-6 * diag)

    # 3. Typing coordinates in the table, then editing a cell.
    typed = centre + np.array([0.1, -0.05, 0.0]) * diag
    for sb, v in zip(win.points_dock.add_xyz, typed, strict=True):
        sb.setValue(float(v))
    i = win.points_dock.add_typed()
    assert i == 10
    np.testing.assert_allclose(s.controls.points[10], np.round(typed, 3), atol=1e-9)
    win.points_dock.edit_cell(10, 3, f"{typed[2] + 2.5:.3f}")
    assert abs(s.controls.points[10][2] - (round(typed[2], 3) + 2.5)) < 1e-6
    win.edit.undo()
    assert abs(s.controls.points[10][2] - round(typed[2], 3)) < 1e-6
    assert [win.points_dock.table.item(r, 4).text() for r in (0, 10)] == ["hull", "free"]

    # Drag with the 3D handle (real VTK widget events); Esc cancels, a release commits.
    win.edit.set_mode("select")
    vp.select(10)
    before = s.controls.points[10].copy()
    iren = vp.plotter.iren.interactor
    x0, y0 = vp.world_to_display(before)

    def vtk_mouse(event: str, x: float, y: float) -> None:
        iren.SetEventInformation(int(round(x)), int(round(y)), 0, 0, "\0", 0, None)
        iren.InvokeEvent(event)

    vtk_mouse("LeftButtonPressEvent", x0, y0)
    assert vp.dragging
    vtk_mouse("MouseMoveEvent", x0 + 30, y0 + 20)
    assert not np.allclose(s.controls.points[10], before)
    QTest.keyClick(win, QtCore.Qt.Key_Escape)
    np.testing.assert_allclose(s.controls.points[10], before)
    vtk_mouse("LeftButtonReleaseEvent", x0 + 30, y0 + 20)
    np.testing.assert_allclose(s.controls.points[10], before)
    n_undo = len(s.controls.points)
    vtk_mouse("LeftButtonPressEvent", x0, y0)
    for k in range(1, 6):
        vtk_mouse("MouseMoveEvent", x0 + 4 * k, y0 - 3 * k)
    vtk_mouse("LeftButtonReleaseEvent", x0 + 20, y0 - 15)
    moved = s.controls.points[10].copy()
    assert np.linalg.norm(moved - before) > 1e-3 * diag
    win.edit.undo()  # the whole drag is one undo step
    np.testing.assert_allclose(s.controls.points[10], before)
    win.edit.redo()
    np.testing.assert_allclose(s.controls.points[10], moved)
    assert len(s.controls.points) == n_undo

    # Delete a free point; a hull point refuses with a one-line message.
    win.points_dock.select(9)
    win.points_dock.delete_selected()
    assert len(s.controls.points) == 10
    win.points_dock.select(0)
    win.points_dock.delete_selected()
    assert len(s.controls.points) == 10
    assert "hull" in win.errors.messages[-1] and "\n" not in win.errors.messages[-1]

    # Weights recompute in the background after the edits.
    wait_weights(qtbot, win)
    assert s.weights.shape == (5008, 10)

    # Motion: choose it in the combo, edit a parameter in the generated form, play.
    combo = win.motion_dock.combo
    combo.setCurrentIndex(combo.findData("heartbeat"))
    assert s.motion is not None and s.motion.name == "heartbeat"
    assert "rate" in win.motion_dock.editors
    assert win.motion_dock.editors["rate"].suffix().strip() == "bpm"
    win.motion_dock.set_param("rate", 90.0)
    assert abs(s.motion_params["rate"] - 90.0) < 1e-9
    assert abs(win.timeline.period - 60.0 / 90.0) < 1e-9
    win.motion_dock.use_suggested()
    assert sum(not h for h in s.controls.is_hull) > 0
    wait_weights(qtbot, win)
    shown0 = win.timeline.frames_shown
    win.play(True)
    qtbot.waitUntil(lambda: win.timeline.frames_shown >= shown0 + 8, timeout=30_000)
    win.play(False)
    t = win.timeline.t
    shown = np.array(vp.mesh.points)
    np.testing.assert_allclose(shown, s.deformed_points(t=t), atol=1e-4)
    win.timeline.seek(0.3 * win.timeline.period)
    assert np.abs(np.array(vp.mesh.points) - rest).max() > 0.1
    # Wait for the curve of these controls: the one drawn before use_suggested (hull points
    # only, no volume change) stays on screen until its successor is measured.
    qtbot.waitUntil(
        lambda: win.curve.worker is None and win.curve.key and len(win.plot.values) > 0,
        timeout=60_000,
    )
    assert np.ptp(win.plot.values) > 0.1  # the heartbeat changes the enclosed volume

    # Deform by hand: dragging a point in deform mode moves the mesh live.
    win.edit.set_mode("deform")
    np.testing.assert_allclose(np.array(vp.mesh.points), rest, atol=1e-6)
    free = int(np.flatnonzero(~np.asarray(s.controls.is_hull))[0])
    vp.select(free)
    vp.begin_drag()
    vp.drag_to(s.controls.points[free] + np.array([0.0, 0.0, 0.05 * diag]))
    vp.end_drag()
    assert np.abs(np.array(vp.mesh.points) - rest).max() > 0.01 * diag
    np.testing.assert_allclose(np.array(vp.mesh.points), s.deformed_points(s.pose), atol=1e-4)
    posed = np.array(vp.mesh.points)

    # Export what is shown (the pose) and a frame series; re-read with VTK.
    frame = tmp_path / "out" / "frame.vtp"
    frame.parent.mkdir()
    assert win.exports.export_frame_to(frame)
    np.testing.assert_allclose(_read_vtp(frame), posed, atol=1e-4)
    win.edit.set_mode("select")
    series = tmp_path / "out" / "series"
    worker = win.exports.export_series_to(series, "vtp", fps=12, cycles=1.0)
    assert worker is not None
    qtbot.waitUntil(lambda: win.status.task is None, timeout=60_000)
    n_frames = len(s.frame_times(fps=12, cycles=1.0))
    vtps = sorted(series.glob("*.vtp"))
    assert len(vtps) == n_frames
    np.testing.assert_allclose(_read_vtp(vtps[0]), rest, atol=1e-4)  # frame 0 is rest
    assert list(series.glob("*.pvd"))

    # Save the session and reopen it: controls and motion come back equal.
    saved = tmp_path / "out" / "journey"
    assert win.files.save_session_to(saved)
    path = saved.with_name("journey.mdf.json")
    assert json.loads(path.read_text())
    want = s.controls
    s.reset_controls()
    assert len(s.controls.points) == 8
    open_and_wait(qtbot, win, path)
    got = s.controls
    np.testing.assert_allclose(got.points, want.points)
    assert list(got.labels) == list(want.labels)
    assert list(got.is_hull) == list(want.is_hull)
    assert s.motion.name == "heartbeat" and abs(s.motion_params["rate"] - 90.0) < 1e-9
    assert str(path.resolve()) in win.files.recent.files()


def test_record_video_and_cancel(qtbot, window, tmp_path):
    """Record a short MP4 in the separate recorder process; decode it; a cancel leaves no file."""
    import imageio.v3 as iio

    from medideform.gui.app import default_mesh

    win, s = window, window.session
    open_and_wait(qtbot, win, default_mesh(), motion="heartbeat", suggested=True)
    assert sum(not h for h in s.controls.is_hull) > 0
    dlg = win.exports.show_record_dialog()
    out = tmp_path / "beat.mp4"
    dlg.path_edit.setText(str(out))
    dlg.fps.setValue(10)
    dlg.cycles.setValue(1.0)
    dlg.speed.setValue(0.5)  # slow motion: the video lasts period / 0.5
    dlg.width_box.setValue(320)
    dlg.height_box.setValue(240)
    with qtbot.waitSignal(dlg.recorded, timeout=180_000) as sig:
        assert dlg.start() is not None
        # The window stays usable while the recorder runs: play a few frames meanwhile.
        shown0 = win.timeline.frames_shown
        win.play(True)
        qtbot.waitUntil(lambda: win.timeline.frames_shown > shown0 + 3, timeout=30_000)
    win.play(False)
    assert Path(sig.args[0]) == out
    frames = list(iio.imiter(out))
    assert len(frames) == round(s.period / 0.5 * 10)
    assert frames[0].shape[:2] == (240, 320)
    assert dlg.job.total_frames == len(frames)
    probe = subprocess.run(
        ["ffprobe", "-v", "error", "-show_entries", "format=duration", "-of", "csv=p=0", str(out)],
        capture_output=True,
        text=True,
        check=True,
    )
    assert float(probe.stdout) == pytest.approx(s.period / 0.5, abs=1e-3)  # real time / 0.5
    dlg.speed.setValue(1.0)

    # Cancel a long recording after its first frames: no file is left behind.
    long_out = tmp_path / "long.gif"
    dlg.path_edit.setText(str(long_out))
    dlg.cycles.setValue(50.0)
    job = dlg.start()
    qtbot.waitUntil(lambda: job.done_frames >= 2, timeout=180_000)
    with qtbot.waitSignal(job.finished, timeout=60_000) as sig:
        dlg.cancel()
    assert sig.args[0] is False
    assert not long_out.exists()
    assert not list(tmp_path.glob("long*"))


def test_window_shows_the_mesh_ejecting_what_was_asked(qtbot, window):
    """The default window's heartbeat: the mesh ejects the fraction asked, solved off the GUI
    thread on every change, and the plot says so beside the controls' own."""
    from medideform.gui.app import default_mesh

    win, s = window, window.session
    assert s.solve_on_demand is False  # frames drawn on the GUI thread never solve
    open_and_wait(qtbot, win, default_mesh(), motion="heartbeat", suggested=True)
    qtbot.waitUntil(lambda: "ejection fraction" in win.plot.note, timeout=180_000)
    assert win.plot.note.startswith("ejection fraction 60 % (asked 60 %, controls ")
    produced, requested = s.ejection_fraction()
    assert produced == pytest.approx(requested, abs=0.01)
    s.set_motion_param("ejection_fraction", 0.5)
    qtbot.waitUntil(
        lambda: win.plot.note.startswith("ejection fraction 50 % (asked 50 %"), timeout=180_000
    )
    assert s.ejection_fraction()[0] == pytest.approx(0.5, abs=0.01)
