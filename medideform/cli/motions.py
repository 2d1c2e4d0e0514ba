"""``medideform motions``: list the motions, their periods and their parameters."""

from __future__ import annotations

import argparse
import json
import sys
import textwrap
from typing import Any

#: Width the help column is wrapped to.
HELP_WIDTH = 60


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "motions",
        help="list the motions and their parameters",
        description="List the available motions with their period and parameters "
        "(name, default, range, unit, help). Set a parameter with "
        "`medideform animate ... --set name=value`.",
    )
    parser.add_argument(
        "--plugin-dir",
        action="append",
        default=[],
        metavar="DIR",
        help="also load motion plugins from DIR (repeatable)",
    )
    parser.add_argument("--json", action="store_true", help="print machine-readable JSON")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from medideform.plugins import discover_motions

    motions, problems = discover_motions(args.plugin_dir)
    if args.json:
        print(json.dumps(_as_json(motions, problems), indent=2))
        return 0
    print(format_motions(motions))
    if problems:
        print("\nSkipped plugins:", file=sys.stderr)
        for problem in problems:
            print(f"  {problem}", file=sys.stderr)
    return 0


def format_motions(motions: dict) -> str:
    """The motions as readable text: a header line each, then a table of parameters."""
    blocks = []
    for motion in motions.values():
        head = f"{motion.name} - {motion.title}  (period {motion.period():.3g} s at the defaults)"
        desc = textwrap.fill(motion.description, 96, initial_indent="  ", subsequent_indent="  ")
        rows = [("parameter", "default", "range", "unit", "help")]
        for p in motion.parameters:
            rows.append((p.name, _show(p.default), p.range_text(), p.unit or "-", p.help))
        widths = [max(len(r[i]) for r in rows) for i in range(4)]
        lines = [head, desc, ""]
        for row in rows:
            cells = "  ".join(c.ljust(w) for c, w in zip(row[:4], widths, strict=True))
            helps = textwrap.wrap(row[4], HELP_WIDTH) or [""]
            lines.append(f"  {cells}  {helps[0]}")
            pad = " " * (2 + sum(widths) + 2 * len(widths))
            lines += [pad + more for more in helps[1:]]
        blocks.append("\n".join(lines))
    return "\n\n".join(blocks) if blocks else "no motions found"


def _show(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, list | dict):
        return json.dumps(value)
    return str(value)


def _as_json(motions: dict, problems: list) -> dict:
    return {
        "motions": [
            {
                "name": m.name,
                "title": m.title,
                "description": m.description,
                "period_s": m.period(),
                "has_suggest": m.has_suggest,
                "source": m.source,
                "parameters": [
                    {
                        "name": p.name,
                        "kind": p.kind,
                        "default": p.default,
                        "minimum": p.minimum,
                        "maximum": p.maximum,
                        "unit": p.unit,
                        "choices": list(p.choices),
                        "help": p.help,
                    }
                    for p in m.parameters
                ],
            }
            for m in motions.values()
        ],
        "problems": [{"name": p.name, "reason": p.reason, "source": p.source} for p in problems],
    }
