"""Input files the program reads: regular files only, and never more bytes than a cap.

A FIFO blocks ``open()`` forever, ``/dev/zero`` reads without end and a folder cannot be read at
all; each is refused here in one line before anything opens it. Stdlib only (the core imports
no Qt, VTK or pyvista).
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

from medideform.core.errors import MedideformError

#: Largest JSON text (keyframes, sessions) read into memory, in bytes.
MAX_JSON_BYTES = 64 * 1024 * 1024


class InputFileError(MedideformError, ValueError):
    """An input path that is missing, not a regular file, unreadable or too large."""


def _kind(mode: int) -> str:
    if stat.S_ISDIR(mode):
        return "a folder"
    if stat.S_ISFIFO(mode):
        return "a pipe (FIFO)"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


def irregular(path: str | os.PathLike) -> str | None:
    """What ``path`` is if it exists but is not a regular file ("a pipe (FIFO)", "a device"...)."""
    try:
        mode = os.stat(path).st_mode
    except (OSError, ValueError):
        return None
    return None if stat.S_ISREG(mode) else _kind(mode)


def check_regular_file(
    path: str | os.PathLike, what: str = "file", max_bytes: int | None = None
) -> Path:
    """``path`` if it is an existing, readable regular file (of at most ``max_bytes``).

    Only ``stat`` is called: nothing is opened, so a FIFO cannot block.

    Raises
    ------
    InputFileError
        One line: missing, a folder, a FIFO, a device, unreadable, or larger than the cap.
    """
    p = Path(path)
    try:
        st = p.stat()
    except FileNotFoundError:
        raise InputFileError(f"{what} {p} does not exist") from None
    except OSError as exc:
        raise InputFileError(f"{what} {p}: {exc.strerror or exc}") from None
    if not stat.S_ISREG(st.st_mode):
        raise InputFileError(f"{what} {p} is {_kind(st.st_mode)}, not a regular file")
    if not os.access(p, os.R_OK):
        raise InputFileError(f"{what} {p} is not readable (permission denied)")
    if max_bytes is not None and st.st_size > max_bytes:
        raise InputFileError(
            f"{what} {p} is {st.st_size / 2**20:.0f} MiB; the limit is {max_bytes / 2**20:.0f} MiB"
        )
    return p


def read_text_limited(
    path: str | os.PathLike, what: str = "file", max_bytes: int = MAX_JSON_BYTES
) -> str:
    """The UTF-8 text of a regular file of at most ``max_bytes`` (checked before and while reading).

    Raises
    ------
    InputFileError
        As :func:`check_regular_file`, or the file grew past the cap, or it is not UTF-8.
    """
    p = check_regular_file(path, what, max_bytes)
    try:
        # O_NONBLOCK: should the path be swapped for a FIFO after the check, open() still returns.
        fd = os.open(p, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
        with os.fdopen(fd, "rb") as fh:
            if not stat.S_ISREG(os.fstat(fh.fileno()).st_mode):
                raise InputFileError(f"{what} {p} is not a regular file")
            data = fh.read(max_bytes + 1)
    except OSError as exc:
        raise InputFileError(f"{what} {p}: {exc.strerror or exc}") from None
    if len(data) > max_bytes:
        raise InputFileError(f"{what} {p} is larger than {max_bytes / 2**20:.0f} MiB (the limit)")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InputFileError(f"{what} {p} is not UTF-8 text (byte {exc.start})") from None
