"""The compiled per-frame measures (normals, volume, displacement) against plain numpy."""

from __future__ import annotations

import numpy as np
import pytest
import pyvista as pv

from medideform.core.normals import NormalsMaker, vertex_normals
from medideform.metrics import VolumeMeter, displacement_stats


@pytest.fixture(scope="module")
def blob():
    """A closed, bumpy, off-centre surface and a few deformed frames of it."""
    sphere = pv.Icosphere(radius=20.0, nsub=4)
    p = np.asarray(sphere.points, dtype=np.float64)
    faces = sphere.faces.reshape(-1, 4)[:, 1:].astype(np.int64)
    rng = np.random.default_rng(7)
    rest = p * (1.0 + 0.1 * np.sin(3 * p[:, :1] / 20.0)) + [400.0, -250.0, 900.0]
    frames = [rest + rng.normal(scale=0.5, size=rest.shape) for _ in range(4)]
    return rest, faces, frames


def _numpy_volume(p, faces):
    a, b, c = (p[faces[:, k]] for k in range(3))
    return abs(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def _numpy_normals(p, faces):
    a, b, c = (p[faces[:, k]] for k in range(3))
    fn = np.cross(b - a, c - a)
    acc = np.zeros_like(p)
    for k in range(3):
        np.add.at(acc, faces[:, k], fn)
    return acc / np.linalg.norm(acc, axis=1, keepdims=True)


def test_volume_matches_the_divergence_theorem_in_numpy(blob):
    rest, faces, frames = blob
    meter = VolumeMeter(faces, len(rest))
    for p in [rest, *frames]:
        assert meter.volume_mm3(p) == pytest.approx(_numpy_volume(p - p.mean(0), faces), rel=1e-12)
    np.testing.assert_allclose(
        meter.volumes_mm3(np.stack(frames)),
        [meter.volume_mm3(p) for p in frames],
        rtol=1e-13,
        atol=0,
    )


def test_displacement_stats_match_numpy(blob):
    rest, _, frames = blob
    for p in frames:
        d = np.linalg.norm(p - rest, axis=1)
        mx, mean = displacement_stats(p, rest)
        assert mx == pytest.approx(d.max(), rel=1e-14)
        assert mean == pytest.approx(d.mean(), rel=1e-12)
    with pytest.raises(ValueError):
        displacement_stats(frames[0], rest[:-1])


def test_normals_match_area_weighted_numpy_and_reuse_no_state(blob):
    rest, faces, frames = blob
    maker = NormalsMaker(faces, len(rest))
    out = np.empty((len(rest), 3), dtype=np.float32)
    for p in frames:
        ref = _numpy_normals(p, faces)
        np.testing.assert_allclose(maker(p), ref, atol=2e-7)
        # Into a caller's buffer, the same values; a one-off call agrees too.
        assert maker(p, out=out) is out
        np.testing.assert_array_equal(out, maker(p))
        np.testing.assert_array_equal(vertex_normals(p, faces), maker(p))
    with pytest.raises(ValueError):
        maker(rest[:-1])


def test_kernels_preloaded_during_a_read_load_once(tmp_path) -> None:
    """Session.read starts the kernels on a thread while the sandboxed reader runs; the
    VolumeMeter that installs the mesh waits for it instead of loading them a second time."""
    import subprocess
    import sys

    mesh = tmp_path / "ball.vtp"
    pv.Icosphere(radius=20.0, nsub=3).save(str(mesh))
    code = (
        "import numpy as np\n"
        "from medideform.session import Session\n"
        "from medideform.core import _mesh_kernels as K\n"
        "s = Session(cache_dir=False)\n"
        f"s.open_mesh({str(mesh)!r})\n"
        "print(K._compile_all.cache_info().misses, s.parts.mesh.rest_volume_mm3)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=300, check=True
    ).stdout.split()
    sphere = pv.Icosphere(radius=20.0, nsub=3)
    p = np.asarray(sphere.points, dtype=np.float64)
    faces = sphere.faces.reshape(-1, 4)[:, 1:].astype(np.int64)
    assert out[0] == "1"  # loaded once, by whichever thread came first
    assert float(out[1]) == pytest.approx(_numpy_volume(p, faces), rel=1e-6)
