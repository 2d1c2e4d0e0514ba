"""Video export: MP4 (H.264, yuv420p) and looping GIF, through imageio-ffmpeg's ffmpeg.

We drive the ffmpeg executable that imageio-ffmpeg ships (or the one it finds) through a pipe
ourselves rather than with ``imageio_ffmpeg.write_frames``: that lets us capture ffmpeg's error
text for a one-line message, never resize frames behind the user's back (imageio rounds sizes
up to multiples of 16 with a scale filter), kill ffmpeg cleanly on Ctrl-C, and build GIFs with
a per-frame palette without holding every frame in memory. The file appears only when the
writer closes without error: ffmpeg writes to a temporary beside the target, which is renamed
over the target at the end and deleted on any failure or interruption.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os
import subprocess
import tempfile
from fractions import Fraction
from pathlib import Path
from types import TracebackType

import numpy as np
from numpy.typing import ArrayLike, NDArray

from medideform.errors import ExportError
from medideform.formats import VIDEO_SUFFIXES as SUFFIXES
from medideform.io.atomic import FILE_MODE, make_temp_file, same_file, sweep_stale
from medideform.limits import DEFAULT_FPS, MAX_FPS
from medideform.limits import MAX_FRAME_SIDE as MAX_SIDE

#: H.264 constant rate factor: 18 is visually lossless for rendered scenes.
H264_CRF = 18
#: x264 speed/size trade-off.
H264_PRESET = "medium"
#: Seconds ffmpeg may take to finish the file after the last frame.
FINISH_TIMEOUT_S = 600.0
#: GIF frame delays are whole centiseconds and browsers slow anything under 2 cs to 10 cs.
MAX_GIF_FPS = 50
#: GIF frame delays are counted in these units per second (centiseconds), in 16 bits.
GIF_TICKS_PER_S = 100
GIF_MAX_DELAY_CS = 65535
#: Frame rates are handed to ffmpeg as fractions with at most this denominator (NTSC's 1001):
#: the clip's length is then exact to well under a millisecond.
FPS_MAX_DENOMINATOR = 1001
#: Characters of ffmpeg's error output kept in a message.
_ERR_CHARS = 300
_INSTALL_HINT = "pip install imageio-ffmpeg"


@dataclasses.dataclass(frozen=True)
class VideoClock:
    """How a motion is sampled and played back so the video runs in real time.

    Attributes
    ----------
    frames : int
        Samples over the cycles (one video frame each).
    fps : Fraction
        Playback frame rate: ``frames / duration_s``.
    duration_s : float
        Length of the clip in video seconds: ``cycles * period / speed``.
    motion_s : float
        Motion time the clip spans: ``cycles * period``.
    speed : float
        Motion seconds per video second (1 = real time, 0.5 = slow motion).
    """

    frames: int
    fps: Fraction
    duration_s: float
    motion_s: float
    speed: float

    def frame_times(self) -> NDArray[np.float64]:
        """(frames,) motion times of the samples in seconds: ``k * motion_s / frames``."""
        return np.arange(self.frames, dtype=np.float64) * (self.motion_s / self.frames)


def video_clock(
    period_s: float,
    cycles: float = 1.0,
    *,
    fps: float | None = None,
    frames: int | None = None,
    speed: float = 1.0,
    fmt: str = "mp4",
    default_fps: float = DEFAULT_FPS,
) -> VideoClock:
    """Sample count and frame rate of a clip lasting ``cycles * period_s / speed`` seconds.

    Parameters
    ----------
    period_s : float
        Motion period in seconds.
    cycles : float
        Cycles shown.
    fps : float, optional
        Wanted frame rate; the sample count is ``round(duration * fps)`` and the rate is then
        adjusted so the clip lasts exactly its duration. Not together with ``frames``.
    frames : int, optional
        Exact sample count; the frame rate follows (``frames / duration``).
    speed : float
        Playback speed (2 = twice as fast as the organ moves).
    fmt : {"mp4", "gif"}
        GIFs play at most ``MAX_GIF_FPS`` frames per second.
    default_fps : float
        Frame rate when neither ``fps`` nor ``frames`` is given.

    Raises
    ------
    ExportError
        One line when the combination cannot play in real time.
    """
    if fps is not None and frames is not None:
        raise ExportError("give --frames (samples; the frame rate follows) or --fps, not both")
    for name, v in (("period", period_s), ("cycles", cycles), ("speed", speed)):
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise ExportError(f"{name} must be a positive number, got {v!r}")
    motion_s = float(cycles) * float(period_s)
    duration = motion_s / float(speed)
    top = MAX_GIF_FPS if fmt == "gif" else MAX_FPS
    if frames is None:
        want = default_fps if fps is None else fps
        if not (math.isfinite(want) and 0 < want <= top):
            raise ExportError(
                f"--fps {want:g}: a{'' if fmt == 'gif' else 'n'} {fmt.upper()} "
                f"plays 0 to {top} frames per second"
            )
        n = max(1, int(round(duration * want)))
    else:
        n = int(frames)
        if n < 1:
            raise ExportError(f"--frames {frames}: give at least 1 frame")
    rate = n / duration
    if rate > top:
        kind = "a GIF" if fmt == "gif" else "a video"
        raise ExportError(
            f"{n} frames in {duration:.3g} s would play at {rate:.4g} frames per second; "
            f"{kind} plays at most {top}: use at most {int(top * duration)} frames"
            + (" or record an .mp4" if fmt == "gif" else "")
            + ", or a lower --speed"
        )
    fr = Fraction(n) / Fraction(duration)
    fr = fr.limit_denominator(FPS_MAX_DENOMINATOR) if fr.denominator > FPS_MAX_DENOMINATOR else fr
    return VideoClock(frames=n, fps=fr, duration_s=duration, motion_s=motion_s, speed=float(speed))


def gif_final_delay(frames: int, fps: Fraction) -> int:
    """Delay of the last GIF frame (centiseconds) that makes all delays add up to the clip.

    ffmpeg's GIF muxer rounds each frame's start time to centiseconds (so the delays of frames
    0..n-2 add up to ``round((n - 1) / fps)`` cs) and repeats the previous delay for the last
    frame, which can leave the clip a centisecond or more off. The last delay is what is left.
    """
    ticks = Fraction(GIF_TICKS_PER_S) / Fraction(fps)
    total = _round_half_up(frames * ticks)
    start_last = _round_half_up((frames - 1) * ticks)
    return min(max(1, total - start_last), GIF_MAX_DELAY_CS)


def _round_half_up(x: Fraction) -> int:
    # ffmpeg's av_rescale_q rounds halves away from zero (AV_ROUND_NEAR_INF).
    return int(math.floor(x + Fraction(1, 2)))


@functools.lru_cache(maxsize=8)
def _probe_backend(exe: str) -> tuple[bool, str]:
    """(has libx264, error text) for an ffmpeg executable; cached per path."""
    try:
        out = subprocess.run(
            [exe, "-hide_banner", "-encoders"], capture_output=True, timeout=60, check=False
        )
    except (OSError, subprocess.SubprocessError) as exc:
        return (
            False,
            f"ffmpeg not available ({exe}: "
            f"{exc.strerror if isinstance(exc, OSError) else exc}): {_INSTALL_HINT}",
        )
    if out.returncode != 0:
        return False, f"ffmpeg at {exe} does not run (exit {out.returncode}): {_INSTALL_HINT}"
    return b"libx264" in out.stdout, ""


def _ffmpeg_exe() -> str:
    try:
        import imageio_ffmpeg
    except ImportError:
        raise ExportError(f"ffmpeg not available: {_INSTALL_HINT}") from None
    try:
        return imageio_ffmpeg.get_ffmpeg_exe()
    except RuntimeError:
        raise ExportError(f"ffmpeg not available: {_INSTALL_HINT}") from None


def check_video_backend(fmt: str = "mp4") -> None:
    """Raise :class:`ExportError` (one line) unless ffmpeg can write ``fmt`` ("mp4" or "gif")."""
    exe = _ffmpeg_exe()
    has_x264, err = _probe_backend(exe)
    if err:
        raise ExportError(err)
    if fmt == "mp4" and not has_x264:
        raise ExportError(
            f"the ffmpeg at {exe} has no H.264 encoder (libx264): {_INSTALL_HINT}, or record a .gif"
        )


def _even_pad(frame: np.ndarray) -> np.ndarray:
    # yuv420p halves the chroma resolution, so both sides must be even: repeat the last row
    # or column instead of cropping, so nothing the user framed is lost.
    h, w = frame.shape[:2]
    if h % 2 == 0 and w % 2 == 0:
        return frame
    return np.pad(frame, ((0, h % 2), (0, w % 2), (0, 0)), mode="edge")


class VideoWriter:
    """Write RGB frames to an MP4 or GIF file, atomically.

    Parameters
    ----------
    path : path-like
        ``*.mp4`` (H.264, yuv420p, even frame sizes: an odd width or height gets one repeated
        pixel column or row) or ``*.gif`` (loops forever, every frame kept).
    fps : float
        Frames per second.
    size : (width, height), optional
        Expected frame size; by default the first frame's. Frames of another size are an
        error, never resized.
    protect : sequence of path-like
        Files that must not be overwritten (e.g. the input mesh).
    frames : int, optional
        How many frames will come. A GIF then gets the last frame's delay that makes the
        delays add up to ``frames / fps`` (GIF delays are whole centiseconds).

    Examples
    --------
    >>> with VideoWriter("beat.mp4", fps=30) as vw:      # doctest: +SKIP
    ...     for frame in frames:
    ...         vw.append(frame)
    """

    def __init__(
        self,
        path: str | os.PathLike,
        fps: float = 30,
        size: tuple[int, int] | None = None,
        *,
        protect: tuple = (),
        frames: int | None = None,
    ) -> None:
        self.path = Path(path)
        suffix = self.path.suffix.lower()
        if suffix not in SUFFIXES:
            raise ExportError(f"{self.path.name}: video must be .mp4 or .gif")
        self.format = suffix[1:]
        if not (
            isinstance(fps, (int, float, Fraction)) and math.isfinite(fps) and 0 < fps <= MAX_FPS
        ):
            raise ExportError(f"frame rate {fps!r} must be between 0 and 240 frames per second")
        if self.format == "gif" and fps > MAX_GIF_FPS:
            raise ExportError(
                f"a GIF plays at most {MAX_GIF_FPS} frames per second ({fps:g} asked); "
                "lower the frame rate or record an .mp4"
            )
        if any(same_file(self.path, p) for p in protect):
            raise ExportError(f"{self.path.name}: refusing to overwrite an input file")
        if self.path.is_dir():
            raise ExportError(f"{self.path}: is a folder")
        if size is not None:
            w, h = (int(v) for v in size)
            self._check_size(w, h)
            size = (w, h)
        fr = Fraction(fps)
        self.fps = (
            fr.limit_denominator(FPS_MAX_DENOMINATOR)
            if fr.denominator > FPS_MAX_DENOMINATOR
            else fr
        )
        self.size = size
        self.expected_frames = int(frames) if frames is not None and frames >= 1 else None
        self.frames_written = 0
        self._proc: subprocess.Popen | None = None
        self._err = None
        self._tmp: Path | None = None
        self._closed = False
        check_video_backend(self.format)
        self._exe = _ffmpeg_exe()

    # -------------------------------------------------------------------- context manager
    def __enter__(self) -> VideoWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()

    def __del__(self) -> None:  # a writer dropped without close() leaves nothing behind
        try:
            if not self._closed:
                self.abort()
        except Exception:
            pass

    # ------------------------------------------------------------------------------ frames
    @staticmethod
    def _check_size(w: int, h: int) -> None:
        if not (0 < w <= MAX_SIDE and 0 < h <= MAX_SIDE):
            raise ExportError(f"frame size {w}x{h} must be between 1 and {MAX_SIDE} pixels")

    def append(self, frame: ArrayLike) -> None:
        """Add one frame.

        Parameters
        ----------
        frame : (h, w, 3) uint8
            RGB pixels, top row first. (h, w, 4) RGBA is accepted; alpha is dropped.
        """
        if self._closed:
            raise ExportError(f"{self.path.name}: the video is already closed")
        f = np.asarray(frame)
        if f.ndim != 3 or f.shape[2] not in (3, 4) or f.dtype != np.uint8:
            raise ExportError(
                f"a video frame must be an (h, w, 3) uint8 image, got {f.shape} {f.dtype}"
            )
        h, w = f.shape[:2]
        if self.size is None:
            self._check_size(w, h)
            self.size = (w, h)
        if (w, h) != self.size:
            raise ExportError(
                f"frame {self.frames_written + 1} is {w}x{h} but the video is "
                f"{self.size[0]}x{self.size[1]}; every frame must have the same size"
            )
        f = f[:, :, :3]
        if self.format == "mp4":
            f = _even_pad(f)
        if self._proc is None:
            self._start(f.shape[1], f.shape[0])
        try:
            self._proc.stdin.write(np.ascontiguousarray(f).tobytes())
        except (BrokenPipeError, OSError, ValueError):
            message = self._failure_text()
            self.abort()
            raise ExportError(f"{self.path.name}: ffmpeg stopped: {message}") from None
        self.frames_written += 1

    def _command(self, w: int, h: int, out: Path) -> list[str]:
        cmd = [
            self._exe,
            "-hide_banner",
            "-nostdin",
            "-loglevel",
            "error",
            "-y",
            "-f",
            "rawvideo",
            "-pix_fmt",
            "rgb24",
            "-s",
            f"{w}x{h}",
            "-framerate",
            str(self.fps),
            "-i",
            "-",
            "-an",
        ]
        if self.format == "mp4":
            cmd += [
                "-c:v",
                "libx264",
                "-preset",
                H264_PRESET,
                "-crf",
                str(H264_CRF),
                "-pix_fmt",
                "yuv420p",
                "-movflags",
                "+faststart",
                "-f",
                "mp4",
            ]
        else:
            # A palette per frame (new=1) keeps colours right without buffering the whole clip.
            cmd += [
                "-vf",
                "split[a][b];[a]palettegen=stats_mode=single[p];[b][p]paletteuse=new=1",
                "-loop",
                "0",
                "-f",
                "gif",
            ]
            if self.expected_frames is not None:
                # The delays then add up to frames / fps (to the centisecond).
                cmd += ["-final_delay", str(gif_final_delay(self.expected_frames, self.fps))]
        return [*cmd, str(out)]

    def _start(self, w: int, h: int) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        sweep_stale(self.path.parent)
        # A recognisable name: the next run removes it if this process is killed mid-video.
        self._tmp = make_temp_file(self.path.parent, self.path.name)
        self._err = tempfile.TemporaryFile()
        try:
            self._proc = subprocess.Popen(
                self._command(w, h, self._tmp),
                stdin=subprocess.PIPE,
                stdout=subprocess.DEVNULL,
                stderr=self._err,
                start_new_session=True,
            )
        except OSError as exc:
            self.abort()
            raise ExportError(
                f"ffmpeg cannot start ({exc.strerror or exc}): {_INSTALL_HINT}"
            ) from None

    def _failure_text(self) -> str:
        if self._proc is not None:
            try:
                self._proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                pass
        if self._err is None:
            return "unknown error"
        self._err.seek(0)
        text = self._err.read().decode("utf-8", "replace").strip()
        lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
        return lines[-1][:_ERR_CHARS] if lines else "unknown error"

    # ------------------------------------------------------------------------------ finish
    def close(self) -> None:
        """Finish the file and move it into place. Raises ExportError if nothing was written."""
        if self._closed:
            return
        if self.frames_written == 0:
            self.abort()
            raise ExportError(f"{self.path.name}: no frames were recorded, nothing written")
        proc = self._proc
        try:
            proc.stdin.close()
            rc = proc.wait(timeout=FINISH_TIMEOUT_S)
        except (OSError, subprocess.TimeoutExpired):
            rc = -1
        except BaseException:
            self.abort()
            raise
        if rc != 0:
            message = self._failure_text()
            self.abort()
            raise ExportError(f"{self.path.name}: ffmpeg failed: {message}")
        try:
            os.chmod(self._tmp, FILE_MODE)  # mkstemp made it 0600
            os.replace(self._tmp, self.path)
        except OSError as exc:
            self.abort()
            raise ExportError(f"{self.path}: cannot be written ({exc.strerror or exc})") from None
        self._tmp = None
        self._cleanup()

    def abort(self) -> None:
        """Stop ffmpeg and delete the partial file; the target is left as it was."""
        proc = self._proc
        if proc is not None and proc.poll() is None:
            proc.kill()
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                pass
        if proc is not None and proc.stdin is not None:
            try:
                proc.stdin.close()
            except OSError:
                pass
        if self._tmp is not None:
            try:
                self._tmp.unlink()
            except OSError:
                pass
            self._tmp = None
        self._cleanup()

    def _cleanup(self) -> None:
        self._closed = True
        self._proc = None
        if self._err is not None:
            self._err.close()
            self._err = None
