"""What bounded plugins cost: discovery's child-process check at start-up, rediscovery, and the
time-limit guard around each plugin call (main thread: SIGALRM; worker: watchdog).

    PYTHONPATH=. .venv/bin/python bench/bench_plugins.py

Prints a table; asserts nothing.
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import threading
import time

CHILD = """
import time
t0 = time.perf_counter()
from medideform.plugins import _candidates, discover_motions, vet_plugins
t1 = time.perf_counter()
cands = list(_candidates((), []))
vet_plugins(cands)
t2 = time.perf_counter()
discover_motions()
t3 = time.perf_counter()
discover_motions()
t4 = time.perf_counter()
print(len(cands), t2 - t1, t3 - t2, t4 - t3)
"""


#: The window's start-up path: Qt and VTK import while the plugin check runs (or not).
GUI_START = """
import sys, time
t0 = time.perf_counter()
from medideform import plugins
if sys.argv[1] == "overlap":
    plugins.start_plugin_check()
import medideform.gui.app
plugins.discover_motions()
print(time.perf_counter() - t0)
"""


def guard_cost(n: int = 20000) -> float:
    from medideform.core.timelimit import time_limit

    t0 = time.perf_counter()
    for _ in range(n):
        with time_limit(5.0):
            pass
    return (time.perf_counter() - t0) / n * 1e6


def main() -> None:
    runs = []
    for _ in range(3):
        out = subprocess.run(
            [sys.executable, "-c", CHILD], capture_output=True, text=True, check=True
        )
        runs.append([float(v) for v in out.stdout.split()])
    n = int(runs[0][0])
    start = {}
    for mode in ("sequential", "overlap"):
        start[mode] = statistics.median(
            float(
                subprocess.run(
                    [sys.executable, "-c", GUI_START, mode],
                    capture_output=True,
                    text=True,
                    check=True,
                ).stdout
            )
            for _ in range(3)
        )
    med = [statistics.median(r[i] for r in runs) for i in (1, 2, 3)]
    worker: list[float] = []
    th = threading.Thread(target=lambda: worker.append(guard_cost()))
    th.start()
    th.join()
    print(f"{'what':<62} {'median':>10}")
    print(f"{f'child-process check of the {n} built-in plugins':<62} {med[0]:>8.3f} s")
    print(f"{'in-process import + trial run (as before)':<62} {med[1]:>8.3f} s")
    print(f"{'rediscovery (verdicts remembered)':<62} {med[2]:>8.3f} s")
    print(f"{'window start: import Qt/VTK, then discovery':<62} {start['sequential']:>8.3f} s")
    print(
        f"{'window start: the same, the check overlapping the imports':<62} "
        f"{start['overlap']:>8.3f} s"
    )
    print(f"{'time-limit guard per plugin call, main thread':<62} {guard_cost():>7.1f} us")
    print(f"{'time-limit guard per plugin call, worker thread':<62} {worker[0]:>7.1f} us")


if __name__ == "__main__":
    main()
