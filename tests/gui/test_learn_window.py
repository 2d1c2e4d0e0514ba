"""File > Learn motion from series: the fit runs on a worker, then frame 0 plays the motion."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from gui_helpers import wait_weights

from medideform.io.meshes import load_mesh

BIVME = Path(__file__).resolve().parents[1] / "data" / "4d" / "bivme-patient1"


def test_learn_from_series_in_the_window(qtbot, window, tmp_path):
    frames = [BIVME / f"patient1_LV_ENDOCARDIAL_{k:03d}.vtk" for k in range(25)]
    out = tmp_path / "lv_motion.json"
    assert window.acts.learn.text().startswith("&Learn motion from series")
    assert window.learn.learn_motion_from(frames, out) is not None
    qtbot.waitUntil(lambda: window.status.task is None and not window.loading, timeout=120_000)
    doc = json.loads(out.read_text())
    s = window.session
    assert s.motion.name == "learned" and s.mesh_path == frames[0]
    # The controls are the motion's own (8 hull + the fitted free ones), not the heartbeat's.
    assert len(s.controls.labels) == len(doc["controls"]["points"])
    wait_weights(qtbot, window)
    # Frame 10 of the series, played in the window, is the fitted frame 10.
    moved = s.deformed_points(t=10 * s.period / 25)
    fit_mean = doc["fit"]["mean_error"][10]
    measured = load_mesh(frames[10]).points
    diag = doc["source"]["diagonal_mm"]
    err = np.linalg.norm(moved - measured, axis=1).mean() / diag
    assert abs(err - fit_mean) < 1e-6


def test_learning_a_mismatched_series_reports_one_line(qtbot, window, tmp_path):
    frames = [BIVME / "patient1_LV_ENDOCARDIAL_000.vtk", BIVME / "patient1_RV_ENDOCARDIAL_001.vtk"]
    out = tmp_path / "bad.json"
    window.learn.learn_motion_from(frames, out)
    qtbot.waitUntil(lambda: window.status.task is None, timeout=60_000)
    assert not out.exists()
    assert "frame 1" in window.statusBar().currentMessage()
