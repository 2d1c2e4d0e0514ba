"""Run native mesh code (VTK readers, pymeshlab) in a child process with a timeout and memory cap.

A segfault, an abort, a hang or a runaway allocation in the child becomes one ``MeshLoadError``
line here. Arrays come back as ``.npy`` files read with ``allow_pickle=False``: the child's output
is data, never code.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from medideform.errors import MeshLoadError

WORKER = Path(__file__).with_name("_read_worker.py")

#: Address-space cap of the child: a base for the interpreter + VTK (about 0.8 GB mapped after
#: import) plus room proportional to the input; never more than this share of the machine's RAM.
MEMORY_BASE_BYTES = 3 * 1024**3
MEMORY_PER_INPUT_BYTE = 40
MEMORY_MAX_SHARE_OF_RAM = 0.75

#: Exit code the worker uses after writing ``error.json`` (a diagnosed failure, not a crash).
WORKER_DIAGNOSED_EXIT = 3


def memory_limit(input_bytes: int) -> int:
    """Bytes of address space the child may map for an input of ``input_bytes``."""
    want = MEMORY_BASE_BYTES + MEMORY_PER_INPUT_BYTE * max(int(input_bytes), 0)
    try:
        ram = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
        want = min(want, int(ram * MEMORY_MAX_SHARE_OF_RAM))
    except (ValueError, OSError):
        pass
    return want


def run(
    job: dict,
    *,
    what: str,
    timeout: float,
    inputs: dict[str, np.ndarray] | None = None,
    outputs: tuple[str, ...] = (),
    input_bytes: int = 0,
    worker: Path = WORKER,
) -> tuple[dict, dict[str, np.ndarray]]:
    """Run one worker job; return its ``result.json`` and the named output arrays.

    Parameters
    ----------
    job : dict
        JSON-able job description (``task`` plus task fields); ``memory_bytes`` is added here.
    what : str
        How to name the work in an error message, e.g. ``"reading liver.vtp"``.
    timeout : float
        Seconds before the child is killed.
    inputs : dict of str to ndarray, optional
        Arrays written as ``NAME.npy`` for the child.
    outputs : tuple of str
        Names of the ``.npy`` arrays the child must produce.
    input_bytes : int
        Size of the input, used to scale the memory cap.
    worker : Path
        The worker script (the mesh worker by default; label maps have their own).

    Raises
    ------
    MeshLoadError
        On a crash, timeout, memory exhaustion or a failure the worker diagnosed.
    """
    jobdir = Path(tempfile.mkdtemp(prefix="medideform-worker-"))
    try:
        job = dict(job, memory_bytes=memory_limit(input_bytes))
        (jobdir / "job.json").write_text(json.dumps(job), encoding="utf-8")
        for name, array in (inputs or {}).items():
            np.save(jobdir / f"{name}.npy", np.ascontiguousarray(array), allow_pickle=False)
        env = dict(os.environ)
        # One thread each: the machine is shared and these jobs are small.
        env.update(OMP_NUM_THREADS="1", VTK_SMP_MAX_THREADS="1", PYTHONDONTWRITEBYTECODE="1")
        proc = subprocess.Popen(
            [sys.executable, str(worker), str(jobdir)],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            env=env,
            start_new_session=True,
        )
        try:
            _out, err = proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            _kill(proc)
            raise MeshLoadError(
                f"{what} did not finish within {timeout:g} s; the file is probably corrupt"
            ) from None
        except BaseException:
            # Ctrl-C or a cancelled worker thread: the child is in its own session and would
            # not see the signal, so it must not outlive us.
            _kill(proc)
            raise
        error_file = jobdir / "error.json"
        if error_file.exists():
            message = json.loads(error_file.read_text(encoding="utf-8")).get("message", "")
            raise MeshLoadError(f"{what} failed: {message}")
        if proc.returncode != 0:
            raise MeshLoadError(_crash_message(what, proc.returncode, err))
        result = json.loads((jobdir / "result.json").read_text(encoding="utf-8"))
        arrays = {n: np.load(jobdir / f"{n}.npy", allow_pickle=False) for n in outputs}
        return result, arrays
    except (OSError, ValueError) as exc:
        if isinstance(exc, MeshLoadError):
            raise
        raise MeshLoadError(f"{what} failed: the reader process returned no data ({exc})") from None
    finally:
        shutil.rmtree(jobdir, ignore_errors=True)


def _kill(proc: subprocess.Popen) -> None:
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        proc.kill()
    proc.communicate()


def _crash_message(what: str, returncode: int, stderr: bytes) -> str:
    text = stderr.decode("utf-8", "replace")
    if "bad_alloc" in text or "MemoryError" in text or "Unable to allocate" in text:
        return (
            f"{what} needs more memory than the loader allows; "
            "the file's sizes are probably corrupt"
        )
    if returncode < 0:
        try:
            name = signal.Signals(-returncode).name
        except ValueError:
            name = f"signal {-returncode}"
        return f"{what} crashed the native reader ({name}); the file is corrupt or not a valid mesh"
    return f"{what} failed: the reader process exited with code {returncode}"
