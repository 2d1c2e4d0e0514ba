"""Read any organ surface mesh into one clean, outward-oriented triangle surface; write meshes.

Loading is defensive because clinicians bring whatever their segmentation tool wrote, and VTK's
readers segfault, abort or silently return nothing on corrupt files:

1. the path and the first bytes are checked (missing, directory, empty, an image or a zlib
   stream disguised as a mesh) and the format is taken from the content when it has a magic
   word, else from the extension;
2. STL, PLY, OBJ, OFF and legacy VTK POLYDATA are parsed in numpy (``_mesh_parsers``), every
   declared count checked against the file size before anything is allocated; VTP/VTU and the
   rarer legacy datasets go to VTK in a child process with a timeout and a memory cap
   (``_sandbox``), so a crash there is a message here;
3. the result is validated (index ranges, finite coordinates, at least one polygon), its unit
   and patient space decided (``--unit``, else the file's ``UNITS=``/``SPACE=`` tags, else a
   guess from its size; see ``medideform.io.units``) and converted to LPS millimetres, then
   cleaned (``_mesh_clean``): weld, drop degenerate/duplicate faces, triangulate, orient outward;
4. optionally decimated with pymeshlab (also sandboxed) and reported (``MeshReport``).

Writing is the inverse: ``write_mesh`` takes LPS millimetres and writes the file in the
``FileFrame`` asked (by default the program's own), always with the ``SPACE=`` tag 3D Slicer
reads and the ``UNITS=`` tag where the format has room for text.

Every failure is a ``MeshLoadError`` with one line a user can act on.
"""

from __future__ import annotations

import re
import zlib
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from medideform.core import topology as mesh_topology
from medideform.core.inputs import irregular
from medideform.errors import ExportError, MeshLoadError
from medideform.formats import MESH_READ_SUFFIXES, MESH_WRITE_SUFFIXES
from medideform.io import _mesh_clean as clean
from medideform.io import _mesh_parsers as parsers
from medideform.io import _sandbox
from medideform.io import units as U
from medideform.io.atomic import atomic_path, same_file
from medideform.io.mesh_report import MeshReport
from medideform.io.units import INTERNAL, FileFrame

__all__ = [
    "FileFrame",
    "LoadedMesh",
    "MeshReport",
    "load_mesh",
    "write_mesh",
    "to_polydata",
    "READ_SUFFIXES",
    "WRITE_SUFFIXES",
]

#: Seconds a sandboxed reader or decimation may take before it is killed.
DEFAULT_TIMEOUT = 20.0
#: Suffixes ``load_mesh`` reads and ``write_mesh`` writes.
READ_SUFFIXES = MESH_READ_SUFFIXES
WRITE_SUFFIXES = MESH_WRITE_SUFFIXES
#: Decimation gets at least this many seconds per input face (the colon's 97k faces take ~7 s
#: on a busy 2-core machine), so ``timeout`` guards against a hang, not against a big mesh.
DECIMATE_SECONDS_PER_FACE = 4e-4
#: Smallest decimation target that still makes a closed surface (a tetrahedron).
MIN_DECIMATE_VERTICES = 4
#: Bytes of an XML VTK file searched for the <VTKFile>/<Piece> declarations.
XML_SCAN_BYTES = 1 << 20
#: Largest compression ratio credited to a compressed VTK XML file when checking its declared
#: point count against its size (zlib tops out near 1000:1; lzma on constant data goes higher).
XML_MAX_COMPRESSION_RATIO = 10_000
#: Fewest bytes a point can take in an uncompressed VTK XML file.
XML_MIN_BYTES_PER_POINT = 3
#: Bytes per point VTK needs in memory while reading (float32 file data + float64 copies, cells).
XML_BYTES_PER_POINT_IN_MEMORY = 64

_BINARY_MAGIC = (
    (b"\x89PNG\r\n\x1a\n", "a PNG image"),
    (b"\xff\xd8\xff", "a JPEG image"),
    (b"GIF8", "a GIF image"),
    (b"%PDF", "a PDF document"),
    (b"PK\x03\x04", "a ZIP archive (unpack it first)"),
    (b"\x1f\x8b", "gzip-compressed data (decompress it first)"),
    (b"BZh", "bzip2-compressed data (decompress it first)"),
    (b"\xfd7zXZ\x00", "xz-compressed data (decompress it first)"),
    (b"\x89HDF", "an HDF5 file"),
    (b"\x93NUMPY", "a NumPy array file"),
    (b"\x7fELF", "a program binary"),
)
_OFF_HEADER = re.compile(rb"\A\s*(ST)?C?N?4?n?OFF(\s|\Z)")


@dataclass(eq=False)
class LoadedMesh:
    """A cleaned triangle surface.

    Attributes
    ----------
    points : (N, 3) float64
        Welded vertices in LPS millimetres, in the order they first appear in the file.
    faces : (M, 3) int64
        Triangles, consistently wound with outward normals.
    report : MeshReport
    path : Path
    frame : FileFrame
        The file's unit and patient space (``frame.from_lps_mm(points)`` gives the file's
        coordinates back); exports use it by default so they line up with the input.
    """

    points: np.ndarray
    faces: np.ndarray
    report: MeshReport
    path: Path
    frame: FileFrame = INTERNAL


def load_mesh(
    path: str | Path,
    *,
    decimate: int | None = None,
    keep: str = "all",
    timeout: float = DEFAULT_TIMEOUT,
    unit: str = "auto",
    space: str = "auto",
    labels: list[str] | None = None,
    target_vertices: int | None = None,
    label_table: str | Path | None = None,
) -> LoadedMesh:
    """Load a surface mesh (STL, PLY, OBJ incl. MNI, OFF, VTK legacy, VTP, VTU) as clean
    triangles in LPS millimetres.

    Parameters
    ----------
    path : str or Path
    decimate : int, optional
        Target vertex count; the mesh is simplified with quadric edge collapse (boundaries kept)
        when it has more vertices than this.
    keep : {"all", "largest"}
        Keep every connected component or only the one with the most faces.
    timeout : float
        Seconds a sandboxed native reader (or the decimation) may take.
    unit : {"auto", "mm", "cm", "m"}
        The file's length unit; "auto" takes a ``UNITS=`` tag, else millimetres for a file
        tagged by 3D Slicer (which writes only mm), else a guess from the size.
    space : {"auto", "LPS", "RAS"}
        The file's patient space; "auto" takes the ``SPACE=`` tag, else LPS.
    labels, target_vertices, label_table
        For a label map (``.nii``, ``.nii.gz``, ``.nrrd``, ``.seg.nrrd``, ``.mha``, ``.mhd``):
        which labels become organs (names or values), the vertex budget of all organs together,
        and an optional table of label names (see ``medideform.io.labelmaps``).

    Returns
    -------
    LoadedMesh

    Raises
    ------
    MeshLoadError
        With one actionable line, for any file that is missing, unreadable, corrupt or not a
        surface.
    """
    if keep not in ("all", "largest"):
        raise MeshLoadError(f"keep must be 'all' or 'largest', not {keep!r}")
    if decimate is not None and int(decimate) < MIN_DECIMATE_VERTICES:
        raise MeshLoadError(
            f"a decimation target needs at least {MIN_DECIMATE_VERTICES} vertices, not {decimate}"
        )
    try:
        unit = U.check_unit(unit, "--unit")
        space = U.check_space(space, "--space")
    except ValueError as exc:
        raise MeshLoadError(str(exc)) from None
    path = Path(path)
    from medideform.io import labelmaps

    if labelmaps.is_labelmap(path):
        with np.errstate(all="ignore"):
            return labelmaps.load_labelmap_mesh(
                path,
                labels=labels,
                keep=keep,
                label_table=label_table,
                target_vertices=labelmaps.DEFAULT_TARGET_VERTICES
                if target_vertices is None
                else target_vertices,
                timeout=max(timeout, labelmaps.DEFAULT_TIMEOUT),
            )
    # Hostile values (NaN, overflowing casts) are diagnosed explicitly; numpy's warnings about
    # them would only add lines to the CLI's one-line error.
    with np.errstate(all="ignore"):
        return _load(path, decimate, keep, timeout, unit, space)


@dataclass
class _FrameChoice:
    """How a file's unit and space were decided (filled in while cleaning)."""

    unit: str
    space: str
    frame: FileFrame = INTERNAL
    unit_source: str = ""
    unit_reason: str = ""
    space_source: str = ""

    def decide(self, raw: parsers.RawMesh, diag: float) -> FileFrame:
        if self.unit != "auto":
            unit, self.unit_source, self.unit_reason = self.unit, "option", "given with --unit"
        elif raw.unit is not None:
            unit, self.unit_source, self.unit_reason = (
                raw.unit,
                "file tag",
                f"the file's UNITS={raw.unit} tag",
            )
        elif raw.space is not None:
            unit, self.unit_source = "mm", "Slicer tag"
            self.unit_reason = f"the file's SPACE={raw.space} tag: 3D Slicer writes millimetres"
        else:
            unit, self.unit_reason = U.guess_unit(diag)
            self.unit_source = "guess"
        if self.space != "auto":
            space, self.space_source = self.space, "option"
        elif raw.space is not None:
            space, self.space_source = raw.space, "file tag"
        else:
            space, self.space_source = U.INTERNAL_SPACE, "untagged"
        self.frame = FileFrame(unit, space)
        return self.frame


def _load(
    path: Path, decimate: int | None, keep: str, timeout: float, unit: str, space: str
) -> LoadedMesh:
    data = _read_bytes(path)
    name = _one_line(path.name)
    choice = _FrameChoice(unit, space)
    try:
        raw, note = _parse(path, data, timeout)
        points, faces, report = _clean(raw, name, keep, choice)
    except MeshLoadError:
        raise
    except MemoryError:
        raise MeshLoadError(f"not enough memory to load {name} ({len(data):,} bytes)") from None
    except (ValueError, IndexError, KeyError, TypeError, OverflowError) as exc:
        # A safety net: every layout problem we know of has its own message above; anything
        # unforeseen still reaches the user as one line instead of a traceback.
        detail = " ".join(str(exc).split())[:120]
        raise MeshLoadError(
            f"{name} is malformed and could not be read ({type(exc).__name__}: {detail})"
        ) from None
    if note:
        report.notes.append(note)
    if decimate is not None and report.vertices > int(decimate):
        points, faces, report = _decimate(points, faces, report, int(decimate), name, keep, timeout)
    return LoadedMesh(points, faces, report, path, choice.frame)


# ------------------------------------------------------------------------------ reading


def _read_bytes(path: Path) -> bytes:
    shown = _one_line(str(path))
    try:
        if path.is_dir():
            raise MeshLoadError(f"{shown} is a directory, not a mesh file")
        if not path.exists():
            raise MeshLoadError(f"no such file: {shown}")
        if (kind := irregular(path)) is not None:  # a FIFO would block, /dev/zero never ends
            raise MeshLoadError(f"{shown} is {kind}, not a mesh file")
        data = path.read_bytes()
    except PermissionError:
        raise MeshLoadError(f"cannot read {shown}: permission denied") from None
    except OSError as exc:
        raise MeshLoadError(f"cannot read {shown}: {exc.strerror or exc}") from None
    name = _one_line(path.name)
    if not data:
        raise MeshLoadError(f"{name} is empty (0 bytes)")
    if not data.strip():
        raise MeshLoadError(f"{name} contains only whitespace ({len(data)} bytes), no mesh data")
    for magic, what in _BINARY_MAGIC:
        if data.startswith(magic):
            raise MeshLoadError(f"{name} is {what}, not a mesh")
    if _is_zlib(data):
        raise MeshLoadError(f"{name} is zlib-compressed data, not a mesh (decompress it first)")
    return data


def _is_zlib(data: bytes) -> bool:
    # The two-byte zlib header is weak on its own (text can start with "x^"); a stream that
    # also decompresses is unmistakable.
    if len(data) < 2 or data[0] != 0x78 or (data[0] * 256 + data[1]) % 31:
        return False
    try:
        zlib.decompressobj().decompress(data[:4096], 16)
    except zlib.error:
        return False
    return True


def _looks_text(data: bytes) -> bool:
    return b"\x00" not in data[:4096]


def _one_line(text: str) -> str:
    return " ".join(text.split()) if ("\n" in text or "\r" in text) else text


def _sniff(data: bytes) -> str | None:
    """Format from the content alone, when the content is unambiguous."""
    head = data[:256].lstrip()
    if head.startswith(b"ply") and head[3:4] in (b"\n", b"\r"):
        return ".ply"
    if head.startswith(b"# vtk DataFile"):
        return ".vtk"
    if head.startswith(b"<?xml") or head.startswith(b"<VTKFile"):
        return ".vtp"
    if _OFF_HEADER.match(data[:64]):
        return ".off"
    if len(data) >= 84 and len(data) == 84 + 50 * int(np.frombuffer(data[80:84], "<u4")[0]):
        return ".stl"  # exact binary-STL size: nothing else has that structure by accident
    if head[:5].lower() == b"solid":
        return ".stl"
    return None


def _parse(path: Path, data: bytes, timeout: float) -> tuple[parsers.RawMesh, str | None]:
    name = _one_line(path.name)
    suffix = path.suffix.lower()
    sniffed = _sniff(data)
    kind = sniffed or suffix
    note = None
    if (
        sniffed
        and suffix in READ_SUFFIXES
        and sniffed != suffix
        and not (sniffed == ".vtp" and suffix == ".vtu")
    ):
        note = f"the extension says {suffix} but the content is {sniffed}; read as {sniffed}"
    if kind not in READ_SUFFIXES:
        what = f"'{path.suffix}'" if path.suffix else "no extension"
        raise MeshLoadError(
            f"{name} is not a recognised mesh ({what}); expected {', '.join(READ_SUFFIXES)}"
        )
    if kind == ".obj" and parsers.is_mni_obj(data):
        return _read_in_sandbox(path, data, "mni_obj", timeout), note
    if kind in (".obj", ".off") and not _looks_text(data):
        raise MeshLoadError(f"{name} contains binary data, not a text {kind[1:].upper()} file")
    try:
        if kind == ".stl":
            return parsers.read_stl(data, name), note
        if kind == ".ply":
            if not data.lstrip().startswith(b"ply"):
                raise MeshLoadError(f"{name} does not start with 'ply': it is not a PLY file")
            return parsers.read_ply(data, name), note
        if kind == ".obj":
            return parsers.read_obj(data, name), note
        if kind == ".off":
            return parsers.read_off(data, name), note
        if kind == ".vtk":
            if not data.lstrip().startswith(b"# vtk DataFile"):
                raise MeshLoadError(
                    f"{name} does not start with '# vtk DataFile': it is not a legacy VTK file"
                )
            return parsers.read_vtk_legacy(data, name), note
    except parsers.Unsupported:
        raw = _read_in_sandbox(path, data, "legacy", timeout)
        if raw.space is None and raw.unit is None and kind == ".vtk":
            # Slicer tags a legacy VTK file in its title, the second line of the file.
            raw.tagged(b"".join(data[: parsers.HEADER_SCAN_BYTES].split(b"\n", 2)[1:2]))
        return raw, note
    return _read_xml(path, data, timeout), note


def _read_xml(path: Path, data: bytes, timeout: float) -> parsers.RawMesh:
    name = _one_line(path.name)
    head = data[:XML_SCAN_BYTES].decode("latin-1")
    match = re.search(r"<VTKFile\b[^>]*>", head)
    if match is None:
        raise MeshLoadError(f"{name} is not a VTK XML file (no <VTKFile> element)")
    tag = match.group(0)
    # ASCII identifiers only: a type name is quoted in the error, bytes from a file never are.
    dtype = re.search(r'\btype\s*=\s*"([A-Za-z0-9_]{1,40})"', tag)
    dtype = dtype.group(1) if dtype else "?"
    readers = {"PolyData": "xml_polydata", "UnstructuredGrid": "xml_unstructured"}
    if dtype not in readers:
        raise MeshLoadError(
            f"{name} holds VTK {dtype} data, not a surface mesh (expected PolyData)"
        )
    declared = re.findall(r'<Piece\b[^>]*?NumberOfPoints\s*=\s*"([^"]*)"', head)
    try:
        counts = [int(c) for c in declared]
        if any(c < 0 for c in counts):
            raise ValueError
    except ValueError:
        raise MeshLoadError(f"{name} has an invalid NumberOfPoints in a <Piece>") from None
    n_points = sum(counts)
    compressed = "compressor" in tag
    # Three bytes a point is the floor (Int8 coordinates raw, or "0 0 0" in ASCII needs 6).
    min_bytes = (
        n_points * XML_MIN_BYTES_PER_POINT / (XML_MAX_COMPRESSION_RATIO if compressed else 1)
    )
    if n_points and min_bytes > len(data):
        raise MeshLoadError(
            f"{name} declares {n_points:,} points but its {len(data):,} bytes cannot hold them; "
            "the file is corrupt"
        )
    need = n_points * XML_BYTES_PER_POINT_IN_MEMORY
    limit = _sandbox.memory_limit(len(data))
    if need > limit:
        raise MeshLoadError(
            f"{name} declares {n_points:,} points, needing about {need / 1e9:.1f} GB, "
            f"more than the loader allows ({limit / 1e9:.1f} GB)"
        )
    return _read_in_sandbox(path, data, readers[dtype], timeout)


def _read_in_sandbox(path: Path, data: bytes, reader: str, timeout: float) -> parsers.RawMesh:
    name = _one_line(path.name)
    result, arrays = _sandbox.run(
        {"task": "read_vtk", "reader": reader, "path": str(path.resolve())},
        what=f"reading {name}",
        timeout=timeout,
        outputs=("points", "poly_offsets", "poly_conn", "strip_offsets", "strip_conn"),
        input_bytes=len(data),
    )
    points = arrays["points"].astype(np.float64).reshape(-1, 3)
    if len(points) == 0:
        reason = f" ({result['errors'][0]})" if result.get("errors") else ""
        raise MeshLoadError(f"VTK read no points from {name}{reason}; the file is empty or corrupt")
    offsets, conn = arrays["poly_offsets"], arrays["poly_conn"]
    s_off, s_conn = arrays["strip_offsets"], arrays["strip_conn"]
    _check_cells(offsets, conn, name)
    _check_cells(s_off, s_conn, name)
    if len(s_off) > 1:
        if s_conn.size and (s_conn.max() >= len(points) or s_conn.min() < 0):
            bad = int(s_conn.max()) if s_conn.max() >= len(points) else int(s_conn.min())
            raise MeshLoadError(
                f"{name}: faces reference vertex {bad} but the file has {len(points):,} vertices"
            )
        t_off, t_conn = parsers.strips_to_triangles(s_off, s_conn)
        offsets = np.concatenate([offsets, t_off[1:] + len(conn)])
        conn = np.concatenate([conn, t_conn])
    fmt = {
        "xml_polydata": "VTK XML PolyData",
        "xml_unstructured": "VTK XML UnstructuredGrid (surface)",
        "mni_obj": "MNI OBJ surface",
    }
    return parsers.RawMesh(
        points,
        offsets.astype(np.int64),
        conn.astype(np.int64),
        int(result.get("n_lines", 0)) + int(result.get("n_verts", 0)),
        fmt.get(reader, "legacy VTK (via VTK)"),
        result.get("space") if result.get("space") in U.SPACES else None,
        result.get("unit") if result.get("unit") in U.UNITS else None,
    )


def _check_cells(offsets: np.ndarray, conn: np.ndarray, name: str) -> None:
    if len(offsets) and (
        offsets[0] != 0 or offsets[-1] != len(conn) or np.any(np.diff(offsets) < 0)
    ):
        raise MeshLoadError(f"{name} has inconsistent cell offsets; the file is corrupt")


# ------------------------------------------------------------------------------ cleaning


def _clean(
    raw: parsers.RawMesh, name: str, keep: str, choice: _FrameChoice
) -> tuple[np.ndarray, np.ndarray, MeshReport]:
    clean.validate(raw.points, raw.offsets, raw.conn, raw.n_other_cells, name)
    tris, n_short = clean.triangulate(raw.offsets, raw.conn)
    n_in = len(raw.points)
    used = clean.used_vertices(tris, n_in)
    frame = choice.decide(raw, clean.diagonal(raw.points[used]))
    # Converted once, here: everything after this line (and in the program) is LPS mm.
    raw_points = frame.to_lps_mm(raw.points)
    diag = clean.diagonal(raw_points[used])
    points, tris, welded = clean.weld(raw_points, tris, clean.WELD_TOLERANCE_REL * diag, used)
    unused = n_in - len(points) - welded
    tris, n_degenerate, n_duplicate = clean.drop_bad_faces(points, tris, diag)
    if len(tris) == 0:
        raise MeshLoadError(f"{name} has no usable triangles: every face is degenerate (zero area)")
    points, tris, unused_after = clean.compact(points, tris)
    dropped_components = 0
    if keep == "largest":
        points, tris, dropped_components = clean.keep_largest(points, tris)
    tris, n_reoriented, flipped = clean.orient(points, tris)
    report = _report(points, tris, raw.fmt, choice)
    report.welded = welded
    report.dropped_vertices = unused + unused_after
    report.dropped_faces = n_short + n_degenerate + n_duplicate
    report.reoriented_faces = n_reoriented
    report.dropped_components = dropped_components
    report.flipped = flipped
    return points, tris, report


def _report(points: np.ndarray, tris: np.ndarray, fmt: str, choice: _FrameChoice) -> MeshReport:
    n_comp, n_holes, n_nonmanifold = mesh_topology.summary(len(points), tris)
    lo, hi = points.min(axis=0), points.max(axis=0)
    diag = float(np.linalg.norm(hi - lo))
    closed = n_holes == 0
    return MeshReport(
        vertices=len(points),
        faces=len(tris),
        components=n_comp,
        holes=n_holes,
        non_manifold_edges=n_nonmanifold,
        bounds=np.column_stack([lo, hi]).ravel(),
        diagonal=diag,
        closed=closed,
        volume=clean.signed_volume(points, tris) if closed else None,
        flipped=False,
        unit=choice.frame.unit,
        unit_reason=choice.unit_reason,
        source_format=fmt,
        space=choice.frame.space,
        unit_source=choice.unit_source,
        space_source=choice.space_source,
    )


def _decimate(
    points: np.ndarray,
    faces: np.ndarray,
    report: MeshReport,
    target: int,
    name: str,
    keep: str,
    timeout: float,
) -> tuple[np.ndarray, np.ndarray, MeshReport]:
    # Quadric collapse counts faces; scale the face count by the wanted vertex ratio.
    target_faces = max(4, int(round(len(faces) * target / len(points))))
    _, arrays = _sandbox.run(
        {"task": "decimate", "target_faces": target_faces},
        what=f"decimating {name}",
        timeout=max(timeout, DECIMATE_SECONDS_PER_FACE * len(faces)),
        inputs={"in_points": points, "in_faces": faces},
        outputs=("points", "faces"),
        input_bytes=points.nbytes + faces.nbytes,
    )
    dp, df = arrays["points"], arrays["faces"]
    if len(df) == 0:
        raise MeshLoadError(
            f"decimating {name} to {target:,} vertices left no faces; choose a larger target"
        )
    raw = parsers.triangles_raw(dp, df, report.source_format)
    # Already LPS mm: clean without converting again, then keep the file's unit facts.
    p, f, new = _clean(raw, name, keep, _FrameChoice("mm", "LPS"))
    new.unit, new.unit_reason, new.unit_source = report.unit, report.unit_reason, report.unit_source
    new.space, new.space_source = report.space, report.space_source
    new.flipped = report.flipped or new.flipped
    new.welded, new.dropped_faces = report.welded, report.dropped_faces
    new.dropped_vertices, new.dropped_components = (
        report.dropped_vertices,
        report.dropped_components,
    )
    new.reoriented_faces = report.reoriented_faces
    new.decimated_from = report.vertices
    new.notes = list(report.notes)
    return p, f, new


# ------------------------------------------------------------------------------ writing


def write_mesh(
    path: str | Path,
    points: np.ndarray,
    faces: np.ndarray,
    *,
    protect: Iterable[str | Path] = (),
    frame: FileFrame = INTERNAL,
) -> None:
    """Write a triangle mesh atomically as binary STL, VTP, binary PLY, OBJ or legacy VTK.

    Every file carries 3D Slicer's ``SPACE=`` tag and our ``UNITS=`` tag: in the STL header,
    a PLY comment, the leading OBJ comment, the legacy VTK title, and as ``SPACE``/``UNITS``
    string arrays in the field data of VTP and VTK files.

    Parameters
    ----------
    path : str or Path
    points : (N, 3) float
        LPS millimetres.
    faces : (M, 3) int
    protect : iterable of paths
        Files that must not be overwritten (the input mesh).
    frame : FileFrame
        Unit and space to write the file in (default LPS mm).

    Raises
    ------
    ExportError
        If ``path`` is one of ``protect``, the suffix is unknown, the arrays are invalid or
        the file cannot be written.
    """
    path = Path(path)
    for p in protect:
        if same_file(path, p) or path.resolve() == Path(p).resolve():
            raise ExportError(
                f"refusing to overwrite the input mesh {path.name}; choose another output file"
            )
    suffix = path.suffix.lower()
    if suffix not in WRITE_SUFFIXES:
        raise ExportError(
            f"cannot write '{path.suffix or path.name}': choose one of {', '.join(WRITE_SUFFIXES)}"
        )
    points = np.asarray(points, np.float64)
    faces = np.asarray(faces)
    if points.ndim != 2 or points.shape[1] != 3 or faces.ndim != 2 or faces.shape[1] != 3:
        raise ExportError(f"cannot write {path.name}: expected (N, 3) points and (M, 3) triangles")
    if not np.isfinite(points).all():
        raise ExportError(f"cannot write {path.name}: the points contain NaN or infinite values")
    if faces.size and (faces.min() < 0 or faces.max() >= len(points)):
        raise ExportError(f"cannot write {path.name}: faces reference vertices that do not exist")
    faces = faces.astype(np.int64)
    writer = {
        ".stl": _write_stl,
        ".ply": _write_ply,
        ".obj": _write_obj,
        ".vtp": _write_vtp,
        ".vtk": _write_vtk,
    }[suffix]
    try:
        with atomic_path(path) as tmp:
            writer(tmp, frame.from_lps_mm(points), faces, frame)
    except OSError as exc:
        raise ExportError(f"cannot write {path}: {exc.strerror or exc}") from None


def _write_stl(tmp: Path, points: np.ndarray, faces: np.ndarray, frame: FileFrame) -> None:
    tri = points[faces]
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    normals = np.divide(normals, length, out=np.zeros_like(normals), where=length > 0)
    rec = np.zeros(len(faces), parsers._STL_RECORD)
    rec["n"] = normals
    rec["v"] = tri
    # Never starting with "solid": readers would take the file for ASCII STL.
    header = (
        frame.header()
        .encode("ascii")[: parsers.STL_HEADER_BYTES]
        .ljust(parsers.STL_HEADER_BYTES, b" ")
    )
    with open(tmp, "wb") as fh:
        fh.write(header)
        fh.write(np.uint32(len(faces)).tobytes())
        fh.write(rec.tobytes())


def _write_ply(tmp: Path, points: np.ndarray, faces: np.ndarray, frame: FileFrame) -> None:
    # Slicer writes the tag as its own comment line ("comment SPACE=LPS").
    header = (
        f"ply\nformat binary_little_endian 1.0\ncomment {U.HEADER_TEXT}\n"
        f"comment {U.SPACE_TAG}={frame.space}\ncomment {U.UNITS_TAG}={frame.unit}\n"
        f"element vertex {len(points)}\nproperty double x\nproperty double y\nproperty double z\n"
        f"element face {len(faces)}\nproperty list uchar int vertex_indices\nend_header\n"
    )
    rec = np.zeros(len(faces), np.dtype([("k", "u1"), ("v", "<i4", 3)]))
    rec["k"] = 3
    rec["v"] = faces
    with open(tmp, "wb") as fh:
        fh.write(header.encode("ascii"))
        fh.write(points.astype("<f8").tobytes())
        fh.write(rec.tobytes())


def _write_obj(tmp: Path, points: np.ndarray, faces: np.ndarray, frame: FileFrame) -> None:
    with open(tmp, "w", encoding="ascii", newline="\n") as fh:
        fh.write(f"# {frame.header()}\n")
        np.savetxt(fh, points, fmt="v %.17g %.17g %.17g")
        np.savetxt(fh, faces + 1, fmt="f %d %d %d")


def _write_vtp(tmp: Path, points: np.ndarray, faces: np.ndarray, frame: FileFrame) -> None:
    poly = to_polydata(points, faces)
    add_frame_field_data(poly, frame)
    poly.save(str(tmp), binary=True)


def _write_vtk(tmp: Path, points: np.ndarray, faces: np.ndarray, frame: FileFrame) -> None:
    from vtkmodules.vtkIOLegacy import vtkPolyDataWriter

    poly = to_polydata(points, faces)
    add_frame_field_data(poly, frame)
    writer = vtkPolyDataWriter()
    # 4.2, as Slicer writes: 5.1 is unreadable for VTK < 9 and most other software.
    writer.SetFileVersion(42)
    writer.SetFileTypeToBinary()
    writer.SetHeader(frame.header())
    writer.SetFileName(str(tmp))
    writer.SetInputData(poly)
    if writer.Write() != 1 or writer.GetErrorCode() != 0:
        raise OSError(f"VTK error {writer.GetErrorCode()}")


def add_frame_field_data(poly, frame: FileFrame) -> None:
    """Tag a VTK data set as Slicer does: ``SPACE`` (and our ``UNITS``) string field arrays."""
    from vtkmodules.vtkCommonCore import vtkStringArray

    field = poly.GetFieldData()
    for name, value in ((U.SPACE_TAG, frame.space), (U.UNITS_TAG, frame.unit)):
        field.RemoveArray(name)
        arr = vtkStringArray()
        arr.SetName(name)
        arr.InsertNextValue(value)
        field.AddArray(arr)


def to_polydata(points: np.ndarray, faces: np.ndarray):
    """A ``pyvista.PolyData`` of triangles (pyvista is imported only here and for VTP output).

    Parameters
    ----------
    points : (N, 3) float
    faces : (M, 3) int

    Returns
    -------
    pyvista.PolyData
    """
    import pyvista as pv

    faces = np.asarray(faces, np.int64)
    cells = np.column_stack([np.full(len(faces), 3, np.int64), faces]).ravel()
    return pv.PolyData(np.asarray(points, np.float64), faces=cells)
