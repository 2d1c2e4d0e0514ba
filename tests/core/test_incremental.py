"""Incremental S-Celestial updates: a solve that starts from the previous one's per-point state
after one control is moved, added or removed, and equals a cold solve."""

from __future__ import annotations

import numpy as np
import pytest
from test_celestial import assert_valid_rows, controls_around, read_vertices

from medideform.core import celestial, s_celestial_weights
from medideform.core.celestial import SolverState

EQUAL = 1e-10


@pytest.fixture(scope="module")
def solved(shared_meshes):
    points = read_vertices(shared_meshes / "left_atrium_ls-prior.ply")
    controls = controls_around(points, np.random.default_rng(11))
    w, state = s_celestial_weights(points, controls, return_state=True)
    return points, controls, w, state


def incremental_then_cold(points, new_controls, state):
    w_inc, new_state = s_celestial_weights(points, new_controls, start=state, return_state=True)
    used = celestial.last_stats["incremental"]
    w_cold = s_celestial_weights(points, new_controls)
    assert celestial.last_stats["incremental"] == 0.0
    return w_inc, new_state, used, w_cold


def test_state_is_returned_with_the_weights(solved):
    points, controls, w, state = solved
    assert isinstance(state, SolverState)
    assert np.array_equal(state.controls, controls) and np.array_equal(state.points, points)
    assert state.y.shape == (len(points), 3) and np.isfinite(state.y).all()
    assert np.array_equal(w, s_celestial_weights(points, controls))


def test_moved_control_equals_a_cold_solve(solved):
    points, controls, _, state = solved
    moved = controls.copy()
    diag = np.linalg.norm(points.max(0) - points.min(0))
    moved[12] += np.array([0.03, -0.02, 0.01]) * diag
    w_inc, new_state, used, w_cold = incremental_then_cold(points, moved, state)
    assert used == 1.0
    assert_valid_rows(w_inc, points, moved)
    assert np.abs(w_inc - w_cold).max() <= EQUAL
    assert np.array_equal(new_state.controls, moved)


@pytest.mark.parametrize("where", [0, 9, "end"])
def test_added_control_equals_a_cold_solve(solved, where):
    points, controls, _, state = solved
    new = points.mean(axis=0) + np.array([1.0, 2.0, -1.5])
    at = len(controls) if where == "end" else where
    added = np.insert(controls, at, new, axis=0)
    w_inc, _, used, w_cold = incremental_then_cold(points, added, state)
    assert used == 1.0
    assert_valid_rows(w_inc, points, added)
    assert np.abs(w_inc - w_cold).max() <= EQUAL


def test_removed_control_equals_a_cold_solve(solved):
    points, controls, _, state = solved
    removed = np.delete(controls, 15, axis=0)  # a free control: the hull still holds the points
    w_inc, _, used, w_cold = incremental_then_cold(points, removed, state)
    assert used == 1.0
    assert_valid_rows(w_inc, points, removed)
    assert np.abs(w_inc - w_cold).max() <= EQUAL


def test_a_chain_of_edits_keeps_equal_to_cold(solved):
    points, controls, _, state = solved
    rng = np.random.default_rng(5)
    current = controls
    for _ in range(3):
        current = current.copy()
        current[20] += rng.normal(size=3) * 0.5
        w_inc, state, used, w_cold = incremental_then_cold(points, current, state)
        assert used == 1.0
        assert np.abs(w_inc - w_cold).max() <= EQUAL


def test_a_state_that_does_not_match_falls_back_to_a_cold_solve(solved):
    points, controls, _, state = solved
    two_moved = controls.copy()
    two_moved[10] += 0.5
    two_moved[11] -= 0.5
    two_added = np.vstack([controls, points.mean(axis=0), points.mean(axis=0) + 1.0])
    replaced = np.vstack([controls[:-1], points.mean(axis=0)])  # one removed and one added
    for new in (two_moved, two_added, replaced[::-1]):
        w_inc, _, used, w_cold = incremental_then_cold(points, new, state)
        assert used == 0.0
        assert np.array_equal(w_inc, w_cold)
    # Other points: the state belongs to the points it was solved for.
    w_inc = s_celestial_weights(points[:-1], controls, start=state)
    assert celestial.last_stats["incremental"] == 0.0
    assert np.array_equal(w_inc, s_celestial_weights(points[:-1], controls))
    with pytest.raises(TypeError, match="return_state=True"):
        s_celestial_weights(points, controls, start=np.zeros((len(points), 3)))


def test_a_point_that_was_on_a_control_restarts_cold(solved):
    points, controls, _, _ = solved
    on_vertex = np.vstack([controls, points[100]])
    w, state = s_celestial_weights(points, on_vertex, return_state=True)
    assert w[100, -1] == 1.0 and np.isnan(state.y[100]).all()
    moved = on_vertex.copy()
    moved[-1] = points.mean(axis=0)
    w_inc, _, used, w_cold = incremental_then_cold(points, moved, state)
    assert used == 1.0
    assert_valid_rows(w_inc, points, moved)
    assert np.abs(w_inc - w_cold).max() <= EQUAL


def test_the_state_keeps_each_point_with_its_own_solution(solved):
    # The state is kept in the solver's processing order; by point it must still give each
    # point the solution it has when solved on its own.
    points, controls, _, state = solved
    y = state.y
    for i in (0, 7, len(points) // 2, len(points) - 1):
        _, alone = s_celestial_weights(points[i : i + 1], controls, return_state=True)
        assert np.abs(alone.y[0] - y[i]).max() <= 1e-8


def test_a_mixed_chain_of_edits_keeps_equal_to_cold(solved):
    # Each incremental result seeds the next: add, move the added one, remove another.
    points, controls, _, state = solved
    added = np.vstack([controls, points.mean(axis=0) + np.array([0.5, -1.0, 2.0])])
    moved = added.copy()
    moved[-1] += np.array([1.5, 0.5, -0.5])
    removed = np.delete(moved, 14, axis=0)
    for new in (added, moved, removed):
        w_inc, state, used, w_cold = incremental_then_cold(points, new, state)
        assert used == 1.0
        assert_valid_rows(w_inc, points, new)
        assert np.abs(w_inc - w_cold).max() <= EQUAL


def test_a_damaged_state_falls_back_to_a_cold_solve(solved):
    points, controls, _, state = solved
    moved = controls.copy()
    moved[12] += 0.5
    damaged = SolverState(
        state.points, state.controls, state.order[:-1], state.y_seq, state.jac_seq
    )
    w_inc = s_celestial_weights(points, moved, start=damaged)
    assert celestial.last_stats["incremental"] == 0.0
    assert np.array_equal(w_inc, s_celestial_weights(points, moved))
