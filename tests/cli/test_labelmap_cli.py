"""Several organs from one segmentation, one motion: animate, exports per organ, sessions."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from vtkmodules.util.numpy_support import vtk_to_numpy
from vtkmodules.vtkIOXML import vtkXMLPolyDataReader

from medideform.io.meshes import load_mesh
from medideform.session import Session

DATA = Path(__file__).resolve().parents[1] / "data" / "labelmaps"
LAYERED = DATA / "SegmentationOverlapping.seg.nrrd"
TOTALSEG = DATA / "totalsegmentator_example_seg.nii.gz"


def run(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "medideform", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=600,
        stdin=subprocess.DEVNULL,
    )


def read_vtp(path: Path) -> np.ndarray:
    r = vtkXMLPolyDataReader()
    r.SetFileName(str(path))
    r.Update()
    return vtk_to_numpy(r.GetOutput().GetPoints().GetData()).astype(np.float64)


def test_two_organs_one_motion_exports_per_organ(tmp_path):
    cache = tmp_path / "cache"
    r = run(
        "animate",
        str(TOTALSEG),
        "--label",
        "liver",
        "--label",
        "kidney_right",
        "--motion",
        "breathing",
        "--frames",
        "4",
        "--export-dir",
        "out",
        "--metrics",
        "m.csv",
        "--controls-out",
        "used.mrk.json",
        "--cache-dir",
        str(cache),
        cwd=tmp_path,
    )
    assert r.returncode == 0, r.stderr
    mesh = load_mesh(TOTALSEG, labels=["liver", "kidney_right"])
    organs = mesh.report.organs
    out = tmp_path / "out"
    for organ in organs:
        files = sorted(out.glob(f"frame_{organ.slug}_*.vtp"))
        assert len(files) == 4, organ.slug
        assert (out / f"frame_{organ.slug}.pvd").is_file()
        rest = mesh.points[organ.vertex_start : organ.vertex_stop]
        first = read_vtp(files[0])
        assert first.shape == rest.shape
        np.testing.assert_allclose(first, rest, atol=1e-3)  # breathing starts at rest
        moved = read_vtp(files[2])
        assert np.abs(moved - rest).max() > 1.0  # and moves the organ (mm)
    assert not list(out.glob("frame_0000.vtp"))  # no whole-mesh file beside the organs
    # Both organs move with the same controls: the liver (right, near the diaphragm) moves
    # more than the kidney in breathing, but both move.
    rows = (tmp_path / "m.csv").read_text().splitlines()
    assert rows[0].startswith("time_s,volume_ml") and len(rows) == 5
    controls = json.loads((tmp_path / "used.mrk.json").read_text())
    assert controls["markups"][0]["coordinateSystem"] == "LPS"


def test_stl_exports_and_a_mesh_file_per_organ(tmp_path):
    session = Session(cache_dir=tmp_path / "cache")
    session.open_mesh(LAYERED, labels=["left lung", "overlapping sphere"], target_vertices=4000)
    assert [o.slug for o in session.organs] == ["left_lung", "overlapping_sphere"]
    session.set_motion("breathing", {})
    session.use_suggested_controls()
    session.compute_weights()
    written = session.export_series(tmp_path / "stl", fmt="stl", times=[0.0, 1.0])
    names = sorted(p.name for p in written)
    assert names == [
        "frame_left_lung_0000.stl",
        "frame_left_lung_0001.stl",
        "frame_overlapping_sphere_0000.stl",
        "frame_overlapping_sphere_0001.stl",
    ]
    assert (tmp_path / "stl" / "frame_left_lung.stl.series").is_file()
    first = session.export_mesh(tmp_path / "organ.vtp", t=1.0)
    assert first.name == "organ_left_lung.vtp"
    assert (tmp_path / "organ_overlapping_sphere.vtp").is_file()
    sphere = session.organs[1]
    pts = read_vtp(tmp_path / "organ_overlapping_sphere.vtp")
    assert len(pts) == sphere.vertex_stop - sphere.vertex_start


def test_session_file_keeps_the_chosen_labels(tmp_path):
    session = Session(cache_dir=False)
    session.open_mesh(LAYERED, labels=["overlapping sphere"], target_vertices=2000)
    n = len(session.rest_points)
    path = session.save_session(tmp_path / "s.mdf.json")
    opts = json.loads(path.read_text())["extra"]["load_options"]
    assert opts["labels"] == ["overlapping sphere"] and opts["target_vertices"] == 2000
    again = Session(cache_dir=False)
    again.open_session(path)
    assert len(again.rest_points) == n
    np.testing.assert_allclose(again.rest_points, session.rest_points)


def test_a_label_map_of_several_labels_needs_a_choice_on_the_cli(tmp_path):
    r = run(
        "animate",
        str(LAYERED),
        "--motion",
        "breathing",
        "--frames",
        "2",
        "--metrics",
        "m.csv",
        cwd=tmp_path,
    )
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and "--label NAME|VALUE" in r.stderr
    assert not (tmp_path / "m.csv").exists()


@pytest.mark.parametrize(
    "bad", [{"labels": "liver"}, {"labels": [3]}, {"target_vertices": "many"}, {"label_table": ""}]
)
def test_malformed_label_options_in_a_session_are_one_line(tmp_path, bad):
    session = Session(cache_dir=False)
    session.open_mesh(LAYERED, labels=["overlapping sphere"], target_vertices=2000)
    path = session.save_session(tmp_path / "s.mdf.json")
    doc = json.loads(path.read_text())
    doc["extra"]["load_options"].update(bad)
    path.write_text(json.dumps(doc))
    r = run(
        "animate",
        str(path),
        "--frames",
        "2",
        "--metrics",
        "m.csv",
        "--motion",
        "breathing",
        cwd=tmp_path,
    )
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "load_options" in r.stderr
