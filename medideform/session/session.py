"""The :class:`Session`: one open mesh, its controls, weights, motion and history, as a facade.

Each concern is a part with its own signals (``session.parts``); the session keeps the one API
the CLI, the batch runner and the window call, and orders the parts' announcements when an edit
touches several (the controls change, so the pose goes and the weights go stale).
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from medideform.core import deform
from medideform.core.controls import ControlPoints
from medideform.ejection import EjectionMatch
from medideform.errors import MedideformError
from medideform.session import files
from medideform.session import metrics as frame_metrics
from medideform.session.controls import SessionControls, SessionPose
from medideform.session.history import SessionHistory, Snapshot
from medideform.session.mesh import SessionMesh
from medideform.session.motion import SessionMotion
from medideform.session.weights import WeightsJob, WeightsStore, weights_key

Progress = Callable[[int, int], bool | None]


def _forward(func: Callable, part: str) -> Callable:
    """A Session method calling ``func`` (a method of a part class) on ``self.parts.<part>``;
    its name, docstring and signature are the part's."""

    @functools.wraps(func)
    def method(self: Session, *args: Any, **kwargs: Any) -> Any:
        return func(getattr(self.parts, part), *args, **kwargs)

    return method


@dataclass(frozen=True)
class SessionParts:
    """The session's parts; views connect to the signals of the part they show."""

    mesh: SessionMesh
    history: SessionHistory
    pose: SessionPose
    controls: SessionControls
    weights: WeightsStore
    motion: SessionMotion
    ejection: EjectionMatch


class Session:
    """One open mesh with its controls, weights, motion and history.

    Parameters
    ----------
    cache_dir : str or Path, optional
        Directory of the weights cache (``None``: the cache's default location; ``False``:
        no cache).
    unit : {"auto", "mm", "cm", "m"}
        Length unit of the mesh files this session opens (``--unit``); "auto" reads the file's
        tag or guesses. Inside, everything is LPS millimetres.
    export_unit, export_space : str, optional
        Unit (mm/cm/m) and patient space (LPS/RAS) of exported meshes and frame series;
        ``None`` keeps the input file's (so exports line up with the user's other files).
    """

    def __init__(
        self,
        cache_dir: str | Path | None | bool = None,
        *,
        unit: str = "auto",
        export_unit: str | None = None,
        export_space: str | None = None,
    ) -> None:
        from medideform.plugins import start_plugin_check

        mesh = SessionMesh(unit, export_unit, export_space)
        history, pose, weights = SessionHistory(), SessionPose(), WeightsStore(cache_dir)
        motion = SessionMotion(history)
        self.parts = SessionParts(
            mesh=mesh,
            history=history,
            pose=pose,
            controls=SessionControls(mesh, history, pose, self._controls_changed),
            weights=weights,
            motion=motion,
            ejection=EjectionMatch(mesh, motion, history, lambda: self.weights, weights.cache_dir),
        )
        start_plugin_check()  # the plugins' child-process check overlaps with loading the mesh
        self.camera: dict | None = None
        self.extra: dict = {}

    def _controls_changed(self, reason: str, indices: list[int]) -> None:
        self.parts.weights.mark_stale(self.weights_key())

    @property
    def _state(self) -> Snapshot:
        return self.parts.history.current

    # ------------------------------------------------------------------ mesh
    unit_option = property(lambda self: self.parts.mesh.unit_option)
    source_frame = property(lambda self: self.parts.mesh.source_frame, doc="FileFrame read")
    mesh_path = property(lambda self: self.parts.mesh.path)
    report = property(lambda self: self.parts.mesh.report)
    has_mesh = property(lambda self: self.parts.mesh.is_open)
    mesh_sha256 = property(lambda self: self.parts.mesh.sha256)
    is_closed = property(lambda self: self.parts.mesh.is_closed)
    export_frame = property(lambda self: self.parts.mesh.export_frame)
    organs = property(lambda self: self.parts.mesh.organs)
    ejection_fraction_basis = property(lambda self: self.parts.mesh.volume_basis)
    cache_dir = property(lambda self: self.parts.weights.cache_dir)

    @property
    def rest_points(self) -> NDArray[np.float64]:
        """(N, 3) float64 read-only rest vertices."""
        self.parts.mesh.need()
        return self.parts.mesh.rest

    @property
    def faces(self) -> NDArray[np.int64]:
        """(M, 3) int64 read-only triangles."""
        self.parts.mesh.need()
        return self.parts.mesh.faces

    set_export_frame = _forward(SessionMesh.set_export_frame, "mesh")
    unit_notice = _forward(SessionMesh.unit_notice, "mesh")
    series_parts = _forward(SessionMesh.series_parts, "mesh")

    open_mesh = files.open_mesh
    install_mesh = files.install_mesh

    # ------------------------------------------------------------------ controls
    @property
    def controls(self) -> ControlPoints:
        """A copy of the controls (points (n, 3), labels, is_hull)."""
        return self._state.controls.copy()

    @property
    def control_points(self) -> NDArray[np.float64]:
        """(n, 3) float64 read-only rest positions of the controls."""
        return self._state.controls.points

    @property
    def is_hull(self) -> NDArray[np.bool_]:
        """(n,) bool: which controls are hull points."""
        return self._state.controls.is_hull.copy()

    @property
    def labels(self) -> list[str]:
        return list(self._state.controls.labels)

    add_control = _forward(SessionControls.add, "controls")
    move_controls = _forward(SessionControls.move, "controls")
    remove_control = _forward(SessionControls.remove, "controls")
    rename_control = _forward(SessionControls.rename, "controls")
    set_controls = _forward(SessionControls.replace, "controls")
    reset_controls = _forward(SessionControls.reset, "controls")
    check_inside = _forward(SessionControls.check_inside, "controls")

    def move_control(self, i: int, xyz: ArrayLike) -> None:
        """Move one control point (one undo step, or part of the drag in progress)."""
        self.parts.controls.move([i], np.asarray(xyz, dtype=np.float64).reshape(1, 3))

    def use_suggested_controls(self) -> int:
        """Hull points plus the current motion's suggested free points; returns the free count."""
        return self.parts.controls.suggested(self.motion)

    # ------------------------------------------------------------------ history and drag
    can_undo = property(lambda self: self.parts.history.can_undo)
    can_redo = property(lambda self: self.parts.history.can_redo)

    def _restored(self, old: Snapshot, new: Snapshot, reason: str) -> None:
        if old.controls != new.controls:
            self.parts.controls.announce(reason, list(range(new.controls.n)))
        if old.motion_name != new.motion_name or old.motion_params != new.motion_params:
            self.parts.motion.announce()
        self.parts.history.announce()

    def undo(self) -> bool:
        """Step back one edit; False when there is nothing to undo (or a drag is live)."""
        old = self._state
        new = self.parts.history.undo()
        if new is not None:
            self._restored(old, new, "undo")
        return new is not None

    def redo(self) -> bool:
        """Redo the last undone edit; False when there is nothing to redo."""
        old = self._state
        new = self.parts.history.redo()
        if new is not None:
            self._restored(old, new, "redo")
        return new is not None

    begin_drag = _forward(SessionHistory.begin_drag, "history")

    def end_drag(self, commit: bool = True) -> None:
        """Finish the drag: ``commit`` records one undo step; otherwise the drag is undone (Esc)."""
        history = self.parts.history
        if not history.dragging:
            return
        old = self._state
        start = history.end_drag(commit)
        if start is None:
            history.announce()
        else:
            self._restored(old, start, "move")

    # ------------------------------------------------------------------ hand-deformed pose
    @property
    def pose(self) -> NDArray[np.float64]:
        """(n, 3) hand-moved control positions for "deform by hand" (rest controls by default)."""
        return self.parts.pose.of(self._state.controls.points)

    def set_pose(self, indices: Sequence[int], xyz: ArrayLike) -> None:
        """Move controls of the pose (deform mode): no undo step, the weights stay valid."""
        idx = [self._state.controls.check_index(i) for i in indices]
        p = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
        if len(p) != len(idx):
            raise MedideformError("give one (x, y, z) per posed control point")
        self.parts.pose.set(self._state.controls.points, idx, p)

    def reset_pose(self) -> None:
        """Return the pose to the rest controls."""
        self.parts.pose.reset(self._state.controls.n)

    # ------------------------------------------------------------------ weights
    def weights_key(self) -> str:
        """Identifies (mesh, controls): a worker's result is valid only while this is unchanged."""
        return weights_key(self.parts.mesh.key, self._state.controls.points)

    @property
    def weights_ready(self) -> bool:
        return self.parts.weights.ready(self.weights_key())

    @property
    def weights(self) -> NDArray[np.float64] | None:
        """(N, n) weights for the current controls, or ``None`` while stale."""
        return self.parts.weights.get(self.weights_key())

    def weights_job(self) -> WeightsJob:
        """A snapshot to compute on a worker thread (``job.run(progress)``), then
        ``install_weights``."""
        mesh = self.parts.mesh
        mesh.need()
        return self.parts.weights.job(
            self.weights_key(), mesh.key, mesh.rest, self._state.controls.points
        )

    def compute_weights(self, progress: Progress | None = None) -> NDArray[np.float64]:
        """Weights for the current controls (from the cache when possible), installed at once.

        Raises
        ------
        OutsideHullError, ConvergenceError, Cancelled
        """
        if self.weights_ready:
            return self.weights
        self.check_inside()
        job = self.weights_job()
        w = job.run(progress)
        self.install_weights(job.key, w)
        return w

    def install_weights(self, key: str, weights: ArrayLike) -> bool:
        """Install a worker's result if ``key`` still matches the controls (and the shape)."""
        if not self.has_mesh or key != self.weights_key():
            return False
        shape = (len(self.parts.mesh.rest), self._state.controls.n)
        return self.parts.weights.install(key, weights, shape)

    # ------------------------------------------------------------------ motion
    def motion_names(self) -> list[str]:
        """Names of the motions that loaded."""
        return sorted(self.parts.motion.table())

    motion_problems = property(lambda self: self.parts.motion.problems)
    motion = property(lambda self: self.parts.motion.current, doc="The current Motion or None.")
    motion_params = property(lambda self: self.parts.motion.params)
    period = property(lambda self: self.parts.motion.period, doc="Seconds per cycle.")

    motion_unavailable = _forward(SessionMotion.unavailable, "motion")
    set_motion = _forward(SessionMotion.choose, "motion")  # MotionError: unknown, out of range
    set_motion_param = _forward(SessionMotion.set_param, "motion")
    frame_times = _forward(SessionMotion.frame_times, "motion")

    def add_keyframe(self, t: float) -> None:
        """Record the current pose at time ``t`` into the keyframes motion (one undo step);
        switches to it if another is chosen; a keyframe already at ``t`` is replaced."""
        self.parts.mesh.need()
        self.parts.motion.record(t, self.pose)

    def controls_at(self, t: float) -> NDArray[np.float64]:
        """(n, 3) control positions at time ``t`` seconds (the rest controls without a motion)."""
        st = self._state
        params = st.motion_params
        if st.motion_name is not None:
            params = self.parts.ejection.play_params(st)
        return self.parts.motion.positions(st, t, params)

    def deformed_points(
        self,
        controls: ArrayLike | None = None,
        t: float | None = None,
        rows: ArrayLike | None = None,
    ) -> NDArray[np.float64]:
        """(N, 3) deformed vertices ``W @ controls``.

        ``controls`` wins; else ``t`` gives the motion's controls at that time; else the pose.
        ``rows`` (K,) indices: only those vertices, ``W[rows] @ controls`` (K, 3) - a level-of-
        detail proxy on a vertex subset moves exactly like the mesh at its vertices.
        """
        key = self.weights_key()
        w = self.parts.weights.get(key) if rows is None else self.parts.weights.rows(key, rows)
        if w is None:
            raise MedideformError("the weights are not computed yet; compute them first")
        if controls is None:
            controls = self.controls_at(t) if t is not None else self.pose
        return deform(w, controls)

    # ------------------------------------------------------------------ ejection fraction
    solve_on_demand = property(
        lambda self: self.parts.ejection.solve_on_demand,
        lambda self, on: setattr(self.parts.ejection, "solve_on_demand", bool(on)),
        doc="Solve a missing calibration when a frame needs it (False in the window).",
    )
    calibration = property(lambda self: self.parts.ejection.current)

    requested_ejection_fraction = _forward(EjectionMatch.requested, "ejection")
    calibration_job = _forward(EjectionMatch.job, "ejection")
    install_calibration = _forward(EjectionMatch.install, "ejection")
    calibrate_ejection = _forward(EjectionMatch.calibrate, "ejection")
    ejection_fraction = _forward(EjectionMatch.fractions, "ejection")
    controls_ejection_fraction = _forward(EjectionMatch.controls_fraction, "ejection")

    # ------------------------------------------------------------------ metrics and files
    metrics_rows = frame_metrics.metrics_rows
    write_metrics_csv = frame_metrics.write_session_metrics
    save_session = files.save_session
    open_session = files.open_session
    import_controls = files.import_controls
    export_mesh = files.export_mesh
    export_series = files.export_series

    def metrics(self, points: ArrayLike) -> dict:
        """``volume_ml``, ``volume_change_pct``, ``max_displacement_mm``,
        ``mean_displacement_mm`` of one deformed frame (volumes None for an open mesh)."""
        return frame_metrics.measure(self.parts.mesh, points)

    def export_controls(self, path: str | Path) -> None:
        """Write the controls as .mrk.json (LPS)."""
        from medideform.io.controls import write_controls

        write_controls(path, self.controls)
