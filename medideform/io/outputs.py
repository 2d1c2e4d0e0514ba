"""Plan a command's outputs before anything is written: distinct, writable, room enough.

Every command that writes files (``animate``, ``weights``, ``convert``) lists its inputs and
its outputs in an :class:`OutputPlan` and calls :meth:`OutputPlan.check` before it starts the
work. Any conflict is one line (an :class:`~medideform.errors.ExportError`) and nothing has been
written: the same file named twice, an output over an input, a file inside a frame series'
names, a folder that cannot be created or written, a disk without room for the estimate.

Registering a new output is one line in the command::

    plan.output("--controls-out", args.controls_out, bytes=controls_bytes(n_controls))
    plan.output("--trajectory-out", args.trajectory_out, bytes=csv_bytes(frames, columns=7))

``kind="series"`` marks a folder of frames (written through a staging folder beside it, see
:mod:`medideform.io.series`); every other output is one file written atomically.

Memory is budgeted the same way: :func:`check_weights_memory` refuses a weight matrix that
cannot fit, with the estimate, before it is allocated.
"""

from __future__ import annotations

import os
import shutil
from dataclasses import dataclass
from pathlib import Path

from medideform.errors import ExportError, MedideformError
from medideform.io.atomic import make_temp_file, same_file, sweep_stale

#: Kinds of output.
KINDS = ("file", "series")
#: Bytes per pixel per frame of an H.264 video at our CRF (rendered scenes: a large flat
#: background; measured 0.01-0.04 here, so this is a generous estimate).
MP4_BYTES_PER_PIXEL = 0.05
#: Bytes per pixel per frame of a GIF (8-bit palette, LZW; at most about one byte).
GIF_BYTES_PER_PIXEL = 0.6
#: Bytes of one metrics CSV row (7 numbers of at most 13 characters, commas).
CSV_ROW_BYTES = 100
#: Fixed bytes of a VTP frame beyond its arrays (XML header, array descriptors).
VTP_HEADER_BYTES = 2048
#: Bytes per listed frame in a ``.pvd``.
PVD_ENTRY_BYTES = 100
#: A weight matrix may use at most this fraction of the memory available.
MEMORY_FRACTION = 0.8


def _human(n: float) -> str:
    for unit in ("bytes", "kB", "MB", "GB", "TB"):
        if abs(n) < 1000 or unit == "TB":
            return f"{n:.0f} {unit}" if unit == "bytes" else f"{n:.1f} {unit}"
        n /= 1000
    return f"{n:.1f} TB"


def format_bytes(n: float) -> str:
    """``58.3 GiB`` / ``120 MiB``: a memory size as a user reads it."""
    return f"{n / 1024**3:.1f} GiB" if n >= 1024**3 else f"{n / 1024**2:.0f} MiB"


# ------------------------------------------------------------------------------- estimates
def series_bytes(n_points: int, n_faces: int, frames: int, fmt: str = "vtp") -> int:
    """Bytes a frame series of ``frames`` meshes takes (uncompressed VTP: a mild overestimate;
    binary STL: exact)."""
    if fmt == "stl":
        per = 84 + 50 * n_faces
        return per * frames
    if fmt == "vtkhdf":
        # Topology once (int64), then points, normals (float32) and displacement per step.
        return VTP_HEADER_BYTES + 32 * n_faces + 60 * n_points * frames + PVD_ENTRY_BYTES * frames
    per = VTP_HEADER_BYTES + 24 * n_points + 32 * n_faces
    return per * frames + PVD_ENTRY_BYTES * frames


def mesh_bytes(n_points: int, n_faces: int) -> int:
    """Rough bytes of one mesh file (the larger of binary STL and uncompressed VTP/PLY)."""
    return max(84 + 50 * n_faces, VTP_HEADER_BYTES + 24 * n_points + 32 * n_faces)


def video_bytes(size: tuple[int, int], frames: int, fmt: str = "mp4") -> int:
    """Rough bytes of a ``size`` video of ``frames`` frames."""
    rate = GIF_BYTES_PER_PIXEL if fmt == "gif" else MP4_BYTES_PER_PIXEL
    return int(size[0] * size[1] * rate * frames) + 4096


def csv_bytes(rows: int, row_bytes: int = CSV_ROW_BYTES) -> int:
    """Bytes of a CSV of ``rows`` rows."""
    return row_bytes * (rows + 1)


def matrix_bytes(n_rows: int, n_cols: int, itemsize: int = 8) -> int:
    """Bytes of an (n_rows, n_cols) float matrix (in memory, or as .npy)."""
    return int(n_rows) * int(n_cols) * itemsize


# ----------------------------------------------------------------------------------- memory
def available_memory() -> int | None:
    """Bytes this process may still allocate: MemAvailable, capped by a cgroup limit; None
    where unknown."""
    avail = None
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    avail = int(line.split()[1]) * 1024
                    break
    except (OSError, ValueError, IndexError):
        pass
    if avail is None:
        try:
            avail = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (ValueError, OSError, AttributeError):
            return None
    for path, usage in (
        ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory.current"),
        (
            "/sys/fs/cgroup/memory/memory.limit_in_bytes",
            "/sys/fs/cgroup/memory/memory.usage_in_bytes",
        ),
    ):
        try:
            limit = Path(path).read_text().strip()
            used = int(Path(usage).read_text().strip())
        except (OSError, ValueError):
            continue
        if limit.isdigit() and int(limit) < 1 << 60:
            avail = min(avail, max(0, int(limit) - used))
        break
    return avail


def check_weights_memory(n_points: int, n_controls: int) -> int:
    """Refuse (one line) a weight matrix that cannot fit in memory; returns its bytes.

    Raises
    ------
    MedideformError
        The (n_points, n_controls) float64 matrix needs more than ``MEMORY_FRACTION`` of the
        memory available.
    """
    need = matrix_bytes(n_points, n_controls)
    avail = available_memory()
    if avail is not None and need > MEMORY_FRACTION * avail:
        raise MedideformError(
            f"the weights of {n_points} vertices x {n_controls} control points need about "
            f"{format_bytes(need)} of memory, {format_bytes(avail)} available; "
            "use fewer control points (or --decimate the mesh)"
        )
    return need


# ------------------------------------------------------------------------------------- plan
@dataclass(frozen=True)
class Output:
    """One planned output: the flag that asked for it, its path, its kind and estimated size."""

    flag: str
    path: Path
    kind: str = "file"
    bytes: int = 0
    prefix: str = "frame"


def _resolved(p: Path) -> Path:
    return Path(os.path.realpath(os.path.abspath(p)))


def _existing_ancestor(p: Path) -> Path:
    q = p
    while not q.exists() and q != q.parent:
        q = q.parent
    return q


class OutputPlan:
    """The inputs and outputs of one run, checked together before any output is written."""

    def __init__(self) -> None:
        self.inputs: list[tuple[str, Path]] = []
        self.outputs: list[Output] = []

    def input(self, label: str, path: str | os.PathLike | None) -> None:
        """Register an input file (``label`` names it in messages, e.g. "the mesh")."""
        if path is not None:
            self.inputs.append((label, Path(path)))

    def output(
        self,
        flag: str,
        path: str | os.PathLike | None,
        kind: str = "file",
        *,
        bytes: int = 0,
        prefix: str = "frame",
    ) -> None:
        """Register an output (ignored when ``path`` is None: the flag was not given)."""
        if path is None:
            return
        if kind not in KINDS:
            raise ValueError(f"unknown output kind {kind!r}")
        self.outputs.append(Output(flag, Path(path), kind, int(bytes), prefix))

    # ------------------------------------------------------------------------------ checks
    def check(self) -> None:
        """Raise :class:`ExportError` (one line) on the first conflict; then remove our stale
        temporaries from the output folders (provably a killed run's, see
        :func:`medideform.io.atomic.sweep_stale`)."""
        for out in self.outputs:
            self._check_shape(out)
        for out in self.outputs:
            self._check_inputs(out)
        for i, a in enumerate(self.outputs):
            for b in self.outputs[i + 1 :]:
                self._check_pair(a, b)
        for out in self.outputs:
            self._check_writable(out)
        self._check_space()
        for folder in {self._folder(o) for o in self.outputs}:
            sweep_stale(folder)
        for o in self.outputs:
            if o.kind == "series" and o.path.is_dir():
                sweep_stale(o.path)

    @staticmethod
    def _folder(out: Output) -> Path:
        # A series' staging folder is made beside it, so its parent is where we write.
        return _resolved(out.path).parent

    def _check_shape(self, out: Output) -> None:
        p = out.path
        if out.kind == "file" and p.is_dir():
            raise ExportError(f"{out.flag} {p}: is a folder; give a file name")
        if out.kind == "series" and p.exists() and not p.is_dir():
            raise ExportError(f"{out.flag} {p}: exists and is not a folder")
        if out.kind == "series":
            from medideform.io.series import check_series_folder

            try:
                check_series_folder(_resolved(p))
            except ExportError as exc:
                raise ExportError(f"{out.flag} {exc}") from None
        anc = _existing_ancestor(_resolved(p).parent)
        if not anc.is_dir():
            raise ExportError(f"{out.flag} {p}: {anc} is a file, not a folder")

    def _check_inputs(self, out: Output) -> None:
        r = _resolved(out.path)
        for label, q in self.inputs:
            rq = _resolved(q)
            if out.kind == "file" and (r == rq or same_file(out.path, q)):
                raise ExportError(
                    f"{out.flag} {out.path}: is {label}, an input; choose another name"
                )
            if out.kind == "series" and (r == rq or self._in_series(out, q)):
                raise ExportError(
                    f"{out.flag} {out.path}: would replace {label} ({q.name}), "
                    "an input; export the frames elsewhere"
                )

    @staticmethod
    def _in_series(series: Output, p: Path) -> bool:
        """True when ``p`` is (or would be) one of the series' files."""
        from medideform.io.series import is_series_name

        parent = _resolved(p).parent
        folder = _resolved(series.path)
        same = parent == folder or (
            parent.is_dir() and folder.is_dir() and same_file(parent, folder)
        )
        return same and is_series_name(p.name, series.prefix)

    def _check_pair(self, a: Output, b: Output) -> None:
        ra, rb = _resolved(a.path), _resolved(b.path)
        if ra == rb or same_file(a.path, b.path):
            raise ExportError(
                f"{a.flag} {a.path} and {b.flag} {b.path} name the same "
                "file; give each output its own name"
            )
        for s, f in ((a, b), (b, a)):
            if s.kind == "series" and f.kind == "file" and self._in_series(s, f.path):
                raise ExportError(
                    f"{f.flag} {f.path}: is a file of the frame series "
                    f"{s.flag} {s.path} writes; choose another name"
                )

    def _check_writable(self, out: Output) -> None:
        folder = self._folder(out)
        anc = _existing_ancestor(folder)
        probes = [anc]
        if out.kind == "series" and out.path.is_dir():
            probes.append(_resolved(out.path))  # its files are linked and it is renamed
        for d in probes:
            try:
                make_temp_file(d, "probe").unlink()
            except OSError as exc:
                what = "cannot be created in" if d != folder else "cannot be written in"
                raise ExportError(
                    f"{out.flag} {out.path}: {what} {d} ({exc.strerror or exc})"
                ) from None

    def _check_space(self) -> None:
        by_dev: dict[int, tuple[Path, int, list[str]]] = {}
        for out in self.outputs:
            if out.bytes <= 0:
                continue
            anc = _existing_ancestor(self._folder(out))
            try:
                dev = os.stat(anc).st_dev
            except OSError:
                continue
            where, total, flags = by_dev.get(dev, (anc, 0, []))
            by_dev[dev] = (where, total + out.bytes, [*flags, out.flag])
        for where, need, flags in by_dev.values():
            try:
                free = shutil.disk_usage(where).free
            except OSError:
                continue
            if need > free:
                raise ExportError(
                    f"{' + '.join(flags)}: need about {_human(need)} but only "
                    f"{_human(free)} is free in {where}; free some space or "
                    "write elsewhere"
                )
