"""Sandboxed native mesh work: run as a child process, never imported by the program.

VTK's readers segfault or abort on some corrupt files and pymeshlab can hang, so the parent
(``medideform.io._sandbox``) runs this script in a fresh interpreter with a memory cap and a
timeout. A crash here becomes a one-line ``MeshLoadError`` in the parent instead of taking the
application (and the user's unsaved work) down.

Protocol: ``python _read_worker.py JOBDIR``. ``JOBDIR/job.json`` says what to do; the worker
writes plain ``.npy`` arrays (read back with ``allow_pickle=False``) plus ``result.json``, or
``error.json`` holding ``{"message": "..."}`` for a failure it could diagnose. It imports nothing
from medideform, so a broken package import cannot look like a broken file.
"""

from __future__ import annotations

import json
import os
import re
import sys

try:
    import resource
except ImportError:  # not on Windows; the timeout still applies there
    resource = None


def _limit_resources(memory_bytes: int) -> None:
    if resource is None:
        return
    # Address-space cap first, before VTK maps anything: an absurd declared size then fails as
    # an allocation error inside this child instead of exhausting the machine.
    resource.setrlimit(resource.RLIMIT_AS, (memory_bytes, memory_bytes))
    # A crash in here is expected on hostile files; a core dump per crash is not wanted.
    resource.setrlimit(resource.RLIMIT_CORE, (0, 0))


def _fail(jobdir: str, message: str) -> int:
    with open(os.path.join(jobdir, "error.json"), "w", encoding="utf-8") as fh:
        json.dump({"message": " ".join(str(message).split())}, fh)
    return 3


def _save(jobdir: str, name: str, array) -> None:
    import numpy as np

    np.save(os.path.join(jobdir, name + ".npy"), np.ascontiguousarray(array), allow_pickle=False)


def _cell_arrays(cells):
    """Offsets and connectivity of a ``vtkCellArray`` as int64 numpy arrays."""
    import numpy as np
    from vtkmodules.util.numpy_support import vtk_to_numpy

    if cells is None or cells.GetNumberOfCells() == 0:
        return np.zeros(1, np.int64), np.zeros(0, np.int64)
    offsets = vtk_to_numpy(cells.GetOffsetsArray()).astype(np.int64)
    conn = vtk_to_numpy(cells.GetConnectivityArray()).astype(np.int64)
    return offsets, conn


def _read_vtk(jobdir: str, job: dict) -> int:
    import numpy as np
    from vtkmodules.util.numpy_support import vtk_to_numpy
    from vtkmodules.vtkCommonCore import vtkOutputWindow, vtkStringOutputWindow
    from vtkmodules.vtkFiltersGeometry import vtkDataSetSurfaceFilter
    from vtkmodules.vtkIOLegacy import vtkGenericDataObjectReader
    from vtkmodules.vtkIOMINC import vtkMNIObjectReader
    from vtkmodules.vtkIOPLY import vtkPLYReader
    from vtkmodules.vtkIOXML import (
        vtkXMLPolyDataReader,
        vtkXMLUnstructuredGridReader,
    )

    # VTK reports most read errors only to its log and returns an empty data set; capture the
    # log so the parent can tell "corrupt" from "empty".
    log = vtkStringOutputWindow()
    vtkOutputWindow.SetInstance(log)

    kind = job["reader"]
    readers = {
        "xml_polydata": vtkXMLPolyDataReader,
        "xml_unstructured": vtkXMLUnstructuredGridReader,
        "legacy": vtkGenericDataObjectReader,
        # MNI (BIC/CIVET) polygon surfaces, which share the .obj suffix with Wavefront files.
        "mni_obj": vtkMNIObjectReader,
        # Not used for loading (PLY is parsed in numpy, VTK's reader segfaults on lying
        # counts); kept so the tests can prove a real segfault becomes a message.
        "ply": vtkPLYReader,
    }
    reader = readers[kind]()
    reader.SetFileName(job["path"])
    reader.Update()
    data = reader.GetOutput()
    errors = _vtk_errors(log.GetOutput() or "")
    if data is None:
        return _fail(jobdir, "VTK could not read the file" + _first_reason(errors))
    n_points = data.GetNumberOfPoints()
    if errors:  # a partial read after an error is garbage, not a mesh
        return _fail(jobdir, "VTK could not read the file" + _first_reason(errors))

    if not data.IsA("vtkPolyData"):
        if not data.IsA("vtkDataSet"):
            return _fail(jobdir, f"the file holds a {data.GetClassName()}, not a surface mesh")
        if data.IsA("vtkImageData") or data.IsA("vtkRectilinearGrid"):
            return _fail(jobdir, "the file holds a volume image or grid, not a surface mesh")
        if data.IsA("vtkUnstructuredGrid"):
            # The surface filter trusts the connectivity; check it first so a lying index is a
            # message, not a crash.
            cells = data.GetCells()
            if cells is not None and cells.GetNumberOfCells():
                conn = vtk_to_numpy(cells.GetConnectivityArray())
                if conn.size and (conn.max() >= n_points or conn.min() < 0):
                    bad = int(conn.max()) if conn.max() >= n_points else int(conn.min())
                    return _fail(
                        jobdir,
                        f"cells reference vertex {bad} but the file has {n_points} vertices",
                    )
        surf = vtkDataSetSurfaceFilter()
        surf.SetInputData(data)
        surf.Update()
        data = surf.GetOutput()

    # 3D Slicer tags XML files with a "SPACE" string array in the field data (not the header);
    # medideform adds a "UNITS" one beside it.
    field = data.GetFieldData()
    value = _field_string(field, "SPACE").upper()
    space = "RAS" if "RAS" in value else "LPS" if "LPS" in value else None
    value = _field_string(field, "UNITS").strip().lower()
    unit = value if value in ("mm", "cm", "m") else None

    pts = data.GetPoints()
    points = (
        vtk_to_numpy(pts.GetData()).astype(np.float64).reshape(-1, 3)
        if pts is not None and pts.GetNumberOfPoints()
        else np.zeros((0, 3), np.float64)
    )
    poly_off, poly_conn = _cell_arrays(data.GetPolys())
    strip_off, strip_conn = _cell_arrays(data.GetStrips())
    _save(jobdir, "points", points)
    _save(jobdir, "poly_offsets", poly_off)
    _save(jobdir, "poly_conn", poly_conn)
    _save(jobdir, "strip_offsets", strip_off)
    _save(jobdir, "strip_conn", strip_conn)
    result = {
        "n_lines": int(data.GetNumberOfLines()),
        "n_verts": int(data.GetNumberOfVerts()),
        "errors": errors[:3],
        "space": space,
        "unit": unit,
    }
    with open(os.path.join(jobdir, "result.json"), "w", encoding="utf-8") as fh:
        json.dump(result, fh)
    return 0


def _field_string(field, name: str) -> str:
    """The first value of a string array in VTK field data, or ""."""
    tag = field.GetAbstractArray(name) if field is not None else None
    if tag is not None and tag.IsA("vtkStringArray") and tag.GetNumberOfValues():
        return str(tag.GetValue(0))[:64]
    return ""


def _vtk_errors(text: str) -> list[str]:
    """The messages of the ERROR entries in a VTK log (warnings are left out)."""
    # An entry reads "ERROR: In file.cxx, line 123\nvtkXMLPolyDataReader (0x55..): message".
    out = []
    for block in re.split(r"(?m)^(?=ERROR:|Warning:|WARNING:)", text):
        if not block.startswith("ERROR"):
            continue
        match = re.search(r"\(0x[0-9a-fA-F]+\):\s*(.+)", block, re.S)
        out.append(" ".join((match.group(1) if match else block).split())[:200])
    return out


def _first_reason(errors: list[str]) -> str:
    return f" ({errors[0]})" if errors else ""


def _decimate(jobdir: str, job: dict) -> int:
    import numpy as np
    import pymeshlab

    points = np.load(os.path.join(jobdir, "in_points.npy"), allow_pickle=False)
    faces = np.load(os.path.join(jobdir, "in_faces.npy"), allow_pickle=False)
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=points, face_matrix=faces.astype(np.int32)))
    ms.meshing_decimation_quadric_edge_collapse(
        targetfacenum=int(job["target_faces"]),
        qualitythr=0.3,
        preserveboundary=True,
        boundaryweight=1.0,
        preservenormal=True,
        preservetopology=True,
        optimalplacement=True,
        planarquadric=True,
        autoclean=True,
    )
    ms.meshing_remove_unreferenced_vertices()
    mesh = ms.current_mesh()
    _save(jobdir, "points", mesh.vertex_matrix().astype(np.float64))
    _save(jobdir, "faces", mesh.face_matrix().astype(np.int64))
    with open(os.path.join(jobdir, "result.json"), "w", encoding="utf-8") as fh:
        json.dump({}, fh)
    return 0


def main(argv: list[str]) -> int:
    jobdir = argv[1]
    with open(os.path.join(jobdir, "job.json"), encoding="utf-8") as fh:
        job = json.load(fh)
    _limit_resources(int(job["memory_bytes"]))
    try:
        if job["task"] == "read_vtk":
            return _read_vtk(jobdir, job)
        if job["task"] == "decimate":
            return _decimate(jobdir, job)
        return _fail(jobdir, f"unknown task {job['task']!r}")
    except MemoryError:
        return _fail(jobdir, "the file needs more memory than the loader allows")
    except Exception as exc:  # noqa: BLE001 - every failure must reach the parent as one line
        return _fail(jobdir, f"{type(exc).__name__}: {exc}")


if __name__ == "__main__":
    sys.exit(main(sys.argv))
