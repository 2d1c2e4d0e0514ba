"""Reading a measured series: a folder of frames, a ParaView ``.pvd``, or a list of files.

Every frame is read by :func:`medideform.io.meshes.load_mesh` (so any mesh format the program
opens works); all frames must have the same vertex count, the same vertex order and the same
triangles, since vertex ``i`` of frame ``k`` is the same material point.
"""

from __future__ import annotations

import os
import re
import xml.etree.ElementTree as ET
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from medideform.errors import MedideformError
from medideform.formats import MESH_READ_SUFFIXES

#: File endings read as frames when SERIES is a folder.
FRAME_SUFFIXES = MESH_READ_SUFFIXES
#: Frames read at once (threads).
READ_THREADS = 2
#: A series needs at least this many frames (frame 0 and one other).
MIN_FRAMES = 2
#: Trailing frame number of a file stem (``patient1_LV_012`` -> ``patient1_LV_``, 12).
_NUMBERED = re.compile(r"^(.*?)(\d+)$")


@dataclass
class Series:
    """Frames of one surface over one cycle.

    Attributes
    ----------
    frames : (F, N, 3) float64, vertices per frame
    faces : (M, 3) int64, the triangles (identical in every frame)
    paths : list of Path, one per frame
    """

    frames: NDArray[np.float64]
    faces: NDArray[np.int64]
    paths: list[Path]


def _natural_key(path: Path) -> tuple:
    return tuple(int(t) if t.isdigit() else t for t in re.split(r"(\d+)", path.name))


def series_paths(sources: Sequence[str | Path]) -> list[Path]:
    """The frame files named by ``sources`` (one folder, one ``.pvd``, or files), in order.

    Raises
    ------
    MedideformError
        Missing paths, an empty folder, or a folder holding several numbered series.
    """
    items = [Path(s) for s in sources]
    if not items:
        raise MedideformError("give a folder of frames, a .pvd or the frame files")
    for p in items:
        if not p.exists():
            raise MedideformError(f"{p}: no such file or folder")
    if len(items) == 1 and items[0].is_dir():
        return _folder(items[0])
    if len(items) == 1 and items[0].suffix.lower() == ".pvd":
        return _pvd(items[0])
    for p in items:
        if p.is_dir():
            raise MedideformError(f"{p}: is a folder; give one folder alone, or only files")
    return items


def _folder(folder: Path) -> list[Path]:
    files = sorted(
        (p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in FRAME_SUFFIXES),
        key=_natural_key,
    )
    if not files:
        raise MedideformError(f"{folder}: holds no mesh files ({', '.join(FRAME_SUFFIXES)})")
    groups: dict[str, list[Path]] = {}
    for p in files:
        m = _NUMBERED.match(p.stem)
        groups.setdefault(m.group(1) if m else p.stem, []).append(p)
    if len(groups) > 1:
        names = ", ".join(f"{k}* ({len(v)})" for k, v in sorted(groups.items()))
        raise MedideformError(
            f"{folder}: holds {len(groups)} series ({names}); give one of them as files, "
            f"e.g. {folder}/{sorted(groups)[0]}*"
        )
    return files


def _pvd(path: Path) -> list[Path]:
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError) as exc:
        raise MedideformError(f"{path}: not a readable ParaView collection ({exc})") from None
    entries = []
    for ds in root.iter("DataSet"):
        name = ds.get("file")
        if not name:
            continue
        try:
            t = float(ds.get("timestep", len(entries)))
        except ValueError:
            raise MedideformError(
                f"{path}: timestep {ds.get('timestep')!r} is not a number"
            ) from None
        entries.append((t, path.parent / name))
    if not entries:
        raise MedideformError(f"{path}: lists no DataSet files")
    entries.sort(key=lambda e: e[0])
    for _, p in entries:
        if not p.is_file():
            raise MedideformError(f"{path}: lists {p.name}, which does not exist")
    return [p for _, p in entries]


def read_series(
    sources: Sequence[str | Path], progress: Callable[[int, int], bool] | None = None
) -> Series:
    """Read every frame, checking that vertex count, order (triangles) agree with frame 0.

    Raises
    ------
    MedideformError
        One line naming the frame that differs, or the unreadable file.
    """
    from medideform.io.meshes import load_mesh

    paths = series_paths(sources)
    if len(paths) < MIN_FRAMES:
        raise MedideformError(f"a series needs at least {MIN_FRAMES} frames, got {len(paths)}")
    frames: list[tuple[np.ndarray, np.ndarray]] = []
    # Loading a frame is mostly numpy sorting and a sandboxed reader process, both outside
    # the GIL: two threads read a 100k-vertex series almost twice as fast on two cores.
    pool = ThreadPoolExecutor(max_workers=max(1, min(READ_THREADS, os.cpu_count() or 1)))
    pending = [pool.submit(load_mesh, p) for p in paths]
    try:
        for k, p in enumerate(paths):
            _check_frame(k, p, pending[k].result(), paths, frames)
            if progress is not None and progress(k + 1, len(paths)) is False:
                from medideform.core.errors import CancelledError

                raise CancelledError("cancelled")
    finally:
        for f in pending:
            f.cancel()
        pool.shutdown(wait=True)
    return Series(
        frames=np.stack([f[0] for f in frames]), faces=np.asarray(frames[0][1]), paths=paths
    )


def _check_frame(k: int, p: Path, mesh, paths: list[Path], frames: list) -> None:
    """Append frame ``k`` as (points, faces) after checking it against frame 0."""
    if frames:
        first_points, faces = frames[0]
        if len(mesh.points) != len(first_points):
            raise MedideformError(
                f"frame {k} ({p.name}) has {len(mesh.points)} vertices, frame 0 "
                f"({paths[0].name}) has {len(first_points)}: every frame needs the same vertices"
            )
        if mesh.faces.shape != faces.shape or not np.array_equal(mesh.faces, faces):
            raise MedideformError(
                f"frame {k} ({p.name}) connects its vertices differently from frame 0 "
                f"({paths[0].name}): the vertex order must be the same in every frame"
            )
    frames.append((mesh.points, mesh.faces))
