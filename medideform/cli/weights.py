"""``medideform weights MESH ...``: compute (or fetch from the cache) a mesh's weight matrix.

Fills the weights cache ahead of time (the GUI and ``animate`` then start at once) and reports
the matrix's quality: rows non-negative, summing to one, reproducing the rest mesh.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from medideform.errors import ExportError, MedideformError


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "weights",
        help="compute a mesh's S-Celestial weights into the cache (optionally save them)",
        description="Compute the weight matrix of MESH (or a .mdf.json session) for its "
        "control points, using and filling the weights cache.",
    )
    p.add_argument("mesh", metavar="MESH", help="mesh file, or a .mdf.json session")
    p.add_argument(
        "--controls",
        default=None,
        metavar="FILE.mrk.json|auto|hull",
        help="control points: a file, 'auto' (hull + the motion's suggestion; "
        "needs --motion) or 'hull' (the 8 hull points; default for a mesh)",
    )
    p.add_argument("--motion", default=None, help="motion whose suggested controls 'auto' uses")
    p.add_argument("--out", default=None, metavar="W.npy", help="also save the matrix (N x n)")
    p.add_argument("--cache-dir", default=None, help="weights cache folder")
    p.add_argument("--decimate", type=int, default=None, metavar="N")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from medideform.cli.animate import ProgressReporter
    from medideform.formats import is_session_path
    from medideform.io.atomic import atomic_path
    from medideform.io.outputs import OutputPlan, check_weights_memory, matrix_bytes
    from medideform.session import Session

    out = Path(args.out) if args.out else None
    if out is not None and out.suffix.lower() != ".npy":
        raise ExportError(f"--out {out.name}: the matrix is saved as .npy")
    session = Session(cache_dir=args.cache_dir)
    path = Path(args.mesh)
    if not path.exists():
        raise MedideformError(f"{path}: no such file")
    is_session = is_session_path(path)
    if is_session:
        for w in session.open_session(path):
            print(f"medideform: warning: {w}", file=sys.stderr)
    else:
        session.open_mesh(path, decimate=args.decimate)
    if args.motion:
        session.set_motion(args.motion)
    choice = args.controls or ("keep" if is_session else "hull")
    if choice == "auto":
        if session.motion is None:
            raise MedideformError("--controls auto needs --motion NAME (whose suggestion to use)")
        session.use_suggested_controls()
    elif choice not in ("hull", "keep"):
        session.import_controls(choice)
    plan = OutputPlan()
    plan.input("the session" if is_session else "the mesh", path)
    plan.input("the session's mesh", session.mesh_path)
    if choice not in ("auto", "hull", "keep"):
        plan.input("the --controls file", Path(choice))
    n, k = len(session.rest_points), len(session.labels)
    plan.output("--out", out, bytes=128 + matrix_bytes(n, k))
    plan.check()
    check_weights_memory(n, k)

    progress = ProgressReporter(lines=False)
    progress.phase("weights")
    t0 = time.perf_counter()
    w = session.compute_weights(progress=progress)
    seconds = time.perf_counter() - t0
    progress.end()

    residual = float(np.abs(w @ session.control_points - session.rest_points).max())
    n, k = w.shape
    print(
        f"weights {n} vertices x {k} controls in {seconds:.2f} s "
        f"(min {w.min():.3g}, max |row sum - 1| {np.abs(w.sum(1) - 1).max():.2g}, "
        f"max |W @ controls - points| {residual:.2g} mm)"
    )
    if out is not None:
        try:
            with atomic_path(out) as tmp:
                np.save(tmp, w, allow_pickle=False)
        except OSError as exc:  # e.g. the disk filled up since the plan was checked
            raise ExportError(f"--out {out}: cannot be written ({exc.strerror or exc})") from None
        print(f"wrote {out}")
    return 0
