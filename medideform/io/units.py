"""Length units and patient space of mesh files: decided once on load, applied once on export.

Inside the program every coordinate is **LPS millimetres** (+x patient's left, +y posterior,
+z superior): metrics, tables, plots, the camera and motion parameters given in mm all rely on
it. A file may hold millimetres, centimetres or metres, and LPS or RAS coordinates (3D Slicer
tags its files ``SPACE=LPS`` / ``SPACE=RAS``; see ``vtkMRMLModelStorageNode``). A
:class:`FileFrame` says which, converts a file's points to LPS mm on load and back on export.

RAS and LPS differ by negating x and y: a rotation by 180 degrees about z (determinant +1), so
triangle winding and outward normals survive the conversion unchanged.

Qt-free and VTK-free; the readers and writers call it.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

#: Millimetres per file unit.
UNIT_SCALE_MM = {"mm": 1.0, "cm": 10.0, "m": 1000.0}
#: Units a user may name (``--unit``); "auto" means: from the file's tag, else a guess.
UNITS = tuple(UNIT_SCALE_MM)
#: Patient spaces a file can be in.
SPACES = ("LPS", "RAS")
#: The internal frame.
INTERNAL_UNIT = "mm"
INTERNAL_SPACE = "LPS"
#: A bounding-box diagonal below this is taken as metres: organs are 20-600 mm across, and
#: the log-midpoint between "metres" and "centimetres" for a typical 150 mm organ is ~1.5.
UNIT_METRES_BELOW = 2.5
#: ... below this (and above the metre bound) as centimetres; larger as millimetres.
UNIT_CENTIMETRES_BELOW = 40.0
#: How the tags are spelled. ``SPACE=`` is Slicer's (after NRRD); ``UNITS=`` is ours: Slicer
#: has no unit tag (it always writes millimetres) and ignores the extra word.
SPACE_TAG = "SPACE"
UNITS_TAG = "UNITS"
#: Slicer's own header text before the tag; ours names the program instead.
HEADER_TEXT = "medideform output."

_SPACE_RE = re.compile(r"SPACE\s*=\s*(LPS|RAS)\b", re.IGNORECASE)
_UNITS_RE = re.compile(r"UNITS?\s*=\s*(mm|cm|m)\b", re.IGNORECASE)


def find_space(text: str | bytes | None) -> str | None:
    """``"LPS"`` / ``"RAS"`` from a ``SPACE=...`` tag in a header or comment, else None."""
    if not text:
        return None
    if isinstance(text, bytes):
        text = text.decode("latin-1")
    match = _SPACE_RE.search(text)
    return match.group(1).upper() if match else None


def find_unit(text: str | bytes | None) -> str | None:
    """``"mm"`` / ``"cm"`` / ``"m"`` from a ``UNITS=...`` tag (written by medideform), else None."""
    if not text:
        return None
    if isinstance(text, bytes):
        text = text.decode("latin-1")
    match = _UNITS_RE.search(text)
    return match.group(1).lower() if match else None


def guess_unit(diag: float) -> tuple[str, str]:
    """Guess the unit from the bounding-box diagonal in file units; returns (unit, reason)."""
    if diag < UNIT_METRES_BELOW:
        return "m", f"bounding-box diagonal {diag:.3g} is organ-sized only in metres"
    if diag < UNIT_CENTIMETRES_BELOW:
        return "cm", f"bounding-box diagonal {diag:.3g} is organ-sized only in centimetres"
    return "mm", f"bounding-box diagonal {diag:.3g} is organ-sized in millimetres"


def check_unit(unit: str | None, what: str = "unit", allow_auto: bool = True) -> str | None:
    """``unit`` lower-cased and checked; None stays None. Raises ``ValueError`` with one line."""
    if unit is None:
        return None
    u = str(unit).strip().lower()
    allowed = (*UNITS, "auto") if allow_auto else UNITS
    if u not in allowed:
        raise ValueError(f"{what} {unit!r} is not one of {', '.join(allowed)}")
    return u


def check_space(space: str | None, what: str = "space", allow_auto: bool = True) -> str | None:
    """``space`` upper-cased and checked (``"auto"`` stays lower-case); None stays None."""
    if space is None:
        return None
    s = str(space).strip()
    if allow_auto and s.lower() == "auto":
        return "auto"
    if s.upper() not in SPACES:
        allowed = (*SPACES, "auto") if allow_auto else SPACES
        raise ValueError(f"{what} {space!r} is not one of {', '.join(allowed)}")
    return s.upper()


@dataclass(frozen=True)
class FileFrame:
    """The unit and patient space of a mesh file.

    Attributes
    ----------
    unit : {"mm", "cm", "m"}
    space : {"LPS", "RAS"}
    """

    unit: str = INTERNAL_UNIT
    space: str = INTERNAL_SPACE

    def __post_init__(self) -> None:
        if self.unit not in UNIT_SCALE_MM:
            raise ValueError(f"unit {self.unit!r} is not one of {', '.join(UNITS)}")
        if self.space not in SPACES:
            raise ValueError(f"space {self.space!r} is not one of {', '.join(SPACES)}")

    @property
    def scale_mm(self) -> float:
        """Millimetres per file unit."""
        return UNIT_SCALE_MM[self.unit]

    @property
    def is_internal(self) -> bool:
        """True when the file already holds LPS millimetres (no conversion)."""
        return self.unit == INTERNAL_UNIT and self.space == INTERNAL_SPACE

    def _axes(self) -> np.ndarray:
        # Negating x and y maps RAS <-> LPS (its own inverse).
        return np.array([-1.0, -1.0, 1.0]) if self.space == "RAS" else np.ones(3)

    def to_lps_mm(self, points: np.ndarray) -> np.ndarray:
        """(N, 3) file coordinates -> (N, 3) float64 LPS millimetres (a new array)."""
        p = np.asarray(points, dtype=np.float64)
        if self.is_internal:
            return p.copy()
        return p * (self._axes() * self.scale_mm)

    def from_lps_mm(self, points: np.ndarray) -> np.ndarray:
        """(N, 3) LPS millimetres -> (N, 3) float64 file coordinates (a new array)."""
        p = np.asarray(points, dtype=np.float64)
        if self.is_internal:
            return p.copy()
        return p * (self._axes() / self.scale_mm)

    def directions_from_lps(self, vectors: np.ndarray) -> np.ndarray:
        """(N, 3) vectors (normals, displacements in mm) rotated into the file's space, not
        scaled: a displacement array named ``*_mm`` stays in millimetres."""
        return np.asarray(vectors, dtype=np.float64) * self._axes()

    @property
    def tag(self) -> str:
        """``UNITS=mm SPACE=LPS``: what a header or comment carries (the space last, where
        Slicer writes it)."""
        return f"{UNITS_TAG}={self.unit} {SPACE_TAG}={self.space}"

    def header(self, text: str = HEADER_TEXT) -> str:
        """A one-line header: ``medideform output. UNITS=mm SPACE=LPS`` (Slicer's layout)."""
        return f"{text} {self.tag}"

    def describe(self) -> str:
        return f"{self.space} {self.unit}"


#: The program's own frame.
INTERNAL = FileFrame()


def resolve_export(
    source: FileFrame, unit: str | None = None, space: str | None = None
) -> FileFrame:
    """The frame an export is written in: the input's unless ``unit``/``space`` say otherwise."""
    u = check_unit(unit, "export unit", allow_auto=False) or source.unit
    s = check_space(space, "export space", allow_auto=False) or source.space
    return FileFrame(u, s)


def unit_notice(name: str, unit: str, source: str, reason: str) -> str | None:
    """The one line announcing a guessed unit other than mm (None when there is nothing to say)."""
    if source != "guess" or unit == INTERNAL_UNIT:
        return None
    return (
        f"{name}: unit guessed as {unit} ({reason}); converted to mm. "
        f"Give --unit mm|cm|m to override"
    )
