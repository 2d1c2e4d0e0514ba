"""``medideform animate MESH --motion NAME ...``: frames, video, frame series and metrics, headless.

Everything the user can get wrong (motion, parameters, sizes, paths) is checked before any file
is created; outputs are written atomically (video through a temporary file, the series through
a staging folder, the CSV at the end), so an error or Ctrl-C leaves no half-written file.
"""

from __future__ import annotations

import argparse
import dataclasses
import re
import sys
import time
from pathlib import Path

from medideform.errors import MedideformError

#: Default frame size of a video.
DEFAULT_SIZE = (1280, 720)
#: Highest frame rate a video accepts.
MAX_FPS = 240
#: Width of the text progress bar.
BAR_WIDTH = 30
#: A non-terminal stderr gets a progress line at most this often (seconds).
LOG_INTERVAL_S = 2.0

SESSION_SUFFIX = ".mdf.json"


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "animate",
        help="animate a mesh with a motion: video, frame series, metrics",
        description=(
            "Animate MESH (or a .mdf.json session) with a cyclic motion. Frame 0 is the rest "
            "pose; frames span the cycles uniformly so the result loops seamlessly."),
    )
    p.add_argument("mesh", metavar="MESH", help="mesh file, or a .mdf.json session")
    p.add_argument("--motion", help="motion name (see `medideform motions`); "
                                    "default: the session's motion")
    p.add_argument("--controls", default=None, metavar="FILE.mrk.json|auto",
                   help="control points file, or 'auto' (8 hull points + the motion's "
                        "suggested controls; the default for a mesh)")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                   help="set a motion parameter (repeatable)")
    p.add_argument("--fps", type=float, default=30.0, help="frames per second (default 30)")
    p.add_argument("--cycles", type=float, default=1.0, help="motion cycles (default 1)")
    p.add_argument("--frames", type=int, default=None,
                   help="exact number of frames over the cycles (default: cycles x period x fps)")
    p.add_argument("--video", metavar="OUT.mp4|OUT.gif", help="write a video")
    p.add_argument("--export-dir", metavar="DIR", help="write one mesh per frame here")
    p.add_argument("--format", default="vtp", help="frame series format: vtp (+ .pvd) or stl")
    p.add_argument("--metrics", metavar="OUT.csv", help="write per-frame metrics as CSV")
    p.add_argument("--size", default=None, metavar="WxH",
                   help=f"video frame size (default {DEFAULT_SIZE[0]}x{DEFAULT_SIZE[1]})")
    p.add_argument("--camera", default=None,
                   help="anterior, posterior, left, right, superior or inferior (default: the "
                        "session's camera, else anterior)")
    p.add_argument("--heatmap", action="store_true", help="colour by displacement (mm)")
    p.add_argument("--ghost", action="store_true", help="show the rest pose translucent")
    p.add_argument("--show-hull", action="store_true", help="show the 8 hull points")
    p.add_argument("--parallel", action="store_true",
                   help="parallel projection (no perspective), e.g. to compare sizes")
    p.add_argument("--antialias", action="store_true",
                   help="smoother edges (4x multisampling; slower in software OpenGL)")
    p.add_argument("--match-ef", action="store_true",
                   help="heartbeat: tune the motion so the MESH ejects the requested fraction "
                        "(the parameter is the control points' ejection fraction)")
    p.add_argument("--decimate", type=int, default=None, metavar="N",
                   help="decimate the mesh to about N vertices first")
    p.add_argument("--cache-dir", default=None, help="weights cache folder")
    p.add_argument("--progress-lines", action="store_true",
                   help="print 'progress DONE TOTAL' lines on stdout (for the GUI)")
    p.set_defaults(func=run)


# ---------------------------------------------------------------------------- validation
def parse_size(text: str | None) -> tuple[int, int]:
    """``"640x480"`` -> (640, 480), checked (even, in range)."""
    from medideform.render.scene import check_size

    if text is None:
        return DEFAULT_SIZE
    m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", text)
    if not m:
        raise MedideformError(f"--size {text!r}: use WIDTHxHEIGHT with even numbers, e.g. 1280x720")
    return check_size((int(m.group(1)), int(m.group(2))))


def parse_sets(items: list[str]) -> dict[str, str]:
    """``["rate=80", ...]`` -> {"rate": "80"}; the motion parses and range-checks the values."""
    out: dict[str, str] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise MedideformError(f"--set {item!r}: use KEY=VALUE, e.g. --set amplitude=1.5")
        out[key.strip()] = value.strip()
    return out


@dataclasses.dataclass
class Plan:
    """Checked outputs of one run."""

    video: Path | None
    export_dir: Path | None
    fmt: str
    metrics: Path | None
    size: tuple[int, int]


def check_outputs(args, input_paths: list[Path]) -> Plan:
    """Validate every output before anything is written."""
    from medideform.animation import SERIES_FORMATS
    from medideform.io.atomic import same_file
    from medideform.render.record import check_video_path
    from medideform.render.scene import CAMERA_PRESETS

    size = parse_size(args.size)
    if not args.fps > 0 or args.fps > MAX_FPS:
        raise MedideformError(f"--fps {args.fps:g}: give a number of frames per second in (0, {MAX_FPS}]")
    if not args.cycles > 0 or args.cycles > 1000:
        raise MedideformError(f"--cycles {args.cycles:g}: give a positive number of cycles (at most 1000)")
    if args.frames is not None and not 1 <= args.frames <= 100000:
        raise MedideformError(f"--frames {args.frames}: give a number of frames from 1 to 100000")
    fmt = args.format.lower().lstrip(".")
    if fmt not in SERIES_FORMATS:
        raise MedideformError(f"--format {args.format!r}: allowed: {', '.join(SERIES_FORMATS)}")
    if args.camera is not None and args.camera not in CAMERA_PRESETS:
        raise MedideformError(f"--camera {args.camera!r}: allowed: {', '.join(CAMERA_PRESETS)}")
    video = check_video_path(args.video, protect=input_paths) if args.video else None
    metrics = Path(args.metrics) if args.metrics else None
    if metrics is not None:
        if metrics.is_dir():
            raise MedideformError(f"--metrics {metrics}: is a folder; give a .csv file name")
        if any(same_file(metrics, p) for p in input_paths):
            raise MedideformError(f"--metrics {metrics}: is an input file; choose another name")
    export_dir = Path(args.export_dir) if args.export_dir else None
    if export_dir is not None and export_dir.exists() and not export_dir.is_dir():
        raise MedideformError(f"--export-dir {export_dir}: exists and is not a folder")
    if video is not None:
        from medideform.io.video import MAX_GIF_FPS, check_video_backend

        if video.suffix.lower() == ".gif" and args.fps > MAX_GIF_FPS:
            raise MedideformError(f"--fps {args.fps:g}: a GIF plays at most {MAX_GIF_FPS} "
                                  "frames per second; lower --fps or record an .mp4")
        check_video_backend(video.suffix.lower().lstrip("."))
    return Plan(video=video, export_dir=export_dir, fmt=fmt, metrics=metrics, size=size)


# ---------------------------------------------------------------------------- progress
class ProgressReporter:
    """A text progress bar on stderr, and optional ``progress DONE TOTAL`` lines on stdout."""

    def __init__(self, lines: bool) -> None:
        self.lines = lines
        self.tty = sys.stderr.isatty()
        self._label = ""
        self._last = 0.0
        self._shown = False

    def phase(self, label: str) -> None:
        self.end()
        self._label = label
        self._last = 0.0
        if self.lines:
            print(f"phase {label}", flush=True)

    def __call__(self, done: int, total: int) -> bool:
        if self.lines:
            print(f"progress {done} {total}", flush=True)
        now = time.monotonic()
        final = done >= total
        if self.tty:
            filled = int(BAR_WIDTH * done / max(total, 1))
            bar = "#" * filled + "-" * (BAR_WIDTH - filled)
            sys.stderr.write(f"\r{self._label:<8} [{bar}] {done}/{total}")
            sys.stderr.flush()
            self._shown = True
        elif final or now - self._last >= LOG_INTERVAL_S:
            sys.stderr.write(f"{self._label} {done}/{total}\n")
            sys.stderr.flush()
            self._last = now
        return True

    def end(self) -> None:
        if self._shown:
            sys.stderr.write("\n")
            sys.stderr.flush()
            self._shown = False


# ---------------------------------------------------------------------------- run
def _open(session, args) -> list[Path]:
    """Open the mesh or session named on the command line; returns the input files."""
    path = Path(args.mesh)
    if not path.exists():
        raise MedideformError(f"{path}: no such file")
    if path.name.lower().endswith(SESSION_SUFFIX):
        for w in session.open_session(path):
            print(f"medideform: warning: {w}", file=sys.stderr)
        return [path, session.mesh_path]
    session.open_mesh(path, decimate=args.decimate)
    return [path]


def _apply_motion(session, args) -> None:
    params = parse_sets(args.sets)
    if args.motion:
        session.set_motion(args.motion, params)
    elif session.motion is not None:
        merged = {**session.motion_params, **params}
        session.set_motion(session.motion.name, merged)
    else:
        names = ", ".join(session.motion_names())
        raise MedideformError(f"--motion is required; choose one of: {names}")


def _apply_controls(session, args, from_session: bool) -> None:
    choice = args.controls
    if choice is None:
        choice = "keep" if from_session else "auto"
    if choice == "auto":
        session.use_suggested_controls()
    elif choice != "keep":
        session.import_controls(choice)


def _fmt_ef(v: float | None) -> str:
    return "n/a" if v is None else f"{100 * v:.1f}%"


def run(args: argparse.Namespace) -> int:
    outcome = animate(args)
    _summary(outcome.session, args, outcome.result, outcome.written, outcome.wall)
    return 0


@dataclasses.dataclass
class Outcome:
    """What :func:`animate` did: the session, the animation result, the files written and the
    wall time in seconds (``medideform batch`` reads these for its summary)."""

    session: object
    result: object
    written: list[Path]
    wall: float


def animate(args: argparse.Namespace) -> Outcome:
    """Everything ``medideform animate`` does except printing its summary.

    ``args`` is this subcommand's parsed arguments; ``medideform batch`` calls this once per case
    so a case runs exactly the code path of the command.
    """
    from medideform.animation import SeriesTarget, Timings, run_animation
    from medideform.render.scene import SceneOptions
    from medideform.session import Session, write_metrics_csv

    t_start = time.perf_counter()
    tm = Timings()
    with tm.measure("load"):
        session = Session(cache_dir=args.cache_dir)
        inputs = _open(session, args)
        from_session = inputs[0].name.lower().endswith(SESSION_SUFFIX)
        _apply_motion(session, args)
        plan = check_outputs(args, [p for p in inputs if p is not None])
        _apply_controls(session, args, from_session)
        times = session.frame_times(fps=args.fps, cycles=args.cycles, frames=args.frames)

    progress = ProgressReporter(args.progress_lines)
    progress.phase("weights")
    with tm.measure("weights"):
        session.compute_weights(progress=progress)
    progress.end()
    target = None
    if args.match_ef:
        target = session.requested_ejection_fraction()
        with tm.measure("ef-matching"):
            value, got = session.match_ejection_fraction()
        reach = "" if got is not None and got >= target - 0.01 else (
            f" (the most this motion can give this mesh; {100 * target:.0f}% is out of reach)")
        print(f"matched ejection fraction: motion parameter {value:.3f} makes the mesh eject "
              f"{100 * (got or 0):.1f}%{reach}", file=sys.stderr)

    scene = writer_cm = None
    series = None
    written: list[Path] = []
    try:
        render = encode = None
        if plan.video is not None:
            from medideform.io.video import VideoWriter
            from medideform.render.record import prepare_scene, scene_renderer

            camera = args.camera or session.camera or "anterior"
            opts = SceneOptions(size=plan.size, heatmap=args.heatmap, ghost=args.ghost,
                                show_hull=args.show_hull, camera=camera,
                                parallel=args.parallel,
                                multi_samples=4 if args.antialias else 0)
            with tm.measure("setup"):
                scene = prepare_scene(session, opts, times)
            render = scene_renderer(scene)
            writer_cm = VideoWriter(plan.video, args.fps, plan.size,
                                    protect=tuple(p for p in inputs if p is not None))
            writer = writer_cm.__enter__()
            encode = writer.append
        if plan.export_dir is not None:
            series = SeriesTarget(plan.export_dir, plan.fmt,
                                  protect=[p for p in inputs if p is not None])
        progress.phase("frames")
        result = run_animation(session, times, metrics=True, render=render, encode=encode,
                               series=series, progress=progress, timings=tm)
        progress.end()
        if writer_cm is not None:
            with tm.measure("encoding"):
                cm, writer_cm = writer_cm, None
                cm.__exit__(None, None, None)
            written.append(plan.video)
        written += result.files
        if target is not None and result.ejection is not None:
            # Report against what the user asked for, not the tuned parameter.
            result.ejection = (result.ejection[0], target)
        if plan.metrics is not None:
            write_metrics_csv(plan.metrics, result.rows, result.ejection,
                              protect=[p for p in inputs if p is not None])
            written.append(plan.metrics)
    except BaseException as exc:
        progress.end()
        if writer_cm is not None:
            # The writer removes its temporary file when it exits with an exception.
            writer_cm.__exit__(type(exc), exc, exc.__traceback__)
        raise
    finally:
        if scene is not None:
            scene.close()

    return Outcome(session, result, written, time.perf_counter() - t_start)


def _summary(session, args, result, written: list[Path], wall: float) -> None:
    out = sys.stdout if not args.progress_lines else sys.stderr
    n = result.frames
    motion = session.motion.name if session.motion else "none"
    print(f"animated {n} frames of {motion} at {args.fps:g} fps "
          f"({result.times[-1] + (result.times[1] - result.times[0] if n > 1 else 0):.3g} s, "
          f"{len(session.controls.labels)} controls, {len(session.rest_points)} vertices)",
          file=out)
    if result.ejection is not None:
        produced, requested = result.ejection
        if produced is None:
            print(f"ejection fraction: requested {_fmt_ef(requested)}, produced n/a "
                  "(open mesh whose holes cannot be capped: no volume)", file=out)
        else:
            basis = session.ejection_fraction_basis
            note = f" (mesh volume, {basis})" if basis != "closed surface" else ""
            print(f"ejection fraction: produced {_fmt_ef(produced)} vs requested "
                  f"{_fmt_ef(requested)}{note}", file=out)
    if result.rows and result.rows[0]["volume_ml"] is not None:
        vols = [r["volume_ml"] for r in result.rows]
        print(f"volume: {min(vols):.2f} .. {max(vols):.2f} ml", file=out)
    if result.rows:
        print(f"max displacement: {max(r['max_displacement_mm'] for r in result.rows):.2f} mm",
              file=out)
    shown = [p for p in written if p.suffix != "" and p.suffix.lower() != f".{args.format}"]
    series = [p for p in written if p not in shown]
    for p in shown:
        print(f"wrote {p}", file=out)
    if series:
        print(f"wrote {len(series)} {args.format} frames in {series[0].parent}", file=out)
    if not written:
        print("wrote nothing (add --video, --export-dir or --metrics)", file=out)
    loop = result.timings.frame_seconds()
    fps = f"{n / loop:.1f} frames/s" if loop > 0 else "n/a"
    print(f"timings: {result.timings.text()}; total {wall:.2f} s; frame loop {fps}", file=out)
