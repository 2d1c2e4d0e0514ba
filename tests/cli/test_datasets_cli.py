"""``medideform datasets``: one ``NAME PATH`` line per bundled organ, readable by VTK."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from vtkmodules.vtkIOXML import vtkXMLPolyDataReader

from medideform.datasets import SYNTHETIC_ORGANS

REPO = Path(__file__).resolve().parents[2]


def test_datasets_lists_every_organ_with_a_readable_path():
    done = subprocess.run(
        [sys.executable, "-m", "medideform", "datasets"],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=REPO,
    )
    assert done.returncode == 0, done.stderr
    pairs = [line.split(" ", 1) for line in done.stdout.splitlines()]
    assert [name for name, _ in pairs] == list(SYNTHETIC_ORGANS)
    for name, path in pairs:
        assert Path(path) == REPO / "datasets_synthetic" / f"{name}.vtp"
        reader = vtkXMLPolyDataReader()
        reader.SetFileName(path)
        reader.Update()
        assert reader.GetOutput().GetNumberOfPoints() > 5_000


def test_a_missing_organ_is_one_error_line(tmp_path):
    done = subprocess.run(
        [sys.executable, "-m", "medideform", "datasets"],
        capture_output=True,
        text=True,
        timeout=120,
        env=os.environ | {"MEDIDEFORM_DATASETS_DIR": str(tmp_path)},
    )
    assert done.returncode == 2 and done.stdout == ""
    assert done.stderr.startswith("medideform: error: the synthetic heart mesh is missing")
    assert done.stderr.count("\n") == 1
