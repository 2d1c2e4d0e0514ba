"""Autosave and crash restore: one slot per running window, restore offered for every orphan.

Each window owns a slot folder ``<state>/autosave/<pid>-<start>/`` holding:

- ``lock``: an exclusive ``flock`` the window holds while it runs; the kernel releases it when
  the process ends, however it ends (crash, kill -9, power loss of the session);
- ``running.json``: the owner's pid, its start time (``/proc/<pid>/stat``, clock ticks since
  boot) and the boot id, plus the project the session came from (``origin``) and its mesh;
- ``session.mdf.json``: the autosave, written every ``AUTOSAVE_S`` seconds when changed.

A slot's owner is gone when its lock is free and no live process has that pid with that start
time on this boot (a reused pid has another start time). Every orphan with an autosave is
offered for restore; the window that offers it takes its lock, so two windows never restore
the same slot. A restored session saves to the project it came from (or asks for a path).
A clean exit deletes the window's slot. Everything here tolerates a broken state folder: the
window then starts with one warning and without autosave.
"""

from __future__ import annotations

import errno
import fcntl
import itertools
import json
import logging
import os
import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from PyQt5 import QtCore, QtWidgets

from medideform.gui.errors import ErrorReporter
from medideform.gui.state import WindowState
from medideform.gui.status import StatusPanel

if TYPE_CHECKING:
    from medideform.gui.files import FileController
    from medideform.session import Session
from medideform.formats import SESSION_SUFFIX

log = logging.getLogger("medideform.gui")

#: Seconds between autosaves of a changed session (MEDIDEFORM_AUTOSAVE_S overrides).
AUTOSAVE_S = 30.0
AUTOSAVE_DIR = "autosave"
AUTOSAVE_NAME = "session" + SESSION_SUFFIX
RUNNING_MARKER = "running.json"
LOCK_NAME = "lock"
#: Largest pid Linux can hand out (``pid_max`` is at most 2**22); anything above is corrupt.
PID_MAX = 2**22
#: Largest owner record read (it is a few hundred bytes).
MAX_MARKER_BYTES = 65536


_SLOT_NUMBERS = itertools.count()


def boot_id() -> str:
    """This boot's id (a start time means nothing across reboots)."""
    try:
        return Path("/proc/sys/kernel/random/boot_id").read_text().strip()
    except OSError:
        return ""


def process_start(pid: int) -> int | None:
    """Start time of process ``pid`` in clock ticks since boot, or None if there is none."""
    if not 0 < pid <= PID_MAX:
        return None
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    # The command name (field 2) may hold spaces and ')': fields count from the last ')'.
    fields = text[text.rfind(")") + 2 :].split()
    try:
        return int(fields[19])  # field 22 of stat(5)
    except (IndexError, ValueError):
        return None


def owner_alive(record: dict) -> bool:
    """True if the process that wrote ``record`` still runs (pid, start time and boot agree)."""
    pid, start = record.get("pid"), record.get("start")
    if not isinstance(pid, int) or isinstance(pid, bool) or not isinstance(start, int):
        return False
    if record.get("boot") and record.get("boot") != boot_id():
        return False
    return process_start(pid) == start


def read_record(slot: Path) -> tuple[dict | None, str | None]:
    """The slot's owner record, or (None, why it is unusable)."""
    path = slot / RUNNING_MARKER
    try:
        if path.stat().st_size > MAX_MARKER_BYTES or not path.is_file():
            return None, f"{path} is not an owner record"
        record = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return None, None
    except (OSError, UnicodeDecodeError, ValueError, RecursionError) as exc:
        return None, f"{path} is unreadable or corrupt ({type(exc).__name__})"
    if not isinstance(record, dict):
        return None, f"{path} is corrupt (not an object)"
    pid = record.get("pid")
    if not isinstance(pid, int) or isinstance(pid, bool) or not 0 < pid <= PID_MAX:
        return record, f"{path} holds pid {str(pid)[:24]}, which no process can have; ignored"
    return record, None


def _lock(path: Path) -> int | None:
    """An fd holding an exclusive lock on ``path`` (created if missing), or None if it is held.

    Raises
    ------
    OSError
        The lock file cannot be opened or locking is not supported there.
    """
    fd = os.open(
        path, os.O_RDWR | os.O_CREAT, 0o600
    )  # O_CLOEXEC by default: children never hold it
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as exc:
        os.close(fd)
        if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
            return None
        raise
    return fd


def _write_json(path: Path, data: dict) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(data), encoding="utf-8")
    os.replace(tmp, path)


@dataclass
class Slot:
    """One autosave slot folder and the lock that says its owner runs."""

    path: Path
    fd: int

    @property
    def session(self) -> Path:
        return self.path / AUTOSAVE_NAME

    def record(self) -> dict:
        rec, _ = read_record(self.path)
        return rec or {}

    @classmethod
    def create(cls, root: Path) -> Slot:
        """A new slot for this process under ``root`` (raises OSError if the folder is unusable)."""
        root.mkdir(parents=True, exist_ok=True)
        pid = os.getpid()
        start = process_start(pid) or 0
        path = root / f"{pid}-{start}-{next(_SLOT_NUMBERS)}"  # one process may run several windows
        path.mkdir(exist_ok=True)
        fd = _lock(path / LOCK_NAME)
        if fd is None:
            raise OSError(errno.EBUSY, "the autosave slot is locked by another window", str(path))
        slot = cls(path, fd)
        slot.write_record(origin=None, mesh=None)
        return slot

    def write_record(self, origin: Path | None, mesh: Path | None) -> None:
        pid = os.getpid()
        _write_json(
            self.path / RUNNING_MARKER,
            {
                "pid": pid,
                "start": process_start(pid) or 0,
                "boot": boot_id(),
                "origin": None if origin is None else str(Path(origin).resolve()),
                "mesh": None if mesh is None else str(mesh),
                "saved": time.time(),
            },
        )

    def release(self, remove: bool = True) -> None:
        """Delete the slot (a clean exit, or its session was taken over) and drop the lock."""
        if remove:
            shutil.rmtree(self.path, ignore_errors=True)
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1


def claim_orphans(root: Path, own: Path | None) -> tuple[list[Slot], list[str]]:
    """Lock every slot under ``root`` whose owner is gone and that holds an autosave.

    Orphans without an autosave are deleted. Returns the claimed slots, newest autosave first,
    and one-line warnings about slots that could not be judged.
    """
    claimed: list[Slot] = []
    warnings: list[str] = []
    try:
        entries = sorted(p for p in root.iterdir() if p.is_dir() and p != own)
    except FileNotFoundError:
        return [], []
    for path in entries:
        record, why = read_record(path)
        if why:
            warnings.append(why)
        if record is not None and owner_alive(record):
            continue
        try:
            fd = _lock(path / LOCK_NAME)
        except OSError as exc:
            warnings.append(f"{path}: cannot be locked ({exc.strerror or exc})")
            continue
        if fd is None:
            continue  # its owner (or another window that took it over) holds it
        slot = Slot(path, fd)
        if slot.session.is_file():
            claimed.append(slot)
        else:
            slot.release(remove=True)
    claimed.sort(key=lambda s: s.session.stat().st_mtime if s.session.exists() else 0, reverse=True)
    return claimed, warnings


class Autosaver(QtCore.QObject):
    """This window's autosave slot, the timer that saves into it, and restore of orphans.

    Parameters
    ----------
    session : Session
        What is autosaved.
    state : WindowState
        Shared with the window's other parts: ``dirty`` (autosave only a changed session,
        clear it once saved), ``path`` (the project a restored session saves to), ``loading``
        and ``closing``.
    files : FileController
        Writes the session (``save_to``) and opens a restored one (``open_path``).
    errors : ErrorReporter
        Where the state folder's problems and a failed restore are said.
    status : StatusPanel
        Status messages (a restore offer when not interactive).
    state_dir : Path
        The state folder; the slots are in its ``autosave`` folder.
    warnings : list of str
        The state folder's problems found so far (:meth:`report_state_warnings` shows them
        with the slots' own). Autosave is off when there are any.
    interval_s : float
        Seconds between autosaves of a changed session.
    parent : QWidget
        The window (parent of the dialogs).
    interactive : bool
        False: never a dialog (the restore offer is a status message).
    """

    def __init__(
        self,
        session: Session,
        state: WindowState,
        files: FileController,
        errors: ErrorReporter,
        status: StatusPanel,
        state_dir: Path,
        warnings: list[str],
        interval_s: float,
        parent: QtWidgets.QWidget,
        interactive: bool = True,
    ) -> None:
        super().__init__(parent)
        self.session = session
        self.state = state
        self.files = files
        self.errors = errors
        self.status = status
        self.parent_widget = parent
        self.interactive = interactive
        self.warnings = list(warnings)
        #: Autosave works (False once the state folder or the slot proved unusable).
        self.enabled = not warnings
        self.slot: Slot | None = None
        self.orphans: list[Slot] = []
        self._adopted: list[Slot] = []
        self.timer = QtCore.QTimer(self)
        self.timer.setInterval(int(interval_s * 1000))
        self.timer.timeout.connect(self.autosave)
        self.timer.start()
        if self.enabled:
            self._claim(state_dir / AUTOSAVE_DIR)

    def _claim(self, root: Path) -> None:
        """Create this window's slot and claim the orphans."""
        try:
            self.slot = Slot.create(root)
            self.orphans, warnings = claim_orphans(root, self.slot.path)
        except OSError as exc:
            self.enabled = False
            self.warnings.append(
                f"Autosave is off for this window: {root} is unusable ({exc.strerror or exc})."
            )
            return
        self.warnings += warnings

    def report_state_warnings(self) -> None:
        """The state folder's problems as one warning (dialog or status bar); details in the log."""
        if not self.warnings or self.state.closing:
            return
        for w in self.warnings:
            log.warning("%s", w)
        more = len(self.warnings) - 1
        self.errors.report(self.warnings[0] + (f" ({more} more in the log)" if more > 0 else ""))
        self.warnings = []

    @property
    def restore_candidates(self) -> list[Path]:
        """Autosaved sessions of windows that ended without closing, newest first."""
        return [s.session for s in self.orphans]

    @property
    def restore_candidate(self) -> Path | None:
        """The newest of :attr:`restore_candidates`, or None."""
        return self.orphans[0].session if self.orphans else None

    def autosave(self) -> Path | None:
        """Save to this window's slot if something changed (timer-driven)."""
        st = self.state
        if self.slot is None or not st.dirty or not self.session.has_mesh or st.loading:
            return None
        path = self.slot.session
        try:
            self.files.save_to(path)
            self.slot.write_record(st.path, self.session.mesh_path)
        except Exception as exc:  # autosave must never interrupt the user
            log.warning("autosave failed: %s", exc)
            return None
        st.dirty = False
        self.drop_adopted()  # the restored work now lives in this window's own slot
        return path

    def drop_adopted(self) -> None:
        """Delete the restored slots: their work is safe (saved or autosaved) elsewhere now."""
        for slot in self._adopted:
            slot.release(remove=True)
        self._adopted = []

    def offer_restore(self) -> None:
        """Offer the orphaned autosaves (a status message, never a blocking dialog, when not
        interactive)."""
        if not self.orphans:
            return
        n = len(self.orphans)
        what = "A session" if n == 1 else f"{n} sessions"
        if not self.interactive:
            self.status.message(
                f"{what} ended unexpectedly: File > Restore autosave brings "
                f"{'it' if n == 1 else 'them'} back.",
                15000,
            )
            return
        slot = self.orphans[0]
        box = QtWidgets.QMessageBox(
            QtWidgets.QMessageBox.Question,
            "Restore session",
            f"{what} did not close properly. Restore {self._describe(slot)}?"
            + ("" if n == 1 else " (File > Restore autosave lists the others.)"),
            QtWidgets.QMessageBox.Yes | QtWidgets.QMessageBox.No,
            self.parent_widget,
        )
        box.setWindowModality(QtCore.Qt.WindowModal)
        box.finished.connect(
            lambda r: (
                self.restore_autosave(slot.session)
                if r == QtWidgets.QMessageBox.Yes
                else self.discard_autosave(slot.session)
            )
        )
        box.open()

    @staticmethod
    def _describe(slot: Slot) -> str:
        rec = slot.record()
        name = (
            Path(rec["origin"]).name
            if rec.get("origin")
            else (Path(rec["mesh"]).name if rec.get("mesh") else "the autosaved session")
        )
        try:
            when = time.strftime("%H:%M", time.localtime(slot.session.stat().st_mtime))
        except OSError:
            when = "?"
        return f"{name} (autosaved at {when})"

    def _slot_of(self, path: Path | None) -> Slot | None:
        if path is None:
            return self.orphans[0] if self.orphans else None
        for slot in self.orphans:
            if slot.session == Path(path):
                return slot
        return None

    def discard_autosave(self, path: Path | None = None) -> None:
        """Delete an orphaned autosave the user chose not to restore."""
        slot = self._slot_of(path)
        if slot is not None:
            self.orphans.remove(slot)
            slot.release(remove=True)

    def restore_autosave(self, path: Path | None = None) -> bool:
        """Restore an orphaned autosave (the newest by default; the user picks when several).

        Its work becomes this window's unsaved session: Save writes to the project it came
        from, or asks for a path if it had none. The orphan's slot is deleted once this
        window has autosaved or saved it, or exits cleanly.
        """
        if path is None and len(self.orphans) > 1 and self.interactive:
            names = [self._describe(s) for s in self.orphans]
            choice, ok = QtWidgets.QInputDialog.getItem(
                self.parent_widget,
                "Restore autosave",
                "Sessions that did not close properly:",
                names,
                0,
                False,
            )
            if not ok:
                return False
            path = self.orphans[names.index(choice)].session
        slot = self._slot_of(path)
        if slot is None or not slot.session.is_file():
            self.errors.report("There is no autosaved session to restore.")
            return False
        origin = slot.record().get("origin")
        origin_path = Path(origin) if origin else None
        if not self.files.open_path(
            slot.session, on_opened=lambda: self._restored(slot, origin_path)
        ):
            return False
        self.orphans.remove(slot)
        return True

    def _restored(self, slot: Slot, origin: Path | None) -> None:
        """Called once the restored session is in: it belongs to its project, and is unsaved."""
        self.state.path = origin
        self.state.dirty = True
        self._adopted.append(slot)
        where = origin.name if origin is not None else "a new file (Save asks where)"
        self.status.message(f"Restored the autosaved session; Save writes to {where}.", 10000)

    def stop(self) -> None:
        """A clean exit: delete this window's slot and the adopted ones; let go of the others."""
        self.timer.stop()
        if self.slot is not None:
            self.slot.release(remove=True)
            self.slot = None
        self.drop_adopted()
        for slot in self.orphans:
            slot.release(remove=False)  # still orphaned: the next window offers them
        self.orphans = []
