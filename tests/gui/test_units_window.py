"""The window states a guessed unit in its mesh report and shows millimetres everywhere."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyvista as pv
from gui_helpers import open_and_wait

from medideform.io.meshes import load_mesh


def test_a_metre_liver_is_announced_and_shown_in_mm(
    qtbot, window, liver: Path, tmp_path: Path
) -> None:
    ref = load_mesh(liver)
    metre = tmp_path / "liver_m.vtp"
    pv.PolyData(
        ref.points / 1000.0, faces=np.column_stack([np.full(len(ref.faces), 3), ref.faces])
    ).save(str(metre))
    open_and_wait(qtbot, window, metre)
    text = window.views.report_view.toPlainText()
    assert "file unit: m (guessed: bounding-box diagonal 0.293" in text and "--unit" in text
    assert "volume: 1477.21 mL" in text and "diagonal: 293.009 mm" in text
    # The view and the session hold the liver in mm: the same organ as the mm file.
    np.testing.assert_allclose(window.session.rest_points, ref.points, rtol=1e-12, atol=1e-9)
    bounds = np.asarray(window.viewport.mesh.bounds)
    np.testing.assert_allclose(bounds, ref.report.bounds, atol=1e-6)
