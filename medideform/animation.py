"""The animation engine: a session's mesh, controls, weights and motion -> frames, in one pass.

Each frame is deformed once and handed to whatever the caller asked for — metrics, a renderer
plus a video encoder, a frame series — with the time spent in each stage recorded, so the CLI,
the recorder and the benchmark all report the same split. A frame series is streamed to the
writer frame by frame into a staging folder that replaces the old series only once complete;
a cancelled run (Ctrl-C, a signal, a progress callback returning False) removes the staging
folder, so the old series stays intact and nothing is left half written.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from medideform.errors import Cancelled, ExportError
from medideform.formats import SERIES_FORMATS

#: Timing stages reported, in order.
STAGES = ("load", "weights", "setup", "deformation", "metrics", "rendering", "encoding", "export")
#: The stages of the per-frame loop (frames per second are computed over these).
FRAME_STAGES = ("deformation", "metrics", "rendering", "encoding", "export")

Progress = Callable[[int, int], "bool | None"]
RenderFn = Callable[[NDArray[np.float64], NDArray[np.float64], float], NDArray[np.uint8]]
EncodeFn = Callable[[NDArray[np.uint8]], None]


@dataclass
class Timings:
    """Seconds spent per stage (see ``STAGES``)."""

    seconds: dict[str, float] = field(default_factory=lambda: dict.fromkeys(STAGES, 0.0))

    @contextlib.contextmanager
    def measure(self, stage: str) -> Iterator[None]:
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.seconds[stage] = self.seconds.get(stage, 0.0) + time.perf_counter() - t0

    def __getitem__(self, stage: str) -> float:
        return self.seconds.get(stage, 0.0)

    def frame_seconds(self) -> float:
        """Seconds of the per-frame loop (everything but loading, weights and setup)."""
        return sum(self.seconds.get(k, 0.0) for k in FRAME_STAGES)

    def text(self) -> str:
        """``weights 0.42 s, deformation 0.10 s, ...`` (stages that took time only)."""
        parts = [f"{k} {v:.2f} s" for k, v in self.seconds.items() if v > 0]
        return ", ".join(parts) or "nothing timed"


@dataclass
class AnimationResult:
    """What one pass produced.

    Attributes
    ----------
    times : (F,) float seconds of the frames.
    rows : per-frame metrics dicts (``time_s``, ``volume_ml``, ...), empty if not asked.
    ejection : (produced, requested) for a heartbeat, else ``None``.
    files : every file written (series, .pvd); the caller adds its video and CSV.
    timings : seconds per stage.
    """

    times: NDArray[np.float64]
    rows: list[dict]
    ejection: tuple[float | None, float | None] | None
    files: list[Path]
    timings: Timings

    @property
    def frames(self) -> int:
        return len(self.times)


@dataclass
class SeriesTarget:
    """Where and how to write a frame series (one mesh per frame, + a .pvd for vtp).

    Frames are streamed to ``medideform.io.series.write_frame_series`` as they are made, so
    memory does not grow with the frame count; on an error or cancel nothing of this series
    is left and an older series in the folder is untouched.
    """

    directory: Path
    fmt: str = "vtp"
    protect: Sequence[Path] = ()
    prefix: str = "frame"

    def __post_init__(self) -> None:
        self.directory = Path(self.directory)
        self.fmt = str(self.fmt).lower().lstrip(".")
        if self.fmt not in SERIES_FORMATS:
            raise ExportError(
                f"unknown series format {self.fmt!r}; choose one of: {', '.join(SERIES_FORMATS)}"
            )


def run_animation(
    session,
    times: ArrayLike,
    *,
    metrics: bool = True,
    render: RenderFn | None = None,
    encode: EncodeFn | None = None,
    series: SeriesTarget | None = None,
    progress: Progress | None = None,
    timings: Timings | None = None,
) -> AnimationResult:
    """Deform the session's mesh at each of ``times`` and feed every requested output.

    Parameters
    ----------
    session : Session
        With weights ready and (usually) a motion chosen.
    times : (F,) float
        Frame times in seconds (``session.frame_times(...)``), strictly increasing.
    metrics : compute per-frame metrics rows (and the heartbeat's ejection fraction).
    render : ``render(points, controls, t) -> image (h, w, 3) uint8``; timed as rendering.
    encode : ``encode(image)``; timed as encoding (needs ``render``).
    series : write the frames as a series (timed as export).
    progress : ``progress(done, total)``; returning False cancels (``Cancelled``).
    timings : accumulate into these (e.g. with the weights time already in).

    Raises
    ------
    Cancelled
        ``progress`` returned False; nothing of the series is left.
    """
    tm = timings or Timings()
    times = np.asarray(times, dtype=np.float64).reshape(-1)
    total = len(times)
    rows: list[dict] = []
    inner = [0.0]  # seconds spent making frames inside the series writer's loop

    def frames() -> Iterator[NDArray[np.float64]]:
        for k, t in enumerate(times):
            t0 = time.perf_counter()
            with tm.measure("deformation"):
                controls = session.controls_at(float(t))
                points = session.deformed_points(controls=controls)
            if metrics:
                with tm.measure("metrics"):
                    rows.append({"time_s": float(t), **session.metrics(points)})
            if render is not None:
                with tm.measure("rendering"):
                    image = render(points, controls, float(t))
                if encode is not None:
                    with tm.measure("encoding"):
                        encode(image)
            if progress is not None and progress(k + 1, total) is False:
                raise Cancelled("animation cancelled")
            inner[0] += time.perf_counter() - t0
            yield points

    files: list[Path] = []
    if series is None:
        for _ in frames():
            pass
    else:
        from medideform.io.series import series_index_path, write_frame_series

        t0 = time.perf_counter()
        try:
            files = list(
                write_frame_series(
                    series.directory,
                    frames(),
                    session.faces,
                    times,
                    fmt=series.fmt,
                    prefix=series.prefix,
                    protect=tuple(series.protect),
                    file_frame=session.export_frame,
                    rest=session.rest_points,
                    parts=session.series_parts(),
                )
            )
        finally:
            tm.seconds["export"] += time.perf_counter() - t0 - inner[0]
        parts = session.series_parts() or [(None,)]
        for part in parts:
            prefix = series.prefix if part[0] is None else f"{series.prefix}_{part[0]}"
            index = series_index_path(series.directory, prefix, series.fmt)
            if index.is_file() and index not in files:  # a .vtkhdf is its own index
                files.append(index)
    ejection = None
    if metrics and session.requested_ejection_fraction() is not None:
        with tm.measure("metrics"):
            ejection = session.ejection_fraction()
    return AnimationResult(times=times, rows=rows, ejection=ejection, files=files, timings=tm)


def max_displacement_over(session, times: ArrayLike) -> float:
    """Largest vertex displacement (mesh units) over ``times``: fixes a heat map's colour range."""
    rest = session.rest_points
    best = 0.0
    for t in np.asarray(times, dtype=np.float64).reshape(-1):
        d = session.deformed_points(t=float(t)) - rest
        best = max(best, float(np.sqrt(np.einsum("ij,ij->i", d, d).max(initial=0.0))))
    return best
