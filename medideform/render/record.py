"""Record a session's animation to MP4 or GIF off screen."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path

from medideform.animation import Progress, Timings, max_displacement_over, run_animation
from medideform.errors import ExportError
from medideform.formats import VIDEO_SUFFIXES
from medideform.limits import DEFAULT_FRAME_SIZE
from medideform.render.scene import OffscreenScene, SceneOptions, check_size


def check_video_path(path: str | Path, protect=()) -> Path:
    """Validate a video target: a known suffix, not the input mesh; returns it as a Path."""
    from medideform.io.atomic import same_file

    p = Path(path)
    if p.suffix.lower() not in VIDEO_SUFFIXES:
        raise ExportError(f"video {p.name}: unknown format; use one of {', '.join(VIDEO_SUFFIXES)}")
    for q in protect:
        if same_file(p, q):
            raise ExportError(f"{p} is the input mesh; choose another video file")
    return p


def prepare_scene(session, options: SceneOptions, times) -> OffscreenScene:
    """A scene of the session's mesh; a heat map's range is fitted to the largest displacement."""
    if options.heatmap and not options.heat_max:
        top = max_displacement_over(session, times)
        options = dataclasses.replace(options, heat_max=top if top > 0 else 1.0)
    scene = OffscreenScene.from_session(session, options)
    # The first render compiles shaders and uploads the mesh: do it here, so per-frame
    # rendering times are the steady state.
    scene.render()
    return scene


def scene_renderer(scene: OffscreenScene) -> Callable:
    """``render(points, controls, t) -> image`` for ``run_animation``."""

    def render(points, controls, t):
        scene.update(points, controls, t)
        return scene.render()

    return render


def record_video(
    session,
    path: str | Path,
    *,
    fps: float | None = None,
    cycles: float = 1.0,
    frames: int | None = None,
    speed: float = 1.0,
    size: tuple[int, int] = DEFAULT_FRAME_SIZE,
    options: SceneOptions | None = None,
    progress: Progress | None = None,
    timings: Timings | None = None,
) -> int:
    """Render the session's motion into a video lasting ``cycles * period / speed``, atomically.

    Parameters
    ----------
    session : Session
        Weights are computed first if needed.
    path : .mp4 or .gif
    fps : video frame rate when ``frames`` is not given (default 30); adjusted slightly so
        the clip lasts exactly its duration.
    cycles : motion cycles shown.
    frames : exact number of samples; the frame rate follows. Not together with ``fps``.
    speed : playback speed (1 = real time).
    size : (width, height), even.
    options : SceneOptions; its size is replaced by ``size``.
    progress : ``progress(done, total)`` over the frames; False cancels (``Cancelled``) and no
        file is left behind.

    Returns
    -------
    int
        Frames written.
    """
    from medideform.io.video import VideoWriter, video_clock

    size = check_size(size)
    path = check_video_path(path, protect=(session.mesh_path,) if session.mesh_path else ())
    clock = video_clock(
        session.period,
        cycles,
        fps=fps,
        frames=frames,
        speed=speed,
        fmt=path.suffix.lower().lstrip("."),
    )
    tm = timings or Timings()
    if not session.weights_ready:
        with tm.measure("weights"):
            session.compute_weights()
    times = clock.frame_times()
    opts = dataclasses.replace(options or SceneOptions(), size=size, speed=clock.speed)
    with tm.measure("setup"):
        scene = prepare_scene(session, opts, times)
    try:
        with VideoWriter(path, clock.fps, size, frames=clock.frames) as writer:
            result = run_animation(
                session,
                times,
                metrics=False,
                render=scene_renderer(scene),
                encode=writer.append,
                progress=progress,
                timings=tm,
            )
    finally:
        scene.close()
    return result.frames
