"""One case on a worker: the code path of ``medideform animate``, written so a crash leaves nothing
that looks complete.

A case is written into ``OUT/.staging/<case>.<token>/``; its manifest ``case.json`` (input
hashes, parameters, every output's size and SHA-256, and the figures the summary shows) is
written last and atomically, and only then is the folder renamed to ``OUT/<case>``. A case is
complete when ``OUT/<case>/case.json`` exists, names the same input bytes and parameters, and
every output it lists still has its size and hash; a resumed run skips such a case without
touching it.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import resource
import shutil
import socket
import sys
import time
import traceback
import uuid
from datetime import datetime, timezone
from pathlib import Path

from medideform.batch.cohort import CaseSpec
from medideform.batch.constants import (
    CASE_FORMAT,
    CASE_FORMAT_VERSION,
    CASE_LOG,
    CASE_MANIFEST,
    EVENT_INTERVAL_S,
    EVENT_TOPIC,
    STAGE_COLUMNS,
    STAGING_DIR,
)
from medideform.errors import MedideformError


# ------------------------------------------------------------------------------ hashing
def _sha256(path: Path) -> str:
    from medideform.io.project import sha256_file

    return sha256_file(path)


def input_hashes(spec: CaseSpec) -> dict[str, dict]:
    """``{"mesh": {"path", "sha256", "bytes"}, ...}`` of the case's input files.

    Raises
    ------
    MedideformError
        An input is missing or unreadable (the case fails with that line).
    """
    out = {}
    for what, name in spec.input_files().items():
        p = Path(name)
        if not p.exists():
            raise MedideformError(f"{p}: no such file")
        if not p.is_file():
            raise MedideformError(f"{p}: is not a file")
        try:
            out[what] = {"path": str(p), "sha256": _sha256(p), "bytes": p.stat().st_size}
        except OSError as exc:
            raise MedideformError(f"{p}: cannot be read ({exc.strerror or exc})") from None
    return out


def output_hashes(folder: Path) -> dict[str, dict]:
    """``{relative path: {"sha256", "bytes"}}`` of every file under ``folder``."""
    out = {}
    for p in sorted(folder.rglob("*")):
        if p.is_file():
            out[p.relative_to(folder).as_posix()] = {
                "sha256": _sha256(p),
                "bytes": p.stat().st_size,
            }
    return out


def complete_result(folder: Path, spec: CaseSpec) -> dict | None:
    """The stored result of a complete case in ``folder``, or ``None`` if it must be (re)run.

    Complete means: a readable manifest of this format, the same parameters, the same input
    bytes as now, and every listed output present with its recorded size and hash.
    """
    try:
        manifest = json.loads((folder / CASE_MANIFEST).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if (
        not isinstance(manifest, dict)
        or manifest.get("format") != CASE_FORMAT
        or manifest.get("version") != CASE_FORMAT_VERSION
    ):
        return None
    if manifest.get("parameters") != json.loads(json.dumps(spec.parameters())):
        return None
    try:
        now = input_hashes(spec)
    except MedideformError:
        return None
    recorded = manifest.get("input") or {}
    if {k: v.get("sha256") for k, v in recorded.items()} != {
        k: v["sha256"] for k, v in now.items()
    }:
        return None
    outputs = manifest.get("outputs")
    if not isinstance(outputs, dict) or not outputs:
        return None
    for rel, meta in outputs.items():
        p = folder / rel
        try:
            if p.stat().st_size != meta["bytes"] or _sha256(p) != meta["sha256"]:
                return None
        except (OSError, KeyError, TypeError):
            return None
    result = manifest.get("result")
    return result if isinstance(result, dict) else None


# ------------------------------------------------------------------------------ events
def _worker():
    try:
        from distributed import get_worker

        return get_worker()
    except (ImportError, ValueError):
        return None  # run outside a Dask worker (a direct call)


class _Events(io.TextIOBase):
    """Stands in for stdout while ``animate`` runs: its ``phase``/``progress`` lines become
    throttled worker events; anything else is kept for the case's log."""

    def __init__(self, case: str, attempt: str, log: io.StringIO) -> None:
        self.case, self.attempt, self.log = case, attempt, log
        self.worker = _worker()
        self.phase = ""
        self._buf = ""
        self._last = 0.0

    def writable(self) -> bool:
        return True

    def write(self, text: str) -> int:
        self._buf += text
        while "\n" in self._buf:
            line, self._buf = self._buf.split("\n", 1)
            self._line(line)
        return len(text)

    def _line(self, line: str) -> None:
        parts = line.split()
        if len(parts) == 2 and parts[0] == "phase":
            self.phase = parts[1]
            self.send("progress", phase=self.phase, done=0, total=1, force=True)
        elif (
            len(parts) == 3 and parts[0] == "progress" and parts[1].isdigit() and parts[2].isdigit()
        ):
            self.send("progress", phase=self.phase, done=int(parts[1]), total=int(parts[2]))
        else:
            self.log.write(line + "\n")

    def send(self, kind: str, force: bool = False, **fields) -> None:
        now = time.monotonic()
        done = fields.get("done", 0) >= fields.get("total", 1) > 0
        if self.worker is None or not (force or done or now - self._last >= EVENT_INTERVAL_S):
            return
        self._last = now
        self.worker.log_event(
            EVENT_TOPIC, {"kind": kind, "case": self.case, "attempt": self.attempt, **fields}
        )


# ------------------------------------------------------------------------------ the task
def _one_line(text: str) -> str:
    return " ".join(str(text).split()) or "unknown error"


def _unit(session) -> str:
    # The unit the mesh file was read in (given, tagged or guessed), "" before a mesh.
    return session.source_frame.unit if session.has_mesh else ""


def _figures(outcome, spec: CaseSpec) -> dict:
    """What the summary shows of a finished case (stored in its manifest)."""
    session, result = outcome.session, outcome.result
    vols = [r.get("volume_ml") for r in result.rows]
    vols_ok = [v for v in vols if v is not None]
    period = float(session.period) if session.motion is not None else 0.0
    produced = requested = None
    if result.ejection is not None:
        produced, requested = result.ejection
    seconds = {s: round(float(result.timings[s]), 4) for s in STAGE_COLUMNS}
    return {
        "motion": session.motion.name if session.motion is not None else "",
        "vertices": int(len(session.rest_points)),
        "unit": _unit(session),
        "frames": int(result.frames),
        "period_s": period,
        "volume_min_ml": min(vols_ok) if vols_ok else None,
        "volume_max_ml": max(vols_ok) if vols_ok else None,
        "ef_produced_pct": None if produced is None else 100.0 * produced,
        "ef_requested_pct": None if requested is None else 100.0 * requested,
        "seconds": seconds,
        "wall_s": round(float(outcome.wall), 4),
        "curve": {"time_s": [float(t) for t in result.times], "volume_ml": vols if vols_ok else []},
    }


def is_foreign(folder: Path) -> bool:
    """True when ``folder`` exists but is not a case this command wrote (no case manifest of
    ours): it is never replaced, so a case name cannot delete a user's own folder."""
    if not folder.exists() and not folder.is_symlink():
        return False
    try:
        manifest = json.loads((folder / CASE_MANIFEST).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return True
    return not (isinstance(manifest, dict) and manifest.get("format") == CASE_FORMAT)


def _publish(staging: Path, final: Path) -> None:
    """Rename the finished staging folder to ``final``, replacing an old (out-of-date) case;
    in between, no folder of that name exists, so none looks complete."""
    if is_foreign(final):
        raise MedideformError(
            f"{final} exists and is not a medideform batch case; move it "
            "away or choose another --out"
        )
    old = None
    if final.exists():
        old = staging.with_name(staging.name + ".old")
        os.replace(final, old)
    os.replace(staging, final)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def _peak_rss_mb() -> float:
    # ru_maxrss is in KiB on Linux: the worker process's high-water mark so far.
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def run_case(spec: CaseSpec, out_dir: str, cache_dir: str | None | bool = None) -> dict:
    """Animate one case into ``out_dir/<case>`` (a Dask task; also callable directly).

    Never raises for a failure of the case itself: returns ``{"status": "failed", "reason":
    one line}`` and leaves nothing of the case behind. A crash of the process (a native
    crash, SIGKILL) leaves only a staging folder, which never counts as complete.

    Returns
    -------
    dict
        ``status`` ("ok" or "failed"), ``reason``, ``attempt``, ``pid``, ``worker``,
        ``peak_rss_mb``, ``total_s`` and, when ok, the figures of the summary.
    """
    from medideform.cli import animate as animate_cmd
    from medideform.session.blas import limit_blas_threads

    limit_blas_threads()  # a worker of an existing cluster may not have THREAD_ENV set
    t0 = time.perf_counter()
    attempt = uuid.uuid4().hex[:12]
    worker = _worker()
    where = worker.address if worker is not None else socket.gethostname()
    log = io.StringIO()
    events = _Events(spec.name, attempt, log)
    events.send("started", force=True, pid=os.getpid(), worker=where)
    out = Path(out_dir)
    staging = out / STAGING_DIR / f"{spec.name}.{attempt}"
    base = {"case": spec.name, "attempt": attempt, "pid": os.getpid(), "worker": where}
    try:
        staging.mkdir(parents=True)
        inputs = input_hashes(spec)
        ns = spec.namespace(staging)
        if cache_dir is not None:
            ns.cache_dir = cache_dir  # False: no cache (Session's own convention)
        with contextlib.redirect_stdout(events), contextlib.redirect_stderr(log):
            outcome = animate_cmd.animate(ns)
        figures = _figures(outcome, spec)
        (staging / CASE_LOG).write_text(log.getvalue(), encoding="utf-8")
        manifest = {
            "format": CASE_FORMAT,
            "version": CASE_FORMAT_VERSION,
            "case": spec.name,
            "origin": spec.origin,
            "input": inputs,
            "parameters": spec.parameters(),
            "outputs": output_hashes(staging),
            "result": figures,
            "medideform": _version(),
            "worker": where,
            "finished_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        }
        from medideform.io.atomic import write_text_atomic

        write_text_atomic(staging / CASE_MANIFEST, json.dumps(manifest, indent=1) + "\n")
        _publish(staging, out / spec.name)
        return {
            **base,
            "status": "ok",
            "reason": "",
            **figures,
            "peak_rss_mb": _peak_rss_mb(),
            "total_s": time.perf_counter() - t0,
        }
    except Exception as exc:  # one case's failure must not stop the cohort
        if isinstance(exc, MedideformError):
            reason = _one_line(exc)
        else:
            # Not a user error: keep the traceback in the worker's log for a bug report.
            traceback.print_exc(file=sys.__stderr__)
            reason = _one_line(f"internal error: {type(exc).__name__}: {exc}")
        shutil.rmtree(staging, ignore_errors=True)
        return {
            **base,
            "status": "failed",
            "reason": reason,
            "peak_rss_mb": _peak_rss_mb(),
            "total_s": time.perf_counter() - t0,
        }


def _version() -> str:
    from medideform import __version__

    return __version__
