"""Discovery of motion plugins: the built-in ones, extra folders, entry points.

A plugin that fails to import or breaks the contract is reported as a :class:`PluginProblem`
and skipped; the others still load (the glue model: a broken plugin is never fatal). Every
plugin is first tried in a child process with a time limit, so one that loops forever, kills
the interpreter or raises ``KeyboardInterrupt`` on import is reported by name, never imported
into this process, and never hangs or ends the program.
"""

from __future__ import annotations

import difflib
import hashlib
import importlib.metadata
import importlib.util
import json
import logging
import math
import os
import select
import signal
import subprocess
import sys
import threading
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any

from medideform.core.errors import MedideformError
from medideform.core.motion import Motion, one_line
from medideform.errors import MotionError
from medideform.resources import BUILTIN_PLUGINS_PACKAGE, bundled_dir

#: Entry-point group through which installed packages provide motions.
ENTRY_POINT_GROUP = "medideform.motions"
#: Environment variable with extra plugin folders (separated by os.pathsep).
PLUGIN_PATH_ENV = "MEDIDEFORM_PLUGIN_PATH"
#: Prefix of the private module names plugin files are imported under (never shadows a package).
MODULE_PREFIX = "medideform_plugin_"
#: Seconds one plugin may take to import and pass its check, in the child process and here.
PLUGIN_TIME_LIMIT_S = 10.0
#: Environment variable overriding ``PLUGIN_TIME_LIMIT_S`` (tests use a short limit).
PLUGIN_TIME_LIMIT_ENV = "MEDIDEFORM_PLUGIN_TIMEOUT_S"
#: Seconds the checking child may take to start (import numpy and medideform) on a busy machine.
PROBE_START_LIMIT_S = 120.0

log = logging.getLogger("medideform.plugins")


@dataclass(frozen=True)
class PluginProblem:
    """A plugin that was skipped: its name (file stem or entry-point name) and why."""

    name: str
    reason: str
    source: str = ""
    #: The plugin's ``NAME`` when it imported that far (so ``--motion NAME`` finds its reason).
    motion: str = ""

    def __str__(self) -> str:
        return f"{self.name}: {self.reason}" + (f" ({self.source})" if self.source else "")


def builtin_plugin_dir() -> Path:
    """The built-in motions: ``medideform.builtin_plugins`` (the repository's ``plugins/``)."""
    return bundled_dir(BUILTIN_PLUGINS_PACKAGE)


def plugin_dirs(extra_dirs: Sequence[str | os.PathLike] = ()) -> list[Path]:
    """Folders searched, in order: the built-ins, ``MEDIDEFORM_PLUGIN_PATH``, ``extra_dirs``."""
    dirs = [builtin_plugin_dir()]
    dirs += [Path(d) for d in os.environ.get(PLUGIN_PATH_ENV, "").split(os.pathsep) if d.strip()]
    dirs += [Path(d) for d in extra_dirs]
    unique: list[Path] = []
    for d in dirs:
        if d.resolve() not in [u.resolve() for u in unique]:
            unique.append(d)
    return unique


def discover_motions(
    extra_dirs: Sequence[str | os.PathLike] = (),
) -> tuple[dict[str, Motion], list[PluginProblem]]:
    """Load every motion plugin that can be found.

    Each plugin is first imported and checked in a separate process (:func:`vet_plugins`) under
    a time limit of ``plugin_time_limit_s()`` seconds: a plugin that hangs, crashes the
    interpreter or exits is reported and never imported here. Only the plugins that passed are
    then imported into this process (and their trial run repeated, under the motion time limit).

    Parameters
    ----------
    extra_dirs : sequence of path
        Folders searched after the built-in ``plugins/`` folder and ``MEDIDEFORM_PLUGIN_PATH``.

    Returns
    -------
    motions : dict of str -> Motion
        By ``NAME``, sorted by name. The first plugin to claim a name keeps it (built-ins first).
    problems : list of PluginProblem
        Plugins that failed to import, broke the contract, ran out of time, or reused a taken name.
    """
    found: dict[str, Motion] = {}
    problems: list[PluginProblem] = []
    candidates = list(_candidates(extra_dirs, problems))
    verdicts = vet_plugins(candidates)
    for cand, verdict in zip(candidates, verdicts, strict=True):
        label, source = cand.label, cand.source
        if verdict.reason is not None:
            problems.append(PluginProblem(label, verdict.reason, source, verdict.motion))
            continue
        try:
            with _own_sigint() as interrupted:
                try:
                    # No time limit around the import itself: the child has timed it, and
                    # interrupting an import half-way (scipy's, say) breaks that package for
                    # the rest of the process. The trial run below is under the motion limits.
                    obj = cand.load()
                    motion = Motion.from_module(obj, source=source)
                    motion.check()
                except KeyboardInterrupt:
                    if interrupted():
                        raise  # the user's own Ctrl-C, not the plugin's
                    raise _PluginRaised(KeyboardInterrupt()) from None
        except MedideformError as exc:
            problems.append(PluginProblem(label, str(exc), source, verdict.motion))
            continue
        except KeyboardInterrupt:
            raise
        except BaseException as exc:  # a plugin may raise anything, even SystemExit, on import
            exc = exc.exc if isinstance(exc, _PluginRaised) else exc
            problems.append(
                PluginProblem(
                    label, f"{type(exc).__name__}: {one_line(exc)}", source, verdict.motion
                )
            )
            continue
        if motion.name in found:
            problems.append(
                PluginProblem(
                    label,
                    f"name '{motion.name}' is already taken by {found[motion.name].source}; "
                    "rename its NAME",
                    source,
                    motion.name,
                )
            )
            continue
        found[motion.name] = motion
    return dict(sorted(found.items())), problems


def get_motion(name: str, extra_dirs: Sequence[str | os.PathLike] = ()) -> Motion:
    """The motion called ``name``.

    Raises
    ------
    MotionError
        No such motion (the message lists the available ones), or its plugin is broken.
    """
    motions, problems = discover_motions(extra_dirs)
    if name in motions:
        return motions[name]
    raise MotionError(unavailable_reason(name, motions, problems))


def unavailable_reason(
    name: str, motions: Mapping[str, Any], problems: Sequence[PluginProblem]
) -> str:
    """Why the motion ``name`` cannot be used, in one line: its plugin's failure, or a typo.

    A plugin is matched by its file (or entry-point) name and, when it got that far, its ``NAME``.
    """
    for problem in problems:
        if name in (problem.name, problem.motion):
            where = f" ({problem.source})" if problem.source else ""
            return f"motion '{name}' could not be loaded: {problem.reason}{where}; it was skipped"
    available = ", ".join(sorted(motions)) or "none"
    close = difflib.get_close_matches(name, list(motions), n=1)
    hint = f" (did you mean '{close[0]}'?)" if close else ""
    return f"unknown motion '{name}'{hint}; available: {available}"


def plugin_time_limit_s() -> float:
    """Seconds one plugin may take to import and be checked (``MEDIDEFORM_PLUGIN_TIMEOUT_S``)."""
    try:
        value = float(os.environ.get(PLUGIN_TIME_LIMIT_ENV, "") or PLUGIN_TIME_LIMIT_S)
    except ValueError:
        return PLUGIN_TIME_LIMIT_S
    return value if math.isfinite(value) and value > 0 else PLUGIN_TIME_LIMIT_S


def _too_slow() -> str:
    return (
        f"took longer than {plugin_time_limit_s():g} s to import and check (the time limit); "
        "it was stopped and skipped"
    )


@dataclass(frozen=True)
class _Candidate:
    """One plugin to try: a file, a package folder or an entry point."""

    label: str
    source: str
    kind: str  # "file" | "package" | "entry"
    target: str  # the path, or the entry point's value

    def load(self) -> Any:
        if self.kind == "entry":
            return _entry_point(self.label, self.target).load()
        where = Path(self.target)
        return _load_file(where / "__init__.py" if self.kind == "package" else where, where)

    def fingerprint(self) -> str:
        """What the verdict depends on: the plugin's code (or its entry point and sys.path)."""
        h = hashlib.sha1(f"{self.kind}|{self.label}|{self.target}".encode())
        if self.kind == "entry":
            h.update(os.pathsep.join(sys.path).encode())
            return h.hexdigest()
        where = Path(self.target)
        files = [where] if self.kind == "file" else sorted(where.rglob("*.py"))
        for f in files:
            try:
                h.update(f.read_bytes())
            except OSError:
                h.update(b"\0unreadable")
        return h.hexdigest()


@dataclass(frozen=True)
class _Verdict:
    reason: str | None  # None: the plugin passed
    motion: str = ""  # its NAME, when it got that far


class _PluginRaised(Exception):
    """Carries a BaseException raised by plugin code (KeyboardInterrupt) past the handlers."""

    def __init__(self, exc: BaseException) -> None:
        super().__init__(str(exc))
        self.exc = exc


_verdicts: dict[tuple[str, float], _Verdict] = {}
_verdicts_lock = threading.Lock()
_prefetch: threading.Thread | None = None


def vet_plugins(candidates: Sequence[_Candidate]) -> list[_Verdict]:
    """Import and check each candidate in a child process under the per-plugin time limit.

    Verdicts are remembered for this process by the plugin's code fingerprint, so rediscovery
    costs nothing until a plugin changes. Without a usable child process (no interpreter to
    start) every candidate passes here and is guarded in-process only.
    """
    pending = _prefetch
    if pending is not None:
        pending.join()  # a check started earlier (start_plugin_check) is already under way
    limit = plugin_time_limit_s()
    keys = [(c.fingerprint(), limit) for c in candidates]
    with _verdicts_lock:
        todo = [i for i, k in enumerate(keys) if k not in _verdicts]
    if todo:
        found = _probe([candidates[i] for i in todo], limit)
        with _verdicts_lock:
            for i, verdict in found.items():
                _verdicts[keys[todo[i]]] = verdict
    with _verdicts_lock:
        return [_verdicts.get(k, _Verdict(None)) for k in keys]


def start_plugin_check(extra_dirs: Sequence[str | os.PathLike] = ()) -> None:
    """Start the child-process check of the plugins in the background, so that it overlaps
    with other start-up work (loading a mesh, importing Qt); :func:`discover_motions` then
    waits for it. Does nothing when every plugin's verdict is already known."""
    global _prefetch
    if _prefetch is not None and _prefetch.is_alive():
        return
    try:
        cands = list(_candidates(extra_dirs, []))
    except Exception:  # noqa: BLE001 - discovery will report it properly
        return
    limit = plugin_time_limit_s()
    keys = [(c.fingerprint(), limit) for c in cands]
    with _verdicts_lock:
        todo = [c for c, k in zip(cands, keys, strict=True) if k not in _verdicts]
    if not todo:
        return

    def run() -> None:
        try:
            vet = _probe(todo, limit)
        except Exception as exc:  # noqa: BLE001 - discovery repeats the check in the foreground
            log.warning("background plugin check failed: %s", exc)
            return
        with _verdicts_lock:
            for i, verdict in vet.items():
                _verdicts[(todo[i].fingerprint(), limit)] = verdict

    _prefetch = threading.Thread(target=run, name="medideform-plugin-check", daemon=True)
    _prefetch.start()


#: Run by the child: sys.path as the parent's, then the probe loop (medideform._plugin_probe).
_BOOT = (
    "import sys, json; spec = json.loads(sys.argv[1]); sys.path[:] = spec['path']; "
    "from medideform._plugin_probe import main; main(spec)"
)


def _probe(cands: Sequence[_Candidate], limit: float) -> dict[int, _Verdict]:
    """Verdicts by index into ``cands``; a child that hangs or dies is replaced for the rest."""
    out: dict[int, _Verdict] = {}
    pending = list(range(len(cands)))
    while pending:
        spec = {
            "path": list(sys.path),
            "parent": os.getpid(),
            "plugins": [[i, cands[i].label, cands[i].kind, cands[i].target] for i in pending],
        }
        try:
            proc = subprocess.Popen(
                [sys.executable, "-c", _BOOT, json.dumps(spec)],
                stdin=subprocess.DEVNULL,
                stdout=subprocess.PIPE,
                stderr=subprocess.DEVNULL,
                start_new_session=True,
            )
        except OSError as exc:
            log.warning("plugins are checked in-process only: %s", exc)
            return out
        current: int | None = None
        try:
            for msg in _messages(proc, limit):
                if msg.get("ready"):
                    continue
                if "start" in msg:
                    current = int(msg["start"])
                    continue
                i = int(msg["done"])
                out[i] = _Verdict(msg.get("reason"), str(msg.get("motion") or ""))
                current = None
        except _ProbeTimeout:
            if current is None:  # the child did not even start: do not blame a plugin
                log.warning(
                    "the plugin check did not start within %.0f s; checked in-process only",
                    PROBE_START_LIMIT_S,
                )
                return out
            out[current] = _Verdict(_too_slow())
        finally:
            if proc.poll() is None:
                _kill(proc)
            proc.wait()
        if current is not None and current not in out:
            code = proc.returncode
            out[current] = _Verdict(
                f"ended the process while importing (exit code {code}); skipped"
            )
        elif current is None and len(out) < len(cands) and not any(i in out for i in pending):
            log.warning(
                "the plugin check ended early (exit code %s); checked in-process only",
                proc.returncode,
            )
            return out
        pending = [i for i in pending if i not in out]
    return out


class _ProbeTimeout(Exception):
    pass


def _messages(proc: subprocess.Popen, limit: float) -> Iterator[dict]:
    """JSON lines from the child; each within ``limit`` (the first: the start-up limit)."""
    fd = proc.stdout.fileno()
    buf = b""
    wait = PROBE_START_LIMIT_S
    while True:
        while b"\n" in buf:
            line, buf = buf.split(b"\n", 1)
            try:
                msg = json.loads(line)
            except ValueError:
                continue
            wait = limit  # once the child is up, every plugin gets the plugin limit
            yield msg
        ready, _, _ = select.select([fd], [], [], wait)
        if not ready:
            raise _ProbeTimeout
        chunk = os.read(fd, 65536)
        if not chunk:
            return
        buf += chunk


def _kill(proc: subprocess.Popen) -> None:
    try:
        os.killpg(proc.pid, signal.SIGKILL)  # the plugin may have started children of its own
    except OSError:
        proc.kill()


@contextmanager
def _own_sigint() -> Iterator[Callable[[], bool]]:
    """Tell a real Ctrl-C (SIGINT) from a KeyboardInterrupt a plugin raises itself."""
    hits: list[int] = []
    if threading.current_thread() is not threading.main_thread():
        yield lambda: False
        return
    previous = signal.getsignal(signal.SIGINT)
    if previous == signal.SIG_IGN:
        yield lambda: False  # Ctrl-C is ignored: any KeyboardInterrupt is the plugin's
        return

    def handler(signum: int, frame: Any) -> None:
        hits.append(signum)
        if callable(previous) and previous is not signal.default_int_handler:
            previous(signum, frame)  # the program's own handler decides what Ctrl-C does
            return
        raise KeyboardInterrupt

    try:
        signal.signal(signal.SIGINT, handler)
    except ValueError:
        yield lambda: False
        return
    try:
        yield lambda: bool(hits)
    finally:
        signal.signal(signal.SIGINT, previous)


def _entry_point(name: str, value: str) -> importlib.metadata.EntryPoint:
    for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
        if ep.name == name and ep.value == value:
            return ep
    return importlib.metadata.EntryPoint(name, value, ENTRY_POINT_GROUP)


def _candidates(
    extra_dirs: Sequence[str | os.PathLike], problems: list[PluginProblem]
) -> Iterator[_Candidate]:
    """Each plugin file, package folder and entry point, in search order."""
    for folder in plugin_dirs(extra_dirs):
        if not folder.is_dir():
            if folder != builtin_plugin_dir():
                problems.append(
                    PluginProblem(folder.name, "plugin folder does not exist", str(folder))
                )
            continue
        for path in sorted(folder.iterdir()):
            if path.name.startswith(("_", ".")):
                continue
            if path.suffix == ".py" and path.is_file():
                yield _Candidate(path.stem, str(path), "file", str(path))
            elif path.is_dir() and (path / "__init__.py").is_file():
                yield _Candidate(path.name, str(path), "package", str(path))
    try:
        entry_points = importlib.metadata.entry_points(group=ENTRY_POINT_GROUP)
    except Exception as exc:  # broken distribution metadata must not stop the built-ins
        problems.append(
            PluginProblem(ENTRY_POINT_GROUP, f"entry points unreadable: {one_line(exc)}")
        )
        return
    for ep in sorted(entry_points, key=lambda e: e.name):
        yield _Candidate(ep.name, f"entry point {ep.value}", "entry", ep.value)


def _load_file(init: Path, where: Path) -> ModuleType:
    """Import a plugin file by path under a private module name."""
    stem = where.stem if where.is_file() else where.name
    modname = MODULE_PREFIX + "".join(c if c.isalnum() else "_" for c in stem)
    package_dirs = [str(where)] if where.is_dir() else None
    spec = importlib.util.spec_from_file_location(
        modname, init, submodule_search_locations=package_dirs
    )
    if spec is None or spec.loader is None:
        raise ImportError(f"cannot import {init}")
    module = importlib.util.module_from_spec(spec)
    # Registered while it runs so dataclasses and relative imports inside the plugin work;
    # re-discovery replaces it, so an edited plugin is picked up without a restart.
    sys.modules[modname] = module
    try:
        spec.loader.exec_module(module)
    except BaseException:
        sys.modules.pop(modname, None)
        raise
    return module
