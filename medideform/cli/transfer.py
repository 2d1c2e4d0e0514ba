"""``medideform transfer MOTION.json MESH --out NEW.json``: put a learned motion on another organ.

Fits a similarity (default) or affine map from the motion's source (frame 0 of its series)
to MESH from landmark pairs. ``--method refit`` (default) moves MESH's vertices by the
source's learned deformation field, taken through the map (displacements mapped by its linear
part), and learns that motion again with MESH's own controls; ``--method controls`` maps the
source's free controls and their displacements directly. Then
``medideform animate MESH --motion learned --set file=NEW.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from medideform.core.labels import control_labels
from medideform.errors import MedideformError


def register(subparsers) -> None:
    from medideform.learn.fit import DEFAULT_SMOOTH, DEFAULT_TARGET_ERROR
    from medideform.learn.transfer import AUTO_LANDMARKS, MAPS, METHODS

    p = subparsers.add_parser(
        "transfer",
        help="map a learned motion onto another organ of the same kind (landmark pairs)",
        description=(
            "Map the control trajectory of a learned motion onto MESH. Landmark pairs come "
            "from --source-landmarks and --target-landmarks (.mrk.json, .fcsv or .csv, paired "
            "by label, else by order), or automatically from both shapes: "
            f"{', '.join(AUTO_LANDMARKS)} (long axis: narrower end = apex)."
        ),
    )
    p.add_argument("motion", metavar="MOTION.json", help="a motion written by `medideform learn`")
    p.add_argument("mesh", metavar="MESH", help="the target organ's mesh")
    p.add_argument("--out", required=True, metavar="NEW.json", help="the transferred motion file")
    p.add_argument(
        "--source-landmarks",
        metavar="FILE",
        default=None,
        help="landmarks on the motion's source (frame 0), in its coordinates",
    )
    p.add_argument(
        "--target-landmarks", metavar="FILE", default=None, help="the same landmarks on MESH"
    )
    p.add_argument(
        "--map",
        choices=MAPS,
        default="similarity",
        help="similarity (rotation, uniform scale, shift; default) or affine",
    )
    p.add_argument(
        "--method",
        choices=METHODS,
        default="refit",
        help="refit: learn the mapped deformation field again with MESH's own "
        "controls (default; no control ends up hugging MESH's surface); "
        "controls: map the source's controls themselves",
    )
    p.add_argument(
        "--smooth",
        type=float,
        default=DEFAULT_SMOOTH,
        metavar="L",
        help=f"refit: smoothness in time (default {DEFAULT_SMOOTH:g})",
    )
    p.add_argument(
        "--target-error",
        type=float,
        default=DEFAULT_TARGET_ERROR,
        metavar="E",
        help=f"refit: error to reach (default {DEFAULT_TARGET_ERROR:g} of the diagonal)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from medideform.cli.learn import check_out
    from medideform.io.atomic import write_text_atomic
    from medideform.io.meshes import load_mesh
    from medideform.learn import motionfile, transfer

    src_path, mesh_path, out = Path(args.motion), Path(args.mesh), Path(args.out)
    for p in (src_path, mesh_path):
        if not p.is_file():
            raise MedideformError(f"{p}: no such file")
    if (args.source_landmarks is None) != (args.target_landmarks is None):
        raise MedideformError(
            "give both --source-landmarks and --target-landmarks, or neither (automatic landmarks)"
        )
    inputs = [src_path, mesh_path] + [
        Path(p) for p in (args.source_landmarks, args.target_landmarks) if p
    ]
    check_out(out, inputs)
    if args.method == "refit":
        from medideform.learn.run import check_options

        check_options(None, args.smooth, args.target_error)
    try:
        doc = json.loads(src_path.read_text(encoding="utf-8"))
        motion = motionfile.parse(doc)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise MedideformError(f"{src_path}: not a readable learned motion ({exc})") from None
    except ValueError as exc:
        raise MedideformError(f"{src_path}: {exc}") from None
    target = load_mesh(mesh_path)
    try:
        if args.source_landmarks:
            from medideform.io.controls import read_controls

            a, b = read_controls(args.source_landmarks), read_controls(args.target_landmarks)
            src, dst = transfer.pair_markups(a.labels, a.points, b.labels, b.points)
            how = f"{len(src)} landmark pairs from files"
        else:
            source_marks = doc.get("source", {}).get("landmarks")
            if not isinstance(source_marks, dict) or not all(
                k in source_marks for k in transfer.AUTO_LANDMARKS
            ):
                raise MedideformError(
                    f"{src_path}: carries no automatic landmarks of its "
                    "source; give --source-landmarks and --target-landmarks"
                )
            src, dst = transfer.landmark_arrays(
                source_marks, transfer.auto_landmarks(target.points)
            )
            how = "automatic landmarks (" + ", ".join(transfer.AUTO_LANDMARKS) + ")"
        mapping = transfer.fit_map(src, dst, args.map)
    except ValueError as exc:
        raise MedideformError(str(exc)) from None
    fit_info = dict(doc.get("fit", {}))
    if args.method == "refit":
        from medideform.learn.fit import auto_fit
        from medideform.learn.run import volume_curves

        frames = transfer.resampled_frames(
            motion.controls, motion.is_hull, motion.trajectory, target.points, mapping
        )
        fit = auto_fit(frames, target.faces, target=args.target_error, smooth=args.smooth)
        rest, hull, traj = fit.controls, fit.is_hull, fit.trajectory
        expected, replayed = volume_curves(target.faces, frames, fit.replay())
        mean, mx = fit.worst()
        fit_info = {
            "source_fit": doc.get("fit", {}),
            "free_controls": fit.n_free,
            "smooth": fit.smooth,
            "target_error": args.target_error,
            "worst_mean_error": mean,
            "worst_max_error": mx,
            "errors_are": "fractions of the target's diagonal, against the mapped field",
            "mean_error": fit.mean_error.tolist(),
            "max_error": fit.max_error.tolist(),
            "sweep": fit.sweep,
            "mapped_volume_ml": expected,
            "replayed_volume_ml": replayed,
        }
        refit = (
            f"; refitted with {fit.n_free} free controls: worst frame mean "
            f"{100 * mean:.2f} %, max {100 * mx:.2f} % of the diagonal"
        )
    else:
        rest, hull, traj = transfer.transfer_trajectory(
            motion.controls, motion.is_hull, motion.trajectory, target.points, mapping
        )
        refit = ""
    labels = control_labels(hull)
    new = motionfile.document(
        rest,
        hull,
        labels,
        traj,
        motion.period_s,
        source={
            **doc.get("source", {}),
            "transferred_to": mesh_path.name,
            "landmarks": transfer.auto_landmarks(target.points),
            "map": {
                "kind": mapping.kind,
                "linear": mapping.linear.tolist(),
                "offset": mapping.offset.tolist(),
                "landmark_rms_mm": mapping.rms,
            },
        },
        fit=fit_info,
    )
    write_text_atomic(out, motionfile.dumps(new))
    article = "an" if mapping.kind == "affine" else "a"
    print(
        f"mapped {len(motion.controls) - int(motion.is_hull.sum())} free controls onto "
        f"{mesh_path.name} by {article} {mapping.kind} "
        f"({how}): scale {mapping.scale:.3f}, landmark residual {mapping.rms:.2f} mm{refit}",
        file=sys.stdout,
    )
    print(f"wrote {out}", file=sys.stdout)
    return 0
