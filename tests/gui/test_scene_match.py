"""A recorded frame looks like the window: one scene builder and one style for both.

A real window under Xvfb shows the liver mid-breath; the recorder's off-screen scene draws the
same frame with the window's camera at the window's view size. The organ covers the same pixels
and has the same mean colour in both; the hull points and box are drawn alike.
"""

from __future__ import annotations

import numpy as np
from gui_helpers import open_and_wait

from medideform.render import style
from medideform.render.record import prepare_scene, scene_renderer
from medideform.render.scene import SceneOptions

#: The window's view size for the comparison (even sides, as a video needs).
VIEW = (640, 480)
#: The window's orientation axes sit in this lower-left fraction of the view (pyvista's
#: default): not part of the recorder's frame, left out of the comparison.
AXES_CORNER = 0.2


def organ_mask(img: np.ndarray) -> np.ndarray:
    """The organ's shaded red: red well above green and blue (the orange control spheres have
    red/green ~1.6, the organ ~2)."""
    r, g, b = (img[..., k].astype(int) for k in range(3))
    mask = (r > 60) & (r > 1.8 * g) & (r > 1.8 * b)
    h, w = mask.shape
    mask[int((1 - AXES_CORNER) * h) :, : int(AXES_CORNER * w)] = False
    return mask


def hull_mask(img: np.ndarray) -> np.ndarray:
    """The hull's light grey cubes and box edges: brighter than the background, colourless."""
    rgb = img.astype(int)
    mask = (rgb.sum(axis=2) > 255 * sum(style.BACKGROUND[1]) + 60) & (np.ptp(rgb, axis=2) < 40)
    h, w = mask.shape
    mask[int((1 - AXES_CORNER) * h) :, : int(AXES_CORNER * w)] = False
    return mask


def test_recorded_frame_looks_like_the_window(qtbot, window, liver) -> None:
    vp, s = window.viewport, window.session
    vp.setFixedSize(*VIEW)
    qtbot.waitUntil(lambda: (vp.plotter.width(), vp.plotter.height()) == VIEW, timeout=5_000)
    open_and_wait(qtbot, window, liver, motion="breathing", suggested=True)
    window.acts.cameras["left"].trigger()
    t = 0.3 * s.period
    window.timeline.seek(t)
    vp.render()
    shown = vp.plotter.screenshot(return_img=True)[..., :3]
    assert shown.shape[:2] == (VIEW[1], VIEW[0])

    opts = SceneOptions(
        size=VIEW, camera=vp.camera_state(), show_hull=vp.show_hull, show_time=False
    )
    scene = prepare_scene(s, opts, np.array([t]))
    try:
        frame = scene_renderer(scene)(s.deformed_points(t=t), s.controls_at(t), t)
    finally:
        scene.close()
    assert np.abs(np.asarray(vp.mesh.points) - s.rest_points).max() > 1.0  # mid-breath (mm)

    a, b = organ_mask(shown), organ_mask(frame)
    assert a.mean() > 0.05  # the liver fills a good part of the view
    iou = (a & b).sum() / (a | b).sum()
    colour_a = shown[a].mean(axis=0)
    colour_b = frame[b].mean(axis=0)
    print(f"organ IoU {iou:.4f}; mean colour window {colour_a.round(1)} video {colour_b.round(1)}")
    assert iou > 0.97
    assert np.abs(colour_a - colour_b).max() < 6.0  # of 255
    # The hull, shown in the window, is drawn alike in the video asked to show it.
    ha, hb = hull_mask(shown), hull_mask(frame)
    assert ha.sum() > 200
    assert (ha & hb).sum() / (ha | hb).sum() > 0.9
