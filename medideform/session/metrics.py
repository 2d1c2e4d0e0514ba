"""Measurements of deformed frames (LPS mm, mL) and the metrics CSV."""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from numpy.typing import ArrayLike

from medideform.errors import Cancelled, ExportError
from medideform.metrics import displacement_stats
from medideform.session.mesh import SessionMesh

if TYPE_CHECKING:
    from medideform.session.session import Session

#: Columns of the metrics CSV, each named with its unit.
METRICS_COLUMNS = (
    "time_s",
    "volume_ml",
    "volume_change_pct",
    "max_displacement_mm",
    "mean_displacement_mm",
)
#: Extra columns for a motion asking for an ejection fraction (the heartbeat): the cycle's
#: ejection fraction, produced (by the mesh) and requested, and the one of the control points'
#: own configuration.
EF_COLUMNS = (
    "ejection_fraction_produced_pct",
    "ejection_fraction_requested_pct",
    "ejection_fraction_controls_pct",
)


def measure(mesh: SessionMesh, points: ArrayLike) -> dict:
    """Measurements of one deformed frame of ``mesh``.

    Returns
    -------
    dict
        ``volume_ml`` (None for an open mesh), ``volume_change_pct`` (from rest),
        ``max_displacement_mm``, ``mean_displacement_mm``.
    """
    mesh.need()
    vol = mesh.volume.volume_mm3(points)
    rest = mesh.rest_volume_mm3
    mx, mean = displacement_stats(points, mesh.rest)
    return {
        "volume_ml": None if vol is None else vol / 1000.0,
        "volume_change_pct": (None if vol is None or not rest else 100.0 * (vol - rest) / rest),
        "max_displacement_mm": mx,
        "mean_displacement_mm": mean,
    }


def metrics_rows(
    s: Session, times: Iterable[float], progress: Callable[[int, int], bool | None] | None = None
) -> list[dict]:
    """Metrics of the session's frames at ``times`` (each row also holds ``time_s``)."""
    times = list(times)
    rows = []
    for k, t in enumerate(times):
        rows.append({"time_s": float(t), **s.metrics(s.deformed_points(t=float(t)))})
        if progress is not None and progress(k + 1, len(times)) is False:
            raise Cancelled("metrics cancelled")
    return rows


def write_session_metrics(
    s: Session,
    path: str | Path,
    times: Iterable[float],
    progress: Callable[[int, int], bool | None] | None = None,
) -> Path:
    """Write the session's per-frame metrics at ``times`` as CSV (atomically), with the
    ejection fraction columns when its motion asks for one; returns the path."""
    rows = metrics_rows(s, times, progress)
    asked = s.requested_ejection_fraction() is not None
    return write_metrics_csv(
        path,
        rows,
        s.ejection_fraction() if asked else None,
        protect=s.parts.mesh.protected(),
        controls_ef=s.controls_ejection_fraction() if asked else None,
    )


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
