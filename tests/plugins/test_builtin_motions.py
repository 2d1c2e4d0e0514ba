"""The four built-in motions: seamless loop, fixed hull, smooth in time, and they move the mesh."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from motion_helpers import Rig, enclosed_volume, j_stomach, make_rig, ventricle, wave_delay

from medideform.core import s_celestial_weights
from medideform.core.errors import MotionParameterError

NAMES = ("heartbeat", "stomach", "breathing", "keyframes")
#: Times (fractions of the period) at which the loop and the hull are checked.
PHASES = (0.0, 0.05, 0.13, 0.29, 0.5, 0.71, 0.93, 0.999)


@pytest.mark.parametrize("name", NAMES)
def test_loop_is_seamless(rigs, name):
    rig, params = rigs[name]
    period = rig.motion.period(params)
    for phase in PHASES:
        t = phase * period
        a = rig.controls_at(t, params)
        for k in (1, 2, -1):
            b = rig.controls_at(t + k * period, params)
            assert np.abs(a - b).max() < 1e-9, (name, phase, k)


@pytest.mark.parametrize("name", NAMES)
def test_hull_rows_stay_exactly_at_rest(rigs, name):
    rig, params = rigs[name]
    period = rig.motion.period(params)
    for phase in PHASES:
        for amplitude in (1.0, 2.0):
            moved = rig.controls_at(phase * period, {**params, "amplitude": amplitude})
            assert np.array_equal(moved[rig.is_hull], rig.controls[rig.is_hull])


@pytest.mark.parametrize("name", NAMES)
def test_positions_are_smooth_in_time(rigs, name):
    """Differences over h and h/2 agree to first order everywhere, across the wrap too."""
    rig, params = rigs[name]
    period = rig.motion.period(params)
    h = period / 2000
    times = np.concatenate([np.linspace(0, period, 97, endpoint=False), [period - h / 4, -h / 3]])
    span = np.ptp([rig.controls_at(t, params) for t in np.linspace(0, period, 64)], axis=0).max()
    assert span > 0
    for t in times:
        x0 = rig.controls_at(t, params)
        d_h = rig.controls_at(t + h, params) - x0
        d_half = rig.controls_at(t + h / 2, params) - x0
        # No jump: a step of h/2000 of the cycle moves a control by a small part of the range.
        assert np.abs(d_h).max() < 0.02 * span, (name, t)
        # No kink: halving the step halves the motion (C1), up to second-order terms.
        assert np.abs(d_h - 2 * d_half).max() < 1e-3 * span, (name, t)


@pytest.mark.parametrize("name", NAMES)
def test_amplitude_zero_is_rest_and_two_doubles(rigs, name):
    rig, params = rigs[name]
    period = rig.motion.period(params)
    for phase in (0.21, 0.47, 0.8):
        t = phase * period
        rest = rig.controls_at(t, {**params, "amplitude": 0})
        assert np.array_equal(rest, rig.controls)
        one = rig.controls_at(t, params) - rig.controls
        two = rig.controls_at(t, {**params, "amplitude": 2}) - rig.controls
        assert np.abs(two - 2 * one).max() < 1e-9
        mesh_one = rig.mesh_at(t, params) - rig.points
        mesh_two = rig.mesh_at(t, {**params, "amplitude": 2}) - rig.points
        assert np.abs(mesh_two - 2 * mesh_one).max() < 1e-8


@pytest.mark.parametrize("name", NAMES)
def test_motion_moves_the_mesh_substantially(rigs, name):
    rig, params = rigs[name]
    period = rig.motion.period(params)
    size = np.ptp(rig.points, axis=0).max()
    peak = max(
        np.linalg.norm(rig.mesh_at(phase * period, params) - rig.points, axis=1).max()
        for phase in np.linspace(0, 1, 40, endpoint=False)
    )
    # At least 2 % of the organ's size somewhere in the cycle (a visible motion, not float dust).
    assert peak > 0.02 * size, (name, peak, size)


@pytest.mark.parametrize("name", ("heartbeat", "breathing", "keyframes"))
def test_frame_zero_is_rest(rigs, name):
    rig, params = rigs[name]
    assert np.abs(rig.controls_at(0.0, params) - rig.controls).max() < 1e-12


# --- heartbeat ------------------------------------------------------------------------------


def test_heartbeat_changes_the_ventricle_volume(motions):
    points, faces = ventricle()
    rig = make_rig(motions["heartbeat"], points)
    v0 = enclosed_volume(points, faces)
    params = rig.motion.validate(None)
    period = rig.motion.period(params)
    ratios = np.array(
        [
            enclosed_volume(rig.mesh_at(p * period, params), faces) / v0
            for p in np.linspace(0, 1, 50)
        ]
    )
    ef_mesh = 1 - ratios.min()
    # The control configuration loses 60 %; the mesh, tied to the fixed hull, gets a good part.
    assert 0.3 < ef_mesh < 0.6, ef_mesh
    # Minimum volume (end-systole) falls at about a third of the cycle, not in diastole.
    assert 0.2 < np.argmin(ratios) / 49 < 0.45
    # A lower requested ejection fraction gives a smaller change.
    weak = rig.motion.validate({"ejection_fraction": 0.3})
    t_es = np.argmin(ratios) / 49 * period
    weak_ratio = enclosed_volume(rig.mesh_at(t_es, weak), faces) / v0
    assert 1 - weak_ratio < 0.6 * ef_mesh


def test_heartbeat_volume_curve_has_the_cardiac_phases(motions):
    hb = motions["heartbeat"]
    module = __import__("sys").modules["medideform_plugin_heartbeat"]
    phases = np.linspace(0, 1, 2001)
    c = np.array([module.contraction(p, 72.0)[0] for p in phases])
    d = module.phase_durations(72.0)
    rr = 60 / 72
    ict_end = d["isovolumic_contraction"] / rr
    es = ict_end + d["ejection"] / rr
    ivr_end = es + d["isovolumic_relaxation"] / rr
    fill_end = ivr_end + d["rapid_filling"] / rr
    atrial_start = 1 - d["atrial_systole"] / rr

    def at(x):
        return float(np.interp(x, phases, c))

    assert abs(es - 1 / 3) < 0.03  # systole about a third of the cycle at 72 bpm
    assert at(ict_end * 0.9) == 0.0  # isovolumic contraction: no volume change
    assert abs(at(ict_end + (es - ict_end) / 3) - 0.70) < 0.01  # rapid ejection: 70 % in 1/3
    assert at(es) == pytest.approx(1.0, abs=1e-9)
    assert at(0.5 * (es + ivr_end)) == pytest.approx(1.0, abs=1e-9)  # isovolumic relaxation
    assert 1 - at(fill_end) == pytest.approx(0.72, abs=1e-6)  # rapid filling
    assert at(atrial_start) == pytest.approx(0.20, abs=1e-6)  # diastasis done, atrial kick left
    assert at(1.0) == pytest.approx(0.0, abs=1e-9)
    # Smooth: no jump in the volume flow anywhere (C1 curve, C0 flow).
    flow = np.diff(c) / np.diff(phases)
    assert np.abs(np.diff(flow)).max() < 0.05 * np.abs(flow).max()
    # Faster hearts spend a larger share of the cycle in systole (diastasis shrinks first).
    fast = module.phase_durations(150.0)
    assert (fast["isovolumic_contraction"] + fast["ejection"]) * 150 / 60 > es
    assert hb.period({"rate": 120}) == pytest.approx(0.5)


@pytest.mark.parametrize("rate", (30, 100, 125, 128, 140, 200))
def test_heartbeat_flow_stays_moderate_at_every_rate(motions, rate):
    """No phase squeezed to nothing carries a fixed volume (a jet) when diastasis vanishes."""
    module = __import__("sys").modules["medideform_plugin_heartbeat"]
    phases = np.linspace(0, 1, 4001)
    for k in (0, 1):  # volume and twist
        curve = np.array([module.contraction(p, float(rate))[k] for p in phases])
        assert curve.max() == pytest.approx(1.0, abs=1e-6) and abs(curve[-1]) < 1e-9
        # Peak rate of change in units of the whole change per cycle; 72 bpm peaks at about 11.
        assert np.abs(np.diff(curve) / np.diff(phases)).max() < 20


def test_heartbeat_controls_shorten_contract_and_twist(motions):
    points, _ = ventricle()
    rig = make_rig(motions["heartbeat"], points)
    params = rig.motion.validate({"longitudinal_shortening": 0.15, "torsion": 15.0})
    module = __import__("sys").modules["medideform_plugin_heartbeat"]
    free = rig.controls[~rig.is_hull]
    centre, axis = module.long_axis(free)
    assert axis @ np.array([0, 0, -1.0]) > 0.99  # found the apex at -z from the controls alone
    t_es = next(p for p in np.linspace(0, 0.5, 501) if module.contraction(p)[0] == 1.0)
    moved = rig.controls_at(t_es * rig.motion.period(params), params)[~rig.is_hull]
    s0, s1 = free @ axis, moved @ axis
    assert (s1.max() - s1.min()) / (s0.max() - s0.min()) == pytest.approx(0.85, abs=1e-9)
    r0 = np.linalg.norm(free - centre - np.outer((free - centre) @ axis, axis), axis=1)
    rel = moved - centre
    r1 = np.linalg.norm(rel - np.outer(rel @ axis, axis), axis=1)
    ring = r0 > 1e-6
    expected = math.sqrt(0.4 / 0.85)  # configuration volume 1 - EF = longitudinal * radial^2
    assert np.allclose(r1[ring] / r0[ring], expected, atol=1e-9)
    assert module.radial_contraction(params) == pytest.approx(1 - expected)


def test_heartbeat_axis_override(motions):
    points, _ = ventricle()
    rig = make_rig(motions["heartbeat"], points)
    params = rig.motion.validate({"apex_direction": "+x"})
    t = 0.3 * rig.motion.period(params)
    moved = rig.controls_at(t, params)[~rig.is_hull]
    rest = rig.controls[~rig.is_hull]
    auto = rig.controls_at(t, rig.motion.validate(None))[~rig.is_hull]
    assert not np.allclose(moved, auto)
    # Along +x the controls shorten toward the +x end (the "apex"), whose controls move least.
    far = np.argmax(rest[:, 0])
    assert abs(moved[far, 0] - rest[far, 0]) < np.abs(moved[:, 0] - rest[:, 0]).max()


# --- stomach --------------------------------------------------------------------------------


def test_stomach_wave_travels_toward_the_pylorus(rigs):
    """Each slice of the mesh peaks later the nearer it is to the pylorus: a travelling wave."""
    rig, params = rigs["stomach"]
    _, u = j_stomach()
    levels, lag, peaks = wave_delay(rig, u, params)
    distal = (levels > 0.35) & (levels < 0.97)
    steps = np.diff(lag[distal])
    assert np.mean(steps >= -1e-3) > 0.9, steps
    # Two waves between onset (0.3) and pylorus: about 2 * 0.62 / 0.7 = 1.8 cycles of delay here.
    assert 1.3 < lag[distal][-1] - lag[distal][0] < 2.3
    # The fundus (before the onset) stays almost still; the antrum moves most.
    assert peaks[levels < 0.15].max() < 0.25 * peaks[levels > 0.6].max()
    # Deeper toward the antrum: relative to the tube's radius (45 - 30 u mm), distal slices
    # contract more than those just after the onset.
    depth = peaks / (45 - 30 * levels)
    assert (
        depth[(levels > 0.75) & (levels < 0.95)].mean()
        > 1.5 * depth[(levels > 0.3) & (levels < 0.45)].mean()
    )


def test_stomach_pylorus_found_from_the_controls_alone(rigs):
    rig, _ = rigs["stomach"]
    module = __import__("sys").modules["medideform_plugin_stomach"]
    free = rig.controls[~rig.is_hull]
    s, centre, _, is_centre = module._structured(free, "auto")
    # Ten levels, each a centre control and a ring of five around it.
    assert is_centre.sum() == 10 and len(free) == 60
    # The narrow end of the J is at +x (the pylorus); the wide fundus at the top (+z).
    assert np.corrcoef(s, free[:, 2])[0, 1] < -0.5
    assert free[np.argmax(s), 0] > 80
    # Centre controls stay still; ring members move toward their own centre.
    params = rig.motion.validate(None)
    moved = rig.controls_at(0.4 * rig.motion.period(params), params)[~rig.is_hull]
    assert np.array_equal(moved[is_centre], free[is_centre])
    inward = np.sum((moved - free) * (centre - free), axis=1)
    assert np.all(inward[~is_centre] >= 0) and inward[~is_centre].max() > 0


def test_stomach_ring_structure_survives_edits_and_rejects_lookalikes(rigs):
    rig, _ = rigs["stomach"]
    module = __import__("sys").modules["medideform_plugin_stomach"]
    free = rig.controls[~rig.is_hull].copy()
    centres, owner = module.ring_structure(free)
    assert len(centres) == 10 and np.array_equal(np.bincount(owner)[centres], [6] * 10)
    # A dragged ring member and a new control join the ring of their nearest centre.
    free[7] += [0.0, 3.0, 0.0]
    extra = free[centres[4]] + [0.0, 0.0, 1.0]
    edited = np.vstack([free, extra])
    centres2, owner2 = module.ring_structure(edited)
    assert np.array_equal(centres2, centres)
    assert owner2[7] == centres[1] and owner2[-1] == centres[4]
    # A regular hexagon's vertex is equidistant from two neighbours and the centre: not a centre.
    angles = np.arange(6) * np.pi / 3
    hexagon = np.column_stack([np.cos(angles), np.sin(angles), np.zeros(6)])
    found = module.ring_structure(np.vstack([[0, 0, 0], hexagon]))
    assert found is None  # one ring only: fewer than three centres, so no structure


def test_stomach_without_centre_controls_still_sends_waves_distally(rigs):
    """A user layout (rings without their centres) falls back to a principal curve."""
    rig, params = rigs["stomach"]
    module = __import__("sys").modules["medideform_plugin_stomach"]
    free = rig.controls[~rig.is_hull]
    keep = np.ones(len(free), dtype=bool)
    keep[:: module.RING_SIZE + 1] = False
    assert module.ring_structure(free[keep]) is None
    controls = np.vstack([rig.controls[rig.is_hull], free[keep]])
    hull = np.r_[rig.is_hull[rig.is_hull], np.zeros(keep.sum(), dtype=bool)]
    bare = Rig(rig.motion, rig.points, controls, hull, s_celestial_weights(rig.points, controls))
    _, u = j_stomach()
    levels, lag, _ = wave_delay(bare, u, params)
    distal = (levels > 0.35) & (levels < 0.97)
    assert np.mean(np.diff(lag[distal]) >= -1e-3) > 0.9
    assert lag[distal][-1] - lag[distal][0] > 1.0


# --- breathing ------------------------------------------------------------------------------


def test_breathing_excursion_and_pause(rigs):
    rig, params = rigs["breathing"]
    period = rig.motion.period(params)
    assert period == pytest.approx(4.0)  # 15 breaths per minute
    free = ~rig.is_hull
    size = np.ptp(rig.points, axis=0).max()
    insp = rig.controls_at(period / 2, params)[free] - rig.controls[free]
    # Controls move caudally (-z in LPS) by 7.5 % of the 200 mm organ = 15 mm, a little anteriorly.
    assert np.allclose(insp[:, 2], -0.075 * size, rtol=1e-6)
    assert np.allclose(insp[:, 1], -0.25 * 0.075 * size, rtol=1e-6)
    mesh = rig.mesh_at(period / 2, params) - rig.points
    assert -mesh[:, 2].mean() > 0.5 * 0.075 * size  # the mesh follows a good part of it
    # End-expiration pause: the first and last 10 % of the cycle stay within 2 % of the excursion,
    # while a symmetric sine would already be at 10 %.
    for phase in (0.1, 0.9):
        drift = rig.controls_at(phase * period, params)[free] - rig.controls[free]
        assert np.abs(drift[:, 2]).max() < 0.02 * 0.075 * size


def test_breathing_axes_are_parameters(rigs):
    rig, _ = rigs["breathing"]
    params = rig.motion.validate(
        {"superior_axis": "+y", "anterior_axis": "+x", "anterior_ratio": 0}
    )
    moved = rig.controls_at(rig.motion.period(params) / 2, params)[~rig.is_hull]
    delta = moved - rig.controls[~rig.is_hull]
    assert np.all(delta[:, 1] < 0) and np.allclose(delta[:, [0, 2]], 0)
    with pytest.raises(MotionParameterError, match="different axes"):
        rig.motion.validate({"superior_axis": "+y", "anterior_axis": "-y"})


# --- keyframes ------------------------------------------------------------------------------


def test_keyframes_pass_through_the_poses(rigs):
    rig, params = rigs["keyframes"]
    for frame in params["keyframes"]:
        pose = np.asarray(frame["positions"])
        got = rig.controls_at(frame["t"], params)
        assert np.abs(got[~rig.is_hull] - pose[~rig.is_hull]).max() < 1e-9
        assert np.array_equal(got[rig.is_hull], rig.controls[rig.is_hull])


def test_keyframes_without_frames_stay_at_rest(rigs):
    rig, _ = rigs["keyframes"]
    params = rig.motion.validate(None)
    assert "at rest" in rig.motion.description
    for t in (0.0, 1.3, 3.9):
        assert np.array_equal(rig.controls_at(t, params), rig.controls)


def test_keyframes_from_a_json_file(rigs, tmp_path):
    rig, params = rigs["keyframes"]
    path = tmp_path / "cycle.json"
    path.write_text(json.dumps(params["keyframes"]), encoding="utf-8")
    from_file = rig.motion.validate({"period": "4", "keyframes": str(path)})
    assert from_file["keyframes"] == params["keyframes"]
    t = 1.7
    assert np.array_equal(rig.controls_at(t, from_file), rig.controls_at(t, params))


@pytest.mark.parametrize(
    ("keyframes", "message"),
    [
        ('[{"t": 5, "positions": [[0, 0, 0]]}]', "outside 0..4"),
        ('[{"positions": [[0, 0, 0]]}]', '"t"'),
        ('[{"t": 1, "positions": [[0, 0]]}]', r"rows of \[x, y, z\]"),
        ('[{"t": 1, "positions": [[0,0,0]]}, {"t": 1, "positions": [[1,1,1]]}]', "same time"),
        ("{not json", "invalid JSON"),
        ("missing-file.json", "cannot read"),
    ],
)
def test_keyframes_reject_bad_input_in_one_line(motions, keyframes, message):
    with pytest.raises(MotionParameterError, match=message) as info:
        motions["keyframes"].validate({"keyframes": keyframes})
    assert "\n" not in str(info.value)


def test_keyframes_row_count_must_match_the_controls(rigs):
    rig, params = rigs["keyframes"]
    short = {**params, "keyframes": [{"t": 1.0, "positions": [[0.0, 0.0, 0.0]] * 3}]}
    with pytest.raises(MotionParameterError, match="3 rows but there are"):
        rig.controls_at(0.5, short)
