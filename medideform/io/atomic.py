"""Atomic writes and our temporary files.

A file is written to a temporary beside its target, then renamed over it, so no reader sees
half a file. Every temporary (file or staging folder) is named

    ``.medideform-tmp-<pid>-<start>-<host>-<random>-<name>``

where ``<pid>`` and ``<start>`` (the process's start time in clock ticks, 0 where unknown)
identify the process that made it and ``<host>`` the machine and boot. A later run that finds
such a name can prove it is a leftover of ours — the same host and boot, and that process is
gone (not running, or its pid reused by a process that started at another time) — and remove
it (:func:`sweep_stale`); anything else is left alone.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import re
import secrets
import shutil
import signal
import socket
import time
from collections.abc import Iterator
from pathlib import Path


def _umask() -> int:
    # os.umask can only be read by setting it; do it once, at import, before any threads.
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


#: Mode of the files we write: what open() would give (mkstemp's temp files are 0600).
FILE_MODE = 0o666 & ~_umask()
#: Mode of the folders we create.
DIR_MODE = 0o777 & ~_umask()
#: Every temporary file or folder we create starts with this.
TMP_PREFIX = ".medideform-tmp-"
#: A leftover is removed only once it is at least this old (seconds): a process of another
#: PID namespace on the same host could otherwise lose a file it has just made.
STALE_MIN_AGE_S = 1.0
#: Signals that interrupt a run the way Ctrl-C does (and are held back during a commit).
INTERRUPT_SIGNALS = tuple(
    getattr(signal, n) for n in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, n)
)
#: Longest name we give a temporary (most file systems allow 255 bytes).
_MAX_NAME_BYTES = 240
_TMP_RE = re.compile(re.escape(TMP_PREFIX) + r"(\d+)-(\d+)-([0-9a-f]{8})-([0-9a-z]+)-")


def _start_ticks(pid: int) -> int:
    """Start time of process ``pid`` in clock ticks since boot (Linux), 0 where unknown."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as fh:
            stat = fh.read()
    except OSError:
        return 0
    # The command name (field 2) is in parentheses and may hold spaces: split after it.
    fields = stat[stat.rfind(b")") + 2 :].split()
    try:
        return int(fields[19])
    except (IndexError, ValueError):
        return 0


def _host_tag() -> str:
    boot = ""
    with contextlib.suppress(OSError):
        with open("/proc/sys/kernel/random/boot_id") as fh:
            boot = fh.read().strip()
    return hashlib.sha256(f"{socket.gethostname()}|{boot}".encode()).hexdigest()[:8]


_OWNER: tuple[int, str] | None = None


def _owner() -> str:
    """``<pid>-<start>-<host>`` of this process (recomputed after a fork)."""
    global _OWNER
    pid = os.getpid()
    if _OWNER is None or _OWNER[0] != pid:
        _OWNER = (pid, f"{pid}-{_start_ticks(pid)}-{_host_tag()}")
    return _OWNER[1]


def temp_name(name: str) -> str:
    """A fresh temporary name for ``name`` (its suffix kept: VTK and ffmpeg choose the
    format by it), unique to this process."""
    head = f"{TMP_PREFIX}{_owner()}-{secrets.token_hex(4)}-"
    room = _MAX_NAME_BYTES - len(head.encode())
    tail = name
    while len(tail.encode()) > room:  # keep the end of the name, where the suffix is
        tail = tail[1:]
    return head + tail


def is_ours(name: str) -> bool:
    """True when ``name`` is one of our temporary names."""
    return _TMP_RE.match(name) is not None


def _alive(pid: int, start: int) -> bool:
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError, OSError):
        return True  # someone else's running process: not provably gone
    # A reused pid belongs to a process that started at another time.
    return not (start and _start_ticks(pid) not in (0, start))


def is_stale(path: str | os.PathLike, now: float | None = None) -> bool:
    """True when ``path`` is a temporary of ours whose process is provably gone."""
    p = Path(path)
    m = _TMP_RE.match(p.name)
    if m is None:
        return False
    pid, start, host = int(m.group(1)), int(m.group(2)), m.group(3)
    if host != _host_tag() or (pid == os.getpid() and start == _start_ticks(pid)):
        return False
    try:
        age = (time.time() if now is None else now) - p.lstat().st_mtime
    except OSError:
        return False
    return age >= STALE_MIN_AGE_S and not _alive(pid, start)


def sweep_stale(folder: str | os.PathLike) -> list[Path]:
    """Remove our provably stale temporaries (files and staging folders) in ``folder``.

    Returns the paths removed. Errors are ignored: a leftover we cannot remove is harmless.
    A staging folder is first offered to :func:`medideform.io.series.recover_staging`, which
    puts back anything of the user's a killed commit had moved (see there).
    """
    removed: list[Path] = []
    try:
        entries = list(Path(folder).iterdir())
    except OSError:
        return removed
    for p in entries:
        if not is_stale(p):
            continue
        try:
            if p.is_dir() and not p.is_symlink():
                from medideform.io.series import recover_staging

                recover_staging(p)
                shutil.rmtree(p)
            else:
                p.unlink()
        except OSError:
            continue
        removed.append(p)
    return removed


@contextlib.contextmanager
def atomic_path(target: str | os.PathLike, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path beside ``target``; rename it over ``target`` on success.

    On any exception the temporary file is removed and ``target`` is left untouched. The
    temporary keeps the target's suffix (``suffix`` overrides it) because writers such as VTK
    and imageio choose the format from it.
    """
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    name = target.name if suffix is None else target.stem + suffix
    tmp_path = make_temp_file(target.parent, name)
    try:
        yield tmp_path
        os.chmod(tmp_path, FILE_MODE)
        os.replace(tmp_path, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp_path.unlink()
        raise


def make_temp_file(folder: Path, name: str) -> Path:
    """Create an empty temporary file (mode 0600) for ``name`` in ``folder``; returns its path."""
    while True:
        p = Path(folder) / temp_name(name)
        try:
            fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        except FileExistsError:
            continue
        os.close(fd)
        return p


def make_temp_dir(folder: Path, name: str) -> Path:
    """Create an empty temporary folder for ``name`` in ``folder``; returns its path."""
    while True:
        p = Path(folder) / temp_name(name)
        try:
            p.mkdir(mode=0o700)
        except FileExistsError:
            continue
        os.chmod(p, DIR_MODE)
        return p


def write_bytes_atomic(target: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``target`` atomically."""
    with atomic_path(target) as tmp:
        tmp.write_bytes(data)


def write_text_atomic(target: str | os.PathLike, text: str) -> None:
    """Write UTF-8 ``text`` to ``target`` atomically."""
    write_bytes_atomic(target, text.encode("utf-8"))


def same_file(a: str | os.PathLike, b: str | os.PathLike) -> bool:
    """True when ``a`` and ``b`` name the same existing file (an export would overwrite input)."""
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


@contextlib.contextmanager
def signals_held() -> Iterator[None]:
    """Hold back SIGINT, SIGTERM and SIGHUP while the block runs (a commit of a few renames
    must not stop half way); they are delivered when it ends. A no-op off the main thread or
    where the platform cannot block signals."""
    import threading

    if (
        not hasattr(signal, "pthread_sigmask")
        or threading.current_thread() is not threading.main_thread()
    ):
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, INTERRUPT_SIGNALS)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)
