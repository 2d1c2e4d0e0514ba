"""The session layer stays Qt-free and VTK-free: it can run in batch without a display."""

from __future__ import annotations

import subprocess
import sys


def test_session_imports_neither_qt_nor_vtk():
    code = (
        "import sys, medideform.session, medideform.animation, "
        "medideform.metrics; bad = sorted(m for m in sys.modules if m.split('.')[0] in "
        "('PyQt5', 'vtkmodules', 'vtk', 'pyvista', 'pyvistaqt')); print(bad)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True
    ).stdout.strip()
    assert out == "[]"
