"""Fixtures for the GUI tests: a real window under Xvfb (the make target provides the display)."""

from __future__ import annotations

import gc
import shutil
from pathlib import Path

import pytest
from PyQt5 import QtCore

MESHES = Path(__file__).resolve().parents[1] / "data" / "meshes"
LIVER = MESHES / "liver_sofa.vtk"


@pytest.fixture
def state_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    d = tmp_path / "state"
    monkeypatch.setenv("MEDIDEFORM_STATE_DIR", str(d))
    return d


@pytest.fixture
def liver(tmp_path: Path) -> Path:
    """A private copy of the 5k-vertex liver (exports must never touch the shared file)."""
    dst = tmp_path / "mesh" / "liver.vtk"
    dst.parent.mkdir()
    shutil.copy(LIVER, dst)
    return dst


@pytest.fixture
def window(qtbot, state_dir: Path, tmp_path: Path):
    from medideform.gui.app import MainWindow
    from medideform.session import Session

    win = MainWindow(Session(cache_dir=tmp_path / "cache"), interactive=False)
    qtbot.addWidget(win)
    win.resize(1200, 800)
    win.show()
    qtbot.waitExposed(win)
    yield win
    win.shutdown()
    # Delete the window now (not at some later garbage collection inside the next test), so
    # a teardown problem shows up in the test that caused it.
    win.close()
    win.deleteLater()
    QtCore.QCoreApplication.sendPostedEvents(None, QtCore.QEvent.DeferredDelete)
    del win
    gc.collect()
