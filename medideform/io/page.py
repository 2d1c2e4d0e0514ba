"""One self-contained HTML page that plays a GLB animation offline (three.js inlined).

The viewer library is the bundle in ``medideform/viewer/`` (three.js + GLTFLoader +
OrbitControls, built by ``scripts/build-viewer.sh`` from the npm packages locked in ``web/``).
It ships inside the Python package, so a pip-installed medideform writes pages without Node.js;
the page carries the GLB as base64 and the metrics curve as JSON, and fetches nothing.
"""

from __future__ import annotations

import base64
import json
import math
import re
from collections.abc import Sequence
from pathlib import Path

from numpy.typing import ArrayLike

from medideform.errors import ExportError

#: Folder of the page template and the viewer bundle.
VIEWER_DIR = Path(__file__).resolve().parent.parent / "viewer"
LIBRARY = VIEWER_DIR / "three-viewer.min.js"
LIBRARY_LICENSE = VIEWER_DIR / "THREE-LICENSE.txt"
TEMPLATE = VIEWER_DIR / "page.html"

_PLACEHOLDER = re.compile(r"__(TITLE|LICENSE|DATA|LIBRARY)__")


def _read(path: Path) -> str:
    try:
        return path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ExportError(
            f"the page's viewer file {path} is missing from this installation ({exc.strerror}); "
            "reinstall medideform, or in a source tree run scripts/build-viewer.sh"
        ) from exc


def _html_escape(text: str) -> str:
    return text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


def check_library() -> None:
    """Raise ``ExportError`` (one line) if the page's viewer files are not installed."""
    for path in (TEMPLATE, LIBRARY, LIBRARY_LICENSE):
        if not path.is_file():
            _read(path)


def metrics_curve(
    times: ArrayLike,
    rows: Sequence[dict],
    duration: float,
    period: float,
    ejection: tuple | None = None,
) -> dict | None:
    """The curve drawn under the view: volume (mL) when the mesh has one, else the mean
    displacement (mm); ``None`` without metrics."""
    if not rows:
        return None
    if all(r.get("volume_ml") is not None for r in rows):
        values, title, unit = [float(r["volume_ml"]) for r in rows], "Volume (mL)", "mL"
        if ejection is not None and ejection[0] is not None:
            title += f" · ejection fraction {100 * ejection[0]:.1f}%"
            if ejection[1] is not None:
                title += f" (requested {100 * ejection[1]:.0f}%)"
    else:
        values = [float(r["mean_displacement_mm"]) for r in rows]
        title, unit = "Mean displacement from rest (mm) · open mesh: no volume", "mm"
    cycles = duration / period if period > 0 else 0.0
    return {
        "times": [float(t) for t in times],
        "values": values,
        "title": title,
        "unit": unit,
        # Whole cycles: the curve returns to frame 0's value at the loop end.
        "closes": bool(cycles > 0 and math.isclose(cycles, round(cycles), rel_tol=1e-9)),
    }


def page_html(glb: bytes, *, title: str, subtitle: str, duration: float, curve: dict | None) -> str:
    """The page's text."""
    template, library, licence = _read(TEMPLATE), _read(LIBRARY), _read(LIBRARY_LICENSE)
    if "</script" in library.lower():
        raise ExportError(f"{LIBRARY} cannot be inlined (it contains '</script')")
    data = json.dumps(
        {
            "title": title,
            "subtitle": subtitle,
            "duration": float(duration),
            "curve": curve,
            "glb": base64.b64encode(glb).decode("ascii"),
        },
        separators=(",", ":"),
    )
    # Inside <script>, "</" could end the element early; "<\/" is the same JSON string.
    data = data.replace("</", "<\\/")
    values = {
        "TITLE": _html_escape(title),
        "LICENSE": licence.replace("--", "- -"),
        "DATA": data,
        "LIBRARY": library,
    }
    # One pass, so text substituted in (the library, the data) is never searched again.
    return _PLACEHOLDER.sub(lambda m: values[m.group(1)], template)


def write_page(
    path: str | Path,
    glb: bytes,
    *,
    times: ArrayLike,
    rows: Sequence[dict] = (),
    ejection: tuple | None = None,
    title: str = "",
    subtitle: str = "",
    duration: float,
    period: float,
) -> Path:
    """Write the page atomically; ``duration`` is the loop length (s)."""
    from medideform.io.atomic import write_text_atomic

    path = Path(path)
    text = page_html(
        glb,
        title=title,
        subtitle=subtitle,
        duration=duration,
        curve=metrics_curve(times, rows, duration, period, ejection),
    )
    try:
        write_text_atomic(path, text)
    except OSError as exc:
        raise ExportError(f"could not write {path}: {exc}") from exc
    return path
