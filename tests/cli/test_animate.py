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
HEADER = [
    "time_s",
    "volume_ml",
    "volume_change_pct",
    "max_displacement_mm",
    "mean_displacement_mm",
    "ejection_fraction_produced_pct",
    "ejection_fraction_requested_pct",
    "ejection_fraction_controls_pct",
]


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    """A small closed mesh and a weights cache shared by the tests of this module."""
    import pyvista as pv

    root = tmp_path_factory.mktemp("animate")
    ball = pv.Sphere(radius=20.0, theta_resolution=16, phi_resolution=16).triangulate().clean()
    ball.save(str(root / "ball.vtp"))
    return root


def animate(work: Path, *args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "medideform", "animate", *args, "--cache-dir", str(work / "cache")]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)


def ffprobe(path: Path) -> tuple[int, int, int]:
    out = subprocess.run(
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
            str(path),
        ],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    s = json.loads(out)["streams"][0]
    return int(s["nb_read_frames"]), int(s["width"]), int(s["height"])


def duration(path: Path) -> float:
    """The container's duration in seconds, as ffprobe (Debian's ffmpeg) reads it."""
    out = subprocess.run(
        ["ffprobe", "-v", "error", "-show_entries", "format=duration", "-of", "csv=p=0", str(path)],
        capture_output=True,
        text=True,
        check=True,
    )
    return float(out.stdout)


def frame_clock(path: Path) -> np.ndarray:
    """When each decoded frame is shown (video seconds)."""
    out = subprocess.run(
        [
            "ffprobe",
            "-v",
            "error",
            "-select_streams",
            "v:0",
            "-show_entries",
            "frame=pts_time",
            "-of",
            "csv=p=0",
            str(path),
        ],
        capture_output=True,
        text=True,
        check=True,
    )
    return np.array([float(v.strip(",")) for v in out.stdout.split()])


def point_arrays(path: Path) -> dict[str, np.ndarray]:
    from vtkmodules.util.numpy_support import vtk_to_numpy
    from vtkmodules.vtkIOXML import vtkXMLPolyDataReader

    r = vtkXMLPolyDataReader()
    r.SetFileName(str(path))
    r.Update()
    pd = r.GetOutput().GetPointData()
    out = {
        pd.GetArrayName(k): vtk_to_numpy(pd.GetArray(k)).astype(float)
        for k in range(pd.GetNumberOfArrays())
    }
    out["points"] = vtk_to_numpy(r.GetOutput().GetPoints().GetData()).astype(float)
    return out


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
    r = animate(
        work,
        str(work / "ball.vtp"),
        "--motion",
        "heartbeat",
        "--frames",
        "12",
        "--video",
        str(out / "v.mp4"),
        "--export-dir",
        str(out / "frames"),
        "--format",
        "vtp",
        "--metrics",
        str(out / "m.csv"),
        "--size",
        "160x120",
    )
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
    r = animate(
        work,
        str(work / "ball.vtp"),
        "--motion",
        "breathing",
        "--set",
        "rate=20",
        "--set",
        "amplitude=1.5",
        "--frames",
        "5",
        "--video",
        str(out / "b.gif"),
        "--export-dir",
        str(out / "stl"),
        "--format",
        "stl",
        "--size",
        "96x64",
    )
    assert r.returncode == 0, r.stderr
    frames = iio.imread(out / "b.gif", index=None)
    assert frames.shape[:3] == (5, 64, 96)
    stls = sorted((out / "stl").glob("*.stl"))
    assert len(stls) == 5
    import pyvista as pv

    assert pv.read(str(stls[2])).n_points > 100
    assert "ejection" not in r.stdout


def test_vtkhdf_series_one_file_with_every_frame_as_a_time_step(work):
    """--format vtkhdf: one file VTK's HDF reader plays, its times those of the metrics CSV,
    step 0 the rest pose, the topology the input's; replaced whole by a VTP export after."""
    from vtkmodules.util.numpy_support import vtk_to_numpy
    from vtkmodules.vtkCommonExecutionModel import vtkStreamingDemandDrivenPipeline as SDDP
    from vtkmodules.vtkIOHDF import vtkHDFReader

    out = work / "hdf"
    args = [str(work / "ball.vtp"), "--motion", "heartbeat", "--frames", "6"]
    args += ["--metrics", str(out / "m.csv"), "--export-dir", str(out / "series")]
    r = animate(work, *args, "--format", "vtkhdf")
    assert r.returncode == 0, r.stderr
    path = out / "series" / "frame.vtkhdf"
    assert f"wrote {path} (6 frames as time steps)" in r.stdout
    assert sorted(p.name for p in (out / "series").iterdir()) == ["frame.vtkhdf"]
    with open(out / "m.csv", newline="") as fh:
        times = [float(row[0]) for row in list(csv.reader(fh))[1:]]
    reader = vtkHDFReader()
    reader.SetFileName(str(path))
    reader.UpdateInformation()
    steps = reader.GetOutputInformation(0).Get(SDDP.TIME_STEPS())
    np.testing.assert_allclose(steps, times, atol=1e-5)
    rest, ncells = read_vtp(work / "ball.vtp")
    shapes = []
    for t in steps:
        reader.UpdateTimeStep(t)
        o = reader.GetOutput()
        assert o.GetNumberOfPolys() == ncells
        shapes.append(vtk_to_numpy(o.GetPoints().GetData()).copy())
    np.testing.assert_allclose(shapes[0], rest, atol=1e-6)  # frame 0 is the rest pose
    assert np.abs(shapes[3] - shapes[0]).max() > 0.1  # it moves
    r = animate(work, *args)  # the default VTP series replaces it
    assert r.returncode == 0, r.stderr
    assert not path.exists() and (out / "series" / "frame.pvd").is_file()


@pytest.mark.parametrize(
    "organ, motion",
    [
        ("heart", "heartbeat"),
        ("stomach", "stomach"),
        ("liver", "breathing"),
        ("kidney", "breathing"),
    ],
)
def test_each_synthetic_organ(work, organ, motion):
    from medideform.datasets import synthetic_mesh_path

    out = work / organ
    r = animate(
        work,
        str(synthetic_mesh_path(organ)),
        "--motion",
        motion,
        "--frames",
        "4",
        "--video",
        str(out / "v.mp4"),
        "--export-dir",
        str(out / "f"),
        "--metrics",
        str(out / "m.csv"),
        "--size",
        "128x96",
    )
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


@pytest.mark.parametrize(
    "mesh, motion", [("liver_sofa.vtk", "breathing"), ("colon_GCA_100k.vtk", "stomach")]
)
def test_real_closed_meshes(work, mesh, motion):
    """The real liver (inward normals, 4 components) and colon (48k vertices, genus 1)."""
    out = work / mesh
    r = animate(
        work,
        str(MESHES / mesh),
        "--motion",
        motion,
        "--controls",
        "auto",
        "--frames",
        "5",
        "--video",
        str(out / "v.mp4"),
        "--export-dir",
        str(out / "f"),
        "--metrics",
        str(out / "m.csv"),
        "--size",
        "160x120",
        "--controls-out",
        str(out / "used.mrk.json"),
        "--trajectory-out",
        str(out / "traj.csv"),
    )
    assert r.returncode == 0, r.stderr
    import jsonschema

    from medideform.io.controls import read_controls

    schema = json.loads((MESHES.parent / "schemas" / "markups-schema-v1.0.3.json").read_text())
    jsonschema.Draft7Validator(schema).validate(json.loads((out / "used.mrk.json").read_text()))
    used = read_controls(out / "used.mrk.json")
    assert used.n > 8  # the hull and the motion's suggested controls
    with open(out / "traj.csv", newline="") as fh:
        traj = list(csv.DictReader(fh))
    assert len(traj) == 5 * used.n and [t["label"] for t in traj[: used.n]] == used.labels
    assert ffprobe(out / "v.mp4") == (5, 160, 120)
    period = {"breathing": 4.0, "stomach": 20.0}[motion]
    assert duration(out / "v.mp4") == pytest.approx(period, abs=1e-3)  # real time
    tree = ET.parse(out / "f" / "frame.pvd")
    sets = tree.getroot().findall(".//DataSet")
    times = [float(d.get("timestep")) for d in sets]
    assert len(sets) == 5 and times == sorted(times) and times[0] == 0.0
    np.testing.assert_allclose(times, np.arange(5) * period / 5)  # seconds
    arrays = [point_arrays(out / "f" / d.get("file")) for d in sets]
    rest = arrays[0]["points"] - arrays[0]["displacement"]
    for a in arrays:  # every frame's displacement is from the same rest pose, in mm
        np.testing.assert_allclose(a["points"] - a["displacement"], rest, rtol=0, atol=1e-9)
        np.testing.assert_allclose(np.linalg.norm(a["Normals"], axis=1), 1.0, atol=1e-5)
    if motion == "breathing":  # starts at rest
        assert np.abs(arrays[0]["displacement"]).max() < 1e-9
    frames = [read_vtp(out / "f" / d.get("file")) for d in sets]
    assert len({f[0].shape for f in frames}) == 1 and len({f[1] for f in frames}) == 1
    assert max(np.abs(f[0] - frames[0][0]).max() for f in frames) > 0.5  # it moves (mm)
    with open(out / "m.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 5 and all(float(row["volume_ml"]) > 1 for row in rows)


def test_real_open_atrium_blank_volumes_capped_ejection_fraction(work):
    out = work / "atrium"
    r = animate(
        work,
        str(MESHES / "left_atrium_ls-prior.ply"),
        "--motion",
        "heartbeat",
        "--controls",
        "auto",
        "--frames",
        "6",
        "--video",
        str(out / "v.mp4"),
        "--export-dir",
        str(out / "f"),
        "--metrics",
        str(out / "m.csv"),
        "--size",
        "320x240",
    )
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
    r = animate(
        work,
        str(MESHES / "left_atrium_ls-prior.ply"),
        "--motion",
        "heartbeat",
        "--set",
        "ejection_fraction=0.85",
        "--frames",
        "4",
    )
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
    r = animate(
        work,
        str(work / "beat.mdf.json"),
        "--frames",
        "4",
        "--metrics",
        str(out / "m.csv"),
        "--progress-lines",
    )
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
    r = animate(
        work,
        str(work / "ball.vtp"),
        "--motion",
        "breathing",
        "--controls",
        str(tmp_path / "pts.mrk.json"),
        "--frames",
        "3",
        "--metrics",
        str(tmp_path / "m.csv"),
    )
    assert r.returncode == 0, r.stderr
    assert "12 controls" in r.stdout
    with open(tmp_path / "m.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert float(rows[1]["max_displacement_mm"]) > 0.1


@pytest.mark.parametrize(
    "args, expect",
    [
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
    ],
)
def test_bad_inputs_exit_2_with_one_line_and_no_files(work, tmp_path, args, expect):
    out = tmp_path / "out"
    out.mkdir()
    r = animate(
        work,
        str(work / "ball.vtp"),
        *args,
        "--video",
        str(out / "v.mp4"),
        "--export-dir",
        str(out / "f"),
        "--metrics",
        str(out / "m.csv"),
        timeout=120,
    )
    assert r.returncode == 2, r.stderr
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in r.stderr
    assert expect in err[0]
    assert all_files(out) == [] and not (out / "f").exists()


def test_gif_frame_rate_checked_before_anything(work, tmp_path):
    r = animate(
        work,
        str(work / "ball.vtp"),
        "--motion",
        "heartbeat",
        "--fps",
        "60",
        "--video",
        str(tmp_path / "v.gif"),
        timeout=120,
    )
    assert r.returncode == 2 and "GIF" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert "phase weights" not in r.stdout and all_files(tmp_path) == []


def test_bad_video_suffix_and_missing_mesh(work, tmp_path):
    r = animate(
        work,
        str(work / "ball.vtp"),
        "--motion",
        "heartbeat",
        "--video",
        str(tmp_path / "v.avi"),
        timeout=120,
    )
    assert r.returncode == 2 and ".mp4" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    r = animate(work, str(tmp_path / "nothing.stl"), "--motion", "heartbeat", timeout=120)
    assert r.returncode == 2 and "nothing.stl" in r.stderr
    assert all_files(tmp_path) == []


def test_ctrl_c_leaves_no_half_written_files(work, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    cmd = [
        sys.executable,
        "-m",
        "medideform",
        "animate",
        str(work / "ball.vtp"),
        "--motion",
        "heartbeat",
        "--frames",
        "3000",
        "--cycles",
        "20",
        "--video",
        str(out / "v.mp4"),
        "--export-dir",
        str(out / "f"),
        "--metrics",
        str(out / "m.csv"),
        "--size",
        "160x120",
        "--progress-lines",
        "--cache-dir",
        str(work / "cache"),
    ]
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


# ------------------------------------------------------------------ video in real time
@pytest.mark.parametrize(
    "motion, args, video, frames, seconds, speed",
    [
        # The example: 20 samples of the 4 s breathing cycle played over 4 s (was 0.67 s).
        ("breathing", ["--frames", "20"], "v.mp4", 20, 4.0, 1.0),
        ("breathing", ["--frames", "20"], "v.gif", 20, 4.0, 1.0),
        ("heartbeat", ["--frames", "7", "--cycles", "2"], "v.mp4", 7, 2 * 60 / 72, 1.0),
        ("heartbeat", ["--fps", "12", "--cycles", "3"], "v.gif", 30, 3 * 60 / 72, 1.0),
        ("breathing", ["--fps", "10", "--speed", "2"], "v.mp4", 20, 2.0, 2.0),
        ("breathing", ["--frames", "10", "--speed", "0.5"], "v.mp4", 10, 8.0, 0.5),
    ],
)
def test_video_lasts_cycles_times_period_over_speed(
    work, tmp_path, motion, args, video, frames, seconds, speed
):
    """Decoded by ffprobe: the clip's length, its frame count, and when each frame shows."""
    out = tmp_path / "out"
    r = animate(
        work,
        str(work / "ball.vtp"),
        "--motion",
        motion,
        *args,
        "--video",
        str(out / video),
        "--metrics",
        str(out / "m.csv"),
        "--export-dir",
        str(out / "f"),
        "--size",
        "96x64",
    )
    assert r.returncode == 0, r.stderr
    path = out / video
    # GIF delays are whole centiseconds: the sum is within half of one of the clip.
    tol = 0.005 + 1e-9 if video.endswith(".gif") else 1e-3
    assert abs(duration(path) - seconds) <= tol
    assert ffprobe(path)[0] == frames
    with open(out / "m.csv", newline="") as fh:
        csv_times = np.array([float(row["time_s"]) for row in csv.DictReader(fh)])
    pvd = ET.parse(out / "f" / "frame.pvd").getroot().findall(".//DataSet")
    pvd_times = np.array([float(d.get("timestep")) for d in pvd])
    # The time burned into frame k is the motion time of sample k (the CSV's and the .pvd's),
    # and frame k is shown at that time divided by the speed.
    np.testing.assert_allclose(
        pvd_times, np.arange(frames) * seconds * speed / frames, rtol=1e-12, atol=1e-12
    )
    np.testing.assert_allclose(csv_times, pvd_times, rtol=1e-5)  # the CSV keeps 6 digits
    shown = frame_clock(path)
    assert len(shown) == frames
    np.testing.assert_allclose(shown * speed, pvd_times, atol=(tol + 1e-3) * speed)
    assert f"video {seconds:.4g} s" in r.stdout


def test_time_label_states_the_speed():
    from medideform.render.scene import time_label

    assert time_label(2.0) == "t = 2.00 s"
    assert time_label(2.0, 0.5) == "t = 2.00 s (0.5x speed)"


def test_help_says_which_motions_start_at_rest(work):
    """The help's claim is checked against every built-in motion's pose at t = 0."""
    from medideform.cli.animate import REST_POSE_NOTE, STARTS_AT_REST
    from medideform.session import Session

    r = subprocess.run(
        [sys.executable, "-m", "medideform", "animate", "--help"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0
    assert " ".join(REST_POSE_NOTE.split()[:6]) in " ".join(r.stdout.split())
    s = Session(cache_dir=work / "cache")
    s.open_mesh(work / "ball.vtp")
    for name in s.motion_names():
        s.set_motion(name)
        s.use_suggested_controls()
        at_rest = np.abs(s.controls_at(0.0) - s.controls.points).max() < 1e-9
        assert at_rest == (name in STARTS_AT_REST), name
        assert name in REST_POSE_NOTE


# ------------------------------------------------------------------ files to reopen
def test_controls_and_trajectory_out(work, tmp_path):
    """The controls used (auto) as Slicer markups, valid against Slicer's schema, and their
    positions per frame; the VTP frames' displacement is points minus the rest mesh."""
    import jsonschema

    from medideform.io.controls import read_controls
    from medideform.session import Session

    out = tmp_path / "out"
    r = animate(
        work,
        str(work / "ball.vtp"),
        "--motion",
        "breathing",
        "--frames",
        "6",
        "--controls-out",
        str(out / "used.mrk.json"),
        "--trajectory-out",
        str(out / "traj.csv"),
        "--export-dir",
        str(out / "f"),
    )
    assert r.returncode == 0, r.stderr
    assert f"wrote {out / 'used.mrk.json'}" in r.stdout and f"wrote {out / 'traj.csv'}" in r.stdout
    schema = json.loads((MESHES.parent / "schemas" / "markups-schema-v1.0.3.json").read_text())
    doc = json.loads((out / "used.mrk.json").read_text())
    jsonschema.Draft7Validator(schema).validate(doc)
    used = read_controls(out / "used.mrk.json")
    s = Session(cache_dir=work / "cache")
    s.open_mesh(work / "ball.vtp")
    s.set_motion("breathing")
    s.use_suggested_controls()
    assert used == s.controls  # auto controls included, hull flags kept
    with open(out / "traj.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["time_s", "label", "x_mm", "y_mm", "z_mm"]
    assert len(rows) == 1 + 6 * used.n
    pvd = ET.parse(out / "f" / "frame.pvd").getroot().findall(".//DataSet")
    times = [float(d.get("timestep")) for d in pvd]
    body = rows[1:]
    for k, t in enumerate(times):
        block = body[k * used.n : (k + 1) * used.n]
        assert {float(row[0]) for row in block} == {t}
        assert [row[1] for row in block] == used.labels
        got = np.array([[float(v) for v in row[2:]] for row in block])
        np.testing.assert_allclose(got, s.controls_at(t), rtol=0, atol=1e-12)
        if k == 0:
            np.testing.assert_array_equal(got, used.points)  # breathing starts at rest
        frame = point_arrays(out / "f" / pvd[k].get("file"))
        np.testing.assert_allclose(
            frame["displacement"], frame["points"] - s.rest_points, rtol=0, atol=1e-9
        )
    moved = np.abs(
        np.array([[float(v) for v in row[2:]] for row in body[3 * used.n : 4 * used.n]])
        - used.points
    ).max()
    assert moved > 0.5  # mm: the controls move


def test_stl_series_has_a_time_index_in_seconds(work, tmp_path):
    import pyvista as pv

    out = tmp_path / "out"
    r = animate(
        work,
        str(work / "ball.vtp"),
        "--motion",
        "heartbeat",
        "--frames",
        "5",
        "--export-dir",
        str(out),
        "--format",
        "stl",
    )
    assert r.returncode == 0, r.stderr
    index = out / "frame.stl.series"
    assert f"wrote {index}" in r.stdout
    reader = pv.get_reader(str(index))
    np.testing.assert_allclose(reader.time_values, np.arange(5) * (60 / 72) / 5)
    assert sorted(p.name for p in out.iterdir()) == [
        "frame.stl.series",
        *(f"frame_{k:04d}.stl" for k in range(5)),
    ]


def _two_lists(path: Path) -> None:
    from medideform.io.controls import MARKUPS_SCHEMA_URL

    def lst(name, pts, status):
        return {
            "type": "Fiducial",
            "name": name,
            "coordinateSystem": "LPS",
            "controlPoints": [
                {"label": f"{name}{i}", "position": p, "positionStatus": st}
                for i, (p, st) in enumerate(zip(pts, status, strict=True))
            ],
        }

    doc = {
        "@schema": MARKUPS_SCHEMA_URL.replace("v1.0.3", "v1.1.0"),
        "markups": [
            lst("A", [[0.0, 0.0, 12.0]], ["defined"]),
            lst(
                "B",
                [[0.0, 0.0, 12.0], [0, 0, 0], [10.0, 0.0, 0.0]],
                ["defined", "missing", "defined"],
            ),
        ],
    }
    path.write_text(json.dumps(doc))


def test_markups_index_and_missing_points(work, tmp_path):
    _two_lists(tmp_path / "two.mrk.json")
    out = tmp_path / "out"
    out.mkdir()
    r = animate(
        work,
        str(work / "ball.vtp"),
        "--motion",
        "breathing",
        "--controls",
        str(tmp_path / "two.mrk.json"),
        "--frames",
        "3",
        "--metrics",
        str(out / "m.csv"),
    )
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
    assert "2 markups lists" in r.stderr and "--markups-index" in r.stderr
    assert list(out.iterdir()) == []
    r = animate(
        work,
        str(work / "ball.vtp"),
        "--motion",
        "breathing",
        "--controls",
        str(tmp_path / "two.mrk.json"),
        "--markups-index",
        "1",
        "--frames",
        "3",
        "--metrics",
        str(out / "m.csv"),
        "--controls-out",
        str(out / "used.mrk.json"),
    )
    assert r.returncode == 0, r.stderr
    warnings = [ln for ln in r.stderr.splitlines() if "warning" in ln]
    assert len(warnings) == 1 and "missing" in warnings[0] and "B1" in warnings[0]
    from medideform.io.controls import read_controls

    used = read_controls(out / "used.mrk.json")
    assert [lb for lb, h in zip(used.labels, used.is_hull, strict=True) if not h] == ["B0", "B2"]
    assert "10 controls" in r.stdout  # 8 hull + the 2 placed points of list 1


@pytest.mark.parametrize(
    "extra, expect",
    [
        (["--frames", "20", "--fps", "10"], "--fps and --frames"),
        (["--frames", "300"], "at most 240"),  # 360 fps over the 0.83 s heartbeat
        (["--speed", "0"], "--speed"),
        (["--controls-out", "c.txt"], ".mrk.json"),
        (["--trajectory-out", "t.json"], ".csv"),
        (["--trajectory-out", "m.csv"], "another output"),
        (["--controls-out", "m.csv"], "another output"),
        (["--markups-index", "1"], "--markups-index"),
    ],
)
def test_new_options_checked_before_anything_is_written(work, tmp_path, extra, expect):
    out = tmp_path / "out"
    out.mkdir()
    extra = [str(out / a) if a.endswith((".txt", ".json", ".csv")) else a for a in extra]
    r = animate(
        work,
        str(work / "ball.vtp"),
        "--motion",
        "heartbeat",
        *extra,
        "--video",
        str(out / "v.mp4"),
        "--export-dir",
        str(out / "f"),
        "--metrics",
        str(out / "m.csv"),
        timeout=120,
    )
    assert r.returncode == 2, r.stderr
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in r.stderr and expect in err[0]
    assert "phase weights" not in r.stdout
    assert all_files(out) == []


def test_controls_out_never_over_the_controls_read(work, tmp_path):
    from medideform.io.controls import ControlPoints, write_controls

    path = tmp_path / "pts.mrk.json"
    write_controls(path, ControlPoints(np.array([[0.0, 0.0, 12.0]]), ["a"]))
    before = path.read_bytes()
    r = animate(
        work,
        str(work / "ball.vtp"),
        "--motion",
        "breathing",
        "--controls",
        str(path),
        "--controls-out",
        str(path),
        "--frames",
        "2",
        timeout=120,
    )
    assert r.returncode == 2 and "input" in r.stderr and "--controls file" in r.stderr
    assert path.read_bytes() == before
