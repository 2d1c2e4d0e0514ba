"""Frame-series export: one mesh file per frame (VTP or STL), plus a time index for ParaView.

Every frame has the same faces and the same vertex order, so a CFD/FSI user can follow each
vertex through time. Files are ``<prefix>_<zero-padded index>.<fmt>``. A time index lists
them with their times in seconds, which ParaView plays as an animation: for VTP a
``<prefix>.pvd`` collection; for STL a ``<prefix>.stl.series`` file (ParaView's JSON file-series
index), because ParaView's ``.pvd`` reader opens only VTK XML files. VTP frames also carry
point ``Normals`` and, given the rest pose, a ``displacement`` vector per vertex (frame minus
rest, in the mesh's unit: mm). Each file is written atomically. A cancelled or failed export removes the files of
this series it already wrote, so the folder never holds half a series of ours.

This module talks to VTK directly (no dependency on :mod:`medideform.io.meshes`) because it
writes one fixed topology many times: the polydata is built once and only its points change.
"""

from __future__ import annotations

import json
import math
import os
import xml.etree.ElementTree as ET
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from medideform.errors import Cancelled, ExportError
from medideform.io.atomic import atomic_path, same_file, write_bytes_atomic

FORMATS = ("vtp", "stl")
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


def series_index_path(directory: str | os.PathLike, prefix: str = "frame",
                      fmt: str = "vtp") -> Path:
    """The time index :func:`write_frame_series` writes: ``.pvd`` (VTP) or ``.stl.series`` (STL)."""
    if str(fmt).lower().lstrip(".") == "vtp":
        return pvd_path(directory, prefix)
    return Path(directory) / f"{prefix}.{str(fmt).lower().lstrip('.')}{SERIES_SUFFIX}"


def write_series_index(path: str | os.PathLike, files: Sequence[str | os.PathLike],
                       times: Sequence[float]) -> None:
    """Write ParaView's JSON file-series index (``*.stl.series``) listing ``files`` at ``times``.

    ParaView opens ``NAME.stl.series`` with the reader of ``.stl`` and plays the files at the
    given times (seconds); entries are relative to the index's folder.
    """
    path = Path(path)
    t = _check_times(times)
    if len(files) != len(t):
        raise ExportError(f"{len(files)} files but {len(t)} time values")
    base = os.path.abspath(path.parent)
    entries = [{"name": Path(os.path.relpath(os.path.abspath(f), base)).as_posix(),
                "time": float(ti)} for f, ti in zip(files, t, strict=True)]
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


def write_pvd(path: str | os.PathLike, files: Sequence[str | os.PathLike],
              times: Sequence[float]) -> None:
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
        ET.SubElement(coll, "DataSet", timestep=repr(float(ti)), group="", part="0",
                      file=Path(ref).as_posix())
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


_ZLIB_LEVEL = 1


def _polydata(points: NDArray, faces: NDArray):
    from vtkmodules.util.numpy_support import numpy_to_vtk, numpy_to_vtkIdTypeArray
    from vtkmodules.vtkCommonCore import vtkPoints
    from vtkmodules.vtkCommonDataModel import vtkCellArray, vtkPolyData

    pts = vtkPoints()
    pts.SetData(numpy_to_vtk(points, deep=True))
    cells = vtkCellArray()
    offsets = np.arange(0, 3 * len(faces) + 1, 3, dtype=np.int64)
    cells.SetData(numpy_to_vtkIdTypeArray(offsets, deep=True),
                  numpy_to_vtkIdTypeArray(faces.reshape(-1).copy(), deep=True))
    poly = vtkPolyData()
    poly.SetPoints(pts)
    poly.SetPolys(cells)
    return poly


def _set_points(poly, points: NDArray) -> None:
    from vtkmodules.util.numpy_support import numpy_to_vtk

    poly.GetPoints().SetData(numpy_to_vtk(points, deep=True))
    poly.Modified()


def _set_point_arrays(poly, points: NDArray, normals, rest: NDArray | None) -> None:
    """Point normals of this frame and, with a rest pose, its displacement from rest."""
    from vtkmodules.util.numpy_support import numpy_to_vtk

    n = numpy_to_vtk(np.ascontiguousarray(normals(points)), deep=True)
    n.SetName(NORMALS_ARRAY)
    poly.GetPointData().SetNormals(n)
    if rest is not None:
        d = numpy_to_vtk(np.ascontiguousarray(points - rest), deep=True)
        d.SetName(DISPLACEMENT_ARRAY)
        poly.GetPointData().AddArray(d)


def _write_one(poly, target: Path, fmt: str, header: str) -> None:
    if fmt == "vtp":
        from vtkmodules.vtkIOXML import vtkXMLPolyDataWriter

        writer = vtkXMLPolyDataWriter()
        writer.SetDataModeToAppended()
        writer.SetCompressorTypeToZLib()
        # Level 1: half the time of the default level 5 on a 100k-vertex frame (61 vs 125 ms
        # here) for 4% more bytes; export was the largest per-frame cost of a recording.
        writer.SetCompressionLevel(_ZLIB_LEVEL)
    else:
        from vtkmodules.vtkIOGeometry import vtkSTLWriter

        writer = vtkSTLWriter()
        writer.SetFileTypeToBinary()
        writer.SetHeader(header[:_STL_HEADER_BYTES])
    with atomic_path(target) as tmp:
        writer.SetFileName(str(tmp))
        writer.SetInputData(poly)
        ok = writer.Write()
        # VTK reports write failures (disk full, permissions) only through its log.
        if ok != 1 or writer.GetErrorCode() != 0 or tmp.stat().st_size == 0:
            raise ExportError(f"{target}: cannot be written (VTK error {writer.GetErrorCode()})")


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
    rest: ArrayLike | None = None,
) -> list[Path]:
    """Write one mesh file per frame and a time index (:func:`series_index_path`).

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
    fmt : {"vtp", "stl"}
    prefix : str
        File-name prefix.
    progress : callable(done, total) -> bool, optional
        Called after each file; returning False cancels.
    protect : sequence of path-like
        Files that must never be overwritten (e.g. the input mesh).
    rest : (N, 3) float, optional
        The rest pose: VTP frames then carry a ``displacement`` vector array (frame - rest).
        VTP frames always carry point ``Normals``.

    Returns
    -------
    list of Path
        The frame files, in time order (the time index is at :func:`series_index_path`).

    Raises
    ------
    Cancelled
        ``progress`` returned False; this series' files written so far are removed.
    ExportError
        Bad arguments or a file that cannot be written; likewise nothing of this series stays.
    """
    fmt = str(fmt).lower().lstrip(".")
    if fmt not in FORMATS:
        raise ExportError(f"frame series format {fmt!r} must be 'vtp' or 'stl'")
    if not prefix or any(ch in prefix for ch in "/\\\0") or prefix in (".", ".."):
        raise ExportError(f"frame file prefix {prefix!r} must be a plain file name")
    t = _check_times(times)
    total = len(t)
    if total == 0:
        raise ExportError("no frames to export")
    tri = _check_faces(faces)
    directory = Path(directory)
    if directory.exists() and not directory.is_dir():
        raise ExportError(f"{directory}: exists and is not a folder")
    targets = [directory / frame_name(prefix, i, total, fmt) for i in range(total)]
    index = series_index_path(directory, prefix, fmt)
    rest_pts = None
    if rest is not None:
        rest_pts = np.asarray(rest, dtype=np.float64)
        if rest_pts.ndim != 2 or rest_pts.shape[1] != 3:
            raise ExportError(f"the rest pose must be an (N, 3) array, got shape {rest_pts.shape}")
    for target in [*targets, index]:
        if any(same_file(target, p) for p in protect):
            raise ExportError(f"{target.name}: refusing to overwrite an input file")
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ExportError(f"{directory}: cannot be created ({exc.strerror or exc})") from None

    written: list[Path] = []
    poly = None
    normals = None
    try:
        it = iter(frames)
        for i, target in enumerate(targets):
            try:
                frame = next(it)
            except StopIteration:
                raise ExportError(f"only {i} frames were given for {total} time values") from None
            p = np.asarray(frame, dtype=np.float64)
            if poly is None:
                if p.ndim != 2 or p.shape[1] != 3 or len(p) == 0:
                    raise ExportError(f"frame 0 must be an (N, 3) array, got shape {p.shape}")
                if tri.min() < 0:
                    raise ExportError(f"faces hold a negative vertex index {int(tri.min())}")
                if tri.max() >= len(p):
                    raise ExportError(
                        f"faces reference vertex {int(tri.max())} but frames have "
                        f"{len(p)} vertices"
                    )
                if rest_pts is not None and rest_pts.shape != p.shape:
                    raise ExportError(f"the rest pose has {len(rest_pts)} points but frames "
                                      f"have {len(p)}")
                poly = _polydata(np.ascontiguousarray(p), tri)
                if fmt == "vtp":
                    from medideform.core.normals import NormalsMaker

                    normals = NormalsMaker(tri, len(p))
            elif p.shape != (poly.GetNumberOfPoints(), 3):
                raise ExportError(
                    f"frame {i} has shape {p.shape} but frame 0 has "
                    f"{poly.GetNumberOfPoints()} points; the topology must not change"
                )
            else:
                _set_points(poly, np.ascontiguousarray(p))
            if not np.isfinite(p).all():
                raise ExportError(f"frame {i} has non-finite vertex positions")
            if normals is not None:
                _set_point_arrays(poly, p, normals, rest_pts)
            _write_one(poly, target, fmt, f"medideform {prefix} {i} t={t[i]:.6g}s SPACE=LPS")
            written.append(target)
            if progress is not None and progress(i + 1, total) is False:
                raise Cancelled(f"frame export cancelled; the {len(written)} files written "
                                "were removed")
        if fmt == "vtp":
            write_pvd(index, targets, t)
        else:
            write_series_index(index, targets, t)
    except BaseException as exc:
        for f in written:
            try:
                f.unlink()
            except OSError:
                pass
        if isinstance(exc, OSError) and not isinstance(exc, ExportError):
            raise ExportError(f"{directory}: frame export failed ({exc.strerror or exc})") from None
        raise
    return written


def frame_times(n_frames: int, fps: float, start: float = 0.0) -> list[float]:
    """``n_frames`` times ``start + k / fps`` (a convenience for callers of the series writer)."""
    if n_frames < 0 or not (math.isfinite(fps) and fps > 0):
        raise ExportError("frame count must be >= 0 and fps positive")
    return [start + k / fps for k in range(n_frames)]
