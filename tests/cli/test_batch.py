"""``medideform batch`` end to end on a real Dask ``LocalCluster`` of two worker processes (and on
a scheduler + worker started here on 127.0.0.1): mixed good and broken inputs, a worker killed
with SIGKILL mid-case, a resumed run, a manifest with per-case overrides. Every output is read
back by another reader (VTK for the frames, the csv module for the CSV files)."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]
MESHES = REPO / "tests" / "data" / "meshes"
SYNTHETIC = REPO / "datasets_synthetic"
STARTED = "started"


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    """Small meshes (a ball; the real SOFA liver decimated to ~400 vertices, as binary STL so
    no case spends its time in a decimation subprocess), a broken input and a weights cache."""
    import pyvista as pv

    root = tmp_path_factory.mktemp("batch")
    ball = pv.Sphere(radius=20.0, theta_resolution=12, phi_resolution=12).triangulate().clean()
    ball.save(str(root / "ball.vtp"))
    liver = pv.read(str(MESHES / "liver_sofa.vtk")).triangulate().clean()
    liver.decimate(1 - 400 / liver.n_points).clean().save(str(root / "liver.stl"))
    (root / "garbage.stl").write_bytes(b"solid x\n this is not a triangle\n" * 3)
    data = (root / "ball.vtp").read_bytes()
    (root / "truncated.vtp").write_bytes(data[: len(data) // 2])  # VTK's reader, sandboxed
    return root


def batch(work: Path, *args: str, timeout: float = 240) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "medideform", "batch", *args, "--cache-dir", str(work / "cache")]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)


def summary(out: Path) -> dict[str, dict]:
    with open(out / "summary.csv", newline="") as fh:
        return {row["case"]: row for row in csv.DictReader(fh)}


def tree_times(folder: Path) -> dict[str, int]:
    return {
        p.relative_to(folder).as_posix(): p.stat().st_mtime_ns
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def read_vtp(path: Path) -> np.ndarray:
    from vtkmodules.util.numpy_support import vtk_to_numpy
    from vtkmodules.vtkIOXML import vtkXMLPolyDataReader

    r = vtkXMLPolyDataReader()
    r.SetFileName(str(path))
    r.Update()
    return vtk_to_numpy(r.GetOutput().GetPoints().GetData()).astype(float)


def check_case(out: Path, name: str, row: dict) -> dict:
    """A complete case: its manifest's hashes match the files, its frames are what it says."""
    import hashlib

    folder = out / name
    manifest = json.loads((folder / "case.json").read_text())
    for rel, meta in manifest["outputs"].items():
        data = (folder / rel).read_bytes()
        assert len(data) == meta["bytes"] and hashlib.sha256(data).hexdigest() == meta["sha256"]
    frames = int(row["frames"])
    pvd = folder / "frames" / "frame.pvd"
    if pvd.exists():
        steps = ET.parse(pvd).getroot().findall(".//DataSet")
        assert len(steps) == frames
        first = read_vtp(folder / "frames" / steps[0].get("file"))
        assert first.shape == (int(row["vertices"]), 3)
    return manifest


def no_staging_left(out: Path) -> bool:
    staging = out / ".staging"
    return not staging.exists() or not any(staging.iterdir())


def test_mixed_inputs_then_a_resumed_run(work):
    out = work / "mixed"
    broken = work / "garbage.stl"
    args = [
        str(work / "ball.vtp"),
        str(MESHES / "liver_sofa.vtk"),
        str(broken),
        str(work / "missing.vtk"),
        str(work / "truncated.vtp"),
        "--motion",
        "breathing",
        "--frames",
        "4",
        "--metrics",
        "--workers",
        "2",
        "--out",
        str(out),
    ]
    r = batch(work, *args)
    assert r.returncode == 1, r.stderr  # some cases failed
    assert "dashboard: http://" in r.stderr
    rows = summary(out)
    assert {k: v["status"] for k, v in rows.items()} == {
        "ball": "ok",
        "liver_sofa": "ok",
        "garbage": "failed",
        "missing": "failed",
        "truncated": "failed",
    }
    assert "no such file" in rows["missing"]["reason"]
    assert "truncated.vtp" in rows["truncated"]["reason"]
    assert "garbage.stl" in rows["garbage"]["reason"] and "\n" not in rows["garbage"]["reason"]
    for name in ("ball", "liver_sofa"):
        row = rows[name]
        manifest = check_case(out, name, row)
        assert manifest["parameters"]["motion"] == "breathing"
        assert row["unit"] == "mm" and int(row["frames"]) == 4
        # The summary's volume range is the one of the case's own metrics CSV.
        with open(out / name / "metrics.csv", newline="") as fh:
            vols = [float(m["volume_ml"]) for m in csv.DictReader(fh)]
        assert float(row["volume_min_ml"]) == pytest.approx(min(vols), rel=1e-5)
        assert float(row["volume_max_ml"]) == pytest.approx(max(vols), rel=1e-5)
        assert float(row["weights_s"]) >= 0 and float(row["total_s"]) > 0
    assert not any((out / n).exists() for n in ("garbage", "missing", "truncated"))
    assert no_staging_left(out)
    page = (out / "summary.html").read_text()
    assert (
        page.count("<svg") == 2
        and "<script" not in page
        and "http" not in page.split("<svg", 1)[0].replace("http://www.w3.org", "")
    )
    assert "volume change from rest (%)" in page and "failed" in page

    # Resume after fixing the broken file: the complete case is skipped and keeps its files
    # (same mtimes); the failed case is tried again (and now works); a case whose output was
    # damaged is redone; the missing file still fails.
    before = tree_times(out / "ball")
    frame = sorted((out / "liver_sofa" / "frames").glob("*.vtp"))[1]
    frame.write_bytes(frame.read_bytes()[:-10])
    broken.write_bytes((work / "liver.stl").read_bytes())
    r2 = batch(work, *args)
    assert r2.returncode == 1, r2.stderr
    rows2 = summary(out)
    assert {k: v["status"] for k, v in rows2.items()} == {
        "ball": "skipped",
        "liver_sofa": "ok",
        "garbage": "ok",
        "missing": "failed",
        "truncated": "failed",
    }
    assert tree_times(out / "ball") == before
    for name in ("liver_sofa", "garbage"):
        check_case(out, name, rows2[name])
    assert rows2["ball"]["volume_min_ml"] == rows["ball"]["volume_min_ml"]  # from its manifest
    assert "case ball: skipped" in r2.stderr and "case ball: started" not in r2.stderr
    assert no_staging_left(out)


def test_a_worker_killed_mid_case_has_its_case_retried(work):
    out = work / "killed"
    meshes = [SYNTHETIC / f"{n}.vtp" for n in ("heart", "kidney", "liver", "stomach")]
    cmd = [
        sys.executable,
        "-m",
        "medideform",
        "batch",
        *map(str, meshes),
        "--motion",
        "breathing",
        "--frames",
        "3",
        "--decimate",
        "1500",
        "--no-cache",
        "--workers",
        "2",
        "--out",
        str(out),
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    killed: tuple[str, int, str] | None = None
    lines = []
    try:
        for line in proc.stderr:
            lines.append(line)
            if f": {STARTED} on " in line and killed is None:
                # "case NAME: started on ADDRESS (pid N)": kill that worker while it works.
                case = line.split()[1].rstrip(":")
                address = line.split(" on ", 1)[1].split()[0]
                pid = int(line.rsplit("pid ", 1)[1].rstrip(")\n"))
                os.kill(pid, signal.SIGKILL)
                killed = (case, pid, address)
        stdout = proc.stdout.read()
        proc.wait(timeout=240)
    finally:
        if proc.poll() is None:
            proc.kill()
    log = "".join(lines)
    assert killed is not None, log
    assert proc.returncode == 0, log + stdout
    rows = summary(out)
    print("\nkilled worker pid", killed[1], "at", killed[2], "while it ran", killed[0])
    for name, row in rows.items():
        print(f"  {name}: {row['status']} after {row['attempts']} attempt(s) on {row['worker']}")
    assert all(row["status"] == "ok" for row in rows.values()) and len(rows) == 4
    victim = rows[killed[0]]
    assert victim["attempts"] == "2" and victim["worker"] != killed[2]
    assert f"case {killed[0]}: started again (attempt 2" in log
    for name, row in rows.items():
        check_case(out, name, row)
    assert no_staging_left(out)


CRASHY = '''"""Test motion: still, but it crashes the process in native code on a giant mesh."""
import ctypes

NAME = "crashy"
TITLE = "Crashes on giant meshes"
DESCRIPTION = "The organ stays at rest; a mesh wider than 1 m segfaults the process."
PERIOD = 1.0


def positions(rest_controls, is_hull, t, params):
    return rest_controls


def suggest_controls(mesh_points):
    if mesh_points[:, 0].max() - mesh_points[:, 0].min() > 1000.0:
        ctypes.string_at(0)  # a NULL read: SIGSEGV, as a crashing native library would
    return None
'''


def test_a_case_that_crashes_every_worker_fails_and_the_others_go_on(work, tmp_path):
    import pyvista as pv

    (tmp_path / "plugins").mkdir()
    (tmp_path / "plugins" / "crashy.py").write_text(CRASHY)
    pv.Sphere(radius=5000.0, theta_resolution=8, phi_resolution=8).triangulate().clean().save(
        str(tmp_path / "giant.vtp")
    )
    out = tmp_path / "out"
    env = {**os.environ, "MEDIDEFORM_PLUGIN_PATH": str(tmp_path / "plugins")}
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "medideform",
            "batch",
            str(tmp_path / "giant.vtp"),
            str(work / "ball.vtp"),
            "--motion",
            "crashy",
            "--frames",
            "2",
            "--workers",
            "2",
            "--out",
            str(out),
            "--cache-dir",
            str(work / "cache"),
        ],
        capture_output=True,
        text=True,
        timeout=240,
        env=env,
    )
    assert r.returncode == 1, r.stderr
    rows = summary(out)
    assert rows["ball"]["status"] == "ok"
    giant = rows["giant"]
    assert giant["status"] == "failed" and giant["attempts"] == "3"
    assert "the worker running this case died every time it was tried" in giant["reason"]
    assert r.stderr.count("case giant: started") == 3
    assert not (out / "giant").exists() and no_staging_left(out)
    check_case(out, "ball", rows["ball"])


def test_manifest_with_per_case_overrides(work):
    from medideform.io.controls import ControlPoints, write_controls

    # Controls whose hull is far smaller than the ball: its vertices fall outside.
    tiny = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
    write_controls(
        work / "tiny.mrk.json",
        ControlPoints(points=tiny, labels=[f"H{k}" for k in range(8)], is_hull=np.ones(8, bool)),
    )
    manifest = work / "cohort.csv"
    manifest.write_text(
        "path,case,motion,frames,format,ejection_fraction,rate,controls,video,size,decimate\n"
        "ball.vtp,beat,heartbeat,6,,0.5,,,,,\n"
        f"{MESHES / 'liver_sofa.vtk'},liver_a,,3,,,,,yes,96x64,300\n"
        "liver.stl,liver_b,,,stl,,20,,,,\n"
        "ball.vtp,outside,,,,,,tiny.mrk.json,,,\n"
    )
    out = work / "manifest"
    r = batch(
        work,
        str(manifest),
        "--motion",
        "breathing",
        "--frames",
        "4",
        "--workers",
        "2",
        "--out",
        str(out),
    )
    assert r.returncode == 1, r.stderr
    rows = summary(out)
    assert {k: v["status"] for k, v in rows.items()} == {
        "beat": "ok",
        "liver_a": "ok",
        "liver_b": "ok",
        "outside": "failed",
    }
    assert "outside" in rows["outside"]["reason"] and "hull" in rows["outside"]["reason"]
    beat = rows["beat"]
    assert beat["motion"] == "heartbeat" and int(beat["frames"]) == 6
    assert float(beat["ef_requested_pct"]) == pytest.approx(50.0)
    assert 0 < float(beat["ef_produced_pct"]) < 60
    assert int(rows["liver_a"]["frames"]) == 3 and rows["liver_a"]["motion"] == "breathing"
    assert len(list((out / "liver_b" / "frames").glob("*.stl"))) == 4
    b = check_case(out, "liver_b", rows["liver_b"])
    assert (
        b["parameters"]["set"] == {"rate": "20"} and b["parameters"]["outputs"]["format"] == "stl"
    )
    a = check_case(out, "liver_a", rows["liver_a"])
    assert a["parameters"]["options"] == {"decimate": "300", "frames": "3", "size": "96x64"}
    # Only liver_a asked for a video: 3 frames of 96x64, decoded by ffprobe.
    probe = subprocess.run(
        [
            "ffprobe",
            "-v",
            "error",
            "-count_frames",
            "-select_streams",
            "v:0",
            "-show_entries",
            "stream=nb_read_frames,width,height",
            "-of",
            "json",
            str(out / "liver_a" / "liver_a.mp4"),
        ],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    stream = json.loads(probe)["streams"][0]
    assert (int(stream["nb_read_frames"]), stream["width"], stream["height"]) == (3, 96, 64)
    assert not list((out / "liver_b").glob("*.mp4")) and not list((out / "beat").glob("*.mp4"))
    # The STL frames are readable by VTK with the vertex count of the summary.
    import pyvista as pv

    stl = pv.read(str(sorted((out / "liver_b" / "frames").glob("*.stl"))[0]))
    assert stl.n_cells > 0 and stl.n_points == int(rows["liver_b"]["vertices"])


def test_an_existing_scheduler_on_localhost(work):
    """--scheduler: a scheduler and one worker started here (127.0.0.1); no local workers."""
    dask = Path(sys.executable).with_name("dask")
    sched_file = work / "scheduler.json"
    sched = subprocess.Popen(
        [
            str(dask),
            "scheduler",
            "--host",
            "127.0.0.1",
            "--port",
            "0",
            "--no-dashboard",
            "--scheduler-file",
            str(sched_file),
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    worker = None
    try:
        deadline = time.monotonic() + 60
        while not sched_file.exists() and time.monotonic() < deadline:
            time.sleep(0.2)
        address = json.loads(sched_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        worker = subprocess.Popen(
            [
                str(dask),
                "worker",
                "--scheduler-file",
                str(sched_file),
                "--nthreads",
                "1",
                "--nworkers",
                "1",
                "--no-dashboard",
                "--host",
                "127.0.0.1",
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        out = work / "remote"
        r = batch(
            work,
            str(work / "ball.vtp"),
            str(work / "liver.stl"),
            "--motion",
            "breathing",
            "--frames",
            "3",
            "--gltf",
            "--scheduler",
            address,
            "--out",
            str(out),
        )
        assert r.returncode == 0, r.stderr
        assert f"on the cluster at {address} (1 worker)" in r.stderr
        rows = summary(out)
        assert {k: v["status"] for k, v in rows.items()} == {"ball": "ok", "liver": "ok"}
        assert {row["worker"] for row in rows.values()} <= {
            w for w in r.stderr.split() if w.startswith("tcp://127.0.0.1:")
        }
        for name, row in rows.items():
            check_case(out, name, row)
            # --gltf: each case's animation as one binary glTF, read back by pygltflib.
            import pygltflib

            glb = pygltflib.GLTF2().load(str(out / name / f"{name}.glb"))
            assert glb.animations and glb.meshes[0].primitives[0].targets
    finally:
        for p in (worker, sched):
            if p is not None:
                p.terminate()
                try:
                    p.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    p.kill()


@pytest.mark.parametrize(
    "argv, message",
    [
        (["{ball}", "--motion", "nosuch"], "unknown motion 'nosuch'"),
        (["{ball}", "--motion", "breathing", "--set", "rate=999"], "rate"),
        (["{work}/*.nomesh", "--motion", "breathing"], "matches no mesh file"),
        (["{ball}", "--motion", "breathing", "--frames", "abc"], "--frames"),
        (["{ball}", "--motion", "breathing", "--format", "obj"], "--format 'obj'"),
        (["{bad_csv}"], "row 2"),
    ],
)
def test_usage_errors_exit_2_and_write_nothing(work, argv, message, capsys):
    from medideform.cli import main

    (work / "bad.csv").write_text("path,motion,fps\nball.vtp,breathing,fast\n")
    out = work / "usage-out"
    fill = {"ball": str(work / "ball.vtp"), "work": str(work), "bad_csv": str(work / "bad.csv")}
    code = main(["batch", *[a.format(**fill) for a in argv], "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert err.startswith("medideform: error: ") and message in err and "\n" not in err
    assert not out.exists()


def test_a_users_folder_named_like_a_case_is_never_replaced(work, capsys):
    from medideform.cli import main

    out = work / "foreign-out"
    (out / "ball").mkdir(parents=True)
    (out / "ball" / "notes.txt").write_text("mine")
    code = main(["batch", str(work / "ball.vtp"), "--motion", "breathing", "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and "ball exist there and are not medideform batch cases" in err
    assert (out / "ball" / "notes.txt").read_text() == "mine"
    assert sorted(p.name for p in out.iterdir()) == ["ball"]


def test_clashing_stems_get_stable_hashed_names(work, tmp_path):
    import shutil

    from medideform.batch.cohort import Defaults, plan_cohort

    for sub in ("a", "b"):
        (tmp_path / sub).mkdir()
        shutil.copy(work / "ball.vtp", tmp_path / sub / "ball.vtp")
    shutil.copy(work / "ball.vtp", tmp_path / "kidney.vtp")
    d = Defaults(motion="breathing")
    one = plan_cohort(
        [
            str(tmp_path / "a" / "ball.vtp"),
            str(tmp_path / "b" / "ball.vtp"),
            str(tmp_path / "kidney.vtp"),
        ],
        d,
        tmp_path / "out",
    )
    two = plan_cohort(
        [
            str(tmp_path / "kidney.vtp"),
            str(tmp_path / "b" / "ball.vtp"),
            str(tmp_path / "a" / "ball.vtp"),
            str(tmp_path / "a" / "ball.vtp"),
        ],
        d,
        tmp_path / "out",
    )
    names = {Path(s.source).parent.name + "/" + Path(s.source).name: s.name for s in one}
    assert names == {Path(s.source).parent.name + "/" + Path(s.source).name: s.name for s in two}
    assert len(two) == 3  # the same file twice with the same parameters is one case
    assert names[f"{tmp_path.name}/kidney.vtp"] == "kidney"
    a, b = names["a/ball.vtp"], names["b/ball.vtp"]
    assert a != b and a.startswith("ball-") and b.startswith("ball-") and len(a) == len("ball-") + 8
