"""S- and T-Celestial weights: the properties every row must have, checked on real meshes."""

from __future__ import annotations

import os

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from medideform.core import (
    CancelledError,
    ConvergenceError,
    OutsideHullError,
    celestial,
    deform,
    hull_points,
    s_celestial_weights,
    t_celestial_weights,
)

SCHEMES = [s_celestial_weights, t_celestial_weights]


def read_vertices(path) -> np.ndarray:
    """Vertices by VTK's own readers, independent of medideform.io."""
    import vtk
    from vtk.util.numpy_support import vtk_to_numpy

    reader = vtk.vtkPLYReader() if str(path).endswith(".ply") else vtk.vtkPolyDataReader()
    reader.SetFileName(str(path))
    reader.Update()
    return vtk_to_numpy(reader.GetOutput().GetPoints().GetData()).astype(np.float64)


def controls_around(points: np.ndarray, rng: np.random.Generator, n_free: int = 22) -> np.ndarray:
    """8 hull points plus free controls: some in the bounding box, some just off the surface."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    diag = np.linalg.norm(hi - lo)
    near = points[rng.choice(len(points), n_free // 2, replace=False)]
    near = near + rng.normal(size=near.shape) * 0.05 * diag
    box = rng.uniform(lo, hi, size=(n_free - n_free // 2, 3))
    return np.vstack([hull_points(points), near, box])


def assert_valid_rows(w: np.ndarray, points: np.ndarray, controls: np.ndarray) -> None:
    diag = np.linalg.norm(points.max(axis=0) - points.min(axis=0))
    assert w.shape == (len(points), len(controls))
    assert np.isfinite(w).all()
    assert w.min() >= 0.0
    assert np.abs(w.sum(axis=1) - 1.0).max() <= 1e-12
    assert np.abs(w @ controls - points).max() <= 1e-10 * diag


@pytest.mark.parametrize(
    "mesh", ["colon_GCA_100k.vtk", "left_atrium_ls-prior.ply", "liver_sofa.vtk"]
)
@pytest.mark.parametrize("scheme", SCHEMES, ids=["S", "T"])
def test_every_vertex_of_the_real_meshes(shared_meshes, mesh, scheme):
    points = read_vertices(shared_meshes / mesh)
    controls = controls_around(points, np.random.default_rng(3))
    assert_valid_rows(scheme(points, controls), points, controls)


def random_tetra(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    while True:
        v = rng.normal(size=(4, 3)) * rng.uniform(0.1, 100)
        vol = abs(np.linalg.det(v[1:] - v[0])) / 6
        edge = max(np.linalg.norm(v[i] - v[j]) for i in range(4) for j in range(i))
        if vol > 0.02 * edge**3:  # a sixth of the regular one: thin, not degenerate
            return v + rng.normal(size=3) * 50


@settings(max_examples=int(os.environ.get("MEDIDEFORM_HYPOTHESIS_EXAMPLES", 60)), deadline=None)
@given(seed=st.integers(0, 2**32 - 1), lowest=st.sampled_from([0.05, 1e-2, 1e-4, 1e-5]))
def test_four_controls_give_the_barycentric_coordinates(seed, lowest):
    """With a tetrahedron any valid coordinates are the barycentric ones, even near a face
    (down to barycentric 1e-5 on random tetrahedra; the regular one is checked
    to 1e-6 in test_near_the_hull_it_converges_or_says_so)."""
    v = random_tetra(seed)
    rng = np.random.default_rng(seed)
    b = rng.dirichlet([1, 1, 1], size=50) * (1 - 10 * lowest)
    b = np.hstack([rng.uniform(lowest, 10 * lowest, size=(50, 1)), b])
    b /= b.sum(axis=1, keepdims=True)
    p = b @ v
    for scheme in SCHEMES:
        np.testing.assert_allclose(scheme(p, v), b, atol=1e-9, rtol=0)


@pytest.mark.parametrize("scheme", SCHEMES, ids=["S", "T"])
def test_invariant_under_rotation_scale_translation(scheme):
    rng = np.random.default_rng(5)
    p = rng.normal(size=(400, 3))
    v = np.vstack([hull_points(p), rng.normal(size=(10, 3))])
    w = scheme(p, v)
    rot = Rotation.random(random_state=11).as_matrix()
    shift = np.array([120.0, -40.0, 7.5])
    for scale in (1e-3, 2.5, 1e4):
        w2 = scheme(p @ rot.T * scale + shift, v @ rot.T * scale + shift)
        np.testing.assert_allclose(w2, w, atol=1e-9, rtol=0)


@pytest.mark.parametrize("scheme", SCHEMES, ids=["S", "T"])
def test_a_point_on_a_control_gets_its_unit_row(scheme):
    rng = np.random.default_rng(2)
    p = rng.normal(size=(50, 3))
    v = np.vstack([hull_points(p), rng.normal(size=(5, 3)) * 0.5])
    p[[3, 17]] = v[[9, 4]]
    w = scheme(p, v)
    np.testing.assert_array_equal(w[3], np.eye(len(v))[9])
    np.testing.assert_array_equal(w[17], np.eye(len(v))[4])
    assert_valid_rows(w, p, v)


@pytest.mark.parametrize("scheme", SCHEMES, ids=["S", "T"])
def test_points_outside_or_on_the_hull_are_named(scheme):
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]])
    p = np.array([[0.1, 0.1, 0.1], [2.0, 0, 0], [0.2, 0.2, 0.2], [0.3, 0.3, 0.0], [-1, -1, -1]])
    with pytest.raises(OutsideHullError) as info:
        scheme(p, v)
    err = info.value
    assert isinstance(err, ValueError)
    np.testing.assert_array_equal(err.indices, [1, 3, 4])
    assert "3 of 5 points" in str(err) and "1, 3, 4" in str(err)
    assert "\n" not in str(err)


def test_near_the_hull_it_converges_or_says_so():
    """Closer to a face than the solver can resolve: an error naming the points, never a bad row."""
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]])
    rng = np.random.default_rng(0)
    for eps in (1e-6, 1e-8, 1e-10):
        b = rng.dirichlet([1, 1, 1], size=500) * (1 - eps)
        b = np.hstack([b, np.full((500, 1), eps)])
        p = b @ v
        try:
            w = s_celestial_weights(p, v)
        except ConvergenceError as exc:
            assert len(exc.indices) > 0 and exc.indices.max() < 500
            assert f"{len(exc.indices)} of 500 points" in str(exc)
            assert eps < 1e-6, "must converge at barycentric 1e-6 from the boundary"
        else:
            np.testing.assert_allclose(w, b, atol=1e-9, rtol=0)


def test_warm_and_cold_start_agree_and_warm_needs_fewer_iterations():
    rng = np.random.default_rng(9)
    p = rng.normal(size=(20000, 3))
    p /= np.linalg.norm(p, axis=1)[:, None]
    v = np.vstack([hull_points(p), rng.uniform(-0.9, 0.9, size=(22, 3))])
    warm = s_celestial_weights(p, v)
    warm_iters = celestial.last_stats["mean_iter"]
    cold = s_celestial_weights(p, v, warm_start=False)
    cold_iters = celestial.last_stats["mean_iter"]
    np.testing.assert_allclose(warm, cold, atol=1e-10, rtol=0)
    assert warm_iters < 0.75 * cold_iters


def test_s_and_t_are_close_but_not_equal():
    """Paper Figure 2: the two schemes give very similar, not identical, coordinates."""
    rng = np.random.default_rng(4)
    p = rng.normal(size=(3000, 3))
    v = np.vstack([hull_points(p), rng.normal(size=(12, 3))])
    ws, wt = s_celestial_weights(p, v), t_celestial_weights(p, v)
    assert np.corrcoef(ws.ravel(), wt.ravel())[0, 1] > 0.99
    assert 1e-4 < np.abs(ws - wt).max() < 0.1


def test_t_celestial_bias_widens_a_handles_influence():
    rng = np.random.default_rng(6)
    p = rng.normal(size=(2000, 3))
    v = np.vstack([hull_points(p), rng.normal(size=(6, 3)) * 0.6])
    base = t_celestial_weights(p, v)
    s = np.zeros(len(v))
    s[10] = 2.0
    biased = t_celestial_weights(p, v, s=s)
    assert_valid_rows(biased, p, v)
    assert biased[:, 10].mean() > 1.5 * base[:, 10].mean()
    with pytest.raises(ValueError, match=">= 0"):
        t_celestial_weights(p, v, s=-s)
    with pytest.raises(ValueError, match="one per control"):
        t_celestial_weights(p, v, s=np.ones(3))


@pytest.mark.parametrize("scheme", SCHEMES, ids=["S", "T"])
def test_progress_is_reported_in_chunks_and_can_cancel(scheme):
    rng = np.random.default_rng(8)
    p = rng.normal(size=(1000, 3))
    v = np.vstack([hull_points(p), rng.normal(size=(4, 3))])
    calls = []
    scheme(p, v, progress=lambda d, t: calls.append((d, t)), chunk_size=300)
    assert calls == [(300, 1000), (600, 1000), (900, 1000), (1000, 1000)]
    seen = []

    def stop_after_first(done, total):
        seen.append(done)
        return False

    with pytest.raises(CancelledError):
        scheme(p, v, progress=stop_after_first, chunk_size=300)
    assert seen == [300]


def test_float32_storage_halves_memory_and_stays_close():
    rng = np.random.default_rng(1)
    p = rng.normal(size=(5000, 3))
    v = np.vstack([hull_points(p), rng.normal(size=(10, 3))])
    w64 = s_celestial_weights(p, v)
    w32 = s_celestial_weights(p, v, dtype=np.float32)
    assert w32.dtype == np.float32 and w32.nbytes * 2 == w64.nbytes
    np.testing.assert_allclose(w32, w64, atol=1e-6, rtol=0)


def test_bad_inputs_are_rejected_with_a_reason():
    p = np.zeros((3, 3))
    with pytest.raises(ValueError, match="n >= 4"):
        s_celestial_weights(p, np.eye(3))
    with pytest.raises(ValueError, match="finite"):
        s_celestial_weights(np.full((2, 3), np.nan), np.vstack([np.eye(3), [[0, 0, 0]]]))
    with pytest.raises(ValueError, match="flat"):
        s_celestial_weights(p, np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0.0]]))
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        s_celestial_weights(np.zeros((3, 2)), np.vstack([np.eye(3), [[0, 0, 0]]]))


def test_deform_is_the_matrix_product():
    rng = np.random.default_rng(0)
    w = rng.random((1000, 30))
    v = rng.normal(size=(30, 3))
    np.testing.assert_array_equal(deform(w, v), w @ v)
    with pytest.raises(ValueError, match="do not match"):
        deform(w, v[:5])
