"""The cleaning steps' fast paths against the plain numpy they replaced (same results)."""

from __future__ import annotations

import numpy as np

from medideform.core import topology
from medideform.io import _mesh_clean as clean


def _partition(labels: np.ndarray) -> set[tuple[int, ...]]:
    """The groups of indices sharing a label, whatever the labels' values."""
    order = np.argsort(labels, kind="stable")
    cuts = np.flatnonzero(np.diff(labels[order])) + 1
    return {tuple(g) for g in np.split(order, cuts)}


def test_used_vertices_is_the_sorted_set_of_referenced_indices() -> None:
    rng = np.random.default_rng(0)
    tris = rng.integers(0, 5_000, size=(3_000, 3))
    np.testing.assert_array_equal(clean.used_vertices(tris, 6_000), np.unique(tris))
    assert clean.used_vertices(tris[:0], 10).size == 0


def test_exact_clusters_group_equal_rows_as_numpy_unique_does() -> None:
    rng = np.random.default_rng(1)
    base = rng.normal(size=(400, 3)).round(1)  # rounding makes many rows equal
    pts = np.vstack([base, base[rng.integers(0, 400, 300)]])
    uniq, label = clean.exact_clusters(pts)
    ref_uniq, ref_label = np.unique(pts, axis=0, return_inverse=True)
    assert len(uniq) == len(ref_uniq)
    assert _partition(label) == _partition(ref_label.ravel())
    np.testing.assert_array_equal(uniq[label], pts)  # each row's label names its own value


def test_exact_clusters_take_minus_zero_for_zero() -> None:
    pts = np.array([[0.0, 1.0, -0.0], [-0.0, 1.0, 0.0], [0.0, 2.0, 0.0]])
    _, label = clean.exact_clusters(pts)
    assert label[0] == label[1] != label[2]


def test_duplicate_faces_found_by_one_key_as_by_rows() -> None:
    rng = np.random.default_rng(2)
    pts = rng.normal(size=(300, 3))
    tris = np.array([rng.choice(300, 3, replace=False) for _ in range(500)])
    # Duplicates in other windings and orders, mixed in.
    dup = tris[rng.integers(0, 500, 120)][:, [1, 2, 0]]
    both = np.vstack([tris, dup, tris[:30, [2, 1, 0]]])
    rng.shuffle(both)
    kept, n_degenerate, n_duplicate = clean.drop_bad_faces(pts, both, 10.0)
    key = np.sort(both, axis=1)
    _, first = np.unique(key, axis=0, return_index=True)
    np.testing.assert_array_equal(kept, both[np.sort(first)])
    assert n_degenerate == 0 and n_duplicate == len(both) - len(first)


def test_components_counted_from_a_mask_as_from_unique() -> None:
    rng = np.random.default_rng(3)
    a = rng.integers(0, 50, size=(60, 3))
    b = rng.integers(100, 140, size=(40, 3))  # vertices 50-99 and 140- are unused
    faces = np.vstack([a, b])
    labels = topology.vertex_components(200, faces)
    expected = len(np.unique(labels[np.unique(faces)]))
    assert topology.count_components(200, faces) == expected
