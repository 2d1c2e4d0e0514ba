"""The built-in motions on the bundled synthetic organs and on the real meshes of tests/data."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import pyvista as pv
from motion_helpers import make_rig, wave_delay
from scipy.spatial import cKDTree

from medideform.datasets import synthetic_mesh_path

SHARED = Path(__file__).resolve().parents[1] / "data" / "meshes"
REAL = ("colon_GCA_100k.vtk", "left_atrium_ls-prior.ply", "liver_sofa.vtk")


def read(path: Path) -> pv.PolyData:
    return pv.read(str(path)).extract_surface(algorithm="dataset_surface").triangulate()


def volume(mesh: pv.PolyData, points: np.ndarray) -> float:
    moved = mesh.copy()
    moved.points = points
    return float(moved.volume)


def test_heartbeat_on_the_synthetic_heart(motions):
    mesh = read(synthetic_mesh_path("heart"))
    rig = make_rig(motions["heartbeat"], np.asarray(mesh.points, dtype=np.float64))
    module = __import__("sys").modules["medideform_plugin_heartbeat"]
    # The controls alone give the long axis the generator built: apex at -z.
    _, axis = module.long_axis(rig.controls[~rig.is_hull])
    assert axis @ np.asarray(mesh.field_data["long_axis"]).ravel() < -0.95
    params = rig.motion.validate(None)
    period = rig.motion.period(params)
    v0 = volume(mesh, rig.points)
    curve = [volume(mesh, rig.mesh_at(p * period, params)) / v0 for p in np.linspace(0, 1, 30)]
    # The epicardial surface tied to a fixed hull loses a good part of the asked 60 %.
    assert 0.25 < 1 - min(curve) < 0.6
    assert curve[0] == pytest.approx(1.0, abs=1e-12) and curve[-1] == pytest.approx(1.0, abs=1e-9)
    # The apex barely moves while the base descends toward it.
    es = int(np.argmin(curve)) * period / 29
    moved = rig.mesh_at(es, params)
    apex = int(np.argmin(rig.points[:, 2]))
    base = rig.points[:, 2] > rig.points[:, 2].max() - 2.0
    assert np.linalg.norm(moved[apex] - rig.points[apex]) < 0.5 * np.mean(
        np.abs(moved[base, 2] - rig.points[base, 2])
    )
    assert np.all(moved[base, 2] < rig.points[base, 2])


def test_stomach_on_the_synthetic_stomach(motions):
    mesh = read(synthetic_mesh_path("stomach"))
    rig = make_rig(motions["stomach"], np.asarray(mesh.points, dtype=np.float64))
    line = np.asarray(mesh.field_data["centerline"])
    _, nearest = cKDTree(line).query(rig.points)
    u = nearest / (len(line) - 1)
    params = rig.motion.validate(None)
    levels, delay, peaks = wave_delay(rig, u, params)
    distal = levels > 0.45
    assert np.mean(np.diff(delay[distal]) >= -1e-2) > 0.9
    assert delay[distal][-1] - delay[distal][0] > 1.0  # more than a whole wave on its way
    assert peaks[levels < 0.2].max() < 0.2 * peaks[distal].max()  # the fundus stays still
    # At a crest the antral wall moves inward by a large part of its radius.
    radius = np.linalg.norm(rig.points - line[nearest], axis=1)
    antrum = u > 0.6
    period = rig.motion.period(params)
    squeeze = max(
        np.percentile(
            1
            - np.linalg.norm(rig.mesh_at(k * period / 12, params) - line[nearest], axis=1)[antrum]
            / radius[antrum],
            99,
        )
        for k in range(12)
    )
    assert squeeze > 0.3


def test_breathing_on_the_synthetic_liver(motions):
    mesh = read(synthetic_mesh_path("liver"))
    rig = make_rig(motions["breathing"], np.asarray(mesh.points, dtype=np.float64))
    params = rig.motion.validate(None)
    shift = rig.mesh_at(rig.motion.period(params) / 2, params) - rig.points
    size = np.ptp(rig.points, axis=0).max()
    assert 195 < size < 215  # a liver-sized organ: the controls move 15 mm
    assert -shift[:, 2].mean() > 8.0  # the surface follows caudally by more than half of it
    assert shift[:, 1].mean() < 0  # and a little anteriorly (-y in LPS)


@pytest.mark.parametrize("name", REAL)
@pytest.mark.parametrize("motion", ("heartbeat", "stomach", "breathing"))
def test_every_suggesting_motion_moves_the_real_meshes(motions, name, motion):
    points = np.asarray(pv.read(str(SHARED / name)).points, dtype=np.float64)
    rig = make_rig(motions[motion], points)
    assert 12 <= (~rig.is_hull).sum() <= 60
    params = rig.motion.validate(None)
    period = rig.motion.period(params)
    size = np.ptp(points, axis=0).max()
    peak = max(
        np.linalg.norm(rig.mesh_at(p * period, params) - points, axis=1).max()
        for p in np.linspace(0, 1, 8, endpoint=False)
    )
    assert peak > 0.03 * size
    assert (
        np.abs(rig.controls_at(0.3 * period, params) - rig.controls_at(1.3 * period, params)).max()
        < 1e-9
    )
