"""The window's status bar says when the weights kernel has to be compiled (first run only)."""

from __future__ import annotations

import os
import subprocess
import sys

PROBE = """
import os, sys
from medideform.gui.app import MainWindow, create_app
from medideform.session import Session
app = create_app(sys.argv[:1])
win = MainWindow(session=Session(cache_dir=False), interactive=False)
win.warmup.start()
print(win.statusBar().currentMessage(), flush=True)
os._exit(0)  # the status is what is tested; the compile itself is the cache test's
"""


def status_with_cache(cache_dir) -> str:
    env = dict(os.environ)
    env.pop("NUMBA_CACHE_DIR", None)
    if cache_dir is not None:
        env["NUMBA_CACHE_DIR"] = str(cache_dir)
    done = subprocess.run(
        [sys.executable, "-c", PROBE],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
        check=True,
    )
    return done.stdout.strip().splitlines()[-1]


def test_status_says_compiling_only_when_the_cache_is_missing(tmp_path):
    assert "compiling (first run only)" in status_with_cache(tmp_path / "empty")
    # numba's default cache, filled by make's install step (the module it runs; quick when
    # the suite has already compiled the kernels there):
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    subprocess.run(
        [sys.executable, "-m", "medideform.core.compile_kernels"],
        check=True,
        env=env,
        capture_output=True,
    )
    status = status_with_cache(None)
    assert "compiling" not in status and "weights kernel" in status.lower()
