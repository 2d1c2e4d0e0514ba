"""Generate the hostile (and the valid-but-odd) mesh corpus into a directory at test time.

Nothing here is committed as binary: every file is built from a few bytes of Python. Each
``Case`` says what the loader must answer: ``error`` lists substrings of the one-line message,
``ok`` lists attributes the report must have. The issue's closing note lists these cases.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

TETRA_POINTS = np.array([[0, 0, 0], [10, 0, 0], [0, 10, 0], [0, 0, 10]], np.float64)
# Outward winding for the tetra above (checked by the positive volume in the tests).
TETRA_FACES = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]], np.int64)
TETRA_VOLUME = 1000.0 / 6.0

CUBE_POINTS = (
    np.array(
        [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]],
        np.float64,
    )
    * 20.0
)
CUBE_QUADS = np.array(
    [[0, 3, 2, 1], [4, 5, 6, 7], [0, 1, 5, 4], [1, 2, 6, 5], [2, 3, 7, 6], [3, 0, 4, 7]], np.int64
)


@dataclass
class Case:
    """One corpus file and what loading it must give."""

    name: str  # file name inside the corpus directory (may contain a sub-directory)
    make: Callable[[Path], None]
    error: tuple[str, ...] = ()  # substrings of the expected message; empty = must load
    ok: dict = field(default_factory=dict)  # report attributes the loaded mesh must have
    what: str = ""  # the hostile idea, for the closing note


# ------------------------------------------------------------------------------ builders


def binary_stl(points: np.ndarray, faces: np.ndarray, header: bytes = b"corpus") -> bytes:
    out = [header.ljust(80, b" ")[:80], struct.pack("<I", len(faces))]
    for f in faces:
        out.append(struct.pack("<3f", 0, 0, 0))
        for v in points[f]:
            out.append(struct.pack("<3f", *v))
        out.append(b"\0\0")
    return b"".join(out)


def ascii_stl(points: np.ndarray, faces: np.ndarray, header: str = "corpus") -> bytes:
    lines = [f"solid {header}"]
    for f in faces:
        lines += ["facet normal 0 0 0", " outer loop"]
        lines += [f"  vertex {x!r} {y!r} {z!r}" for x, y, z in points[f].tolist()]
        lines += [" endloop", "endfacet"]
    lines.append(f"endsolid {header}")
    return ("\n".join(lines) + "\n").encode()


def ascii_ply(points, faces, *, vertex_count=None, extra_header: str = "") -> bytes:
    n = len(points) if vertex_count is None else vertex_count
    head = (
        f"ply\nformat ascii 1.0\n{extra_header}element vertex {n}\nproperty float x\nproperty "
        "float y\n"
        f"property float z\nelement face {len(faces)}\nproperty list uchar int "
        "vertex_indices\nend_header\n"
    )
    body = "".join(" ".join(str(c) for c in p) + "\n" for p in points)
    body += "".join(f"{len(f)} " + " ".join(str(int(i)) for i in f) + "\n" for f in faces)
    return (head + body).encode()


def binary_ply(
    points, faces, *, order="<", vertex_count=None, count_type="uchar", fmtc="B"
) -> bytes:
    n = len(points) if vertex_count is None else vertex_count
    bo = "binary_little_endian" if order == "<" else "binary_big_endian"
    head = (
        f"ply\nformat {bo} 1.0\nelement vertex {n}\nproperty float x\nproperty float y\nproperty "
        "float z\n"
        f"element face {len(faces)}\nproperty list {count_type} int vertex_indices\nend_header\n"
    ).encode()
    body = b"".join(struct.pack(order + "3f", *p) for p in points)
    body += b"".join(
        struct.pack(order + fmtc + f"{len(f)}i", len(f), *[int(i) for i in f]) for f in faces
    )
    return head + body


def obj_text(points, faces, extra: str = "") -> bytes:
    lines = [f"v {x!r} {y!r} {z!r}" for x, y, z in np.asarray(points, float).tolist()]
    lines += ["f " + " ".join(str(int(i) + 1) for i in f) for f in faces]
    return ("\n".join(lines) + "\n" + extra).encode()


def off_text(points, faces, head="OFF") -> bytes:
    lines = [head, f"{len(points)} {len(faces)} 0"]
    lines += [" ".join(repr(c) for c in p) for p in np.asarray(points, float).tolist()]
    lines += [f"{len(f)} " + " ".join(str(int(i)) for i in f) for f in faces]
    return ("\n".join(lines) + "\n").encode()


def vtk_ascii(
    points, faces, *, dataset="POLYDATA", cells_keyword="POLYGONS", version="3.0"
) -> bytes:
    lines = [
        f"# vtk DataFile Version {version}",
        "corpus",
        "ASCII",
        f"DATASET {dataset}",
        f"POINTS {len(points)} float",
    ]
    lines += [" ".join(repr(c) for c in p) for p in np.asarray(points, float).tolist()]
    size = sum(len(f) + 1 for f in faces)
    lines.append(f"{cells_keyword} {len(faces)} {size}")
    lines += [f"{len(f)} " + " ".join(str(int(i)) for i in f) for f in faces]
    return ("\n".join(lines) + "\n").encode()


def write(data: bytes) -> Callable[[Path], None]:
    def make(path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)

    return make


def with_vtk(build: Callable[[Path], None]) -> Callable[[Path], None]:
    """Files made with VTK's own writers (imported lazily, only when the corpus is built)."""

    def make(path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        build(path)

    return make


def _pd_tetra():
    import pyvista as pv

    cells = np.column_stack([np.full(4, 3), TETRA_FACES]).ravel()
    return pv.PolyData(TETRA_POINTS.copy(), faces=cells)


def _vtp_ascii_bytes(tmp: Path) -> bytes:
    from vtkmodules.vtkIOXML import vtkXMLPolyDataWriter

    w = vtkXMLPolyDataWriter()
    w.SetInputData(_pd_tetra())
    w.SetDataModeToAscii()
    w.SetFileName(str(tmp))
    w.Write()
    data = tmp.read_bytes()
    tmp.unlink()
    return data


def _vtp_oob(path: Path) -> None:
    # Rewrite the ASCII connectivity so one face points at vertex 99 of 4.
    text = _vtp_ascii_bytes(path.with_suffix(".tmp.vtp")).decode()
    start = text.rindex('Name="connectivity"')  # the Polys block comes last
    body_start = text.index(">", start) + 1
    body_end = text.index("</DataArray>", body_start)
    values = text[body_start:body_end].split()
    values[-1] = "99"
    path.write_text(text[:body_start] + "\n" + " ".join(values) + "\n" + text[body_end:])


def _vtp_truncated(path: Path) -> None:
    _pd_tetra().save(str(path.with_suffix(".tmp.vtp")), binary=True)
    data = path.with_suffix(".tmp.vtp").read_bytes()
    path.with_suffix(".tmp.vtp").unlink()
    path.write_bytes(data[: len(data) // 2])


def _vtu_tetra(path: Path) -> None:
    import pyvista as pv

    grid = pv.UnstructuredGrid(
        np.array([4, 0, 1, 2, 3]), np.array([pv.CellType.TETRA]), TETRA_POINTS.copy()
    )
    grid.save(str(path))


def _vtk51(path: Path) -> None:
    from vtkmodules.vtkIOLegacy import vtkPolyDataWriter

    w = vtkPolyDataWriter()
    w.SetInputData(_pd_tetra())
    w.SetFileName(str(path))
    w.SetFileVersion(51)
    w.SetFileTypeToASCII()
    w.Write()


def _vtk51_binary(path: Path) -> None:
    from vtkmodules.vtkIOLegacy import vtkPolyDataWriter

    w = vtkPolyDataWriter()
    w.SetInputData(_pd_tetra())
    w.SetFileName(str(path))
    w.SetFileVersion(51)
    w.SetFileTypeToBinary()
    w.Write()


def _vtp_slicer_ras(path: Path) -> None:
    # How 3D Slicer tags a VTP: a "SPACE" string array in the field data.
    from vtkmodules.vtkCommonCore import vtkStringArray

    pd = _pd_tetra()
    tag = vtkStringArray()
    tag.SetName("SPACE")
    tag.InsertNextValue("RAS")
    pd.GetFieldData().AddArray(tag)
    pd.save(str(path), binary=True)


def _directory(path: Path) -> None:
    path.mkdir(parents=True, exist_ok=True)


def _nothing(path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)


def grid_sheet(n: int = 6) -> tuple[np.ndarray, np.ndarray]:
    """A flat n x n vertex sheet in the z = 0 plane, 40 mm wide."""
    xs, ys = np.meshgrid(np.linspace(0, 40, n), np.linspace(0, 40, n), indexing="ij")
    pts = np.column_stack([xs.ravel(), ys.ravel(), np.zeros(n * n)])
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = (
        idx[:-1, :-1].ravel(),
        idx[1:, :-1].ravel(),
        idx[1:, 1:].ravel(),
        idx[:-1, 1:].ravel(),
    )
    faces = np.concatenate([np.column_stack([a, b, c]), np.column_stack([a, c, d])])
    return pts, faces


# ------------------------------------------------------------------------------ the corpus

_P, _F = TETRA_POINTS, TETRA_FACES
_INWARD = _F[:, [0, 2, 1]]
_STL_OK = binary_stl(_P, _F)
_PLY_1E8 = (
    b"ply\nformat binary_little_endian 1.0\nelement vertex 100000000\nproperty float x\n"
    b"property float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\n"
    b"end_header\n" + struct.pack("<9f", *range(9)) + struct.pack("<B3i", 3, 0, 1, 2)
)
_VTP_1E9 = (
    b'<?xml version="1.0"?>\n<VTKFile type="PolyData" version="1.0" byte_order="LittleEndian">\n'
    b'<PolyData><Piece NumberOfPoints="1000000000" NumberOfPolys="1">\n<Points>\n'
    b'<DataArray type="Float32" NumberOfComponents="3" format="ascii">0 0 0</DataArray>\n'
    b"</Points>\n</Piece></PolyData></VTKFile>\n"
)
_TETRA_OK = {"vertices": 4, "faces": 4, "closed": True, "holes": 0}
_SHEET_P, _SHEET_F = grid_sheet()

CASES: list[Case] = [
    # --- empty and near-empty
    Case("empty.stl", write(b""), ("empty.stl is empty (0 bytes)",), what="zero-byte file"),
    Case("blank.obj", write(b" \n\t\n  \r\n"), ("only whitespace",), what="whitespace only"),
    Case("blank.ply", write(b"\n" * 300), ("only whitespace",), what="newlines only"),
    # --- STL
    Case(
        "truncated.stl",
        write(_STL_OK[:150]),
        ("truncated", "declares 4 triangles"),
        what="binary STL cut short",
    ),
    Case(
        "tiny.stl",
        write(b"\x01\x02" * 20),
        ("too short for a binary STL",),
        what="40 bytes of junk as .stl",
    ),
    Case(
        "stl_count_lie.stl",
        write(b"x" * 80 + struct.pack("<I", 10**9) + _STL_OK[84:200]),
        ("declares 1,000,000,000 triangles",),
        what="binary STL claiming 1e9 triangles",
    ),
    Case(
        "solid_no_newline.stl",
        write(b"solid " + b"x" * 94),
        ("holds no 'facet",),
        what="100-byte 'solid' with no newline (pymeshlab hangs on it)",
    ),
    Case(
        "ascii_cut.stl",
        write(ascii_stl(_P, _F)[:300]),
        ("not a whole number of triangles",),
        what="ASCII STL cut mid-facet",
    ),
    Case(
        "ascii_nan.stl",
        write(ascii_stl(_P, _F).replace(b"10.0", b"nan", 1)),
        ("NaN or infinite",),
        what="ASCII STL with a NaN coordinate",
    ),
    Case(
        "ascii_junk_number.stl",
        write(ascii_stl(_P, _F).replace(b"10.0", b"1O.0", 1)),
        ("malformed number",),
        what="ASCII STL with a letter in a number",
    ),
    Case(
        "binary_inf.stl",
        write(binary_stl(np.where(_P == 10, np.inf, _P), _F)),
        ("NaN or infinite",),
        what="binary STL with infinite coordinates",
    ),
    # --- PLY
    Case(
        "ply_claims_1e8.ply",
        write(_PLY_1E8),
        ("declares 100,000,000 vertices",),
        what="226-byte binary PLY claiming 1e8 vertices (VTK segfaults)",
    ),
    Case(
        "ply_ascii_claims_1e6.ply",
        write(ascii_ply(_P[:3], _F[:1], vertex_count=1_000_000)),
        ("declares 1,000,000 vertices",),
        what="ASCII PLY claiming 1e6 vertices, holding 3",
    ),
    Case(
        "ply_index_999.ply",
        write(binary_ply(_P, np.array([[0, 1, 999]]))),
        ("faces reference vertex 999 but the file has 4 vertices",),
        what="PLY face index out of range (VTK segfaults)",
    ),
    Case(
        "ply_negative_index.ply",
        write(ascii_ply(_P, np.array([[0, 1, -5]]))),
        ("negative vertex index (-5)",),
        what="PLY negative face index",
    ),
    Case(
        "ply_negative_list.ply",
        write(
            binary_ply(_P, np.array([[0, 1, 2]]), count_type="char", fmtc="b").replace(
                struct.pack("<b3i", 3, 0, 1, 2), struct.pack("<b3i", -3, 0, 1, 2)
            )
        ),
        ("negative list length (-3)",),
        what="PLY negative list length (VTK segfaults)",
    ),
    Case(
        "ply_truncated.ply",
        write(binary_ply(_P, _F)[:-20]),
        ("truncated",),
        what="binary PLY cut inside the faces",
    ),
    Case(
        "ply_no_end_header.ply",
        write(b"ply\nformat ascii 1.0\nelement vertex 3\n"),
        ("without 'end_header'",),
        what="PLY header never ends",
    ),
    Case(
        "ply_bad_format.ply",
        write(ascii_ply(_P, _F).replace(b"format ascii", b"format binary_middle_endian")),
        ("unknown PLY format",),
        what="PLY with an unknown format",
    ),
    Case(
        "ply_bad_type.ply",
        write(ascii_ply(_P, _F).replace(b"property float x", b"property float128 x")),
        ("malformed PLY header line",),
        what="PLY property of an unknown type",
    ),
    Case(
        "ply_points_only.ply",
        write(
            b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float "
            b"y\nproperty float z\n"
            b"end_header\n0 0 0\n1 0 0\n0 1 0\n"
        ),
        ("no polygons",),
        what="PLY point cloud, no faces",
    ),
    Case(
        "ply_nan.ply",
        write(binary_ply(np.where(_P == 10, np.nan, _P), _F)),
        ("NaN or infinite",),
        what="binary PLY with NaN coordinates",
    ),
    Case(
        "ply_no_xyz.ply",
        write(ascii_ply(_P, _F).replace(b"property float x", b"property float u")),
        ("no x, y, z",),
        what="PLY vertices without x",
    ),
    Case(
        "ply_vertex_list.ply",
        write(
            ascii_ply(_P, _F).replace(
                b"property float z\n", b"property float z\nproperty list uchar int n\n", 1
            )
        ),
        ("list properties are not supported",),
        what="PLY vertices carrying a list property",
    ),
    # --- OBJ
    Case(
        "obj_index_999.obj",
        write(b"v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 999\n"),
        ("faces reference vertex 999 but the file has 4 vertices",),
        what="OBJ face index out of range",
    ),
    Case(
        "obj_index_zero.obj",
        write(b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n"),
        ("index 0",),
        what="OBJ face index 0",
    ),
    Case(
        "obj_bad_relative.obj",
        write(b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf -1 -2 -9\n"),
        ("relative index -9",),
        what="OBJ negative index reaching before the first vertex",
    ),
    Case(
        "obj_lines_only.obj",
        write(b"v 0 0 0\nv 1 0 0\nv 0 1 0\nl 1 2\nl 2 3\n"),
        ("only lines or points",),
        what="OBJ with lines only",
    ),
    Case("obj_single_vertex.obj", write(b"v 1 2 3\n"), ("no polygons",), what="a single vertex"),
    Case(
        "obj_junk_number.obj",
        write(b"v 0 0 0\nv 1 0 zero\nv 0 1 0\nf 1 2 3\n"),
        ("malformed number",),
        what="OBJ with a word as a coordinate",
    ),
    Case(
        "obj_binary.obj",
        write(bytes(range(256)) * 4),
        ("contains binary data",),
        what="binary junk as .obj",
    ),
    Case(
        "obj_1e30.obj",
        write(obj_text(_P * 1e29, _F)),
        ("coordinates up to 1e+30",),
        what="1e30 coordinates (rejected: no organ is that large in any unit)",
    ),
    Case(
        "obj_degenerate.obj",
        write(b"v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\nf 1 1 2\n"),
        ("every face is degenerate",),
        what="only zero-area faces",
    ),
    Case(
        "obj_two_vertex_face.obj",
        write(b"v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2\n"),
        ("at least three vertices",),
        what="OBJ face with two vertices",
    ),
    # --- OFF
    Case(
        "off_count_lie.off",
        write(off_text(_P, _F).replace(b"4 4 0", b"1000 4 0")),
        ("declares 1,000 vertices",),
        what="OFF claiming 1000 vertices, holding 4",
    ),
    Case(
        "off_bad_counts.off",
        write(b"OFF\nabc def\n0 0 0\n"),
        ("malformed OFF counts line",),
        what="OFF counts not numbers",
    ),
    Case(
        "off_index_7.off",
        write(off_text(_P, np.array([[0, 1, 7]]))),
        ("faces reference vertex 7 but the file has 4 vertices",),
        what="OFF face index out of range",
    ),
    Case(
        "off_face_short.off",
        write(off_text(_P, _F).replace(b"3 1 2 3", b"3 1 2")),
        ("fewer vertices than its count",),
        what="OFF face shorter than its count",
    ),
    # --- legacy VTK
    Case(
        "vtk_truncated.vtk",
        write(vtk_ascii(_P, _F)[:100]),
        ("declares 12 point values but the file ends",),
        what="legacy ASCII VTK cut inside the points",
    ),
    Case(
        "vtk_cut_cells.vtk",
        write(vtk_ascii(_P, _F)[:-10]),
        ("declares 16 POLYGONS cell values",),
        what="legacy ASCII VTK cut inside the polygons",
    ),
    Case(
        "vtk_binary_lie.vtk",
        write(
            b"# vtk DataFile Version 3.0\nx\nBINARY\nDATASET POLYDATA\nPOINTS 100000000 float\n"
            + b"\0" * 200
        ),
        ("declares 300,000,000 point values",),
        what="binary legacy VTK claiming 1e8 points in 200 bytes",
    ),
    Case(
        "vtk_bad_encoding.vtk",
        write(vtk_ascii(_P, _F).replace(b"ASCII", b"EBCDIC")),
        ("must be ASCII or BINARY",),
        what="legacy VTK with an unknown encoding",
    ),
    Case(
        "vtk_index_99.vtk",
        write(vtk_ascii(_P, np.array([[0, 1, 99]]))),
        ("faces reference vertex 99 but the file has 4 vertices",),
        what="legacy VTK polygon index out of range",
    ),
    Case(
        "vtk_negative_cell.vtk",
        write(vtk_ascii(_P, _F).replace(b"\n3 1 2 3", b"\n-3 1 2 3")),
        ("negative vertex count",),
        what="legacy VTK cell with a negative size",
    ),
    Case(
        "vtk_negative_count.vtk",
        write(vtk_ascii(_P, _F).replace(b"POLYGONS 4 16", b"POLYGONS -4 16")),
        ("invalid count",),
        what="legacy VTK with a negative cell count",
    ),
    Case(
        "vtk_volume.vtk",
        write(
            b"# vtk DataFile Version 3.0\nx\nASCII\nDATASET STRUCTURED_POINTS\nDIMENSIONS 2 2 2\n"
        ),
        ("volume image",),
        what="legacy VTK image volume",
    ),
    Case(
        "vtk_lines_only.vtk",
        write(vtk_ascii(_P, np.array([[0, 1], [1, 2]]), cells_keyword="LINES")),
        ("only lines or points",),
        what="legacy VTK with lines only",
    ),
    Case(
        "vtk_nan.vtk",
        write(vtk_ascii(_P, _F).replace(b"10.0", b"nan", 1)),
        ("NaN or infinite",),
        what="legacy VTK with a NaN coordinate",
    ),
    Case(
        "vtk_ug_index_9.vtk",
        write(
            b"# vtk DataFile Version 3.0\nx\nASCII\nDATASET UNSTRUCTURED_GRID\nPOINTS 4 float\n"
            b"0 0 0 1 0 0 0 1 0 0 0 1\nCELLS 1 5\n4 0 1 2 9\nCELL_TYPES 1\n10\n"
        ),
        ("reference vertex 9",),
        what="legacy unstructured grid index out of range (VTK, sandboxed)",
    ),
    # --- XML VTK
    Case(
        "vtp_claims_1e9.vtp",
        write(_VTP_1E9),
        ("declares 1,000,000,000 points",),
        what="VTP claiming 1e9 points (VTK aborts)",
    ),
    Case(
        "vtp_truncated.vtp",
        with_vtk(_vtp_truncated),
        ("vtp_truncated.vtp",),
        what="binary VTP cut in half (VTK, sandboxed)",
    ),
    Case(
        "vtp_not_xml.vtp",
        write(b"hello, this is not XML at all\n"),
        ("no <VTKFile> element",),
        what="text that is not XML as .vtp",
    ),
    Case(
        "vtp_broken_xml.vtp",
        write(b'<VTKFile type="PolyData"><PolyData><Piece NumberOfPoints="4"'),
        ("vtp_broken_xml.vtp",),
        what="XML cut inside a tag (VTK, sandboxed)",
    ),
    Case(
        "vtp_image.vtp",
        write(b'<?xml version="1.0"?><VTKFile type="ImageData"></VTKFile>'),
        ("ImageData data, not a surface",),
        what="VTK XML image data as .vtp",
    ),
    Case(
        "vtp_index_99.vtp",
        with_vtk(_vtp_oob),
        ("faces reference vertex 99 but the file has 4 vertices",),
        what="VTP connectivity out of range (read by VTK, caught before any filter)",
    ),
    # --- disguised and wrong things
    Case(
        "image.stl",
        write(b"\x89PNG\r\n\x1a\n" + b"\0" * 100),
        ("image.stl is a PNG image, not a mesh",),
        what="PNG disguised as .stl",
    ),
    Case(
        "packed.ply",
        write(zlib.compress(ascii_ply(_P, _F))),
        ("zlib-compressed",),
        what="zlib stream as .ply",
    ),
    Case(
        "packed.obj",
        write(b"\x1f\x8b\x08\x00" + zlib.compress(obj_text(_P, _F))),
        ("gzip-compressed",),
        what="gzip data as .obj",
    ),
    Case("folder.stl", _directory, ("is a directory",), what="a directory named .stl"),
    Case("missing.stl", _nothing, ("no such file",), what="a path that does not exist"),
    Case(
        "notes.txt",
        write(b"just some notes\n"),
        ("not a recognised mesh",),
        what="unknown extension",
    ),
    # --- valid but odd: these must load
    Case("TETRA.STL", write(_STL_OK), ok=_TETRA_OK, what="upper-case extension"),
    Case(
        "Leber Prüfung ü 肝臓/mesh with spaces.obj",
        write(obj_text(_P, _F)),
        ok=_TETRA_OK,
        what="unicode directory and spaces in the path",
    ),
    Case(
        "relative.obj",
        write(
            b"v 0 0 0\nv 10 0 0\nv 0 10 0\nv 0 0 10\nf -4 -2 -3\nf -4 -3 -1\nf -4 -1 -2\nf -3 -2 "
            b"-1\n"
        ),
        ok=_TETRA_OK,
        what="legal negative (relative) OBJ indices",
    ),
    Case(
        "obj_vt_vn.obj",
        write(
            b"v 0 0 0\nv 10 0 0\nv 0 10 0\nv 0 0 10\nvt 0 0\nvn 0 0 1\n"
            b"f 1/1/1 3/1/1 2/1/1\nf 1//1 2//1 4//1\nf 1/1 4/1 3/1\nf 2 3 4\n"
        ),
        ok=_TETRA_OK,
        what="OBJ faces with v/vt/vn",
    ),
    Case(
        "flat_sheet.obj",
        write(obj_text(_SHEET_P, _SHEET_F)),
        ok={
            "vertices": 36,
            "faces": 50,
            "closed": False,
            "holes": 1,
            "volume": None,
            "flipped": False,
        },
        what="a flat open sheet (valid open surface)",
    ),
    Case(
        "unwelded.stl",
        write(_STL_OK),
        ok=dict(_TETRA_OK, welded=8),
        what="STL soup (12 corners, 4 vertices)",
    ),
    Case(
        "inward.ply",
        write(binary_ply(_P, _INWARD)),
        ok=dict(_TETRA_OK, flipped=True),
        what="closed mesh with inward normals",
    ),
    Case(
        "big_endian.ply",
        write(binary_ply(_P, _F, order=">")),
        ok=_TETRA_OK,
        what="big-endian binary PLY",
    ),
    Case(
        "mixed_polys.ply",
        write(
            ascii_ply(
                CUBE_POINTS,
                [list(CUBE_QUADS[0][:3]), list(CUBE_QUADS[0][[0, 2, 3]])]
                + [list(q) for q in CUBE_QUADS[1:]],
            )
        ),
        ok={"vertices": 8, "faces": 12, "closed": True},
        what="ASCII PLY mixing triangles and quads",
    ),
    Case(
        "cube_quads.obj",
        write(obj_text(CUBE_POINTS, CUBE_QUADS)),
        ok={"vertices": 8, "faces": 12, "closed": True},
        what="OBJ quads (triangulated)",
    ),
    Case(
        "cube.off",
        write(b"# a comment\n" + off_text(CUBE_POINTS, CUBE_QUADS)),
        ok={"vertices": 8, "faces": 12},
        what="OFF with a comment line and quads",
    ),
    Case(
        "colour.off",
        write(off_text(np.column_stack([_P, np.ones((4, 4))]), _F, head="COFF")),
        ok=_TETRA_OK,
        what="COFF with per-vertex colours",
    ),
    Case(
        "slicer.stl",
        write(ascii_stl(_P, _F, header="3D Slicer output. SPACE=RAS")),
        ok=dict(_TETRA_OK, space="RAS", unit_guess="mm"),
        what="Slicer ASCII STL tagged SPACE=RAS",
    ),
    Case(
        "metres.stl",
        write(binary_stl(_P / 100.0, _F)),
        ok=dict(_TETRA_OK, unit_guess="m"),
        what="a mesh in metres",
    ),
    Case(
        "duplicates.obj",
        write(obj_text(_P, np.concatenate([_F, _F[:1], _F[:1, [0, 2, 1]], [[0, 0, 1]]]))),
        ok=dict(_TETRA_OK, dropped_faces=3),
        what="duplicate, reversed-duplicate and degenerate faces",
    ),
    Case(
        "ply_as.stl",
        write(binary_ply(_P, _F)),
        ok=_TETRA_OK,
        what="a PLY file named .stl (read by content)",
    ),
    Case(
        "stl_as.obj", write(_STL_OK), ok=_TETRA_OK, what="a binary STL named .obj (read by content)"
    ),
    Case(
        "legacy51.vtk",
        with_vtk(_vtk51),
        ok=_TETRA_OK,
        what="legacy VTK 5.1 ASCII (OFFSETS/CONNECTIVITY)",
    ),
    Case("legacy51_bin.vtk", with_vtk(_vtk51_binary), ok=_TETRA_OK, what="legacy VTK 5.1 binary"),
    Case(
        "strips.vtk",
        write(vtk_ascii(CUBE_POINTS, [[0, 1, 3, 2]], cells_keyword="TRIANGLE_STRIPS")),
        ok={"vertices": 4, "faces": 2, "holes": 1},
        what="legacy VTK triangle strips",
    ),
    Case(
        "slicer_ras.vtp",
        with_vtk(_vtp_slicer_ras),
        ok=dict(_TETRA_OK, space="RAS", unit_guess="mm"),
        what="Slicer VTP with SPACE=RAS in its field data",
    ),
    Case(
        "padded_solid.stl",
        write(binary_stl(_P, _F, header=b"solid but binary") + b"\0" * 30),
        ok=_TETRA_OK,
        what="binary STL whose header starts with 'solid', with trailing padding",
    ),
    Case(
        "tetra.vtu",
        with_vtk(_vtu_tetra),
        ok=_TETRA_OK,
        what="VTU tetrahedron (surface extracted, sandboxed VTK)",
    ),
    Case(
        "tetra_plus_lines.obj",
        write(obj_text(_P, _F, extra="l 1 2\np 3\n")),
        ok=_TETRA_OK,
        what="OBJ surface plus stray lines and points",
    ),
]


def build(directory: Path) -> dict[str, Path]:
    """Write every case into ``directory``; returns case name -> path."""
    paths = {}
    for case in CASES:
        path = directory / case.name
        case.make(path)
        paths[case.name] = path
    return paths
