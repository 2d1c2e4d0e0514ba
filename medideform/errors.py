"""The project's own exception types: every error a user can cause is one of these.

Each message is one line a clinician can act on; the CLI prints it and exits non-zero, the GUI
shows it in a dialog.
"""

from __future__ import annotations

from medideform.core.errors import (
    ControlsFileError,
    ConvergenceError,
    MedideformError,
    MotionParameterError,
    OutsideHullError,
)

__all__ = [
    "Cancelled",
    "ControlsFileError",
    "ConvergenceError",
    "ExportError",
    "MedideformError",
    "MeshLoadError",
    "MotionError",
    "MotionParameterError",
    "OutsideHullError",
    "SessionFileError",
]


class MeshLoadError(MedideformError, ValueError):
    """A mesh file could not be read or is not a usable surface."""


class SessionFileError(MedideformError, ValueError):
    """A session file (.mdf.json) could not be read or written."""


class ExportError(MedideformError, OSError):
    """An export (mesh, frame series, video) could not be written."""


class MotionError(MotionParameterError):
    """An unknown motion, a broken plugin, an unknown parameter or a value out of range."""


class Cancelled(MedideformError):
    """The user cancelled a long computation."""
