"""The session keeps the mesh's unit and space: inside LPS mm, in its file, and in its exports."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from vtkmodules.vtkIOXML import vtkXMLPolyDataReader

from medideform.errors import MedideformError
from medideform.io.meshes import load_mesh
from medideform.session import Session


def _cm_ball(tmp_path: Path) -> Path:
    """A 20 mm ball saved in centimetres (radius 2.0), as pyvista writes it: untagged."""
    import pyvista as pv

    path = tmp_path / "ball_cm.vtp"
    pv.Sphere(radius=2.0, theta_resolution=16, phi_resolution=16).triangulate().clean().save(
        str(path)
    )
    return path


def test_a_cm_mesh_is_millimetres_inside(tmp_path: Path) -> None:
    s = Session(cache_dir=tmp_path / "cache")
    s.open_mesh(_cm_ball(tmp_path))
    assert (s.report.unit, s.report.unit_source) == ("cm", "guess")
    assert s.unit_notice().startswith("ball_cm.vtp: unit guessed as cm")
    assert np.abs(s.rest_points).max() == pytest.approx(20.0, rel=1e-3)
    # The hull, the metrics and every number after it are in mm: a 20 mm ball holds 33.5 mL
    # (its 16x16 triangulation 3.6 % less).
    assert s.metrics(s.rest_points)["volume_ml"] == pytest.approx(
        4 / 3 * np.pi * 20**3 / 1000, rel=0.05
    )
    assert np.abs(s.control_points).max() > 20.0


def test_the_session_file_keeps_unit_and_space_and_reopens_them(tmp_path: Path) -> None:
    mesh = _cm_ball(tmp_path)
    s = Session(cache_dir=tmp_path / "cache", export_space="RAS")
    s.open_mesh(mesh, unit="cm")
    i = s.add_control([1.0, 2.0, 3.0])
    path = s.save_session(tmp_path / "ball.mdf.json")
    doc = json.loads(path.read_text())
    assert (doc["mesh"]["unit"], doc["mesh"]["space"]) == ("cm", "LPS")
    assert doc["export"] == {"unit": None, "space": "RAS"}
    assert doc["controls"]["units"] == "mm" and doc["controls"]["coordinate_system"] == "LPS"
    # Reopened with the opposite --unit, the session's own unit wins (and says so).
    t = Session(cache_dir=tmp_path / "cache", unit="mm")
    warnings = t.open_session(path)
    assert any("--unit mm ignored" in w for w in warnings)
    np.testing.assert_array_equal(t.rest_points, s.rest_points)
    np.testing.assert_array_equal(t.control_points[i], [1.0, 2.0, 3.0])
    assert (t.export_frame.unit, t.export_frame.space) == ("cm", "RAS")


def test_exports_keep_the_input_unit_unless_told(tmp_path: Path) -> None:
    s = Session(cache_dir=tmp_path / "cache")
    s.open_mesh(_cm_ball(tmp_path))
    out = s.export_mesh(tmp_path / "rest_cm.vtp")
    r = vtkXMLPolyDataReader()
    r.SetFileName(str(out))
    r.Update()
    poly = r.GetOutput()
    assert poly.GetFieldData().GetAbstractArray("UNITS").GetValue(0) == "cm"
    assert poly.GetFieldData().GetAbstractArray("SPACE").GetValue(0) == "LPS"
    assert max(abs(v) for v in poly.GetBounds()) == pytest.approx(2.0, rel=1e-3)
    s.set_export_frame("mm", "RAS")
    out = s.export_mesh(tmp_path / "rest_mm_ras.vtp")
    back = load_mesh(out)
    assert (back.report.unit, back.report.space) == ("mm", "RAS")
    np.testing.assert_allclose(back.points, s.rest_points, atol=1e-9)
    with pytest.raises(MedideformError, match="export unit"):
        s.set_export_frame("inch")


def test_a_version_1_session_has_its_raw_controls_converted(tmp_path: Path) -> None:
    mesh = _cm_ball(tmp_path)
    s = Session(cache_dir=tmp_path / "cache")
    s.open_mesh(mesh)
    path = s.save_session(tmp_path / "old.mdf.json")
    doc = json.loads(path.read_text())
    # What version 1 wrote for this mesh: the controls in the file's own (cm) coordinates.
    doc["version"] = 1
    del doc["mesh"]["unit"], doc["mesh"]["space"], doc["export"]
    doc["controls"]["points"] = (np.asarray(doc["controls"]["points"]) / 10.0).tolist()
    path.write_text(json.dumps(doc))
    t = Session(cache_dir=tmp_path / "cache")
    warnings = t.open_session(path)
    assert any("older session" in w for w in warnings)
    np.testing.assert_allclose(t.control_points, s.control_points, rtol=1e-12)
