"""One learning run, shared by ``medideform learn`` and the window's File > Learn motion.

Reads the series, places or reads the controls, fits, measures the volume curve (holes
capped) of the measured and of the replayed frames, and builds the motion document.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from medideform.core.labels import control_labels
from medideform.errors import MedideformError
from medideform.learn import fit as fitmod
from medideform.learn.motionfile import DEFAULT_PERIOD_S, document
from medideform.learn.series import Series, read_series
from medideform.learn.transfer import auto_landmarks

#: One mL in mm^3.
MM3_PER_ML = 1000.0


@dataclass
class LearnResult:
    """Everything a learning run produced (the document is what gets written)."""

    series: Series
    fit: fitmod.Fit
    document: dict
    measured_ml: list[float] | None
    replayed_ml: list[float] | None
    read_seconds: float = 0.0

    @staticmethod
    def ef(vols: list[float] | None) -> float | None:
        """Ejection fraction in percent of a volume curve (None without one)."""
        from medideform.metrics import ejection_fraction

        return ejection_fraction(vols) if vols else None


def volume_curves(
    faces: np.ndarray, frames: np.ndarray, replay: np.ndarray
) -> tuple[list[float] | None, list[float] | None]:
    """Volume (mL, holes capped) of each measured and replayed frame; None when not closable."""
    from medideform.metrics import VolumeMeter

    meter = VolumeMeter(faces, frames.shape[1])
    if meter.capped_volume_mm3(frames[0]) is None:
        return None, None
    return (
        [meter.capped_volume_mm3(x) / MM3_PER_ML for x in frames],
        [meter.capped_volume_mm3(y) / MM3_PER_ML for y in replay],
    )


def check_options(period: float | None, smooth: float, target: float) -> None:
    """Reject impossible option values in one line each."""
    if period is not None and not (np.isfinite(period) and 0 < period <= 600):
        raise MedideformError(f"--period {period:g}: give the cycle's length in seconds (0..600]")
    if not (np.isfinite(smooth) and 0 <= smooth <= 1e6):
        raise MedideformError(f"--smooth {smooth:g}: give a weight >= 0 (0 = no smoothing)")
    if not (np.isfinite(target) and 0 < target < 1):
        raise MedideformError(
            f"--target-error {target:g}: give a fraction of the diagonal in "
            "(0, 1), e.g. 0.01 for 1 %"
        )


def _file_controls(path: str | Path, rest: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    from medideform.io.controls import read_controls

    cp = read_controls(path)
    hull = np.asarray(cp.is_hull, dtype=bool)
    if not hull.any():
        # Free points only: the 8 hull points keep every vertex strictly inside.
        return fitmod.with_hull(rest, cp.points)
    outside = fitmod.check_controls_inside(rest, cp.points)
    if outside:
        raise MedideformError(
            f"{Path(path).name}: {outside} of {len(rest)} vertices of frame 0 "
            "lie outside the control points' hull; move the hull points out"
        )
    if hull.all():
        raise MedideformError(f"{Path(path).name}: has hull points only; add free controls to fit")
    return np.asarray(cp.points, dtype=np.float64), hull


def learn(
    sources: Sequence[str | Path],
    *,
    controls: str = "auto",
    period: float | None = None,
    smooth: float = fitmod.DEFAULT_SMOOTH,
    target: float = fitmod.DEFAULT_TARGET_ERROR,
    progress: Callable[[str, int, int], bool] | None = None,
) -> LearnResult:
    """Fit a learned motion to a series.

    Parameters
    ----------
    sources : a folder, a ``.pvd``, or the frame files in order
    controls : ``"auto"`` or a control-point file (``.mrk.json``, ``.fcsv``, ``.csv``)
    period : seconds per cycle (default ``DEFAULT_PERIOD_S``)
    smooth, target : see :func:`medideform.learn.fit.auto_fit`
    progress : callable(phase, done, total) -> bool, optional; False cancels

    Raises
    ------
    MedideformError
        Unreadable or mismatched frames, bad controls, bad options (one line).
    """
    check_options(period, smooth, target)

    def phase(name: str):
        if progress is None:
            return None
        return lambda done, total: progress(name, done, total)

    t0 = time.perf_counter()
    series = read_series(sources, progress=phase("reading"))
    read_s = time.perf_counter() - t0
    rest = series.frames[0]
    if controls == "auto":
        fit = fitmod.auto_fit(
            series.frames, series.faces, target=target, smooth=smooth, progress=phase("fitting")
        )
    else:
        v, hull = _file_controls(controls, rest)
        fit = fitmod.fit_controls(series.frames, v, hull, smooth=smooth)
        fit.sweep = [
            {"free_controls": fit.n_free, "mean_error": fit.worst()[0], "max_error": fit.worst()[1]}
        ]
    measured, replayed = volume_curves(series.faces, series.frames, fit.replay())
    labels = control_labels(fit.is_hull)
    mean, mx = fit.worst()
    fit_info = {
        "free_controls": fit.n_free,
        "smooth": fit.smooth,
        "target_error": target,
        "worst_mean_error": mean,
        "worst_max_error": mx,
        "mean_error": fit.mean_error.tolist(),
        "max_error": fit.max_error.tolist(),
        "errors_are": "fractions of frame 0's bounding-box diagonal",
        "sweep": fit.sweep,
        "measured_volume_ml": measured,
        "replayed_volume_ml": replayed,
        "measured_ef_pct": LearnResult.ef(measured),
        "replayed_ef_pct": LearnResult.ef(replayed),
    }
    source = {
        "frames": [p.name for p in series.paths],
        "vertices": int(len(rest)),
        "diagonal_mm": fit.diagonal,
        "landmarks": auto_landmarks(rest),
    }
    doc = document(
        fit.controls,
        fit.is_hull,
        labels,
        fit.trajectory,
        period if period is not None else DEFAULT_PERIOD_S,
        source=source,
        fit=fit_info,
    )
    return LearnResult(
        series=series,
        fit=fit,
        document=doc,
        measured_ml=measured,
        replayed_ml=replayed,
        read_seconds=read_s,
    )
