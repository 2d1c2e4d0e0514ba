"""``medideform animate`` end to end in a subprocess: real video decoded, real series re-read
with VTK, real CSV; bad inputs and Ctrl-C leave no files."""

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

MESHES = Path(__file__).resolve().parents[1] / "data" / "meshes"
HEADER = ["time_s", "volume_ml", "volume_change_pct", "max_displacement_mm",
          "mean_displacement_mm", "ejection_fraction_produced_pct",
          "ejection_fraction_requested_pct", "ejection_fraction_controls_pct"]


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    """A small closed mesh and a weights cache shared by the tests of this module."""
    import pyvista as pv

    root = tmp_path_factory.mktemp("animate")
    ball = pv.Sphere(radius=20.0, theta_resolution=16, phi_resolution=16).triangulate().clean()
    ball.save(str(root / "ball.vtp"))
    return root


def animate(work: Path, *args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "medideform", "animate", *args,
           "--cache-dir", str(work / "cache")]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)


def ffprobe(path: Path) -> tuple[int, int, int]:
    out = subprocess.run(
        ["ffprobe", "-v", "error", "-count_frames", "-select_streams", "v:0", "-show_entries",
         "stream=nb_read_frames,width,height", "-of", "json", str(path)],
        capture_output=True, text=True, check=True).stdout
    s = json.loads(out)["streams"][0]
    return int(s["nb_read_frames"]), int(s["width"]), int(s["height"])


def read_vtp(path: Path) -> tuple[np.ndarray, int]:
    from vtkmodules.util.numpy_support import vtk_to_numpy
    from vtkmodules.vtkIOXML import vtkXMLPolyDataReader

    r = vtkXMLPolyDataReader()
    r.SetFileName(str(path))
    r.Update()
    poly = r.GetOutput()
    return vtk_to_numpy(poly.GetPoints().GetData()).astype(float), poly.GetNumberOfCells()


def all_files(d: Path) -> list[Path]:
    return sorted(p for p in d.rglob("*") if p.is_file())


def test_heartbeat_video_series_and_metrics(work):
    out = work / "run1"
    r = animate(work, str(work / "ball.vtp"), "--motion", "heartbeat", "--frames", "12",
                "--video", str(out / "v.mp4"), "--export-dir", str(out / "frames"),
                "--format", "vtp", "--metrics", str(out / "m.csv"), "--size", "160x120")
    assert r.returncode == 0, r.stderr
    # Video: exactly the frames asked for, at the size asked for.
    assert ffprobe(out / "v.mp4") == (12, 160, 120)
    import imageio.v3 as iio

    video = iio.imread(out / "v.mp4", index=None)
    assert video.shape[0] == 12
    assert np.abs(video[0].astype(int) - video[4]).mean() > 0.5  # it moves
    # Series: a .pvd listing 12 time steps, each a .vtp VTK reads with the input's topology.
    tree = ET.parse(out / "frames" / "frame.pvd")
    sets = tree.getroot().findall(".//DataSet")
    assert len(sets) == 12
    times = [float(d.get("timestep")) for d in sets]
    assert times[0] == 0.0 and bool(np.all(np.diff(times) > 0))
    rest, ncells = read_vtp(work / "ball.vtp")
    for d in sets:
        pts, n = read_vtp(out / "frames" / d.get("file"))
        assert pts.shape == rest.shape and n == ncells
    first, _ = read_vtp(out / "frames" / sets[0].get("file"))
    np.testing.assert_allclose(first, rest, atol=1e-6)  # frame 0 is the rest pose
    # Metrics: a header with units, one row per frame, the heartbeat's EF next to the asked one.
    with open(out / "m.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == HEADER
    assert len(rows) == 13
    np.testing.assert_allclose([float(r[0]) for r in rows[1:]], times, atol=1e-5)
    vols = [float(r[1]) for r in rows[1:]]
    assert vols[0] == pytest.approx(4 / 3 * np.pi * 20**3 / 1000, rel=0.05)
    assert min(vols) < 0.95 * vols[0]
    # The mesh ejects what was asked (solved by default); the controls contract more.
    assert float(rows[1][6]) == pytest.approx(60.0)
    assert float(rows[1][5]) == pytest.approx(60.0, abs=1.0)
    assert (max(vols) - min(vols)) / max(vols) == pytest.approx(0.6, abs=0.03)  # 12 frames
    assert float(rows[1][7]) > 65.0
    assert "ejection fraction: produced" in r.stdout and "vs requested 60.0%" in r.stdout
    assert "the controls' own" in r.stdout
    assert "timings:" in r.stdout and "rendering" in r.stdout and "encoding" in r.stdout


def test_stl_series_gif_and_parameters(work):
    import imageio.v3 as iio

    out = work / "run2"
    r = animate(work, str(work / "ball.vtp"), "--motion", "breathing", "--set", "rate=20",
                "--set", "amplitude=1.5", "--frames", "5", "--video", str(out / "b.gif"),
                "--export-dir", str(out / "stl"), "--format", "stl", "--size", "96x64")
    assert r.returncode == 0, r.stderr
    frames = iio.imread(out / "b.gif", index=None)
    assert frames.shape[:3] == (5, 64, 96)
    stls = sorted((out / "stl").glob("*.stl"))
    assert len(stls) == 5
    import pyvista as pv

    assert pv.read(str(stls[2])).n_points > 100
    assert "ejection" not in r.stdout


@pytest.mark.parametrize("organ, motion", [("heart", "heartbeat"), ("stomach", "stomach"),
                                           ("liver", "breathing"), ("kidney", "breathing")])
def test_each_synthetic_organ(work, organ, motion):
    from medideform.datasets import synthetic_mesh_path

    out = work / organ
    r = animate(work, str(synthetic_mesh_path(organ)), "--motion", motion, "--frames", "4",
                "--video", str(out / "v.mp4"), "--export-dir", str(out / "f"), "--metrics",
                str(out / "m.csv"), "--size", "128x96")
    assert r.returncode == 0, r.stderr
    assert ffprobe(out / "v.mp4") == (4, 128, 96)
    tree = ET.parse(out / "f" / "frame.pvd")
    files = [d.get("file") for d in tree.getroot().findall(".//DataSet")]
    assert len(files) == 4
    pts, _ = read_vtp(out / "f" / files[2])
    rest, _ = read_vtp(synthetic_mesh_path(organ))
    assert pts.shape == rest.shape and np.abs(pts - rest).max() > 0.5  # mm: it moved
    with open(out / "m.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 4 and all(float(row["volume_ml"]) > 10 for row in rows)


@pytest.mark.parametrize("mesh, motion", [("liver_sofa.vtk", "breathing"),
                                          ("colon_GCA_100k.vtk", "stomach")])
def test_real_closed_meshes(work, mesh, motion):
    """The real liver (inward normals, 4 components) and colon (48k vertices, genus 1)."""
    out = work / mesh
    r = animate(work, str(MESHES / mesh), "--motion", motion, "--controls", "auto",
                "--frames", "5", "--video", str(out / "v.mp4"), "--export-dir", str(out / "f"),
                "--metrics", str(out / "m.csv"), "--size", "160x120")
    assert r.returncode == 0, r.stderr
    assert ffprobe(out / "v.mp4") == (5, 160, 120)
    tree = ET.parse(out / "f" / "frame.pvd")
    sets = tree.getroot().findall(".//DataSet")
    times = [float(d.get("timestep")) for d in sets]
    assert len(sets) == 5 and times == sorted(times) and times[0] == 0.0
    frames = [read_vtp(out / "f" / d.get("file")) for d in sets]
    assert len({f[0].shape for f in frames}) == 1 and len({f[1] for f in frames}) == 1
    assert max(np.abs(f[0] - frames[0][0]).max() for f in frames) > 0.5  # it moves (mm)
    with open(out / "m.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 5 and all(float(row["volume_ml"]) > 1 for row in rows)


def test_real_open_atrium_blank_volumes_capped_ejection_fraction(work):
    out = work / "atrium"
    r = animate(work, str(MESHES / "left_atrium_ls-prior.ply"), "--motion", "heartbeat",
                "--controls", "auto", "--frames", "6", "--video", str(out / "v.mp4"),
                "--export-dir", str(out / "f"), "--metrics", str(out / "m.csv"),
                "--size", "320x240")
    assert r.returncode == 0, r.stderr
    assert ffprobe(out / "v.mp4") == (6, 320, 240)
    assert len(list((out / "f").glob("*.vtp"))) == 6 and (out / "f" / "frame.pvd").is_file()
    with open(out / "m.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 6
    # An open mesh has no volume; its ejection fraction is measured with the 5 vein
    # openings capped, and said so.
    assert all(row["volume_ml"] == "" for row in rows)
    assert float(rows[0]["ejection_fraction_produced_pct"]) == pytest.approx(60.0, abs=1.0)
    assert float(rows[3]["max_displacement_mm"]) > 1.0
    assert "5 holes capped" in r.stdout


def test_out_of_reach_ejection_fraction_says_so_in_one_line(work):
    r = animate(work, str(MESHES / "left_atrium_ls-prior.ply"), "--motion", "heartbeat",
                "--set", "ejection_fraction=0.85", "--frames", "4")
    assert r.returncode == 0, r.stderr
    notes = [line for line in r.stderr.splitlines() if "ejects at most" in line]
    assert len(notes) == 1 and notes[0].startswith("medideform: note: this mesh ejects at most")
    most = float(notes[0].split("at most ")[1].split("%")[0])
    assert 50.0 < most < 85.0
    assert f"ejection fraction: produced {most:.1f}% vs requested 85.0%" in r.stdout


def test_session_file_in_place_of_the_mesh(work):
    from medideform.session import Session

    s = Session(cache_dir=work / "cache")
    s.open_mesh(work / "ball.vtp")
    s.set_motion("heartbeat", {"rate": 60})
    s.use_suggested_controls()
    s.save_session(work / "beat.mdf.json")
    out = work / "run3"
    r = animate(work, str(work / "beat.mdf.json"), "--frames", "4", "--metrics",
                str(out / "m.csv"), "--progress-lines")
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert "phase frames" in lines and "progress 4 4" in lines
    with open(out / "m.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    assert len(rows) == 5
    assert float(rows[-1][0]) == pytest.approx(0.75)  # 60 bpm: 1 s cycle, 4 frames


def test_controls_from_a_markups_file(work, tmp_path):
    from medideform.io.controls import ControlPoints, write_controls

    # Free points only, as a Slicer user would place them: the 8 hull points are added.
    free = np.array([[0.0, 0.0, 12.0], [0.0, 0.0, -12.0], [10.0, 0.0, 0.0], [-10.0, 0.0, 0.0]])
    write_controls(tmp_path / "pts.mrk.json", ControlPoints(free, ["a", "b", "c", "d"]))
    r = animate(work, str(work / "ball.vtp"), "--motion", "breathing", "--controls",
                str(tmp_path / "pts.mrk.json"), "--frames", "3", "--metrics",
                str(tmp_path / "m.csv"))
    assert r.returncode == 0, r.stderr
    assert "12 controls" in r.stdout
    with open(tmp_path / "m.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert float(rows[1]["max_displacement_mm"]) > 0.1


@pytest.mark.parametrize("args, expect", [
    (["--motion", "nope"], "heartbeat"),
    (["--motion", "heartbeat", "--set", "nope=1"], "allowed"),
    (["--motion", "heartbeat", "--set", "rate=1000"], "30..200"),
    (["--motion", "heartbeat", "--set", "rate"], "KEY=VALUE"),
    (["--motion", "heartbeat", "--size", "641x480"], "even"),
    (["--motion", "heartbeat", "--size", "big"], "WIDTHxHEIGHT"),
    (["--motion", "heartbeat", "--format", "obj"], "vtp"),
    (["--motion", "heartbeat", "--fps", "0"], "fps"),
    (["--motion", "heartbeat", "--camera", "top"], "anterior"),
    (["--motion", "heartbeat", "--controls", "missing.mrk.json"], "missing"),
])
def test_bad_inputs_exit_2_with_one_line_and_no_files(work, tmp_path, args, expect):
    out = tmp_path / "out"
    out.mkdir()
    r = animate(work, str(work / "ball.vtp"), *args, "--video", str(out / "v.mp4"),
                "--export-dir", str(out / "f"), "--metrics", str(out / "m.csv"),
                timeout=120)
    assert r.returncode == 2, r.stderr
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in r.stderr
    assert expect in err[0]
    assert all_files(out) == [] and not (out / "f").exists()


def test_gif_frame_rate_checked_before_anything(work, tmp_path):
    r = animate(work, str(work / "ball.vtp"), "--motion", "heartbeat", "--fps", "60",
                "--video", str(tmp_path / "v.gif"), timeout=120)
    assert r.returncode == 2 and "GIF" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert "phase weights" not in r.stdout and all_files(tmp_path) == []


def test_bad_video_suffix_and_missing_mesh(work, tmp_path):
    r = animate(work, str(work / "ball.vtp"), "--motion", "heartbeat", "--video",
                str(tmp_path / "v.avi"), timeout=120)
    assert r.returncode == 2 and ".mp4" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    r = animate(work, str(tmp_path / "nothing.stl"), "--motion", "heartbeat", timeout=120)
    assert r.returncode == 2 and "nothing.stl" in r.stderr
    assert all_files(tmp_path) == []


def test_ctrl_c_leaves_no_half_written_files(work, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    cmd = [sys.executable, "-m", "medideform", "animate", str(work / "ball.vtp"), "--motion",
           "heartbeat", "--frames", "3000", "--video", str(out / "v.mp4"), "--export-dir",
           str(out / "f"), "--metrics", str(out / "m.csv"), "--size", "160x120",
           "--progress-lines", "--cache-dir", str(work / "cache")]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    in_frames = False
    deadline = time.monotonic() + 240
    try:
        for line in proc.stdout:
            if line.strip() == "phase frames":
                in_frames = True
            elif in_frames and line.startswith("progress "):
                done = int(line.split()[1])
                if done >= 5:
                    break
            assert time.monotonic() < deadline, "animation did not start"
        # Some frames and series files exist now; interrupt in the middle.
        assert any(p.name.startswith(".") or p.suffix == ".vtp" for p in all_files(out))
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    assert all_files(out) == []
    assert not (out / "f").exists()
    assert os.listdir(out) == []
