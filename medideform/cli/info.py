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
    info.add_argument("file", help="mesh file (.stl .ply .obj .off .vtk .vtp .vtu)")
    _add_load_options(info)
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
    parser.add_argument("--decimate", type=_positive_int, metavar="N", help="simplify to about N vertices")
    parser.add_argument(
        "--keep", choices=("all", "largest"), default="all", help="keep all components or the largest"
    )
    parser.add_argument("--timeout", type=float, default=20.0, metavar="S", help="reader time limit in seconds")
    add_unit_option(parser)


def add_unit_option(parser: argparse.ArgumentParser) -> None:
    """``--unit``: the length unit of the mesh file (shared by info, convert, animate, gui)."""
    parser.add_argument(
        "--unit", choices=(*UNITS, "auto"), default="auto",
        help="length unit of the mesh file (default auto: the file's tag, else a guess from its "
             "size, announced when not mm); everything inside is millimetres")


def add_export_options(parser: argparse.ArgumentParser) -> None:
    """``--export-unit`` and ``--export-space`` for commands that write meshes."""
    parser.add_argument(
        "--export-unit", choices=UNITS, default=None,
        help="unit of the written mesh files (default: the input's)")
    parser.add_argument(
        "--export-space", type=str.upper, choices=SPACES, default=None, metavar="{lps,ras}",
        help="patient space of the written mesh files (default: the input's); every file is "
             "tagged SPACE=... as 3D Slicer reads it")


def print_unit_notice(report, name: str) -> None:
    """Announce a guessed unit other than mm: one line on stderr."""
    notice = report.notice(name)
    if notice:
        print(f"medideform: note: {notice}", file=sys.stderr)


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number of vertices, not {text!r}") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive number of vertices, not {value}")
    return value


def run_info(args: argparse.Namespace) -> int:
    from medideform.io.meshes import load_mesh

    mesh = load_mesh(args.file, decimate=args.decimate, keep=args.keep, timeout=args.timeout, unit=args.unit)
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
        raise ExportError(f"cannot write '{out.suffix or out.name}': choose one of {', '.join(WRITE_SUFFIXES)}")
    if same_file(out, args.input) or out.resolve() == Path(args.input).resolve():
        raise ExportError(f"refusing to overwrite the input mesh {out.name}; choose another output file")
    mesh = load_mesh(args.input, decimate=args.decimate, keep=args.keep, timeout=args.timeout, unit=args.unit)
    print_unit_notice(mesh.report, mesh.path.name)
    frame = resolve_export(mesh.frame, args.export_unit, args.export_space)
    from medideform.io.outputs import OutputPlan, mesh_bytes

    plan = OutputPlan()  # folder writable, room on the disk: one line before writing
    plan.input("the input mesh", Path(args.input))
    plan.output("OUTPUT", out, bytes=mesh_bytes(len(mesh.points), len(mesh.faces)))
    plan.check()
    write_mesh(out, mesh.points, mesh.faces, protect=(args.input,), frame=frame)
    r = mesh.report
    print(f"wrote {out} ({r.vertices:,} vertices, {r.faces:,} triangles, {frame.space} {frame.unit})")
    return 0
