"""``medideform info FILE`` and ``medideform convert IN OUT``: inspect and convert meshes.

Both load through ``medideform.io.meshes.load_mesh``, so a broken file ends as the dispatcher's
one-line error with exit code 2, never a traceback. The report is in LPS millimetres (and mL)
whatever the file holds; ``convert`` writes back in the input's unit and space unless
``--export-unit``/``--export-space`` say otherwise, always tagged.
"""

from __future__ import annotations

import argparse
import sys

from medideform.errors import ExportError
from medideform.io.units import SPACES, UNITS


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``info`` and ``convert`` subcommands."""
    info = subparsers.add_parser(
        "info",
        help="print what a mesh file holds (counts, holes, orientation, unit guess)",
        description="Load a mesh the way the program does and print its report.",
    )
    info.add_argument(
        "file",
        help="mesh file (.stl .ply .obj .off .vtk .vtp .vtu) or label map "
        "(.nii .nii.gz .nrrd .seg.nrrd .mha .mhd)",
    )
    _add_load_options(info)
    info.add_argument(
        "--json",
        action="store_true",
        help="label map: print its labels as JSON (value, name, voxels, volume, bounds)",
    )
    info.set_defaults(func=run_info)

    convert = subparsers.add_parser(
        "convert",
        help="clean (and optionally decimate) a mesh and write it in another format",
        description="Load, clean, orient outward and optionally decimate a mesh, then write it.",
    )
    convert.add_argument("input", help="mesh file to read")
    convert.add_argument("output", help="file to write (.stl .vtp .ply .obj .vtk); never the input")
    _add_load_options(convert)
    add_export_options(convert)
    convert.set_defaults(func=run_convert)


def _add_load_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--decimate", type=_positive_int, metavar="N", help="simplify to about N vertices"
    )
    parser.add_argument(
        "--keep",
        choices=("all", "largest"),
        default="all",
        help="keep all components or the largest",
    )
    parser.add_argument(
        "--timeout", type=float, default=20.0, metavar="S", help="reader time limit in seconds"
    )
    add_unit_option(parser)
    add_label_options(parser)


def add_unit_option(parser: argparse.ArgumentParser) -> None:
    """``--unit``: the length unit of the mesh file (shared by info, convert, animate, gui)."""
    parser.add_argument(
        "--unit",
        choices=(*UNITS, "auto"),
        default="auto",
        help="length unit of the mesh file (default auto: the file's tag, else a guess from its "
        "size, announced when not mm); everything inside is millimetres",
    )


def add_export_options(parser: argparse.ArgumentParser) -> None:
    """``--export-unit`` and ``--export-space`` for commands that write meshes."""
    parser.add_argument(
        "--export-unit",
        choices=UNITS,
        default=None,
        help="unit of the written mesh files (default: the input's)",
    )
    parser.add_argument(
        "--export-space",
        type=str.upper,
        choices=SPACES,
        default=None,
        metavar="{lps,ras}",
        help="patient space of the written mesh files (default: the input's); every file is "
        "tagged SPACE=... as 3D Slicer reads it",
    )


def print_unit_notice(report, name: str) -> None:
    """Announce a guessed unit other than mm: one line on stderr."""
    notice = report.notice(name)
    if notice:
        print(f"medideform: note: {notice}", file=sys.stderr)


def add_label_options(parser: argparse.ArgumentParser) -> None:
    """``--label``, ``--label-names`` and ``--target-vertices``: how a label map becomes organs."""
    parser.add_argument(
        "--label",
        dest="labels",
        action="append",
        default=None,
        metavar="NAME|VALUE",
        help="label map: the label to make a surface of, by name or value (repeatable: "
        "several organs, one motion)",
    )
    parser.add_argument(
        "--label-names",
        default=None,
        metavar="TABLE",
        help="label map: names for the label values (CSV 'value,name' or a Slicer colour table)",
    )
    parser.add_argument(
        "--target-vertices",
        type=_positive_int,
        default=None,
        metavar="N",
        help="label map: vertices of all chosen organs together (default 30000)",
    )


def label_options(args: argparse.Namespace) -> dict:
    """The label-map keyword arguments of ``load_mesh`` from parsed arguments."""
    return {
        "labels": getattr(args, "labels", None),
        "target_vertices": getattr(args, "target_vertices", None),
        "label_table": getattr(args, "label_names", None),
    }


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected a whole number of vertices, not {text!r}"
        ) from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive number of vertices, not {value}")
    return value


def run_info(args: argparse.Namespace) -> int:
    from medideform.io import labelmaps
    from medideform.io.meshes import load_mesh

    if labelmaps.is_labelmap(args.file) and not args.labels:
        lm = labelmaps.read_labelmap(
            args.file,
            label_table=args.label_names,
            timeout=max(args.timeout, labelmaps.DEFAULT_TIMEOUT),
        )
        if args.json:
            import json

            print(json.dumps(lm.to_json(), indent=2))
        else:
            print(f"file: {lm.path}")
            for line in lm.lines():
                print(line)
        return 0
    mesh = load_mesh(
        args.file,
        decimate=args.decimate,
        keep=args.keep,
        timeout=args.timeout,
        unit=args.unit,
        **label_options(args),
    )
    print_unit_notice(mesh.report, mesh.path.name)
    print(f"file: {mesh.path}")
    for line in mesh.report.lines():
        print(line)
    return 0


def run_convert(args: argparse.Namespace) -> int:
    from pathlib import Path

    from medideform.io.atomic import same_file
    from medideform.io.meshes import WRITE_SUFFIXES, load_mesh, write_mesh
    from medideform.io.units import resolve_export

    out = Path(args.output)
    # Check the cheap things before a long load: the output format and not-the-input.
    if out.suffix.lower() not in WRITE_SUFFIXES:
        raise ExportError(
            f"cannot write '{out.suffix or out.name}': choose one of {', '.join(WRITE_SUFFIXES)}"
        )
    if same_file(out, args.input) or out.resolve() == Path(args.input).resolve():
        raise ExportError(
            f"refusing to overwrite the input mesh {out.name}; choose another output file"
        )
    mesh = load_mesh(
        args.input,
        decimate=args.decimate,
        keep=args.keep,
        timeout=args.timeout,
        unit=args.unit,
        **label_options(args),
    )
    print_unit_notice(mesh.report, mesh.path.name)
    frame = resolve_export(mesh.frame, args.export_unit, args.export_space)
    from medideform.io.outputs import OutputPlan, mesh_bytes

    plan = OutputPlan()  # folder writable, room on the disk: one line before writing
    plan.input("the input mesh", Path(args.input))
    plan.output("OUTPUT", out, bytes=mesh_bytes(len(mesh.points), len(mesh.faces)))
    plan.check()
    write_mesh(out, mesh.points, mesh.faces, protect=(args.input,), frame=frame)
    r = mesh.report
    print(
        f"wrote {out} ({r.vertices:,} vertices, {r.faces:,} triangles, {frame.space} {frame.unit})"
    )
    return 0
