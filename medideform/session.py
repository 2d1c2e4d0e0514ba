"""The application state and its logic: one open mesh, its controls, weights, motion and history.

Qt-free and VTK-free (files go through ``medideform.io``). The GUI turns user actions into calls
on a :class:`Session` and listens to its events; the CLI drives the same object headless.

Events are ``(name, payload)`` pairs delivered synchronously on the calling thread:

- ``"mesh"`` ``{"report": MeshReport}``
- ``"controls"`` ``{"reason": "add"|"move"|"remove"|"set"|"undo"|"redo", "indices": [...]}``
- ``"weights"`` ``{"state": "stale"|"ready", ...}``
- ``"motion"`` ``{"name": str|None, "params": dict}``
- ``"pose"`` ``{"indices": [...]}`` (hand-deformed control positions changed; no undo step)
- ``"history"`` ``{"can_undo": bool, "can_redo": bool}``
- ``"ejection"`` ``{"key": str, "calibration": Calibration|None}`` (the heartbeat's controls
  were solved so the mesh ejects the fraction asked; see :mod:`medideform.ejection`)
"""

from __future__ import annotations

import copy
import hashlib
import logging
import math
import os
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from medideform.core import (
    CancelledError,
    OutsideHullError,
    deform,
    hull_points,
    outside_hull_mask,
    s_celestial_weights,
)
from medideform.ejection import (
    EF_BASIS,
    EF_PARAM,
    Calibration,
    CalibrationCache,
    CalibrationJob,
    calibration_key,
    controls_ejection_fraction,
    controls_over_cycle,
    mesh_ejection_fraction,
    sample_times,
)
from medideform.errors import (
    Cancelled,
    ExportError,
    MedideformError,
    MeshLoadError,
    MotionError,
    SessionFileError,
)
from medideform.history import History
from medideform.metrics import VolumeMeter, displacement_stats

log = logging.getLogger(__name__)

#: BLAS threads for the session's matrix products. ``W @ controls`` is (N, n) x (n, 3): memory
#: bound, and multithreaded OpenBLAS spins so badly on a busy 2-core machine that one thread was
#: 14x faster there (7 ms against 100 ms at 100k x 28). The weights solver is numba, not BLAS.
BLAS_THREADS = 1
#: Environment variables through which a user chooses the BLAS threads (then we leave them).
BLAS_ENV = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
#: Period used for timelines when no motion is chosen, in seconds.
DEFAULT_PERIOD_S = 1.0
#: Calibrations kept in memory (a slider dragged through values makes one each).
CALIBRATIONS_KEPT = 64
#: Most control points a session holds (hull included): each adds a column to the weights and a
#: unit of work per vertex; 300k points once asked for 58 GiB.
MAX_CONTROLS = 2000
#: Largest weight matrix (vertices x controls x 8 bytes) computed or held.
MAX_WEIGHTS_BYTES = 4 * 1024**3
#: Most frames one animation or export samples (cycles x period x fps, or --frames).
MAX_FRAMES = 100_000
#: Weight scheme stored in the cache key.
WEIGHT_SCHEME = "s"
#: Columns of the metrics CSV, each named with its unit.
METRICS_COLUMNS = (
    "time_s",
    "volume_ml",
    "volume_change_pct",
    "max_displacement_mm",
    "mean_displacement_mm",
)
#: Extra columns for a heartbeat: the cycle's ejection fraction, produced (by the mesh) and
#: requested, and the one of the control points' own configuration.
EF_COLUMNS = (
    "ejection_fraction_produced_pct",
    "ejection_fraction_requested_pct",
    "ejection_fraction_controls_pct",
)

Callback = Callable[[str, dict], None]
Progress = Callable[[int, int], bool | None]


@dataclass(frozen=True)
class _State:
    """One undo snapshot: the controls and the motion settings (never mesh or weights)."""

    points: NDArray[np.float64]
    labels: tuple[str, ...]
    is_hull: tuple[bool, ...]
    motion_name: str | None
    motion_params: dict = field(default_factory=dict)
    tag: str = ""  # lets consecutive edits of one parameter coalesce into one undo step


@dataclass(frozen=True)
class WeightsJob:
    """A snapshot of what the weights depend on, safe to compute on a worker thread.

    ``run(progress)`` touches no session state; hand its result to ``Session.install_weights``.
    """

    key: str
    points: NDArray[np.float64]
    controls: NDArray[np.float64]
    mesh_key: str
    cache: Any
    # The session's box for the last solve's SolverState: after an edit of one control the
    # next solve starts every point from its previous solution (s_celestial_weights checks
    # that the state matches these points and controls, and solves cold when it does not).
    solver_state: dict | None = None

    def run(self, progress: Progress | None = None) -> NDArray[np.float64]:
        """Weights from the cache, or computed (then stored in the cache).

        Raises
        ------
        OutsideHullError, ConvergenceError, Cancelled
        MedideformError
            The matrix would not fit in memory (refused before it is allocated).
        """
        from medideform.io.outputs import check_weights_memory

        check_weights_memory(len(self.points), len(self.controls))
        if self.cache is not None:
            try:
                cached = self.cache.get(
                    self.mesh_key,
                    self.controls,
                    len(self.points),
                    scheme=WEIGHT_SCHEME,
                    points=self.points,
                )
            except Exception as exc:  # a broken cache must never stop the work
                log.warning("weights cache unreadable: %s", exc)
                cached = None
            if cached is not None and np.shape(cached) == (len(self.points), len(self.controls)):
                if progress is not None:
                    progress(len(self.points), len(self.points))
                return np.asarray(cached, dtype=np.float64)
        cb = None
        if progress is not None:

            def cb(done: int, total: int) -> bool:
                return progress(done, total) is not False

        box = self.solver_state
        try:
            w, state = s_celestial_weights(
                self.points,
                self.controls,
                progress=cb,
                return_state=True,
                start=None if box is None else box.get("last"),
            )
        except CancelledError as exc:
            raise Cancelled("weight computation cancelled") from exc
        w = np.asarray(w, dtype=np.float64)
        if box is not None:
            box["last"] = state
        if self.cache is not None:
            try:
                self.cache.put(self.mesh_key, self.controls, w, scheme=WEIGHT_SCHEME)
            except Exception as exc:
                log.warning("weights cache not written: %s", exc)
        return w


_blas_limiter = None


def limit_blas_threads() -> None:
    """Run BLAS single-threaded in this process (once), unless the user set a thread count."""
    global _blas_limiter
    if _blas_limiter is not None or any(os.environ.get(k) for k in BLAS_ENV):
        return
    try:
        from threadpoolctl import threadpool_limits

        _blas_limiter = threadpool_limits(limits=BLAS_THREADS, user_api="blas")
    except Exception as exc:  # an exotic BLAS must not stop the program, only slow it
        log.info("BLAS threads not limited: %s", exc)
        _blas_limiter = False


def _label_options(labels, target_vertices, label_table) -> dict:
    """Label-map loading options in the form ``load_mesh`` and the session file take."""
    return {
        "labels": None if labels is None else [str(x) for x in labels],
        "target_vertices": None if target_vertices is None else int(target_vertices),
        "label_table": None if label_table is None else str(label_table),
    }


def _hull_labels() -> list[str]:
    return [f"H{k + 1}" for k in range(8)]


def _as_xyz(xyz: ArrayLike) -> NDArray[np.float64]:
    p = np.asarray(xyz, dtype=np.float64).reshape(-1)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise MedideformError(f"a control point needs three finite coordinates, got {xyz!r}")
    return p


def _frozen(a: ArrayLike) -> NDArray[np.float64]:
    arr = np.array(a, dtype=np.float64, copy=True)
    arr.setflags(write=False)
    return arr


class Session:
    """One open mesh with its controls, weights, motion, history and event subscribers.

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
        from medideform.io import units

        limit_blas_threads()
        try:
            self.unit_option = units.check_unit(unit or "auto", "--unit")
            self._export_unit = units.check_unit(export_unit, "--export-unit", allow_auto=False)
            self._export_space = units.check_space(export_space, "--export-space", allow_auto=False)
        except ValueError as exc:
            raise MedideformError(str(exc)) from None
        self.source_frame = units.INTERNAL
        self._subscribers: list[Callback] = []
        if cache_dir is False:
            self._cache = None
        else:
            from medideform.io.weights_cache import WeightsCache

            self._cache = WeightsCache(cache_dir)
        self._rest: NDArray[np.float64] | None = None
        self._faces: NDArray[np.int64] | None = None
        self.mesh_path: Path | None = None
        self.report = None
        self._mesh_key = ""
        self._mesh_sha256: str | None = None
        self._load_options: dict = {}
        self._volume: VolumeMeter | None = None
        self._rest_volume_mm3: float | None = None
        self._state = _State(np.zeros((0, 3)), (), (), None, {})
        self._history: History[_State] = History(self._state)
        self._drag_start: _State | None = None
        self._weights: NDArray[np.float64] | None = None
        self._solver_state: dict = {}
        self._weights_for = ""
        self._pose: NDArray[np.float64] | None = None
        self._motions: dict | None = None
        self._calibrations: dict[str, Calibration | None] = {}
        self._calibrating: set[str] = set()
        self._last_calibration: Calibration | None = None
        #: Solve a missing calibration when a frame needs it (headless use). A window sets
        #: False and runs ``calibration_job()`` on a worker instead.
        self.solve_on_demand = True
        self._ef_cache = None if self._cache is None else CalibrationCache(self._cache.directory)
        from medideform.plugins import start_plugin_check

        start_plugin_check()  # the plugins' child-process check overlaps with loading the mesh
        self._motion_problems: list = []
        self.camera: dict | None = None
        self.extra: dict = {}

    # ------------------------------------------------------------------ events
    def subscribe(self, callback: Callback) -> Callable[[], None]:
        """Call ``callback(name, payload)`` on every event; returns the unsubscribe function."""
        self._subscribers.append(callback)

        def unsubscribe() -> None:
            if callback in self._subscribers:
                self._subscribers.remove(callback)

        return unsubscribe

    def _emit(self, name: str, payload: dict) -> None:
        for cb in list(self._subscribers):
            try:
                cb(name, payload)
            except Exception:  # a broken listener must not corrupt the session
                log.exception("session event listener failed on %s", name)

    def _emit_history(self) -> None:
        self._emit("history", {"can_undo": self.can_undo, "can_redo": self.can_redo})

    @property
    def cache_dir(self) -> Path | None:
        """Directory of the weights cache (None when the session has no cache), so a recorder
        in another process can reuse the weights this session computed."""
        return None if self._cache is None else Path(self._cache.directory)

    # ------------------------------------------------------------------ mesh
    @property
    def has_mesh(self) -> bool:
        return self._rest is not None

    @property
    def rest_points(self) -> NDArray[np.float64]:
        """(N, 3) float64 read-only rest vertices."""
        self._need_mesh()
        return self._rest

    @property
    def faces(self) -> NDArray[np.int64]:
        """(M, 3) int64 read-only triangles."""
        self._need_mesh()
        return self._faces

    @property
    def mesh_sha256(self) -> str | None:
        """SHA-256 of the mesh file as opened (``None`` before a mesh is open)."""
        if self._mesh_sha256 is None and self.mesh_path is not None:
            from medideform.io.project import sha256_file

            self._mesh_sha256 = sha256_file(self.mesh_path)
        return self._mesh_sha256

    @property
    def is_closed(self) -> bool:
        """True when the mesh encloses a volume (every edge shared by two triangles)."""
        return bool(self._volume is not None and self._volume.closed)

    def _need_mesh(self) -> None:
        if self._rest is None:
            raise MedideformError("open a mesh first")

    @property
    def export_frame(self):
        """The ``FileFrame`` exports are written in: the input's unit and space unless
        ``set_export_frame`` (``--export-unit``/``--export-space``) chose others."""
        from medideform.io.units import resolve_export

        return resolve_export(self.source_frame, self._export_unit, self._export_space)

    def set_export_frame(self, unit: str | None = None, space: str | None = None) -> None:
        """Write exports in ``unit`` (mm/cm/m) and ``space`` (LPS/RAS); None: the input's."""
        from medideform.io import units

        try:
            self._export_unit = units.check_unit(unit, "export unit", allow_auto=False)
            self._export_space = units.check_space(space, "export space", allow_auto=False)
        except ValueError as exc:
            raise MedideformError(str(exc)) from None

    def unit_notice(self) -> str | None:
        """One line announcing a guessed unit other than mm for the open mesh, else None."""
        if self.report is None or self.mesh_path is None:
            return None
        return self.report.notice(self.mesh_path.name)

    def open_mesh(
        self,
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

        ``unit`` (default: the session's ``unit_option``) is the file's length unit or "auto".
        For a label map, ``labels`` chooses the organs (names or values; several organs share
        one set of controls and one motion), ``target_vertices`` their vertex budget and
        ``label_table`` a file of label names; all are kept in the session file.

        Returns
        -------
        MeshReport
        """
        from medideform.io.meshes import load_mesh

        label_opts = _label_options(labels, target_vertices, label_table)
        loaded = load_mesh(
            path, decimate=decimate, keep=keep, unit=unit or self.unit_option, **label_opts
        )
        self._install_mesh(
            loaded,
            Path(path),
            {
                "decimate": decimate,
                "keep": keep,
                **{k: v for k, v in label_opts.items() if v is not None},
            },
        )
        self.camera = None  # a view of the previous mesh would point at nothing
        hull = hull_points(self._rest)
        self._state = _State(
            _frozen(hull),
            tuple(_hull_labels()),
            (True,) * 8,
            self._state.motion_name,
            copy.deepcopy(self._state.motion_params),
        )
        self._history.reset(self._state)
        self._controls_changed("set", list(range(8)))
        self._emit("mesh", {"report": self.report})
        self._emit_history()
        return self.report

    def _install_mesh(self, loaded, path: Path, options: dict) -> None:
        pts = np.array(loaded.points, dtype=np.float64)
        faces = np.array(loaded.faces, dtype=np.int64)
        pts.setflags(write=False)
        faces.setflags(write=False)
        self._rest, self._faces = pts, faces
        self.mesh_path = path.resolve()
        self.report = loaded.report
        self.source_frame = loaded.frame
        self._mesh_sha256 = None
        self._load_options = options
        # The cache key hashes what the weights depend on: the loaded vertices (after any
        # cleaning or decimation), not the file bytes.
        h = hashlib.sha256()
        h.update(pts.tobytes())
        h.update(faces.tobytes())
        self._mesh_key = h.hexdigest()
        self._volume = VolumeMeter(faces, len(pts))
        self._rest_volume_mm3 = self._volume.volume_mm3(pts)
        self._weights = None
        self._weights_for = ""
        self._solver_state = {}  # a new mesh: the last solve's state belongs to the old one
        self._pose = None
        self._drag_start = None

    # ------------------------------------------------------------------ controls
    @property
    def controls(self):
        """A copy of the controls as ``ControlPoints`` (points (n, 3), labels, is_hull)."""
        from medideform.io.controls import ControlPoints

        st = self._state
        return ControlPoints(
            points=np.array(st.points),
            labels=list(st.labels),
            is_hull=np.array(st.is_hull, dtype=bool),
        )

    @property
    def control_points(self) -> NDArray[np.float64]:
        """(n, 3) float64 read-only rest positions of the controls."""
        return self._state.points

    @property
    def is_hull(self) -> NDArray[np.bool_]:
        """(n,) bool: which controls are hull points."""
        return np.array(self._state.is_hull, dtype=bool)

    @property
    def labels(self) -> list[str]:
        return list(self._state.labels)

    def _next_label(self) -> str:
        used = set(self._state.labels)
        k = 1
        while f"P{k}" in used:
            k += 1
        return f"P{k}"

    def _check_index(self, i: int) -> int:
        n = len(self._state.labels)
        i = int(i)
        if not 0 <= i < n:
            raise MedideformError(f"no control point {i}: there are {n} (0..{n - 1})")
        return i

    def _replace(
        self,
        *,
        points=None,
        labels=None,
        is_hull=None,
        motion_name=...,
        motion_params=None,
        tag: str = "",
    ) -> _State:
        st = self._state
        if points is not None and len(points) > MAX_CONTROLS:
            need = ""
            if self._rest is not None:
                from medideform.io.outputs import format_bytes, matrix_bytes

                need = (
                    f"; their weights for {len(self._rest)} vertices would need about "
                    f"{format_bytes(matrix_bytes(len(self._rest), len(points)))} of memory"
                )
            raise MedideformError(
                f"{len(points)} control points are too many: the limit is "
                f"{MAX_CONTROLS} (hull points included){need}"
            )
        return _State(
            points=_frozen(st.points if points is None else points),
            labels=tuple(st.labels if labels is None else labels),
            is_hull=tuple(st.is_hull if is_hull is None else is_hull),
            motion_name=st.motion_name if motion_name is ... else motion_name,
            motion_params=copy.deepcopy(
                st.motion_params if motion_params is None else motion_params
            ),
            tag=tag,
        )

    def _commit(
        self,
        new: _State,
        reason: str,
        indices: list[int],
        *,
        controls_changed: bool = True,
        motion_changed: bool = False,
    ) -> None:
        """Make ``new`` current, record one undo step (unless dragging) and emit events."""
        self._state = new
        if self._drag_start is None:
            top = self._history.current
            if new.tag and top.tag == new.tag and self._history.can_undo:
                # Same parameter edited again (a slider): replace the step instead of piling up.
                self._history.undo()
            self._history.push(new)
        if controls_changed:
            self._controls_changed(reason, indices)
        if motion_changed:
            self._emit(
                "motion", {"name": new.motion_name, "params": copy.deepcopy(new.motion_params)}
            )
        if self._drag_start is None:
            self._emit_history()

    def _controls_changed(self, reason: str, indices: list[int]) -> None:
        # A pose belongs to the rest controls it was made from; weights go stale with them.
        self._pose = None
        self._emit("controls", {"reason": reason, "indices": list(indices)})
        self._emit("weights", {"state": "stale", "key": self.weights_key()})

    def add_control(self, xyz: ArrayLike, label: str | None = None) -> int:
        """Add a free control point; returns its index."""
        self._need_mesh()
        p = _as_xyz(xyz)
        st = self._state
        label = label or self._next_label()
        new = self._replace(
            points=np.vstack([st.points, p]),
            labels=[*st.labels, label],
            is_hull=[*st.is_hull, False],
        )
        i = len(st.labels)
        self._commit(new, "add", [i])
        return i

    def move_control(self, i: int, xyz: ArrayLike) -> None:
        """Move one control point (one undo step, or part of the drag in progress)."""
        self.move_controls([i], np.asarray(xyz, dtype=np.float64).reshape(1, 3))

    def move_controls(self, indices: Sequence[int], xyz: ArrayLike) -> None:
        """Move several control points at once: one undo step.

        Parameters
        ----------
        indices : (k,) int
        xyz : (k, 3) float
        """
        self._need_mesh()
        idx = [self._check_index(i) for i in indices]
        p = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
        if len(p) != len(idx) or not np.all(np.isfinite(p)):
            raise MedideformError("give one finite (x, y, z) per moved control point")
        pts = np.array(self._state.points)
        pts[idx] = p
        self._commit(self._replace(points=pts), "move", idx)

    def remove_control(self, i: int) -> None:
        """Remove a free control point (hull points cannot be removed)."""
        i = self._check_index(i)
        st = self._state
        if st.is_hull[i]:
            raise MedideformError("hull points keep the mesh inside the controls; move it instead")
        keep = [k for k in range(len(st.labels)) if k != i]
        new = self._replace(
            points=st.points[keep],
            labels=[st.labels[k] for k in keep],
            is_hull=[st.is_hull[k] for k in keep],
        )
        self._commit(new, "remove", [i])

    def rename_control(self, i: int, label: str) -> None:
        """Give control ``i`` a new label (one undo step)."""
        i = self._check_index(i)
        label = str(label).strip()
        if not label:
            raise MedideformError("a control point label cannot be empty")
        labels = list(self._state.labels)
        labels[i] = label
        self._commit(self._replace(labels=labels), "set", [i])

    def set_controls(self, cp, reason: str = "set") -> None:
        """Replace all controls with ``cp`` (a ``ControlPoints``), one undo step."""
        self._need_mesh()
        pts = np.asarray(cp.points, dtype=np.float64).reshape(-1, 3)
        is_hull = [bool(h) for h in np.asarray(cp.is_hull, dtype=bool).reshape(-1)]
        labels = list(cp.labels) if cp.labels is not None else []
        if len(labels) != len(pts):
            labels = [None] * len(pts)
        if len(is_hull) != len(pts):
            raise MedideformError("each control point needs a hull/free flag")
        if len(pts) < 4 or not np.all(np.isfinite(pts)):
            raise MedideformError("at least 4 finite control points are needed to enclose the mesh")
        nfree = 0
        for k in range(len(labels)):
            if not labels[k]:
                if is_hull[k]:
                    labels[k] = f"H{sum(is_hull[: k + 1])}"
                else:
                    nfree += 1
                    labels[k] = f"P{nfree}"
        new = self._replace(points=pts, labels=labels, is_hull=is_hull)
        self._commit(new, reason, list(range(len(pts))))

    def reset_controls(self) -> None:
        """Back to the 8 hull points only (one undo step)."""
        self._need_mesh()
        new = self._replace(
            points=hull_points(self._rest), labels=_hull_labels(), is_hull=[True] * 8
        )
        self._commit(new, "set", list(range(8)))

    def use_suggested_controls(self) -> int:
        """Hull points plus the current motion's suggested free points; returns the free count."""
        self._need_mesh()
        motion = self.motion
        if motion is not None:
            own = motion.own_controls(self._state.motion_params)
            if own is not None:
                return self._use_own_controls(*own)
        hull = hull_points(self._rest)
        extra = np.zeros((0, 3))
        if motion is not None:
            suggested = motion.suggest_controls(np.array(self._rest))
            if suggested is not None:
                extra = np.asarray(suggested, dtype=np.float64).reshape(-1, 3)
        if len(extra):
            # A suggestion outside the hull box would make the weights fail: keep it inside.
            outside = outside_hull_mask(extra, hull)
            extra = extra[~outside]
        labels = _hull_labels() + [f"P{k + 1}" for k in range(len(extra))]
        new = self._replace(
            points=np.vstack([hull, extra]),
            labels=labels,
            is_hull=[True] * 8 + [False] * len(extra),
        )
        self._commit(new, "set", list(range(len(labels))))
        return len(extra)

    def _use_own_controls(self, points: NDArray, is_hull: NDArray, labels: list) -> int:
        # A learned motion brings the controls it was fitted with; they must enclose this mesh
        # (they do on the series' frame 0, not on another organ until it is transferred).
        try:
            outside = int(outside_hull_mask(self._rest, points).sum())
        except ValueError as exc:
            raise MotionError(f"the motion's own control points are unusable: {exc}") from exc
        if outside:
            raise MotionError(
                f"{outside} of {len(self._rest)} mesh vertices lie outside the control points "
                f"that motion '{self.motion.name}' brings (it was made for another mesh); map it "
                "onto this mesh first with `medideform transfer`"
            )
        from medideform.io.controls import ControlPoints

        self.set_controls(
            ControlPoints(points=points, labels=[s or "" for s in labels], is_hull=is_hull)
        )
        return int((~np.asarray(is_hull, dtype=bool)).sum())

    def check_inside(self) -> None:
        """Raise ``OutsideHullError`` when mesh vertices lie outside the controls' hull."""
        self._need_mesh()
        try:
            mask = outside_hull_mask(self._rest, self._state.points)
        except ValueError as exc:
            raise OutsideHullError(str(exc)) from exc
        n = int(mask.sum())
        if n:
            raise OutsideHullError(
                f"{n} of {len(mask)} mesh vertices lie outside the control points' hull; "
                "move the hull points outwards or reset the controls",
                np.flatnonzero(mask),
            )

    # ------------------------------------------------------------------ history and drag
    @property
    def can_undo(self) -> bool:
        return self._drag_start is None and self._history.can_undo

    @property
    def can_redo(self) -> bool:
        return self._drag_start is None and self._history.can_redo

    def _restore(self, st: _State, reason: str) -> None:
        old = self._state
        self._state = st
        ctrl = (
            old.labels != st.labels
            or old.is_hull != st.is_hull
            or old.points.shape != st.points.shape
            or not np.array_equal(old.points, st.points)
        )
        mot = old.motion_name != st.motion_name or old.motion_params != st.motion_params
        if ctrl:
            self._controls_changed(reason, list(range(len(st.labels))))
        if mot:
            self._emit(
                "motion", {"name": st.motion_name, "params": copy.deepcopy(st.motion_params)}
            )
        self._emit_history()

    def undo(self) -> bool:
        """Step back one edit; False when there is nothing to undo (or a drag is live)."""
        if not self.can_undo:
            return False
        self._restore(self._history.undo(), "undo")
        return True

    def redo(self) -> bool:
        """Redo the last undone edit; False when there is nothing to redo."""
        if not self.can_redo:
            return False
        self._restore(self._history.redo(), "redo")
        return True

    def begin_drag(self) -> None:
        """Start a live drag: moves until ``end_drag`` collapse into one undo step."""
        if self._drag_start is None:
            self._drag_start = self._state

    def end_drag(self, commit: bool = True) -> None:
        """Finish the drag: ``commit`` records one undo step; otherwise the drag is undone (Esc)."""
        start = self._drag_start
        if start is None:
            return
        self._drag_start = None
        if commit:
            if self._state is not start:
                self._history.push(self._state)
            self._emit_history()
        else:
            self._restore(start, "move")

    # ------------------------------------------------------------------ hand-deformed pose
    @property
    def pose(self) -> NDArray[np.float64]:
        """(n, 3) hand-moved control positions for "deform by hand" (rest controls by default)."""
        if self._pose is None:
            return np.array(self._state.points)
        return np.array(self._pose)

    def set_pose(self, indices: Sequence[int], xyz: ArrayLike) -> None:
        """Move controls of the pose (deform mode): no undo step, the weights stay valid."""
        idx = [self._check_index(i) for i in indices]
        p = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
        if len(p) != len(idx):
            raise MedideformError("give one (x, y, z) per posed control point")
        pose = self.pose
        pose[idx] = p
        self._pose = pose
        self._emit("pose", {"indices": idx})

    def reset_pose(self) -> None:
        """Return the pose to the rest controls."""
        self._pose = None
        self._emit("pose", {"indices": list(range(len(self._state.labels)))})

    # ------------------------------------------------------------------ weights
    def weights_key(self) -> str:
        """Identifies (mesh, controls): a worker's result is valid only while this is unchanged."""
        h = hashlib.sha256(self._mesh_key.encode())
        h.update(np.ascontiguousarray(self._state.points).tobytes())
        h.update(WEIGHT_SCHEME.encode())
        return h.hexdigest()

    @property
    def weights_ready(self) -> bool:
        return self._weights is not None and self._weights_for == self.weights_key()

    @property
    def weights(self) -> NDArray[np.float64] | None:
        """(N, n) weights for the current controls, or ``None`` while stale."""
        return self._weights if self.weights_ready else None

    def weights_job(self) -> WeightsJob:
        """A snapshot to compute on a worker thread (``job.run(progress)``), then ``install_weights``."""
        self._need_mesh()
        need = len(self._rest) * len(self._state.points) * 8
        if need > MAX_WEIGHTS_BYTES:
            raise MedideformError(
                f"the weights would take {need / 2**30:.1f} GiB ({len(self._rest):,} vertices x "
                f"{len(self._state.points)} control points); the limit is "
                f"{MAX_WEIGHTS_BYTES / 2**30:.0f} GiB: decimate the mesh or use fewer points"
            )
        return WeightsJob(
            key=self.weights_key(),
            points=self._rest,
            controls=np.array(self._state.points),
            mesh_key=self._mesh_key,
            cache=self._cache,
            solver_state=self._solver_state,
        )

    def compute_weights(self, progress: Progress | None = None) -> NDArray[np.float64]:
        """Weights for the current controls (from the cache when possible), installed at once.

        Raises
        ------
        OutsideHullError, ConvergenceError, Cancelled
        """
        if self.weights_ready:
            return self._weights
        self.check_inside()
        job = self.weights_job()
        w = job.run(progress)
        self.install_weights(job.key, w)
        return w

    def install_weights(self, key: str, weights: ArrayLike) -> bool:
        """Install a worker's result if ``key`` still matches the controls; emits ``"weights"``."""
        if not self.has_mesh or key != self.weights_key():
            return False
        w = np.asarray(weights, dtype=np.float64)
        if w.shape != (len(self._rest), len(self._state.labels)):
            return False
        self._weights = w
        self._weights_for = key
        self._emit("weights", {"state": "ready", "key": key})
        return True

    # ------------------------------------------------------------------ motion
    def _motion_table(self) -> dict:
        if self._motions is None:
            from medideform.plugins import discover_motions

            found, problems = discover_motions()
            self._motions = dict(found)
            self._motion_problems = list(problems)
        return self._motions

    def motion_names(self) -> list[str]:
        """Names of the motions that loaded."""
        return sorted(self._motion_table())

    @property
    def motion_problems(self) -> list:
        """The plugins that were skipped (``PluginProblem``: name, reason, source)."""
        self._motion_table()
        return list(self._motion_problems)

    def motion_unavailable(self, name: str) -> str | None:
        """Why the motion ``name`` cannot be used (one line), or None if it can."""
        from medideform.plugins import unavailable_reason

        table = self._motion_table()
        motion = table.get(name)
        if motion is not None:
            return getattr(motion, "stopped", None)
        return unavailable_reason(name, table, self._motion_problems)

    def _get_motion(self, name: str):
        table = self._motion_table()
        if name not in table:
            raise MotionError(self.motion_unavailable(name))
        return table[name]

    @property
    def motion(self):
        """The current ``Motion`` or ``None``."""
        name = self._state.motion_name
        return None if name is None else self._get_motion(name)

    @property
    def motion_params(self) -> dict:
        """A copy of the current motion's validated parameters."""
        return copy.deepcopy(self._state.motion_params)

    def set_motion(self, name: str | None, params: dict | None = None) -> None:
        """Choose a motion (``None``: none) with ``params`` overriding its defaults.

        Raises
        ------
        MotionError
            Unknown motion, unknown parameter or a value out of range.
        """
        if name is None:
            new = self._replace(motion_name=None, motion_params={})
        else:
            motion = self._get_motion(name)
            full = self._validate(motion, dict(params or {}))
            new = self._replace(motion_name=name, motion_params=full)
        self._commit(new, "set", [], controls_changed=False, motion_changed=True)

    def set_motion_param(self, key: str, value: Any) -> None:
        """Change one parameter of the current motion (validated; consecutive edits of the same
        key are one undo step)."""
        motion = self.motion
        if motion is None:
            raise MotionError("choose a motion before setting its parameters")
        params = dict(self._state.motion_params)
        params[key] = value
        full = self._validate(motion, params)
        self._commit(
            self._replace(motion_params=full, tag=f"param:{key}"),
            "set",
            [],
            controls_changed=False,
            motion_changed=True,
        )

    @staticmethod
    def _validate(motion, params: dict) -> dict:
        try:
            return dict(motion.validate(params))
        except MedideformError as exc:
            if isinstance(exc, MotionError):
                raise
            raise MotionError(str(exc)) from exc

    @property
    def period(self) -> float:
        """Seconds per cycle of the current motion (``DEFAULT_PERIOD_S`` without one)."""
        motion = self.motion
        if motion is None:
            return DEFAULT_PERIOD_S
        return float(motion.period(self._state.motion_params))

    def controls_at(self, t: float) -> NDArray[np.float64]:
        """(n, 3) control positions at time ``t`` seconds (the rest controls without a motion)."""
        st = self._state
        motion = self.motion
        if motion is None:
            return np.array(st.points)
        pos = motion.positions(
            np.array(st.points), np.array(st.is_hull, dtype=bool), float(t), self._plugin_params(st)
        )
        pos = np.asarray(pos, dtype=np.float64)
        if pos.shape != st.points.shape:
            raise MotionError(
                f"motion {st.motion_name!r} returned {pos.shape} positions for "
                f"{len(st.points)} controls"
            )
        return pos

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
        w = self.weights
        if w is None:
            raise MedideformError("the weights are not computed yet; compute them first")
        if controls is None:
            controls = self.controls_at(t) if t is not None else self.pose
        if rows is not None:
            w = w[np.asarray(rows, dtype=np.intp)]
        return deform(w, controls)

    def frame_times(
        self, fps: float = 30, cycles: float = 1.0, frames: int | None = None
    ) -> NDArray[np.float64]:
        """(F,) frame times in seconds: frame 0 is t = 0 (rest), the loop end is excluded.

        Without ``frames`` the count is ``round(cycles * period * fps)``; with it exactly
        ``frames`` samples span the ``cycles`` uniformly, so the video loops seamlessly.
        """
        if not (fps > 0 and math.isfinite(fps)):
            raise MedideformError(f"fps must be a positive number, got {fps}")
        if not (cycles > 0 and math.isfinite(cycles)):
            raise MedideformError(f"cycles must be a positive number, got {cycles}")
        duration = cycles * self.period
        if frames is None:
            wanted = duration * fps
            if not wanted <= MAX_FRAMES:
                raise MedideformError(
                    f"{cycles:g} cycles x {self.period:g} s x {fps:g} fps would be {wanted:,.0f} "
                    f"frames; the limit is {MAX_FRAMES:,}: lower the frame rate or the cycles"
                )
            n = max(1, int(round(wanted)))
        else:
            n = int(frames)
            if not 1 <= n <= MAX_FRAMES:
                raise MedideformError(f"frames must be from 1 to {MAX_FRAMES:,}, got {frames}")
        return np.arange(n, dtype=np.float64) * (duration / n)

    # ------------------------------------------------------------------ metrics
    def metrics(self, points: ArrayLike) -> dict:
        """Measurements of one deformed frame.

        Returns
        -------
        dict
            ``volume_ml`` (None for an open mesh), ``volume_change_pct`` (from rest),
            ``max_displacement_mm``, ``mean_displacement_mm``.
        """
        self._need_mesh()
        vol = self._volume.volume_mm3(points)
        rest = self._rest_volume_mm3
        mx, mean = displacement_stats(points, self._rest)
        return {
            "volume_ml": None if vol is None else vol / 1000.0,
            "volume_change_pct": (None if vol is None or not rest else 100.0 * (vol - rest) / rest),
            "max_displacement_mm": mx,
            "mean_displacement_mm": mean,
        }

    @property
    def ejection_fraction_basis(self) -> str | None:
        """What the produced ejection fraction is measured on: ``"closed surface"``,
        ``"N holes capped"``, or ``None`` (no volume can be measured)."""
        if self._volume is None:
            return None
        if self._volume.closed:
            return "closed surface"
        holes = self._volume.holes
        if holes:
            return f"{holes} hole{'s' if holes > 1 else ''} capped"
        return None

    def requested_ejection_fraction(self) -> float | None:
        """The ejection fraction the heartbeat was asked for (its parameter), else ``None``."""
        value = self._state.motion_params.get(EF_PARAM)
        return None if value is None else float(value)

    # ------------------------------------------------------------------ ejection calibration
    def _calibration_key(self, st: _State) -> str | None:
        """Key of the calibration ``st`` needs, or None when its parameters are used as given.

        A heartbeat whose ``ejection_basis`` is ``"mesh"`` on a mesh with a measurable volume
        needs one, once the weights are ready (the mesh's response depends on them).
        """
        if (
            st.motion_params.get(EF_BASIS) != "mesh"
            or EF_PARAM not in st.motion_params
            or self.ejection_fraction_basis is None
            or not self.weights_ready
        ):
            return None
        return calibration_key(
            self._mesh_key,
            st.points,
            np.array(st.is_hull, dtype=bool),
            str(st.motion_name),
            st.motion_params,
        )

    def calibration_job(self) -> CalibrationJob | None:
        """A snapshot to solve on a worker (``job.run()``), then ``install_calibration``.

        ``None`` when nothing needs solving (no mesh-basis heartbeat, no volume, weights not
        ready, already solved, or being solved). Until the result is installed, the motion plays with a
        provisional contraction instead of solving on the calling (GUI) thread.
        """
        key = self._calibration_key(self._state)
        if key is None or key in self._calibrations or key in self._calibrating:
            return None
        return self._calibration_job(key)

    def _calibration_job(self, key: str) -> CalibrationJob:
        st = self._state
        self._calibrating.add(key)
        return CalibrationJob(
            key=key,
            meter=self._volume,
            weights=self._weights,
            motion=self._get_motion(st.motion_name),
            rest_controls=np.array(st.points),
            is_hull=np.array(st.is_hull, dtype=bool),
            params=copy.deepcopy(st.motion_params),
            cache=self._ef_cache,
        )

    def install_calibration(self, key: str, calibration: Calibration | None) -> None:
        """Keep a worker's calibration (any key: a later edit may come back to it); emits
        ``"ejection"``. ``calibration=None`` (failed or cancelled) only clears the pending mark."""
        self._calibrating.discard(key)
        if calibration is None:
            return
        while len(self._calibrations) >= CALIBRATIONS_KEPT:
            self._calibrations.pop(next(iter(self._calibrations)))
        self._calibrations[key] = calibration
        self._last_calibration = calibration
        self._emit("ejection", {"key": key, "calibration": calibration})

    def calibrate_ejection(self) -> Calibration | None:
        """Solve now (on this thread) what the current heartbeat needs; returns it, or None
        when its parameters are used as given."""
        st = self._state
        key = self._calibration_key(st)
        if key is None:
            return None
        if key not in self._calibrations:
            job = self._calibration_job(key)
            try:
                cal = job.run()
            except BaseException:
                self._calibrating.discard(key)
                raise
            self.install_calibration(key, cal)
        return self._calibrations.get(key)

    @property
    def calibration(self) -> Calibration | None:
        """The current heartbeat's calibration, when solved (else None)."""
        key = self._calibration_key(self._state)
        return None if key is None else self._calibrations.get(key)

    def _plugin_params(self, st: _State) -> dict:
        """The parameters handed to the plugin: the solved controls' value for a mesh basis."""
        key = self._calibration_key(st)
        if key is None:
            return st.motion_params
        cal = self._calibrations.get(key)
        if (
            cal is None
            and self.solve_on_demand
            and key not in self._calibrating
            and st is self._state
        ):
            cal = self.calibrate_ejection()
        if cal is not None:
            value = cal.controls
        else:
            # Being solved on a worker: play the last solution scaled to the new target.
            last = self._last_calibration
            asked = float(st.motion_params[EF_PARAM])
            value = (
                asked if last is None or last.target <= 0 else asked * last.controls / last.target
            )
            spec = self._get_motion(st.motion_name).parameter(EF_PARAM)
            value = min(max(value, float(spec.minimum or 0.0)), float(spec.maximum or 1.0))
        return {**st.motion_params, EF_PARAM: value, EF_BASIS: "controls"}

    def _cycle_controls(self, st: _State, times: Iterable[float]) -> NDArray[np.float64]:
        motion = self._get_motion(st.motion_name)
        return controls_over_cycle(
            motion,
            np.array(st.points),
            np.array(st.is_hull, dtype=bool),
            self._plugin_params(st),
            np.asarray(list(times), dtype=float),
        )

    def ejection_fraction(
        self, times: Iterable[float] | None = None
    ) -> tuple[float | None, float | None]:
        """(produced, requested) ejection fraction as fractions (0..1).

        ``produced`` is ``(EDV - ESV) / EDV`` of the mesh's enclosed volume over ``times``
        (default: ``medideform.ejection.EF_SAMPLES_PER_CYCLE`` samples of one cycle, so a
        short video does not miss end-systole); an open mesh whose holes are simple loops (an atrium's vein openings) is
        measured with each hole capped by a fan (see ``ejection_fraction_basis``). ``None``
        when no volume can be measured, without weights, or for a motion without an
        ``ejection_fraction`` parameter (then ``requested`` is ``None`` too).
        """
        requested = self.requested_ejection_fraction()
        if requested is not None and requested > 1.0:  # a plugin that counts in percent
            requested /= 100.0
        st, w = self._state, self.weights
        if requested is None or self.ejection_fraction_basis is None or w is None:
            return None, requested
        if times is None:
            times = sample_times(self.period)
        produced = mesh_ejection_fraction(self._volume, w, self._cycle_controls(st, times))
        return produced, requested

    def controls_ejection_fraction(self, times: Iterable[float] | None = None) -> float | None:
        """Ejection fraction (0..1) of the control points' own configuration: the convex hull
        of the free controls over ``times`` (default: one cycle's samples). ``None`` for a
        motion without an ``ejection_fraction`` or fewer than four free controls."""
        st = self._state
        if self.requested_ejection_fraction() is None:
            return None
        if times is None:
            times = sample_times(self.period)
        return controls_ejection_fraction(
            self._cycle_controls(st, times), np.array(st.is_hull, dtype=bool)
        )

    def metrics_rows(self, times: Iterable[float], progress: Progress | None = None) -> list[dict]:
        """Metrics of the frames at ``times`` (each row also holds ``time_s``)."""
        times = list(times)
        rows = []
        for k, t in enumerate(times):
            row = {"time_s": float(t), **self.metrics(self.deformed_points(t=float(t)))}
            rows.append(row)
            if progress is not None and progress(k + 1, len(times)) is False:
                raise Cancelled("metrics cancelled")
        return rows

    def write_metrics_csv(
        self, path: str | Path, times: Iterable[float], progress: Progress | None = None
    ) -> Path:
        """Write per-frame metrics at ``times`` as CSV (atomically); returns the path."""
        rows = self.metrics_rows(times, progress)
        heartbeat = self.requested_ejection_fraction() is not None
        ejection = self.ejection_fraction() if heartbeat else None
        controls = self.controls_ejection_fraction() if heartbeat else None
        return write_metrics_csv(
            path, rows, ejection, protect=self._protected(), controls_ef=controls
        )

    # ------------------------------------------------------------------ keyframes
    def add_keyframe(self, t: float) -> None:
        """Record the current pose at time ``t`` into the keyframes motion (one undo step).

        Switches to the keyframes motion if another is chosen; a keyframe already at ``t`` is
        replaced.
        """
        self._need_mesh()
        motion = self._get_motion("keyframes")
        params = (
            dict(self._state.motion_params)
            if self._state.motion_name == "keyframes"
            else dict(motion.validate({}))
        )
        frames = [dict(k) for k in params.get("keyframes", []) or []]
        t = float(t)
        frames = [k for k in frames if abs(float(k["t"]) - t) > 1e-9]
        frames.append({"t": t, "positions": self.pose.tolist()})
        frames.sort(key=lambda k: float(k["t"]))
        params["keyframes"] = frames
        full = self._validate(motion, params)
        self._commit(
            self._replace(motion_name="keyframes", motion_params=full),
            "set",
            [],
            controls_changed=False,
            motion_changed=True,
        )

    # ------------------------------------------------------------------ files
    def _protected(self) -> tuple[Path, ...]:
        return (self.mesh_path,) if self.mesh_path is not None else ()

    def save_session(self, path: str | Path) -> Path:
        """Write the session (.mdf.json) atomically."""
        from medideform.io.project import SessionState, save_session

        self._need_mesh()
        extra = dict(self.extra)
        extra["load_options"] = dict(self._load_options)
        state = SessionState(
            mesh_path=str(self.mesh_path),
            mesh_sha256=self.mesh_sha256,
            controls=self.controls,
            motion=self._state.motion_name,
            motion_params=self.motion_params,
            camera=self.camera,
            extra=extra,
            mesh_unit=self.source_frame.unit,
            mesh_space=self.source_frame.space,
            export_unit=self._export_unit,
            export_space=self._export_space,
        )
        save_session(path, state)
        return Path(path)

    def open_session(self, path: str | Path) -> list[str]:
        """Open a session file: its mesh, controls and motion; returns warnings to show."""
        from medideform.io.meshes import load_mesh
        from medideform.io.project import load_session

        state, warnings = load_session(path)
        warnings = list(warnings or [])
        extra = dict(state.extra or {})
        opts = dict(extra.pop("load_options", {}) or {})
        mesh_path = Path(state.mesh_path)
        if not mesh_path.is_file():
            raise MeshLoadError(warnings[0] if warnings else f"mesh {mesh_path} not found")
        # The unit and space decided when the session was saved win over a guess, so the
        # controls (stored in LPS mm) land where they were placed.
        unit = state.mesh_unit or self.unit_option
        if state.mesh_unit and self.unit_option not in ("auto", state.mesh_unit):
            warnings.append(
                f"--unit {self.unit_option} ignored: the session's mesh is in {state.mesh_unit}"
            )
        label_opts = _label_options(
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
            cp = cp.__class__(
                points=loaded.frame.to_lps_mm(cp.points),
                labels=list(cp.labels),
                is_hull=np.asarray(cp.is_hull, dtype=bool),
            )
            state.motion_params = _legacy_keyframes_to_lps_mm(state.motion_params, loaded.frame)
            camera = None
            warnings.append(
                f"an older session: controls converted from {loaded.frame.describe()} "
                "to LPS mm, camera reset"
            )
        if self._export_unit is None and self._export_space is None:
            self._export_unit, self._export_space = state.export_unit, state.export_space
        motion_name, params = state.motion, dict(state.motion_params or {})
        if motion_name is not None and self.motion_unavailable(motion_name):
            # The plugin is broken, stopped or gone: open the work anyway and say why.
            warnings.append(
                f"{self.motion_unavailable(motion_name)}; the session opens without a motion"
            )
            motion_name, params = None, {}
        if motion_name is not None:
            try:
                params = self._validate(self._get_motion(motion_name), params)
            except MotionError as exc:
                warnings.append(f"motion parameters reset to defaults: {exc}")
                params = self._validate(self._get_motion(motion_name), {})
        if len(state.controls.points) > MAX_CONTROLS:
            raise SessionFileError(
                f"{Path(path).name}: {len(state.controls.points)} control points "
                f"are too many: the limit is {MAX_CONTROLS}"
            )
        self._install_mesh(
            loaded,
            mesh_path,
            {
                "decimate": opts.get("decimate"),
                "keep": opts.get("keep", "all"),
                **{k: v for k, v in label_opts.items() if v is not None},
            },
        )
        self.camera = camera
        self.extra = extra
        self._state = _State(
            _frozen(np.asarray(cp.points, dtype=np.float64).reshape(-1, 3)),
            tuple(cp.labels),
            tuple(bool(h) for h in np.asarray(cp.is_hull)),
            motion_name,
            params,
        )
        self._history.reset(self._state)
        self._controls_changed("set", list(range(len(self._state.labels))))
        self._emit("motion", {"name": motion_name, "params": copy.deepcopy(params)})
        self._emit("mesh", {"report": self.report})
        self._emit_history()
        return warnings

    def import_controls(self, path: str | Path, *, markups_index: int | None = None) -> list[str]:
        """Replace the controls with those of a control-point file (one undo step).

        Parameters
        ----------
        path : .mrk.json, .fcsv or .csv
        markups_index : which markups list of a .mrk.json holding several (0-based).

        Returns
        -------
        list of str
            Notes for the user (e.g. points Slicer marks as missing, skipped).
        """
        from medideform.io.controls import read_controls

        notes: list[str] = []
        cp = read_controls(path, markups_index=markups_index, notes=notes)
        if not np.any(cp.is_hull):
            # A file of free points only (e.g. landmarks from Slicer): wrap it in our hull.
            cp = cp.with_hull(hull_points(self.rest_points))
        self.set_controls(cp)
        return notes

    def export_controls(self, path: str | Path) -> None:
        """Write the controls as .mrk.json (LPS)."""
        from medideform.io.controls import write_controls

        write_controls(path, self.controls)

    def export_mesh(self, path: str | Path, t: float | None = None) -> Path:
        """Write the deformed mesh at ``t`` (or the current pose; rest without weights)."""
        from medideform.io.meshes import write_mesh

        self._need_mesh()
        if self.weights_ready:
            pts = self.deformed_points(t=t)
        elif t is None and self._pose is None:
            pts = self._rest
        else:
            raise MedideformError("the weights are not computed yet; compute them first")
        path = Path(path)
        organs = self.organs
        if len(organs) < 2:
            write_mesh(path, pts, self._faces, protect=self._protected(), frame=self.export_frame)
            return path
        # Several organs from one label map: one file each, named by the label.
        for o in organs:
            write_mesh(
                organ_path(path, o.slug),
                pts[o.vertex_start : o.vertex_stop],
                self._faces[o.face_start : o.face_stop] - o.vertex_start,
                protect=self._protected(),
                frame=self.export_frame,
            )
        return organ_path(path, organs[0].slug)

    @property
    def organs(self) -> list:
        """The organs of a mesh made from several labels of a label map (``labelmaps.Organ``,
        with vertex and face ranges), else ``[]``."""
        return list(getattr(self.report, "organs", None) or [])

    def series_parts(self) -> list[tuple[str, int, int, int, int]] | None:
        """Per-organ ``parts`` for ``write_frame_series`` (None for a one-organ mesh)."""
        organs = self.organs
        if len(organs) < 2:
            return None
        return [(o.slug, o.vertex_start, o.vertex_stop, o.face_start, o.face_stop) for o in organs]

    def export_series(
        self,
        directory: str | Path,
        fmt: str = "vtp",
        times: Iterable[float] | None = None,
        progress: Progress | None = None,
    ) -> list[Path]:
        """Write one mesh per frame time (+ a .pvd for vtp); returns the files written."""
        from medideform.io.series import write_frame_series

        if times is None:
            times = self.frame_times()
        times = [float(t) for t in times]
        if self.weights is None:
            raise MedideformError("the weights are not computed yet; compute them first")
        # A generator: the writer pulls one frame at a time, so memory stays flat.
        frames = (self.deformed_points(t=t) for t in times)
        try:
            written = write_frame_series(
                directory,
                frames,
                self._faces,
                times,
                fmt=fmt,
                progress=progress,
                protect=self._protected(),
                file_frame=self.export_frame,
                rest=self._rest,
                parts=self.series_parts(),
            )
        except OSError as exc:
            raise ExportError(f"could not write the frame series to {directory}: {exc}") from exc
        return [Path(p) for p in (written or [])]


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


def organ_path(path: Path, slug: str) -> Path:
    """``liver.stl`` + ``kidney`` -> ``liver_kidney.stl`` (two-part suffixes kept whole)."""
    name = path.name
    for suffix in (".mrk.json", ".nii.gz"):
        if name.lower().endswith(suffix):
            return path.with_name(f"{name[: -len(suffix)]}_{slug}{name[-len(suffix) :]}")
    return path.with_name(f"{path.stem}_{slug}{path.suffix}")


def format_value(v: float | None, digits: int = 6) -> str:
    """CSV cell: blank for unknown, else a compact float."""
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return ""
    return f"{float(v):.{digits}g}"


def metrics_csv_text(
    rows: Sequence[dict],
    ejection: tuple[float | None, float | None] | None = None,
    controls_ef: float | None = None,
) -> str:
    """CSV text of metrics rows.

    ``ejection`` (produced, requested) as fractions adds three constant columns in percent:
    the mesh's ejection fraction over the whole cycle, the one asked for (heartbeat), and
    ``controls_ef``, the one of the control points' own configuration (blank when unknown).
    """
    cols = list(METRICS_COLUMNS)
    if ejection is not None:
        cols += list(EF_COLUMNS)
    lines = [",".join(cols)]
    for row in rows:
        cells = [format_value(row.get(c)) for c in METRICS_COLUMNS]
        if ejection is not None:
            cells += [
                format_value(None if v is None else 100.0 * v)
                for v in (*tuple(ejection)[:2], controls_ef)
            ]
        lines.append(",".join(cells))
    return "\n".join(lines) + "\n"


def write_metrics_csv(
    path: str | Path,
    rows: Sequence[dict],
    ejection: tuple[float | None, float | None] | None = None,
    protect: Sequence[Path] = (),
    controls_ef: float | None = None,
) -> Path:
    """Write metrics rows as CSV atomically, never over a protected (input) file."""
    from medideform.io.atomic import same_file, write_text_atomic

    path = Path(path)
    for p in protect:
        if same_file(path, p):
            raise ExportError(f"{path} is the input mesh; choose another file for the metrics")
    try:
        write_text_atomic(path, metrics_csv_text(rows, ejection, controls_ef))
    except OSError as exc:
        raise ExportError(f"could not write {path}: {exc}") from exc
    return path
