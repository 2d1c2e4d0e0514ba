"""scripts/system-deps.sh waits for the dpkg lock instead of failing when another apt runs."""

from __future__ import annotations

import os
import stat
import subprocess
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "system-deps.sh"


def shim(folder: Path, name: str, body: str) -> None:
    path = folder / name
    path.write_text("#!/bin/sh\n" + body)
    path.chmod(path.stat().st_mode | stat.S_IXUSR)


def test_every_apt_call_waits_for_the_dpkg_lock(tmp_path):
    """With dpkg-query saying everything is missing and a recording apt-get in PATH, every apt-get
    call carries DPkg::Lock::Timeout (the lock wait) with the configured number of seconds."""
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    calls = tmp_path / "calls.txt"
    shim(bin_dir, "dpkg-query", "exit 1\n")
    shim(bin_dir, "id", "echo 0\n")
    shim(bin_dir, "apt-get", f'echo "$@" >> {calls}\n')
    env = {
        **os.environ,
        "PATH": f"{bin_dir}{os.pathsep}{os.environ['PATH']}",
        "DPKG_LOCK_WAIT_S": "42",
    }
    out = subprocess.run(["bash", str(SCRIPT)], capture_output=True, text=True, env=env, timeout=60)
    assert out.returncode == 0, out.stderr
    lines = calls.read_text().splitlines()
    # The program's own packages only: Blender and Chromium are for `make test` (`... test`).
    assert "blender" not in lines[-1] and "ffmpeg" in lines[-1]
    calls.unlink()
    out = subprocess.run(
        ["bash", str(SCRIPT), "test"], capture_output=True, text=True, env=env, timeout=60
    )
    assert out.returncode == 0, out.stderr
    assert "blender" in calls.read_text() and "chromium" in calls.read_text()
    lines = calls.read_text().splitlines()
    assert [ln.split()[2] for ln in lines] == ["update", "install"]
    assert all(ln.startswith("-o DPkg::Lock::Timeout=42 ") for ln in lines)
    assert "waiting up to 42 s for the dpkg lock" in out.stdout


def test_apt_accepts_the_lock_timeout_option():
    """The real apt-get understands the option (a simulated install needs no lock)."""
    out = subprocess.run(
        ["apt-get", "-o", "DPkg::Lock::Timeout=1", "-s", "install", "xauth"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
