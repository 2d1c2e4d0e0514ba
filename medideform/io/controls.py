"""Control-point files <-> :class:`~medideform.core.controls.ControlPoints` (re-exported here
for old imports): 3D Slicer markups JSON (``.mrk.json``, schema v1.0.3), Slicer's legacy
fiducial list (``.fcsv``) and a plain CSV (``label,x,y,z,hull``).

We hold positions in LPS millimetres (the convention of files on disk, and of Slicer's own
markups files). A file in RAS is converted on reading (x and y negated, which is exact in
floating point) and written in LPS unless asked otherwise.

Which points are hull points is kept in each control point's ``description``: Slicer keeps that
field when it re-saves a markups node, whereas unknown keys are dropped, so the flag survives a
trip through Slicer. Our own files round-trip byte for byte: read, then write, gives the same
bytes (floats are written with ``repr``, the shortest exact form).
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import re
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from medideform.core.controls import ControlPoints
from medideform.core.inputs import irregular
from medideform.errors import ControlsFileError
from medideform.io.atomic import write_text_atomic

#: The ``@schema`` URL 3D Slicer writes (and checks for) in markups files.
MARKUPS_SCHEMA_URL = (
    "https://raw.githubusercontent.com/slicer/slicer/master/Modules/Loadable/Markups/"
    "Resources/Schema/markups-schema-v1.0.3.json#"
)
#: ``@schema`` values 3D Slicer reads (its ``ACCEPTED_MARKUPS_SCHEMA_REGEX``, matched on the
#: lower-cased URL): any v1.x.y markups schema, wherever it is hosted.
ACCEPTED_SCHEMA = re.compile(r".*markups-schema-v1\.[0-9]+\.[0-9]+\.json#*$")
#: ``positionStatus`` of a point Slicer lists but has not placed (e.g. a skipped landmark).
MISSING_STATUS = "missing"
#: Columns of a control-point trajectory (one row per frame and control point, LPS mm).
TRAJECTORY_COLUMNS = ("time_s", "label", "x_mm", "y_mm", "z_mm")
#: ``description`` of a hull control point (free points get an empty description, as in Slicer).
HULL_DESCRIPTION = "medideform:hull"
#: Name given to the markups node we write.
MARKUPS_NODE_NAME = "medideform controls"
#: Refuse files bigger than this: a control-point file is a few kB; more is not ours.
MAX_FILE_BYTES = 32 * 1024 * 1024
#: CSV header, in this order.
CSV_COLUMNS = ("label", "x", "y", "z", "hull")
COORDINATE_SYSTEMS = ("LPS", "RAS")
#: Units Slicer may declare and their factor to millimetres.
UNIT_TO_MM = {"mm": 1.0, "um": 1e-3}

_TRUE = {"1", "true", "yes", "y", "hull"}
_FALSE = {"0", "false", "no", "n", "free", ""}
# x and y flip between LPS and RAS; z is shared.
_LPS_RAS = np.array([-1.0, -1.0, 1.0])


# ----------------------------------------------------------------------------------- reading


def read_controls(
    path: str | os.PathLike, *, markups_index: int | None = None, notes: list[str] | None = None
) -> ControlPoints:
    """Read a ``.mrk.json`` (Slicer markups), ``.fcsv`` (Slicer fiducials) or ``.csv`` file.

    Parameters
    ----------
    path : path-like
    markups_index : int, optional
        Which list of a markups file holding several (0-based, as in the file). Without it a
        file with more than one markups list is refused.
    notes : list of str, optional
        Receives one line per thing the user should know (e.g. points Slicer marks as
        missing, which are skipped).

    Returns
    -------
    ControlPoints
        Positions in LPS millimetres.

    Raises
    ------
    ControlsFileError
        One line naming the file and what is wrong with it.
    """
    path = Path(path)
    kind = _kind(path)
    text = _read_text(path)
    if kind == "json":
        return _parse_markups(text, path.name, markups_index, notes)
    if markups_index is not None:
        raise ControlsFileError(f"{path.name}: --markups-index applies to .mrk.json files only")
    if kind == "fcsv":
        return _parse_fcsv(text, path.name)
    return _parse_csv(text, path.name)


def file_kind(path: str | os.PathLike) -> str:
    """``"json"``, ``"fcsv"`` or ``"csv"`` for a control-point file name; ControlsFileError
    otherwise."""
    return _kind(Path(path))


def _kind(path: Path) -> str:
    name = path.name.lower()
    if name.endswith(".json"):
        return "json"
    if name.endswith(".fcsv"):
        return "fcsv"
    if name.endswith(".csv"):
        return "csv"
    raise ControlsFileError(
        f"{path.name}: unsupported control-point file type; use .mrk.json, .fcsv or .csv"
    )


def _read_text(path: Path) -> str:
    try:
        if path.is_dir():
            raise ControlsFileError(f"{path}: is a folder, not a control-point file")
        if (kind := irregular(path)) is not None:  # a FIFO would block, /dev/zero never ends
            raise ControlsFileError(f"{path}: is {kind}, not a control-point file")
        size = path.stat().st_size
        if size > MAX_FILE_BYTES:
            raise ControlsFileError(
                f"{path.name}: {size / 1e6:.0f} MB is far too big for a control-point file"
            )
        data = path.read_bytes()
    except FileNotFoundError:
        raise ControlsFileError(f"{path}: no such file") from None
    except PermissionError:
        raise ControlsFileError(f"{path}: permission denied") from None
    except OSError as exc:
        raise ControlsFileError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ControlsFileError(
            f"{path.name}: not UTF-8 text (byte {exc.start}); is it really a control-point file?"
        ) from None


def _reject_constant(name: str) -> float:
    raise ValueError(f"{name} is not a valid coordinate")


def _pick_list(doc: dict, name: str, index: int | None) -> dict:
    """The one markups list to read: the only one, or the one ``index`` names."""
    lists = doc["markups"]

    def describe(i: int, m: object) -> str:
        if not isinstance(m, dict):
            return f"{i}: not a markups list"
        label = f" {m['name']!r}" if isinstance(m.get("name"), str) and m["name"] else ""
        return f"{i}:{label} {m.get('type', 'no type')}"

    if index is None:
        if len(lists) > 1:
            kinds = "; ".join(describe(i, m) for i, m in enumerate(lists))
            raise ControlsFileError(
                f"{name}: holds {len(lists)} markups lists ({kinds}); "
                f"choose one with --markups-index 0..{len(lists) - 1}"
            )
        index = 0
    if isinstance(index, bool) or not isinstance(index, int) or not 0 <= index < len(lists):
        raise ControlsFileError(
            f"{name}: --markups-index {index} is out of range: the file "
            f"holds {len(lists)} markups list(s), 0..{len(lists) - 1}"
        )
    m = lists[index]
    if not isinstance(m, dict) or m.get("type") != "Fiducial":
        raise ControlsFileError(
            f"{name}: markups list {describe(index, m)} is not a point list "
            "(markups type 'Fiducial')"
        )
    return m


def _parse_markups(
    text: str, name: str, index: int | None = None, notes: list[str] | None = None
) -> ControlPoints:
    try:
        doc = json.loads(text, parse_constant=_reject_constant)
    except RecursionError:
        raise ControlsFileError(f"{name}: JSON nested too deeply") from None
    except ValueError as exc:
        msg = exc.msg if isinstance(exc, json.JSONDecodeError) else str(exc)
        where = f" at line {exc.lineno} column {exc.colno}" if hasattr(exc, "lineno") else ""
        raise ControlsFileError(f"{name}: not valid JSON ({msg}{where})") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("markups"), list):
        raise ControlsFileError(f"{name}: not a 3D Slicer markups file (no 'markups' list)")
    schema = doc.get("@schema")
    if schema is not None and not (
        isinstance(schema, str) and ACCEPTED_SCHEMA.fullmatch(schema.lower())
    ):
        shown = schema.rsplit("/", 1)[-1][:80] if isinstance(schema, str) else repr(schema)[:80]
        raise ControlsFileError(
            f"{name}: @schema {shown!r} is not a v1.x markups schema; "
            "save the points from 3D Slicer as markups JSON"
        )
    if not doc["markups"]:
        raise ControlsFileError(f"{name}: the markups list is empty")
    fiducials = [_pick_list(doc, name, index)]
    pts: list[list[float]] = []
    labels: list[str] = []
    hull: list[bool] = []
    missing: list[str] = []
    for m in fiducials:
        system = m.get("coordinateSystem", "LPS")
        if system not in COORDINATE_SYSTEMS:
            raise ControlsFileError(
                f"{name}: coordinateSystem {system!r} is neither 'LPS' nor 'RAS'"
            )
        scale = _unit_scale(m.get("coordinateUnits", "mm"), name)
        flip = _LPS_RAS if system == "RAS" else np.ones(3)
        cps = m.get("controlPoints", [])
        if not isinstance(cps, list):
            raise ControlsFileError(f"{name}: 'controlPoints' is not a list")
        for cp in cps:
            k = len(pts) + 1
            if not isinstance(cp, dict):
                raise ControlsFileError(f"{name}: control point {k} is not an object")
            label = cp.get("label", "")
            if not isinstance(label, str):
                raise ControlsFileError(f"{name}: control point {k} has a non-text label")
            if cp.get("positionStatus") == MISSING_STATUS:
                # Slicer's "missing": listed (e.g. a landmark skipped on purpose) but not
                # placed; it has no position to move, so it is left out.
                missing.append(label or f"point {len(pts) + len(missing) + 1}")
                continue
            if cp.get("positionStatus", "defined") == "undefined":
                raise ControlsFileError(
                    f"{name}: control point {k} ({label or 'no label'}) has no position; "
                    "place or delete it in Slicer"
                )
            pos = cp.get("position")
            if (
                not isinstance(pos, list)
                or len(pos) != 3
                or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in pos)
            ):
                raise ControlsFileError(
                    f"{name}: control point {k} ({label or 'no label'}) needs a position "
                    "of three numbers"
                )
            if not all(is_float(v) for v in pos):
                raise ControlsFileError(f"{name}: control point {k} has a coordinate too large")
            p = np.array(pos, dtype=np.float64) * flip * scale
            if not np.isfinite(p).all():
                raise ControlsFileError(f"{name}: control point {k} has a coordinate too large")
            pts.append(p.tolist())
            labels.append(label)
            hull.append(cp.get("description") == HULL_DESCRIPTION)
    if missing and notes is not None:
        shown = ", ".join(missing[:5]) + (
            f" and {len(missing) - 5} more" if len(missing) > 5 else ""
        )
        notes.append(
            f"{name}: skipped {len(missing)} control point(s) Slicer marks as missing "
            f"(no position): {shown}"
        )
    if missing and not pts:
        raise ControlsFileError(f"{name}: every control point is marked missing (no position)")
    return ControlPoints(np.array(pts, dtype=np.float64).reshape(-1, 3), labels, np.array(hull))


def _unit_scale(units: object, name: str) -> float:
    # Slicer allows a UCUM code string or a [code, scheme, meaning] triple.
    code = units[0] if isinstance(units, list) and units else units
    if not isinstance(code, str) or code not in UNIT_TO_MM:
        shown = repr(units)
        shown = shown if len(shown) <= 40 else shown[:37] + "..."
        raise ControlsFileError(f"{name}: coordinateUnits {shown} not supported (use mm)")
    return UNIT_TO_MM[code]


def is_float(v: object) -> bool:
    """True for a JSON number that is a finite float64 (JSON integers can have any number of
    digits; one beyond float64's range is refused instead of raising ``OverflowError``)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return False
    try:
        return math.isfinite(float(v))
    except OverflowError:
        return False


def _parse_csv(text: str, name: str) -> ControlPoints:
    system = "LPS"
    lines = text.splitlines(keepends=True)
    start = 0
    # Comment lines may only precede the header, so a label that starts with '#' stays data.
    while start < len(lines) and (
        not lines[start].strip() or lines[start].lstrip().startswith("#")
    ):
        key, _, value = lines[start].strip().lstrip("#").partition("=")
        # Slicer's .fcsv convention: "# CoordinateSystem = RAS".
        if key.strip().lower() == "coordinatesystem":
            system = value.strip().upper()
            if system not in COORDINATE_SYSTEMS:
                raise ControlsFileError(
                    f"{name}: CoordinateSystem {value.strip()!r} is neither LPS nor RAS"
                )
        start += 1
    try:
        rows = [r for r in csv.reader(io.StringIO("".join(lines[start:]))) if r]
    except csv.Error as exc:
        raise ControlsFileError(f"{name}: not valid CSV ({exc})") from None
    if not rows:
        raise ControlsFileError(f"{name}: empty; expected a header {','.join(CSV_COLUMNS)}")
    header = [h.strip().lower() for h in rows[0]]
    missing = [c for c in CSV_COLUMNS[:4] if c not in header]
    if missing:
        raise ControlsFileError(
            f"{name}: header must name the columns {','.join(CSV_COLUMNS)} "
            f"(missing {', '.join(missing)})"
        )
    col = {c: header.index(c) for c in CSV_COLUMNS if c in header}
    pts, labels, hull = [], [], []
    for lineno, row in enumerate(rows[1:], start=1):
        if len(row) < len(header):
            raise ControlsFileError(
                f"{name}: point {lineno} has {len(row)} fields, the header has {len(header)}"
            )
        try:
            p = [float(row[col[c]]) for c in "xyz"]
        except ValueError:
            raise ControlsFileError(
                f"{name}: point {lineno} has a coordinate that is not a number"
            ) from None
        if not np.isfinite(p).all():
            raise ControlsFileError(f"{name}: point {lineno} has a non-finite coordinate")
        flag = row[col["hull"]].strip().lower() if "hull" in col else ""
        if flag not in _TRUE | _FALSE:
            raise ControlsFileError(
                f"{name}: point {lineno} hull value {flag!r} is not 1/0 or true/false"
            )
        pts.append(p)
        labels.append(row[col["label"]])
        hull.append(flag in _TRUE)
    p = np.array(pts, dtype=np.float64).reshape(-1, 3)
    if system == "RAS":
        p = p * _LPS_RAS
    return ControlPoints(p, labels, np.array(hull, dtype=bool))


#: Columns of Slicer's legacy fiducial CSV (``.fcsv``, version 4.11+).
FCSV_COLUMNS = (
    "id",
    "x",
    "y",
    "z",
    "ow",
    "ox",
    "oy",
    "oz",
    "vis",
    "sel",
    "lock",
    "label",
    "desc",
    "associatedNodeID",
)
#: ``# CoordinateSystem =`` values of .fcsv files: names, or the numeric codes of old Slicers.
_FCSV_SYSTEMS = {"RAS": "RAS", "LPS": "LPS", "0": "RAS", "1": "LPS"}


def _parse_fcsv(text: str, name: str) -> ControlPoints:
    system = "LPS"  # Slicer writes LPS since 4.11; an untagged file is taken as LPS
    columns = list(FCSV_COLUMNS)
    body = []
    for line in text.splitlines():
        stripped = line.strip()
        if not stripped.startswith("#"):
            if stripped:
                body.append(line)
            continue
        key, _, value = stripped.lstrip("#").partition("=")
        key, value = key.strip().lower(), value.strip()
        if key == "coordinatesystem":
            if value.upper() not in _FCSV_SYSTEMS:
                raise ControlsFileError(f"{name}: CoordinateSystem {value!r} is not LPS or RAS")
            system = _FCSV_SYSTEMS[value.upper()]
        elif key == "columns":
            columns = [c.strip() for c in value.split(",")]
    col = {c: i for i, c in enumerate(columns)}
    missing = [c for c in ("x", "y", "z") if c not in col]
    if missing:
        raise ControlsFileError(f"{name}: the columns line lacks {', '.join(missing)}")
    try:
        rows = list(csv.reader(body))
    except csv.Error as exc:
        raise ControlsFileError(f"{name}: not valid CSV ({exc})") from None
    pts, labels, hull = [], [], []
    for k, row in enumerate(rows, start=1):
        if len(row) <= max(col[c] for c in ("x", "y", "z")):
            raise ControlsFileError(f"{name}: point {k} has only {len(row)} fields")
        try:
            p = [float(row[col[c]]) for c in "xyz"]
        except ValueError:
            raise ControlsFileError(
                f"{name}: point {k} has a coordinate that is not a number"
            ) from None
        if not np.isfinite(p).all():
            raise ControlsFileError(f"{name}: point {k} has a non-finite coordinate")
        pts.append(p)
        labels.append(row[col["label"]] if "label" in col and col["label"] < len(row) else "")
        desc = row[col["desc"]] if "desc" in col and col["desc"] < len(row) else ""
        hull.append(desc == HULL_DESCRIPTION)
    p = np.array(pts, dtype=np.float64).reshape(-1, 3)
    if system == "RAS":
        p = p * _LPS_RAS
    return ControlPoints(p, labels, np.array(hull, dtype=bool))


def _fcsv_text(cp: ControlPoints, pts: NDArray, system: str) -> str:
    buf = io.StringIO()
    buf.write("# Markups fiducial file version = 4.11\n")
    buf.write(f"# CoordinateSystem = {system}\n")
    buf.write(f"# columns = {','.join(FCSV_COLUMNS)}\n")
    w = csv.writer(buf, lineterminator="\n")
    for i in range(cp.n):
        w.writerow(
            [
                str(i + 1),
                *(repr(float(v)) for v in pts[i]),
                0,
                0,
                0,
                1,
                1,
                1,
                0,
                cp.labels[i],
                HULL_DESCRIPTION if cp.is_hull[i] else "",
                "",
            ]
        )
    return buf.getvalue()


# ----------------------------------------------------------------------------------- writing


def write_controls(
    path: str | os.PathLike, cp: ControlPoints, *, coordinate_system: str = "LPS"
) -> None:
    """Write ``cp`` as Slicer markups ``.mrk.json``, Slicer ``.fcsv`` or ``.csv``, atomically.

    Parameters
    ----------
    path : path-like
        ``*.mrk.json`` (or ``*.json``), ``*.fcsv`` or ``*.csv``.
    cp : ControlPoints
        Positions in LPS millimetres.
    coordinate_system : {"LPS", "RAS"}
        System of the written coordinates (declared in the file).
    """
    path = Path(path)
    kind = _kind(path)
    if coordinate_system not in COORDINATE_SYSTEMS:
        raise ControlsFileError(
            f"coordinate system {coordinate_system!r} is neither 'LPS' nor 'RAS'"
        )
    pts = cp.points * _LPS_RAS if coordinate_system == "RAS" else cp.points
    writer = {"json": _markups_text, "fcsv": _fcsv_text, "csv": _csv_text}[kind]
    text = writer(cp, pts, coordinate_system)
    try:
        write_text_atomic(path, text)
    except OSError as exc:
        raise ControlsFileError(f"{path}: cannot be written ({exc.strerror or exc})") from None


def _markups_text(cp: ControlPoints, pts: NDArray, system: str) -> str:
    control_points = [
        {
            "id": str(i + 1),
            "label": cp.labels[i],
            "description": HULL_DESCRIPTION if cp.is_hull[i] else "",
            "associatedNodeID": "",
            "position": [float(v) for v in pts[i]],
            "selected": True,
            "locked": False,
            "visibility": True,
            "positionStatus": "defined",
        }
        for i in range(cp.n)
    ]
    doc = {
        "@schema": MARKUPS_SCHEMA_URL,
        "markups": [
            {
                "type": "Fiducial",
                "name": MARKUPS_NODE_NAME,
                "coordinateSystem": system,
                "coordinateUnits": "mm",
                "locked": False,
                "fixedNumberOfControlPoints": False,
                "labelFormat": "%N-%d",
                "lastUsedControlPointNumber": cp.n,
                "controlPoints": control_points,
                "measurements": [],
            }
        ],
    }
    return json.dumps(doc, indent=4, ensure_ascii=False, allow_nan=False) + "\n"


def _csv_text(cp: ControlPoints, pts: NDArray, system: str) -> str:
    buf = io.StringIO()
    if system != "LPS":
        buf.write(f"# CoordinateSystem = {system}\n")
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CSV_COLUMNS)
    for i in range(cp.n):
        w.writerow([cp.labels[i], *(repr(float(v)) for v in pts[i]), int(cp.is_hull[i])])
    return buf.getvalue()


def write_trajectory_csv(
    path: str | os.PathLike, times: ArrayLike, labels: list[str], positions: ArrayLike
) -> None:
    """Write control-point positions per frame as CSV (``time_s,label,x_mm,y_mm,z_mm``), atomically.

    Parameters
    ----------
    path : path-like
    times : (F,) float
        Frame times in seconds.
    labels : list of str, length n
    positions : (F, n, 3) float
        Positions in LPS millimetres, one row per frame and point (frames in time order,
        points in label order).
    """
    t = np.asarray(times, dtype=np.float64).reshape(-1)
    pos = np.asarray(positions, dtype=np.float64)
    if pos.shape != (len(t), len(labels), 3):
        raise ControlsFileError(
            f"trajectory positions have shape {pos.shape}, expected ({len(t)}, {len(labels)}, 3)"
        )
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(TRAJECTORY_COLUMNS)
    for k, tk in enumerate(t):
        for i, label in enumerate(labels):
            w.writerow([repr(float(tk)), label, *(repr(float(v)) for v in pos[k, i])])
    try:
        write_text_atomic(Path(path), buf.getvalue())
    except OSError as exc:
        raise ControlsFileError(f"{path}: cannot be written ({exc.strerror or exc})") from None
