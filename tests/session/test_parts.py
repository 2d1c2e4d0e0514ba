"""The session's parts on their own: the control-point value, history, weights store, motion,
the plugin hooks (EJECTION, record) and the signals each part emits."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from medideform.core.controls import ControlPoints
from medideform.core.motion import EjectionSpec, Motion, MotionContractError, Parameter
from medideform.errors import MedideformError, MotionError
from medideform.session import (
    MAX_CONTROLS,
    Session,
    SessionHistory,
    SessionMesh,
    Snapshot,
    WeightsStore,
)

HULL = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float) * 10


# ------------------------------------------------------------------ ControlPoints editing
def test_control_point_edits_return_new_values_and_leave_the_old():
    cp = ControlPoints.from_hull_and_free(HULL).frozen()
    added = cp.added([1.0, 2.0, 3.0])
    assert cp.n == 8 and added.n == 9 and added.labels[8] == "P1" and not added.is_hull[8]
    assert added.added([0.0, 0.0, 0.0]).labels[9] == "P2"
    moved = added.moved([8], [[4.0, 5.0, 6.0]])
    np.testing.assert_array_equal(moved.points[8], [4, 5, 6])
    np.testing.assert_array_equal(added.points[8], [1, 2, 3])
    assert moved.renamed(8, "  apex ").labels[8] == "apex"
    assert moved.removed(8) == cp
    with pytest.raises(ValueError):
        cp.points[0, 0] = 1.0  # a frozen value is read-only


def test_control_point_edits_refuse_in_one_line():
    cp = ControlPoints.from_hull_and_free(HULL)
    for edit, match in (
        (lambda: cp.removed(0), "move it instead"),
        (lambda: cp.renamed(0, "  "), "cannot be empty"),
        (lambda: cp.check_index(8), r"no control point 8: there are 8 \(0..7\)"),
        (lambda: cp.added([np.nan, 0, 0]), "three finite coordinates"),
        (lambda: cp.moved([0, 1], [[0, 0, 0]]), "one finite"),
        (lambda: ControlPoints(HULL[:3], is_hull=np.ones(3, bool)).labelled(), "at least 4"),
    ):
        with pytest.raises(MedideformError, match=match):
            edit()


def test_labelled_fills_only_empty_labels():
    cp = ControlPoints(
        np.vstack([HULL, [[0, 0, 0], [1, 1, 1]]]), [""] * 8 + ["", "apex"], [True] * 8 + [False] * 2
    ).labelled()
    assert cp.labels == [f"H{k}" for k in range(1, 9)] + ["P1", "apex"]


# ------------------------------------------------------------------ history
def _snap(x: float, tag: str = "") -> Snapshot:
    return Snapshot(ControlPoints(HULL + x).frozen(), None, {}, tag)


def test_history_coalesces_a_tagged_burst_and_collapses_a_drag():
    h, seen = SessionHistory(), []
    h.changed.connect(lambda u, r: seen.append((u, r)))
    h.reset(_snap(0))
    h.commit(_snap(1, "param:rate"))
    h.commit(_snap(2, "param:rate"))  # the same slider again: still one step
    assert h.undo().controls == _snap(0).controls and not h.can_undo
    h.redo()
    h.begin_drag()
    h.commit(_snap(3))
    h.commit(_snap(4))
    assert not h.can_undo  # no undo while a drag is live
    assert h.end_drag(commit=True) is None
    assert h.undo().controls == _snap(2).controls
    h.announce()
    assert seen == [(True, True)]  # the history emits only when told (after the edit's events)


def test_a_cancelled_drag_hands_back_the_start():
    h = SessionHistory()
    h.reset(_snap(0))
    h.begin_drag()
    h.commit(_snap(5))
    start = h.end_drag(commit=False)
    assert start.controls == _snap(0).controls and h.current is start and not h.can_undo


# ------------------------------------------------------------------ mesh, weights
def test_mesh_part_loads_in_mm_and_hashes_the_vertices(ball_path):
    mesh = SessionMesh()
    with pytest.raises(MedideformError, match="open a mesh first"):
        mesh.need()
    mesh.read(ball_path)
    first, n = mesh.key, len(mesh.rest)
    assert mesh.is_open and mesh.is_closed and mesh.volume_basis == "closed surface"
    assert len(first) == 64 and mesh.sha256 is not None and mesh.protected() == (mesh.path,)
    mesh.read(ball_path, decimate=100)
    assert mesh.key != first and len(mesh.rest) < n  # decimated: other vertices, another key


def test_weights_store_keeps_only_the_right_shape_and_says_so(tmp_path):
    store, seen = WeightsStore(tmp_path / "cache"), []
    store.state_changed.connect(lambda state, key: seen.append((state, key)))
    assert not store.install("k", np.zeros((5, 8)), (5, 9))
    assert store.install("k", np.full((5, 9), 1 / 9), (5, 9))
    assert store.ready("k") and store.get("other") is None
    store.mark_stale("k2")
    store.forget()
    assert store.get("k") is None and store.cache_dir == tmp_path / "cache"
    assert seen == [("ready", "k"), ("stale", "k2")]


def test_a_proxy_s_rows_are_gathered_once_per_weights(tmp_path):
    store = WeightsStore(False)
    rng = np.random.default_rng(1)
    w1 = rng.random((50, 9))
    store.install("k", w1, (50, 9))
    rows = np.array([3, 7, 11, 40])
    first = store.rows("k", rows)
    np.testing.assert_array_equal(first, w1[rows])
    assert store.rows("k", rows.copy()) is first  # the same rows: no new gather
    assert store.rows("other", rows) is None  # stale: nothing
    np.testing.assert_array_equal(store.rows("k", rows[:2]), w1[rows[:2]])  # other rows
    w2 = rng.random((50, 9))
    store.install("k", w2, (50, 9))  # new weights under the same key: gathered anew
    np.testing.assert_array_equal(store.rows("k", rows), w2[rows])


def test_deformed_rows_match_the_full_mesh_after_an_edit(session, inside_point):
    session.compute_weights()
    rows = np.arange(0, len(session.rest_points), 5)
    full = session.deformed_points(t=0.3)
    np.testing.assert_allclose(session.deformed_points(t=0.3, rows=rows), full[rows])
    session.add_control(inside_point(session, (0.2, -0.1, 0.3)))
    session.compute_weights()
    full = session.deformed_points(t=0.3)
    np.testing.assert_allclose(session.deformed_points(t=0.3, rows=rows), full[rows])


def test_too_many_controls_are_refused_before_any_change(session):
    before = session.controls
    many = ControlPoints(np.zeros((MAX_CONTROLS + 1, 3)), is_hull=np.ones(MAX_CONTROLS + 1, bool))
    with pytest.raises(MedideformError, match="too many"):
        session.set_controls(many)
    assert session.controls == before and not session.can_undo


# ------------------------------------------------------------------ plugin hooks
def _motion(**hooks) -> Motion:
    return Motion(
        "wobble",
        "Wobble",
        "Moves.",
        [
            Parameter("ef", 0.5, 0.0, 0.8),
            Parameter("basis", "mesh", kind="choice", choices=("mesh", "controls")),
        ],
        1.0,
        lambda rest, hull, t, p: rest,
        **hooks,
    )


def test_the_ejection_hook_is_checked_and_answers():
    m = _motion(ejection=("ef", "basis"))
    p = m.defaults()
    assert m.ejection_asked(p) == 0.5 and m.ejection_on_mesh(p) and m.ejection_range() == (0, 0.8)
    assert m.with_controls_ejection(p, 0.3) == {**p, "ef": 0.3, "basis": "controls"}
    assert _motion().ejection_asked(p) is None and not _motion().ejection_on_mesh(p)
    for bad in (("ef",), ("ef", "nope"), ("basis", "ef")):
        with pytest.raises(MotionContractError, match="EJECTION"):
            _motion(ejection=bad)


def test_the_heartbeat_declares_its_ejection_and_keyframes_record(session):
    heart = session.parts.motion.get("heartbeat")
    assert heart.ejection == EjectionSpec("ejection_fraction", "ejection_basis", 0.0, 0.9)
    keys = session.parts.motion.get("keyframes")
    assert keys.can_record and not heart.can_record
    with pytest.raises(MotionContractError, match="does not record"):
        heart.record({}, 0.0, session.pose)
    once = keys.record({}, 0.5, session.pose)
    twice = keys.record(once, 0.5, session.pose + 1.0)  # the same time: replaced
    assert [k["t"] for k in twice["keyframes"]] == [0.5]
    assert twice["keyframes"][0]["positions"][0] == list(session.pose[0] + 1.0)


def test_keyframes_switch_motion_and_are_one_undo_step(session, events):
    session.set_motion("heartbeat")
    session.add_keyframe(1.0)
    assert session.motion.name == "keyframes"
    assert [k["t"] for k in session.motion_params["keyframes"]] == [1.0]
    assert [n for n, _ in events] == ["motion", "history", "motion", "history"]
    assert session.undo() and session.motion.name == "heartbeat"
    with pytest.raises(MotionError):
        session.set_motion("keyframes", {"keyframes": [{"t": 99, "positions": []}]})


# ------------------------------------------------------------------ signals
def test_each_part_emits_its_own_signal_in_the_old_order(session, events, inside_point):
    i = session.add_control(inside_point(session))
    assert [n for n, _ in events] == ["controls", "weights", "history"]
    assert events[0][1] == {"reason": "add", "indices": [i]}
    assert events[1][1] == {"state": "stale", "key": session.weights_key()}
    events.clear()
    session.set_pose([i], [inside_point(session, (0.1, 0.1, 0.1))])
    session.reset_pose()
    assert events == [("pose", {"indices": [i]}), ("pose", {"indices": list(range(9))})]


def test_signals_arrive_on_the_thread_that_changed_the_session(tmp_path, ball_path):
    s = Session(cache_dir=False)
    seen: list[tuple[str, threading.Thread]] = []
    s.parts.mesh.loaded.connect(lambda r: seen.append(("mesh", threading.current_thread())))
    worker = threading.Thread(target=s.open_mesh, args=(ball_path,))
    worker.start()
    worker.join()
    assert seen == [("mesh", worker)]  # synchronous: the GUI bridge queues them to its thread
