"""Level-of-detail playback: a proxy on a vertex subset while playing, full detail when paused.

The 5k-vertex liver stands in for a large mesh: the window's proxy threshold is lowered (its
own setting), so the same code path runs in seconds.
"""

from __future__ import annotations

import numpy as np
from gui_helpers import open_and_wait
from PyQt5 import QtCore

PROXY_THRESHOLD = 2_000
PROXY_TARGET = 1_200


def _drawn_points(vp) -> int:
    return vp.organ_actor.GetMapper().GetInput().GetNumberOfPoints()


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
    proxy_view = vp.plotter.screenshot(return_img=True)  # what the user sees while playing
    drawn.clear()
    playing = window.views.grab().toImage()  # a screenshot is full detail even then
    assert drawn and set(drawn) == {n}
    window.play(False)
    vp.render()
    full_view = vp.plotter.screenshot(return_img=True)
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
