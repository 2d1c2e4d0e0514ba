"""A segmentation in the window: choose organs in a dialog, each drawn in its colour, one motion."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from gui_helpers import open_and_wait, wait_weights
from PyQt5 import QtCore
from vtkmodules.vtkCommonCore import VTK_COLOR_MODE_DIRECT_SCALARS, VTK_COLOR_MODE_MAP_SCALARS

DATA = Path(__file__).resolve().parents[1] / "data" / "labelmaps"
TOTALSEG = DATA / "totalsegmentator_example_seg.nii.gz"


def test_two_organs_each_in_its_colour_moved_by_one_motion(qtbot, window) -> None:
    open_and_wait(
        qtbot,
        window,
        TOTALSEG,
        motion="breathing",
        suggested=True,
        load_options={"labels": ["liver", "spleen"], "target_vertices": 6000},
    )
    s = window.session
    assert [o.name for o in s.organs] == ["liver", "spleen"]
    mesh = window.viewport.mesh
    rgb = np.asarray(mesh.point_data["organ_rgb"])
    liver, spleen = s.organs
    # Each organ in the colour its file gives it (TotalSegmentator's label table).
    assert len({tuple(c) for c in rgb[liver.vertex_start : liver.vertex_stop]}) == 1
    assert tuple(rgb[liver.vertex_start]) != tuple(rgb[spleen.vertex_start])
    mapper = window.viewport._mapper
    assert mapper.GetScalarVisibility() and mapper.GetColorMode() == VTK_COLOR_MODE_DIRECT_SCALARS
    assert mapper.GetArrayName() == "organ_rgb"
    window.viewport.set_heatmap(True)  # the heat map wins while it is on
    assert (
        mapper.GetColorMode() == VTK_COLOR_MODE_MAP_SCALARS
        and mapper.GetArrayName() == "displacement"
    )
    window.viewport.set_heatmap(False)
    assert mapper.GetColorMode() == VTK_COLOR_MODE_DIRECT_SCALARS
    # One motion moves both organs.
    window.timeline.seek(2.0)
    qtbot.wait(200)
    moved = np.asarray(mesh.points) - s.rest_points
    assert np.abs(moved[liver.vertex_start : liver.vertex_stop]).max() > 1.0
    assert np.abs(moved[spleen.vertex_start : spleen.vertex_stop]).max() > 1.0


def test_opening_a_label_map_asks_which_organs(qtbot, window) -> None:
    window.files.interactive = True  # the dialog is for people; scripted runs need --label

    def answer() -> None:
        dialog = window.files.labels.dialog
        if dialog is None or not dialog.isVisible():
            QtCore.QTimer.singleShot(100, answer)
            return
        assert dialog.list.count() == 41
        dialog.set_chosen(["kidney_left", "kidney_right"])
        dialog.accept()

    QtCore.QTimer.singleShot(100, answer)
    assert window.open_path(TOTALSEG, load_options={"target_vertices": 3000})
    qtbot.waitUntil(lambda: window.session.has_mesh and not window.loading, timeout=120_000)
    wait_weights(qtbot, window)
    assert [o.name for o in window.session.organs] == ["kidney_right", "kidney_left"]  # list order
    window.files.interactive = False
