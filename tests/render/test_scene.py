"""Off-screen rendering: real pixels from a real VTK render window."""

from __future__ import annotations

import numpy as np
import pytest

from medideform.errors import MedideformError
from medideform.render.scene import (
    BACKGROUND,
    OffscreenScene,
    SceneOptions,
    check_size,
    vertex_normals,
)

SIZE = (320, 240)


def organ_mask(img: np.ndarray) -> np.ndarray:
    """Pixels that are reddish organ, not the grey-blue background gradient or text."""
    r, g, b = (img[..., k].astype(int) for k in range(3))
    return (r > g + 30) & (r > b + 30)


def test_render_shows_the_shaded_organ(ball, tmp_path):
    pts, faces = ball
    with OffscreenScene(pts, faces, SceneOptions(size=SIZE)) as scene:
        img = scene.render()
        scene.screenshot(tmp_path / "ball.png")
    assert img.shape == (SIZE[1], SIZE[0], 3) and img.dtype == np.uint8
    mask = organ_mask(img)
    assert 0.1 < mask.mean() < 0.9  # the organ fills a good part of the frame, not all of it
    # Smooth shading: the organ's brightness varies across its surface.
    assert img[mask][:, 0].std() > 8
    # Fitted camera: the organ is centred.
    ys, xs = np.nonzero(mask)
    assert abs(xs.mean() - SIZE[0] / 2) < 0.1 * SIZE[0]
    assert abs(ys.mean() - SIZE[1] / 2) < 0.1 * SIZE[1]
    assert (tmp_path / "ball.png").stat().st_size > 1000
    # The background is the gradient, not black.
    assert img[2, 2].astype(int).sum() > 3 * 255 * min(BACKGROUND[0])


def _left_right(img):
    m = organ_mask(img)
    half = m.shape[1] // 2
    return m[:, :half].sum(), m[:, half:].sum()


def _top_bottom(img):
    m = organ_mask(img)
    half = m.shape[0] // 2
    return m[:half].sum(), m[half:].sum()


@pytest.mark.parametrize(
    "camera, big_side",
    [
        ("anterior", "right"),  # patient's left (+x) on the picture's right
        ("posterior", "left"),
        ("superior", "left"),  # seen from the head, anterior up: patient's left on the left
        ("inferior", "right"),
    ],
)
def test_camera_presets_follow_lps(two_balls, camera, big_side):
    pts, faces = two_balls(axis=0)  # big ball at +x = patient's left
    with OffscreenScene(pts, faces, SceneOptions(size=SIZE, camera=camera)) as scene:
        left, right = _left_right(scene.render())
    assert (right > 3 * left) if big_side == "right" else (left > 3 * right)


def test_superior_is_up_in_front_views(two_balls):
    pts, faces = two_balls(axis=2)  # big ball at +z = superior
    for camera in ("anterior", "left", "right", "posterior"):
        with OffscreenScene(pts, faces, SceneOptions(size=SIZE, camera=camera)) as scene:
            top, bottom = _top_bottom(scene.render())
        assert top > 3 * bottom, camera


def test_update_moves_the_mesh_in_place(ball):
    pts, faces = ball
    with OffscreenScene(pts, faces, SceneOptions(size=SIZE, show_time=False)) as scene:
        first = organ_mask(scene.render()).sum()
        actors = len(scene.plotter.renderer.actors)
        scene.update(pts * [0.5, 0.5, 0.5])
        shrunk = organ_mask(scene.render()).sum()
        scene.update(pts)
        again = organ_mask(scene.render()).sum()
        assert len(scene.plotter.renderer.actors) == actors  # no actor pile-up
    assert shrunk < 0.4 * first  # the camera stays fixed, so the organ looks smaller
    assert again == pytest.approx(first, rel=0.02)


def test_heat_map_colours_by_displacement(ball):
    pts, faces = ball
    moved = pts.copy()
    moved[pts[:, 0] > 0, 0] *= 1.3  # only the patient's left half moves
    opts = SceneOptions(
        size=SIZE,
        heatmap=True,
        heat_max=float(np.abs(moved - pts).max()),
        ghost=True,
        show_time=False,
    )
    with OffscreenScene(pts, faces, opts) as scene:
        scene.update(moved)
        img = scene.render().astype(int)
    # Anterior view: the moved half (patient's left) is on the right, warm; the still half cool.
    warmth = img[..., 0] - img[..., 2]
    h, w = warmth.shape
    band = slice(int(0.4 * h), int(0.6 * h))
    assert warmth[band, int(0.3 * w) : int(0.4 * w)].mean() < -60
    assert warmth[band, int(0.68 * w) : int(0.74 * w)].mean() > 0


def test_hull_points_hidden_by_default(ball):
    pts, faces = ball
    lo, hi = pts.min(0) - 8, pts.max(0) + 8
    hull = np.array(
        [
            [hi[0] if k & 1 else lo[0], hi[1] if k & 2 else lo[1], hi[2] if k & 4 else lo[2]]
            for k in range(8)
        ]
    )
    counts = []
    for show in (False, True):
        opts = SceneOptions(size=SIZE, show_hull=show, show_time=False)
        with OffscreenScene(pts, faces, opts, controls=hull, is_hull=np.ones(8, bool)) as scene:
            img = scene.render().astype(int)
        # The hull's light grey cubes and box: brighter than the background and, unlike the
        # red organ, nearly colourless.
        grey = (img.sum(axis=2) > 255 * sum(BACKGROUND[1]) + 60) & (np.ptp(img, axis=2) < 40)
        counts.append(grey.sum())
    assert counts[0] == 0 and counts[1] > 50, counts


def test_vertex_normals_point_outward(ball):
    pts, faces = ball
    n = vertex_normals(pts, faces)
    radial = pts / np.linalg.norm(pts, axis=1, keepdims=True)
    assert np.einsum("ij,ij->i", n, radial).min() > 0.98


@pytest.mark.parametrize("size", [(641, 480), (0, 10), (10, 100000), ("a", 2)])
def test_bad_sizes_are_one_line_errors(size):
    with pytest.raises(MedideformError) as info:
        check_size(size)
    assert "\n" not in str(info.value)


def test_a_stored_camera_reproduces_the_view(two_balls):
    pts, faces = two_balls(axis=0)
    with OffscreenScene(pts, faces, SceneOptions(size=SIZE, camera="left")) as a:
        img_a = a.render()
        state = a.camera_dict()
    with OffscreenScene(pts, faces, SceneOptions(size=SIZE, camera=state)) as b:
        img_b = b.render()
    assert np.abs(img_a.astype(int) - img_b).mean() < 1.0
    broken = {"position": [1, 2], "focal_point": "x"}
    with OffscreenScene(pts, faces, SceneOptions(size=SIZE, camera=broken)) as c:
        left, right = _left_right(c.render())
    assert right > 3 * left  # fell back to the anterior view
