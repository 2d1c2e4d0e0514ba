"""The child process of plugin discovery: import and check each plugin, report one JSON line each.

Run by :func:`medideform.plugins.vet_plugins` (never by users). The parent gives each plugin a
time limit from its ``start`` line; a plugin that hangs is killed with this process and the
parent starts a new child for the plugins after it. The plugins' own output goes to /dev/null
so it cannot break the protocol on the saved standard output.
"""

from __future__ import annotations

import json
import os
import sys
from typing import Any


def main(spec: dict[str, Any]) -> None:
    """Check ``spec["plugins"]`` (``[index, label, kind, target]`` each), reporting on stdout."""
    _die_with_parent(int(spec.get("parent", 0)))
    out = os.dup(1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)  # plugin prints must not mix with the protocol
    sys.stdout = open(1, "w", closefd=False)  # noqa: SIM115 - lives as long as the process

    def send(msg: dict) -> None:
        os.write(out, (json.dumps(msg) + "\n").encode())

    from medideform.core.errors import MedideformError
    from medideform.core.motion import Motion, one_line
    from medideform.plugins import _Candidate

    send({"ready": True})
    for index, label, kind, target in spec["plugins"]:
        send({"start": index})
        name = ""
        try:
            obj = _Candidate(label, target, kind, target).load()
            name = str(getattr(obj, "NAME", "") or "")
            Motion.from_module(obj, source=target).check()
            reason = None
        except MedideformError as exc:
            reason = str(exc)
        except BaseException as exc:  # noqa: BLE001 - KeyboardInterrupt, SystemExit: a plugin failure
            reason = f"{type(exc).__name__}: {one_line(exc)}"
        send({"done": index, "reason": reason, "motion": name})
    os._exit(0)  # no atexit handlers or threads a plugin left behind


def _die_with_parent(parent: int) -> None:
    """Linux: be killed when the parent dies (a plugin stuck in a loop must not outlive it)."""
    try:
        import ctypes
        import signal

        libc = ctypes.CDLL(None, use_errno=True)
        PR_SET_PDEATHSIG = 1  # noqa: N806 - the name in <sys/prctl.h>
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    except (OSError, AttributeError):
        pass
    if parent and os.getppid() != parent:  # the parent died before prctl took effect
        os._exit(1)
