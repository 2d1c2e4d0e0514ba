"""``medideform datasets``: the bundled synthetic organs, one ``NAME PATH`` per line."""

from __future__ import annotations

import argparse


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "datasets",
        help="list the bundled synthetic organs",
        description="List the synthetic organs shipped with medideform, one 'NAME PATH' per "
        "line (closed VTP surfaces in mm, LPS). Open one with e.g. "
        "`medideform animate PATH --motion heartbeat --controls auto`.",
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from medideform.datasets import synthetic_meshes

    for name, path in synthetic_meshes().items():
        print(f"{name} {path}")
    return 0
