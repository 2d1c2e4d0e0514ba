"""Loading the real organ meshes, writing every format, decimation and the sandbox itself.

Every written file is re-read by an independent reader (VTK's own readers, pymeshlab), and the
loaded meshes are compared with what VTK reads from the same file.
"""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import pyvista as pv
from vtkmodules.util.numpy_support import vtk_to_numpy
from vtkmodules.vtkFiltersModeling import vtkSelectEnclosedPoints
from vtkmodules.vtkIOGeometry import vtkOBJReader, vtkSTLReader
from vtkmodules.vtkIOPLY import vtkPLYReader
from vtkmodules.vtkIOXML import vtkXMLPolyDataReader

from medideform.errors import ExportError, MeshLoadError
from medideform.io import meshes
from medideform.io.meshes import LoadedMesh, MeshReport, load_mesh, to_polydata, write_mesh

sys.path.insert(0, str(Path(__file__).resolve().parent))
import hostile_corpus as corpus  # noqa: E402

MESHES = Path(__file__).resolve().parents[1] / "data" / "meshes"
COLON = MESHES / "colon_GCA_100k.vtk"
ATRIUM = MESHES / "left_atrium_ls-prior.ply"
LIVER = MESHES / "liver_sofa.vtk"


@pytest.fixture(scope="module")
def colon() -> LoadedMesh:
    return load_mesh(COLON)


@pytest.fixture(scope="module")
def atrium() -> LoadedMesh:
    return load_mesh(ATRIUM)


@pytest.fixture(scope="module")
def liver() -> LoadedMesh:
    return load_mesh(LIVER)


def _vtk_faces(poly) -> np.ndarray:
    return poly.faces.reshape(-1, 4)[:, 1:]


def _euler(m: LoadedMesh) -> int:
    e = np.unique(
        np.sort(
            np.concatenate([m.faces[:, [0, 1]], m.faces[:, [1, 2]], m.faces[:, [2, 0]]]), axis=1
        ),
        axis=0,
    )
    return len(m.points) - len(e) + len(m.faces)


def _outside_fraction(m: LoadedMesh, n_samples: int = 400) -> float:
    """Share of face centres pushed a little along our normals that VTK finds outside."""
    rng = np.random.default_rng(0)
    pick = rng.choice(len(m.faces), size=min(n_samples, len(m.faces)), replace=False)
    tri = m.points[m.faces[pick]]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    probe = tri.mean(axis=1) + normal * (1e-3 * m.report.diagonal)
    sel = vtkSelectEnclosedPoints()
    sel.SetInputData(pv.PolyData(probe))
    sel.SetSurfaceData(to_polydata(m.points, m.faces))
    sel.SetTolerance(1e-6)
    sel.Update()
    inside = vtk_to_numpy(sel.GetOutput().GetPointData().GetArray("SelectedPoints"))
    return float(1 - inside.mean())


# ------------------------------------------------------------------------------ real meshes


def test_colon_loads_closed_genus_one_with_the_file_vertex_order(colon: LoadedMesh) -> None:
    r = colon.report
    assert (r.vertices, r.faces, r.components, r.holes, r.non_manifold_edges) == (
        48_577,
        97_154,
        1,
        0,
        0,
    )
    assert r.closed and r.volume > 0 and not r.flipped
    assert _euler(colon) == 0  # genus 1: V - E + F = 2 - 2g
    ref = pv.read(COLON)
    np.testing.assert_allclose(colon.points, ref.points, rtol=0, atol=1e-4)
    np.testing.assert_array_equal(colon.faces, _vtk_faces(ref))
    assert r.source_format.startswith("legacy VTK") and r.unit_guess == "mm"
    np.testing.assert_allclose(r.bounds, ref.bounds, atol=1e-4)


def test_colon_normals_point_outward_by_an_independent_inside_test(colon: LoadedMesh) -> None:
    assert _outside_fraction(colon) > 0.97


def test_left_atrium_is_open_with_five_holes(atrium: LoadedMesh) -> None:
    r = atrium.report
    assert (r.vertices, r.faces, r.components, r.holes) == (8_843, 17_444, 1, 5)
    assert not r.closed and r.volume is None
    ref = pv.read(ATRIUM)
    np.testing.assert_allclose(atrium.points, ref.points, atol=1e-5)
    assert atrium.faces.dtype == np.int64 and atrium.points.dtype == np.float64


def test_liver_inward_normals_are_flipped_to_positive_volume(liver: LoadedMesh) -> None:
    r = liver.report
    assert (r.vertices, r.components, r.holes) == (5_008, 4, 0)
    assert r.closed and r.flipped and r.volume > 0
    ref = pv.read(LIVER)
    # The file's winding is inward: every triangle comes back reversed, none is lost.
    np.testing.assert_array_equal(liver.faces, _vtk_faces(ref)[:, [0, 2, 1]])
    assert _outside_fraction(liver) > 0.97


def test_an_open_surface_with_inward_normals_is_turned_outward(
    tmp_path: Path, atrium: LoadedMesh
) -> None:
    path = tmp_path / "atrium_inward.ply"
    write_mesh(path, atrium.points, atrium.faces[:, [0, 2, 1]])
    m = load_mesh(path)
    assert m.report.flipped and m.report.holes == 5
    np.testing.assert_array_equal(m.faces, atrium.faces)


def test_inconsistent_winding_is_made_consistent_and_outward(
    tmp_path: Path, colon: LoadedMesh
) -> None:
    rng = np.random.default_rng(7)
    flip = rng.random(len(colon.faces)) < 0.3
    scrambled = colon.faces.copy()
    scrambled[flip] = scrambled[flip][:, [0, 2, 1]]
    path = tmp_path / "scrambled.obj"
    write_mesh(path, colon.points, scrambled)
    m = load_mesh(path)
    np.testing.assert_array_equal(m.faces, colon.faces)
    assert m.report.reoriented_faces == int(flip.sum())
    assert m.report.volume == pytest.approx(colon.report.volume, rel=1e-9)


def test_keep_largest_component_of_the_liver() -> None:
    m = load_mesh(LIVER, keep="largest")
    assert m.report.components == 1 and m.report.dropped_components == 3
    assert m.report.closed and m.report.volume > 0
    assert m.report.vertices < 5_008


def test_report_lines_are_printable_facts(liver: LoadedMesh) -> None:
    lines = liver.report.lines()
    assert isinstance(liver.report, MeshReport)
    assert "vertices: 5,008" in lines and "components: 4" in lines
    assert any(line.startswith("normals: were inward") for line in lines)
    assert all("\n" not in line for line in lines)


# ------------------------------------------------------------------------------ decimation


def test_decimate_colon_keeps_a_closed_outward_surface(colon: LoadedMesh) -> None:
    m = load_mesh(COLON, decimate=5_000)
    r = m.report
    assert 4_500 <= r.vertices <= 5_500
    assert r.decimated_from == 48_577
    assert r.closed and r.holes == 0 and r.volume > 0
    assert abs(r.volume - colon.report.volume) / colon.report.volume < 0.05
    np.testing.assert_allclose(r.bounds, colon.report.bounds, atol=0.02 * colon.report.diagonal)


def test_decimate_atrium_preserves_its_holes(atrium: LoadedMesh) -> None:
    m = load_mesh(ATRIUM, decimate=3_000)
    assert 2_700 <= m.report.vertices <= 3_300
    assert m.report.holes == 5 and m.report.components == 1


def test_decimation_is_deterministic_so_session_caches_stay_valid() -> None:
    a, b = load_mesh(LIVER, decimate=2_000), load_mesh(LIVER, decimate=2_000)
    np.testing.assert_array_equal(a.points, b.points)
    np.testing.assert_array_equal(a.faces, b.faces)
    assert a.report.components == 4 and a.report.closed and a.report.flipped


def test_decimate_target_above_size_changes_nothing(liver: LoadedMesh) -> None:
    m = load_mesh(LIVER, decimate=10_000)
    np.testing.assert_array_equal(m.faces, liver.faces)
    assert m.report.decimated_from is None


def test_bad_options_are_one_line_errors() -> None:
    with pytest.raises(MeshLoadError, match="at least 4 vertices"):
        load_mesh(LIVER, decimate=2)
    with pytest.raises(MeshLoadError, match="keep must be"):
        load_mesh(LIVER, keep="biggest")


# ------------------------------------------------------------------------------ writing


def _read_vtk(path: Path):
    reader = {
        ".stl": vtkSTLReader,
        ".ply": vtkPLYReader,
        ".obj": vtkOBJReader,
        ".vtp": vtkXMLPolyDataReader,
    }[path.suffix]()
    reader.SetFileName(str(path))
    reader.Update()
    return pv.wrap(reader.GetOutput())


@pytest.mark.parametrize("suffix", [".stl", ".vtp", ".ply", ".obj"])
def test_write_round_trips_through_vtk_and_our_loader(
    tmp_path: Path, atrium: LoadedMesh, suffix: str
) -> None:
    out = tmp_path / f"atrium{suffix}"
    write_mesh(out, atrium.points, atrium.faces)
    ref = _read_vtk(out)
    assert ref.n_cells == 17_444
    # STL stores triangles only: VTK's reader merges corners back into 8,843 points.
    assert ref.n_points == 8_843
    tol = 1e-4 if suffix == ".stl" else 1e-9
    if suffix != ".stl":
        np.testing.assert_allclose(ref.points, atrium.points, atol=tol)
        np.testing.assert_array_equal(_vtk_faces(ref), atrium.faces)
    again = load_mesh(out)
    assert (again.report.vertices, again.report.faces, again.report.holes) == (8_843, 17_444, 5)
    # Same triangles, corner by corner (STL renumbers vertices by first use, so compare corners).
    np.testing.assert_allclose(again.points[again.faces], atrium.points[atrium.faces], atol=tol)
    assert not list(tmp_path.glob(".*"))  # no temp file left beside the output


_PYMESHLAB_PROBE = """
import json, sys, pymeshlab
ms = pymeshlab.MeshSet()
ms.load_new_mesh(sys.argv[1])
m = ms.current_mesh()
print(json.dumps([m.vertex_number(), m.face_number(), ms.get_geometric_measures()["mesh_volume"]]))
"""


def _pymeshlab_read(path: Path) -> tuple[int, int, float]:
    # pymeshlab bundles its own Qt and cannot be imported next to PyQt5 (which pytest-qt loads),
    # so it reads the file in a fresh interpreter.
    out = subprocess.run(
        [sys.executable, "-c", _PYMESHLAB_PROBE, str(path)],
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    )
    return tuple(json.loads(out.stdout.strip().splitlines()[-1]))


def test_written_files_open_in_pymeshlab(tmp_path: Path, liver: LoadedMesh) -> None:
    for suffix in (".stl", ".ply", ".obj"):
        out = tmp_path / f"liver{suffix}"
        write_mesh(out, liver.points, liver.faces)
        n_v, n_f, volume = _pymeshlab_read(out)
        assert (n_v, n_f) == (5_008, 10_000), suffix
        # Our outward winding survives: meshlab's signed volume agrees in sign and size.
        assert volume == pytest.approx(liver.report.volume, rel=1e-4), suffix


def test_write_refuses_the_input_file(tmp_path: Path) -> None:
    src = tmp_path / "in.stl"
    write_mesh(src, corpus.TETRA_POINTS, corpus.TETRA_FACES)
    before = hashlib.sha256(src.read_bytes()).hexdigest()
    m = load_mesh(src)
    with pytest.raises(ExportError, match="refusing to overwrite the input mesh"):
        write_mesh(tmp_path / "." / "in.stl", m.points, m.faces, protect=(src,))
    assert hashlib.sha256(src.read_bytes()).hexdigest() == before


def test_write_rejects_unknown_formats_and_bad_arrays_without_touching_the_target(
    tmp_path: Path,
) -> None:
    with pytest.raises(ExportError, match="choose one of .stl"):
        write_mesh(tmp_path / "x.fbx", corpus.TETRA_POINTS, corpus.TETRA_FACES)
    target = tmp_path / "keep.ply"
    target.write_bytes(b"previous")
    with pytest.raises(ExportError, match="faces reference vertices"):
        write_mesh(target, corpus.TETRA_POINTS, corpus.TETRA_FACES + 10)
    with pytest.raises(ExportError, match="NaN"):
        write_mesh(target, np.full((4, 3), np.nan), corpus.TETRA_FACES)
    assert target.read_bytes() == b"previous"


def test_to_polydata_is_a_triangle_polydata(liver: LoadedMesh) -> None:
    poly = to_polydata(liver.points, liver.faces)
    assert isinstance(poly, pv.PolyData)
    assert poly.n_points == 5_008 and poly.n_cells == 10_000 and poly.is_all_triangles
    assert poly.volume == pytest.approx(liver.report.volume, rel=1e-9)


# ------------------------------------------------------------------------------ the sandbox


def test_a_real_vtk_segfault_becomes_a_message(tmp_path: Path) -> None:
    # VTK's own PLY reader segfaults on this 226-byte file; run it on purpose in the sandbox.
    path = tmp_path / "claims_1e8.ply"
    path.write_bytes(corpus._PLY_1E8)
    assert len(corpus._PLY_1E8) == 226
    with pytest.raises(MeshLoadError, match=r"crashed the native reader \(SIG"):
        meshes._read_in_sandbox(path, path.read_bytes(), "ply", 20.0)


def test_a_vtk_abort_on_a_huge_declared_size_becomes_a_message(tmp_path: Path) -> None:
    # Bypass the size check to show the child's memory cap turns VTK's abort into a message.
    path = tmp_path / "claims_1e9.vtp"
    path.write_bytes(corpus._VTP_1E9)
    with pytest.raises(MeshLoadError, match="reading claims_1e9.vtp") as info:
        meshes._read_in_sandbox(path, path.read_bytes(), "xml_polydata", 20.0)
    assert "\n" not in str(info.value)


def test_a_reader_over_its_time_limit_is_killed(tmp_path: Path) -> None:
    path = tmp_path / "ok.vtp"
    write_mesh(path, corpus.TETRA_POINTS, corpus.TETRA_FACES)
    with pytest.raises(MeshLoadError, match="did not finish within 0.001 s"):
        load_mesh(path, timeout=0.001)
    assert load_mesh(path).report.vertices == 4
