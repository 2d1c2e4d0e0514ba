"""``medideform gui --screenshot``: a real process on the test display saves the whole window."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np


def _organ_pixels(img: np.ndarray) -> np.ndarray:
    """Mask of the organ's (shaded) red: red clearly above green and blue."""
    rgb = img[..., :3].astype(int)
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    return (r > 70) & (r > 1.6 * g) & (r > 1.6 * b)


def test_screenshot_shows_the_beating_heart(tmp_path: Path) -> None:
    import imageio.v3 as iio

    out = tmp_path / "window.png"
    env = dict(
        os.environ,
        MEDIDEFORM_STATE_DIR=str(tmp_path / "state"),
        MEDIDEFORM_CACHE_DIR=str(tmp_path / "cache"),
    )
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "medideform",
            "gui",
            "--screenshot",
            str(out),
            "--quit-after",
            "5",
            "--size",
            "1200x800",
        ],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    img = iio.imread(out)
    assert img.shape[1] == 1200 and 780 <= img.shape[0] <= 840
    assert img[..., :3].std() > 20  # not blank
    h, w = img.shape[:2]
    view = img[int(0.1 * h) : int(0.85 * h), : int(0.55 * w)]
    frac = _organ_pixels(view).mean()
    assert frac > 0.02, frac  # the heart fills a good part of the 3D view
    rest = img[:, int(0.6 * w) :]
    assert _organ_pixels(rest).mean() < frac  # and it is in the view, not the docks
    # The session log says no unexpected error happened.
    log = tmp_path / "state" / "medideform-gui.log"
    assert "unexpected error" not in (log.read_text() if log.exists() else "")
