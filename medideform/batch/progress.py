"""Progress of a batch: per case and overall, on stderr.

On a terminal: an overall bar and one bar per running case (its phase: weights, frames) drawn
by ``rich``. Otherwise (a log file, a pipe, a test): one line per event, e.g.
``case liver: started on tcp://127.0.0.1:40123 (pid 4242)`` and
``[3/40] case liver: ok in 4.2 s``, so a log says what happened to every case.
"""

from __future__ import annotations

import sys
from typing import TextIO


class Display:
    """Shows a batch's progress; ``total`` is the number of cases (skipped ones included)."""

    def __init__(self, total: int, stream: TextIO | None = None, bars: bool | None = None) -> None:
        self.stream = stream or sys.stderr
        self.total = total
        self.done = 0
        self.bars = self.stream.isatty() if bars is None else bars
        self._progress = None
        self._overall = None
        self._cases: dict[str, int] = {}
        if self.bars:
            from rich.console import Console
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                TextColumn,
                TimeElapsedColumn,
            )

            self._progress = Progress(
                TextColumn("{task.description:<32}"),
                BarColumn(),
                MofNCompleteColumn(),
                TimeElapsedColumn(),
                console=Console(file=self.stream),
                transient=False,
            )
            self._progress.start()
            self._overall = self._progress.add_task("all cases", total=total)

    def line(self, text: str) -> None:
        if self._progress is not None:
            self._progress.console.print(text, markup=False, highlight=False)
        else:
            print(text, file=self.stream, flush=True)

    def header(self, where: str, dashboard: str) -> None:
        """``where`` the cases run; ``dashboard``: its address, or why there is none."""
        self.line(
            f"running {self.total - self.done} case{'s' * (self.total - self.done != 1)} {where}"
        )
        self.line(f"dashboard: {dashboard}")

    def started(self, case: str, worker: str, pid: int | None, attempt: int) -> None:
        again = "" if attempt <= 1 else (f" again (attempt {attempt}: the worker running it died)")
        if self._progress is None or attempt > 1:  # a terminal shows running cases as bars
            self.line(f"case {case}: started{again} on {worker} (pid {pid})")
        if self._progress is not None:
            if case in self._cases:
                self._progress.remove_task(self._cases.pop(case))
            self._cases[case] = self._progress.add_task(f"  {case}", total=1)

    def progress(self, case: str, phase: str, done: int, total: int) -> None:
        if self._progress is not None and case in self._cases:
            self._progress.update(
                self._cases[case],
                description=f"  {case} {phase}"[:32],
                completed=done,
                total=max(total, 1),
            )

    def finished(self, rec) -> None:
        self.done += 1
        total_s = rec.result.get("total_s")
        if rec.status == "ok":
            tail = f"ok in {total_s:.1f} s" if total_s is not None else "ok"
            if rec.attempts > 1:
                tail += f" (attempt {rec.attempts})"
        elif rec.status == "skipped":
            tail = "skipped (complete from an earlier run)"
        else:
            tail = f"failed: {rec.reason}"
        self.line(f"[{self.done}/{self.total}] case {rec.spec.name}: {tail}")
        if self._progress is not None:
            if rec.spec.name in self._cases:
                self._progress.remove_task(self._cases.pop(rec.spec.name))
            self._progress.update(self._overall, completed=self.done)

    def close(self) -> None:
        if self._progress is not None:
            self._progress.stop()
            self._progress = None
