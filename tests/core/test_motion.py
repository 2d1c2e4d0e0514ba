"""The motion protocol: parameter parsing and ranges, the checked wrapper around a plugin."""

from __future__ import annotations

import math
import types
from pathlib import Path

import numpy as np
import pytest

from medideform.core.errors import MedideformError, MotionParameterError
from medideform.core.motion import (
    AMPLITUDE,
    Motion,
    MotionContractError,
    Parameter,
    cycle_phase,
    principal_frame,
    rotate_about,
    smoothstep,
)

HULL = np.array([[x, y, z] for z in (-2, 2) for y in (-2, 2) for x in (-2, 2)], dtype=float)
FREE = np.array([[0.5, 0, 0], [0, 0.5, 0], [0, 0, 0.5], [-0.3, -0.3, 0.2]])
REST = np.vstack([HULL, FREE])
IS_HULL = np.r_[np.ones(8, bool), np.zeros(4, bool)]


def swell(rest, is_hull, t, params):
    """Every row (hull too, on purpose) pushed out by sin^2 of the phase."""
    return rest * (1 + params["gain"] * math.sin(math.pi * t / 2.0) ** 2)


def make(positions=swell, **extra) -> Motion:
    module = types.SimpleNamespace(
        NAME="swell",
        TITLE="Swell",
        DESCRIPTION="Test motion.",
        PERIOD=2.0,
        PARAMETERS=[
            Parameter("gain", 0.5, 0.0, 1.0, "", "How much."),
            {"name": "count", "default": 3, "minimum": 1, "maximum": 9, "kind": "int"},
            Parameter("flag", False, kind="bool"),
            Parameter("side", "left", kind="choice", choices=("left", "right")),
        ],
        positions=positions,
        **extra,
    )
    return Motion.from_module(module, source="test")


def test_validate_fills_defaults_and_parses_strings():
    m = make()
    assert m.validate(None) == {
        "gain": 0.5,
        "count": 3,
        "flag": False,
        "side": "left",
        "amplitude": 1.0,
    }
    got = m.validate(
        {"gain": "0.25", "count": "7", "flag": "yes", "side": "right", "amplitude": "2"}
    )
    assert got == {"gain": 0.25, "count": 7, "flag": True, "side": "right", "amplitude": 2.0}
    assert m.validate(got) == got  # idempotent


@pytest.mark.parametrize(
    ("params", "fragment"),
    [
        ({"gian": 1}, "unknown parameter 'gian' for motion 'swell'; allowed: gain (0..1)"),
        ({"gain": 1.5}, "parameter 'gain' of motion 'swell' got 1.5 (out of range); allowed: 0..1"),
        ({"gain": "lots"}, "a number is needed"),
        ({"gain": "nan"}, "not finite"),
        ({"count": 2.5}, "a whole number is needed"),
        ({"flag": "maybe"}, "allowed: true/false"),
        ({"side": "up"}, "allowed: left|right"),
        ({"amplitude": 3}, "allowed: 0..2"),
        ({"gain": True}, "a number is needed"),
    ],
)
def test_bad_parameters_give_one_actionable_line(params, fragment):
    with pytest.raises(MotionParameterError) as info:
        make().validate(params)
    text = str(info.value)
    assert fragment in text and "\n" not in text
    assert isinstance(info.value, MedideformError)


def test_unknown_parameter_lists_every_allowed_name():
    with pytest.raises(MotionParameterError) as info:
        make().validate({"nope": 1})
    for name in (
        "gain",
        "count (1..9)",
        "flag (true/false)",
        "side (left|right)",
        "amplitude (0..2)",
    ):
        assert name in str(info.value)


def test_amplitude_is_added_and_scales_the_displacement():
    m = make()
    assert m.parameters[-1] == AMPLITUDE
    t = 0.7
    one = m.positions(REST, IS_HULL, t, {"gain": 0.4}) - REST
    two = m.positions(REST, IS_HULL, t, {"gain": 0.4, "amplitude": 2}) - REST
    zero = m.positions(REST, IS_HULL, t, {"gain": 0.4, "amplitude": 0})
    assert np.abs(one[~IS_HULL]).max() > 0.1
    assert np.allclose(two, 2 * one, atol=1e-12)
    assert np.array_equal(zero, REST)


def test_a_plugin_declaring_amplitude_scales_itself():
    def own(rest, is_hull, t, params):
        return rest + params["amplitude"] * 0.1

    module = types.SimpleNamespace(
        NAME="own",
        TITLE="Own",
        DESCRIPTION="d",
        PERIOD=1.0,
        PARAMETERS=[Parameter("amplitude", 1.0, 0.0, 5.0)],
        positions=own,
    )
    m = Motion.from_module(module)
    assert [p.name for p in m.parameters] == ["amplitude"]
    moved = m.positions(REST, IS_HULL, 0.0, {"amplitude": 4})
    assert np.allclose(moved[~IS_HULL] - REST[~IS_HULL], 0.4)  # not scaled a second time


def test_hull_rows_are_forced_to_rest_even_if_the_plugin_moves_them():
    moved = make().positions(REST, IS_HULL, 1.0, {"gain": 1.0})
    assert np.array_equal(moved[IS_HULL], REST[IS_HULL])
    assert np.allclose(moved[~IS_HULL], 2 * REST[~IS_HULL])


def test_the_plugin_gets_copies_and_cannot_change_the_callers_arrays():
    def vandal(rest, is_hull, t, params):
        rest[:] = 0
        is_hull[:] = False
        return rest + 1

    rest, hull = REST.copy(), IS_HULL.copy()
    make(positions=vandal).positions(rest, hull, 0.0)
    assert np.array_equal(rest, REST) and np.array_equal(hull, IS_HULL)


@pytest.mark.parametrize(
    ("positions", "error", "fragment"),
    [
        (lambda r, h, t, p: r[:3], MotionContractError, "shape (3, 3), expected (12, 3)"),
        (lambda r, h, t, p: r * np.nan, MotionContractError, "non-finite"),
        (lambda r, h, t, p: "abc", MotionContractError, "returned"),
        (lambda r, h, t, p: 1 / 0, MotionContractError, "positions() raised ZeroDivisionError"),
        (
            lambda r, h, t, p: (_ for _ in ()).throw(ValueError("needs 5 controls\nat least")),
            MotionParameterError,
            "motion 'swell': needs 5 controls at least",
        ),
    ],
)
def test_contract_breaches_at_run_time_are_project_errors(positions, error, fragment):
    with pytest.raises(error) as info:
        make(positions=positions).positions(REST, IS_HULL, 0.3)
    assert fragment in str(info.value) and "\n" not in str(info.value)


@pytest.mark.parametrize(
    ("change", "fragment"),
    [
        ({"NAME": "Bad Name"}, "NAME 'Bad Name'"),
        ({"TITLE": ""}, "TITLE must be a non-empty string"),
        ({"PERIOD": -1.0}, "PERIOD must be positive"),
        ({"PERIOD": "soon"}, "PERIOD must be a number"),
        ({"positions": 42}, "positions is not a function"),
        ({"PARAMETERS": [Parameter("a", 1.0), Parameter("a", 2.0)]}, "repeat a name"),
        ({"PARAMETERS": [{"name": "a", "default": 5.0, "maximum": 1.0}]}, "its default is invalid"),
        ({"PARAMETERS": [{"name": "a", "default": 1.0, "colour": "red"}]}, "unexpected keyword"),
        ({"PARAMETERS": [{"name": "c", "default": "x", "kind": "choice"}]}, "needs choices"),
        ({"PARAMETERS": [{"name": "k", "default": 1, "kind": "complex"}]}, "kind 'complex'"),
        ({"PARAMETERS": "rate"}, "must be a list"),
    ],
)
def test_bad_declarations_are_contract_errors(change, fragment):
    fields = dict(
        NAME="ok", TITLE="Ok", DESCRIPTION="d", PERIOD=1.0, PARAMETERS=[], positions=swell
    )
    fields.update(change)
    with pytest.raises(MotionContractError, match=None) as info:
        Motion.from_module(types.SimpleNamespace(**fields))
    assert fragment in str(info.value)


def test_missing_attributes_are_named():
    with pytest.raises(MotionContractError, match="missing TITLE, positions, PERIOD or period()"):
        Motion.from_module(types.SimpleNamespace(NAME="x", DESCRIPTION="d"))


def test_period_function_and_suggest_are_checked():
    module = types.SimpleNamespace(
        NAME="p",
        TITLE="P",
        DESCRIPTION="d",
        PARAMETERS=[Parameter("rate", 60.0, 1.0, 120.0)],
        period=lambda params: 60.0 / params["rate"],
        positions=swell,
        suggest_controls=lambda pts: pts[:2] * 0.5,
    )
    m = Motion.from_module(module)
    assert m.period({"rate": 30}) == 2.0 and m.has_suggest
    assert m.suggest_controls(FREE).shape == (2, 3)
    module.period = lambda params: 0.0
    with pytest.raises(MotionContractError, match="not positive"):
        Motion.from_module(module).period()
    module.suggest_controls = lambda pts: pts[:, :2]
    with pytest.raises(MotionContractError, match=r"expected \(k, 3\)"):
        Motion.from_module(module).suggest_controls(FREE)
    assert make().suggest_controls(FREE) is None and not make().has_suggest


def test_check_catches_a_motion_that_ignores_its_period():
    def drift(rest, is_hull, t, params):
        return rest + t  # never comes back

    with pytest.raises(MotionContractError, match=r"positions\(t \+ period\) differs"):
        make(positions=drift).check()
    make().check()


def test_json_parameter_reads_text_or_a_file(tmp_path):
    p = Parameter("frames", [], kind="json")
    assert p.coerce('[{"t": 1}]', "m") == [{"t": 1}]
    f = tmp_path / "k.json"
    f.write_text('{"keyframes": []}', encoding="utf-8")
    assert p.coerce(str(f), "m") == {"keyframes": []}
    given = [[1, 2, 3]]
    copy = p.coerce(given, "m")
    assert copy == given and copy is not given
    with pytest.raises(MotionParameterError, match="cannot read"):
        p.coerce(str(tmp_path / "absent.json"), "m")
    with pytest.raises(MotionParameterError, match="not JSON-serializable"):
        p.coerce({1, 2}, "m")


def test_cycle_phase_wraps_exactly():
    assert cycle_phase(0.0, 2.0) == 0.0
    assert cycle_phase(2.0, 2.0) == 0.0
    assert cycle_phase(-0.5, 2.0) == pytest.approx(0.75)
    assert cycle_phase(5.0, 2.0) == pytest.approx(0.5)
    assert 0 <= cycle_phase(-1e-17, 2.0) < 1


def test_helpers_frame_rotation_and_ramp():
    rng = np.random.default_rng(3)
    pts = rng.normal(size=(200, 3)) * [5.0, 2.0, 0.5]
    centre, axes, spread = principal_frame(pts)
    assert np.allclose(axes @ axes.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(axes) == pytest.approx(1.0)
    assert abs(axes[0, 0]) > 0.99 and spread[0] > spread[1] > spread[2]
    # Same frame for the same points in another order (signs do not depend on the order).
    _, axes2, _ = principal_frame(pts[::-1])
    assert np.allclose(axes, axes2, atol=1e-9)
    turned = rotate_about(np.array([[1.0, 0, 0]]), np.array([0, 0, 1.0]), math.pi / 2)
    assert np.allclose(turned, [[0, 1, 0]], atol=1e-15)
    x = np.linspace(-0.5, 1.5, 9)
    ramp = smoothstep(x)
    assert ramp[0] == 0 and ramp[-1] == 1 and np.all(np.diff(ramp) >= 0)


def test_a_huge_rejected_value_is_shortened_in_the_message():
    p = Parameter("frames", [], kind="json")
    with pytest.raises(MotionParameterError) as info:
        p.coerce({"x": set(range(10000))}, "m")
    assert len(str(info.value)) < 250 and "..." in str(info.value)


@pytest.mark.parametrize("kind", ["fifo", "device", "folder", "huge"])
def test_json_parameter_file_must_be_a_small_regular_file(tmp_path, kind, monkeypatch):
    """A FIFO would block open() forever and /dev/zero reads without end: both refused at once."""
    import os

    import medideform.core.motion as motion_module

    if kind == "fifo":
        path = tmp_path / "keys.json"
        os.mkfifo(path)
        why = "is a pipe (FIFO), not a regular file"
    elif kind == "device":
        path, why = Path("/dev/zero"), "is a device, not a regular file"
    elif kind == "folder":
        path, why = tmp_path, "is a folder, not a regular file"
    else:
        path = tmp_path / "big.json"
        path.write_text("[" + "0," * 600 + "0]")
        monkeypatch.setattr(motion_module, "MAX_JSON_BYTES", 1024)
        why = "the limit is"
    p = Parameter("frames", [], kind="json")
    with pytest.raises(MotionParameterError, match="cannot read it") as info:
        p.coerce(str(path), "m")
    assert why in str(info.value) and "\n" not in str(info.value)
