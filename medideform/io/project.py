"""The session file (``.mdf.json``): which mesh, its controls, the motion and the camera.

A session is plain JSON and nothing but data: it is parsed with :func:`json.loads` and every
field is type-checked, so a session a colleague sends cannot run code. It refers to the mesh by
a path relative to the session file (so a folder can be moved or shared) plus the absolute path
as a fallback, and by the mesh's SHA-256 so that a changed mesh is noticed on loading.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from medideform.core.inputs import irregular
from medideform.errors import SessionFileError
from medideform.formats import ALL_MESH_SUFFIXES, SESSION_FORMAT, SESSION_SUFFIX
from medideform.io.atomic import same_file, write_text_atomic
from medideform.io.controls import ControlPoints, is_float
from medideform.io.units import SPACES, UNITS

#: Version of the session format this program writes; it reads this and older versions.
#: 2: the mesh's unit and space are stored and the mesh is converted to LPS mm on load (in 1
#: the controls were in the file's raw coordinates, whatever its unit).
SESSION_VERSION = 2
#: A session is a few kB; refuse anything far bigger before parsing it.
MAX_SESSION_BYTES = 64 * 1024 * 1024
#: Read size of the streamed hash.
_HASH_CHUNK = 1 << 20
#: Suffixes of mesh files, which a session must never be written over.
MESH_SUFFIXES = ALL_MESH_SUFFIXES


@dataclass
class SessionState:
    """Everything a session file holds.

    Attributes
    ----------
    mesh_path : str
        Path of the mesh. After :func:`load_session` it is absolute.
    mesh_sha256 : str
        Hex SHA-256 of the mesh file when the session was saved.
    controls : ControlPoints
        Control points in LPS millimetres (hull and free).
    motion : str or None
        Name of the motion plugin, if any.
    motion_params : dict
        The motion's parameters (JSON values only).
    camera : dict or None
        Camera state, e.g. ``{"position": [...], "focal_point": [...], "view_up": [...]}``.
    extra : dict
        Anything else a front-end wants kept (JSON values only).
    mesh_unit, mesh_space : str or None
        The mesh file's unit ("mm", "cm", "m") and patient space ("LPS", "RAS") as decided
        when it was opened; None in a version-1 session (then decided again on loading).
    export_unit, export_space : str or None
        The unit and space chosen for exports; None: the mesh file's.
    """

    mesh_path: str
    mesh_sha256: str
    controls: ControlPoints
    motion: str | None = None
    motion_params: dict = field(default_factory=dict)
    camera: dict | None = None
    extra: dict = field(default_factory=dict)
    mesh_unit: str | None = None
    mesh_space: str | None = None
    export_unit: str | None = None
    export_space: str | None = None


def sha256_file(path: str | os.PathLike) -> str:
    """Hex SHA-256 of a file's bytes, read in chunks (meshes can be large)."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        while chunk := fh.read(_HASH_CHUNK):
            h.update(chunk)
    return h.hexdigest()


# ----------------------------------------------------------------------------------- saving


def save_session(path: str | os.PathLike, state: SessionState) -> None:
    """Write ``state`` to ``path`` (``*.mdf.json``) atomically.

    Raises
    ------
    SessionFileError
        When ``path`` is not a ``.json`` name, is the mesh or another mesh file, is an existing
        file that is not a session, or the state holds values JSON cannot store.
    """
    path = Path(path)
    _check_target(path, state)
    text = _session_text(path, state)
    try:
        write_text_atomic(path, text)
    except OSError as exc:
        raise SessionFileError(f"{path}: cannot be written ({exc.strerror or exc})") from None


def _is_sha256(text: object) -> bool:
    return (
        isinstance(text, str)
        and len(text) == 64
        and all(c in "0123456789abcdef" for c in text.lower())
    )


def _check_target(path: Path, state: SessionState) -> None:
    if not _is_sha256(state.mesh_sha256):
        raise SessionFileError(
            f"the mesh hash {str(state.mesh_sha256)[:20]!r} is not a SHA-256; use sha256_file()"
        )
    name = path.name.lower()
    if not name.endswith(".json"):
        raise SessionFileError(f"{path.name}: a session file name must end in {SESSION_SUFFIX}")
    if name.endswith(MESH_SUFFIXES) or same_file(path, state.mesh_path):
        raise SessionFileError(f"{path.name}: refusing to write a session over the mesh")
    if path.is_dir():
        raise SessionFileError(f"{path}: is a folder")
    if path.exists():
        try:
            with path.open("rb") as fh:
                head = fh.read(4096)
        except OSError as exc:
            raise SessionFileError(f"{path}: cannot be read ({exc.strerror or exc})") from None
        if SESSION_FORMAT.encode() not in head:
            raise SessionFileError(
                f"{path.name} exists and is not a medideform session; choose another name"
            )


def _json_default(obj: Any) -> Any:
    # numpy values are common in parameters; store them as plain JSON numbers and lists.
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, (tuple, set, frozenset)):
        return list(obj)
    raise TypeError(f"a {type(obj).__name__} cannot be stored in a session")


def _mesh_ref(session_path: Path, mesh_path: str) -> dict:
    absolute = Path(os.path.abspath(mesh_path))
    try:
        rel = os.path.relpath(absolute, os.path.abspath(session_path.parent))
    except ValueError:  # another drive on Windows
        rel = str(absolute)
    return {"path": Path(rel).as_posix(), "absolute_path": absolute.as_posix()}


def _session_text(path: Path, state: SessionState) -> str:
    if not isinstance(state.controls, ControlPoints):
        raise SessionFileError("session controls must be ControlPoints")
    if not isinstance(state.motion_params, dict) or not isinstance(state.extra, dict):
        raise SessionFileError("session motion_params and extra must be dictionaries")
    if state.camera is not None and not isinstance(state.camera, dict):
        raise SessionFileError("session camera must be a dictionary or None")
    cp = state.controls
    doc = {
        "format": SESSION_FORMAT,
        "version": SESSION_VERSION,
        "mesh": {
            **_mesh_ref(path, state.mesh_path),
            "sha256": str(state.mesh_sha256),
            "unit": state.mesh_unit or "mm",
            "space": state.mesh_space or "LPS",
        },
        "export": {"unit": state.export_unit, "space": state.export_space},
        "controls": {
            "coordinate_system": "LPS",
            "units": "mm",
            "labels": list(cp.labels),
            "is_hull": [bool(v) for v in cp.is_hull],
            "points": cp.points.tolist(),
        },
        "motion": {"name": state.motion, "params": state.motion_params},
        "camera": state.camera,
        "extra": state.extra,
    }
    try:
        return (
            json.dumps(doc, indent=2, ensure_ascii=False, allow_nan=False, default=_json_default)
            + "\n"
        )
    except (TypeError, ValueError) as exc:
        raise SessionFileError(f"the session cannot be saved: {exc}") from None


# ---------------------------------------------------------------------------------- loading


def load_session(path: str | os.PathLike) -> tuple[SessionState, list[str]]:
    """Read a session file.

    Returns
    -------
    state : SessionState
        ``mesh_path`` is absolute: the stored relative path resolved against the session's
        folder, or the stored absolute path when only that one exists.
    warnings : list of str
        One line each, e.g. the mesh is missing or changed since the session was saved.

    Raises
    ------
    SessionFileError
        One line: unreadable file, not JSON, not a session, unsupported version, bad field.
    """
    path = Path(path)
    doc = _read_json(path)
    name = path.name
    if not isinstance(doc, dict) or doc.get("format") != SESSION_FORMAT:
        raise SessionFileError(f"{name}: not a medideform session file")
    version = doc.get("version")
    if not isinstance(version, int) or isinstance(version, bool) or version < 1:
        raise SessionFileError(f"{name}: session version {version!r} is not valid")
    if version > SESSION_VERSION:
        raise SessionFileError(
            f"{name}: written by a newer medideform (session version {version}; this one "
            f"reads up to {SESSION_VERSION}); update medideform"
        )
    mesh = _field(doc, "mesh", dict, name)
    rel = _field(mesh, "path", str, name, "mesh.path")
    absolute = mesh.get("absolute_path")
    sha = _field(mesh, "sha256", str, name, "mesh.sha256")
    if not _is_sha256(sha):
        raise SessionFileError(f"{name}: mesh.sha256 is not a SHA-256 hex digest")
    mesh_unit = _choice(mesh, "unit", UNITS, name, "mesh.unit", required=version >= 2)
    mesh_space = _choice(mesh, "space", SPACES, name, "mesh.space", required=version >= 2)
    export = doc.get("export") or {}
    if not isinstance(export, dict):
        raise SessionFileError(f"{name}: export must be an object or null")
    export_unit = _choice(export, "unit", UNITS, name, "export.unit")
    export_space = _choice(export, "space", SPACES, name, "export.space")
    controls = _controls(_field(doc, "controls", dict, name), name)
    motion = _field(doc, "motion", dict, name)
    motion_name = motion.get("name")
    if motion_name is not None and not isinstance(motion_name, str):
        raise SessionFileError(f"{name}: motion.name must be text or null")
    params = _field(motion, "params", dict, name, "motion.params")
    camera = doc.get("camera")
    if camera is not None and not isinstance(camera, dict):
        raise SessionFileError(f"{name}: camera must be an object or null")
    extra = doc.get("extra", {})
    if not isinstance(extra, dict):
        raise SessionFileError(f"{name}: extra must be an object")
    _check_load_options(extra.get("load_options", {}), name)
    for key, value in (("mesh.path", rel), ("mesh.absolute_path", absolute)):
        if isinstance(value, str) and ("\0" in value or not value.strip()):
            raise SessionFileError(f"{name}: {key} is not a usable file path")

    warnings: list[str] = []
    if camera is not None:
        problem = _camera_problem(camera)
        if problem:
            warnings.append(f"the stored camera is ignored: {problem}")
            camera = None
    mesh_path = _locate_mesh(path, rel, absolute if isinstance(absolute, str) else None)
    shown = Path(rel).name
    if not mesh_path.is_file():
        warnings.append(f"the mesh {shown} was not found at {mesh_path}; locate it to continue")
    else:
        try:
            if sha256_file(mesh_path) != sha.lower():
                warnings.append(
                    f"the mesh {shown} changed since the session was saved (SHA-256 differs)"
                )
        except OSError as exc:
            warnings.append(f"the mesh {shown} cannot be read ({exc.strerror or exc})")
    state = SessionState(
        str(mesh_path),
        sha.lower(),
        controls,
        motion_name,
        params,
        camera,
        extra,
        mesh_unit,
        mesh_space,
        export_unit,
        export_space,
    )
    return state, warnings


def _choice(
    doc: dict, key: str, allowed: tuple[str, ...], name: str, shown: str, required: bool = False
) -> str | None:
    value = doc.get(key)
    if value is None:
        if required:
            raise SessionFileError(f"{name}: the field '{shown}' is missing")
        return None
    if not isinstance(value, str) or value not in allowed:
        raise SessionFileError(f"{name}: {shown} must be one of {', '.join(allowed)}")
    return value


def _reject_constant(token: str) -> float:
    raise ValueError(f"{token} is not allowed in a session")


def _read_json(path: Path) -> Any:
    try:
        if path.is_dir():
            raise SessionFileError(f"{path}: is a folder, not a session file")
        if (kind := irregular(path)) is not None:  # a FIFO would block, /dev/zero never ends
            raise SessionFileError(f"{path}: is {kind}, not a session file")
        size = path.stat().st_size
        if size > MAX_SESSION_BYTES:
            raise SessionFileError(f"{path.name}: {size / 1e6:.0f} MB is too big for a session")
        data = path.read_bytes()
    except FileNotFoundError:
        raise SessionFileError(f"{path}: no such file") from None
    except OSError as exc:
        raise SessionFileError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise SessionFileError(f"{path.name}: not a session file (not UTF-8 text)") from None
    try:
        return json.loads(text, parse_constant=_reject_constant)
    except RecursionError:
        raise SessionFileError(f"{path.name}: JSON nested too deeply") from None
    except json.JSONDecodeError as exc:
        raise SessionFileError(
            f"{path.name}: not valid JSON ({exc.msg} at line {exc.lineno} column {exc.colno})"
        ) from None
    except ValueError as exc:
        raise SessionFileError(f"{path.name}: not valid JSON ({exc})") from None


def _field(doc: dict, key: str, kind: type, name: str, shown: str | None = None) -> Any:
    if key not in doc:
        raise SessionFileError(f"{name}: the field '{shown or key}' is missing")
    value = doc[key]
    if not isinstance(value, kind):
        raise SessionFileError(f"{name}: the field '{shown or key}' has the wrong type")
    return value


def _controls(d: dict, name: str) -> ControlPoints:
    if d.get("coordinate_system", "LPS") != "LPS" or d.get("units", "mm") != "mm":
        raise SessionFileError(f"{name}: controls must be in LPS millimetres")
    pts = _field(d, "points", list, name, "controls.points")
    labels = _field(d, "labels", list, name, "controls.labels")
    hull = _field(d, "is_hull", list, name, "controls.is_hull")
    ok_pts = all(isinstance(p, list) and len(p) == 3 and all(is_float(v) for v in p) for p in pts)
    if not ok_pts:
        raise SessionFileError(f"{name}: controls.points must be finite [x, y, z] triples")
    if not all(isinstance(s, str) for s in labels) or len(labels) != len(pts):
        raise SessionFileError(f"{name}: controls.labels must be one text label per point")
    if not all(isinstance(b, bool) for b in hull) or len(hull) != len(pts):
        raise SessionFileError(f"{name}: controls.is_hull must be one true/false per point")
    return ControlPoints(
        np.array(pts, dtype=np.float64).reshape(-1, 3), labels, np.array(hull, dtype=bool)
    )


#: Mesh loading options a session may keep (``extra.load_options``) and their checks.
_LOAD_KEEP = ("all", "largest")
#: Most organs a session may choose from one label map.
_MAX_LABELS = 100


def _check_load_options(opts: object, name: str) -> None:
    if opts is None:
        return
    if not isinstance(opts, dict):
        raise SessionFileError(
            f"{name}: extra.load_options must be an object, not {type(opts).__name__}"
        )
    for key in ("decimate", "target_vertices"):  # vertex counts
        count = opts.get(key)
        if count is not None and (
            isinstance(count, bool) or not isinstance(count, int) or not 0 < count < 2**31
        ):
            raise SessionFileError(
                f"{name}: extra.load_options.{key} must be a vertex count or null"
            )
    keep = opts.get("keep", "all")
    if keep not in _LOAD_KEEP:
        raise SessionFileError(
            f"{name}: extra.load_options.keep must be one of {', '.join(_LOAD_KEEP)}"
        )
    labels = opts.get("labels")
    if labels is not None and (
        not isinstance(labels, list)
        or not 0 < len(labels) <= _MAX_LABELS
        or not all(isinstance(x, str) and 0 < len(x) <= 200 for x in labels)
    ):
        raise SessionFileError(
            f"{name}: extra.load_options.labels must be a list of label names "
            f"or values (1 to {_MAX_LABELS})"
        )
    table = opts.get("label_table")
    if table is not None and (not isinstance(table, str) or "\0" in table or not table.strip()):
        raise SessionFileError(f"{name}: extra.load_options.label_table must be a file path")


#: Camera fields: 3-vectors, and scalars with their allowed open range.
_CAMERA_VECTORS = ("position", "focal_point", "view_up", "up")
_CAMERA_SCALARS = {"view_angle": (0.0, 180.0, "degrees"), "parallel_scale": (0.0, math.inf, "mm")}


def _camera_problem(camera: dict) -> str:
    """Why a stored camera cannot be used ('' when it can)."""
    for key in _CAMERA_VECTORS:
        if key in camera:
            v = camera[key]
            if not (isinstance(v, list) and len(v) == 3 and all(is_float(x) for x in v)):
                return f"{key} is not three numbers"
    if ("position" in camera) != ("focal_point" in camera):
        return "it needs both position and focal_point"
    for key, (lo, hi, unit) in _CAMERA_SCALARS.items():
        if key in camera:
            v = camera[key]
            if not is_float(v) or not lo < float(v) < hi:
                shown = repr(v) if len(repr(v)) <= 20 else repr(v)[:17] + "..."
                return f"{key} {shown} is not a number of {unit} in ({lo:g}, {hi:g})"
    return ""


def _locate_mesh(session_path: Path, rel: str, absolute: str | None) -> Path:
    base = Path(os.path.abspath(session_path.parent))
    candidate = Path(os.path.normpath(base / rel))
    if candidate.is_file() or absolute is None:
        return candidate
    fallback = Path(absolute)
    return fallback if fallback.is_file() else candidate
