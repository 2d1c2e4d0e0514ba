"""Small real mesh files for the session tests, written by pyvista (an independent writer)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest


def write_ball(path: Path, radius: float = 20.0, resolution: int = 16) -> Path:
    """A closed triangulated sphere (outward normals) as .vtp; a few hundred vertices."""
    import pyvista as pv

    ball = pv.Sphere(radius=radius, theta_resolution=resolution, phi_resolution=resolution)
    ball = ball.triangulate().clean()
    ball.save(str(path))
    return path


@pytest.fixture
def ball_path(tmp_path: Path) -> Path:
    return write_ball(tmp_path / "ball.vtp")


@pytest.fixture
def session(tmp_path: Path, ball_path: Path):
    from medideform.session import Session

    s = Session(cache_dir=tmp_path / "cache")
    s.open_mesh(ball_path)
    return s


@pytest.fixture
def events(session):
    """Every signal of the session's parts, in emission order, as ``(kind, payload)``."""
    log: list[tuple[str, dict]] = []
    p = session.parts

    def record(kind: str, *names: str):
        return lambda *args: log.append((kind, dict(zip(names, args, strict=True))))

    p.mesh.loaded.connect(record("mesh", "report"))
    p.controls.changed.connect(record("controls", "reason", "indices"))
    p.pose.changed.connect(record("pose", "indices"))
    p.history.changed.connect(record("history", "can_undo", "can_redo"))
    p.weights.state_changed.connect(record("weights", "state", "key"))
    p.motion.changed.connect(record("motion", "name", "params"))
    p.ejection.calibrated.connect(record("ejection", "key", "calibration"))
    return log


def _inside_point(session, frac=(0.3, -0.2, 0.1)) -> np.ndarray:
    lo, hi = session.rest_points.min(0), session.rest_points.max(0)
    return 0.5 * (lo + hi) + np.asarray(frac) * (hi - lo) * 0.5


@pytest.fixture
def inside_point():
    """A point inside the mesh's bounding box, at a fraction of its half-sides from the centre."""
    return _inside_point
