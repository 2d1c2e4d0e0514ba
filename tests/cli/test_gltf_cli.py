"""``animate --gltf``: a motion the targets cannot follow is refused in one line saying the R it
needs (nothing written); ``--targets`` forces it and reports the error; bad flags are one line."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.io.gltf_helpers import Glb, read_vtp, to_gltf

KEYS = 10
PERIOD = 1.0


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    """A small mesh, controls with four free points, and ten random keyframes of them (one at
    t = 0, so frame 0 is not the rest pose): a motion of high rank."""
    import pyvista as pv

    from medideform.session import Session

    root = tmp_path_factory.mktemp("gltfcli")
    ball = pv.Sphere(radius=20.0, theta_resolution=14, phi_resolution=10).triangulate().clean()
    ball.points = np.asarray(ball.points) + (5.0, -30.0, 60.0)
    ball.save(str(root / "ball.vtp"))
    s = Session(cache_dir=False)
    s.open_mesh(root / "ball.vtp")
    s.set_motion("keyframes", {})
    s.use_suggested_controls()
    centre = np.asarray(s.rest_points).mean(axis=0)
    for d in ((8, 0, 0), (-8, 0, 0), (0, 8, 4), (0, -6, -8)):
        s.add_control(centre + d)
    s.export_controls(root / "controls.mrk.json")
    rest = np.asarray(s.control_points)
    free = ~np.asarray(s.is_hull)
    rng = np.random.default_rng(7)
    keys = []
    for k in range(KEYS):
        pose = rest.copy()
        pose[free] += rng.uniform(-4.0, 4.0, size=(free.sum(), 3))
        keys.append({"t": k * PERIOD / KEYS, "positions": pose.tolist()})
    (root / "keys.json").write_text(json.dumps(keys))
    return root


def animate(work: Path, *args: str) -> subprocess.CompletedProcess:
    cmd = [
        sys.executable,
        "-m",
        "medideform",
        "animate",
        str(work / "ball.vtp"),
        "--motion",
        "keyframes",
        "--controls",
        str(work / "controls.mrk.json"),
        "--set",
        f"keyframes={(work / 'keys.json').read_text()}",
        "--set",
        f"period={PERIOD}",
        "--frames",
        "40",
        "--cache-dir",
        str(work / "cache"),
        *args,
    ]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=300)


def files(d: Path) -> list[Path]:
    return sorted(p for p in d.rglob("*") if p.is_file()) if d.exists() else []


def test_refused_with_the_number_needed_and_nothing_written(work):
    out = work / "refused"
    r = animate(
        work,
        "--gltf",
        str(out / "a.glb"),
        "--html",
        str(out / "a.html"),
        "--export-dir",
        str(out / "frames"),
        "--metrics",
        str(out / "m.csv"),
    )
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len([ln for ln in lines if ln.startswith("medideform: error:")]) == 1
    m = re.search(r"this motion needs (\d+) targets", lines[-1])
    assert m and int(m.group(1)) > 8, lines[-1]
    assert "Traceback" not in r.stderr
    assert files(out) == []


def test_forced_targets_write_and_report_the_error(work):
    from medideform.session import Session

    out = work / "forced"
    r = animate(
        work, "--targets", "8", "--gltf", str(out / "a.glb"), "--export-dir", str(out / "frames")
    )
    assert r.returncode == 0, r.stderr
    (line,) = [ln for ln in r.stdout.splitlines() if ln.startswith("morph targets:")]
    m = re.match(
        r"morph targets: 8 \(.*forced\), worst vertex error ([0-9.e+-]+) of the "
        r"([0-9.]+) mm",
        line,
    )
    assert m, line
    err = float(m.group(1))
    assert err > 1e-3  # what the default refused
    g = Glb(out / "a.glb")
    assert len(g.primitive.targets) == 8
    s = Session(cache_dir=False)
    s.open_mesh(work / "ball.vtp")
    source = np.asarray(s.rest_points)
    # The GLB's mesh is the input's rest pose even though frame 0 is not at rest.
    np.testing.assert_allclose(g.rest(), to_gltf(source), atol=1e-6)
    frame0 = to_gltf(read_vtp(sorted((out / "frames").glob("*.vtp"))[0]))
    assert np.abs(frame0 - g.rest()).max() > 1e-4  # > 0.1 mm
    t, w = g.keys()
    diag = float(m.group(2)) / 1000.0
    worst = max(
        np.linalg.norm(
            g.rest() + np.einsum("r,rij->ij", w[k], g.targets()) - to_gltf(read_vtp(p)), axis=1
        ).max()
        for k, p in enumerate(sorted((out / "frames").glob("*.vtp")))
    )
    # The error reported is the error of the file (to float32 rounding).
    assert worst == pytest.approx(err * diag, rel=0.02, abs=2e-6)


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--gltf", "a.gltf"], "--gltf"),
        (["--html", "a.txt"], "--html"),
        (["--gltf", "a.glb", "--targets", "0"], "--targets 0"),
        (["--targets", "3"], "--targets needs --gltf"),
        (["--gltf", "adir.glb"], "is a folder"),
    ],
)
def test_bad_flags_one_line_nothing_written(work, args, needle):
    (work / "adir.glb").mkdir(exist_ok=True)
    args = [str(work / a) if a.startswith(("a.", "adir")) else a for a in args]
    before = files(work)
    r = animate(work, *args)
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and r.stderr.startswith("medideform: error:")
    assert needle in r.stderr
    assert files(work) == before
