"""SIGTERM and SIGHUP end a command the way Ctrl-C does: cleanly, through its own clean-up.

Python turns SIGINT into ``KeyboardInterrupt``, which unwinds through every ``finally`` and
``except BaseException`` of the run (temporary video removed, staging folder removed, ffmpeg
killed). SIGTERM (``kill``, a scheduler's time limit) and SIGHUP (a closed terminal) would
instead end the process at once and leave those behind; here they raise :class:`Interrupted`,
a ``KeyboardInterrupt``, so the same clean-up runs.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator

from medideform.io.atomic import INTERRUPT_SIGNALS


class Interrupted(KeyboardInterrupt):
    """The run was interrupted by a signal; ``signum`` says which (exit status 128 + signum)."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def _raise(signum: int, frame) -> None:
    raise Interrupted(signum)


@contextlib.contextmanager
def interrupts_clean_up() -> Iterator[None]:
    """Within the block SIGINT, SIGTERM and SIGHUP raise :class:`Interrupted`; the previous
    handlers are restored after it. A no-op off the main thread (signals go to the main one)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {}
    for s in INTERRUPT_SIGNALS:
        with contextlib.suppress(OSError, ValueError):
            if signal.getsignal(s) is not signal.SIG_IGN:  # nohup's SIGHUP stays ignored
                old[s] = signal.signal(s, _raise)
    try:
        yield
    finally:
        for s, h in old.items():
            with contextlib.suppress(OSError, ValueError):
                signal.signal(s, h)
