"""The ejection fraction on the mesh: measured, solved for and cached.

A motion that declares ``EJECTION = (fraction, basis)`` (the heartbeat) asks for an ejection
fraction; with the basis ``"mesh"`` it asks for what the MESH ejects. The plugin can only move
the controls, and the mesh between them and the fixed hull follows only part of the way, so
the session solves for the controls' ejection fraction that makes the mesh eject the value
asked (:func:`solve`) and hands the plugin that value. Everything here but
:class:`EjectionMatch` is a pure function of a snapshot (rest controls, weights, faces, motion,
parameters), safe on a worker thread while the window plays; the result is cached on disk
beside the weights. No Qt, no VTK.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from psygnal import Signal

from medideform.errors import Cancelled
from medideform.metrics import VolumeMeter, ejection_ratio

log = logging.getLogger(__name__)

#: Time samples per cycle on which an ejection fraction is measured (EDV = largest, ESV =
#: smallest sampled volume): the solve and every report use the same samples, so they agree.
EF_SAMPLES_PER_CYCLE = 60
#: The solve stops within this fraction (0.001 = 0.1 percentage point) of the value asked.
EF_SOLVE_TOL = 0.001
#: Most false-position steps of the solve (the curve is smooth and monotone: 4-6 suffice).
EF_SOLVE_MAX_STEPS = 20
#: Version of the solve stored in the cache key: bump it when the solve or its samples change.
CALIBRATION_VERSION = 1
#: Calibrations kept in memory (a slider dragged through values makes one each).
CALIBRATIONS_KEPT = 64
#: Cache files, beside the weights matrices.
_PREFIX, _SUFFIX = "ef-", ".json"


@dataclass(frozen=True)
class Calibration:
    """What the solve found for one (mesh, controls, motion parameters).

    Attributes
    ----------
    target : float
        The mesh ejection fraction asked (fraction, 0..1).
    controls : float
        The controls' value handed to the plugin (its ``ejection_fraction`` on the controls).
    produced : float
        The mesh ejection fraction those controls produce.
    limit : str
        ``""`` when ``produced`` is the target (within the tolerance); ``"max"`` when the mesh
        cannot eject that much (``produced`` is then the most it reaches), ``"min"`` when it
        cannot eject that little (``produced`` is the least).
    """

    target: float
    controls: float
    produced: float
    limit: str = ""

    def note(self) -> str:
        """One line for the user when the value asked is out of reach, else ``""``."""
        if not self.limit:
            return ""
        most = "at most" if self.limit == "max" else "at least"
        return (
            f"this mesh ejects {most} {100 * self.produced:.1f}% with this heartbeat "
            f"(asked {100 * self.target:.1f}%); using {100 * self.produced:.1f}%"
        )


def sample_times(period: float, samples: int = EF_SAMPLES_PER_CYCLE) -> NDArray[np.float64]:
    """(samples,) times over one cycle on which ejection fractions are measured (seconds)."""
    return np.arange(samples) * (float(period) / samples)


def deformed_frames(
    weights: NDArray[np.float64], controls: NDArray[np.float64]
) -> NDArray[np.float64]:
    """(F, N, 3) vertices for (F, n, 3) control positions: one product for all the frames."""
    f, n, _ = controls.shape
    flat = np.ascontiguousarray(controls.transpose(1, 0, 2).reshape(n, 3 * f))
    return (weights @ flat).reshape(len(weights), f, 3).transpose(1, 0, 2)


def controls_over_cycle(
    motion: Any,
    rest_controls: NDArray[np.float64],
    is_hull: NDArray[np.bool_],
    params: Mapping[str, Any],
    times: NDArray[np.float64],
) -> NDArray[np.float64]:
    """(F, n, 3) control positions of ``motion`` at ``times``."""
    return np.stack(
        [motion.positions(rest_controls, is_hull, float(t), dict(params)) for t in times]
    )


def mesh_ejection_fraction(
    meter: VolumeMeter, weights: NDArray[np.float64], controls: NDArray[np.float64]
) -> float | None:
    """Ejection fraction (0..1) of the mesh over (F, n, 3) control frames; None without volume."""
    vols = meter.capped_volumes_mm3(deformed_frames(weights, controls))
    if vols is None:
        return None
    return ejection_ratio(list(vols))


def controls_ejection_fraction(
    controls: NDArray[np.float64], is_hull: NDArray[np.bool_]
) -> float | None:
    """Ejection fraction (0..1) of the free controls' convex hull over (F, n, 3) frames.

    The controls' own configuration, measured rather than taken from the parameter, so it is
    right for any amplitude or twist. ``None`` with fewer than four free controls or a flat set.
    """
    from scipy.spatial import ConvexHull, QhullError

    free = controls[:, ~np.asarray(is_hull, dtype=bool)]
    if free.shape[1] < 4:
        return None
    try:
        vols = [ConvexHull(frame).volume for frame in free]
    except (QhullError, ValueError):
        return None
    return ejection_ratio(vols)


def solve(
    meter: VolumeMeter,
    weights: NDArray[np.float64],
    motion: Any,
    rest_controls: NDArray[np.float64],
    is_hull: NDArray[np.bool_],
    params: Mapping[str, Any],
    *,
    tol: float = EF_SOLVE_TOL,
    max_steps: int = EF_SOLVE_MAX_STEPS,
    keep_going: Callable[[], bool] | None = None,
) -> Calibration | None:
    """The controls' ejection fraction whose mesh ejects ``motion.ejection_asked(params)``.

    Bracketed false position (Illinois) over the parameter's declared range: the mesh
    ejection fraction grows smoothly and monotonically with the controls' one. A pure function
    of its arguments (it never touches a session).

    ``keep_going()`` is asked before each measurement; False stops the solve with
    :class:`~medideform.errors.Cancelled` (a window closing, or the controls edited again).

    Returns
    -------
    Calibration, or None when the mesh has no measurable volume.
    """
    goal = motion.ejection_asked(params)
    lo, hi = motion.ejection_range()
    times = sample_times(motion.period(params))
    extremes: NDArray[np.int64] | None = None

    def produced(x: float, full: bool = False) -> float | None:
        # The end-diastolic and end-systolic samples do not move with the contraction's depth,
        # so once found, the steps measure those two frames only; the answer is re-measured
        # on every sample at the end.
        nonlocal extremes
        if keep_going is not None and not keep_going():
            raise Cancelled("ejection fraction solve cancelled")
        at = times if full or extremes is None else times[extremes]
        played = motion.with_controls_ejection(params, x)
        frames = controls_over_cycle(motion, rest_controls, is_hull, played, at)
        vols = meter.capped_volumes_mm3(deformed_frames(weights, frames))
        if vols is None or not vols.max() > 0:
            return None
        if full:
            extremes = np.array([int(np.argmax(vols)), int(np.argmin(vols))])
        return ejection_ratio(vols)

    # The deepest contraction finds the extremes; the bracket's other end needs only them.
    e_hi = produced(hi, full=True)
    e_lo = None if e_hi is None else produced(lo)
    if e_lo is None or e_hi is None:
        return None
    if e_hi < goal - tol:
        return Calibration(goal, hi, e_hi, "max")
    if e_lo > goal + tol:
        e_lo = produced(lo, full=True)
        if e_lo is not None and e_lo > goal + tol:
            return Calibration(goal, lo, e_lo, "min")
        if e_lo is None:
            return None
    for _attempt in range(2):
        a, fa, b, fb = lo, e_lo - goal, hi, e_hi - goal
        x, fx = (a, fa) if abs(fa) <= abs(fb) else (b, fb)
        for _ in range(max_steps):
            if abs(fx) <= tol:
                break
            x = b - fb * (b - a) / (fb - fa) if fb != fa else 0.5 * (a + b)
            got = produced(x)
            if got is None:
                return None
            fx = got - goal
            if (fx < 0) == (fa < 0):
                a, fa = x, fx
                fb *= 0.5  # Illinois: halve the stale end so the bracket shrinks from both sides
            else:
                b, fb = x, fx
                fa *= 0.5
        final = produced(x, full=True)
        if final is None:
            return None
        if abs(final - goal) <= tol:
            break  # else the extremes moved: solve again on the new ones, once
    return Calibration(goal, float(x), float(final))


def calibration_key(
    mesh_key: str,
    rest_controls: NDArray[np.float64],
    is_hull: NDArray[np.bool_],
    motion_name: str,
    params: Mapping[str, Any],
) -> str:
    """Hash of everything a calibration depends on: mesh, controls, motion and its parameters."""
    h = hashlib.sha256(
        f"medideform-ef|{CALIBRATION_VERSION}|{EF_SAMPLES_PER_CYCLE}|"
        f"{mesh_key}|{motion_name}|".encode()
    )
    h.update(np.ascontiguousarray(rest_controls, dtype="<f8").tobytes())
    h.update(np.asarray(is_hull, dtype=bool).tobytes())
    h.update(json.dumps(dict(params), sort_keys=True, default=str).encode())
    return h.hexdigest()[:48]


class CalibrationCache:
    """Calibrations on disk, one small JSON file per key, in the weights cache's folder.

    A cached value is only a starting point the caller checks (one measurement), so a damaged
    or stale file costs a re-solve, never a wrong number.
    """

    def __init__(self, directory: str | Path) -> None:
        self.directory = Path(directory)

    def _path(self, key: str) -> Path:
        return self.directory / f"{_PREFIX}{key}{_SUFFIX}"

    def get(self, key: str) -> Calibration | None:
        path = self._path(key)
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
            cal = Calibration(
                float(data["target"]),
                float(data["controls"]),
                float(data["produced"]),
                str(data.get("limit", "")),
            )
        except FileNotFoundError:
            return None
        except (OSError, ValueError, KeyError, TypeError) as exc:
            log.warning("ignoring damaged ejection fraction cache %s: %s", path.name, exc)
            return None
        if not all(math.isfinite(v) for v in (cal.target, cal.controls, cal.produced)):
            return None
        return cal

    def put(self, key: str, cal: Calibration) -> None:
        from medideform.io.atomic import write_text_atomic

        try:
            self.directory.mkdir(parents=True, exist_ok=True)
            write_text_atomic(self._path(key), json.dumps(asdict(cal)))
        except OSError as exc:  # the value is in memory; only a later run pays for the loss
            log.warning("ejection fraction cache not written: %s", exc)


@dataclass(frozen=True)
class CalibrationJob:
    """A snapshot of what a calibration depends on, safe to run on a worker thread.

    ``run()`` touches no session state; hand its result to ``Session.install_calibration``.
    """

    key: str
    meter: VolumeMeter
    weights: NDArray[np.float64]
    motion: Any
    rest_controls: NDArray[np.float64]
    is_hull: NDArray[np.bool_]
    params: dict
    cache: CalibrationCache | None = None

    def run(self, keep_going: Callable[[], bool] | None = None) -> Calibration | None:
        """The cached calibration when it still holds (checked by one measurement), else solved
        (``keep_going() -> False`` cancels, see :func:`solve`)."""
        if self.cache is not None:
            cached = self.cache.get(self.key)
            if cached is not None and self._holds(cached):
                return cached
        cal = solve(
            self.meter,
            self.weights,
            self.motion,
            self.rest_controls,
            self.is_hull,
            self.params,
            keep_going=keep_going,
        )
        if cal is not None and self.cache is not None:
            self.cache.put(self.key, cal)
        return cal

    def _holds(self, cal: Calibration) -> bool:
        if abs(cal.target - self.motion.ejection_asked(self.params)) > 1e-12:
            return False
        frames = controls_over_cycle(
            self.motion,
            self.rest_controls,
            self.is_hull,
            self.motion.with_controls_ejection(self.params, cal.controls),
            sample_times(self.motion.period(self.params)),
        )
        got = mesh_ejection_fraction(self.meter, self.weights, frames)
        return got is not None and abs(got - cal.produced) <= 1e-9


class EjectionMatch:
    """The session's calibrations: what a motion with ``EJECTION`` on the mesh basis needs.

    Parameters
    ----------
    mesh, motion, history : the session's parts (``SessionMesh``, ``SessionMotion``,
        ``SessionHistory``)
    weights : callable() -> (N, n) array or None
        The weights of the current controls, None while stale.
    cache_dir : Path, optional
        Folder of the on-disk calibrations (the weights cache's); None: memory only.

    Signals
    -------
    calibrated(key, calibration)
        A calibration was installed (the motion now plays with its controls' value).
    """

    calibrated = Signal(str, object)

    def __init__(
        self,
        mesh: Any,
        motion: Any,
        history: Any,
        weights: Callable[[], NDArray[np.float64] | None],
        cache_dir: Path | None = None,
    ) -> None:
        self._mesh = mesh
        self._motion = motion
        self._history = history
        self._weights = weights
        self._cache = None if cache_dir is None else CalibrationCache(cache_dir)
        self._solved: dict[str, Calibration | None] = {}
        self._pending: set[str] = set()
        self._last: Calibration | None = None
        #: Solve a missing calibration when a frame needs it (headless use). A window sets
        #: False and runs ``job()`` on a worker instead.
        self.solve_on_demand = True

    def _motion_of(self, st: Any) -> Any:
        return None if st.motion_name is None else self._motion.get(st.motion_name)

    def requested(self) -> float | None:
        """The ejection fraction (0..1) the current motion asks for, else None."""
        st = self._history.current
        motion = self._motion_of(st)
        return None if motion is None else motion.ejection_asked(st.motion_params)

    def key(self, st: Any) -> str | None:
        """Key of the calibration ``st`` needs, or None when its parameters are used as given.

        A motion asking the mesh to eject a fraction, on a mesh with a measurable volume,
        needs one once the weights are ready (the mesh's response depends on them).
        """
        motion = self._motion_of(st)
        if (
            motion is None
            or not motion.ejection_on_mesh(st.motion_params)
            or self._mesh.volume_basis is None
            or self._weights() is None
        ):
            return None
        cp = st.controls
        return calibration_key(
            self._mesh.key, cp.points, cp.is_hull, str(st.motion_name), st.motion_params
        )

    def job(self) -> CalibrationJob | None:
        """A snapshot to solve on a worker (``job.run()``), then ``install``; None when nothing
        needs solving (or it is solved, or being solved)."""
        key = self.key(self._history.current)
        if key is None or key in self._solved or key in self._pending:
            return None
        return self._job(key)

    def _job(self, key: str) -> CalibrationJob:
        st = self._history.current
        self._pending.add(key)
        return CalibrationJob(
            key=key,
            meter=self._mesh.volume,
            weights=self._weights(),
            motion=self._motion_of(st),
            rest_controls=np.array(st.controls.points),
            is_hull=np.array(st.controls.is_hull),
            params=dict(st.motion_params),
            cache=self._cache,
        )

    def install(self, key: str, calibration: Calibration | None) -> None:
        """Keep a worker's calibration (any key: a later edit may come back to it); emits
        ``calibrated``. ``None`` (failed or cancelled) only clears the pending mark."""
        self._pending.discard(key)
        if calibration is None:
            return
        while len(self._solved) >= CALIBRATIONS_KEPT:
            self._solved.pop(next(iter(self._solved)))
        self._solved[key] = calibration
        self._last = calibration
        self.calibrated.emit(key, calibration)

    def calibrate(self) -> Calibration | None:
        """Solve now (on this thread) what the current motion needs; None when its parameters
        are used as given."""
        key = self.key(self._history.current)
        if key is None:
            return None
        if key not in self._solved:
            job = self._job(key)
            try:
                cal = job.run()
            except BaseException:
                self._pending.discard(key)
                raise
            self.install(key, cal)
        return self._solved.get(key)

    @property
    def current(self) -> Calibration | None:
        """The current motion's calibration, when solved (else None)."""
        key = self.key(self._history.current)
        return None if key is None else self._solved.get(key)

    def play_params(self, st: Any) -> dict:
        """The parameters handed to the plugin: the solved controls' value on a mesh basis."""
        key = self.key(st)
        if key is None:
            return st.motion_params
        motion = self._motion_of(st)
        cal = self._solved.get(key)
        if (
            cal is None
            and self.solve_on_demand
            and key not in self._pending
            and st is self._history.current
        ):
            cal = self.calibrate()
        if cal is not None:
            value = cal.controls
        else:
            # Being solved on a worker: play the last solution scaled to the new target.
            last = self._last
            asked = motion.ejection_asked(st.motion_params)
            value = (
                asked if last is None or last.target <= 0 else asked * last.controls / last.target
            )
            lo, hi = motion.ejection_range()
            value = min(max(value, lo), hi)
        return motion.with_controls_ejection(st.motion_params, value)

    def _cycle(self, times: Iterable[float]) -> NDArray[np.float64]:
        st = self._history.current
        return controls_over_cycle(
            self._motion_of(st),
            np.array(st.controls.points),
            np.array(st.controls.is_hull),
            self.play_params(st),
            np.asarray(list(times), dtype=float),
        )

    def fractions(self, times: Iterable[float] | None = None) -> tuple[float | None, float | None]:
        """(produced, requested) ejection fraction as fractions (0..1).

        ``produced`` is ``(EDV - ESV) / EDV`` of the mesh's enclosed volume over ``times``
        (default: ``EF_SAMPLES_PER_CYCLE`` samples of one cycle, so a short video does not miss
        end-systole); an open mesh whose holes are simple loops (an atrium's vein openings)
        is measured with each hole capped by a fan. ``None`` when no volume can be measured,
        without weights, or for a motion asking for no ejection fraction (then ``requested``
        is ``None`` too).
        """
        requested = self.requested()
        w = self._weights()
        if requested is None or self._mesh.volume_basis is None or w is None:
            return None, requested
        if times is None:
            times = sample_times(self._motion.period)
        return mesh_ejection_fraction(self._mesh.volume, w, self._cycle(times)), requested

    def controls_fraction(self, times: Iterable[float] | None = None) -> float | None:
        """Ejection fraction (0..1) of the control points' own configuration: the convex hull
        of the free controls over ``times`` (default: one cycle's samples). ``None`` for a
        motion asking for none or fewer than four free controls."""
        if self.requested() is None:
            return None
        if times is None:
            times = sample_times(self._motion.period)
        return controls_ejection_fraction(
            self._cycle(times), self._history.current.controls.is_hull
        )
