"""``medideform learn SERIES --out MOTION.json``: fit a motion to a measured 4D series.

Prints the fit error per frame and against the number of controls, and the volume curve
(holes capped) of the measured and replayed frames; writes the motion file atomically, never
over an input. Replay: ``medideform animate FRAME0 --motion learned --set file=MOTION.json``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from medideform.errors import MedideformError


def register(subparsers) -> None:
    from medideform.learn.fit import DEFAULT_SMOOTH, DEFAULT_TARGET_ERROR, MAX_ERROR_FACTOR
    from medideform.learn.motionfile import DEFAULT_PERIOD_S

    p = subparsers.add_parser(
        "learn",
        help="fit a motion to a measured series of meshes (cine MRI / 4D CT surfaces)",
        description=(
            "Fit the free control points, frame by frame, so that W @ controls reproduces each "
            "measured frame (hull fixed). SERIES is a folder of frames, a .pvd, or the frame "
            "files in order; every frame needs the same vertices in the same order, and the "
            "frames sample one cycle uniformly. Frame 0 is the rest mesh. Errors are fractions "
            "of frame 0's bounding-box diagonal."
        ),
    )
    p.add_argument(
        "series",
        nargs="+",
        metavar="SERIES",
        help="a folder of frames, a .pvd, or the frame files in time order",
    )
    p.add_argument("--out", required=True, metavar="MOTION.json", help="the learned motion file")
    p.add_argument(
        "--controls",
        default="auto",
        metavar="auto|FILE",
        help="'auto' (choose how many free controls reach --target-error, spread on "
        "the surface inflated outwards; default) or a control-point file "
        "(.mrk.json, .fcsv, .csv; 8 hull points are added if it has none)",
    )
    p.add_argument(
        "--period",
        type=float,
        default=None,
        metavar="S",
        help=f"seconds per cycle (default {DEFAULT_PERIOD_S:g}; the series does not say)",
    )
    p.add_argument(
        "--smooth",
        type=float,
        default=DEFAULT_SMOOTH,
        metavar="L",
        help="weight of smoothness in time (periodic second difference; 0 = none; "
        f"default {DEFAULT_SMOOTH:g}); large values lose amplitude",
    )
    p.add_argument(
        "--target-error",
        type=float,
        default=DEFAULT_TARGET_ERROR,
        metavar="E",
        help="with --controls auto: the worst frame's mean error to reach, as a "
        f"fraction of the diagonal (default {DEFAULT_TARGET_ERROR:g}); the worst "
        f"vertex must also be within {MAX_ERROR_FACTOR:g} x E",
    )
    p.add_argument(
        "--progress-lines",
        action="store_true",
        help="print 'progress DONE TOTAL' lines on stdout (for the GUI)",
    )
    p.set_defaults(func=run)


def check_out(out: Path, inputs: list[Path]) -> None:
    """The motion file must be a new .json, not a folder and not one of the frames."""
    from medideform.io.atomic import same_file

    if out.suffix.lower() != ".json":
        raise MedideformError(f"--out {out}: the motion is written as .json (e.g. motion.json)")
    if out.is_dir():
        raise MedideformError(f"--out {out}: is a folder; give a .json file name")
    if not out.parent.exists():
        raise MedideformError(f"--out {out}: folder {out.parent} does not exist")
    if any(same_file(out, p) for p in inputs):
        raise MedideformError(f"--out {out}: is an input file; choose another name")


def _pct(x: float) -> str:
    return f"{100 * x:.2f} %"


def run(args: argparse.Namespace) -> int:
    from medideform.cli.animate import ProgressReporter
    from medideform.io.atomic import write_text_atomic
    from medideform.learn.motionfile import dumps
    from medideform.learn.run import check_options, learn
    from medideform.learn.series import series_paths

    out = Path(args.out)
    check_options(args.period, args.smooth, args.target_error)
    inputs = series_paths(args.series)
    check_out(out, inputs + ([Path(args.controls)] if args.controls != "auto" else []))
    if args.controls != "auto" and not Path(args.controls).is_file():
        raise MedideformError(f"--controls {args.controls}: no such file (or use 'auto')")
    reporter = ProgressReporter(args.progress_lines)
    current = [""]

    def progress(phase: str, done: int, total: int) -> bool:
        if phase != current[0]:
            reporter.phase(phase)
            current[0] = phase
        return reporter(done, total)

    # A log (not a terminal) gets no progress lines unless asked: an error stays one line.
    show = args.progress_lines or sys.stderr.isatty()
    try:
        result = learn(
            args.series,
            controls=args.controls,
            period=args.period,
            smooth=args.smooth,
            target=args.target_error,
            progress=progress if show else None,
        )
    finally:
        reporter.end()
    write_text_atomic(out, dumps(result.document))
    _report(result, out, sys.stdout if not args.progress_lines else sys.stderr)
    return 0


def _report(result, out: Path, stream) -> None:
    fit = result.fit
    diag = fit.diagonal
    n = len(result.series.paths)
    print(
        f"learned {n} frames of {fit.controls.shape[0] - fit.n_free} hull + {fit.n_free} free "
        f"controls, {result.series.frames.shape[1]} vertices, diagonal {diag:.1f} mm, "
        f"smooth {fit.smooth:g}",
        file=stream,
    )
    print("controls  worst-frame mean  worst max   (fractions of the diagonal)", file=stream)
    for row in fit.sweep:
        print(
            f"{row['free_controls']:8d}  {_pct(row['mean_error']):>16}  "
            f"{_pct(row['max_error']):>9}",
            file=stream,
        )
    vols = result.measured_ml is not None
    head = "frame  mean error        max error" + ("        measured  replayed" if vols else "")
    print(head, file=stream)
    for k in range(n):
        line = (
            f"{k:5d}  {_pct(fit.mean_error[k]):>7} {fit.mean_error[k] * diag:5.2f} mm  "
            f"{_pct(fit.max_error[k]):>7} {fit.max_error[k] * diag:5.2f} mm"
        )
        if vols:
            line += f"  {result.measured_ml[k]:7.2f} ml {result.replayed_ml[k]:7.2f} ml"
        print(line, file=stream)
    mean, mx = fit.worst()
    print(
        f"worst frame: mean {_pct(mean)} ({mean * diag:.2f} mm), max {_pct(mx)} "
        f"({mx * diag:.2f} mm)",
        file=stream,
    )
    if vols:
        import numpy as np

        ef_m, ef_r = result.ef(result.measured_ml), result.ef(result.replayed_ml)
        corr = float(np.corrcoef(result.measured_ml, result.replayed_ml)[0, 1])
        print(
            f"ejection fraction (holes capped): measured {ef_m:.1f} %, replayed {ef_r:.1f} %; "
            f"volume curves correlate r = {corr:.4f}",
            file=stream,
        )
    print(
        f"timings: reading {result.read_seconds:.2f} s, choosing controls "
        f"{fit.sweep_seconds:.2f} s, weights {fit.weights_seconds:.2f} s, least squares "
        f"{1000 * fit.solve_seconds / n:.2f} ms per frame",
        file=stream,
    )
    print(f"wrote {out}", file=stream)
