"""Level-of-detail playback: a proxy on a vertex subset while playing, full detail when paused.

The 5k-vertex liver stands in for a large mesh: the window's proxy threshold is lowered (its
own setting), so the same code path runs in seconds.
"""

from __future__ import annotations

import numpy as np
from gui_helpers import open_and_wait
from PyQt5 import QtCore, QtGui, QtWidgets

PROXY_THRESHOLD = 2_000
PROXY_TARGET = 1_200


def _drawn_points(vp) -> int:
    return vp.organ_actor.GetMapper().GetInput().GetNumberOfPoints()


def _shown(vp) -> np.ndarray:
    """(H, W, 3) what the view's widget shows (its framebuffer: a reduced render scaled up)."""
    img = vp.plotter.grabFramebuffer().convertToFormat(QtGui.QImage.Format_RGB888)
    h, w = img.height(), img.width()
    raw = np.frombuffer(img.constBits().asstring(img.sizeInBytes()), np.uint8)
    return raw.reshape(h, img.bytesPerLine())[:, : 3 * w].reshape(h, w, 3).copy()


def _open_with_proxy(qtbot, window, liver):
    vp = window.viewport
    vp.lod_min_vertices = PROXY_THRESHOLD
    vp.lod_target_vertices = PROXY_TARGET
    open_and_wait(qtbot, window, liver, motion="breathing", suggested=True)
    qtbot.waitUntil(lambda: window.curve.worker is None, timeout=60_000)
    return vp, window.session


def _play_still(qtbot, window) -> None:
    """Play at speed 0: the timer ticks and draws live frames, the time stays put."""
    window.timeline.speed = 0.0
    window.play(True)
    f0 = window.timeline.frames_shown
    qtbot.waitUntil(lambda: window.timeline.frames_shown >= f0 + 3, timeout=10_000)


def test_proxy_is_a_vertex_subset_that_deforms_like_the_mesh(qtbot, window, liver) -> None:
    vp, s = _open_with_proxy(qtbot, window, liver)
    n = len(s.rest_points)
    rows = vp.proxy_rows
    assert rows is not None and 0.5 * PROXY_TARGET < len(rows) < 2 * PROXY_TARGET < n
    assert np.all(np.diff(rows) > 0) and rows[0] >= 0 and rows[-1] < n  # distinct mesh rows
    tri = vp.proxy.faces.reshape(-1, 4)
    assert np.all(tri[:, 0] == 3) and tri[:, 1:].max() < len(rows) and len(tri) > len(rows)

    window.timeline.seek(0.4 * s.period)
    _play_still(qtbot, window)
    assert vp.detail == "proxy" and _drawn_points(vp) == len(rows)
    moved = s.deformed_points(t=window.timeline.t)
    assert np.abs(moved - s.rest_points).max() > 1.0  # the liver really moved (mm)
    np.testing.assert_allclose(np.asarray(vp.proxy.points), moved[rows], rtol=1e-10, atol=0)
    window.play(False)


def test_pause_switches_to_full_detail(qtbot, window, liver) -> None:
    vp, s = _open_with_proxy(qtbot, window, liver)
    n = len(s.rest_points)
    assert vp.detail == "full" and _drawn_points(vp) == n
    window.timeline.seek(0.3 * s.period)
    _play_still(qtbot, window)
    assert _drawn_points(vp) == len(vp.proxy_rows)
    window.play(False)
    assert vp.detail == "full" and _drawn_points(vp) == n
    # The full mesh caught up with the frame only the proxy was drawing.
    np.testing.assert_allclose(
        np.asarray(vp.mesh.points), s.deformed_points(t=window.timeline.t), rtol=1e-10, atol=0
    )


def test_screenshots_show_full_detail(qtbot, window, liver) -> None:
    vp, s = _open_with_proxy(qtbot, window, liver)
    n = len(s.rest_points)
    drawn: list[int] = []
    vp.plotter.ren_win.AddObserver("EndEvent", lambda *_: drawn.append(_drawn_points(vp)))
    window.timeline.seek(0.5 * s.period)
    window.show_time(window.timeline.t)
    paused = window.views.grab().toImage()
    assert set(drawn) == {n}

    _play_still(qtbot, window)
    proxy_view = _shown(vp)  # what the user sees while playing
    drawn.clear()
    playing = window.views.grab().toImage()  # a screenshot is full detail even then
    assert drawn and set(drawn) == {n}
    window.play(False)
    vp.render()
    full_view = _shown(vp)
    # The proxy looks like the organ (same place, same size) but is not the full mesh.
    a = full_view[..., :3].astype(int)
    b = proxy_view[..., :3].astype(int)
    assert np.abs(a - b).max() > 0
    organ_a = (a[..., 0] > 1.6 * a[..., 1]) & (a[..., 0] > 70)
    organ_b = (b[..., 0] > 1.6 * b[..., 1]) & (b[..., 0] > 70)
    assert organ_a.mean() > 0.02
    assert (organ_a != organ_b).mean() < 0.1 * organ_a.mean()
    # The screenshot taken while playing shows the same 3D view as the paused one: both full
    # detail, same frame (the timeline's play button and fps label differ).
    view = QtCore.QRect(vp.mapTo(window, QtCore.QPoint(0, 0)), vp.size())
    assert playing.copy(view) == paused.copy(view)


def test_dragging_draws_the_proxy_then_full_detail(qtbot, window, liver) -> None:
    vp, s = _open_with_proxy(qtbot, window, liver)
    n = len(s.rest_points)
    rows = vp.proxy_rows
    # A camera drag: VTK's interactor asks for its interactive update rate while it lasts.
    rw = vp.plotter.ren_win
    still = rw.GetDesiredUpdateRate()
    rw.SetDesiredUpdateRate(vp.plotter.iren.interactor.GetDesiredUpdateRate())
    vp.render()
    assert _drawn_points(vp) == len(rows)
    rw.SetDesiredUpdateRate(still)
    vp.render()
    assert _drawn_points(vp) == n

    # Deform mode: the organ follows the dragged handle with the proxy, exactly at its rows.
    window.edit.set_mode("deform")
    free = int(np.flatnonzero(~np.asarray(s.controls.is_hull))[0])
    vp.select(free)
    vp.begin_drag()
    target = s.controls.points[free] + np.array([0.0, 0.0, 15.0])
    vp.drag_to(target)
    assert vp.detail == "proxy" and not vp.full_current
    np.testing.assert_allclose(
        np.asarray(vp.proxy.points), s.deformed_points(s.pose)[rows], rtol=1e-10, atol=0
    )
    vp.end_drag()
    qtbot.waitUntil(lambda: vp.full_current and vp.detail == "full", timeout=5_000)
    assert _drawn_points(vp) == n
    np.testing.assert_allclose(
        np.asarray(vp.mesh.points), s.deformed_points(s.pose), rtol=1e-10, atol=0
    )
    assert np.abs(np.asarray(vp.mesh.points) - s.rest_points).max() > 1.0


def test_playing_renders_at_reduced_resolution_and_pausing_restores_it(
    qtbot, window, liver, tmp_path
) -> None:
    vp, s = _open_with_proxy(qtbot, window, liver)
    rw, iren = vp.plotter.ren_win, vp.plotter.iren.interactor
    full, dpi = tuple(rw.GetSize()), rw.GetDPI()
    assert vp.software_gl and full == tuple(iren.GetSize()) and min(full) > 100
    window.timeline.seek(0.4 * s.period)
    vp.render()
    paused = _shown(vp)
    sizes: list[tuple[int, int]] = []
    rw.AddObserver("EndEvent", lambda *_: sizes.append(tuple(rw.GetSize())))

    _play_still(qtbot, window)  # speed 0: the frame stays the same while it plays
    half = tuple(round(v * vp.lod_render_scale) for v in full)
    assert vp.lod_render_scale < 1 and sizes[-1] == half and vp.lod.reduced
    assert rw.GetDPI() == round(dpi * vp.lod_render_scale)  # text keeps its size on screen
    playing = _shown(vp)
    assert playing.shape == paused.shape  # scaled up to the whole view
    # The same organ in the same place, softer: the masks of its red agree.
    red_a = (paused[..., 0] > 1.6 * paused[..., 1]) & (paused[..., 0] > 70)
    red_b = (playing[..., 0] > 1.6 * playing[..., 1]) & (playing[..., 0] > 70)
    assert red_a.mean() > 0.02 and (red_a != red_b).mean() < 0.1 * red_a.mean()

    # VTK reads a press or a wheel step at the pointer, in the view's full pixels: the render
    # window has its full size when VTK handles them.
    seen: dict[str, tuple[int, int]] = {}
    for event in ("RightButtonPressEvent", "MouseWheelForwardEvent"):
        iren.AddObserver(event, lambda _o, e: seen.__setitem__(e, tuple(rw.GetSize())), 10.0)
    centre = QtCore.QPoint(vp.plotter.width() // 2, vp.plotter.height() // 2)
    qtbot.mousePress(vp.plotter, QtCore.Qt.RightButton, pos=centre)
    assert seen["RightButtonPressEvent"] == full and not vp.lod.reduced
    f0 = window.timeline.frames_shown
    qtbot.waitUntil(lambda: window.timeline.frames_shown >= f0 + 2, timeout=10_000)
    assert sizes[-1] == full  # held: frames at full resolution
    qtbot.mouseRelease(vp.plotter, QtCore.Qt.RightButton, pos=centre)
    f0 = window.timeline.frames_shown
    qtbot.waitUntil(lambda: window.timeline.frames_shown >= f0 + 2, timeout=10_000)
    assert vp.lod.reduced
    wheel = QtGui.QWheelEvent(
        QtCore.QPointF(centre),
        QtCore.QPointF(vp.plotter.mapToGlobal(centre)),
        QtCore.QPoint(0, 0),
        QtCore.QPoint(0, 120),
        QtCore.Qt.NoButton,
        QtCore.Qt.NoModifier,
        QtCore.Qt.NoScrollPhase,
        False,
    )
    camera = vp.camera_state()
    QtWidgets.QApplication.sendEvent(vp.plotter, wheel)
    assert seen["MouseWheelForwardEvent"] == full
    assert vp.camera_state() != camera  # the step zoomed
    vp.set_camera_state(camera)
    f0 = window.timeline.frames_shown
    qtbot.waitUntil(lambda: window.timeline.frames_shown >= f0 + 2, timeout=10_000)
    assert vp.lod.reduced

    # While a video records, the window draws at full detail and resolution (it matches the
    # video): a real recording in the recorder's process, cancelled once it runs.
    dlg = window.exports.show_record_dialog()
    dlg.path_edit.setText(str(tmp_path / "long.mp4"))
    dlg.width_box.setValue(160)
    dlg.height_box.setValue(120)
    dlg.cycles.setValue(50.0)
    job = dlg.start()
    assert job is not None and window.exports.recording
    f0 = window.timeline.frames_shown
    qtbot.waitUntil(lambda: window.timeline.frames_shown >= f0 + 3, timeout=30_000)
    assert sizes[-1] == full and vp.detail == "full" and rw.GetDPI() == dpi
    with qtbot.waitSignal(job.finished, timeout=60_000):
        dlg.cancel()
    qtbot.waitUntil(lambda: vp.lod.reduced, timeout=10_000)

    window.play(False)
    assert tuple(rw.GetSize()) == full and sizes[-1] == full and rw.GetDPI() == dpi
    assert np.abs(_shown(vp).astype(int) - paused.astype(int)).max() == 0  # the paused look


def test_a_mesh_without_proxy_plays_at_reduced_resolution_too(qtbot, window, liver) -> None:
    vp = window.viewport
    open_and_wait(qtbot, window, liver, motion="breathing", suggested=True)
    rw = vp.plotter.ren_win
    full = tuple(rw.GetSize())
    assert vp.proxy_rows is None  # 5k vertices: below the proxy's threshold
    _play_still(qtbot, window)
    assert vp.lod.reduced and tuple(rw.GetSize()) != full and vp.detail == "full"
    window.play(False)
    assert not vp.lod.reduced and tuple(rw.GetSize()) == full
