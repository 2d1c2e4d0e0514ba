"""Frame series: every frame re-read by VTK's own readers, the .pvd by XML and pyvista."""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET

import numpy as np
import pytest
import pyvista as pv
from vtkmodules.util.numpy_support import vtk_to_numpy
from vtkmodules.vtkIOGeometry import vtkSTLReader
from vtkmodules.vtkIOXML import vtkXMLPolyDataReader

from medideform.errors import Cancelled, ExportError
from medideform.io.series import frame_name, pvd_path, write_frame_series, write_pvd


@pytest.fixture(scope="module")
def mesh():
    sphere = pv.Icosphere(radius=30.0, nsub=3)
    return np.asarray(sphere.points, dtype=np.float64), sphere.faces.reshape(-1, 4)[:, 1:].copy()


def _frames(points, n):
    for k in range(n):
        yield points * (1.0 + 0.05 * np.sin(2 * np.pi * k / n)) + [0.0, 0.0, 0.5 * k]


def _read_vtp(path):
    r = vtkXMLPolyDataReader()
    r.SetFileName(str(path))
    r.Update()
    out = r.GetOutput()
    pts = vtk_to_numpy(out.GetPoints().GetData())
    conn = vtk_to_numpy(out.GetPolys().GetConnectivityArray()).reshape(-1, 3)
    return pts, conn


def test_vtp_series_and_pvd(tmp_path, mesh):
    points, faces = mesh
    n = 12
    times = [k / 24 for k in range(n)]
    files = write_frame_series(tmp_path / "out", _frames(points, n), faces, times)
    assert [f.name for f in files] == [f"frame_{k:04d}.vtp" for k in range(n)]
    expected = list(_frames(points, n))
    for f, exp in zip(files, expected, strict=True):
        pts, conn = _read_vtp(f)
        np.testing.assert_array_equal(pts, exp)  # float64 kept, vertex order kept
        np.testing.assert_array_equal(conn, faces)
    pvd = pvd_path(tmp_path / "out")
    assert pvd.name == "frame.pvd"
    root = ET.parse(pvd).getroot()
    assert root.get("type") == "Collection"
    sets = root.find("Collection").findall("DataSet")
    assert [float(d.get("timestep")) for d in sets] == times
    assert [d.get("file") for d in sets] == [f.name for f in files]
    # pyvista's PVD reader (as ParaView does) plays it
    reader = pv.get_reader(str(pvd))
    np.testing.assert_allclose(reader.time_values, times)
    reader.set_active_time_value(times[5])
    block = reader.read()
    m = block[0] if isinstance(block, pv.MultiBlock) else block
    np.testing.assert_array_equal(np.asarray(m.points), expected[5])
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == sorted(
        [f.name for f in files] + ["frame.pvd"]
    )


def test_stl_series_read_back(tmp_path, mesh):
    points, faces = mesh
    n = 4
    files = write_frame_series(
        tmp_path, _frames(points, n), faces, [0, 0.5, 1, 1.5], fmt="stl", prefix="beat"
    )
    assert [f.name for f in files] == [f"beat_{k:04d}.stl" for k in range(n)]
    assert not (tmp_path / "beat.pvd").exists()
    for f, exp in zip(files, _frames(points, n), strict=True):
        assert f.read_bytes()[:80].rstrip(b"\0 ").endswith(b"SPACE=LPS")
        r = vtkSTLReader()
        r.SetFileName(str(f))
        r.Update()
        out = r.GetOutput()
        assert out.GetNumberOfCells() == len(faces)
        pts = vtk_to_numpy(out.GetPoints().GetData())
        conn = vtk_to_numpy(out.GetPolys().GetConnectivityArray()).reshape(-1, 3)
        # same triangles in the same order (STL stores float32 corners)
        np.testing.assert_allclose(pts[conn], exp[faces].astype(np.float32), rtol=0, atol=1e-4)


def test_zero_padding_grows_with_count():
    assert frame_name("f", 7, 10, "vtp") == "f_0007.vtp"
    assert frame_name("f", 7, 123456, "stl") == "f_000007.stl"


def test_cancel_removes_only_this_series(tmp_path, mesh):
    points, faces = mesh
    (tmp_path / "keep.txt").write_text("mine")
    calls = []

    def progress(done, total):
        calls.append((done, total))
        return done < 3

    with pytest.raises(Cancelled) as info:
        write_frame_series(tmp_path, _frames(points, 10), faces, range(10), progress=progress)
    assert "\n" not in str(info.value)
    assert calls == [(1, 10), (2, 10), (3, 10)]
    assert [p.name for p in tmp_path.iterdir()] == ["keep.txt"]


def test_failure_midway_removes_written_files(tmp_path, mesh):
    points, faces = mesh

    def frames():
        yield points
        yield points
        yield points[:-1]  # topology change

    with pytest.raises(ExportError, match="topology"):
        write_frame_series(tmp_path, frames(), faces, [0, 1, 2])
    assert list(tmp_path.iterdir()) == []

    def nan_frames():
        yield points
        bad = points.copy()
        bad[3, 1] = np.inf
        yield bad

    with pytest.raises(ExportError, match="non-finite"):
        write_frame_series(tmp_path, nan_frames(), faces, [0, 1], fmt="stl")
    assert list(tmp_path.iterdir()) == []

    with pytest.raises(KeyboardInterrupt):

        def interrupted():
            yield points
            raise KeyboardInterrupt

        write_frame_series(tmp_path, interrupted(), faces, [0, 1])
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    "kwargs",
    [
        {"times": [0, 1, 1]},
        {"times": [0, float("nan"), 2]},
        {"times": []},
        {"fmt": "obj"},
        {"prefix": "../x"},
        {"faces": np.array([[0, 1, 99999]])},
        {"faces": np.array([[0, 1, -2]])},
        {"faces": np.zeros((3, 4), dtype=int)},
        {"times": [0, 1, 2, 3, 4]},  # more times than frames
    ],
)
def test_bad_arguments_one_line_nothing_written(tmp_path, mesh, kwargs):
    points, faces = mesh
    args = {"times": [0, 1, 2], "faces": faces, **kwargs}
    frames = [points] * 3
    with pytest.raises(ExportError) as info:
        write_frame_series(tmp_path / "o", frames, args.pop("faces"), args.pop("times"), **args)
    assert "\n" not in str(info.value)
    assert not (tmp_path / "o").exists() or list((tmp_path / "o").iterdir()) == []


def test_refuses_to_overwrite_protected(tmp_path, mesh):
    points, faces = mesh
    victim = tmp_path / "frame_0000.vtp"
    victim.write_bytes(b"input mesh")
    with pytest.raises(ExportError, match="overwrite"):
        write_frame_series(tmp_path, [points], faces, [0.0], protect=[victim])
    assert victim.read_bytes() == b"input mesh"


def test_write_pvd_relative_paths(tmp_path):
    (tmp_path / "sub").mkdir()
    files = [tmp_path / "sub" / "a.vtp", tmp_path / "sub" / "b.vtp"]
    write_pvd(tmp_path / "c.pvd", files, [0.0, 0.25])
    sets = ET.parse(tmp_path / "c.pvd").getroot().iter("DataSet")
    assert [(d.get("file"), d.get("timestep")) for d in sets] == [
        ("sub/a.vtp", "0.0"),
        ("sub/b.vtp", "0.25"),
    ]
    with pytest.raises(ExportError):
        write_pvd(tmp_path / "d.pvd", files, [0.0])


def _series(directory, n, scale=1.0, fmt="vtp"):
    from medideform.io.series import write_frame_series

    pts = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
    faces = np.array([[0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 3]])
    frames = [pts * (scale + 0.1 * k) for k in range(n)]
    return write_frame_series(directory, frames, faces, [0.1 * k for k in range(n)], fmt=fmt)


def test_reexport_replaces_the_whole_old_series_and_keeps_everything_else(tmp_path):
    out = tmp_path / "s"
    _series(out, 12)
    (out / "notes.txt").write_text("mine")
    (out / "sub").mkdir()
    (out / "sub" / "a.txt").write_text("mine too")
    (out / "link").symlink_to("notes.txt")
    (out / "frame_0003.stl").write_text("an older stl series frame")
    _series(out, 3, scale=2.0)
    names = sorted(p.name for p in out.iterdir())
    assert names == [
        "frame.pvd",
        "frame_0000.vtp",
        "frame_0001.vtp",
        "frame_0002.vtp",
        "link",
        "notes.txt",
        "sub",
    ]
    assert (out / "sub" / "a.txt").read_text() == "mine too"
    assert os.readlink(out / "link") == "notes.txt"
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".medideform-tmp-")]


def test_commit_without_folder_exchange_and_recovery_after_a_kill(tmp_path, monkeypatch):
    """Where folders cannot be swapped in one step the old one is renamed aside first; a
    run killed between the two renames leaves it aside, and the next run puts it back."""
    from medideform.io import series
    from medideform.io.atomic import make_temp_dir, sweep_stale

    out = tmp_path / "s"
    _series(out, 5)
    (out / "notes.txt").write_text("mine")
    monkeypatch.setattr(series, "_exchange", lambda a, b: False)
    _series(out, 2, scale=3.0)
    assert sorted(p.name for p in out.iterdir()) == [
        "frame.pvd",
        "frame_0000.vtp",
        "frame_0001.vtp",
        "notes.txt",
    ]
    # The state a kill between the two renames leaves: the folder aside, a complete stage.
    stage = make_temp_dir(tmp_path, "s" + series.STAGE_SUFFIX)
    aside = tmp_path / (stage.name[: -len(series.STAGE_SUFFIX)] + series.OLD_SUFFIX)
    os.rename(out, aside)
    dead = stage.name.split("-")[2]
    import subprocess
    import sys

    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    for d in (stage, aside):  # as if made by that (now dead) process, long ago
        renamed = d.with_name(d.name.replace(f"-tmp-{dead}-", f"-tmp-{p.pid}-", 1))
        os.rename(d, renamed)
        os.utime(renamed, (1e9, 1e9))
    sweep_stale(tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s"]
    assert sorted(q.name for q in out.iterdir()) == [
        "frame.pvd",
        "frame_0000.vtp",
        "frame_0001.vtp",
        "notes.txt",
    ]


def test_input_inside_the_series_is_refused(tmp_path):
    from medideform.io.series import write_frame_series

    out = tmp_path / "s"
    files = _series(out, 3)
    pts = np.eye(3)
    with pytest.raises(ExportError, match="is an input file and part of the series"):
        write_frame_series(out, [pts], [[0, 1, 2]], [0.0], protect=[files[0]])


def test_a_symlinked_series_folder_is_written_through_the_link(tmp_path):
    real = tmp_path / "real"
    real.mkdir()
    (tmp_path / "link").symlink_to("real")
    _series(tmp_path / "link", 4)
    _series(tmp_path / "link", 2)
    assert (tmp_path / "link").is_symlink()
    assert sorted(p.name for p in real.iterdir()) == [
        "frame.pvd",
        "frame_0000.vtp",
        "frame_0001.vtp",
    ]


def _point_array(path, name):
    r = vtkXMLPolyDataReader()
    r.SetFileName(str(path))
    r.Update()
    arr = r.GetOutput().GetPointData().GetArray(name)
    return None if arr is None else vtk_to_numpy(arr).astype(np.float64)


def test_vtp_frames_carry_normals_and_displacement_from_rest(tmp_path, mesh):
    """VTK reads back unit outward normals and displacement = points - rest (mm)."""
    from vtkmodules.vtkFiltersCore import vtkPolyDataNormals

    points, faces = mesh
    n = 5
    files = write_frame_series(
        tmp_path, _frames(points, n), faces, [0.2 * k for k in range(n)], rest=points
    )
    for f, exp in zip(files, _frames(points, n), strict=True):
        pts, _ = _read_vtp(f)
        disp = _point_array(f, "displacement")
        assert disp.shape == pts.shape
        np.testing.assert_allclose(disp, pts - points, rtol=0, atol=1e-9)
        np.testing.assert_allclose(disp, exp - points, rtol=0, atol=1e-9)
        r = vtkXMLPolyDataReader()
        r.SetFileName(str(f))
        r.Update()
        normals = r.GetOutput().GetPointData().GetNormals()
        assert normals is not None and normals.GetName() == "Normals"
        nrm = vtk_to_numpy(normals).astype(np.float64)
        np.testing.assert_allclose(np.linalg.norm(nrm, axis=1), 1.0, atol=1e-6)
        centre = pts.mean(axis=0)
        assert (np.einsum("ij,ij->i", nrm, pts - centre) > 0).all()  # outward on a sphere
        # VTK's own point normals of the same frame agree.
        ref = vtkPolyDataNormals()
        ref.SetInputData(r.GetOutput())
        ref.SplittingOff()
        ref.ConsistencyOff()
        ref.ComputePointNormalsOn()
        ref.Update()
        vtk_n = vtk_to_numpy(ref.GetOutput().GetPointData().GetNormals()).astype(np.float64)
        assert np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", nrm, vtk_n), -1, 1))).max() < 5
    # Without the rest pose the normals are still there, the displacement is not.
    other = write_frame_series(tmp_path / "norest", _frames(points, 2), faces, [0, 1])
    assert _point_array(other[0], "displacement") is None
    assert _point_array(other[0], "Normals") is not None


def test_stl_series_has_a_paraview_time_index_in_seconds(tmp_path, mesh):
    """ParaView's .pvd reader opens only VTK XML files, so STL gets a JSON .series index."""
    import json

    from medideform.io.series import series_index_path

    points, faces = mesh
    times = [0.0, 0.25, 0.5, 0.75]
    files = write_frame_series(tmp_path, _frames(points, 4), faces, times, fmt="stl", prefix="beat")
    index = series_index_path(tmp_path, "beat", "stl")
    assert index.name == "beat.stl.series" and index.is_file()
    doc = json.loads(index.read_text())
    assert doc["file-series-version"] == "1.0"
    assert [e["name"] for e in doc["files"]] == [f.name for f in files]
    assert [e["time"] for e in doc["files"]] == times
    reader = pv.get_reader(str(index))  # pyvista's reader of ParaView's .series files
    np.testing.assert_allclose(reader.time_values, times)
    reader.set_active_time_value(0.5)
    m = reader.read()
    corners = np.asarray(m.points)[m.faces.reshape(-1, 4)[:, 1:]]
    np.testing.assert_allclose(corners, list(_frames(points, 4))[2][faces], atol=1e-4)


def test_rest_pose_of_another_mesh_is_refused(tmp_path, mesh):
    points, faces = mesh
    with pytest.raises(ExportError, match="rest pose"):
        write_frame_series(tmp_path / "x", _frames(points, 2), faces, [0, 1], rest=points[:-1])
    assert not list((tmp_path / "x").glob("*.vtp"))


def _vtk_read(path):
    r = vtkXMLPolyDataReader()
    r.SetFileName(str(path))
    r.Update()
    return r.GetOutput()


def test_every_frame_after_the_first_is_what_vtk_writes_for_it(tmp_path, mesh):
    """Frames after the first are written from the first's bytes (VTK's layout) with the
    changing arrays replaced: each must read back, with VTK's reader, exactly as a frame VTK
    wrote itself would (points, normals, displacement, topology, SPACE/UNITS), here in a
    file frame that is neither LPS nor millimetres, for two organs."""
    from medideform.core.normals import vertex_normals
    from medideform.io.units import FileFrame

    points, faces = mesh
    other = points + [100.0, 0.0, 0.0]
    both = np.vstack([points, other])
    tri = np.vstack([faces, faces + len(points)])
    rest = both.copy()
    n = 4
    frames = [both * (1.0 + 0.03 * k) + [0.0, 0.0, 2.0 * k] for k in range(n)]
    parts = [
        ("liver", 0, len(points), 0, len(faces)),
        ("kidney", len(points), len(both), len(faces), len(tri)),
    ]
    ras_m = FileFrame("m", "RAS")
    files = write_frame_series(
        tmp_path,
        iter(frames),
        tri,
        [0.1 * k for k in range(n)],
        rest=rest,
        parts=parts,
        file_frame=ras_m,
    )
    assert len(files) == 2 * n
    flip = np.array([-1.0, -1.0, 1.0])  # LPS -> RAS
    for k in range(n):
        for name, v0, v1, f0, f1 in parts:
            path = tmp_path / f"frame_{name}_{k:04d}.vtp"
            head, raw, _ = path.read_bytes().partition(b'<AppendedData encoding="raw">')
            assert raw and b"compressor=" not in head  # raw bytes: no zlib per frame
            poly = _vtk_read(path)
            pts = vtk_to_numpy(poly.GetPoints().GetData())
            lps_mm = frames[k][v0:v1]
            np.testing.assert_allclose(pts, lps_mm * flip / 1000.0, rtol=1e-15, atol=0)
            conn = vtk_to_numpy(poly.GetPolys().GetConnectivityArray()).reshape(-1, 3)
            np.testing.assert_array_equal(conn, tri[f0:f1] - v0)
            disp = vtk_to_numpy(poly.GetPointData().GetArray("displacement"))
            np.testing.assert_allclose(disp, (lps_mm - rest[v0:v1]) * flip, rtol=0, atol=1e-12)
            nrm = vtk_to_numpy(poly.GetPointData().GetNormals())
            np.testing.assert_array_equal(nrm, vertex_normals(pts, tri[f0:f1] - v0))
            field = poly.GetFieldData()
            assert field.GetAbstractArray("SPACE").GetValue(0) == "RAS"
            assert field.GetAbstractArray("UNITS").GetValue(0) == "m"
    # ParaView's collection reader (through pyvista) plays each organ's frames in time.
    reader = pv.get_reader(str(tmp_path / "frame_kidney.pvd"))
    np.testing.assert_allclose(reader.time_values, [0.1 * k for k in range(n)])
    reader.set_active_time_value(reader.time_values[3])
    block = reader.read()[0]
    np.testing.assert_allclose(block.points, frames[3][len(points) :] * flip / 1000.0, rtol=1e-15)


# ------------------------------------------------------------------ transient VTKHDF series
def _hdf_reader(path):
    from vtkmodules.vtkIOHDF import vtkHDFReader

    r = vtkHDFReader()
    r.SetFileName(str(path))
    r.UpdateInformation()
    return r


def _hdf_step(reader, t):
    reader.UpdateTimeStep(t)
    out = reader.GetOutput()
    pd = out.GetPointData()
    return (
        out,
        vtk_to_numpy(out.GetPoints().GetData()),
        vtk_to_numpy(out.GetPolys().GetConnectivityArray()).reshape(-1, 3),
        pd,
    )


def test_vtkhdf_series_is_one_file_vtk_plays_step_by_step(tmp_path, mesh):
    """VTK's vtkHDFReader finds every time step (seconds), and each step's points, normals and
    displacement equal the VTP frame of the same step; the topology is stored once."""
    import h5py
    from vtkmodules.vtkCommonExecutionModel import vtkStreamingDemandDrivenPipeline as SDDP

    points, faces = mesh
    n = 6
    times = [0.125 * k + 0.5 for k in range(n)]
    files = write_frame_series(
        tmp_path / "h", _frames(points, n), faces, times, fmt="vtkhdf", rest=points
    )
    assert [f.name for f in files] == ["frame.vtkhdf"]
    assert [p.name for p in (tmp_path / "h").iterdir()] == ["frame.vtkhdf"]
    vtp = write_frame_series(tmp_path / "v", _frames(points, n), faces, times, rest=points)
    reader = _hdf_reader(files[0])
    assert reader.GetNumberOfSteps() == n
    info = reader.GetOutputInformation(0)
    np.testing.assert_array_equal(info.Get(SDDP.TIME_STEPS()), times)
    for k, (t, exp) in enumerate(zip(times, _frames(points, n), strict=True)):
        out, pts, conn, pd = _hdf_step(reader, t)
        np.testing.assert_array_equal(pts, exp)  # float64, vertex order kept
        np.testing.assert_array_equal(conn, faces)
        normals = pd.GetNormals()
        assert normals is not None and normals.GetName() == "Normals"
        np.testing.assert_array_equal(vtk_to_numpy(normals), _point_array(vtp[k], "Normals"))
        np.testing.assert_allclose(
            vtk_to_numpy(pd.GetArray("displacement")), exp - points, rtol=0, atol=1e-9
        )
        field = out.GetFieldData()
        assert field.GetAbstractArray("SPACE").GetValue(0) == "LPS"
        assert field.GetAbstractArray("UNITS").GetValue(0) == "mm"
    with h5py.File(files[0], "r") as f:
        root = f["VTKHDF"]
        assert list(root.attrs["Version"]) == [2, 0] and root.attrs["Type"] == b"PolyData"
        assert root["Polygons/Connectivity"].shape == (faces.size,)  # once, not per step
        assert root["Points"].shape == (n * len(points), 3)
        np.testing.assert_array_equal(root["Steps/CellOffsets"][...], 0)
    # Smaller than the VTP frames, which repeat the topology.
    assert files[0].stat().st_size < sum(p.stat().st_size for p in vtp if p.suffix == ".vtp")


def test_vtkhdf_in_ras_metres_and_per_organ(tmp_path, mesh):
    """Points in the file's unit and space, the displacement in mm along the file's axes, and
    one file per organ of a multi-organ mesh, each with its own vertices and triangles."""
    from medideform.io.units import FileFrame

    points, faces = mesh
    # Two "organs": the sphere twice, the second shifted.
    both = np.vstack([points, points + [100.0, 0, 0]])
    tri = np.vstack([faces, faces + len(points)])
    n, m = len(points), len(faces)
    parts = [("liver", 0, n, 0, m), ("spleen", n, 2 * n, m, 2 * m)]
    frame = FileFrame("m", "RAS")
    files = write_frame_series(
        tmp_path,
        (both * (1 + 0.01 * k) for k in range(3)),
        tri,
        [0, 1, 2],
        fmt="vtkhdf",
        rest=both,
        parts=parts,
        file_frame=frame,
    )
    assert [f.name for f in files] == ["frame_liver.vtkhdf", "frame_spleen.vtkhdf"]
    for f, (_, v0, v1, _, _) in zip(files, parts, strict=True):
        reader = _hdf_reader(f)
        for k in range(3):
            out, pts, conn, pd = _hdf_step(reader, float(k))
            lps = both[v0:v1] * (1 + 0.01 * k)
            np.testing.assert_allclose(pts, frame.from_lps_mm(lps), rtol=1e-12)
            np.testing.assert_array_equal(conn, faces)
            np.testing.assert_allclose(
                vtk_to_numpy(pd.GetArray("displacement")),
                frame.directions_from_lps(lps - both[v0:v1]),
                atol=1e-9,
            )
            assert out.GetFieldData().GetAbstractArray("SPACE").GetValue(0) == "RAS"
            assert out.GetFieldData().GetAbstractArray("UNITS").GetValue(0) == "m"


def test_vtkhdf_replaces_an_old_series_whole_and_leaves_nothing_on_failure(tmp_path, mesh):
    points, faces = mesh
    folder = tmp_path / "out"
    write_frame_series(folder, _frames(points, 3), faces, [0, 1, 2])  # a VTP series
    (folder / "notes.txt").write_text("mine")
    write_frame_series(folder, _frames(points, 2), faces, [0, 1], fmt="vtkhdf")
    assert sorted(p.name for p in folder.iterdir()) == ["frame.vtkhdf", "notes.txt"]
    before = (folder / "frame.vtkhdf").read_bytes()

    def frames():
        yield points
        bad = points.copy()
        bad[0, 0] = np.nan
        yield bad

    with pytest.raises(ExportError, match="non-finite"):
        write_frame_series(folder, frames(), faces, [0, 1], fmt="vtkhdf")
    with pytest.raises(Cancelled):
        write_frame_series(
            folder, _frames(points, 4), faces, range(4), fmt="vtkhdf", progress=lambda d, t: d < 2
        )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]  # no staging folder left
    assert sorted(p.name for p in folder.iterdir()) == ["frame.vtkhdf", "notes.txt"]
    assert (folder / "frame.vtkhdf").read_bytes() == before


def test_series_written_where_there_is_no_pwrite(tmp_path, mesh, monkeypatch):
    """Windows has no os.pwrite: the writers seek and write instead, with the same files."""
    points, faces = mesh
    n = 3
    ref_vtp = write_frame_series(tmp_path / "a", _frames(points, n), faces, [0, 1, 2])
    ref_hdf = write_frame_series(tmp_path / "b", _frames(points, n), faces, [0, 1, 2], fmt="vtkhdf")
    monkeypatch.delattr(os, "pwrite")
    vtp = write_frame_series(tmp_path / "c", _frames(points, n), faces, [0, 1, 2])
    hdf = write_frame_series(tmp_path / "d", _frames(points, n), faces, [0, 1, 2], fmt="vtkhdf")
    for a, b in zip(ref_vtp, vtp, strict=True):
        assert a.read_bytes() == b.read_bytes()
    reader = _hdf_reader(hdf[0])
    for k, exp in enumerate(_frames(points, n)):
        np.testing.assert_array_equal(_hdf_step(reader, float(k))[1], exp)
    assert hdf[0].stat().st_size == ref_hdf[0].stat().st_size


@pytest.mark.parametrize("fmt", ["vtp", "vtkhdf"])
def test_normals_stay_each_frames_own_when_the_caller_reuses_its_array(tmp_path, mesh, fmt):
    """A frame's normals are computed on a helper thread while the next frame is made: a
    caller that yields one array refilled in place (and scribbles on it as soon as it is asked
    for the next) must still get every frame's own normals, read back by VTK's readers."""
    from medideform.core.normals import vertex_normals

    points, faces = mesh
    n = 5
    expected = list(_frames(points, n))

    def reused():
        buf = np.empty_like(points)
        for exp in expected:
            buf[:] = exp
            yield buf
            buf[:] = 1e3  # the writer must hold nothing of this frame that reads it later

    files = write_frame_series(
        tmp_path, reused(), faces, range(n), fmt=fmt, rest=points, progress=lambda d, t: True
    )
    reader = _hdf_reader(files[0]) if fmt == "vtkhdf" else None
    for k, exp in enumerate(expected):
        if reader is None:
            poly = _vtk_read(files[k])
            pd = poly.GetPointData()
            pts = vtk_to_numpy(poly.GetPoints().GetData())
        else:
            _, pts, _, pd = _hdf_step(reader, float(k))
        np.testing.assert_array_equal(pts, exp)
        np.testing.assert_array_equal(vtk_to_numpy(pd.GetNormals()), vertex_normals(exp, faces))
        np.testing.assert_array_equal(vtk_to_numpy(pd.GetArray("displacement")), exp - points)
