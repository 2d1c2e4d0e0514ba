"""File formats medideform reads and writes: their suffixes and format names, in one place.

Suffixes are lower case with the dot; two-part ones (``.mdf.json``) are matched on the whole
name (:func:`has_suffix`), since :attr:`pathlib.Path.suffix` sees only the last part.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path

#: A session: the mesh's path, its controls, the motion and the camera (JSON).
SESSION_SUFFIX = ".mdf.json"
#: The ``format`` field that marks a JSON file as a session.
SESSION_FORMAT = "medideform-session"
#: Control points as 3D Slicer markups (JSON).
CONTROLS_SUFFIX = ".mrk.json"
#: Surface meshes ``load_mesh`` reads.
MESH_READ_SUFFIXES = (".stl", ".ply", ".obj", ".off", ".vtk", ".vtp", ".vtu")
#: Surface meshes ``write_mesh`` writes.
MESH_WRITE_SUFFIXES = (".stl", ".vtp", ".ply", ".obj", ".vtk")
#: glTF, as JSON or binary; only binary (``.glb``) is written.
GLTF_SUFFIXES = (".gltf", ".glb")
GLB_SUFFIXES = (".glb",)
#: The self-contained animation page.
HTML_SUFFIXES = (".html", ".htm")
#: Formats of a frame series (one mesh file per frame).
SERIES_FORMATS = ("vtp", "stl", "vtkhdf")
#: Video containers written.
VIDEO_SUFFIXES = (".mp4", ".gif")
#: Label maps (segmentations), read through SimpleITK.
LABELMAP_SUFFIXES = (".seg.nrrd", ".nii.gz", ".nii", ".nrrd", ".mha", ".mhd")
#: Mesh files of every kind: a session or an output is never written over one of these.
ALL_MESH_SUFFIXES = MESH_READ_SUFFIXES + GLTF_SUFFIXES


def has_suffix(path: str | os.PathLike, suffixes: str | Iterable[str]) -> bool:
    """Whether the file name ends in one of ``suffixes``, ignoring case.

    Parameters
    ----------
    path : path-like
    suffixes : str or iterable of str
        Lower-case suffixes with their dot, e.g. :data:`SESSION_SUFFIX`.
    """
    wanted = (suffixes,) if isinstance(suffixes, str) else tuple(suffixes)
    return Path(path).name.lower().endswith(wanted)


def is_session_path(path: str | os.PathLike) -> bool:
    """Whether ``path`` names a session file (``*.mdf.json``, any case)."""
    return has_suffix(path, SESSION_SUFFIX)
