"""``summary.csv`` and ``summary.html`` of a batch: one row per case, plus two small plots.

The HTML page is self-contained (inline SVG drawn by matplotlib, no script, no network): the
volume curve of every case that has one (change from its rest volume, in %, over the fraction of
its animation, so a heartbeat and a breath share one axis) and the time per case split by stage.
"""

from __future__ import annotations

import csv
import html
import io
import math
from collections.abc import Sequence
from pathlib import Path

from medideform.batch.constants import STAGE_COLUMNS, SUMMARY_COLUMNS, SUMMARY_CSV, SUMMARY_HTML

#: Cases drawn with a legend in the volume plot (more would hide the curves).
LEGEND_MAX = 12
#: Size of each plot in inches (matplotlib's unit; SVG scales it).
PLOT_SIZE = (7.5, 3.4)


def _cell(value) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return "" if not math.isfinite(value) else f"{value:.6g}"
    return str(value)


def summary_rows(records: Sequence) -> list[dict]:
    """One dict per case with the columns of ``SUMMARY_COLUMNS``."""
    rows = []
    for rec in records:
        res = rec.result or {}
        seconds = res.get("seconds") or {}
        row = {
            "case": rec.spec.name,
            "input": rec.spec.source,
            "status": rec.status,
            "reason": rec.reason if rec.status != "skipped" else "complete from an earlier run",
            "attempts": rec.attempts,
            "motion": res.get("motion") or rec.spec.motion or "",
            "vertices": res.get("vertices"),
            "unit": res.get("unit"),
            "frames": res.get("frames"),
            "volume_min_ml": res.get("volume_min_ml"),
            "volume_max_ml": res.get("volume_max_ml"),
            "ef_produced_pct": res.get("ef_produced_pct"),
            "ef_requested_pct": res.get("ef_requested_pct"),
            **{f"{s}_s": seconds.get(s) for s in STAGE_COLUMNS},
            "total_s": res.get("total_s") if rec.status != "skipped" else res.get("wall_s"),
            "worker_peak_rss_mb": res.get("peak_rss_mb"),
            "worker": res.get("worker", ""),
        }
        rows.append(row)
    return rows


def summary_csv_text(rows: Sequence[dict]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(SUMMARY_COLUMNS)
    for row in rows:
        w.writerow([_cell(row.get(c)) for c in SUMMARY_COLUMNS])
    return buf.getvalue()


def _svg(fig) -> str:
    import matplotlib

    buf = io.StringIO()
    with matplotlib.rc_context({"svg.fonttype": "none"}):
        fig.savefig(buf, format="svg", bbox_inches="tight")
    text = buf.getvalue()
    return text[text.index("<svg") :]  # drop the XML prolog and DOCTYPE to inline it


def volume_plot(records: Sequence) -> str | None:
    """Inline SVG of every case's volume curve, or ``None`` when no case has one."""
    from matplotlib.figure import Figure

    curves = []
    for rec in records:
        curve = (rec.result or {}).get("curve") or {}
        vols = curve.get("volume_ml") or []
        if rec.status in ("ok", "skipped") and vols and vols[0] and None not in vols:
            n = len(vols)
            curves.append(
                (
                    rec.spec.name,
                    [k / n for k in range(n)],
                    [100.0 * (v - vols[0]) / vols[0] for v in vols],
                )
            )
    if not curves:
        return None
    fig = Figure(figsize=PLOT_SIZE)
    ax = fig.add_subplot()
    for name, x, y in curves:
        ax.plot(x, y, lw=1.2, label=name, marker="." if len(x) < 30 else None)
    ax.set_xlabel("fraction of the animation (frame / frames)")
    ax.set_ylabel("volume change from rest (%)")
    ax.set_title("Volume of each case over its animation")
    ax.grid(alpha=0.3)
    if len(curves) <= LEGEND_MAX:
        ax.legend(fontsize=7, ncol=2, frameon=False)
    return _svg(fig)


def time_plot(records: Sequence) -> str | None:
    """Inline SVG of the seconds per case, stacked by stage, or ``None`` with no timed case."""
    from matplotlib.figure import Figure

    timed = [
        (r.spec.name, (r.result or {}).get("seconds") or {})
        for r in records
        if r.status in ("ok", "skipped") and (r.result or {}).get("seconds")
    ]
    if not timed:
        return None
    height = max(PLOT_SIZE[1], 0.9 + 0.22 * len(timed))
    fig = Figure(figsize=(PLOT_SIZE[0], height))
    ax = fig.add_subplot()
    names = [n for n, _ in timed]
    left = [0.0] * len(timed)
    for stage in STAGE_COLUMNS:
        vals = [float(s.get(stage) or 0.0) for _, s in timed]
        if any(v > 0 for v in vals):
            ax.barh(names, vals, left=left, label=stage)
            left = [a + b for a, b in zip(left, vals, strict=True)]
    ax.invert_yaxis()
    ax.set_xlabel("seconds per case (by stage)")
    ax.set_title("Time per case")
    ax.tick_params(axis="y", labelsize=7)
    ax.legend(fontsize=7, frameon=False, loc="lower right")
    return _svg(fig)


_STYLE = """body{font-family:sans-serif;margin:1.5em;color:#222}
table{border-collapse:collapse;font-size:12px}td,th{border:1px solid #ccc;padding:2px 6px}
th{background:#eee}td.num{text-align:right}tr.failed{background:#fde8e8}
tr.skipped{color:#666}svg{max-width:100%;height:auto}"""


def summary_html(rows: Sequence[dict], records: Sequence, title: str) -> str:
    counts = {s: sum(r["status"] == s for r in rows) for s in ("ok", "skipped", "failed")}
    head = "".join(f"<th>{html.escape(c)}</th>" for c in SUMMARY_COLUMNS)
    body = []
    for row in rows:
        cells = []
        for c in SUMMARY_COLUMNS:
            v = row.get(c)
            cls = ' class="num"' if isinstance(v, (int, float)) else ""
            cells.append(f"<td{cls}>{html.escape(_cell(v))}</td>")
        body.append(f'<tr class="{html.escape(row["status"])}">{"".join(cells)}</tr>')
    plots = [p for p in (volume_plot(records), time_plot(records)) if p]
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        f"<title>{html.escape(title)}</title><style>{_STYLE}</style></head><body>\n"
        f"<h1>{html.escape(title)}</h1>\n"
        f"<p>{len(rows)} cases: {counts['ok']} ok, {counts['skipped']} skipped (complete from "
        f"an earlier run), {counts['failed']} failed. Volumes in mL, times in seconds, "
        "ejection fractions in % (produced by the mesh; requested of the motion).</p>\n"
        + "\n".join(f"<figure>{p}</figure>" for p in plots)
        + f"\n<table><thead><tr>{head}</tr></thead><tbody>\n"
        + "\n".join(body)
        + "\n</tbody></table>\n</body></html>\n"
    )


def write_summary(out: Path, records: Sequence, title: str = "medideform batch") -> list[Path]:
    """Write ``summary.csv`` and ``summary.html`` in ``out`` atomically; returns their paths."""
    from medideform.io.atomic import write_text_atomic

    rows = summary_rows(records)
    csv_path, html_path = Path(out) / SUMMARY_CSV, Path(out) / SUMMARY_HTML
    write_text_atomic(csv_path, summary_csv_text(rows))
    write_text_atomic(html_path, summary_html(rows, records, title))
    return [csv_path, html_path]
