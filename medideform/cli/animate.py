"""``medideform animate MESH --motion NAME ...``: frames, video, frame series and metrics, headless.

Everything the user can get wrong (motion, parameters, sizes, paths) is checked before any file
is created: the outputs are planned together (:mod:`medideform.io.outputs`: distinct from each
other and from every input, folders writable, room on the disk). They are written atomically
(video through a temporary file, the series through a staging folder that replaces an older
series in one step, the CSV at the end), so an error, Ctrl-C, SIGTERM or SIGHUP leaves no
half-written file and an older series intact.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import re
import sys
import time
from pathlib import Path

from medideform.cli.info import (
    add_export_options,
    add_label_options,
    add_unit_option,
    print_unit_notice,
)
from medideform.errors import MedideformError
from medideform.formats import is_session_path
from medideform.limits import DEFAULT_FPS, MAX_FPS, MAX_FRAMES
from medideform.limits import DEFAULT_FRAME_SIZE as DEFAULT_SIZE

#: Width of the text progress bar.
BAR_WIDTH = 30
#: A non-terminal stderr gets a progress line at most this often (seconds).
LOG_INTERVAL_S = 2.0

#: Which built-in motions start at rest (checked against the plugins by the tests).
STARTS_AT_REST = ("breathing", "heartbeat", "keyframes", "learned")
REST_POSE_NOTE = (
    "Frame 0 is the rest pose for breathing (end-expiration), heartbeat (end-diastole), "
    "keyframes (the keyframe at t = 0) and learned (the series' frame 0); not for stomach, whose "
    "peristaltic waves are already travelling at t = 0 (no frame of its cycle is the rest pose)."
)
#: Playback speeds --speed accepts (motion seconds per video second).
SPEED_RANGE = (0.01, 100.0)


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "animate",
        help="animate a mesh with a motion: video, frame series, metrics",
        description=(
            "Animate MESH (or a .mdf.json session) with a cyclic motion. Frames span the "
            "cycles uniformly from t = 0, so the result loops seamlessly. "
            f"{REST_POSE_NOTE} "
            "A video lasts cycles x period / speed seconds whatever --frames says: --frames "
            "sets the samples and the frame rate follows; without --frames, --fps sets the "
            "frame rate and the samples follow. The burned-in time is the motion's time."
        ),
    )
    p.add_argument("mesh", metavar="MESH", help="mesh file, or a .mdf.json session")
    p.add_argument(
        "--motion", help="motion name (see `medideform motions`); default: the session's motion"
    )
    p.add_argument(
        "--controls",
        default=None,
        metavar="FILE.mrk.json|auto",
        help="control points file, or 'auto' (8 hull points + the motion's "
        "suggested controls; the default for a mesh)",
    )
    p.add_argument(
        "--set",
        dest="sets",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="set a motion parameter (repeatable)",
    )
    p.add_argument(
        "--fps",
        type=float,
        default=None,
        help=f"video frames per second when --frames is absent (default "
        f"{DEFAULT_FPS:g}; adjusted slightly so the video lasts exactly "
        "cycles x period / speed)",
    )
    p.add_argument("--cycles", type=float, default=1.0, help="motion cycles (default 1)")
    p.add_argument(
        "--frames",
        type=int,
        default=None,
        help="exact number of frames over the cycles; the video's frame rate "
        "follows (default: cycles x period / speed x fps)",
    )
    p.add_argument(
        "--speed",
        type=float,
        default=1.0,
        help="playback speed: 1 = real time (default), 0.5 = slow motion, 2 = twice as fast",
    )
    p.add_argument("--video", metavar="OUT.mp4|OUT.gif", help="write a video")
    p.add_argument("--export-dir", metavar="DIR", help="write one mesh per frame here")
    p.add_argument(
        "--format",
        default="vtp",
        help="frame series format: vtp (a file per frame + .pvd), stl (+ .stl.series), or "
        "vtkhdf (one transient VTKHDF file, topology stored once; ParaView 5.12 or later)",
    )
    p.add_argument("--metrics", metavar="OUT.csv", help="write per-frame metrics as CSV")
    p.add_argument(
        "--gltf",
        metavar="OUT.glb",
        help="write the animation as one binary glTF: the rest mesh (metres, glTF "
        "axes: +Y superior, +Z anterior, +X patient left) with morph targets "
        "and a looping clip, for Blender, PowerPoint, the web, AR viewers",
    )
    p.add_argument(
        "--targets",
        type=int,
        default=None,
        metavar="R",
        help="--gltf/--html: use exactly R morph targets (default: the fewest that "
        "keep every vertex within 1e-3 of the bounding-box diagonal, at most 8)",
    )
    p.add_argument(
        "--html",
        metavar="OUT.html",
        help="write one self-contained page that plays the animation offline "
        "(orbit, play/pause, speed, time slider, metrics curve)",
    )
    p.add_argument(
        "--controls-out",
        metavar="OUT.mrk.json",
        help="save the control points used (auto ones included) as 3D Slicer "
        "markups (LPS mm; .fcsv and .csv also work)",
    )
    p.add_argument(
        "--trajectory-out",
        metavar="OUT.csv",
        help="write every control point's position per frame as CSV: "
        "time_s,label,x_mm,y_mm,z_mm (LPS)",
    )
    p.add_argument(
        "--markups-index",
        type=int,
        default=None,
        metavar="N",
        help="which markups list (0-based) of a --controls .mrk.json file holding several",
    )
    p.add_argument(
        "--size",
        default=None,
        metavar="WxH",
        help=f"video frame size (default {DEFAULT_SIZE[0]}x{DEFAULT_SIZE[1]})",
    )
    p.add_argument(
        "--camera",
        default=None,
        help="anterior, posterior, left, right, superior or inferior (default: the "
        "session's camera, else anterior)",
    )
    p.add_argument("--heatmap", action="store_true", help="colour by displacement (mm)")
    p.add_argument("--ghost", action="store_true", help="show the rest pose translucent")
    p.add_argument("--show-hull", action="store_true", help="show the 8 hull points")
    p.add_argument(
        "--parallel",
        action="store_true",
        help="parallel projection (no perspective), e.g. to compare sizes",
    )
    p.add_argument(
        "--antialias",
        action="store_true",
        help="smoother edges (4x multisampling; slower in software OpenGL)",
    )
    # Matching the mesh's ejection fraction is the default now (ejection_basis=mesh); the
    # flag stays accepted so older command lines still run.
    p.add_argument("--match-ef", action="store_true", help=argparse.SUPPRESS)
    p.add_argument(
        "--decimate",
        type=int,
        default=None,
        metavar="N",
        help="decimate the mesh to about N vertices first",
    )
    p.add_argument("--cache-dir", default=None, help="weights cache folder")
    add_unit_option(p)
    add_export_options(p)
    add_label_options(p)
    p.add_argument(
        "--progress-lines",
        action="store_true",
        help="print 'progress DONE TOTAL' lines on stdout (for the GUI)",
    )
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
    controls_out: Path | None = None
    trajectory_out: Path | None = None


def check_outputs(args, input_paths: list[Path]) -> Plan:
    """Validate the arguments of every output (formats, sizes, rates) before anything runs.

    Where the outputs go is checked later by :func:`plan_outputs`, once the frame count and
    the mesh size (its estimates) are known, still before anything is written.
    """
    from medideform.formats import SERIES_FORMATS
    from medideform.render.record import check_video_path
    from medideform.render.scene import CAMERA_PRESETS

    size = parse_size(args.size)
    if args.fps is not None and (not args.fps > 0 or args.fps > MAX_FPS):
        raise MedideformError(
            f"--fps {args.fps:g}: give a number of frames per second in (0, {MAX_FPS}]"
        )
    if args.fps is not None and args.frames is not None:
        raise MedideformError(
            "--fps and --frames: give one; with --frames the frame rate "
            "follows (frames / (cycles x period / speed))"
        )
    if not SPEED_RANGE[0] <= args.speed <= SPEED_RANGE[1]:
        raise MedideformError(
            f"--speed {args.speed:g}: give a playback speed from "
            f"{SPEED_RANGE[0]:g} to {SPEED_RANGE[1]:g} (1 = real time)"
        )
    if not args.cycles > 0 or args.cycles > 1000:
        raise MedideformError(
            f"--cycles {args.cycles:g}: give a positive number of cycles (at most 1000)"
        )
    if args.frames is not None and not 1 <= args.frames <= MAX_FRAMES:
        raise MedideformError(
            f"--frames {args.frames}: give a number of frames from 1 to {MAX_FRAMES}"
        )
    fmt = args.format.lower().lstrip(".")
    if fmt not in SERIES_FORMATS:
        raise MedideformError(f"--format {args.format!r}: allowed: {', '.join(SERIES_FORMATS)}")
    if args.camera is not None and args.camera not in CAMERA_PRESETS:
        raise MedideformError(f"--camera {args.camera!r}: allowed: {', '.join(CAMERA_PRESETS)}")
    video = check_video_path(args.video) if args.video else None
    metrics = Path(args.metrics) if args.metrics else None
    export_dir = Path(args.export_dir) if args.export_dir else None
    if video is not None:
        from medideform.io.video import MAX_GIF_FPS, check_video_backend

        if video.suffix.lower() == ".gif" and args.fps is not None and args.fps > MAX_GIF_FPS:
            raise MedideformError(
                f"--fps {args.fps:g}: a GIF plays at most {MAX_GIF_FPS} "
                "frames per second; lower --fps or record an .mp4"
            )
        check_video_backend(video.suffix.lower().lstrip("."))
    controls_out, trajectory_out = check_point_outputs(
        args, input_paths, [p for p in (video, metrics) if p]
    )
    return Plan(
        video=video,
        export_dir=export_dir,
        fmt=fmt,
        metrics=metrics,
        size=size,
        controls_out=controls_out,
        trajectory_out=trajectory_out,
    )


def check_point_outputs(
    args, input_paths: list[Path], others: list[Path]
) -> tuple[Path | None, Path | None]:
    """Validate --controls-out and --trajectory-out (and --markups-index) before any writing."""
    from medideform.io.atomic import same_file
    from medideform.io.controls import file_kind

    if args.markups_index is not None and (
        args.controls in (None, "auto", "keep") or file_kind(args.controls) != "json"
    ):
        raise MedideformError(
            "--markups-index picks a list of a --controls FILE.mrk.json; give that file too"
        )
    outs: list[tuple[str, Path]] = []
    if args.controls_out:
        path = Path(args.controls_out)
        try:
            file_kind(path)
        except MedideformError:
            raise MedideformError(
                f"--controls-out {path}: use a .mrk.json (or .fcsv, .csv) file name"
            ) from None
        outs.append(("--controls-out", path))
    if args.trajectory_out:
        path = Path(args.trajectory_out)
        if path.suffix.lower() != ".csv":
            raise MedideformError(f"--trajectory-out {path}: use a .csv file name")
        outs.append(("--trajectory-out", path))
    for k, (flag, path) in enumerate(outs):
        if path.is_dir():
            raise MedideformError(f"{flag} {path}: is a folder; give a file name")
        if any(same_file(path, p) for p in input_paths):
            raise MedideformError(f"{flag} {path}: is an input file; choose another name")
        if any(_same_target(path, p) for p in [*others, *(q for _, q in outs[:k])]):
            raise MedideformError(f"{flag} {path}: another output has this name; choose another")
    found = dict(outs)
    return found.get("--controls-out"), found.get("--trajectory-out")


def _same_target(a: Path, b: Path) -> bool:
    """Two outputs that would land in one file (neither needs to exist yet)."""
    from medideform.io.atomic import same_file

    return same_file(a, b) or os.path.realpath(a) == os.path.realpath(b)


def plan_clock(args, session, plan: Plan):
    """Samples and frame rate so the video lasts cycles x period / speed (checked, one line)."""
    from medideform.io.video import video_clock

    fmt = plan.video.suffix.lower().lstrip(".") if plan.video is not None else "mp4"
    return video_clock(
        session.period,
        args.cycles,
        fps=args.fps,
        frames=args.frames,
        speed=args.speed,
        fmt=fmt,
        default_fps=DEFAULT_FPS,
    )


def input_files(session, args, inputs: list[Path]) -> list[tuple[str, Path]]:
    """Every file this run reads, labelled for messages: the mesh or session, the session's
    mesh, the controls file and any file a motion parameter names (e.g. keyframes)."""
    files = [("the mesh" if len(inputs) == 1 else "the session", inputs[0])]
    if len(inputs) > 1 and inputs[1] is not None:
        files.append(("the session's mesh", inputs[1]))
    if args.controls not in (None, "auto", "keep", "hull"):
        files.append(("the --controls file", Path(args.controls)))
    if getattr(args, "label_names", None):
        files.append(("the --label-names table", Path(args.label_names)))
    for key, value in (session.motion_params or {}).items():
        if isinstance(value, str) and value and Path(value).is_file():
            files.append((f"the {key} file", Path(value)))
    return files


def plan_outputs(
    session,
    args,
    plan: Plan,
    frames: int,
    inputs: list[tuple[str, Path]],
    shared: tuple[Path | None, Path | None] | None = None,
):
    """Check every output together (see :mod:`medideform.io.outputs`); one line on conflict.

    A new output is one ``op.output(flag, path, kind, bytes=...)`` line here.
    """
    from medideform.io.outputs import OutputPlan, csv_bytes, series_bytes, video_bytes

    op = OutputPlan()
    for label, path in inputs:
        op.input(label, path)
    n_points, n_faces = len(session.rest_points), len(session.faces)
    if plan.video is not None:
        op.output(
            "--video",
            plan.video,
            bytes=video_bytes(plan.size, frames, plan.video.suffix.lower().lstrip(".")),
        )
    op.output(
        "--export-dir",
        plan.export_dir,
        "series",
        bytes=series_bytes(n_points, n_faces, frames, plan.fmt),
    )
    op.output("--metrics", plan.metrics, bytes=csv_bytes(frames))
    n_controls = len(session.labels)
    op.output("--controls-out", plan.controls_out, bytes=csv_bytes(n_controls))
    op.output("--trajectory-out", plan.trajectory_out, bytes=csv_bytes(frames * n_controls))
    for flag, path in zip(("--gltf", "--html"), shared or (None, None), strict=True):
        # Rest mesh plus position and normal deltas per target, float32 (a page adds base64).
        op.output(flag, path, bytes=(1 + 2 * 8) * n_points * 12 + n_faces * 12)
    op.check()
    return op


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
    if is_session_path(path):
        for w in session.open_session(path):
            print(f"medideform: warning: {w}", file=sys.stderr)
        return [path, session.mesh_path]
    session.open_mesh(
        path,
        decimate=args.decimate,
        labels=args.labels,
        target_vertices=args.target_vertices,
        label_table=args.label_names,
    )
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
        for note in session.import_controls(choice, markups_index=args.markups_index):
            print(f"medideform: warning: {note}", file=sys.stderr)


def _write_point_outputs(session, plan: Plan, times) -> list[Path]:
    """The controls used (--controls-out) and their positions per frame (--trajectory-out)."""
    import numpy as np

    from medideform.io.controls import write_controls, write_trajectory_csv

    written = []
    if plan.controls_out is not None:
        write_controls(plan.controls_out, session.controls)
        written.append(plan.controls_out)
    if plan.trajectory_out is not None:
        positions = np.stack([session.controls_at(float(t)) for t in times])
        write_trajectory_csv(plan.trajectory_out, times, session.controls.labels, positions)
        written.append(plan.trajectory_out)
    return written


def _fmt_ef(v: float | None) -> str:
    return "n/a" if v is None else f"{100 * v:.1f}%"


def run(args: argparse.Namespace) -> int:
    outcome = animate(args)
    _summary(
        outcome.session,
        args,
        outcome.result,
        outcome.written,
        outcome.wall,
        outcome.clock,
        outcome.controls_ef,
    )
    return 0


@dataclasses.dataclass
class Outcome:
    """What :func:`animate` did: the session, the animation result, the files written and the
    wall time in seconds (``medideform batch`` reads these for its summary)."""

    session: object
    result: object
    written: list[Path]
    wall: float
    clock: object = None
    controls_ef: float | None = None


def animate(args: argparse.Namespace) -> Outcome:
    """Everything ``medideform animate`` does except printing its summary.

    ``args`` is this subcommand's parsed arguments; ``medideform batch`` calls this once per case
    so a case runs exactly the code path of the command.
    """
    from medideform.animation import SeriesTarget, Timings, run_animation
    from medideform.render.scene import SceneOptions
    from medideform.session import Session, write_metrics_csv
    from medideform.share import check_share_outputs, plan_morph_export

    t_start = time.perf_counter()
    tm = Timings()
    with tm.measure("load"):
        session = Session(
            cache_dir=args.cache_dir,
            unit=args.unit,
            export_unit=args.export_unit,
            export_space=args.export_space,
        )
        inputs = _open(session, args)
        print_unit_notice(session.report, session.mesh_path.name)
        from_session = is_session_path(inputs[0])
        _apply_motion(session, args)
        plan = check_outputs(args, [p for p in inputs if p is not None])
        shared = check_share_outputs(
            args.gltf, args.html, args.targets, [p for p in inputs if p is not None]
        )
        clock = plan_clock(args, session, plan)
        _apply_controls(session, args, from_session)
        times = clock.frame_times()
        read = input_files(session, args, inputs)
        plan_outputs(session, args, plan, len(times), read, shared)
        protect = [p for _, p in read]

    progress = ProgressReporter(args.progress_lines)
    progress.phase("weights")
    with tm.measure("weights"):
        session.compute_weights(progress=progress)
    progress.end()
    with tm.measure("ef"):
        calibration = session.calibrate_ejection()
    if calibration is not None and calibration.note():
        print(f"medideform: note: {calibration.note()}", file=sys.stderr)

    morph = None
    if shared != (None, None):
        # Fitted after any EF matching and before any frame is written: a motion the targets
        # cannot follow writes nothing.
        morph = plan_morph_export(session, times, args.targets)
        print(morph.summary(), file=sys.stderr if args.progress_lines else sys.stdout)
    scene = writer_cm = None
    series = None
    written: list[Path] = []
    try:
        render = encode = None
        if plan.video is not None:
            from medideform.io.video import VideoWriter
            from medideform.render.record import prepare_scene, scene_renderer

            camera = args.camera or session.camera or "anterior"
            opts = SceneOptions(
                size=plan.size,
                heatmap=args.heatmap,
                ghost=args.ghost,
                show_hull=args.show_hull,
                camera=camera,
                parallel=args.parallel,
                multi_samples=4 if args.antialias else 0,
                speed=clock.speed,
            )
            with tm.measure("setup"):
                scene = prepare_scene(session, opts, times)
            render = scene_renderer(scene)
            writer_cm = VideoWriter(
                plan.video, clock.fps, plan.size, protect=tuple(protect), frames=clock.frames
            )
            writer = writer_cm.__enter__()
            encode = writer.append
        if plan.export_dir is not None:
            series = SeriesTarget(plan.export_dir, plan.fmt, protect=protect)
        progress.phase("frames")
        result = run_animation(
            session,
            times,
            metrics=True,
            render=render,
            encode=encode,
            series=series,
            progress=progress,
            timings=tm,
        )
        progress.end()
        if writer_cm is not None:
            with tm.measure("encoding"):
                cm, writer_cm = writer_cm, None
                cm.__exit__(None, None, None)
            written.append(plan.video)
        written += result.files
        controls_ef = session.controls_ejection_fraction() if result.ejection is not None else None
        if plan.metrics is not None:
            write_metrics_csv(
                plan.metrics, result.rows, result.ejection, protect=protect, controls_ef=controls_ef
            )
            written.append(plan.metrics)
        written += _write_point_outputs(session, plan, result.times)
        if morph is not None:
            written += morph.write(
                *shared, rows=result.rows, ejection=result.ejection, protect=protect
            )
    except BaseException as exc:
        progress.end()
        if writer_cm is not None:
            # The writer removes its temporary file when it exits with an exception.
            writer_cm.__exit__(type(exc), exc, exc.__traceback__)
        raise
    finally:
        if scene is not None:
            scene.close()

    return Outcome(session, result, written, time.perf_counter() - t_start, clock, controls_ef)


def _summary(
    session, args, result, written: list[Path], wall: float, clock, controls_ef: float | None = None
) -> None:
    out = sys.stdout if not args.progress_lines else sys.stderr
    n = result.frames
    motion = session.motion.name if session.motion else "none"
    speed = "" if clock.speed == 1 else f" at {clock.speed:g}x speed"
    print(
        f"animated {n} frames of {motion} over {clock.motion_s:.4g} s of motion "
        f"({len(session.controls.labels)} controls, {len(session.rest_points)} vertices); "
        f"video {clock.duration_s:.4g} s at {float(clock.fps):.4g} fps{speed}",
        file=out,
    )
    if result.ejection is not None:
        produced, requested = result.ejection
        if produced is None:
            print(
                f"ejection fraction: requested {_fmt_ef(requested)}, produced n/a "
                "(open mesh whose holes cannot be capped: no volume)",
                file=out,
            )
        else:
            basis = session.ejection_fraction_basis
            note = f" (mesh volume, {basis})" if basis != "closed surface" else ""
            print(
                f"ejection fraction: produced {_fmt_ef(produced)} vs requested "
                f"{_fmt_ef(requested)}{note}; the controls' own {_fmt_ef(controls_ef)}",
                file=out,
            )
    if result.rows and result.rows[0]["volume_ml"] is not None:
        vols = [r["volume_ml"] for r in result.rows]
        print(f"volume: {min(vols):.2f} .. {max(vols):.2f} ml", file=out)
    if result.rows:
        print(
            f"max displacement: {max(r['max_displacement_mm'] for r in result.rows):.2f} mm",
            file=out,
        )
    fmt = args.format.lower().lstrip(".")
    # A .vtkhdf holds every frame as a time step: it is listed like the other outputs.
    per_frame = [p for p in written if fmt != "vtkhdf" and p.suffix.lower() == f".{fmt}"]
    frame_files = set(per_frame)
    for p in written:
        if p.suffix == "" or p in frame_files:
            continue
        steps = f" ({n} frames as time steps)" if p.suffix.lower() == ".vtkhdf" else ""
        print(f"wrote {p}{steps}", file=out)
    if per_frame:
        print(f"wrote {len(per_frame)} {args.format} frames in {per_frame[0].parent}", file=out)
    if not written:
        print("wrote nothing (add --video, --export-dir, --metrics, --gltf or --html)", file=out)
    loop = result.timings.frame_seconds()
    fps = f"{n / loop:.1f} frames/s" if loop > 0 else "n/a"
    print(f"timings: {result.timings.text()}; total {wall:.2f} s; frame loop {fps}", file=out)
