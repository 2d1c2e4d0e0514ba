"""``medideform batch INPUT... --motion NAME --out DIR``: a cohort of organs, one Dask task each.

Exit status: 0 when every case is ok (or already complete), 1 when some case failed, 2 for a
usage error (then nothing is written).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from medideform.errors import MedideformError

if TYPE_CHECKING:
    from medideform.batch.cohort import Defaults

EPILOG = """\
INPUT is a mesh file, a glob ('meshes/*.vtk', quoted), a folder (searched recursively), or a
CSV manifest with a 'path' column (relative to the manifest) and optional columns overriding
the defaults per case: case (folder name), motion, controls, format, video, metrics, any
animate option with a value (fps, frames, cycles, decimate, size, camera, ...), and any other
column as a motion parameter (or 'set:NAME'); an empty cell keeps the default.

Each case is written to DIR/<case>/ where <case> is the file's stem; when stems clash, each
clashing case gets '-' and 8 hex digits of a hash of its path and parameters (stable across
runs). A case is written into DIR/.staging/ and renamed into place when complete, with
DIR/<case>/case.json (input hashes, parameters, output hashes) written last; a complete case
is skipped by the next run, a failed one is tried again. DIR/summary.csv and
DIR/summary.html list every case.

Local by default: a Dask LocalCluster of N worker processes (one thread each); the weights
cache is shared through MEDIDEFORM_CACHE_DIR. With --scheduler the cases go to an existing
Dask cluster whose workers have medideform installed and see DIR and the inputs at the same
paths (a shared file system)."""


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "batch",
        help="animate a cohort of meshes (local Dask cluster, or an existing one)",
        description="Animate every INPUT with a motion, one task per organ, resumably.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "inputs", nargs="+", metavar="INPUT", help="mesh files, globs, folders or CSV manifests"
    )
    p.add_argument("--motion", help="motion name (see `medideform motions`)")
    p.add_argument(
        "--set",
        dest="sets",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="set a motion parameter for every case (repeatable)",
    )
    p.add_argument(
        "--controls",
        default=None,
        metavar="auto|FILE",
        help="control points: 'auto' (hull + the motion's suggestions; default) "
        "or a .mrk.json file for every case",
    )
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--video", action="store_true", help="write DIR/<case>/<case>.mp4")
    p.add_argument(
        "--format",
        default="vtp",
        help="frame series in DIR/<case>/frames: vtp (+ .pvd), stl, or none",
    )
    p.add_argument("--gltf", action="store_true", help="write DIR/<case>/<case>.glb")
    p.add_argument("--metrics", action="store_true", help="write DIR/<case>/metrics.csv")
    p.add_argument("--fps", default=None, help="frames per second (animate's default: 30)")
    p.add_argument("--cycles", default=None, help="motion cycles (default 1)")
    p.add_argument("--frames", default=None, help="exact number of frames per case")
    p.add_argument(
        "--decimate", default=None, metavar="N", help="decimate each mesh to about N vertices first"
    )
    p.add_argument("--size", default=None, metavar="WxH", help="video frame size")
    where = p.add_mutually_exclusive_group()
    where.add_argument(
        "--workers",
        type=int,
        default=None,
        metavar="N",
        help="local worker processes (default: the cores)",
    )
    where.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="an existing Dask scheduler, e.g. tcp://host:8786",
    )
    cache = p.add_mutually_exclusive_group()
    cache.add_argument(
        "--cache-dir",
        default=None,
        help="weights cache shared by the workers (default: "
        "$MEDIDEFORM_CACHE_DIR or the user's cache)",
    )
    cache.add_argument(
        "--no-cache", action="store_true", help="compute every case's weights (no cache)"
    )
    p.set_defaults(func=run)


def _defaults(args: argparse.Namespace) -> Defaults:
    from medideform.batch.cohort import Defaults
    from medideform.batch.constants import FORMATS
    from medideform.cli.animate import parse_sets

    fmt = args.format.lower().lstrip(".")
    if fmt not in FORMATS:
        raise MedideformError(f"--format {args.format!r}: allowed: {', '.join(FORMATS)}")
    sets = parse_sets(args.sets)
    options = {
        k: getattr(args, k)
        for k in ("fps", "cycles", "frames", "decimate", "size")
        if getattr(args, k) is not None
    }
    controls = args.controls
    if controls not in (None, "auto"):
        controls = str(Path(controls).expanduser().absolute())
    return Defaults(
        motion=args.motion,
        sets=tuple(sorted(sets.items())),
        controls=controls,
        options=tuple(sorted(options.items())),
        fmt=fmt,
        video=args.video,
        metrics=args.metrics,
        gltf=args.gltf,
    )


def run(args: argparse.Namespace) -> int:
    from medideform.batch.cohort import has_animate_option, plan_cohort
    from medideform.batch.progress import Display
    from medideform.batch.report import write_summary
    from medideform.batch.runner import run_batch

    if args.workers is not None and args.workers < 1:
        raise MedideformError(f"--workers {args.workers}: give at least 1")
    if args.gltf and not has_animate_option("--gltf"):
        raise MedideformError("--gltf: not available in this build")
    out = Path(args.out).expanduser()
    specs = plan_cohort(args.inputs, _defaults(args), out)
    cache = False if args.no_cache else args.cache_dir
    if isinstance(cache, str):
        cache = str(Path(cache).expanduser().absolute())
    records = run_batch(
        specs,
        out,
        workers=args.workers,
        scheduler=args.scheduler,
        cache_dir=cache,
        display=Display(total=len(specs)),
    )
    written = write_summary(out, records)
    counts = {s: sum(r.status == s for r in records) for s in ("ok", "skipped", "failed")}
    print(
        f"{len(records)} case{'s' * (len(records) != 1)}: {counts['ok']} ok, {counts['skipped']} "
        "skipped (complete "
        f"from an earlier run), {counts['failed']} failed"
    )
    for rec in records:
        if rec.status == "failed":
            print(f"failed: {rec.spec.name}: {rec.reason}")
    print(f"summary: {written[0]} and {written[1]}")
    return 1 if counts["failed"] else 0
