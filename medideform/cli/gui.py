"""``medideform gui [MESH | SESSION.mdf.json] [--motion NAME] [--screenshot OUT --quit-after S]``.

Everything the user can get wrong is checked before a window opens, each as one line on stderr
and exit 2: the file (missing, a folder, a FIFO, a device, unreadable), the motion's name (and
why its plugin is unavailable), ``--size``, ``--quit-after``, ``--time``, and whether there is
a display at all (Qt would abort with signal 6 and a multi-line message).
"""

from __future__ import annotations

import argparse
import ctypes
import ctypes.util
import math
import os
import re

from medideform.cli.info import add_export_options, add_label_options, add_unit_option
from medideform.errors import MedideformError
from medideform.limits import MAX_WINDOW_SIDE, MIN_WINDOW_SIDE

#: The viewport's camera presets (LPS), repeated here so ``--help`` needs no Qt import.
CAMERAS = ("anterior", "posterior", "left", "right", "superior", "inferior")
#: Longest --quit-after / --time in seconds (Qt timers count milliseconds in a 32-bit int).
MAX_SECONDS = 86400.0
#: Qt platforms that need no display server.
HEADLESS_PLATFORMS = ("offscreen", "minimal", "vnc", "eglfs", "linuxfb", "minimalegl")


def parse_window_size(text: str | None) -> tuple[int, int] | None:
    """``"1400x860"`` -> (1400, 860), both sides in [MIN_WINDOW_SIDE, MAX_WINDOW_SIDE].

    Raises
    ------
    MedideformError
        One line saying what is allowed.
    """
    if text is None:
        return None
    m = re.fullmatch(r"\s*(\d{1,9})\s*[xX]\s*(\d{1,9})\s*", text)
    if not m:
        raise MedideformError(f"--size {text[:40]!r}: use WIDTHxHEIGHT in pixels, e.g. 1400x860")
    w, h = int(m.group(1)), int(m.group(2))
    if not (MIN_WINDOW_SIDE <= w <= MAX_WINDOW_SIDE and MIN_WINDOW_SIDE <= h <= MAX_WINDOW_SIDE):
        raise MedideformError(
            f"--size {w}x{h}: width and height must be from {MIN_WINDOW_SIDE} "
            f"to {MAX_WINDOW_SIDE} pixels"
        )
    return w, h


def _seconds(value: float | None, flag: str, allow_zero: bool) -> float | None:
    if value is None:
        return None
    low_ok = value >= 0 if allow_zero else value > 0
    if not (math.isfinite(value) and low_ok and value <= MAX_SECONDS):
        kind = "a number of seconds from 0" if allow_zero else "a positive number of seconds"
        raise MedideformError(f"{flag} {value:g}: give {kind} up to {MAX_SECONDS:g}")
    return float(value)


def display_problem(env: os._Environ | dict | None = None) -> str | None:
    """Why Qt could not open a window here (one line), or None if it can.

    A headless ``QT_QPA_PLATFORM`` needs nothing; Wayland needs ``WAYLAND_DISPLAY``; X needs
    ``DISPLAY`` and an X server that accepts a connection (probed with libxcb, as Qt's xcb
    plugin does, so a stale ``DISPLAY`` is caught too).
    """
    env = os.environ if env is None else env
    platform = env.get("QT_QPA_PLATFORM", "").split(":")[0].strip().lower()
    if platform in HEADLESS_PLATFORMS:
        return None
    if platform.startswith("wayland") or (not platform and env.get("WAYLAND_DISPLAY")):
        return None if env.get("WAYLAND_DISPLAY") else "WAYLAND_DISPLAY is not set"
    display = env.get("DISPLAY", "")
    if not display:
        return "there is no display (DISPLAY is not set)"
    if not _xcb_connects(display):
        return f"the display {display} does not accept connections"
    return None


def _xcb_connects(display: str) -> bool:
    """True if an X server accepts a connection at ``display`` (True if libxcb is missing:
    then Qt says what is wrong itself)."""
    name = ctypes.util.find_library("xcb") or "libxcb.so.1"
    try:
        xcb = ctypes.CDLL(name)
    except OSError:
        return True
    xcb.xcb_connect.restype = ctypes.c_void_p
    xcb.xcb_connect.argtypes = [ctypes.c_char_p, ctypes.c_void_p]
    xcb.xcb_connection_has_error.argtypes = [ctypes.c_void_p]
    xcb.xcb_disconnect.argtypes = [ctypes.c_void_p]
    conn = xcb.xcb_connect(display.encode(), None)
    try:
        return conn is not None and xcb.xcb_connection_has_error(conn) == 0
    finally:
        if conn:
            xcb.xcb_disconnect(conn)


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "gui",
        help="open the desktop application",
        description="Open the window. Without a file it shows the synthetic heart beating. "
        "Without a display, run it under a virtual one: xvfb-run -a medideform gui ...",
    )
    p.add_argument(
        "file",
        nargs="?",
        metavar="MESH|SESSION.mdf.json",
        help="a surface mesh or a saved session (default: the synthetic heart)",
    )
    p.add_argument("--motion", metavar="NAME", help="choose this motion once the mesh is open")
    p.add_argument("--play", action="store_true", help="start playing once the mesh is open")
    p.add_argument(
        "--screenshot",
        metavar="OUT.png",
        help="save a picture of the whole window, then quit (needs --quit-after)",
    )
    p.add_argument(
        "--quit-after",
        type=float,
        metavar="SECONDS",
        help=f"close the window after this many seconds (at most {MAX_SECONDS:g})",
    )
    p.add_argument(
        "--size",
        metavar="WxH",
        help=f"window size in pixels, e.g. 1400x860 ({MIN_WINDOW_SIDE} to {MAX_WINDOW_SIDE} each)",
    )
    p.add_argument("--camera", choices=CAMERAS, help="camera preset once the mesh is open")
    p.add_argument("--heatmap", action="store_true", help="colour the organ by displacement")
    p.add_argument("--ghost", action="store_true", help="show the rest pose translucent")
    p.add_argument("--hide-hull", action="store_true", help="hide the 8 hull points")
    p.add_argument(
        "--time",
        type=float,
        metavar="SECONDS",
        help="show this moment of the motion's cycle, paused (e.g. end-systole)",
    )
    add_unit_option(p)
    add_export_options(p)
    add_label_options(p)
    p.set_defaults(func=run)


def check_args(args: argparse.Namespace) -> tuple[int, int] | None:
    """The checks of the arguments themselves; returns the window size. Raises MedideformError."""
    from medideform.core.inputs import check_regular_file

    size = parse_window_size(args.size)
    if args.screenshot and args.quit_after is None:
        args.quit_after = 5.0
    args.quit_after = _seconds(args.quit_after, "--quit-after", allow_zero=False)
    args.time = _seconds(args.time, "--time", allow_zero=True)
    if args.file is not None:
        check_regular_file(args.file, "the file")
    return size


def check_display() -> None:
    """Qt aborts (signal 6) without a display: say how to get one instead."""
    problem = display_problem()
    if problem is not None:
        raise MedideformError(
            f"cannot open a window: {problem}; run it under a virtual display: "
            "xvfb-run -a medideform gui ... (needs the xvfb package; "
            "see scripts/system-deps.sh)"
        )


def check_motion(name: str | None) -> None:
    """A motion given by name must be available; else one line saying why (or a close name)."""
    if name is None:
        return
    from medideform.plugins import discover_motions, unavailable_reason

    motions, problems = discover_motions()
    if name not in motions:
        raise MedideformError(unavailable_reason(name, motions, problems))


def run(args: argparse.Namespace) -> int:
    from medideform.plugins import start_plugin_check

    start_plugin_check()  # the plugins' child-process check runs while Qt and VTK import
    size = check_args(args)
    from medideform.gui.launch import run as run_gui

    check_motion(args.motion)  # still before any window exists
    check_display()
    return run_gui(
        args.file,
        motion=args.motion,
        screenshot=args.screenshot,
        quit_after=args.quit_after,
        size=size,
        play=True if args.play else None,
        session_options={
            "unit": args.unit,
            "export_unit": args.export_unit,
            "export_space": args.export_space,
        },
        load_options={
            k: v
            for k, v in (
                ("labels", args.labels),
                ("target_vertices", args.target_vertices),
                ("label_table", args.label_names),
            )
            if v
        },
        look={
            "camera": args.camera,
            "heatmap": args.heatmap,
            "ghost": args.ghost,
            "hull": not args.hide_hull,
            "time": args.time,
        },
    )
