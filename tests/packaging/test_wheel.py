"""The package works outside the checkout: a wheel installed in a new venv finds its built-in
motions and bundled organs and animates the heart.

The wheel is built from a copy of the source (nothing is written into the checkout) with the
running interpreter's own setuptools (``--no-build-isolation``, no index: tests never
download). The new venv has no pip and none of the dependencies: a ``.pth`` file points it at
this interpreter's site-packages, whose own ``.pth`` files (an editable install of this
checkout among them) are not processed, so the checkout is not importable there.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
#: What the build reads: the packaging files and the folders that become the package.
SOURCES = (
    "setup.py",
    "setup.cfg",
    "pyproject.toml",
    "README.md",
    "medideform",
    "plugins",
    "datasets_synthetic",
)
BUILTIN_MOTIONS = {"heartbeat", "stomach", "breathing", "keyframes", "learned"}
ORGANS = ("heart", "stomach", "liver", "kidney")
#: No index, no version check: a build or install that would download fails instead.
OFFLINE = {"PIP_NO_INDEX": "1", "PIP_DISABLE_PIP_VERSION_CHECK": "1"}


def _run(cmd: list[str], cwd: Path, env: dict[str, str], timeout: float = 300) -> str:
    done = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert done.returncode == 0, f"{cmd} failed:\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}"
    return done.stdout


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A wheel of this tree, installed in a new venv outside the checkout."""
    base = tmp_path_factory.mktemp("wheel")
    src = base / "src"
    src.mkdir()
    skip = shutil.ignore_patterns("__pycache__", "*.pyc", "*.nbi", "*.nbc", "*.egg-info", "build")
    for name in SOURCES:
        item = REPO / name
        if item.is_dir():
            shutil.copytree(item, src / name, ignore=skip)
        else:
            shutil.copy2(item, src / name)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"} | OFFLINE
    dist = base / "dist"
    pip = [sys.executable, "-m", "pip"]
    _run([*pip, "wheel", ".", "--no-deps", "--no-build-isolation", "-w", str(dist)], src, env)
    (wheel,) = dist.glob("medideform-*.whl")

    venv = base / "venv"
    _run([sys._base_executable, "-m", "venv", "--without-pip", str(venv)], base, env)
    python = venv / "bin" / "python"
    site = Path(
        _run(
            [str(python), "-c", "import site; print(site.getsitepackages()[0])"], base, env
        ).strip()
    )
    shared = dict.fromkeys(sysconfig.get_path(k) for k in ("purelib", "platlib"))
    (site / "_medideform_test_deps.pth").write_text("\n".join(shared) + "\n")
    _run([*pip, "--python", str(python), "install", "--no-deps", str(wheel)], base, env)
    work = base / "work"
    work.mkdir()
    return {"wheel": wheel, "venv": venv, "site": site, "work": work}


def _env(installed: dict[str, Path]) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "MEDIDEFORM_PLUGIN_PATH")}
    # A weights cache of its own, so the animation below really solves the weights.
    return env | {"MEDIDEFORM_CACHE_DIR": str(installed["work"] / "cache")}


def _medideform(installed: dict[str, Path], *args: str) -> str:
    exe = installed["venv"] / "bin" / "medideform"
    return _run([str(exe), *args], installed["work"], _env(installed))


def test_wheel_maps_the_folders_under_medideform(installed):
    names = zipfile.ZipFile(installed["wheel"]).namelist()
    tops = {n.split("/")[0] for n in names}
    assert tops == {"medideform", next(t for t in tops if t.endswith(".dist-info"))}
    for motion in BUILTIN_MOTIONS:
        assert f"medideform/builtin_plugins/{motion}.py" in names
    for organ in ORGANS:
        assert f"medideform/datasets_synthetic/{organ}.vtp" in names
    assert "medideform/builtin_plugins/README.md" in names


def test_installed_package_is_imported_from_the_venv(installed):
    out = _run(
        [
            str(installed["venv"] / "bin" / "python"),
            "-c",
            "import sys, medideform; print(medideform.__file__); "
            "print(any(p.rstrip('/') == sys.argv[1] for p in sys.path))",
            str(REPO),
        ],
        installed["work"],
        _env(installed),
    ).split("\n")
    assert Path(out[0]).is_relative_to(installed["site"] / "medideform")
    assert out[1] == "False"  # the checkout is not on sys.path


def test_motions_are_the_installed_built_ins(installed):
    listing = json.loads(_medideform(installed, "motions", "--json"))
    assert listing["problems"] == []
    sources = {m["name"]: Path(m["source"]) for m in listing["motions"]}
    assert BUILTIN_MOTIONS <= set(sources)
    for name in BUILTIN_MOTIONS:
        assert sources[name] == installed["site"] / "medideform" / "builtin_plugins" / f"{name}.py"
    text = _medideform(installed, "motions")
    assert all(f"\n{name} - " in f"\n{text}" for name in BUILTIN_MOTIONS)


def test_datasets_lists_the_installed_organs(installed):
    lines = _medideform(installed, "datasets").splitlines()
    pairs = [line.split(" ", 1) for line in lines]
    assert [name for name, _ in pairs] == list(ORGANS)
    for name, path in pairs:
        assert Path(path) == installed["site"] / "medideform" / "datasets_synthetic" / f"{name}.vtp"
        assert Path(path).stat().st_size > 100_000


def test_animate_the_bundled_heart(installed):
    lines = dict(line.split(" ", 1) for line in _medideform(installed, "datasets").splitlines())
    out = _medideform(
        installed,
        "animate",
        lines["heart"],
        "--motion",
        "heartbeat",
        "--controls",
        "auto",
        "--frames",
        "8",
        "--metrics",
        "out.csv",
    )
    assert "animated 8 frames of heartbeat" in out
    with open(installed["work"] / "out.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 8
    times = [float(r["time_s"]) for r in rows]
    assert times[0] == 0 and all(b > a for a, b in zip(times, times[1:], strict=False))
    volumes = [float(r["volume_ml"]) for r in rows]
    # the README's heart: 286 mL at end-diastole, ejecting the default 60 %
    assert volumes[0] == pytest.approx(286, abs=2)
    assert float(rows[0]["ejection_fraction_produced_pct"]) == pytest.approx(60, abs=1)
    assert min(volumes) == pytest.approx(volumes[0] * 0.4, rel=0.03)
