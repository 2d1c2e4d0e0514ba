"""The animation engine on every installed motion: rest at frame 0, seamless loop, fixed hull,
per-frame metrics, the heartbeat's ejection fraction, keyframes from poses."""

from __future__ import annotations

import numpy as np
import pytest

from medideform.animation import Timings, run_animation
from medideform.errors import Cancelled, MotionError

BUILTINS = ("breathing", "heartbeat", "keyframes", "stomach")


@pytest.fixture
def animated(session):
    def make(name: str, **params):
        session.set_motion(name, params)
        session.use_suggested_controls()
        session.compute_weights()
        return session

    return make


def test_builtin_motions_are_listed(session):
    assert set(BUILTINS) <= set(session.motion_names())


#: Motions whose cycle starts at rest (end-diastole, end-expiration). A peristaltic wave train
#: always has a crest somewhere, so the stomach's frame 0 is not the rest pose.
STARTS_AT_REST = {"heartbeat": True, "breathing": True, "stomach": False}


@pytest.mark.parametrize("name", ["heartbeat", "stomach", "breathing"])
def test_rest_at_zero_loop_and_fixed_hull(animated, name):
    s = animated(name)
    assert s.controls.points.shape[0] > 8  # the motion suggested free controls
    period = s.period
    hull = s.is_hull
    rest_c = s.controls.points
    if STARTS_AT_REST[name]:
        np.testing.assert_allclose(s.deformed_points(t=0.0), s.rest_points, atol=1e-9)
    np.testing.assert_allclose(s.deformed_points(t=period), s.deformed_points(t=0.0), atol=1e-9)
    np.testing.assert_allclose(
        s.deformed_points(t=1.3 * period), s.deformed_points(t=0.3 * period), atol=1e-9
    )
    moved = 0.0
    for t in np.linspace(0, period, 9):
        c = s.controls_at(t)
        np.testing.assert_array_equal(c[hull], rest_c[hull])
        moved = max(moved, float(np.abs(s.deformed_points(t=t) - s.rest_points).max()))
    assert moved > 0.01 * float(np.ptp(s.rest_points, axis=0).max())  # it really moves


def test_engine_rows_and_timings(animated):
    s = animated("heartbeat")
    times = s.frame_times(frames=10)
    tm = Timings()
    result = run_animation(s, times, timings=tm)
    assert result.frames == 10 and len(result.rows) == 10
    assert result.rows[0]["max_displacement_mm"] < 1e-9
    assert result.rows[0]["volume_change_pct"] == pytest.approx(0.0, abs=1e-9)
    assert min(r["volume_change_pct"] for r in result.rows) < -5.0  # systole empties it
    assert tm["deformation"] > 0 and tm["metrics"] > 0


def test_heartbeat_ejection_fraction_is_measured_on_the_mesh(animated):
    s = animated("heartbeat", ejection_fraction=0.6)
    produced, requested = s.ejection_fraction()
    assert requested == pytest.approx(0.6)
    vols = [
        s.metrics(s.deformed_points(t=t))["volume_ml"]
        for t in np.linspace(0, s.period, 400, endpoint=False)
    ]
    expected = (max(vols) - min(vols)) / max(vols)
    assert produced == pytest.approx(expected, rel=0.02)
    assert 0.05 < produced < 0.9
    weaker, _ = animated("heartbeat", ejection_fraction=0.3).ejection_fraction()
    assert weaker < produced  # asking for less ejects less


def test_non_heartbeat_has_no_ejection_fraction(animated):
    assert animated("breathing").ejection_fraction() == (None, None)


def test_progress_false_cancels(animated):
    s = animated("stomach")
    with pytest.raises(Cancelled):
        run_animation(s, s.frame_times(frames=5), progress=lambda d, t: d < 2)


def test_bad_motion_and_parameters_are_one_line_errors(session):
    with pytest.raises(MotionError, match="heartbeat") as info:
        session.set_motion("nope")
    assert "\n" not in str(info.value)
    session.set_motion("heartbeat")
    with pytest.raises(MotionError, match="allowed"):
        session.set_motion_param("rate", 1000)
    with pytest.raises(MotionError, match="allowed"):
        session.set_motion_param("nope", 1)
    assert session.motion_params["rate"] == pytest.approx(72.0)


def test_parameter_edits_undo_and_coalesce(session):
    session.set_motion("heartbeat")
    for rate in (80, 90, 100):  # a slider: one undo step
        session.set_motion_param("rate", rate)
    assert session.motion_params["rate"] == 100
    session.undo()
    assert session.motion_params["rate"] == pytest.approx(72.0)
    session.undo()
    assert session.motion is None


def test_keyframes_from_hand_poses(session, inside_point):
    i = session.add_control(inside_point(session))
    session.compute_weights()
    rest = session.controls.points
    session.add_keyframe(0.0)
    session.set_pose([i], [rest[i] + [0.0, 0.0, 4.0]])
    np.testing.assert_allclose(
        session.deformed_points()[:, 2].max(), session.rest_points[:, 2].max(), atol=4.0
    )
    session.add_keyframe(0.5)
    assert session.motion.name == "keyframes"
    assert [k["t"] for k in session.motion_params["keyframes"]] == [0.0, 0.5]
    assert session.weights_ready  # poses and keyframes do not touch the rest controls
    c = session.controls_at(0.5)
    np.testing.assert_allclose(c[i], rest[i] + [0, 0, 4.0], atol=1e-9)
    np.testing.assert_allclose(session.controls_at(0.0), rest, atol=1e-9)
    session.undo()
    assert len(session.motion_params["keyframes"]) == 1
