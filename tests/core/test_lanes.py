"""The lanes kernel (SIMD across points, the default warm-started S solve) against the scalar
reference path (``warm_start=False``: every point alone, from the linearized start)."""

from __future__ import annotations

import numpy as np
import pytest
from test_celestial import assert_valid_rows

from medideform.core import _lanes, celestial, hull_points, s_celestial_weights

EQUAL = 1e-11


def ball_with_controls(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    p = rng.normal(size=(n, 3))
    p *= (rng.uniform(0, 1, size=(n, 1)) ** (1 / 3)) / np.linalg.norm(p, axis=1)[:, None]
    v = np.vstack([hull_points(p), rng.uniform(-0.8, 0.8, size=(22, 3))])
    return p, v


@pytest.mark.parametrize("n", [2, 5, _lanes.LANES, 3 * _lanes.LANES + 7, 5003])
def test_lanes_equal_the_scalar_path_for_any_count(n):
    """Counts below, at and not dividing the lanes' block: idle lanes change nothing."""
    p, v = ball_with_controls(n, seed=n)
    w = s_celestial_weights(p, v)
    ref = s_celestial_weights(p, v, warm_start=False)
    assert_valid_rows(w, p, v)
    assert np.abs(w - ref).max() <= EQUAL


def test_chunks_and_float32_give_the_same_rows():
    p, v = ball_with_controls(3001, seed=4)
    w = s_celestial_weights(p, v)
    # Chunks cut the lanes' warm-started runs elsewhere: the same rows to the tolerance.
    assert np.abs(s_celestial_weights(p, v, chunk_size=777) - w).max() <= EQUAL
    w32 = s_celestial_weights(p, v, dtype=np.float32)
    assert w32.dtype == np.float32
    assert np.array_equal(w32, w.astype(np.float32))


def test_points_on_controls_inside_a_lane_block():
    """Unit rows for points on a control, while the other lanes of their group solve on."""
    p, v = ball_with_controls(700, seed=8)
    p[[0, 33, 34, 699]] = v[[9, 12, 12, 29]]
    w = s_celestial_weights(p, v)
    for k, i in ((0, 9), (33, 12), (34, 12), (699, 29)):
        assert np.array_equal(w[k], np.eye(len(v))[i])
    assert_valid_rows(w, p, v)
    others = np.setdiff1d(np.arange(len(p)), [0, 33, 34, 699])
    ref = s_celestial_weights(p[others], v, warm_start=False)
    assert np.abs(w[others] - ref).max() <= EQUAL


def test_points_near_the_hull_fall_back_and_stay_exact():
    """Points 1e-6 from a face of a tetrahedron, mixed with easy ones: the hard lanes leave
    the lock-step for the robust scalar path and still give the barycentric coordinates."""
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]])
    rng = np.random.default_rng(1)
    b = rng.dirichlet([1, 1, 1, 1], size=600)
    near = rng.dirichlet([1, 1, 1], size=200) * (1 - 1e-6)
    b[::3] = np.hstack([near, np.full((200, 1), 1e-6)])
    w = s_celestial_weights(b @ v, v)
    np.testing.assert_allclose(w, b, atol=1e-9, rtol=0)
    assert celestial.last_stats["max_iter"] > 8  # some lanes did need the scalar path


def test_the_state_from_lanes_feeds_an_incremental_solve():
    p, v = ball_with_controls(4000, seed=6)
    w, state = s_celestial_weights(p, v, return_state=True)
    assert np.isfinite(state.y).all()
    assert np.isfinite(state.jac_seq).mean() > 0.99  # dy/dp left for nearly every point
    moved = v.copy()
    moved[12] += [0.05, -0.03, 0.02]
    w_inc = s_celestial_weights(p, moved, start=state)
    assert celestial.last_stats["incremental"] == 1.0
    assert np.abs(w_inc - s_celestial_weights(p, moved, warm_start=False)).max() <= 1e-10
