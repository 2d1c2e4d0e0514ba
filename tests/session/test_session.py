"""The Session: controls editing with undo/redo, drags, weights (cache, stale keys), files."""

from __future__ import annotations

import numpy as np
import pytest

from medideform.core import OutsideHullError, t_celestial_weights
from medideform.errors import Cancelled, ExportError, MedideformError
from medideform.session import Session


def test_open_mesh_wraps_in_eight_hull_points(session, ball_path):
    cp = session.controls
    assert cp.points.shape == (8, 3) and cp.is_hull.all()
    assert cp.labels == [f"H{k}" for k in range(1, 9)]
    lo, hi = session.rest_points.min(0), session.rest_points.max(0)
    assert np.all(cp.points.min(0) < lo) and np.all(cp.points.max(0) > hi)
    assert not session.can_undo and not session.can_redo
    assert session.mesh_path == ball_path.resolve()
    assert session.is_closed
    with pytest.raises(ValueError):
        session.rest_points[0, 0] = 1.0  # read-only view


def test_edits_undo_and_redo_in_order(session, events, inside_point):
    p = inside_point(session)
    i = session.add_control(p)
    assert i == 8 and session.controls.labels[8] == "P1"
    session.move_control(i, p + 1.0)
    session.rename_control(i, "apex")
    j = session.add_control(p - 1.0)
    session.remove_control(j)
    assert session.controls.labels == [f"H{k}" for k in range(1, 9)] + ["apex"]

    assert session.undo()  # remove undone
    assert len(session.controls.labels) == 10
    assert session.undo()  # second add undone
    assert session.undo()  # rename undone
    assert session.controls.labels[8] == "P1"
    assert session.undo()  # move undone
    np.testing.assert_array_equal(session.controls.points[8], p)
    assert session.undo()  # add undone
    assert len(session.controls.labels) == 8
    assert not session.undo() and not session.can_undo

    assert session.redo() and session.redo()
    np.testing.assert_array_equal(session.controls.points[8], p + 1.0)
    # A new edit drops the redo branch.
    session.add_control(p)
    assert not session.can_redo
    reasons = [pl["reason"] for n, pl in events if n == "controls"]
    assert reasons[:5] == ["add", "move", "set", "add", "remove"]
    assert "undo" in reasons and "redo" in reasons
    hist = [pl for n, pl in events if n == "history"]
    assert hist[-1] == {"can_undo": True, "can_redo": False}


def test_hull_points_cannot_be_removed(session):
    with pytest.raises(MedideformError, match="hull points"):
        session.remove_control(0)
    with pytest.raises(MedideformError):
        session.move_control(99, (0, 0, 0))


def test_drag_collapses_to_one_undo_step(session, inside_point):
    i = session.add_control(inside_point(session))
    before = session.controls.points.copy()
    session.begin_drag()
    for k in range(6):
        session.move_control(i, before[i] + 0.5 * k)
    assert not session.can_undo  # no undo in the middle of a drag
    session.end_drag(commit=True)
    np.testing.assert_array_equal(session.controls.points[i], before[i] + 2.5)
    assert session.undo()
    np.testing.assert_array_equal(session.controls.points, before)
    assert session.undo()  # the add
    assert not session.can_undo


def test_cancelled_drag_restores_and_records_nothing(session, events, inside_point):
    i = session.add_control(inside_point(session))
    before = session.controls.points.copy()
    session.begin_drag()
    session.move_control(i, before[i] + 3.0)
    session.move_control(0, before[0] - 3.0)
    session.end_drag(commit=False)  # Esc
    np.testing.assert_array_equal(session.controls.points, before)
    assert session.undo()  # only the add is left to undo
    assert len(session.controls.labels) == 8
    assert not session.can_undo


def test_weights_are_exact_and_go_stale(session, events, inside_point):
    i = session.add_control(inside_point(session))
    assert not session.weights_ready and session.weights is None
    w = session.compute_weights()
    assert session.weights_ready
    assert w.shape == (len(session.rest_points), 9)
    assert w.min() >= 0 and np.abs(w.sum(1) - 1).max() < 1e-12
    np.testing.assert_allclose(session.deformed_points(), session.rest_points, atol=1e-9)
    states = [pl["state"] for n, pl in events if n == "weights"]
    assert states[-1] == "ready"
    session.move_control(i, inside_point(session, (0.1, 0.1, 0.1)))
    assert not session.weights_ready
    assert [pl["state"] for n, pl in events if n == "weights"][-1] == "stale"
    with pytest.raises(MedideformError, match="weights"):
        session.deformed_points()
    # Undo brings back the same controls, hence the same key: the weights are valid again.
    session.undo()
    assert session.weights_ready


def test_a_stale_worker_result_is_rejected(session, inside_point):
    i = session.add_control(inside_point(session))
    job = session.weights_job()
    session.move_control(i, inside_point(session, (-0.2, 0.2, 0.0)))
    w = job.run()
    assert not session.install_weights(job.key, w)
    assert not session.weights_ready
    job2 = session.weights_job()
    assert session.install_weights(job2.key, job2.run())
    assert session.weights_ready


def test_weights_come_from_the_cache(tmp_path, ball_path, inside_point):
    cache = tmp_path / "wcache"
    first = Session(cache_dir=cache)
    assert first.cache_dir == cache and Session(cache_dir=False).cache_dir is None
    first.open_mesh(ball_path)
    first.add_control(inside_point(first))
    w_s = first.compute_weights()
    assert list(cache.glob("*.npy"))
    # The same weights stored as float32 under the key: a second session with the same mesh
    # and controls returns exactly those rounded values, which proves it read the cache.
    job = first.weights_job()
    w32 = w_s.astype(np.float32)
    assert np.abs(w32.astype(np.float64) - w_s).max() > 0
    job.cache.put(job.mesh_key, job.controls, w32, scheme="s")

    def reopened() -> np.ndarray:
        s = Session(cache_dir=cache)
        s.open_mesh(ball_path)
        s.add_control(inside_point(s))
        return s.compute_weights()

    np.testing.assert_array_equal(reopened(), w32.astype(np.float64))
    # Valid-looking weights of another scheme (T-Celestial: rows non-negative, summing to
    # one, reproducing the mesh) under the same key are caught by re-solving rows, and
    # recomputed (issue 9: a crafted matrix must not be used silently).
    w_t = t_celestial_weights(first.rest_points, first.controls.points)
    assert np.abs(w_t - w_s).max() > 1e-4
    job.cache.put(job.mesh_key, job.controls, w_t, scheme="s")
    np.testing.assert_allclose(reopened(), w_s, rtol=0, atol=1e-9)


def test_cancelled_weights_install_nothing(session, inside_point):
    session.add_control(inside_point(session))
    with pytest.raises(Cancelled):
        session.compute_weights(progress=lambda done, total: False)
    assert not session.weights_ready


def test_points_outside_the_hull_are_reported(session):
    centre = session.rest_points.mean(0)
    session.move_control(0, centre)  # a hull corner pulled into the organ
    with pytest.raises(OutsideHullError, match="outside"):
        session.check_inside()
    with pytest.raises(OutsideHullError):
        session.compute_weights()


def test_frame_times_start_at_rest_and_exclude_the_loop_end(session):
    t = session.frame_times(fps=10, cycles=2)
    assert t[0] == 0.0 and len(t) == 20
    assert t[-1] < 2 * session.period
    t12 = session.frame_times(frames=12)
    assert len(t12) == 12
    np.testing.assert_allclose(np.diff(t12), session.period / 12)
    with pytest.raises(MedideformError):
        session.frame_times(fps=0)


def test_metrics_at_rest(session):
    m = session.metrics(session.rest_points)
    assert m["volume_change_pct"] == pytest.approx(0.0, abs=1e-9)
    assert m["max_displacement_mm"] == 0.0
    r = 20.0
    assert m["volume_ml"] == pytest.approx(4 / 3 * np.pi * r**3 / 1000, rel=0.05)
    bigger = session.metrics(session.rest_points * 1.1)
    assert bigger["volume_change_pct"] == pytest.approx(33.1, rel=1e-6)


def test_export_never_over_the_input(session, ball_path, tmp_path):
    import pyvista as pv

    with pytest.raises(ExportError):
        session.export_mesh(ball_path)
    out = session.export_mesh(tmp_path / "rest.stl")
    back = pv.read(str(out))
    assert back.n_points == len(session.rest_points)


def test_controls_file_round_trip(session, tmp_path, inside_point):
    session.add_control(inside_point(session), label="apex")
    session.export_controls(tmp_path / "c.mrk.json")
    before = session.controls
    session.reset_controls()
    assert len(session.controls.labels) == 8
    session.import_controls(tmp_path / "c.mrk.json")
    after = session.controls
    assert after.labels == before.labels
    np.testing.assert_array_equal(after.points, before.points)
    np.testing.assert_array_equal(after.is_hull, before.is_hull)


def test_export_series_streams_every_frame(session, tmp_path, inside_point):
    import pyvista as pv

    session.set_motion("breathing")
    session.use_suggested_controls()
    with pytest.raises(MedideformError, match="weights"):
        session.export_series(tmp_path / "none", "vtp", [0.0, 1.0])
    session.compute_weights()
    times = session.frame_times(frames=5)
    files = session.export_series(tmp_path / "series", "stl", times)
    assert len(files) == 5
    mid = pv.read(str(files[2]))
    assert mid.n_points == len(session.rest_points)
    moved = np.abs(np.asarray(mid.points) - session.deformed_points(t=times[2])).max()
    assert moved < 1e-3  # STL stores float32
