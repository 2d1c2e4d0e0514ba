"""The session's files: opening a mesh or a session (.mdf.json), control points, exports.

Functions of a :class:`~medideform.session.Session` (its facade methods call them); every file is
written atomically and never over the input mesh.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from medideform.core import hull_points
from medideform.core.controls import ControlPoints
from medideform.errors import (
    ExportError,
    MedideformError,
    MeshLoadError,
    MotionError,
    SessionFileError,
)
from medideform.session.controls import MAX_CONTROLS
from medideform.session.history import Snapshot
from medideform.session.mesh import label_options, organ_path
from medideform.session.motion import validated

if TYPE_CHECKING:
    from medideform.session.session import Progress, Session


def open_mesh(
    s: Session,
    path: str | Path,
    *,
    decimate: int | float | None = None,
    keep: str = "all",
    unit: str | None = None,
    labels: Sequence[str] | None = None,
    target_vertices: int | None = None,
    label_table: str | Path | None = None,
):
    """Load a mesh (converted to LPS mm), wrap it in its 8 hull points, clear the history.

    ``unit`` (default: ``unit_option``) is the file's length unit or "auto". For a label
    map, ``labels`` chooses the organs (names or values; several organs share one set of
    controls and one motion), ``target_vertices`` their vertex budget and ``label_table``
    a file of label names; all are kept in the session file. Returns the ``MeshReport``.
    """
    mesh = s.parts.mesh
    mesh.read(
        path,
        decimate=decimate,
        keep=keep,
        unit=unit,
        labels=labels,
        target_vertices=target_vertices,
        label_table=label_table,
    )
    s.camera = None  # a view of the previous mesh would point at nothing
    st = s.parts.history.current.but(
        controls=ControlPoints.from_hull_and_free(hull_points(mesh.rest))
    )
    s.install_mesh(None, None, None, st, motion=False)
    return mesh.report


def install_mesh(
    s: Session, loaded, path, options, state: Snapshot, *, motion: bool = True
) -> None:
    """Install ``loaded`` (unless None: already read) with ``state`` as the only undo step,
    then announce it all: controls, motion (if ``motion``), mesh, history."""
    p = s.parts
    if loaded is not None:
        p.mesh.install(loaded, path, options)
    p.weights.forget()
    p.history.reset(state)
    p.controls.announce("set", list(range(state.controls.n)))
    if motion:
        p.motion.announce()
    p.mesh.loaded.emit(p.mesh.report)
    p.history.announce()


def save_session(s: Session, path: str | Path) -> Path:
    """Write the session (.mdf.json) atomically."""
    from medideform.io.project import SessionState, save_session

    mesh = s.parts.mesh
    mesh.need()
    extra = dict(s.extra)
    extra["load_options"] = dict(mesh.load_options)
    state = SessionState(
        mesh_path=str(mesh.path),
        mesh_sha256=mesh.sha256,
        controls=s.controls,
        motion=s.parts.history.current.motion_name,
        motion_params=s.motion_params,
        camera=s.camera,
        extra=extra,
        mesh_unit=mesh.source_frame.unit,
        mesh_space=mesh.source_frame.space,
        export_unit=mesh.export_unit,
        export_space=mesh.export_space,
    )
    save_session(path, state)
    return Path(path)


def open_session(s: Session, path: str | Path) -> list[str]:
    """Open a session file: its mesh, controls and motion; returns warnings to show."""
    from medideform.io.meshes import load_mesh
    from medideform.io.project import load_session

    mesh, motion = s.parts.mesh, s.parts.motion
    state, warnings = load_session(path)
    warnings = list(warnings or [])
    extra = dict(state.extra or {})
    opts = dict(extra.pop("load_options", {}) or {})
    mesh_path = Path(state.mesh_path)
    if not mesh_path.is_file():
        raise MeshLoadError(warnings[0] if warnings else f"mesh {mesh_path} not found")
    # The unit and space decided when the session was saved win over a guess, so the
    # controls (stored in LPS mm) land where they were placed.
    unit = state.mesh_unit or mesh.unit_option
    if state.mesh_unit and mesh.unit_option not in ("auto", state.mesh_unit):
        warnings.append(
            f"--unit {mesh.unit_option} ignored: the session's mesh is in {state.mesh_unit}"
        )
    label_opts = label_options(
        opts.get("labels"), opts.get("target_vertices"), opts.get("label_table")
    )
    loaded = load_mesh(
        mesh_path,
        decimate=opts.get("decimate"),
        keep=opts.get("keep", "all"),
        unit=unit,
        space=state.mesh_space or "auto",
        **label_opts,
    )
    cp = state.controls
    camera = state.camera
    if state.mesh_unit is None and not loaded.frame.is_internal:
        # A session written before units were honoured stored the file's raw coordinates.
        cp = ControlPoints(loaded.frame.to_lps_mm(cp.points), list(cp.labels), cp.is_hull)
        state.motion_params = _legacy_keyframes_to_lps_mm(state.motion_params, loaded.frame)
        camera = None
        warnings.append(
            f"an older session: controls converted from {loaded.frame.describe()} "
            "to LPS mm, camera reset"
        )
    if mesh.export_unit is None and mesh.export_space is None:
        mesh.set_export_frame(state.export_unit, state.export_space)
    motion_name, params = state.motion, dict(state.motion_params or {})
    if motion_name is not None and motion.unavailable(motion_name):
        # The plugin is broken, stopped or gone: open the work anyway and say why.
        warnings.append(f"{motion.unavailable(motion_name)}; the session opens without a motion")
        motion_name, params = None, {}
    if motion_name is not None:
        try:
            params = validated(motion.get(motion_name), params)
        except MotionError as exc:
            warnings.append(f"motion parameters reset to defaults: {exc}")
            params = validated(motion.get(motion_name), {})
    if cp.n > MAX_CONTROLS:
        raise SessionFileError(
            f"{Path(path).name}: {cp.n} control points are too many: the limit is {MAX_CONTROLS}"
        )
    options = {
        "decimate": opts.get("decimate"),
        "keep": opts.get("keep", "all"),
        **{k: v for k, v in label_opts.items() if v is not None},
    }
    s.install_mesh(loaded, mesh_path, options, Snapshot(cp.frozen(), motion_name, params))
    s.camera = camera
    s.extra = extra
    return warnings


def _legacy_keyframes_to_lps_mm(params: dict, frame) -> dict:
    """Keyframe positions of a pre-units session, from the file's raw coordinates to LPS mm."""
    frames = params.get("keyframes") if isinstance(params, dict) else None
    if not isinstance(frames, list):
        return params
    out = []
    for k in frames:
        if isinstance(k, dict) and isinstance(k.get("positions"), list):
            try:
                pos = frame.to_lps_mm(np.asarray(k["positions"], dtype=np.float64).reshape(-1, 3))
                k = {**k, "positions": pos.tolist()}
            except (TypeError, ValueError):
                pass
        out.append(k)
    return {**params, "keyframes": out}


def import_controls(s: Session, path: str | Path, *, markups_index: int | None = None) -> list[str]:
    """Replace the controls with those of a control-point file (one undo step); returns notes
    for the user (e.g. points Slicer marks as missing, skipped)."""
    from medideform.io.controls import read_controls

    notes: list[str] = []
    cp = read_controls(path, markups_index=markups_index, notes=notes)
    if not np.any(cp.is_hull):
        # A file of free points only (e.g. landmarks from Slicer): wrap it in our hull.
        cp = cp.with_hull(hull_points(s.rest_points))
    s.set_controls(cp)
    return notes


def export_mesh(s: Session, path: str | Path, t: float | None = None) -> Path:
    """Write the deformed mesh at ``t`` (or the current pose; rest without weights)."""
    from medideform.io.meshes import write_mesh

    mesh = s.parts.mesh
    mesh.need()
    if s.weights_ready:
        pts = s.deformed_points(t=t)
    elif t is None and not s.parts.pose.is_set:
        pts = mesh.rest
    else:
        raise MedideformError("the weights are not computed yet; compute them first")
    path = Path(path)
    organs = mesh.organs
    frame = mesh.export_frame
    if len(organs) < 2:
        write_mesh(path, pts, mesh.faces, protect=mesh.protected(), frame=frame)
        return path
    # Several organs from one label map: one file each, named by the label.
    for o in organs:
        write_mesh(
            organ_path(path, o.slug),
            pts[o.vertex_start : o.vertex_stop],
            mesh.faces[o.face_start : o.face_stop] - o.vertex_start,
            protect=mesh.protected(),
            frame=frame,
        )
    return organ_path(path, organs[0].slug)


def export_series(
    s: Session,
    directory: str | Path,
    fmt: str = "vtp",
    times: Iterable[float] | None = None,
    progress: Progress | None = None,
) -> list[Path]:
    """Write one mesh per frame time (+ a .pvd for vtp); returns the files written."""
    from medideform.io.series import write_frame_series

    mesh = s.parts.mesh
    if times is None:
        times = s.frame_times()
    times = [float(t) for t in times]
    if s.weights is None:
        raise MedideformError("the weights are not computed yet; compute them first")
    # A generator: the writer pulls one frame at a time, so memory stays flat.
    frames = (s.deformed_points(t=t) for t in times)
    try:
        written = write_frame_series(
            directory,
            frames,
            mesh.faces,
            times,
            fmt=fmt,
            progress=progress,
            protect=mesh.protected(),
            file_frame=mesh.export_frame,
            rest=mesh.rest,
            parts=mesh.series_parts(),
        )
    except OSError as exc:
        raise ExportError(f"could not write the frame series to {directory}: {exc}") from exc
    return [Path(p) for p in (written or [])]
