"""Frame-series export: one mesh file per frame (VTP or STL), or one transient VTKHDF file.

Every frame has the same faces and the same vertex order, so a CFD/FSI user can follow each
vertex through time. Files are ``<prefix>_<zero-padded index>.<fmt>``. A time index lists
them with their times in seconds, which ParaView plays as an animation: for VTP a
``<prefix>.pvd`` collection; for STL a ``<prefix>.stl.series`` file (ParaView's JSON file-series
index), because ParaView's ``.pvd`` reader opens only VTK XML files. VTP frames also carry
point ``Normals`` and, given the rest pose, a ``displacement`` vector per vertex (frame minus
rest, in millimetres, along the file's axes). VTP frames hold raw, uncompressed binary data
(32-bit topology): about 92 bytes per vertex, 2.4x the zlib-compressed size, but written at
about the disk's speed (the first frame by VTK's own XML writer, the others as its bytes with
the changing arrays replaced, :class:`_VtpTemplate`). The ``vtkhdf`` format writes the whole
series as ``<prefix>.vtkhdf`` (:mod:`medideform.io.vtkhdf`): the same arrays, every frame a
time step, the topology stored once (60 bytes a vertex per frame; ParaView 5.12 or later).

The normals are the arithmetic of a frame (a scatter over its faces, more than the rest of the
frame's work): from the second frame on, a helper thread computes each frame's and writes them
at their offset while the main thread writes the frame's other arrays and the caller makes the
next frame (rendering it, in ``animate``), reading a copy of the points when the caller's array
might be refilled meanwhile. With a free second core that hides them; the bytes are the same.

A series is written into a staging folder beside the target (a temporary name of
:mod:`medideform.io.atomic`) and replaces the old series in one step at the end
(:func:`commit_series`), so an interrupted or failed export leaves the old series intact, and
a finished one is complete: a reader never sees a mix of old and new frames under one index.

This module talks to VTK directly (no dependency on :mod:`medideform.io.meshes`) because it
writes one fixed topology many times: the polydata is built once and only its points change.
"""

from __future__ import annotations

import contextlib
import errno
import functools
import json
import math
import os
import re
import shutil
import xml.etree.ElementTree as ET
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from medideform.errors import Cancelled, ExportError
from medideform.formats import SERIES_FORMATS
from medideform.io.atomic import _TMP_RE as _TMP_NAME_RE
from medideform.io.atomic import (
    atomic_path,
    make_temp_dir,
    same_file,
    signals_held,
    sweep_stale,
    write_bytes_atomic,
)
from medideform.io.units import INTERNAL, FileFrame
from medideform.io.vtkhdf import VtkHdfSeries, pwrite_all

FORMATS = SERIES_FORMATS
#: Formats with a file per frame (a VTKHDF series is one file holding every step).
FILE_PER_FRAME = ("vtp", "stl")
#: Minimum digits of the frame number (more when there are more frames).
MIN_DIGITS = 4
#: Binary STL headers hold 80 bytes.
_STL_HEADER_BYTES = 80
#: ParaView's JSON file-series index: suffix and format version.
SERIES_SUFFIX = ".series"
SERIES_VERSION = "1.0"
#: Point-data arrays of a VTP frame.
NORMALS_ARRAY = "Normals"
DISPLACEMENT_ARRAY = "displacement"


def frame_name(prefix: str, index: int, total: int, fmt: str) -> str:
    """``prefix_0007.vtp``: zero-padded so the files sort in time order."""
    digits = max(MIN_DIGITS, len(str(max(total - 1, 0))))
    return f"{prefix}_{index:0{digits}d}.{fmt}"


def pvd_path(directory: str | os.PathLike, prefix: str = "frame") -> Path:
    """Where :func:`write_frame_series` puts the ``.pvd`` collection of a VTP series."""
    return Path(directory) / f"{prefix}.pvd"


def vtkhdf_path(directory: str | os.PathLike, prefix: str = "frame") -> Path:
    """The one file of a VTKHDF series (every frame a time step of it; its own index)."""
    return Path(directory) / f"{prefix}.vtkhdf"


def series_index_path(
    directory: str | os.PathLike, prefix: str = "frame", fmt: str = "vtp"
) -> Path:
    """The time index :func:`write_frame_series` writes: ``.pvd`` (VTP), ``.stl.series`` (STL),
    or for VTKHDF the ``.vtkhdf`` file itself (its steps carry their times)."""
    if str(fmt).lower().lstrip(".") == "vtp":
        return pvd_path(directory, prefix)
    if str(fmt).lower().lstrip(".") == "vtkhdf":
        return vtkhdf_path(directory, prefix)
    return Path(directory) / f"{prefix}.{str(fmt).lower().lstrip('.')}{SERIES_SUFFIX}"


def write_series_index(
    path: str | os.PathLike, files: Sequence[str | os.PathLike], times: Sequence[float]
) -> None:
    """Write ParaView's JSON file-series index (``*.stl.series``) listing ``files`` at ``times``.

    ParaView opens ``NAME.stl.series`` with the reader of ``.stl`` and plays the files at the
    given times (seconds); entries are relative to the index's folder.
    """
    path = Path(path)
    t = _check_times(times)
    if len(files) != len(t):
        raise ExportError(f"{len(files)} files but {len(t)} time values")
    base = os.path.abspath(path.parent)
    entries = [
        {"name": Path(os.path.relpath(os.path.abspath(f), base)).as_posix(), "time": float(ti)}
        for f, ti in zip(files, t, strict=True)
    ]
    doc = {"file-series-version": SERIES_VERSION, "files": entries}
    data = (json.dumps(doc, indent=2, allow_nan=False) + "\n").encode("utf-8")
    try:
        write_bytes_atomic(path, data)
    except OSError as exc:
        raise ExportError(f"{path}: cannot be written ({exc.strerror or exc})") from None


def _check_times(times: Sequence[float]) -> NDArray[np.float64]:
    try:
        t = np.asarray(times, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise ExportError("frame times must be numbers") from None
    if not np.isfinite(t).all():
        raise ExportError("frame times must be finite numbers")
    if len(t) > 1 and not (np.diff(t) > 0).all():
        k = int(np.flatnonzero(np.diff(t) <= 0)[0]) + 1
        raise ExportError(f"frame times must increase: frame {k} at {t[k]:g} s does not")
    return t


def write_pvd(
    path: str | os.PathLike, files: Sequence[str | os.PathLike], times: Sequence[float]
) -> None:
    """Write a ParaView collection (``.pvd``) listing ``files`` at ``times``, atomically.

    Parameters
    ----------
    path : path-like
        The ``.pvd`` file. Entries are stored relative to its folder when possible.
    files : sequence of path-like, length T
    times : sequence of float, length T, strictly increasing
    """
    path = Path(path)
    t = _check_times(times)
    if len(files) != len(t):
        raise ExportError(f"{len(files)} files but {len(t)} time values")
    root = ET.Element("VTKFile", type="Collection", version="0.1", byte_order="LittleEndian")
    coll = ET.SubElement(root, "Collection")
    base = os.path.abspath(path.parent)
    for f, ti in zip(files, t, strict=True):
        fabs = os.path.abspath(f)
        try:
            ref = os.path.relpath(fabs, base)
        except ValueError:  # another drive on Windows
            ref = fabs
        ET.SubElement(
            coll, "DataSet", timestep=repr(float(ti)), group="", part="0", file=Path(ref).as_posix()
        )
    ET.indent(root)
    data = b'<?xml version="1.0"?>\n' + ET.tostring(root, encoding="utf-8") + b"\n"
    try:
        write_bytes_atomic(path, data)
    except OSError as exc:
        raise ExportError(f"{path}: cannot be written ({exc.strerror or exc})") from None


def _check_faces(faces: ArrayLike) -> NDArray[np.int64]:
    f = np.asarray(faces)
    if f.ndim != 2 or f.shape[1] != 3 or len(f) == 0 or not np.issubdtype(f.dtype, np.integer):
        raise ExportError(f"faces must be a non-empty (M, 3) integer array, got {f.shape}")
    return f.astype(np.int64)


#: Cell arrays below this many entries are stored as 32-bit integers.
_INT32_LIMIT = 2**31 - 1
#: VTK's type names of the per-frame arrays, as a template frame must hold them.
_VTK_TYPES = {np.dtype(np.float64): "Float64", np.dtype(np.float32): "Float32"}


def _polydata(points: NDArray, faces: NDArray):
    from vtkmodules.util.numpy_support import numpy_to_vtk, numpy_to_vtkIdTypeArray
    from vtkmodules.vtkCommonCore import vtkPoints
    from vtkmodules.vtkCommonDataModel import vtkCellArray, vtkPolyData

    pts = vtkPoints()
    pts.SetData(numpy_to_vtk(points, deep=True))
    cells = vtkCellArray()
    if 3 * len(faces) < _INT32_LIMIT:
        # 32-bit cell storage: a VTP frame then holds half the topology bytes (VTK's readers
        # take either width); the topology is the largest part of an uncompressed frame.
        offsets32 = np.arange(0, 3 * len(faces) + 1, 3, dtype=np.int32)
        cells.SetData(
            numpy_to_vtk(offsets32, deep=True),
            numpy_to_vtk(faces.reshape(-1).astype(np.int32), deep=True),
        )
    else:
        offsets = np.arange(0, 3 * len(faces) + 1, 3, dtype=np.int64)
        cells.SetData(
            numpy_to_vtkIdTypeArray(offsets, deep=True),
            numpy_to_vtkIdTypeArray(faces.reshape(-1).copy(), deep=True),
        )
    poly = vtkPolyData()
    poly.SetPoints(pts)
    poly.SetPolys(cells)
    return poly


def _set_points(poly, points: NDArray) -> None:
    from vtkmodules.util.numpy_support import numpy_to_vtk

    poly.GetPoints().SetData(numpy_to_vtk(points, deep=True))
    poly.Modified()


def _set_point_arrays(poly, normals: NDArray, displacement: NDArray | None) -> None:
    """Point normals of this frame and, when given, its displacement from rest (mm)."""
    from vtkmodules.util.numpy_support import numpy_to_vtk

    n = numpy_to_vtk(np.ascontiguousarray(normals), deep=True)
    n.SetName(NORMALS_ARRAY)
    poly.GetPointData().SetNormals(n)
    if displacement is not None:
        d = numpy_to_vtk(np.ascontiguousarray(displacement), deep=True)
        d.SetName(DISPLACEMENT_ARRAY)
        poly.GetPointData().AddArray(d)


def _write_one(poly, target: Path, fmt: str, header: str, *, atomic: bool = True) -> None:
    if fmt == "vtp":
        from vtkmodules.vtkIOXML import vtkXMLPolyDataWriter

        writer = vtkXMLPolyDataWriter()
        writer.SetDataModeToAppended()
        # Raw, uncompressed appended data: the layout :class:`_VtpTemplate` patches. zlib,
        # even at level 1, cost 60-140 ms per 100k-vertex frame against ~3 ms for the bytes.
        writer.SetCompressorTypeToNone()
        writer.EncodeAppendedDataOff()
        writer.SetHeaderTypeToUInt64()
    else:
        from vtkmodules.vtkIOGeometry import vtkSTLWriter

        writer = vtkSTLWriter()
        writer.SetFileTypeToBinary()
        writer.SetHeader(header[:_STL_HEADER_BYTES])
    # A frame inside a private staging folder needs no temporary of its own.
    with atomic_path(target) if atomic else contextlib.nullcontext(target) as tmp:
        writer.SetFileName(str(tmp))
        writer.SetInputData(poly)
        ok = writer.Write()
        # VTK reports write failures (disk full, permissions) only through its log.
        if ok != 1 or writer.GetErrorCode() != 0 or tmp.stat().st_size == 0:
            raise ExportError(f"{target}: cannot be written (VTK error {writer.GetErrorCode()})")


class _VtpTemplate:
    """A VTP frame as VTK wrote it (raw appended data), with the byte ranges of the arrays
    that change between frames: later frames are the same bytes with those ranges replaced.

    Every frame of a series has the same topology, field data and array sizes, so VTK's XML
    header and the topology block are identical in every file; writing a frame is then a few
    ``write`` calls of buffers already in memory (the cost of writing its bytes with numpy),
    instead of VTK serialising the whole polydata again. VTK still defines the layout: the
    template is the first frame written by ``vtkXMLPolyDataWriter``.
    """

    #: Marks the start of raw appended data in a VTK XML file.
    _APPENDED = re.compile(rb'<AppendedData encoding="raw">\s*_')
    _ARRAY = re.compile(rb'<DataArray type="(\w+)" Name="([^"]*)"[^>]*?offset="(\d+)"')

    def __init__(self, data: bytes, slots: list[tuple[int, int, str]]) -> None:
        self.data = memoryview(data)
        #: (start, stop, dtype name) of each changing array's payload, in the caller's order.
        self.slots = slots
        self._in_file_order = sorted(range(len(slots)), key=lambda k: slots[k][0])

    @classmethod
    def from_file(cls, path: Path, arrays: Sequence[tuple[str, NDArray]]) -> _VtpTemplate | None:
        """The template of ``path``, or None when its layout is not the one expected (then
        every frame is written by VTK).

        Parameters
        ----------
        arrays : (name, first frame's values) of the changing arrays; ``Points`` for points.
        """
        data = path.read_bytes()
        start = cls._APPENDED.search(data)
        if start is None:
            return None
        header = data[: start.start()]
        found = {}
        for m in cls._ARRAY.finditer(header):
            found.setdefault(m.group(2).decode(), (m.group(1).decode(), int(m.group(3))))
        pts = re.search(rb"<Points>\s*" + cls._ARRAY.pattern, header)
        if pts is not None:
            found["Points"] = (pts.group(1).decode(), int(pts.group(3)))
        slots = []
        for name, values in arrays:
            if name not in found or found[name][0] != _VTK_TYPES.get(values.dtype):
                return None
            at = start.end() + found[name][1]
            size = int(np.frombuffer(data, dtype="<u8", count=1, offset=at)[0])
            # The payload must be this frame's values, bit for bit, or the offsets lie.
            if size != values.nbytes or at + 8 + size > len(data):
                return None
            stored = np.frombuffer(data, dtype=values.dtype, count=values.size, offset=at + 8)
            if not np.array_equal(stored.view(np.uint8), values.reshape(-1).view(np.uint8)):
                return None
            slots.append((at + 8, at + 8 + size, values.dtype.name))
        ranges = sorted(slots)
        if any(a[1] > b[0] for a, b in zip(ranges, ranges[1:], strict=False)):
            return None
        return cls(data, slots)

    def write(self, path: Path, values: Sequence[NDArray]) -> None:
        """Write a frame whose changing arrays hold ``values`` (in the order given to
        :meth:`from_file`, same dtypes and sizes)."""
        fd = self.create(path)
        try:
            for k, v in enumerate(values):
                self.put(fd, path, k, v)
        finally:
            os.close(fd)

    def create(self, path: Path) -> int:
        """Create ``path`` holding the bytes that never change, and return it open (a file
        descriptor) for :meth:`put` to fill in the changing arrays (from any thread: each
        array has its own bytes); the caller closes it."""
        fd = os.open(
            path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | getattr(os, "O_BINARY", 0), 0o666
        )
        try:
            at = 0
            for k in self._in_file_order:
                start, stop, _ = self.slots[k]
                pwrite_all(fd, self.data[at:start], at)
                at = stop
            pwrite_all(fd, self.data[at:], at)
        except BaseException:
            os.close(fd)
            raise
        return fd

    def put(self, fd: int, path: Path, k: int, values: NDArray) -> None:
        """Write changing array ``k`` of the frame open as ``fd`` (``path``, for errors)."""
        start, stop, dtype = self.slots[k]
        v = np.ascontiguousarray(values, dtype=dtype)
        if v.nbytes != stop - start:
            raise ExportError(f"{path.name}: array {k} has {v.nbytes} bytes, not {stop - start}")
        pwrite_all(fd, memoryview(v.reshape(-1)).cast("B"), start)


def _normals_job(maker, points: NDArray, out: NDArray[np.float32], put: Callable) -> None:
    """The helper thread's part of a frame: its normals into ``out``, then ``put(out)``."""
    maker(points, out=out)
    put(out)


def _finish_normals(w: _PartWriter) -> None:
    """Wait for the normals job of ``w``'s latest frame (raising its error, if any) and
    close that frame's file when the job wrote into it."""
    job, w.job = w.job, None
    try:
        if job is not None:
            job.result()
    finally:
        if w.job_fd is not None:
            fd, w.job_fd = w.job_fd, None
            os.close(fd)


def write_frame_series(
    directory: str | os.PathLike,
    frames: Iterable[ArrayLike],
    faces: ArrayLike,
    times: Sequence[float],
    *,
    fmt: str = "vtp",
    prefix: str = "frame",
    progress: Callable[[int, int], bool | None] | None = None,
    protect: Sequence[str | os.PathLike] = (),
    file_frame: FileFrame | None = None,
    rest: ArrayLike | None = None,
    parts: Sequence[tuple[str, int, int, int, int]] | None = None,
) -> list[Path]:
    """Write one mesh file per frame and a time index (:func:`series_index_path`).

    Frames come in LPS millimetres and are written in ``file_frame``'s unit and space, each file
    tagged as 3D Slicer reads it (``SPACE=...`` in the STL header, a ``SPACE`` field array in
    VTP) plus our ``UNITS=...``.

    Parameters
    ----------
    directory : path-like
        Created if missing.
    frames : iterable of (N, 3) float
        Vertex positions per frame (a generator is fine: frames are consumed one at a time).
    faces : (M, 3) int
        Triangles, shared by every frame.
    times : sequence of float, length T
        Time of each frame in seconds, strictly increasing; T frames are expected.
    fmt : {"vtp", "stl", "vtkhdf"}
        ``vtkhdf`` writes ``<prefix>.vtkhdf`` (one file per organ) instead of a file per frame.
    prefix : str
        File-name prefix.
    progress : callable(done, total) -> bool, optional
        Called after each file; returning False cancels.
    protect : sequence of path-like
        Files that must never be overwritten (e.g. the input mesh).
    file_frame : FileFrame, optional
        Unit and patient space of the files (default LPS millimetres).
    rest : (N, 3) float, optional
        The rest pose: VTP frames then carry a ``displacement`` vector array (frame - rest).
        VTP frames always carry point ``Normals``.
    parts : sequence of (name, v_start, v_stop, f_start, f_stop), optional
        Organs of a multi-organ mesh (vertex and face ranges, faces within their organ's
        vertices): each is written as its own series ``<prefix>_<name>_NNNN`` with its own
        index, all replaced together.

    Returns
    -------
    list of Path
        The frame files, in time order (the time index is at :func:`series_index_path`).

    Raises
    ------
    Cancelled
        ``progress`` returned False; the staging folder is removed, the old series untouched.
    ExportError
        Bad arguments or a file that cannot be written; likewise nothing of this series stays.

    Notes
    -----
    ``directory`` keeps everything that is not a file of a series with ``prefix``; the old
    series' files (``prefix_NNNN.vtp``/``.stl``, ``prefix.pvd``) are replaced as a whole.
    """
    fmt = str(fmt).lower().lstrip(".")
    if fmt not in FORMATS:
        raise ExportError(f"frame series format {fmt!r} must be 'vtp', 'stl' or 'vtkhdf'")
    if not prefix or any(ch in prefix for ch in "/\\\0") or prefix in (".", ".."):
        raise ExportError(f"frame file prefix {prefix!r} must be a plain file name")
    t = _check_times(times)
    total = len(t)
    if total == 0:
        raise ExportError("no frames to export")
    tri = _check_faces(faces)
    out_frame = INTERNAL if file_frame is None else file_frame
    # The real folder: a symlink to it must not be swapped for a folder of its own.
    directory = Path(os.path.realpath(os.path.abspath(directory)))
    if directory.exists() and not directory.is_dir():
        raise ExportError(f"{directory}: exists and is not a folder")
    check_series_folder(directory)
    for p in protect:
        # The old series is replaced as a whole: an input among its files would be lost.
        if (
            Path(p).parent.is_dir()
            and directory.is_dir()
            and same_file(Path(p).parent, directory)
            and is_series_name(Path(p).name, prefix)
        ):
            raise ExportError(
                f"{Path(p).name}: is an input file and part of the series in "
                f"{directory} that this export replaces; export elsewhere"
            )
    created = _make_dirs(directory.parent)
    sweep_stale(directory.parent)
    if directory.is_dir():
        sweep_stale(directory)
    rest_pts = None
    if rest is not None:
        # C-ordered, as the compiled per-frame pass takes it.
        rest_pts = np.ascontiguousarray(rest, dtype=np.float64)
        if rest_pts.ndim != 2 or rest_pts.shape[1] != 3:
            raise ExportError(f"the rest pose must be an (N, 3) array, got shape {rest_pts.shape}")
    try:
        stage = make_temp_dir(directory.parent, directory.name + STAGE_SUFFIX)
    except OSError as exc:
        _remove_empty(created)
        raise ExportError(f"{directory}: cannot be written ({exc.strerror or exc})") from None

    written: list[Path] = []
    writers = _part_writers(prefix, parts, tri, total, fmt)
    # The helper thread writes each frame's normals into files the main thread writes too,
    # at their own offsets: only with pwrite (a seek then a write, where there is no pwrite,
    # as on Windows, would race with the other thread's).
    threaded = fmt != "stl" and hasattr(os, "pwrite")
    from medideform.core._mesh_kernels import frame_arrays_kernel

    pool = ThreadPoolExecutor(1, thread_name_prefix="normals") if threaded else None
    try:
        it = iter(frames)
        for i in range(total):
            try:
                frame = next(it)
            except StopIteration:
                raise ExportError(f"only {i} frames were given for {total} time values") from None
            frame = np.asarray(frame, dtype=np.float64)
            # LPS mm files take the frame as it is (it is only read): no copy per frame.
            p = frame if out_frame.is_internal else out_frame.from_lps_mm(frame)
            if i == 0:
                if p.ndim != 2 or p.shape[1] != 3 or len(p) == 0:
                    raise ExportError(f"frame 0 must be an (N, 3) array, got shape {p.shape}")
                if tri.min() < 0:
                    raise ExportError(f"faces hold a negative vertex index {int(tri.min())}")
                if tri.max() >= len(p):
                    raise ExportError(
                        f"faces reference vertex {int(tri.max())} but frames have {len(p)} vertices"
                    )
                if rest_pts is not None and rest_pts.shape != p.shape:
                    raise ExportError(
                        f"the rest pose has {len(rest_pts)} points but frames have {len(p)}"
                    )
                n_points = len(p)
            elif p.shape != (n_points, 3):
                raise ExportError(
                    f"frame {i} has shape {p.shape} but frame 0 has "
                    f"{n_points} points; the topology must not change"
                )
            # One writer of internal-frame points: the finiteness check, the displacement and
            # the normals' copy of the points in one pass (frame_arrays_kernel), per writer.
            fused = fmt != "stl" and len(writers) == 1 and out_frame.is_internal
            if not fused and not np.isfinite(p).all():
                raise ExportError(f"frame {i} has non-finite vertex positions")
            for w in writers:
                pw = np.ascontiguousarray(p[w.v0 : w.v1])
                if fmt != "stl":
                    if w.normals is None:
                        from medideform.core.normals import NormalsMaker

                        w.normals = NormalsMaker(w.tri, len(pw))
                        # Per-frame arrays reused frame after frame: each frame is written
                        # before the next is computed, and fresh pages cost as much as the maths.
                        w.normals_out = np.empty((len(pw), 3), dtype=np.float32)
                        w.disp_out = np.empty((len(pw), 3))
                    # Frames after the first (whose file layout is then known): the normals
                    # are computed, and written at their offset, by a helper thread while this
                    # frame's other arrays are written and the next frame is made (the kernel
                    # and pwrite release the GIL). One such job per series is in flight.
                    later = pool is not None and (w.template is not None or w.hdf is not None)
                    src = pw
                    if later and np.may_share_memory(pw, frame):
                        # The caller may reuse its frame's array once the next frame is asked
                        # for, while these normals may still be computing: a copy, into one of
                        # two buffers, so it is made while the previous frame's job still
                        # reads the other (waiting first left only the write to overlap).
                        if w.job_points is None:
                            w.job_points = (np.empty_like(pw), np.empty_like(pw))
                        src = w.job_points[i % 2]
                    disp = None if rest_pts is None else w.disp_out
                    if fused:
                        none = np.empty((0, 3))
                        if not frame_arrays_kernel(
                            pw,
                            none if disp is None else rest_pts,
                            none if disp is None else disp,
                            none if src is pw else src,
                        ):
                            raise ExportError(f"frame {i} has non-finite vertex positions")
                    else:
                        if src is not pw:
                            np.copyto(src, pw)
                        if disp is not None:
                            # Displacement in millimetres along the file's axes (rotated,
                            # never scaled), from the LPS millimetre frame.
                            np.subtract(frame[w.v0 : w.v1], rest_pts[w.v0 : w.v1], out=disp)
                            if not out_frame.is_internal:
                                disp[:] = out_frame.directions_from_lps(disp)
                    nrm = None if later else w.normals(pw, out=w.normals_out)
                    arrays = [("Points", pw), (NORMALS_ARRAY, nrm)]
                    if disp is not None:
                        arrays.append((DISPLACEMENT_ARRAY, disp))
                    if later:
                        _finish_normals(w)  # the previous frame's: normals_out is free again
                        if w.hdf is not None:
                            put = functools.partial(w.hdf.write_array, i, 0)
                        else:
                            path = stage / w.names[i]
                            w.job_fd = w.template.create(path)
                            put = functools.partial(w.template.put, w.job_fd, path, 1)
                        w.job = pool.submit(_normals_job, w.normals, src, w.normals_out, put)
                    if fmt == "vtkhdf":
                        if w.hdf is None:
                            w.hdf = _open_vtkhdf(stage, w, arrays, t, out_frame)
                        w.hdf.write(i, pw, [a for _, a in arrays[1:]])
                        continue
                    if w.template is not None:
                        path = stage / w.names[i]
                        if w.job_fd is None:  # no helper thread: the whole frame now
                            w.template.write(path, [a for _, a in arrays])
                        else:
                            for k, (_, a) in enumerate(arrays):
                                if a is not None:
                                    w.template.put(w.job_fd, path, k, a)
                        written.append(directory / w.names[i])
                        continue
                if w.poly is None:
                    w.poly = _polydata(pw, w.tri)
                    from medideform.io.meshes import add_frame_field_data

                    add_frame_field_data(w.poly, out_frame)
                else:
                    _set_points(w.poly, pw)
                if fmt == "vtp":
                    _set_point_arrays(w.poly, arrays[1][1], disp)
                # An STL header holds 80 bytes: a long prefix is cut so the tag always fits.
                _write_one(
                    w.poly,
                    stage / w.names[i],
                    fmt,
                    f"medideform {w.prefix[:24]} {i} t={t[i]:.6g}s {out_frame.tag}",
                    atomic=False,
                )
                if fmt == "vtp" and i + 1 < total:
                    # Later frames: these bytes with the changing arrays replaced.
                    w.template = _VtpTemplate.from_file(stage / w.names[i], arrays)
                written.append(directory / w.names[i])
            if progress is not None and progress(i + 1, total) is False:
                raise Cancelled("frame export cancelled; the old series (if any) is untouched")
        for w in writers:
            _finish_normals(w)
            if fmt == "vtkhdf":
                w.hdf.close()
                written.append(vtkhdf_path(directory, w.prefix))
                continue
            staged = [stage / n for n in w.names]
            index = series_index_path(stage, w.prefix, fmt)
            if fmt == "vtp":
                write_pvd(index, staged, t)
            else:
                write_series_index(index, staged, t)
        commit_series(stage, directory, prefix)
    except BaseException as exc:
        for w in writers:
            # A frame's normals may still be computing into its file: done before it closes.
            with contextlib.suppress(Exception):
                _finish_normals(w)
            if w.hdf is not None:
                w.hdf.abort()
        with contextlib.suppress(OSError):
            shutil.rmtree(stage)
        _remove_empty(created)
        if isinstance(exc, OSError) and not isinstance(exc, ExportError):
            raise ExportError(f"{directory}: frame export failed ({exc.strerror or exc})") from None
        raise
    finally:
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)
    return written


# ------------------------------------------------------------------------ staging and commit
#: Suffix of a staging folder's name (after our temporary prefix and the target's name).
STAGE_SUFFIX = ".stage"
#: Suffix of the folder an old series is moved to where folders cannot be exchanged.
OLD_SUFFIX = ".old"


def is_series_name(name: str, prefix: str = "frame") -> bool:
    """True for the files of a series with ``prefix``: ``prefix_0001.vtp``/``.stl`` and its index
    (``prefix.pvd``, ``prefix.stl.series``), and those of its organs (``prefix_liver_0001.vtp``,
    ``prefix_liver.pvd``) when a multi-organ mesh was exported."""
    organ = rf"(?:_{PART_NAME_RE})?"
    return (
        re.fullmatch(
            rf"{re.escape(prefix)}{organ}(_\d+\.(?:{'|'.join(FILE_PER_FRAME)})|\.pvd|\.vtkhdf"
            rf"|\.stl{re.escape(SERIES_SUFFIX)})",
            name,
        )
        is not None
    )


#: An organ's part of a file name (``labelmaps.Organ.slug``: lower-case letters, digits, _).
PART_NAME_RE = r"[a-z0-9_]+?"


@dataclass
class _PartWriter:
    """One series of a (multi-organ) export: its vertex range, faces, names and VTK state."""

    prefix: str
    v0: int
    v1: int | None
    tri: NDArray[np.int64]
    names: list[str]
    poly: object = None
    normals: object = None
    template: _VtpTemplate | None = None
    normals_out: NDArray[np.float32] | None = None
    disp_out: NDArray[np.float64] | None = None
    hdf: VtkHdfSeries | None = None
    #: The helper thread's normals job of the latest frame, the file it writes into (VTP),
    #: and the copy of the frame's points it reads when the caller's array cannot be kept.
    job: Future | None = None
    job_fd: int | None = None
    job_points: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None


def _open_vtkhdf(stage: Path, w: _PartWriter, arrays, times, out_frame: FileFrame) -> VtkHdfSeries:
    """The VTKHDF file of one series, laid out for every step from frame 0's arrays."""
    from medideform.io.units import SPACE_TAG, UNITS_TAG

    specs = [
        (name, a.dtype, a.shape[1], "Normals" if name == NORMALS_ARRAY else None)
        for name, a in arrays[1:]
    ]
    field = {SPACE_TAG: out_frame.space, UNITS_TAG: out_frame.unit}
    return VtkHdfSeries(vtkhdf_path(stage, w.prefix), w.tri, len(arrays[0][1]), times, specs, field)


def _part_writers(
    prefix: str, parts, tri: NDArray[np.int64], total: int, fmt: str
) -> list[_PartWriter]:
    if not parts or len(parts) < 2:
        # One organ: the whole mesh (a stop of None slices every vertex).
        return [
            _PartWriter(
                prefix, 0, None, tri, [frame_name(prefix, i, total, fmt) for i in range(total)]
            )
        ]
    writers = []
    for name, v0, v1, f0, f1 in parts:
        if not re.fullmatch(PART_NAME_RE.replace("+?", "+"), name):
            raise ExportError(f"organ name {name!r} must be lower-case letters, digits and _")
        sub = tri[f0:f1] - v0
        if sub.size and (sub.min() < 0 or sub.max() >= v1 - v0):
            raise ExportError(f"the faces of organ {name} reach outside its vertices")
        p = f"{prefix}_{name}"
        writers.append(
            _PartWriter(p, v0, v1, sub, [frame_name(p, i, total, fmt) for i in range(total)])
        )
    return writers


def check_series_folder(directory: Path) -> None:
    """Refuse a series folder that is a mount point: the staging folder beside it would be on
    another file system, so the two could not be swapped."""
    try:
        mount = directory.is_dir() and os.stat(directory).st_dev != os.stat(directory.parent).st_dev
    except OSError:
        return
    if mount:
        raise ExportError(
            f"{directory}: is a mount point, so the series cannot replace "
            "its old one in one step; export into a folder inside it"
        )


def _make_dirs(folder: Path) -> list[Path]:
    """Create ``folder`` and its missing parents; returns those created, deepest first."""
    missing = []
    p = folder
    while not p.exists() and p != p.parent:
        missing.append(p)
        p = p.parent
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ExportError(f"{folder}: cannot be created ({exc.strerror or exc})") from None
    return missing


def _remove_empty(folders: Sequence[Path]) -> None:
    for d in folders:
        try:
            d.rmdir()
        except OSError:
            return


_RENAME_EXCHANGE = 2
_AT_FDCWD = -100


def _exchange(a: Path, b: Path) -> bool:
    """Swap folders ``a`` and ``b`` in one step (Linux ``renameat2(RENAME_EXCHANGE)``);
    False where the platform or file system cannot."""
    import ctypes

    try:
        libc = ctypes.CDLL(None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return False
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    rc = fn(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE)
    if rc == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.EINVAL, errno.ENOSYS, errno.EOPNOTSUPP):
        return False
    raise OSError(err, os.strerror(err), str(b))


def commit_series(stage: Path, directory: Path, prefix: str = "frame") -> None:
    """Replace the series in ``directory`` by the complete one in ``stage``, in one step.

    Everything in ``directory`` that is not a file of a series with ``prefix`` (the user's
    other files, other outputs of this run, temporaries still being written) stays. Regular
    files are hard-linked into ``stage`` first, so the swap itself carries them and no moment
    lacks them; folders (and files that cannot be linked) are moved back right after the
    swap. Where folders cannot be swapped atomically, the old folder is renamed aside and the
    new one renamed in; a run killed between the two leaves both, and :func:`recover_staging`
    puts the old one back on the next run. Interrupting signals are held back throughout.
    """
    with signals_held():
        if not directory.exists():
            os.rename(stage, directory)
            return
        for entry in directory.iterdir():
            if is_series_name(entry.name, prefix) or (stage / entry.name).exists():
                continue
            with contextlib.suppress(OSError):
                if entry.is_symlink():
                    os.symlink(os.readlink(entry), stage / entry.name)
                elif entry.is_file():
                    os.link(entry, stage / entry.name)
        if _exchange(stage, directory):
            old = stage
        else:
            old = directory.parent / (stage.name[: -len(STAGE_SUFFIX)] + OLD_SUFFIX)
            os.rename(directory, old)
            os.rename(stage, directory)
        _move_back(old, directory, prefix)
        shutil.rmtree(old, ignore_errors=True)


def _move_back(old: Path, directory: Path, prefix: str) -> None:
    """Move what is not part of the old series from ``old`` into ``directory`` (unless there)."""
    for entry in list(old.iterdir()):
        if is_series_name(entry.name, prefix):
            continue
        target = directory / entry.name
        if not (target.exists() or target.is_symlink()):
            os.rename(entry, target)


def _target_of(folder: Path) -> tuple[Path, str] | None:
    """(target folder, suffix) of a staging or old-series folder of ours, else None."""
    m = _TMP_NAME_RE.match(folder.name)
    if m is None:
        return None
    tail = folder.name[m.end() :]
    for suffix in (STAGE_SUFFIX, OLD_SUFFIX):
        if tail.endswith(suffix) and len(tail) > len(suffix):
            return folder.parent / tail[: -len(suffix)], suffix
    return None


def recover_staging(folder: Path) -> None:
    """Undo what a killed commit left half done, before the leftover ``folder`` is removed.

    An old-series folder whose target is missing (killed between the two renames) is put
    back whole; otherwise whatever of the user's a killed commit had not yet moved back is
    moved into the target. Files of the series are never moved: the leftover's copy of the
    series is discarded, the target's is kept.
    """
    found = _target_of(folder)
    if found is None:
        return
    target, suffix = found
    if not target.exists():
        if suffix == OLD_SUFFIX:
            os.rename(folder, target)
            folder.mkdir()  # the caller removes this now empty leftover
        return
    if target.is_dir():
        for entry in list(folder.iterdir()):
            if re.fullmatch(r".+(_\d+\.(?:vtp|stl)|\.pvd|\.vtkhdf)", entry.name):
                continue
            dest = target / entry.name
            if not (dest.exists() or dest.is_symlink()):
                with contextlib.suppress(OSError):
                    os.rename(entry, dest)


def frame_times(n_frames: int, fps: float, start: float = 0.0) -> list[float]:
    """``n_frames`` times ``start + k / fps`` (a convenience for callers of the series writer)."""
    if n_frames < 0 or not (math.isfinite(fps) and fps > 0):
        raise ExportError("frame count must be >= 0 and fps positive")
    return [start + k / fps for k in range(n_frames)]
