"""A frame series as one transient VTKHDF file: the topology once, points and arrays per step.

VTKHDF is VTK's HDF5 layout (``vtkHDFReader``; ParaView 5.12 and later open ``.vtkhdf``
files and play their time steps). A transient ``PolyData`` concatenates every step's points
and point arrays along their first axis and says in ``/VTKHDF/Steps`` where each step starts;
a step whose cell offsets repeat the previous step's reuses its cells, so a fixed-topology
series stores its triangles once (VTK's spec calls this a static mesh). A 100k-vertex frame
then costs its points, normals and displacement (60 bytes a vertex) instead of the 92 of a VTP
frame that repeats the topology, and the triangles cost nothing after the first step.

The file is laid out by h5py (groups, attributes, topology, step tables) with the per-step
datasets contiguous and allocated up front, unfilled; the steps' bytes are then written
straight from the callers' numpy buffers at their offsets in the file (``os.pwrite``), the
cost of writing the same bytes with numpy, where h5py's hyperslab writes took ~1.7x that.
Contiguous HDF5 data carry no checksum, so these are plain HDF5 files to any reader.

Layout (VTKHDF 2.0, the first version with transient PolyData; ``vtkHDFWriter`` writes the
same groups)::

    /VTKHDF                 Version = [2, 0], Type = "PolyData"
      NumberOfPoints        (T,)        N per step
      Points                (T*N, 3)    float64, step k at rows k*N ...
      Polygons/             NumberOfCells (T,) = M, NumberOfConnectivityIds (T,) = 3M,
                            Offsets (M+1,), Connectivity (3M,): stored once
      Vertices/, Lines/, Strips/   empty (zero cells per step)
      PointData/<name>      (T*N, C)    per step, "Attribute" = "Normals" for the normals
      FieldData/<name>      one string (SPACE, UNITS), shared by every step
      Steps/                NSteps = T; Values (T,) seconds; PartOffsets = k; NumberOfParts = 1;
                            PointOffsets = k*N; CellOffsets, ConnectivityIdOffsets (T, 4) = 0;
                            PointDataOffsets/<name> = k*N; FieldDataOffsets/<name> = 0,
                            FieldDataSizes/<name> (T, 2) = (1 component, 1 tuple)
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from medideform.errors import ExportError

#: File suffix ParaView and VTK's reader recognise.
SUFFIX = ".vtkhdf"
#: VTKHDF 2.0 introduced transient PolyData; later minors only add other types and attributes.
VERSION = (2, 0)
#: PolyData's four cell groups, in the order of the steps' (T, 4) offset tables.
CELL_GROUPS = ("Vertices", "Lines", "Polygons", "Strips")


def pwrite_all(fd: int, data: memoryview, offset: int) -> None:
    """Write all of ``data`` at ``offset`` of ``fd`` (``pwrite`` may write less than asked;
    where there is no ``pwrite``, as on Windows, a seek then writes, from one thread only)."""
    done = 0
    while done < len(data):
        if hasattr(os, "pwrite"):
            done += os.pwrite(fd, data[done:], offset + done)
        else:  # Windows
            os.lseek(fd, offset + done, os.SEEK_SET)
            done += os.write(fd, data[done:])


def _int64(values) -> NDArray[np.int64]:
    return np.ascontiguousarray(values, dtype=np.int64)


class VtkHdfSeries:
    """Writes one transient VTKHDF PolyData file, one step at a time.

    Parameters
    ----------
    path : path-like
        The file (a new one; the series writer puts it in its staging folder).
    faces : (M, 3) int
        Triangles shared by every step.
    n_points : int
        Vertices per step.
    times : sequence of float, length T
        Step times in seconds.
    arrays : sequence of (name, dtype, components, attribute or None)
        The per-step point arrays after the points, in the order :meth:`write` takes them;
        ``attribute`` marks a special meaning for VTK (``"Normals"``).
    field : mapping of str to str
        String field arrays stored once for every step (``SPACE``, ``UNITS``).
    """

    def __init__(
        self,
        path: str | os.PathLike,
        faces: NDArray[np.int64],
        n_points: int,
        times: Sequence[float],
        arrays: Sequence[tuple[str, type, int, str | None]] = (),
        field: Mapping[str, str] | None = None,
    ) -> None:
        import h5py

        self.path = Path(path)
        self.n_points = int(n_points)
        t = np.asarray(times, dtype=np.float64).reshape(-1)
        self.n_steps = len(t)
        steps = np.arange(self.n_steps, dtype=np.int64)
        tri = _int64(faces).reshape(-1)
        n_faces = len(tri) // 3
        every = np.ones(self.n_steps, dtype=np.int64)
        # Per-step bulk data: contiguous, allocated now and never filled, so each step's
        # bytes go to a fixed offset in the file.
        dcpl = h5py.h5p.create(h5py.h5p.DATASET_CREATE)
        dcpl.set_alloc_time(h5py.h5d.ALLOC_TIME_EARLY)
        dcpl.set_fill_time(h5py.h5d.FILL_TIME_NEVER)
        #: (file offset, bytes per step, dtype, components) of points then each array.
        self._slots: list[tuple[int, int, np.dtype, int]] = []
        try:
            with h5py.File(self.path, "w") as f:
                root = f.create_group("VTKHDF")
                root.attrs["Version"] = np.asarray(VERSION, dtype=np.int64)
                # A fixed-length ASCII string, as vtkHDFWriter stores it.
                root.attrs["Type"] = np.bytes_(b"PolyData")
                root.create_dataset("NumberOfPoints", data=every * self.n_points)
                self._bulk(root, "Points", np.float64, 3, dcpl)
                for name in CELL_GROUPS:
                    g = root.create_group(name)
                    mine = name == "Polygons"
                    g.create_dataset("NumberOfCells", data=every * (n_faces if mine else 0))
                    g.create_dataset(
                        "NumberOfConnectivityIds", data=every * (3 * n_faces if mine else 0)
                    )
                    g.create_dataset(
                        "Offsets", data=np.arange(0, 3 * n_faces + 1, 3) if mine else _int64([0])
                    )
                    g.create_dataset("Connectivity", data=tri if mine else _int64([]))
                pdata = root.create_group("PointData")
                root.create_group("CellData")
                fdata = root.create_group("FieldData")
                st = root.create_group("Steps")
                st.attrs["NSteps"] = np.int64(self.n_steps)
                st.create_dataset("Values", data=t)
                st.create_dataset("PartOffsets", data=steps)
                st.create_dataset("NumberOfParts", data=every)
                st.create_dataset("PointOffsets", data=steps * self.n_points)
                # Every step reads the one stored topology: the static-mesh form of the spec.
                zeros = np.zeros((self.n_steps, len(CELL_GROUPS)), dtype=np.int64)
                st.create_dataset("CellOffsets", data=zeros)
                st.create_dataset("ConnectivityIdOffsets", data=zeros)
                pofs = st.create_group("PointDataOffsets")
                st.create_group("CellDataOffsets")
                fofs = st.create_group("FieldDataOffsets")
                fsizes = st.create_group("FieldDataSizes")
                for name, dtype, comps, attribute in arrays:
                    ds = self._bulk(pdata, name, dtype, comps, dcpl)
                    if attribute:
                        ds.attrs["Attribute"] = np.bytes_(attribute.encode("ascii"))
                    pofs.create_dataset(name, data=steps * self.n_points)
                for name, value in (field or {}).items():
                    # Variable-length ASCII, as vtkHDFWriter stores strings: VTK's reader has
                    # no conversion from HDF5's UTF-8 strings (it fails, then crashes).
                    fdata.create_dataset(
                        name, data=[value.encode("ascii")], dtype=h5py.string_dtype("ascii")
                    )
                    fofs.create_dataset(name, data=np.zeros(self.n_steps, dtype=np.int64))
                    fsizes.create_dataset(name, data=np.ones((self.n_steps, 2), dtype=np.int64))
        except OSError as exc:
            raise ExportError(f"{self.path}: cannot be written ({exc})") from None
        self._fd = os.open(self.path, os.O_WRONLY | getattr(os, "O_BINARY", 0))
        #: (step, slot) pairs written: close() checks that every step has all its arrays.
        self._written: set[tuple[int, int]] = set()

    def _bulk(self, group, name: str, dtype, comps: int, dcpl):
        import h5py

        dt = np.dtype(dtype).newbyteorder("<")
        shape = (self.n_steps * self.n_points, comps)
        space = h5py.h5s.create_simple(shape)
        dsid = h5py.h5d.create(group.id, name.encode(), h5py.h5t.py_create(dt), space, dcpl=dcpl)
        ds = h5py.Dataset(dsid)
        offset = dsid.get_offset()
        if offset is None:  # not allocated: nothing to write into (cannot happen when N > 0)
            raise ExportError(f"{self.path}: HDF5 did not allocate {name}")
        self._slots.append((int(offset), self.n_points * comps * dt.itemsize, dt, comps))
        return ds

    def write(self, step: int, points: NDArray, arrays: Sequence[NDArray | None] = ()) -> None:
        """Write step ``step``: its points (N, 3), then the point arrays in the constructor's
        order; an array given as None is written later by :meth:`write_array` (perhaps from
        another thread: each array has its own bytes in the file)."""
        values = [points, *arrays]
        if len(values) != len(self._slots):
            raise ExportError(f"{self.path.name}: {len(values)} arrays for {len(self._slots)}")
        for k, v in enumerate(values):
            if v is not None:
                self._put(step, k, v)

    def write_array(self, step: int, k: int, values: NDArray) -> None:
        """Write point array ``k`` (in the constructor's order) of step ``step``."""
        self._put(step, k + 1, values)

    def _put(self, step: int, slot: int, v: NDArray) -> None:
        offset, size, dt, comps = self._slots[slot]
        # Little-endian and C-ordered as the file says; no copy when it already is.
        a = np.ascontiguousarray(v, dtype=dt)
        if a.size != self.n_points * comps:
            raise ExportError(f"{self.path.name}: step {step} array has {a.shape}")
        pwrite_all(self._fd, memoryview(a.reshape(-1)).cast("B"), offset + step * size)
        # A set's add is one step under the GIL, so two writing threads lose no entry.
        self._written.add((step, slot))

    def close(self) -> None:
        """Close the file; every step must have been written."""
        if self._fd < 0:
            return
        fd, self._fd = self._fd, -1
        os.close(fd)
        missing = [
            k
            for k in range(self.n_steps)
            for s in range(len(self._slots))
            if (k, s) not in self._written
        ]
        if missing:
            raise ExportError(f"{self.path.name}: step {missing[0]} was never written")

    def abort(self) -> None:
        """Close without the completeness check (the caller discards the file)."""
        if self._fd >= 0:
            fd, self._fd = self._fd, -1
            os.close(fd)
