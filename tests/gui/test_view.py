"""The look of the view (camera presets, heat map, ghost, hull toggle), keyframes recorded from
hand-made poses, and opening by drag and drop / recent files."""

from __future__ import annotations

import numpy as np
from gui_helpers import open_and_wait
from PyQt5 import QtCore, QtGui


def test_camera_presets_follow_lps(qtbot, window, liver):
    win, vp = window, window.viewport
    open_and_wait(qtbot, win, liver)
    centre = np.asarray(win.session.rest_points).mean(axis=0)
    # LPS: left = +x, posterior = +y, superior = +z; the camera sits on the named side.
    for name, axis, sign in (
        ("anterior", 1, -1),
        ("posterior", 1, 1),
        ("left", 0, 1),
        ("right", 0, -1),
        ("superior", 2, 1),
        ("inferior", 2, -1),
    ):
        win.acts.cameras[name].trigger()
        pos = np.array(vp.renderer.GetActiveCamera().GetPosition())
        d = pos - centre
        assert np.argmax(np.abs(d)) == axis and np.sign(d[axis]) == sign, name
    # The anterior view puts the patient's left (+x) on the right of the image.
    win.acts.cameras["anterior"].trigger()
    xl, _ = vp.world_to_display(centre + [10.0, 0, 0])
    xr, _ = vp.world_to_display(centre - [10.0, 0, 0])
    assert xl > xr


def test_heatmap_ghost_hull_and_keyframes(qtbot, window, liver):
    win, s, vp = window, window.session, window.viewport
    open_and_wait(qtbot, win, liver)
    rest = np.asarray(s.rest_points)
    diag = float(np.linalg.norm(rest.max(0) - rest.min(0)))
    i = s.add_control(rest.mean(axis=0))
    qtbot.waitUntil(lambda: s.weights_ready and not win.weights.busy, timeout=240_000)

    win.acts.hull.trigger()
    assert not vp.hull_actor.GetVisibility() and not vp.box_actor.GetVisibility()
    assert vp.nearest_control(*vp.world_to_display(s.controls.points[0])) == -1
    win.acts.hull.trigger()
    assert vp.hull_actor.GetVisibility()
    win.acts.ghost.trigger()
    assert vp.ghost_actor.GetVisibility()
    win.acts.heat.trigger()
    assert vp._mapper.GetScalarVisibility() and vp.scalar_bar.GetVisibility()

    # Deform by hand, then record the pose as a keyframe at two times.
    win.edit.set_mode("deform")
    vp.select(i)
    win.timeline.seek(0.0)
    win.record_keyframe()
    vp.begin_drag()
    vp.drag_to(s.controls.points[i] + [0.0, 0.0, 0.08 * diag])
    vp.end_drag()
    disp = np.asarray(vp.mesh.point_data["displacement"])
    np.testing.assert_allclose(
        disp, np.linalg.norm(np.asarray(vp.mesh.points) - rest, axis=1), atol=1e-3
    )
    assert disp.max() > 0.01 * diag
    win.timeline.seek(0.5 * win.timeline.period)
    win.record_keyframe()
    assert s.motion.name == "keyframes"
    assert len(s.motion_params["keyframes"]) == 2
    assert win.motion_dock.editors["keyframes"].text() == "2 recorded"
    # Playing the keyframes moves the point between its two recorded poses.
    win.edit.set_mode("select")
    mid = s.controls_at(0.25 * s.period)[i]
    assert 0.0 < mid[2] - s.controls.points[i][2] < 0.08 * diag + 1e-9
    win.edit.undo()  # the second keyframe is one undo step
    assert len(s.motion_params["keyframes"]) == 1


def test_drop_and_recent_files(qtbot, window, liver, tmp_path):
    win = window
    mime = QtCore.QMimeData()
    mime.setUrls([QtCore.QUrl.fromLocalFile(str(liver))])
    pos = QtCore.QPointF(win.rect().center())
    enter = QtGui.QDragEnterEvent(
        pos.toPoint(), QtCore.Qt.CopyAction, mime, QtCore.Qt.LeftButton, QtCore.Qt.NoModifier
    )
    win.dragEnterEvent(enter)
    assert enter.isAccepted()
    drop = QtGui.QDropEvent(
        pos, QtCore.Qt.CopyAction, mime, QtCore.Qt.LeftButton, QtCore.Qt.NoModifier
    )
    win.dropEvent(drop)
    qtbot.waitUntil(lambda: not win.loading, timeout=60_000)
    assert win.session.has_mesh and win.session.mesh_path.name == "liver.vtk"
    assert win.files.recent.files()[0] == str(liver.resolve())
    actions = win.files.recent.menu.actions()
    assert actions and actions[0].text() == "liver.vtk"
