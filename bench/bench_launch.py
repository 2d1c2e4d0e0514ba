"""First launch: how long the first weights at 100k take in a fresh process, against a warm solve.

Issue 15 item 4: ``make run``'s set-up compiles the kernels into numba's on-disk cache, so a
first window's weights arrive within the solve time. Each case is a fresh Python process with
its own numba cache folder (``NUMBA_CACHE_DIR``):

- *after set-up*: the cache filled by ``python -m medideform.core.compile_kernels`` (what the
  Makefile's install step runs), then a new process imports medideform, loads the kernels as
  the window does at launch (``warmup``, on a background thread there) and solves the
  100k-vertex sphere twice: the first solve against the second (warm) one, and the seconds
  the import and the kernels' load took;
- *no cache*: the same in a process whose cache folder is empty (``warmup`` then compiles:
  the wait a user would have without the set-up).

The ratios printed: first solve / warm solve after the set-up (1 = the first weights arrive
within the solve time, nothing compiled on the way), and load / compile seconds.
Medians of ``--runs`` rounds (``--cold-runs`` without the cache, alternating with them); never
asserts a time (the machine may be shared).

    python bench/bench_launch.py [--points 100000] [--free 22] [--runs 3] [--cold-runs 1]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

#: What one fresh process runs: import, load or compile the kernels, solve twice.
CHILD = """
import json, sys, time
t0 = time.perf_counter()
import numpy as np
from medideform.core import hull_points, s_celestial_weights
from medideform.core.celestial import kernels_cached, warmup
cached = kernels_cached()
warmup()
n, free = int(sys.argv[1]), int(sys.argv[2])
rng = np.random.default_rng(7)
p = rng.normal(size=(n, 3))
p = p / np.linalg.norm(p, axis=1)[:, None] * 50.0
c = np.vstack([hull_points(p), rng.uniform(p.min(0), p.max(0), size=(free, 3))])
t1 = time.perf_counter()
s_celestial_weights(p, c)
t2 = time.perf_counter()
s_celestial_weights(p, c)
t3 = time.perf_counter()
print(json.dumps({"cached": cached, "first": t2 - t1, "load": t1 - t0, "warm": t3 - t2}))
"""

#: Issue 15 item 4: the first weights within the solve time (first solve / warm solve).
FIRST_RATIO_TARGET = 1.0


def child(cache: Path, points: int, free: int) -> dict:
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache))
    out = subprocess.run(
        [sys.executable, "-c", CHILD, str(points), str(free)],
        env=env,
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    return json.loads(out.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=100_000)
    ap.add_argument("--free", type=int, default=22)
    ap.add_argument("--runs", type=int, default=3, help="rounds after the set-up (median)")
    ap.add_argument(
        "--cold-runs", type=int, default=1, help="rounds without a cache (each compiles: slow)"
    )
    args = ap.parse_args()
    got: dict[str, list[dict]] = {"setup": [], "cold": []}
    with tempfile.TemporaryDirectory(prefix="bench_launch_setup_") as setup:
        # The set-up compiles once; each "after set-up" round is a new process loading it.
        done = subprocess.run(
            [sys.executable, "-m", "medideform.core.compile_kernels"],
            env=dict(os.environ, NUMBA_CACHE_DIR=setup),
            check=True,
            capture_output=True,
            text=True,
        ).stdout
        compile_s = float(done.split(" in ")[-1].split()[0])
        for r in range(max(args.runs, args.cold_runs)):
            cases = [c for c, k in (("setup", args.runs), ("cold", args.cold_runs)) if r < k]
            for case in cases if r % 2 == 0 else cases[::-1]:
                if case == "setup":
                    got[case].append(child(Path(setup), args.points, args.free))
                    continue
                with tempfile.TemporaryDirectory(prefix="bench_launch_cold_") as d:
                    got[case].append(child(Path(d), args.points, args.free))
    if not all(g["cached"] for g in got["setup"]) or any(g["cached"] for g in got["cold"]):
        print("warning: the cache state was not the one intended", file=sys.stderr)

    def med(case: str, key: str) -> float:
        return float(np.median([g[key] for g in got[case]]))

    first, load, warm = med("setup", "first"), med("setup", "load"), med("setup", "warm")
    cold_load, cold_first = med("cold", "load"), med("cold", "first")
    print(
        f"\nissue 15, first launch ({args.points:,}-vertex sphere x {args.free + 8} controls, "
        f"fresh processes, medians of {args.runs}; {args.cold_runs} without the cache):"
    )
    print(
        f"  after make's set-up: first solve {first:.3f} s vs a warm solve {warm:.3f} s: "
        f"{first / warm:.2f}x (target ~{FIRST_RATIO_TARGET:g}x: within the solve time); "
        f"import + kernels loaded in {load:.2f} s"
    )
    print(
        f"  without the cache: import + compile {cold_load:.1f} s, first solve {cold_first:.3f} s; "
        f"load / compile {load / cold_load:.2f}x (the set-up's own compile "
        f"{compile_s:.1f} s)"
    )


if __name__ == "__main__":
    main()
