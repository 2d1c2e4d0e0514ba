"""The kernels are compiled once and then loaded from numba's on-disk cache."""

from __future__ import annotations

import os
import subprocess
import sys

PROBE = """
from medideform.core import warmup, _kernels, _lanes
from medideform.core.celestial import kernels_cached
before = kernels_cached()
warmup()
assert kernels_cached()
kernels = (
    _kernels.s_celestial_rows, _kernels.t_celestial_rows, _kernels.prepare, _lanes.s_celestial_lanes
)
hits = sum(sum(k.stats.cache_hits.values()) for k in kernels)
misses = sum(sum(k.stats.cache_misses.values()) for k in kernels)
print(hits, misses, int(before))
"""


def test_the_install_step_fills_the_cache_and_the_next_launch_loads_it(tmp_path):
    """``make``'s install stamp runs ``medideform.core.compile_kernels`` on a fresh cache; the
    next process (the window) finds every kernel there, and says so (it shows "compiling
    (first run only)" only when ``kernels_cached()`` is False)."""
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path))
    first = subprocess.run(
        [sys.executable, "-m", "medideform.core.compile_kernels"],
        env=env,
        capture_output=True,
        text=True,
        check=True,
    )
    assert first.stdout.startswith("medideform: kernels compiled in "), "a fresh cache compiles"
    assert any(p.suffix == ".nbi" for p in tmp_path.rglob("*"))
    second = subprocess.run(
        [sys.executable, "-c", PROBE], env=env, capture_output=True, text=True, check=True
    )
    hits, misses, cached = map(int, second.stdout.split())
    assert cached == 1
    assert misses == 0 and hits >= 4, "the second launch must load every kernel from disk"
