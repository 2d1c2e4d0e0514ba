"""Shared fixtures: the real organ meshes of tests/data/meshes (shipped with their licences)."""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_MESHES = REPO / "tests" / "data" / "meshes"
REAL_MESHES = ("colon_GCA_100k.vtk", "left_atrium_ls-prior.ply", "liver_sofa.vtk")


@pytest.fixture(scope="session")
def shared_meshes() -> Path:
    missing = [m for m in REAL_MESHES if not (SHARED_MESHES / m).is_file()]
    if missing:
        raise FileNotFoundError(f"the real test meshes are missing from {SHARED_MESHES}: {missing}")
    return SHARED_MESHES
