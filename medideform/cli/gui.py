"""``medideform gui [MESH | SESSION.mdf.json] [--motion NAME] [--screenshot OUT.png --quit-after S]``."""

from __future__ import annotations

import argparse
from pathlib import Path

from medideform.cli.info import add_export_options, add_unit_option
from medideform.errors import MedideformError

#: The viewport's camera presets (LPS), repeated here so ``--help`` needs no Qt import.
CAMERAS = ("anterior", "posterior", "left", "right", "superior", "inferior")


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"size must look like 1400x860, got {text!r}") from None
    if w < 200 or h < 200:
        raise argparse.ArgumentTypeError("the window needs at least 200x200 pixels")
    return w, h


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "gui", help="open the desktop application",
        description="Open the window. Without a file it shows the synthetic heart beating.")
    p.add_argument("file", nargs="?", metavar="MESH|SESSION.mdf.json",
                   help="a surface mesh or a saved session (default: the synthetic heart)")
    p.add_argument("--motion", metavar="NAME", help="choose this motion once the mesh is open")
    p.add_argument("--play", action="store_true", help="start playing once the mesh is open")
    p.add_argument("--screenshot", metavar="OUT.png",
                   help="save a picture of the whole window, then quit (needs --quit-after)")
    p.add_argument("--quit-after", type=float, metavar="SECONDS",
                   help="close the window after this many seconds")
    p.add_argument("--size", type=_size, metavar="WxH", help="window size, e.g. 1400x860")
    p.add_argument("--camera", choices=CAMERAS, help="camera preset once the mesh is open")
    p.add_argument("--heatmap", action="store_true", help="colour the organ by displacement")
    p.add_argument("--ghost", action="store_true", help="show the rest pose translucent")
    p.add_argument("--hide-hull", action="store_true", help="hide the 8 hull points")
    p.add_argument("--time", type=float, metavar="SECONDS",
                   help="show this moment of the motion's cycle, paused (e.g. end-systole)")
    add_unit_option(p)
    add_export_options(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.screenshot and args.quit_after is None:
        args.quit_after = 5.0
    if args.quit_after is not None and args.quit_after <= 0:
        raise MedideformError("--quit-after needs a positive number of seconds")
    if args.file is not None and not Path(args.file).exists():
        raise MedideformError(f"{args.file} does not exist")
    from medideform.gui.app import run as run_gui

    return run_gui(args.file, motion=args.motion, screenshot=args.screenshot,
                   quit_after=args.quit_after, size=args.size,
                   play=True if args.play else None,
                   session_options={"unit": args.unit, "export_unit": args.export_unit,
                                    "export_space": args.export_space},
                   look={"camera": args.camera, "heatmap": args.heatmap, "ghost": args.ghost,
                         "hull": not args.hide_hull, "time": args.time})
