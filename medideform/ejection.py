"""The heartbeat's ejection fraction on the mesh: measured, solved for and cached.

A motion parameter ``ejection_fraction`` with ``ejection_basis = "mesh"`` asks for what the MESH
ejects. The plugin can only move the controls, and the mesh between them and the fixed hull
follows only part of the way, so the session solves for the controls' ejection fraction that
makes the mesh eject the value asked (:func:`solve`) and hands the plugin that value. Everything
here is a pure function of a snapshot (rest controls, weights, faces, motion, parameters), safe
on a worker thread while the window plays; the result is cached on disk beside the weights.
No Qt, no VTK.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from medideform.metrics import VolumeMeter, ejection_ratio

log = logging.getLogger(__name__)

#: Motion parameter holding the asked ejection fraction, and the one saying what it means.
EF_PARAM = "ejection_fraction"
EF_BASIS = "ejection_basis"
#: Time samples per cycle on which an ejection fraction is measured (EDV = largest, ESV =
#: smallest sampled volume): the solve and every report use the same samples, so they agree.
EF_SAMPLES_PER_CYCLE = 60
#: The solve stops within this fraction (0.001 = 0.1 percentage point) of the value asked.
EF_SOLVE_TOL = 0.001
#: Most false-position steps of the solve (the curve is smooth and monotone: 4-6 suffice).
EF_SOLVE_MAX_STEPS = 20
#: Version of the solve stored in the cache key: bump it when the solve or its samples change.
CALIBRATION_VERSION = 1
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
) -> Calibration | None:
    """The controls' ejection fraction whose mesh ejects ``params["ejection_fraction"]``.

    Bracketed false position (Illinois) over the parameter's declared range: the mesh
    ejection fraction grows smoothly and monotonically with the controls' one. A pure function
    of its arguments (it never touches a session).

    Returns
    -------
    Calibration, or None when the mesh has no measurable volume.
    """
    goal = float(params[EF_PARAM])
    spec = motion.parameter(EF_PARAM)
    lo = float(spec.minimum) if spec.minimum is not None else 0.0
    hi = float(spec.maximum) if spec.maximum is not None else 0.9
    times = sample_times(motion.period(params))
    base = {**params, EF_BASIS: "controls"}
    extremes: NDArray[np.int64] | None = None

    def produced(x: float, full: bool = False) -> float | None:
        # The end-diastolic and end-systolic samples do not move with the contraction's depth,
        # so once found, the steps measure those two frames only; the answer is re-measured
        # on every sample at the end.
        nonlocal extremes
        at = times if full or extremes is None else times[extremes]
        frames = controls_over_cycle(motion, rest_controls, is_hull, {**base, EF_PARAM: x}, at)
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

    def run(self) -> Calibration | None:
        """The cached calibration when it still holds (checked by one measurement), else solved."""
        if self.cache is not None:
            cached = self.cache.get(self.key)
            if cached is not None and self._holds(cached):
                return cached
        cal = solve(
            self.meter, self.weights, self.motion, self.rest_controls, self.is_hull, self.params
        )
        if cal is not None and self.cache is not None:
            self.cache.put(self.key, cal)
        return cal

    def _holds(self, cal: Calibration) -> bool:
        if abs(cal.target - float(self.params[EF_PARAM])) > 1e-12:
            return False
        frames = controls_over_cycle(
            self.motion,
            self.rest_controls,
            self.is_hull,
            {**self.params, EF_PARAM: cal.controls, EF_BASIS: "controls"},
            sample_times(self.motion.period(self.params)),
        )
        got = mesh_ejection_fraction(self.meter, self.weights, frames)
        return got is not None and abs(got - cal.produced) <= 1e-9
