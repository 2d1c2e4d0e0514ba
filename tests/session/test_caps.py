"""Every count has a cap with a message: control points, weights memory, frames x cycles; and a
session whose motion's plugin is broken opens without the motion, saying why."""

from __future__ import annotations

import json

import numpy as np
import pytest

from medideform.errors import MedideformError
from medideform.io.controls import ControlPoints
from medideform.session import MAX_CONTROLS, MAX_FRAMES, Session


def test_too_many_control_points_is_one_line(session):
    s = session
    lo, hi = s.rest_points.min(0), s.rest_points.max(0)
    pts = lo + (hi - lo) * np.random.default_rng(0).random((MAX_CONTROLS + 1, 3))
    cp = ControlPoints(pts, [f"P{i}" for i in range(len(pts))], np.zeros(len(pts), bool))
    with pytest.raises(MedideformError, match=f"{MAX_CONTROLS + 1} control points are too many"):
        s.set_controls(cp)
    assert len(s.controls.points) == 8  # nothing changed


def test_frames_times_cycles_is_capped(session):
    s = session
    s.set_motion("breathing")
    with pytest.raises(MedideformError, match="would be 960,000 frames; the limit is 100,000"):
        s.frame_times(fps=240, cycles=1000)
    with pytest.raises(MedideformError, match="frames must be from 1 to 100,000"):
        s.frame_times(frames=MAX_FRAMES + 1)
    assert len(s.frame_times(fps=30, cycles=1)) == round(30 * s.period)


def test_a_session_whose_plugin_is_broken_opens_without_the_motion(tmp_path, monkeypatch, session):
    plugins = tmp_path / "plugins"
    plugins.mkdir()
    good = plugins / "sway.py"
    good.write_text(
        "import numpy as np\nNAME = 'sway'\nTITLE = 'S'\nDESCRIPTION = 'D'\nPERIOD = 2.0\n"
        "def positions(rest, hull, t, params):\n    return rest.copy()\n"
    )
    monkeypatch.setenv("MEDIDEFORM_PLUGIN_PATH", str(plugins))
    s = Session(cache_dir=tmp_path / "cache")
    s.open_mesh(session.mesh_path)
    s.set_motion("sway")
    path = tmp_path / "w.mdf.json"
    s.save_session(path)
    good.write_text("raise ImportError('the sway plugin needs scikit-sway')\n")
    again = Session(cache_dir=tmp_path / "cache")
    warnings = again.open_session(path)
    assert again.motion is None and again.has_mesh
    (w,) = warnings
    assert "motion 'sway' could not be loaded: ImportError: the sway plugin needs scikit-sway" in w
    assert w.endswith("the session opens without a motion")
    assert json.loads(path.read_text())["motion"]["name"] == "sway"  # the file is untouched
