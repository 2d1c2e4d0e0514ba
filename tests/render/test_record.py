"""record_video: a real session recorded to a real file, decoded back."""

from __future__ import annotations

import numpy as np
import pytest

from medideform.errors import Cancelled, ExportError
from medideform.render.record import record_video
from medideform.render.scene import SceneOptions


@pytest.fixture
def beating(tmp_path):
    import pyvista as pv

    from medideform.session import Session

    path = tmp_path / "ball.vtp"
    pv.Sphere(radius=20.0, theta_resolution=16, phi_resolution=16).triangulate().clean().save(
        str(path)
    )
    s = Session(cache_dir=tmp_path / "cache")
    s.open_mesh(path)
    s.set_motion("heartbeat")
    s.use_suggested_controls()
    return s


def test_record_mp4_decodes_with_the_frames_asked_for(beating, tmp_path):
    import imageio.v3 as iio

    seen = []
    n = record_video(
        beating,
        tmp_path / "beat.mp4",
        frames=8,
        size=(192, 144),
        options=SceneOptions(heatmap=True, ghost=True),
        progress=lambda d, t: seen.append((d, t)),
    )
    assert n == 8 and seen[-1] == (8, 8)
    frames = iio.imread(tmp_path / "beat.mp4", index=None)
    assert frames.shape == (8, 144, 192, 3)
    # Frame 0 is rest (cool colours everywhere); systole shows warm displacement.
    organ = (slice(None), slice(30, 100), slice(50, 142))  # the centre, above the scalar bar
    warmth = (frames[..., 0].astype(int) - frames[..., 2])[organ]
    means = warmth.reshape(len(warmth), -1).mean(axis=1)
    assert means[1:].max() > means[0] + 20


def test_cancelled_recording_leaves_no_file(beating, tmp_path):
    with pytest.raises(Cancelled):
        record_video(
            beating, tmp_path / "beat.mp4", frames=20, size=(96, 64), progress=lambda d, t: d < 3
        )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ball.vtp", "cache"]


def test_never_over_the_input(beating, tmp_path):
    with pytest.raises(ExportError):
        record_video(beating, tmp_path / "ball.avi", frames=2, size=(96, 64))
    assert np.isfinite(beating.rest_points).all()


@pytest.mark.parametrize(
    "kwargs, seconds",
    [
        ({"frames": 5}, 60 / 72),
        ({"fps": 12, "cycles": 2}, 2 * 60 / 72),
        ({"frames": 6, "speed": 0.5}, 2 * 60 / 72),
    ],
)
def test_recording_lasts_cycles_times_period_over_speed(beating, tmp_path, kwargs, seconds):
    """Decoded by Debian's ffprobe: the clip plays in real time whatever the sample count."""
    import subprocess

    path = tmp_path / "beat.mp4"
    record_video(beating, path, size=(96, 64), **kwargs)
    out = subprocess.run(
        ["ffprobe", "-v", "error", "-show_entries", "format=duration", "-of", "csv=p=0", str(path)],
        capture_output=True,
        text=True,
        check=True,
    )
    assert float(out.stdout) == pytest.approx(seconds, abs=1e-3)
