"""``medideform animate --gltf/--html`` read back by independent readers: the Khronos validator,
pygltflib and trimesh (every frame rebuilt from the targets vs the VTP frames of the same run),
headless Blender (one frame's vertices), headless Chromium (the page, offline, at two times)."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.io.gltf_helpers import LPS_TO_GLTF, Glb, read_vtp, to_gltf

REPO = Path(__file__).resolve().parents[2]
WEB = REPO / "web"
FPS = 30.0
#: The heartbeat's 0.833 s cycle at 30 fps.
FRAMES = 25


def egg():
    """A small closed, asymmetric mesh away from the origin (so axes and offsets show)."""
    import pyvista as pv

    m = pv.Sphere(radius=1.0, theta_resolution=18, phi_resolution=12).triangulate().clean()
    p = np.array(m.points, dtype=float) * (30.0, 20.0, 12.0)
    p[:, 2] *= 1.0 + 0.3 * p[:, 0] / 30.0
    m.points = p + (15.0, -40.0, 120.0)
    return m


def animate(work: Path, *args: str) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "medideform", "animate", *args, "--cache-dir", str(work / "cache")]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """One heartbeat run writing the frames, the metrics, the GLB and the page."""
    work = tmp_path_factory.mktemp("gltf")
    egg().save(str(work / "egg.vtp"))
    out = work / "out"
    r = animate(
        work,
        str(work / "egg.vtp"),
        "--motion",
        "heartbeat",
        "--fps",
        str(FPS),
        "--export-dir",
        str(out / "frames"),
        "--metrics",
        str(out / "m.csv"),
        "--gltf",
        str(out / "egg.glb"),
        "--html",
        str(out / "egg.html"),
    )
    assert r.returncode == 0, r.stderr
    return work, out, r


def test_one_line_says_targets_and_error(run):
    _, out, r = run
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith("morph targets:")]
    assert len(lines) == 1
    m = re.match(
        r"morph targets: (\d+) .*worst vertex error ([0-9.e+-]+) of the ([0-9.]+) mm", lines[0]
    )
    assert m, lines[0]
    assert 1 <= int(m.group(1)) <= 8 and float(m.group(2)) <= 1e-3
    assert f"wrote {out / 'egg.glb'}" in r.stdout and f"wrote {out / 'egg.html'}" in r.stdout


def test_khronos_validator_reports_no_errors(run):
    _, out, _ = run
    script = (
        "const v=require('gltf-validator');const fs=require('fs');"
        "v.validateBytes(new Uint8Array(fs.readFileSync(process.argv[1])))"
        ".then(r=>console.log(JSON.stringify(r.issues)))"
    )
    assert (WEB / "node_modules" / "gltf-validator").is_dir(), (
        "npm packages of web/ missing: run scripts/web-deps.sh (make test does)"
    )
    p = subprocess.run(
        ["node", "-e", script, str(out / "egg.glb")],
        cwd=WEB,
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    )
    issues = json.loads(p.stdout)
    assert issues["numErrors"] == 0 and issues["numWarnings"] == 0, issues["messages"]


def test_pygltflib_rebuilds_every_vtp_frame(run):
    work, out, _ = run
    g = Glb(out / "egg.glb")
    source = np.array(egg().points, dtype=float)
    frames = sorted((out / "frames").glob("*.vtp"))
    assert len(frames) == FRAMES
    diag = np.linalg.norm(source.max(0) - source.min(0)) / 1000.0
    # The rest mesh is the input, vertex for vertex, in metres on glTF's axes.
    np.testing.assert_allclose(g.rest(), to_gltf(source), atol=1e-6)
    assert np.array_equal(
        g.accessor(g.primitive.indices).reshape(-1, 3),
        np.asarray(egg().faces.reshape(-1, 4)[:, 1:]),
    )
    t, w = g.keys()
    # Keys: the frame times in seconds, and the loop end (= the next cycle's frame 0).
    np.testing.assert_allclose(t, np.arange(FRAMES + 1) / FPS, atol=1e-6)
    np.testing.assert_allclose(w[-1], w[0], atol=1e-6)
    assert w.min() >= 0 and w.max() <= 1
    targets = g.targets()
    worst = 0.0
    for k, path in enumerate(frames):
        rebuilt = g.rest() + np.einsum("r,rij->ij", w[k], targets)
        worst = max(worst, np.linalg.norm(rebuilt - to_gltf(read_vtp(path)), axis=1).max())
    assert worst <= 1e-3 * diag
    # It moves: frames differ from rest by much more than the error.
    assert np.abs(to_gltf(read_vtp(frames[FRAMES // 3])) - g.rest()).max() > 20 * worst
    # Normal deltas keep the normals near unit length at every frame.
    normals = g.accessor(g.primitive.attributes.NORMAL).astype(float)
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-5)
    for k in range(FRAMES):
        nk = normals + np.einsum("r,rij->ij", w[k], g.targets("NORMAL"))
        assert np.abs(np.linalg.norm(nk, axis=1) - 1.0).max() < 0.05


def test_trimesh_reads_the_same_rest_mesh(run):
    import trimesh

    _, out, _ = run
    scene = trimesh.load(str(out / "egg.glb"), force="scene", process=False)
    (geom,) = scene.geometry.values()
    source = np.array(egg().points, dtype=float)
    np.testing.assert_allclose(np.asarray(geom.vertices), to_gltf(source), atol=1e-6)
    # The rotation is proper (no mirrored anatomy): outward normals stay outward.
    assert geom.volume > 0 and np.linalg.det(LPS_TO_GLTF) == pytest.approx(1.0)


def test_axes_superior_up_anterior_front_left_right(run):
    """An organ's superior point is glTF's highest, its anterior point the nearest the viewer
    (+Z), the patient's left +X."""
    _, out, _ = run
    source = np.array(egg().points, dtype=float)
    rest = Glb(out / "egg.glb").rest()
    assert np.argmax(rest[:, 1]) == np.argmax(source[:, 2])  # superior: +z LPS -> +Y
    assert np.argmax(rest[:, 2]) == np.argmin(source[:, 1])  # anterior: -y LPS -> +Z
    assert np.argmax(rest[:, 0]) == np.argmax(source[:, 0])  # left: +x LPS -> +X


BLENDER_PROBE = r"""
import bpy, json, sys
import numpy
# Debian's Blender 3.4 importer still says np.bool, which its numpy 1.24 no longer has.
if not hasattr(numpy, "bool"):
    numpy.bool = bool
glb, out, frame = sys.argv[sys.argv.index("--") + 1:]
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.import_scene.gltf(filepath=glb)
scene = bpy.context.scene
obj = [o for o in scene.objects if o.type == "MESH"][0]
scene.frame_set(int(frame))
ev = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
mesh = ev.to_mesh()
json.dump({"fps": scene.render.fps / scene.render.fps_base,
           "points": [list(obj.matrix_world @ v.co) for v in mesh.vertices]}, open(out, "w"))
"""


def test_blender_imports_and_plays_one_frame(run, tmp_path):
    _, out, _ = run
    assert shutil.which("blender"), "Debian's blender is missing: run scripts/system-deps.sh"
    probe = tmp_path / "probe.py"
    probe.write_text(BLENDER_PROBE)
    # Blender plays at 24 fps: its frame 4 is t = 1/6 s, our frame 5 at 30 fps.
    p = subprocess.run(
        [
            "blender",
            "-b",
            "--factory-startup",
            "--python",
            str(probe),
            "--",
            str(out / "egg.glb"),
            str(tmp_path / "o.json"),
            "4",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert (tmp_path / "o.json").is_file(), p.stdout[-2000:] + p.stderr[-2000:]
    got = json.loads((tmp_path / "o.json").read_text())
    assert got["fps"] == 24
    pts = np.array(got["points"]) * 1000.0
    # Blender is Z-up: its importer turns glTF back into (left, posterior, superior) = LPS.
    frame5 = read_vtp(sorted((out / "frames").glob("*.vtp"))[5])
    rest = read_vtp(sorted((out / "frames").glob("*.vtp"))[0])
    diag = np.linalg.norm(rest.max(0) - rest.min(0))
    assert np.linalg.norm(pts - frame5, axis=1).max() <= 1e-3 * diag
    assert np.abs(frame5 - rest).max() > 0.5  # the frame is not the rest pose


def chromium(url: str, profile: Path, *extra: str) -> subprocess.CompletedProcess:
    assert shutil.which("chromium"), "Debian's chromium is missing: run scripts/system-deps.sh"
    # No network at all: a proxy that nothing listens on would fail any fetch.
    cmd = [
        "chromium",
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-background-networking",
        "--no-first-run",
        f"--user-data-dir={profile}",
        "--proxy-server=127.0.0.1:9",
        "--virtual-time-budget=2000",
        *extra,
        url,
    ]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=180)


def test_page_is_self_contained(run):
    _, out, _ = run
    text = (out / "egg.html").read_text()
    assert not re.search(r"<(script|link|img)[^>]+(src|href)=", text)
    assert "MDV" in text and '"glb":"' in text


def test_page_opens_offline_and_moves_in_chromium(run, tmp_path):
    import imageio.v3 as iio

    _, out, _ = run
    url = (out / "egg.html").as_uri()
    dom = chromium(url + "?t=0", tmp_path / "prof", "--dump-dom").stdout
    assert 'data-ready="1"' in dom, dom[-2000:]
    assert re.search(r'<button id="play"[^>]*>Play</button>', dom)  # paused at ?t=
    assert '<input id="time" type="range"' in dom
    # Without ?t= it plays: the button offers Pause and the clock has moved on.
    dom = chromium(url, tmp_path / "prof", "--dump-dom").stdout
    assert re.search(r'<button id="play"[^>]*>Pause</button>', dom)
    clock = re.search(r'<span id="clock">([0-9.]+) s / ([0-9.]+) s</span>', dom)
    assert (
        clock
        and float(clock.group(1)) > 0
        and float(clock.group(2)) == pytest.approx(FRAMES / FPS, abs=0.01)
    )
    shots = []
    for t in ("0", "0.3"):
        png = tmp_path / f"t{t}.png"
        chromium(f"{url}?t={t}", tmp_path / "prof", "--window-size=800,600", f"--screenshot={png}")
        shots.append(iio.imread(png)[..., :3].astype(int))
    a, b = shots
    from scipy.ndimage import binary_dilation

    # The tissue is red; the background is a blue-grey gradient, the controls grey and blue.
    organ = [s[..., 0] > s[..., 2] + 8 for s in shots]
    assert organ[0].sum() > 2000 and organ[1].sum() > 2000  # the organ is drawn, in colour
    rows, cols = np.nonzero(organ[0] | organ[1])
    box = (slice(rows.min(), rows.max() + 1), slice(cols.min(), cols.max() + 1))
    changed = np.abs(a - b).sum(axis=2)[box] > 40
    # The pictures differ, and only where the organ is (it beats; the view stays put).
    assert changed.sum() > 300
    where = binary_dilation(organ[0] | organ[1], iterations=2)[box]
    assert (changed & ~where).sum() <= 0.01 * changed.sum()


def test_viewer_bundle_is_the_locked_npm_build(tmp_path):
    """The committed bundle is exactly what scripts/build-viewer.sh makes from web/'s lock."""
    built = tmp_path / "three-viewer.min.js"
    subprocess.run(
        ["bash", str(REPO / "scripts" / "build-viewer.sh"), str(built)],
        check=True,
        capture_output=True,
        timeout=300,
    )
    assert (
        built.read_bytes() == (REPO / "medideform" / "viewer" / "three-viewer.min.js").read_bytes()
    )
