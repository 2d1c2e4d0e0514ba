"""Units and patient space: decided on load, LPS millimetres inside, written back tagged.

Every tag is read back by someone else's code: VTK's readers (the STL header, PLY comments,
OBJ comments, field data) or plain byte parsing, never by our own loader alone.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import pyvista as pv
from vtkmodules.util.numpy_support import vtk_to_numpy
from vtkmodules.vtkIOGeometry import vtkOBJReader, vtkSTLReader
from vtkmodules.vtkIOLegacy import vtkPolyDataReader
from vtkmodules.vtkIOMINC import vtkMNIObjectWriter
from vtkmodules.vtkIOPLY import vtkPLYReader
from vtkmodules.vtkIOXML import vtkXMLPolyDataReader

from medideform.core.errors import printable, quote_bytes
from medideform.errors import MeshLoadError
from medideform.io.meshes import WRITE_SUFFIXES, load_mesh, write_mesh
from medideform.io.units import (
    UNIT_CENTIMETRES_BELOW,
    FileFrame,
    find_space,
    find_unit,
    guess_unit,
    resolve_export,
)

sys.path.insert(0, str(Path(__file__).resolve().parent))
import hostile_corpus as corpus  # noqa: E402

MESHES = Path(__file__).resolve().parents[1] / "data" / "meshes"
REAL = sorted(MESHES.glob("*.*[!d]"))  # the three organs (not the .md notes)
LIVER = MESHES / "liver_sofa.vtk"
SYNTHETIC = Path(__file__).resolve().parents[2] / "datasets_synthetic"


def _vtk_points(reader, path: Path) -> np.ndarray:
    reader.SetFileName(str(path))
    reader.Update()
    return vtk_to_numpy(reader.GetOutput().GetPoints().GetData()).astype(np.float64)


def _field_string(poly, name: str) -> str:
    arr = poly.GetFieldData().GetAbstractArray(name)
    return arr.GetValue(0) if arr is not None else ""


def _tags_read_by_vtk(path: Path) -> tuple[str, str]:
    """(space, unit) as another program finds them, through VTK's readers or the bytes."""
    suffix = path.suffix
    if suffix == ".stl":
        r = vtkSTLReader()
        r.SetFileName(str(path))
        r.Update()
        text = r.GetHeader()
    elif suffix == ".ply":
        r = vtkPLYReader()
        r.SetFileName(str(path))
        r.Update()
        c = r.GetComments()
        text = " ".join(c.GetValue(i) for i in range(c.GetNumberOfValues()))
    elif suffix == ".obj":
        r = vtkOBJReader()
        r.SetFileName(str(path))
        r.Update()
        text = r.GetComment()
    elif suffix == ".vtk":
        r = vtkPolyDataReader()
        r.SetFileName(str(path))
        r.ReadAllFieldsOn()
        r.Update()
        assert _field_string(r.GetOutput(), "SPACE") in r.GetHeader()
        text = r.GetHeader()
    else:
        r = vtkXMLPolyDataReader()
        r.SetFileName(str(path))
        r.Update()
        poly = r.GetOutput()
        text = f"SPACE={_field_string(poly, 'SPACE')} UNITS={_field_string(poly, 'UNITS')}"
    return find_space(text), find_unit(text)


@pytest.fixture(scope="module")
def kidney():
    return load_mesh(SYNTHETIC / "kidney.vtp")


def test_the_guess_follows_organ_sizes() -> None:
    # An organ is 20-600 mm across: 0.3 is only plausible in metres, 9.2 only in centimetres.
    assert guess_unit(0.3)[0] == "m" and guess_unit(0.65)[0] == "m"
    assert guess_unit(9.2)[0] == "cm" and guess_unit(29.3)[0] == "cm"
    assert guess_unit(106.0)[0] == "mm" and guess_unit(492.0)[0] == "mm"


def test_the_real_meshes_are_guessed_millimetres() -> None:
    # liver 293 mm across holding 1477 mL, colon 492 mm / 842 mL, atrium 106 mm: all plausible
    # in mm only (in cm the liver would be 2.9 m across and hold 1.5 m^3).
    for path in REAL:
        m = load_mesh(path)
        assert (m.report.unit, m.report.unit_source, m.report.space) == ("mm", "guess", "LPS"), (
            path.name
        )
        assert m.frame.is_internal


@pytest.mark.parametrize("path", REAL, ids=[p.name for p in REAL])
def test_the_same_real_organ_in_cm_and_m_loads_as_the_same_mm(tmp_path: Path, path: Path) -> None:
    ref = load_mesh(path)
    for unit, scale in (("cm", 0.1), ("m", 0.001)):
        # Written by pyvista, untagged: the loader must guess the unit from the size alone.
        mesh = pv.PolyData(
            ref.points * scale, faces=np.column_stack([np.full(len(ref.faces), 3), ref.faces])
        )
        out = tmp_path / f"{path.stem}_{unit}.vtp"
        mesh.save(str(out))
        m = load_mesh(out)
        assert m.report.unit_source == "guess"
        if ref.report.diagonal * scale >= UNIT_CENTIMETRES_BELOW:
            # The colon in cm is 49 across, as plausible as a 49 mm organ (a thyroid, a
            # prostate): the size cannot tell, the guess says mm and --unit must say cm.
            assert (path.name, unit, m.report.unit) == ("colon_GCA_100k.vtk", "cm", "mm")
            m = load_mesh(out, unit="cm")
        else:
            assert m.report.unit == unit
            assert m.report.notice(out.name).startswith(f"{out.name}: unit guessed as {unit}")
        np.testing.assert_allclose(m.points, ref.points, rtol=1e-12, atol=1e-9)
        if ref.report.volume is not None:
            assert m.report.volume == pytest.approx(ref.report.volume, rel=1e-12)
        if path.name.startswith("colon"):
            continue  # the largest: its override is checked on the others
        # --unit overrides the guess.
        forced = load_mesh(out, unit="mm")
        assert forced.report.unit_source == "option"
        np.testing.assert_allclose(forced.points, ref.points * scale, rtol=1e-12)


def test_a_ras_tagged_mirror_loads_as_the_same_lps_mesh(tmp_path: Path, kidney) -> None:
    ref = kidney
    mirrored = ref.points * [-1.0, -1.0, 1.0]
    poly = pv.PolyData(mirrored, faces=np.column_stack([np.full(len(ref.faces), 3), ref.faces]))
    # Tagged as 3D Slicer tags a VTP: a "SPACE" string array in the field data.
    poly.field_data["SPACE"] = np.array(["RAS"])
    out = tmp_path / "kidney_ras.vtp"
    poly.save(str(out))
    m = load_mesh(out)
    assert (m.report.space, m.report.space_source, m.report.unit_source) == (
        "RAS",
        "file tag",
        "Slicer tag",
    )
    assert np.array_equal(m.points, ref.points)  # negation is exact
    assert m.report.volume == ref.report.volume  # a rotation: winding and volume unchanged
    assert not m.report.flipped


@pytest.mark.parametrize("suffix", WRITE_SUFFIXES)
@pytest.mark.parametrize(("unit", "space"), [("mm", "LPS"), ("cm", "RAS"), ("m", "LPS")])
def test_every_format_is_written_in_its_frame_and_tagged(
    tmp_path: Path, kidney, suffix: str, unit: str, space: str
) -> None:
    ref = kidney
    out = tmp_path / f"kidney{suffix}"
    write_mesh(out, ref.points, ref.faces, frame=FileFrame(unit, space))
    assert _tags_read_by_vtk(out) == (space, unit)
    reader = {
        ".stl": vtkSTLReader,
        ".ply": vtkPLYReader,
        ".obj": vtkOBJReader,
        ".vtp": vtkXMLPolyDataReader,
        ".vtk": vtkPolyDataReader,
    }[suffix]()
    raw = _vtk_points(reader, out)
    # What VTK reads is the mesh in the file's frame: mirrored in x and y for RAS, scaled.
    expected = (
        ref.points * ([-1, -1, 1] if space == "RAS" else 1) / {"mm": 1, "cm": 10, "m": 1000}[unit]
    )
    scale = np.abs(expected).max()
    for fn in (np.min, np.max, np.mean):
        np.testing.assert_allclose(fn(raw, axis=0), fn(expected, axis=0), rtol=0, atol=2e-6 * scale)
    # And our loader reads its own tags back: the same LPS mm mesh.
    back = load_mesh(out)
    assert (back.report.unit, back.report.space) == (unit, space)
    assert back.report.volume == pytest.approx(ref.report.volume, rel=1e-5)
    if suffix == ".stl":  # float32 corners, welded again in the order the triangles list them
        np.testing.assert_allclose(back.report.bounds, ref.report.bounds, atol=1e-4)
    else:
        np.testing.assert_allclose(back.points, ref.points, rtol=1e-12, atol=1e-10)


def test_slicer_header_tags_are_read_from_every_format_slicer_writes(tmp_path: Path) -> None:
    p, f = corpus.TETRA_POINTS * 10, corpus.TETRA_FACES
    files = {
        "a.stl": corpus.binary_stl(p, f, header=b"3D Slicer output. SPACE=RAS"),
        "b.ply": corpus.binary_ply(p, f).replace(
            b"format binary_little_endian 1.0\n",
            b"format binary_little_endian 1.0\ncomment SPACE=RAS\n",
        ),
        "c.obj": b"# 3D Slicer output. SPACE=RAS\n" + corpus.obj_text(p, f),
        # The title, the second line of a legacy VTK file.
        "d.vtk": corpus.vtk_ascii(p, f).replace(
            b"\ncorpus\n", b"\n3D Slicer output. SPACE=RAS\n", 1
        ),
    }
    for name, data in files.items():
        path = tmp_path / name
        path.write_bytes(data)
        m = load_mesh(path)
        assert (m.report.space, m.report.unit) == ("RAS", "mm"), name
        np.testing.assert_allclose(
            np.sort(m.points, axis=0), np.sort(p * [-1, -1, 1], axis=0), err_msg=name
        )


def _mni_sphere(path: Path, binary: bool) -> pv.PolyData:
    sphere = pv.Sphere(radius=40.0, theta_resolution=20, phi_resolution=20).triangulate()
    w = vtkMNIObjectWriter()
    w.SetFileName(str(path))
    w.SetInputData(sphere)
    if binary:
        w.SetFileTypeToBinary()
    assert w.Write() == 1
    return sphere


@pytest.mark.parametrize("binary", [False, True], ids=["ascii", "binary"])
def test_an_mni_obj_surface_loads(tmp_path: Path, binary: bool) -> None:
    path = tmp_path / "surface.obj"
    sphere = _mni_sphere(path, binary)
    m = load_mesh(path)
    assert m.report.source_format == "MNI OBJ surface"
    assert m.report.vertices == sphere.n_points and m.report.closed
    assert m.report.volume == pytest.approx(sphere.volume, rel=1e-6)


def test_a_truncated_mni_obj_is_one_line(tmp_path: Path) -> None:
    path = tmp_path / "cut.obj"
    _mni_sphere(path, False)
    path.write_bytes(path.read_bytes()[:300])
    with pytest.raises(MeshLoadError) as info:
        load_mesh(path)
    assert "cut.obj" in str(info.value) and str(info.value).isprintable()


def test_binary_junk_in_a_broken_vtk_is_escaped_and_cut_short(tmp_path: Path) -> None:
    data = LIVER.read_bytes()
    # A POINTS count one short: the parser meets binary coordinates where a keyword should be.
    bad = tmp_path / "bad_count.vtk"
    bad.write_bytes(data.replace(b"POINTS 5008 float", b"POINTS 5000 float"))
    # A keyword overwritten with control bytes and a terminal escape sequence.
    i = data.find(b"POLYGONS")
    evil = tmp_path / "evil.vtk"
    evil.write_bytes(data[:i] + b"\x8f\x01\x1b[31mPOLY\x07" + data[i + 8 :])
    for path in (bad, evil):
        with pytest.raises(MeshLoadError) as info:
            load_mesh(path)
        message = str(info.value)
        assert message.isascii() and message.isprintable(), message
        assert "\x1b" not in message and len(message) < 300
    assert "'\\x8f\\x01\\x1b[31mPOLY\\x07'" in message


def test_printable_and_quote_bytes() -> None:
    assert printable("a\x1b[31m\nb\udc8f") == "a\\x1b[31m b\\udc8f"
    assert printable("é ü 肝臓") == "é ü 肝臓"  # printable text (file names) stays
    assert len(printable("x" * 5000)) == 600
    q = quote_bytes(bytes(range(256)))
    assert q.isascii() and q.isprintable() and q.endswith("...'") and len(q) < 50
    # Every message of the project's errors goes through it.
    assert str(MeshLoadError("bad \x00 byte\n")) == "bad \\x00 byte"


def test_resolve_export_keeps_the_input_unless_told() -> None:
    src = FileFrame("cm", "RAS")
    assert resolve_export(src) == src
    assert resolve_export(src, "m") == FileFrame("m", "RAS")
    assert resolve_export(src, None, "lps") == FileFrame("cm", "LPS")
    with pytest.raises(ValueError):
        resolve_export(src, "inch")
    with pytest.raises(MeshLoadError, match="--unit"):
        load_mesh(LIVER, unit="furlong")
