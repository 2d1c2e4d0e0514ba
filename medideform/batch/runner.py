"""Run a planned cohort on Dask: a local cluster by default, an existing one with ``--scheduler``.

One task per case (:func:`medideform.batch.case.run_case`). Complete cases are skipped before
any cluster starts, so a resumed run with nothing left to do starts no worker. A worker that
dies mid-case (SIGKILL, out of memory, a native crash) has its case rescheduled by the Dask
scheduler on another worker, up to ``ALLOWED_WORKER_DEATHS`` more times for a local cluster;
then the case is recorded as failed and the others go on.
"""

from __future__ import annotations

import contextlib
import dataclasses
import fcntl
import importlib.util
import logging
import os
import queue
import shutil
import time
import uuid
from collections.abc import Iterator, Sequence
from pathlib import Path

from medideform.batch.case import complete_result, is_foreign, run_case
from medideform.batch.cohort import CaseSpec
from medideform.batch.constants import (
    ALLOWED_WORKER_DEATHS,
    EVENT_TOPIC,
    LOCAL_DASHBOARD,
    LOCK_FILE,
    SCHEDULER_WAIT_S,
    STAGING_DIR,
    THREAD_ENV,
)
from medideform.errors import MedideformError

#: Seconds between two looks at finished cases and worker events.
POLL_S = 0.1


@dataclasses.dataclass
class Record:
    """What happened to one case in this run.

    ``status`` is ``ok`` (run now), ``skipped`` (complete from an earlier run) or ``failed``;
    ``attempts`` counts the starts of the case on workers (2 = its first worker died);
    ``result`` holds the figures of the summary (see ``case.run_case``).
    """

    spec: CaseSpec
    status: str = "pending"
    reason: str = ""
    attempts: int = 0
    result: dict = dataclasses.field(default_factory=dict)


def default_workers() -> int:
    """The cores this process may use (its CPU affinity, not the machine's count)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def dashboard_available() -> bool:
    """The Dask dashboard needs bokeh."""
    return importlib.util.find_spec("bokeh") is not None


@contextlib.contextmanager
def _locked(out: Path) -> Iterator[None]:
    out.mkdir(parents=True, exist_ok=True)
    fh = open(out / LOCK_FILE, "a+")
    try:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise MedideformError(
                f"--out {out}: another medideform batch is writing there; "
                "wait for it or choose another folder"
            ) from None
        yield
    finally:
        fh.close()


def _clear_staging(out: Path) -> None:
    # Leftovers of a killed attempt or a crashed run: never complete, safe to drop under the lock.
    staging = out / STAGING_DIR
    if staging.is_dir():
        for sub in staging.iterdir():
            shutil.rmtree(sub, ignore_errors=True) if sub.is_dir() else sub.unlink(missing_ok=True)
        with contextlib.suppress(OSError):
            staging.rmdir()


@contextlib.contextmanager
def _client(
    workers: int | None, scheduler: str | None, cache_dir: str | None, display
) -> Iterator[object]:
    import dask
    from distributed import Client, LocalCluster

    if scheduler:
        try:
            client = Client(scheduler, timeout=f"{SCHEDULER_WAIT_S}s")
        except (OSError, TimeoutError, ValueError) as exc:
            raise MedideformError(
                f"--scheduler {scheduler}: cannot connect "
                f"({' '.join(str(exc).split()) or type(exc).__name__})"
            ) from None
        try:
            try:
                client.wait_for_workers(1, timeout=SCHEDULER_WAIT_S)
            except TimeoutError:
                raise MedideformError(
                    f"--scheduler {scheduler}: no worker joined within {SCHEDULER_WAIT_S:g} s"
                ) from None
            info = client.scheduler_info()
            n = len(info.get("workers", {}))
            dash = (
                client.dashboard_link
                if "dashboard" in info.get("services", {})
                else "unavailable (the scheduler runs no dashboard)"
            )
            display.header(f"on the cluster at {scheduler} ({n} worker{'s' * (n != 1)})", dash)
            yield client
        finally:
            client.close()
        return
    n = workers or default_workers()
    env = dict.fromkeys(THREAD_ENV, "1")
    if cache_dir:
        from medideform.io.weights_cache import CACHE_ENV

        env[CACHE_ENV] = cache_dir  # one weights cache for every worker
    dash = LOCAL_DASHBOARD if dashboard_available() else None
    with dask.config.set({"distributed.scheduler.allowed-failures": ALLOWED_WORKER_DEATHS}):
        cluster = LocalCluster(
            n_workers=n,
            threads_per_worker=1,
            processes=True,
            dashboard_address=dash,
            silence_logs=logging.CRITICAL,
            env=env,
        )
        try:
            client = Client(cluster)
            try:
                display.header(
                    f"on a local cluster of {n} worker process{'es' * (n != 1)} (one thread each)",
                    client.dashboard_link if dash else "unavailable (it needs the bokeh package)",
                )
                yield client
            finally:
                client.close()
        finally:
            cluster.close()


def _failure_reason(fut) -> str:
    from distributed import KilledWorker

    if fut.status == "cancelled":
        return "cancelled (the scheduler lost the case)"
    exc = fut.exception()
    if isinstance(exc, KilledWorker):
        return (
            "the worker running this case died every time it was tried (a crash in native "
            "code, out of memory, or killed)"
        )
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def run_batch(
    specs: Sequence[CaseSpec],
    out: Path,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    cache_dir: str | None | bool = None,
    display=None,
) -> list[Record]:
    """Run every case not yet complete; return one record per case, in the order of ``specs``.

    Parameters
    ----------
    specs : cases from :func:`medideform.batch.cohort.plan_cohort`.
    out : output folder (created).
    workers : local worker processes (default: the cores); ignored with ``scheduler``.
    scheduler : address of an existing Dask scheduler (``tcp://host:8786``).
    cache_dir : weights cache folder shared by the workers; ``False`` for no cache;
        ``None`` for the default (``$MEDIDEFORM_CACHE_DIR`` or the user's cache).
    display : a :class:`medideform.batch.progress.Display` (default: plain lines on stderr).
    """
    from medideform.batch.progress import Display

    display = display or Display(total=len(specs))
    out = Path(out).absolute()
    records = {s.name: Record(s) for s in specs}
    todo: list[CaseSpec] = []
    for spec in specs:
        found = complete_result(out / spec.name, spec)
        if found is not None:
            rec = records[spec.name]
            rec.status, rec.result, rec.attempts = "skipped", found, 0
            display.finished(rec)
        else:
            todo.append(spec)
    foreign = [s.name for s in todo if is_foreign(out / s.name)]
    if foreign:
        display.close()
        raise MedideformError(
            f"--out {out}: {', '.join(foreign[:3])}"
            f"{' ...' if len(foreign) > 3 else ''} exist there and are not "
            "medideform batch cases; move them away or choose another folder"
        )
    if not todo:
        display.close()
        return list(records.values())
    if scheduler is None:
        # Local workers share one cache through the environment variable the cache reads.
        if cache_dir is None:
            from medideform.io.weights_cache import default_cache_dir

            cache_dir = str(default_cache_dir())
        env_cache = cache_dir if isinstance(cache_dir, str) else None
        task_cache = False if cache_dir is False else None
    else:
        # A remote worker's own MEDIDEFORM_CACHE_DIR, unless a (shared) folder was given.
        env_cache, task_cache = None, cache_dir
    try:
        with _client(workers, scheduler, env_cache, display) as client, _locked(out):
            _clear_staging(out)
            _run_on(client, todo, out, task_cache, records, display)
            _clear_staging(out)
    finally:
        display.close()
    return list(records.values())


def _run_on(client, todo: list[CaseSpec], out: Path, cache_dir, records: dict, display) -> None:
    from distributed import as_completed

    events: queue.Queue = queue.Queue()
    client.subscribe_topic(EVENT_TOPIC, lambda event: events.put(event[1]))
    attempts: dict[str, list[str]] = {s.name: [] for s in todo}
    run_id = uuid.uuid4().hex[:8]
    futures = {}
    for spec in todo:
        fut = client.submit(
            run_case,
            spec,
            str(out),
            cache_dir,
            pure=False,
            key=f"medideform-case-{spec.name}-{run_id}",
        )
        futures[fut] = spec

    def drain() -> None:
        while True:
            try:
                msg = events.get_nowait()
            except queue.Empty:
                return
            case = msg.get("case")
            if case not in attempts:
                continue
            if msg.get("kind") == "started" and msg.get("attempt") not in attempts[case]:
                attempts[case].append(msg.get("attempt"))
                display.started(case, msg.get("worker", "?"), msg.get("pid"), len(attempts[case]))
            elif msg.get("kind") == "progress":
                display.progress(
                    case, msg.get("phase", ""), msg.get("done", 0), msg.get("total", 1)
                )

    try:
        ac = as_completed(list(futures))
        while not ac.is_empty():
            for fut in ac.next_batch(block=False):
                spec = futures[fut]
                rec = records[spec.name]
                if fut.status == "finished":
                    res = fut.result()
                    rec.status, rec.reason, rec.result = res["status"], res["reason"], res
                else:
                    rec.status, rec.reason = "failed", _failure_reason(fut)
                rec.attempts = max(1, len(attempts[spec.name]))
                display.finished(rec)
            drain()
            time.sleep(POLL_S)
    finally:
        with contextlib.suppress(Exception):
            client.unsubscribe_topic(EVENT_TOPIC)


__all__ = ["Record", "dashboard_available", "default_workers", "run_batch"]
