"""The learned-motion file: rest controls, their fitted trajectory over one cycle, provenance.

A JSON document (``MOTION.json``)::

    {"format": "medideform.learned-motion", "version": 1, "unit": "mm",
     "period_s": 1.0,
     "controls": {"points": [[x, y, z], ...], "is_hull": [true, ...], "labels": ["H1", ...]},
     "trajectory": [[[x, y, z], ...], ...],       # F frames x n controls, frame k at k * period / F
     "source": {...}, "fit": {...}}

The N frames sample one cycle uniformly (frame N would be frame 0 again); between them the
controls follow a periodic cubic spline, so the replay loops without a jump and hits every
fitted frame exactly at its time. Nothing here imports Qt or VTK.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:  # scipy.interpolate takes ~0.5 s to import: not on every command's start
    from scipy.interpolate import CubicSpline

from medideform.core.labels import control_labels

#: Value of the document's "format" field.
FORMAT = "medideform.learned-motion"
#: Version written (and the highest read).
VERSION = 1
#: Default length of the cycle when the series does not say (60 beats per minute).
DEFAULT_PERIOD_S = 1.0


@dataclass(frozen=True)
class LearnedMotion:
    """A parsed, checked learned motion.

    Attributes
    ----------
    controls : (n, 3) rest controls
    is_hull : (n,) bool
    labels : list of str
    trajectory : (F, n, 3) control positions at times k * period_s / F
    period_s : float
    """

    controls: NDArray[np.float64]
    is_hull: NDArray[np.bool_]
    labels: list[str]
    trajectory: NDArray[np.float64]
    period_s: float

    @property
    def n_frames(self) -> int:
        return int(self.trajectory.shape[0])

    def spline(self) -> CubicSpline:
        """Periodic cubic spline of the trajectory over phase in [0, 1]."""
        from scipy.interpolate import CubicSpline

        f = self.n_frames
        phases = np.arange(f + 1) / f
        poses = np.concatenate([self.trajectory, self.trajectory[:1]], axis=0)
        return CubicSpline(phases, poses, bc_type="periodic", axis=0)

    def at_phase(self, phase: float) -> NDArray[np.float64]:
        """(n, 3) control positions at ``phase`` (fraction of the cycle, any real)."""
        p = float(phase) % 1.0
        k = p * self.n_frames
        # Exactly on a sample: return the fitted frame itself (no spline round-off).
        if abs(k - round(k)) < 1e-9:
            return self.trajectory[int(round(k)) % self.n_frames].copy()
        return np.asarray(self.spline()(p))


def document(
    controls: NDArray,
    is_hull: NDArray,
    labels: list[str],
    trajectory: NDArray,
    period_s: float,
    *,
    source: dict | None = None,
    fit: dict | None = None,
    unit: str = "mm",
) -> dict[str, Any]:
    """The JSON document of a learned motion (plain lists; ``json.dumps`` ready)."""
    return {
        "format": FORMAT,
        "version": VERSION,
        "unit": unit,
        "period_s": float(period_s),
        "controls": {
            "points": np.round(np.asarray(controls, dtype=float), 9).tolist(),
            "is_hull": [bool(h) for h in is_hull],
            "labels": list(labels),
        },
        "trajectory": np.round(np.asarray(trajectory, dtype=float), 9).tolist(),
        "source": source or {},
        "fit": fit or {},
    }


def dumps(doc: dict) -> str:
    """The document as JSON text (one control per line would be long; compact but readable)."""
    return json.dumps(doc, indent=1) + "\n"


def parse(doc: Any) -> LearnedMotion:
    """Check a learned-motion document and return it parsed.

    Raises
    ------
    ValueError
        One line saying what is wrong (the motion contract's way to reject parameters).
    """
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise ValueError(
            f'not a learned motion (its "format" must be {FORMAT!r}; '
            "make one with `medideform learn`)"
        )
    version = doc.get("version")
    if not isinstance(version, int) or version > VERSION:
        raise ValueError(
            f"learned motion version {version!r} is newer than this program reads ({VERSION})"
        )
    try:
        period = float(doc.get("period_s", DEFAULT_PERIOD_S))
        ctl = doc["controls"]
        points = np.asarray(ctl["points"], dtype=np.float64)
        hull = np.asarray(ctl["is_hull"], dtype=bool)
        traj = np.asarray(doc["trajectory"], dtype=np.float64)
    except (KeyError, TypeError, ValueError):
        raise ValueError(
            "learned motion: needs controls.points, controls.is_hull and a trajectory of numbers"
        ) from None
    if not (math.isfinite(period) and period > 0):
        raise ValueError(
            f"learned motion: period_s {doc.get('period_s')!r} is not a positive number"
        )
    if points.ndim != 2 or points.shape[1] != 3 or len(points) < 4 or not np.isfinite(points).all():
        raise ValueError("learned motion: controls.points must be at least 4 finite [x, y, z] rows")
    n = len(points)
    if hull.shape != (n,):
        raise ValueError(f"learned motion: controls.is_hull has {hull.size} flags for {n} controls")
    if traj.ndim != 3 or traj.shape[1:] != (n, 3) or len(traj) < 2 or not np.isfinite(traj).all():
        raise ValueError(
            f"learned motion: trajectory must be finite, frames x {n} controls x 3 "
            f"(got shape {traj.shape})"
        )
    labels = ctl.get("labels")
    if (
        not isinstance(labels, list)
        or len(labels) != n
        or not all(isinstance(s, str) for s in labels)
    ):
        labels = control_labels(hull)
    return LearnedMotion(
        controls=points, is_hull=hull, labels=list(labels), trajectory=traj, period_s=period
    )
