"""The application state and its logic: one open mesh, its controls, weights, motion and history.

Qt-free and VTK-free (files go through ``medideform.io``). The GUI turns user actions into calls
on a :class:`Session` and connects to the signals of its parts (``session.parts``, psygnal
signals delivered synchronously on the emitting thread); the CLI drives the same object
headless. The parts, each in its own module:

- ``mesh`` (:class:`SessionMesh`): load, unit and space, hashes, volume; ``loaded(report)``
- ``controls`` (:class:`SessionControls`): edits of the control points;
  ``changed(reason, indices)``
- ``pose`` (:class:`SessionPose`): hand-moved controls; ``changed(indices)``
- ``history`` (:class:`SessionHistory`): undo, redo, drag; ``changed(can_undo, can_redo)``
- ``weights`` (:class:`WeightsStore`): key, cache, jobs; ``state_changed(state, key)``
- ``motion`` (:class:`SessionMotion`): choice, parameters, sampling; ``changed(name, params)``
- ``ejection`` (:class:`~medideform.ejection.EjectionMatch`): the mesh ejection fraction a
  motion asks for (its ``EJECTION`` hook); ``calibrated(key, calibration)``
- metrics (:mod:`medideform.session.metrics`) and files (:mod:`medideform.session.files`).
"""

from __future__ import annotations

from medideform.ejection import CALIBRATIONS_KEPT, EjectionMatch
from medideform.session.blas import BLAS_ENV, BLAS_THREADS, limit_blas_threads
from medideform.session.controls import MAX_CONTROLS, SessionControls, SessionPose
from medideform.session.history import SessionHistory, Snapshot
from medideform.session.mesh import SessionMesh, organ_path
from medideform.session.metrics import (
    EF_COLUMNS,
    METRICS_COLUMNS,
    format_value,
    metrics_csv_text,
    write_metrics_csv,
)
from medideform.session.motion import DEFAULT_PERIOD_S, MAX_FRAMES, SessionMotion
from medideform.session.session import Progress, Session, SessionParts
from medideform.session.weights import (
    MAX_WEIGHTS_BYTES,
    WEIGHT_SCHEME,
    WeightsJob,
    WeightsStore,
)

__all__ = [
    "BLAS_ENV",
    "BLAS_THREADS",
    "CALIBRATIONS_KEPT",
    "DEFAULT_PERIOD_S",
    "EF_COLUMNS",
    "MAX_CONTROLS",
    "MAX_FRAMES",
    "MAX_WEIGHTS_BYTES",
    "METRICS_COLUMNS",
    "WEIGHT_SCHEME",
    "EjectionMatch",
    "Progress",
    "Session",
    "SessionControls",
    "SessionHistory",
    "SessionMesh",
    "SessionMotion",
    "SessionParts",
    "SessionPose",
    "Snapshot",
    "WeightsJob",
    "WeightsStore",
    "format_value",
    "limit_blas_threads",
    "metrics_csv_text",
    "organ_path",
    "write_metrics_csv",
]
