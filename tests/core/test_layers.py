"""The core stays array-only (docs/architecture.md, Layers): no Qt, VTK, pyvista or pymeshlab."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import medideform.core

FORBIDDEN = ("vtk", "vtkmodules", "pyvista", "pyvistaqt", "PyQt5", "qtpy", "pymeshlab", "imageio")


def test_core_sources_import_no_gui_or_vtk():
    core = Path(medideform.core.__file__).parent
    offenders = []
    for src in core.rglob("*.py"):
        for node in ast.walk(ast.parse(src.read_text())):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names = [node.module]
            offenders += [f"{src.name}: {n}" for n in names if n.split(".")[0] in FORBIDDEN]
    assert offenders == []


def test_importing_the_core_loads_none_of_them():
    code = (
        "import sys, medideform.core, medideform.core.motion\n"
        f"bad = [m for m in sys.modules if m.split('.')[0] in {FORBIDDEN!r}]\n"
        "print(','.join(bad))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""
