"""``medideform weights``: fills the cache, saves a matrix that is a real weight matrix."""

from __future__ import annotations

import subprocess
import sys

import numpy as np


def test_weights_saved_and_cached(tmp_path):
    import pyvista as pv

    pv.Sphere(radius=10.0, theta_resolution=12, phi_resolution=12).triangulate().clean().save(
        str(tmp_path / "ball.vtp")
    )
    cmd = [
        sys.executable,
        "-m",
        "medideform",
        "weights",
        str(tmp_path / "ball.vtp"),
        "--motion",
        "heartbeat",
        "--controls",
        "auto",
        "--out",
        str(tmp_path / "w.npy"),
        "--cache-dir",
        str(tmp_path / "cache"),
    ]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    w = np.load(tmp_path / "w.npy")
    pts = np.asarray(pv.read(str(tmp_path / "ball.vtp")).points, float)
    assert w.shape[0] == len(pts) and w.shape[1] > 8
    assert w.min() >= 0 and np.abs(w.sum(1) - 1).max() < 1e-12
    assert list((tmp_path / "cache").glob("*.npy"))
    assert "max |W @ controls - points|" in r.stdout
    bad = subprocess.run(
        cmd[:-4] + ["--out", str(tmp_path / "w.txt")], capture_output=True, text=True, timeout=300
    )
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1
