from __future__ import annotations

import numpy as np
import pytest

from medideform.core import hull_points, outside_hull_mask


def test_eight_corners_enclose_the_points_with_the_margin():
    rng = np.random.default_rng(0)
    p = rng.uniform([0, 0, 0], [10, 20, 40], size=(500, 3))
    h = hull_points(p, margin=0.2)
    assert h.shape == (8, 3)
    lo, hi = p.min(0), p.max(0)
    np.testing.assert_allclose(h.min(0), lo - 0.2 * (hi - lo))
    np.testing.assert_allclose(h.max(0), hi + 0.2 * (hi - lo))
    assert len({tuple(c) for c in h}) == 8
    assert not outside_hull_mask(p, h).any()


def test_a_flat_mesh_still_gets_a_box_with_volume():
    p = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0.0]])
    h = hull_points(p)
    assert np.ptp(h[:, 2]) > 0.1
    assert not outside_hull_mask(p, h).any()


def test_bad_arguments():
    with pytest.raises(ValueError):
        hull_points(np.zeros((0, 3)))
    with pytest.raises(ValueError):
        hull_points(np.zeros((4, 3)), margin=0)


@pytest.mark.parametrize("n", [1, 255, 256, 257, 3000])
def test_solver_containment_and_order_match_numpy(n):
    """The solve's containment test (blocks of points against every facet) flags exactly the
    points numpy's plane test flags, whatever the count, and orders points by Morton cell."""
    from medideform.core import _kernels
    from medideform.core.hull import hull_facets

    rng = np.random.default_rng(n)
    v = rng.normal(size=(20, 3)) * 10.0
    facets = hull_facets(v)
    p = rng.normal(size=(n, 3)) * 8.0  # some inside the hull, some outside
    p[: min(n, 20)] = v[: min(n, 20)]  # on the hull's corners or inside: the boundary case
    tol = 1e-9
    outside, order = _kernels.prepare(p, facets, tol)
    ref = (p @ facets[:, :3].T + facets[:, 3]).max(axis=1) >= -tol
    np.testing.assert_array_equal(outside, ref)
    assert 0 < ref.sum() < n or n < 257  # the big cases hold both kinds
    np.testing.assert_array_equal(np.sort(order), np.arange(n))
    lo = p.min(axis=0)
    hi = (p - lo).max()
    scale = (2**_kernels._MORTON_BITS - 1) / hi if hi > 0 else 0.0
    cell = ((p - lo) * scale).astype(np.int64)
    code = sum(
        sum(((cell[:, a] >> b) & 1) << (3 * b + a) for b in range(_kernels._MORTON_BITS))
        for a in range(3)
    )
    assert np.all(np.diff(code[order]) >= 0)
