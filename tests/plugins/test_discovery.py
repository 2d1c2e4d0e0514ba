"""Plugin discovery: built-ins, extra folders, the environment variable, entry points, and
broken plugins that are reported with their name and reason while the others still load."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from motion_helpers import BROKEN, BUILTINS, GOOD, REASONS, write

from medideform.errors import MotionError
from medideform.plugins import (
    MODULE_PREFIX,
    PLUGIN_PATH_ENV,
    builtin_plugin_dir,
    discover_motions,
    get_motion,
)


def test_builtins_load_without_problems():
    motions, problems = discover_motions()
    assert set(motions) == BUILTINS and problems == []
    assert list(motions) == sorted(motions)
    for motion in motions.values():
        assert Path(motion.source).parent == builtin_plugin_dir()
        assert motion.has_suggest == (motion.name not in ("keyframes", "learned"))
        assert "amplitude" in [p.name for p in motion.parameters]


def test_plugins_are_imported_under_private_names():
    discover_motions()
    assert f"{MODULE_PREFIX}heartbeat" in sys.modules
    # The repository's plugins/ folder is not importable as a package called "plugins".
    assert "plugins" not in sys.modules or "site-packages" in str(
        getattr(sys.modules["plugins"], "__file__", "")
    )


def test_broken_plugins_are_reported_and_skipped(tmp_path):
    folder = write(tmp_path / "mine", {**BROKEN, "wobble": GOOD.format(name="wobble")})
    motions, problems = discover_motions([folder])
    assert set(motions) == BUILTINS | {"wobble"}
    by_name = {p.name: p for p in problems}
    assert set(by_name) == set(BROKEN)
    for name, fragment in REASONS.items():
        assert fragment in by_name[name].reason, (name, by_name[name].reason)
        assert by_name[name].source.endswith(f"{name}.py")
        assert "\n" not in by_name[name].reason
    wobble = motions["wobble"]
    assert wobble.period() == 3.0 and wobble.defaults()["sway"] == 2.0


def test_a_plugin_cannot_take_a_builtin_name(tmp_path):
    folder = write(tmp_path / "mine", {"my_heart": GOOD.format(name="heartbeat")})
    motions, problems = discover_motions([folder])
    assert Path(motions["heartbeat"].source).parent == builtin_plugin_dir()
    assert [p.name for p in problems] == ["my_heart"]
    assert "already taken" in problems[0].reason and "rename its NAME" in problems[0].reason


def test_package_folders_and_the_environment_variable(tmp_path, monkeypatch):
    pkg = tmp_path / "env" / "swayer"
    pkg.mkdir(parents=True)
    (pkg / "__init__.py").write_text("from .core import *\n", encoding="utf-8")
    (pkg / "core.py").write_text(GOOD.format(name="swayer"), encoding="utf-8")
    (tmp_path / "env" / "_helper.py").write_text("raise RuntimeError('never imported')\n")
    monkeypatch.setenv(
        PLUGIN_PATH_ENV, f"{tmp_path / 'env'}{__import__('os').pathsep}{tmp_path / 'nowhere'}"
    )
    motions, problems = discover_motions()
    assert "swayer" in motions
    assert [p.reason for p in problems] == ["plugin folder does not exist"]


def test_entry_point_plugins(tmp_path, monkeypatch):
    """An installed distribution exposing the medideform.motions entry-point group."""
    write(tmp_path, {"medideform_test_ep_motion": GOOD.format(name="ep_wobble")})
    dist = tmp_path / "medideform_test_ep-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text(
        "Metadata-Version: 2.1\nName: medideform-test-ep\nVersion: 0.1\n"
    )
    (dist / "entry_points.txt").write_text(
        "[medideform.motions]\nep_wobble = medideform_test_ep_motion\nep_broken = "
        "no_such_module_here\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    motions, problems = discover_motions()
    assert motions["ep_wobble"].source == "entry point medideform_test_ep_motion"
    assert [p.name for p in problems] == ["ep_broken"]
    assert "ModuleNotFoundError" in problems[0].reason


def test_get_motion_and_its_errors(tmp_path):
    assert get_motion("stomach").name == "stomach"
    with pytest.raises(MotionError) as info:
        get_motion("hartbeat")
    assert str(info.value) == (
        "unknown motion 'hartbeat' (did you mean 'heartbeat'?); "
        "available: breathing, heartbeat, keyframes, learned, stomach"
    )
    folder = write(tmp_path / "mine", {"raises": BROKEN["raises"]})
    with pytest.raises(MotionError, match="motion 'raises' could not be loaded: .*boom"):
        get_motion("raises", [folder])


def test_an_edited_plugin_is_picked_up_on_rediscovery(tmp_path):
    folder = write(tmp_path / "mine", {"wobble": GOOD.format(name="wobble")})
    assert discover_motions([folder])[0]["wobble"].period() == 3.0
    write(folder, {"wobble": GOOD.format(name="wobble").replace("PERIOD = 3.0", "PERIOD = 5.0")})
    assert discover_motions([folder])[0]["wobble"].period() == 5.0


def test_the_readme_worked_example_is_a_working_plugin(tmp_path):
    readme = (builtin_plugin_dir() / "README.md").read_text(encoding="utf-8")
    example = readme.split("## Worked example", 1)[1].split("```python\n", 1)[1].split("```", 1)[0]
    folder = write(tmp_path / "mine", {"sway": example})
    motions, problems = discover_motions([folder])
    assert problems == []
    sway = motions["sway"]
    params = sway.validate({"rate": "30"})
    assert params == {"rate": 30.0, "reach": 0.05, "axis": "+x", "amplitude": 1.0}
    rest = np.vstack(
        [
            np.array([[x, y, z] for z in (-2, 2) for y in (-2, 2) for x in (-2, 2)], float),
            sway.suggest_controls(np.random.default_rng(0).normal(size=(50, 3))),
        ]
    )
    hull = np.arange(len(rest)) < 8
    assert np.array_equal(sway.positions(rest, hull, 0.0, params), rest)
    quarter = sway.positions(rest, hull, 0.5, params)  # a quarter of the 2 s period
    assert np.all(quarter[~hull, 0] > rest[~hull, 0]) and np.array_equal(quarter[hull], rest[hull])
