"""The bundled synthetic organs: clean closed outward surfaces of the right size and shape."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import pyvista as pv
from scipy.spatial import ConvexHull, cKDTree
from vtkmodules.util.numpy_support import vtk_to_numpy
from vtkmodules.vtkCommonCore import vtkPoints
from vtkmodules.vtkCommonDataModel import vtkPolyData
from vtkmodules.vtkFiltersCore import (
    vtkFeatureEdges,
    vtkMassProperties,
    vtkPolyDataConnectivityFilter,
)
from vtkmodules.vtkFiltersModeling import vtkSelectEnclosedPoints
from vtkmodules.vtkIOXML import vtkXMLPolyDataReader

from medideform.datasets import SYNTHETIC_ORGANS, synthetic_mesh_path
from medideform.errors import MeshLoadError

REPO = Path(__file__).resolve().parents[1]


def _read(path: Path) -> vtkPolyData:
    r = vtkXMLPolyDataReader()
    r.SetFileName(str(path))
    r.Update()
    return r.GetOutput()


def _arrays(poly: vtkPolyData):
    pts = vtk_to_numpy(poly.GetPoints().GetData()).astype(np.float64)
    polys = poly.GetPolys()
    offsets = vtk_to_numpy(polys.GetOffsetsArray())
    assert (np.diff(offsets) == 3).all(), "only triangles"
    return pts, vtk_to_numpy(polys.GetConnectivityArray()).reshape(-1, 3).astype(np.int64)


@pytest.fixture(scope="module")
def organs():
    return {name: _read(synthetic_mesh_path(name)) for name in SYNTHETIC_ORGANS}


def _inside(poly: vtkPolyData, points) -> np.ndarray:
    vp = vtkPoints()
    for p in np.asarray(points, float):
        vp.InsertNextPoint(*p)
    probe = vtkPolyData()
    probe.SetPoints(vp)
    sel = vtkSelectEnclosedPoints()
    sel.SetInputData(probe)
    sel.SetSurfaceData(poly)
    sel.CheckSurfaceOn()
    sel.Update()
    return np.array([bool(sel.IsInside(i)) for i in range(len(points))])


@pytest.mark.parametrize("name", SYNTHETIC_ORGANS)
def test_clean_closed_outward_single_component(organs, name):
    poly = organs[name]
    pts, tri = _arrays(poly)
    assert 5_000 <= len(pts) <= 30_000
    assert np.isfinite(pts).all()
    # VTK's own count of boundary and non-manifold edges
    fe = vtkFeatureEdges()
    fe.SetInputData(poly)
    fe.BoundaryEdgesOn()
    fe.NonManifoldEdgesOn()
    fe.FeatureEdgesOff()
    fe.ManifoldEdgesOff()
    fe.Update()
    assert fe.GetOutput().GetNumberOfCells() == 0
    # consistently oriented: every directed edge once, and its reverse once
    directed = np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]])
    assert len(np.unique(directed, axis=0)) == len(directed)
    key = {tuple(e) for e in directed.tolist()}
    assert all((b, a) in key for a, b in directed.tolist())
    # one component, every vertex used
    conn = vtkPolyDataConnectivityFilter()
    conn.SetInputData(poly)
    conn.SetExtractionModeToAllRegions()
    conn.Update()
    assert conn.GetNumberOfExtractedRegions() == 1
    assert len(np.unique(tri)) == len(pts)
    # outward normals: positive signed volume, equal to VTK's (unsigned) volume
    a, b, c = pts[tri[:, 0]], pts[tri[:, 1]], pts[tri[:, 2]]
    signed = np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0
    mp = vtkMassProperties()
    mp.SetInputData(poly)
    mp.Update()
    assert signed > 0
    assert signed == pytest.approx(mp.GetVolume(), rel=1e-6)
    # an outward normal points away from the centroid on the extreme vertices
    n = np.cross(b - a, c - a)
    centres = (a + b + c) / 3
    top = np.argmax(centres[:, 2])
    assert n[top, 2] > 0


EXTENT = {  # (axis, min mm, max mm) of the main dimension: real organ sizes
    "heart": (2, 110, 130),
    "stomach": (2, 220, 260),
    "liver": (0, 180, 220),
    "kidney": (2, 100, 120),
}


@pytest.mark.parametrize("name", SYNTHETIC_ORGANS)
def test_real_size_in_millimetres(organs, name):
    pts, _ = _arrays(organs[name])
    axis, lo, hi = EXTENT[name]
    size = np.ptp(pts, axis=0)
    assert lo <= size[axis] <= hi
    assert size.max() <= 260


def test_heart_base_apex_and_two_ventricles(organs):
    poly = organs["heart"]
    pts, _ = _arrays(poly)
    z = pts[:, 2]
    zmin, zmax = z.min(), z.max()
    assert zmax == pytest.approx(50.0, abs=1.0) and zmin == pytest.approx(-70.0, abs=2.0)
    # base (+z) is a wide flat cut, the apex (-z) a point
    near_base = pts[z > zmax - 3]
    near_apex = pts[z < zmin + 3]
    assert np.ptp(near_base[:, 0]) > 50
    assert np.ptp(near_apex[:, 0]) < 15
    # the RV bulges on the patient's right (-x): the mid-ventricular section is lopsided
    mid = pts[np.abs(z) < 2]
    assert -mid[:, 0].min() > mid[:, 0].max() + 10
    # two lobes: near the base the cross-section is not convex, with a groove in front and
    # one behind (the interventricular grooves), between the LV (x ~ 0) and the RV (x < -20)
    section = np.asarray(pv.wrap(poly).slice(normal="z", origin=(0, 0, 30)).points)[:, :2]
    hull = ConvexHull(section)
    depth = (-(section @ hull.equations[:, :2].T + hull.equations[:, 2])).min(axis=1)
    for side in (section[:, 1] < 0, section[:, 1] > 0):
        k = np.argmax(np.where(side, depth, -1))
        assert depth[k] > 1.0
        assert -30 < section[k, 0] < 0
    # the field data names the axis and the landmarks
    fd = poly.GetFieldData()
    np.testing.assert_array_equal(vtk_to_numpy(fd.GetArray("long_axis")), [0, 0, 1])
    assert vtk_to_numpy(fd.GetArray("apex")).ravel()[2] == pytest.approx(zmin)


def test_stomach_centerline_and_landmarks_inside(organs):
    poly = organs["stomach"]
    fd = poly.GetFieldData()
    line = vtk_to_numpy(fd.GetArray("centerline"))
    radius = vtk_to_numpy(fd.GetArray("centerline_radius"))
    assert line.shape == (41, 3) and radius.shape == (41,)
    assert _inside(poly, line).all()
    names = ("fundus", "body", "antrum", "pylorus", "cardia")
    marks = np.array([vtk_to_numpy(fd.GetArray(f"landmark_{n}")).ravel() for n in names])
    assert _inside(poly, marks).all()
    # J shape: the fundus is high on the left (+x), the pylorus low on the right (-x), and the
    # lowest point of the centre line lies between them (the bottom of the J)
    fundus, pylorus = marks[0], marks[3]
    assert fundus[0] > 30 and pylorus[0] < -60 and fundus[2] > pylorus[2] + 80
    low = line[np.argmin(line[:, 2])]
    assert pylorus[0] < low[0] < fundus[0] and low[2] < pylorus[2]
    assert radius[0] > 3 * radius[-1]  # wide fundus, narrow pylorus
    # the lesser curvature is concave: the middle of the segment fundus-pylorus is outside
    assert not _inside(poly, [(fundus + pylorus) / 2 + [0, 0, 15]])[0]


def test_kidney_hilum_is_a_concavity(organs):
    poly = organs["kidney"]
    pts, _ = _arrays(poly)
    xmin = pts[:, 0].min()
    # medial side (-x) is hollowed at mid height: a point there lies outside the surface,
    # while the lateral side (+x) at the same depth is inside
    inside = _inside(poly, [(xmin + 6, 0, 0), (-xmin - 6, 0, 0)])
    assert inside.tolist() == [False, True]


def test_unknown_organ_one_line(monkeypatch, tmp_path):
    with pytest.raises(MeshLoadError) as info:
        synthetic_mesh_path("spleen")
    assert "\n" not in str(info.value) and "heart" in str(info.value)
    assert synthetic_mesh_path("Heart ") == REPO / "datasets_synthetic" / "heart.vtp"
    monkeypatch.setenv("MEDIDEFORM_DATASETS_DIR", str(tmp_path))
    with pytest.raises(MeshLoadError, match="regenerate"):
        synthetic_mesh_path("heart")


def _generate(name: str, out: Path) -> vtkPolyData:
    # A separate process, as a user runs it (pymeshlab cannot load into a process that has
    # already loaded PyQt5's Qt, as pytest-qt does here).
    run = subprocess.run(
        [sys.executable, str(REPO / "datasets_synthetic" / "generate.py"), name, "--out", str(out)],
        capture_output=True,
        timeout=600,
    )
    assert run.returncode == 0, run.stderr.decode(errors="replace")[-2000:]
    return _read(out / f"{name}.vtp")


def _volume(poly: vtkPolyData) -> float:
    mp = vtkMassProperties()
    mp.SetInputData(poly)
    mp.Update()
    return mp.GetVolume()


@pytest.mark.parametrize("name", SYNTHETIC_ORGANS)
def test_regenerating_gives_the_same_organ(organs, tmp_path, name):
    """Seeded: every run gives the same organ. Two runs on one install are not always
    bit-identical (CI once saw 11,613 then 11,608 vertices for the heart; the isotropic
    remeshing turns a difference in the last bits into a vertex or two; the cause is not
    found), so each run is compared with the other and with the committed file by its shape:
    vertex count, volume and surface distance."""
    first = _generate(name, tmp_path / "a")
    again = _generate(name, tmp_path / "b")
    old_pts, _ = _arrays(organs[name])
    diag = float(np.linalg.norm(np.ptp(old_pts, axis=0)))
    for made, other, what in ((first, again, "the other run"), (first, organs[name], "the file")):
        new_pts, _ = _arrays(made)
        ref_pts, _ = _arrays(other)
        assert abs(len(new_pts) - len(ref_pts)) <= 0.01 * len(ref_pts), what
        assert _volume(made) == pytest.approx(_volume(other), rel=2e-3), what
        gap = max(
            cKDTree(ref_pts).query(new_pts)[0].max(), cKDTree(new_pts).query(ref_pts)[0].max()
        )
        assert gap < 0.02 * diag, f"regenerated surface strays from {what}"
