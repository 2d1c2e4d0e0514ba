"""Exceptions raised by the array-only core."""

from __future__ import annotations

#: Longest error message shown: a long file name or quoted file content must not flood a
#: terminal or a dialog.
MAX_MESSAGE_CHARS = 600
#: Longest quotation of a file's bytes inside a message.
MAX_QUOTE_CHARS = 40


def printable(text: object, limit: int = MAX_MESSAGE_CHARS) -> str:
    """``text`` as one printable line: whitespace runs collapsed, control and undecodable
    characters escaped (``\\x1b``, ``\\udc8f``), cut to ``limit`` characters with an ellipsis."""
    line = " ".join(str(text).split())
    if not line.isprintable():
        line = "".join(
            ch
            if ch.isprintable()
            else ch.encode("unicode_escape", "backslashreplace").decode("ascii")
            for ch in line
        )
    return line if len(line) <= limit else line[: limit - 3] + "..."


def quote_bytes(data: bytes | str, limit: int = MAX_QUOTE_CHARS) -> str:
    """A short quotation of bytes read from a file: printable ASCII kept, everything else
    escaped as ``\\xNN``, cut to about ``limit`` characters, in single quotes."""
    if isinstance(data, str):
        data = data.encode("utf-8", "backslashreplace")
    out, n = [], 0
    for b in data:
        piece = chr(b) if 0x20 <= b < 0x7F and b not in (0x27, 0x5C) else f"\\x{b:02x}"
        if n + len(piece) > limit:
            return "'" + "".join(out) + "...'"
        out.append(piece)
        n += len(piece)
    return "'" + "".join(out) + "'"


class MedideformError(Exception):
    """Base of every error a user can cause; its message is one actionable line.

    The message is made printable here (see :func:`printable`), so no error line can carry
    raw bytes from a file to a terminal or a dialog, whichever code raised it.
    """

    def __init__(self, *args: object) -> None:
        if args and isinstance(args[0], str):
            args = (printable(args[0]), *args[1:])
        super().__init__(*args)


class OutsideHullError(MedideformError, ValueError):
    """Points lie outside (or on) the convex hull of the control points.

    Attributes
    ----------
    indices : (k,) int64
        The offending point indices.
    """

    def __init__(self, message: str, indices=None) -> None:
        super().__init__(message)
        self.indices = indices


class ConvergenceError(MedideformError, ValueError):
    """The solver did not reach the tolerance for some points (it never returns such rows)."""

    def __init__(self, message: str, indices=None) -> None:
        super().__init__(message)
        self.indices = indices


class CancelledError(MedideformError):
    """A progress callback returned False."""


class MotionParameterError(MedideformError, ValueError):
    """An unknown motion parameter or a value out of its declared range."""


class ControlsFileError(MedideformError, ValueError):
    """A control-point file (.mrk.json, .csv) could not be read or written, or a set of
    control points is malformed."""
