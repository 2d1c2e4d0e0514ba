"""Video export, decoded again by independent readers (Debian's ffprobe/ffmpeg, Pillow)."""

from __future__ import annotations

import json
import subprocess
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from medideform.errors import ExportError
from medideform.io.video import VideoWriter, check_video_backend, video_clock

FFPROBE = "/usr/bin/ffprobe"
FFMPEG = "/usr/bin/ffmpeg"


def _frame(i: int, w: int, h: int) -> np.ndarray:
    """Left half red, right half blue, a white square that moves right with i."""
    f = np.zeros((h, w, 3), np.uint8)
    f[:, : w // 2] = (220, 30, 30)
    f[:, w // 2 :] = (30, 30, 220)
    x = 2 + 2 * i
    f[4:14, x : x + 10] = 255
    return f


def _probe(path: Path) -> dict:
    out = subprocess.run(
        [
            FFPROBE,
            "-v",
            "error",
            "-select_streams",
            "v:0",
            "-count_frames",
            "-show_entries",
            "stream=codec_name,pix_fmt,width,height,nb_read_frames,r_frame_rate",
            "-of",
            "json",
            str(path),
        ],
        capture_output=True,
        check=True,
    )
    return json.loads(out.stdout)["streams"][0]


def _decode(path: Path, w: int, h: int) -> np.ndarray:
    out = subprocess.run(
        [FFMPEG, "-v", "error", "-i", str(path), "-f", "rawvideo", "-pix_fmt", "rgb24", "-"],
        capture_output=True,
        check=True,
    )
    return np.frombuffer(out.stdout, np.uint8).reshape(-1, h, w, 3)


def test_mp4_h264_yuv420p_all_frames(tmp_path):
    path = tmp_path / "clip.mp4"
    frames = [_frame(i, 64, 48) for i in range(20)]
    with VideoWriter(path, fps=30) as vw:
        for f in frames:
            vw.append(f)
        assert vw.frames_written == 20
    info = _probe(path)
    assert info["codec_name"] == "h264"
    assert info["pix_fmt"] == "yuv420p"
    assert (info["width"], info["height"]) == (64, 48)
    assert int(info["nb_read_frames"]) == 20
    assert info["r_frame_rate"] == "30/1"
    decoded = _decode(path, 64, 48)
    assert len(decoded) == 20
    # same picture, not resized or shifted: compare away from colour edges (chroma subsampling)
    err = np.abs(decoded.astype(int) - np.array(frames, dtype=int))
    assert np.median(err) <= 3
    assert decoded[10, 8, 26].min() > 200  # the square of frame 10 spans x 22..31
    assert decoded[10, 8, 12].max() < 235 and decoded[10, 8, 12, 0] > 180  # not yet here
    assert decoded[10, 30, 50, 2] > 180 and decoded[10, 30, 50, 0] < 80


def test_mp4_odd_size_padded_by_one_pixel_not_resized(tmp_path):
    path = tmp_path / "odd.mp4"
    frames = [_frame(i, 81, 61) for i in range(5)]
    with VideoWriter(path, fps=24) as vw:
        for f in frames:
            vw.append(f)
    info = _probe(path)
    assert (info["width"], info["height"]) == (82, 62)
    decoded = _decode(path, 82, 62)
    err = np.abs(decoded[:, :61, :81].astype(int) - np.array(frames, dtype=int))
    assert np.median(err) <= 3
    # the added column repeats the last one
    assert np.abs(decoded[:, :, 81].astype(int) - decoded[:, :, 80].astype(int)).mean() < 4


def test_gif_loops_and_keeps_every_frame(tmp_path):
    path = tmp_path / "clip.gif"
    frames = [_frame(min(i, 3), 50, 40) for i in range(8)]  # frames 3..7 are identical
    with VideoWriter(path, fps=10) as vw:
        for f in frames:
            vw.append(f)
    with Image.open(path) as im:
        assert im.format == "GIF"
        assert im.n_frames == 8
        assert im.size == (50, 40)
        assert im.info.get("loop") == 0
        durations, decoded = [], []
        for k in range(im.n_frames):
            im.seek(k)
            durations.append(im.info["duration"])
            decoded.append(np.asarray(im.convert("RGB")))
    assert durations == [100] * 8
    err = np.abs(np.array(decoded, dtype=int) - np.array(frames, dtype=int))
    assert np.median(err) <= 8
    assert int(_probe(path)["nb_read_frames"]) == 8


def test_rgba_frames_accepted(tmp_path):
    path = tmp_path / "rgba.mp4"
    with VideoWriter(path, fps=5) as vw:
        for i in range(3):
            vw.append(np.dstack([_frame(i, 32, 32), np.full((32, 32), 255, np.uint8)]))
    assert int(_probe(path)["nb_read_frames"]) == 3


@pytest.mark.parametrize("exc", [RuntimeError, KeyboardInterrupt])
@pytest.mark.parametrize("suffix", [".mp4", ".gif"])
def test_interrupted_write_leaves_no_file_and_keeps_old(tmp_path, exc, suffix):
    path = tmp_path / f"clip{suffix}"
    with pytest.raises(exc):
        with VideoWriter(path, fps=30) as vw:
            for i in range(5):
                vw.append(_frame(i, 32, 32))
            raise exc()
    assert list(tmp_path.iterdir()) == []
    path.write_bytes(b"old")
    with pytest.raises(exc):
        with VideoWriter(path, fps=30) as vw:
            vw.append(_frame(0, 32, 32))
            raise exc()
    assert path.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == [path.name]


def test_size_change_is_an_error_not_a_resize(tmp_path):
    path = tmp_path / "clip.mp4"
    with pytest.raises(ExportError, match="every frame must have the same size"):
        with VideoWriter(path, fps=30) as vw:
            vw.append(_frame(0, 32, 32))
            vw.append(_frame(1, 34, 32))
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(ExportError, match="every frame"):
        with VideoWriter(path, fps=30, size=(40, 30)) as vw:
            vw.append(_frame(0, 32, 32))
    assert list(tmp_path.iterdir()) == []


def test_no_frames_no_file(tmp_path):
    with pytest.raises(ExportError, match="no frames"):
        with VideoWriter(tmp_path / "empty.mp4"):
            pass
    assert list(tmp_path.iterdir()) == []


def test_bad_arguments_one_line(tmp_path):
    cases = [
        lambda: VideoWriter(tmp_path / "x.avi"),
        lambda: VideoWriter(tmp_path / "x.mp4", fps=0),
        lambda: VideoWriter(tmp_path / "x.mp4", fps=float("nan")),
        lambda: VideoWriter(tmp_path / "x.mp4", size=(0, 10)),
        lambda: VideoWriter(tmp_path, fps=30),
        lambda: VideoWriter(tmp_path / "fast.gif", fps=60),
    ]
    for make in cases:
        with pytest.raises(ExportError) as info:
            make()
        assert "\n" not in str(info.value)
    with VideoWriter(tmp_path / "x.mp4") as vw:
        for bad in (np.zeros((8, 8), np.uint8), np.zeros((8, 8, 3), np.float32)):
            with pytest.raises(ExportError):
                vw.append(bad)
        vw.append(np.zeros((8, 8, 3), np.uint8))
    assert (tmp_path / "x.mp4").stat().st_size > 0


def test_refuses_to_overwrite_protected(tmp_path):
    target = tmp_path / "mesh.gif"
    target.write_bytes(b"input")
    with pytest.raises(ExportError, match="overwrite"):
        VideoWriter(target, protect=(target,))
    assert target.read_bytes() == b"input"


def test_missing_ffmpeg_is_one_actionable_line(monkeypatch, tmp_path):
    check_video_backend()  # the real backend is there
    monkeypatch.setenv("IMAGEIO_FFMPEG_EXE", str(tmp_path / "no-ffmpeg"))
    for make in (check_video_backend, lambda: VideoWriter(tmp_path / "v.mp4")):
        with pytest.raises(ExportError) as info:
            make()
        msg = str(info.value)
        assert "ffmpeg not available" in msg and "pip install imageio-ffmpeg" in msg
        assert "\n" not in msg
    assert list(tmp_path.iterdir()) == []


def test_finished_file_has_normal_permissions(tmp_path):
    import os
    import stat

    umask = os.umask(0o022)
    os.umask(umask)
    path = tmp_path / "p.gif"
    with VideoWriter(path, fps=5) as vw:
        vw.append(_frame(0, 16, 16))
    assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~umask


# ------------------------------------------------------------------ real-time clock
def _duration(path: Path) -> float:
    out = subprocess.run(
        [FFPROBE, "-v", "error", "-show_entries", "format=duration", "-of", "csv=p=0", str(path)],
        capture_output=True,
        text=True,
        check=True,
    )
    return float(out.stdout)


def _gif_delays_ms(path: Path) -> list[int]:
    with Image.open(path) as im:
        delays = []
        for k in range(im.n_frames):
            im.seek(k)
            delays.append(int(im.info["duration"]))
    return delays


@pytest.mark.parametrize(
    "period, cycles, frames, fps, speed, n, rate",
    [
        (4.0, 1, 20, None, 1.0, 20, Fraction(5)),  # the breathing --frames 20
        (4.0, 1, None, None, 1.0, 120, Fraction(30)),
        (4.0, 2, None, 12, 1.0, 96, Fraction(12)),
        (60 / 72, 2, 7, None, 1.0, 7, Fraction(21, 5)),
        (4.0, 1, 40, None, 0.5, 40, Fraction(5)),  # slow motion: 8 s of video
        (4.0, 1, None, None, 2.0, 60, Fraction(30)),
        (60 / 70, 1, None, None, 1.0, 26, Fraction(91, 3)),  # the rate follows the rounded count
    ],
)
def test_video_clock_lasts_cycles_times_period_over_speed(
    period, cycles, frames, fps, speed, n, rate
):
    c = video_clock(period, cycles, frames=frames, fps=fps, speed=speed)
    assert c.frames == n and c.fps == rate
    assert c.duration_s == pytest.approx(cycles * period / speed, rel=1e-12)
    assert c.frames / float(c.fps) == pytest.approx(c.duration_s, rel=1e-6)
    t = c.frame_times()
    assert t[0] == 0.0 and len(t) == n
    assert t[-1] + t[1] - t[0] == pytest.approx(cycles * period, rel=1e-12) if n > 1 else True


@pytest.mark.parametrize(
    "kwargs, expect",
    [
        ({"frames": 20, "fps": 10}, "not both"),
        ({"frames": 1000}, "at most 240"),  # 250 fps over 4 s
        ({"frames": 201, "fmt": "gif"}, "GIF plays at most 50"),  # 50.25 fps
        ({"fps": 60, "fmt": "gif"}, "GIF"),
        ({"speed": 0}, "speed"),
    ],
)
def test_video_clock_refuses_what_cannot_play_in_real_time(kwargs, expect):
    with pytest.raises(ExportError) as e:
        video_clock(4.0, 1, **kwargs)
    assert expect in str(e.value) and "\n" not in str(e.value)


@pytest.mark.parametrize(
    "period, cycles, frames, fps, speed",
    [
        (4.0, 1, 20, None, 1.0),
        (60 / 72, 2, None, None, 1.0),  # 30 fps: delays of 3 and 4 cs
        (60 / 72, 2, 7, None, 1.0),
        (4.0, 1, None, 45, 1.0),
        (60 / 70, 3, None, None, 1.0),
        (4.0, 1, None, None, 2.5),
    ],
)
def test_gif_delays_add_up_to_the_clip(tmp_path, period, cycles, frames, fps, speed):
    """GIF delays are whole centiseconds: their sum is the clip's length to half of one."""
    c = video_clock(period, cycles, frames=frames, fps=fps, speed=speed, fmt="gif")
    path = tmp_path / "clock.gif"
    with VideoWriter(path, c.fps, frames=c.frames) as vw:
        for k in range(c.frames):
            vw.append(_frame(k % 20, 64, 48))
    delays = _gif_delays_ms(path)
    assert len(delays) == c.frames
    assert abs(sum(delays) / 1000 - c.duration_s) <= 0.005 + 1e-9
    assert min(delays) >= 20  # browsers slow anything under 2 cs down to 10 cs
    assert abs(_duration(path) - c.duration_s) <= 0.005 + 1e-9


@pytest.mark.parametrize(
    "period, cycles, frames, fps, speed",
    [
        (4.0, 1, 20, None, 1.0),
        (60 / 72, 2, 7, None, 1.0),
        (60 / 70, 1, None, None, 1.0),
        (4.0, 1, 10, None, 0.5),
    ],
)
def test_mp4_lasts_the_clip_and_frames_sit_on_the_clock(
    tmp_path, period, cycles, frames, fps, speed
):
    c = video_clock(period, cycles, frames=frames, fps=fps, speed=speed)
    path = tmp_path / "clock.mp4"
    with VideoWriter(path, c.fps, frames=c.frames) as vw:
        for k in range(c.frames):
            vw.append(_frame(k % 20, 64, 48))
    assert _duration(path) == pytest.approx(c.duration_s, abs=1e-3)
    out = subprocess.run(
        [
            FFPROBE,
            "-v",
            "error",
            "-select_streams",
            "v:0",
            "-show_entries",
            "frame=pts_time",
            "-of",
            "csv=p=0",
            str(path),
        ],
        capture_output=True,
        text=True,
        check=True,
    )
    shown = np.array([float(v.strip(",")) for v in out.stdout.split()])
    # Frame k is shown at video time k / fps: the motion time it carries divided by the speed.
    np.testing.assert_allclose(shown * c.speed, c.frame_times(), atol=1e-3 * c.speed)
