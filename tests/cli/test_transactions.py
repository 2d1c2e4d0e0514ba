"""Issue 9: outputs as transactions. Every conflict is refused in one line before anything is
written; a series replaces an older one in one step; SIGINT, SIGTERM, SIGHUP and SIGKILL in
the middle of a 120-frame export leave the old series intact (after SIGKILL at most a staging
folder, which the next run removes). All through a real ``medideform`` subprocess."""

from __future__ import annotations

import hashlib
import os
import shutil
import signal
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from medideform.io.atomic import STALE_MIN_AGE_S, TMP_PREFIX

FRAMES = 120


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    """A small closed mesh, its weights cached once for the module."""
    import pyvista as pv

    root = tmp_path_factory.mktemp("txn")
    ball = pv.Sphere(radius=20.0, theta_resolution=40, phi_resolution=40).triangulate().clean()
    ball.save(str(root / "ball.vtp"))
    r = run(root, "weights", str(root / "ball.vtp"), "--controls", "auto", "--motion", "breathing")
    assert r.returncode == 0, r.stderr
    return root


def run(
    work: Path, *args: str, cwd: Path | None = None, timeout: float = 300
) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "medideform", *args, "--cache-dir", str(work / "cache")]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=cwd)


def snapshot(folder: Path) -> dict[str, str]:
    """Relative path -> SHA-256 of every file under ``folder``."""
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def one_line_error(r: subprocess.CompletedProcess, *words: str) -> str:
    assert r.returncode == 2, (r.returncode, r.stderr)
    lines = [ln for ln in r.stderr.splitlines() if ln.startswith("medideform: error:")]
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    for w in words:
        assert w in lines[0], lines[0]
    return lines[0]


def check_series(folder: Path, frames: int) -> list[float]:
    """The .pvd lists exactly ``frames`` files, all present and readable by VTK with the same
    topology; returns the times."""
    from vtkmodules.vtkIOXML import vtkXMLPolyDataReader

    tree = ET.parse(folder / "frame.pvd")
    sets = tree.getroot().findall("./Collection/DataSet")
    assert len(sets) == frames
    cells = set()
    for ds in sets:
        r = vtkXMLPolyDataReader()
        r.SetFileName(str(folder / ds.get("file")))
        r.Update()
        cells.add(r.GetOutput().GetNumberOfCells())
    assert len(cells) == 1 and cells.pop() > 0
    listed = {ds.get("file") for ds in sets} | {"frame.pvd"}
    assert {p.name for p in folder.iterdir() if p.name.startswith("frame")} == listed
    return [float(ds.get("timestep")) for ds in sets]


# -------------------------------------------------------------------------------- planning
def test_output_over_an_input_or_another_output_is_refused(work, tmp_path):
    mesh = str(work / "ball.vtp")
    pts = tmp_path / "pts.csv"
    pts.write_text("label,x,y,z,hull\nA,1,2,3,0\n")
    before = snapshot(tmp_path)
    base = ["animate", mesh, "--motion", "breathing", "--frames", "4"]
    one_line_error(
        run(work, *base, "--controls", str(pts), "--metrics", str(pts)),
        "--metrics",
        "--controls file",
        "input",
    )
    one_line_error(
        run(
            work,
            *base,
            "--video",
            str(tmp_path / "out.mp4"),
            "--metrics",
            str(tmp_path / "out.mp4"),
        ),
        "--video",
        "--metrics",
        "same",
    )
    one_line_error(
        run(
            work,
            *base,
            "--export-dir",
            str(tmp_path / "s"),
            "--metrics",
            str(tmp_path / "s" / "frame.pvd"),
        ),
        "frame series",
    )
    one_line_error(run(work, *base, "--metrics", mesh), "the mesh")
    assert snapshot(tmp_path) == before


def test_a_frame_of_the_old_series_as_input_is_refused(work, tmp_path):
    """Re-animating frame 0 of a series into the same folder would replace the input."""
    s = tmp_path / "s"
    r = run(
        work,
        "animate",
        str(work / "ball.vtp"),
        "--motion",
        "breathing",
        "--frames",
        "3",
        "--export-dir",
        str(s),
    )
    assert r.returncode == 0, r.stderr
    before = snapshot(tmp_path)
    one_line_error(
        run(
            work,
            "animate",
            str(s / "frame_0000.vtp"),
            "--motion",
            "breathing",
            "--frames",
            "3",
            "--export-dir",
            str(s),
        ),
        "would replace the mesh",
    )
    assert snapshot(tmp_path) == before


def _in_namespace(script: str) -> list[str]:
    """A shell running ``script`` in a private mount namespace, where it may mount a
    read-only bind or a tiny tmpfs without touching the machine's mounts."""
    return ["unshare", "--user", "--map-root-user", "--mount", "sh", "-ec", script]


def _ns_run(work: Path, mount: str, folder: Path, *args: str) -> subprocess.CompletedProcess:
    cache = [] if args[0] == "convert" else ["--cache-dir", str(work / "cache")]
    cmd = " ".join(f"'{a}'" for a in [sys.executable, "-m", "medideform", *args, *cache])
    script = f"{mount}\nexec {cmd}"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    return subprocess.run(
        _in_namespace(script), capture_output=True, text=True, timeout=300, env=env
    )


def test_read_only_folder_is_refused_before_any_output(work, tmp_path):
    """Issue 9 cases 7 and 8: ``--metrics ro/m.csv`` used to fail only after the video and
    the series were written; ``--video``/``weights --out`` into ro/ gave a traceback."""
    ro = tmp_path / "ro"
    ro.mkdir()
    (ro / "keep.txt").write_text("mine")
    mount = f"mount --bind '{ro}' '{ro}'; mount -o remount,bind,ro '{ro}'"
    mesh = str(work / "ball.vtp")
    cases = [
        (
            [
                "animate",
                mesh,
                "--motion",
                "breathing",
                "--frames",
                "4",
                "--video",
                str(tmp_path / "v.mp4"),
                "--export-dir",
                str(tmp_path / "s"),
                "--size",
                "64x48",
                "--metrics",
                str(ro / "m.csv"),
            ],
            "--metrics",
        ),
        (
            [
                "animate",
                mesh,
                "--motion",
                "breathing",
                "--frames",
                "4",
                "--size",
                "64x48",
                "--video",
                str(ro / "v.mp4"),
            ],
            "--video",
        ),
        (
            [
                "animate",
                mesh,
                "--motion",
                "breathing",
                "--frames",
                "4",
                "--export-dir",
                str(ro / "frames"),
            ],
            "--export-dir",
        ),
        (["weights", mesh, "--out", str(ro / "w.npy")], "--out"),
        (["convert", mesh, str(ro / "ball.stl")], "OUTPUT"),
    ]
    for args, flag in cases:
        before = snapshot(tmp_path)
        line = one_line_error(_ns_run(work, mount, ro, *args), flag, "Read-only")
        assert snapshot(tmp_path) == before, line


def test_full_folder_is_refused_with_the_estimate(work, tmp_path):
    """A folder on a 64 kB file system: refused up front with what the output needs."""
    full = tmp_path / "full"
    full.mkdir()
    mount = f"mount -t tmpfs -o size=64k tmpfs '{full}'"
    mesh = str(work / "ball.vtp")
    for args, flag in [
        (
            [
                "animate",
                mesh,
                "--motion",
                "breathing",
                "--frames",
                "400",
                "--export-dir",
                str(full / "frames"),
            ],
            "--export-dir",
        ),
        # 2400 frames at 30 fps (a video plays in real time: --frames would set the rate).
        (
            [
                "animate",
                mesh,
                "--motion",
                "breathing",
                "--cycles",
                "20",
                "--size",
                "640x480",
                "--video",
                str(full / "v.mp4"),
            ],
            "--video",
        ),
        (["weights", mesh, "--out", str(full / "w.npy")], "--out"),
    ]:
        line = one_line_error(_ns_run(work, mount, full, *args), flag, "need about", "free")
        print(line)
    assert list(full.iterdir()) == []  # the tmpfs was private; nothing reached the folder


def test_300k_control_points_refused_with_a_memory_estimate(work, tmp_path):
    """Issue 9 case 7: 300k control points asked for tens of GiB and crashed. Refused before
    the matrix is allocated, saying how much it would need."""
    import pyvista as pv

    big = pv.Sphere(radius=20.0, theta_resolution=400, phi_resolution=250).triangulate().clean()
    big.save(str(tmp_path / "big.vtp"))
    rng = np.random.default_rng(1)
    pts = rng.uniform(-10.0, 10.0, (300_000, 3))
    with open(tmp_path / "many.csv", "w") as fh:
        fh.write("label,x,y,z,hull\n")
        np.savetxt(
            fh,
            np.c_[np.arange(len(pts)), pts, np.zeros(len(pts))],
            delimiter=",",
            fmt=["P%d", "%.3f", "%.3f", "%.3f", "%d"],
        )
    n = big.n_points
    need_gib = n * (300_000 + 8) * 8 / 1024**3
    # The control-point cap (2000) refuses first, and says what the matrix would have needed.
    line = one_line_error(
        run(work, "weights", str(tmp_path / "big.vtp"), "--controls", str(tmp_path / "many.csv")),
        "too many",
        "GiB of memory",
    )
    print(f"\n{line}  (expected about {need_gib:.0f} GiB)")
    assert f"{need_gib:.1f} GiB" in line


# --------------------------------------------------------------------------------- signals
def _old_series(work: Path, out: Path) -> dict[str, str]:
    if out.exists():
        shutil.rmtree(out)
    r = run(
        work,
        "animate",
        str(work / "ball.vtp"),
        "--motion",
        "breathing",
        "--frames",
        str(FRAMES),
        "--export-dir",
        str(out),
        "--set",
        "amplitude=0.5",
    )
    assert r.returncode == 0, r.stderr
    check_series(out, FRAMES)
    return snapshot(out)


def _start_new_export(work: Path, out: Path) -> subprocess.Popen:
    cmd = [
        sys.executable,
        "-m",
        "medideform",
        "animate",
        str(work / "ball.vtp"),
        "--motion",
        "breathing",
        "--frames",
        str(FRAMES),
        "--export-dir",
        str(out),
        "--set",
        "amplitude=1.5",
        "--cache-dir",
        str(work / "cache"),
    ]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_mid_export(proc: subprocess.Popen, parent: Path, frames: int = 8) -> int:
    """Wait until the staging folder holds ``frames`` frames; returns how many it held."""
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()
        for stage in parent.glob(f"{TMP_PREFIX}*.stage"):
            n = len(list(stage.glob("frame_*.vtp")))
            if frames <= n < FRAMES:
                return n
        time.sleep(0.002)
    raise AssertionError("the export never started")


@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM", "SIGHUP", "SIGKILL"])
def test_signal_mid_export_keeps_the_old_series(work, tmp_path, sig):
    out = tmp_path / "series"
    old = _old_series(work, out)
    (tmp_path / "notes.txt").write_text("the user's")
    (out / "README").write_text("the user's too")
    old["README"] = hashlib.sha256(b"the user's too").hexdigest()
    proc = _start_new_export(work, out)
    held = _wait_mid_export(proc, tmp_path)
    proc.send_signal(getattr(signal, sig))
    _, err = proc.communicate(timeout=120)
    left = sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(TMP_PREFIX))
    after = snapshot(out)
    print(
        f"\n{sig} with {held} of {FRAMES} new frames staged: exit {proc.returncode}; "
        f"folder holds {'the old series intact' if after == old else 'something else'} "
        f"({len(after) - 2} frames + frame.pvd + README); leftovers beside it: {left}"
    )
    assert after == old, "the old series must be intact, .pvd and all"
    check_series(out, FRAMES)
    if sig == "SIGKILL":
        assert proc.returncode == -signal.SIGKILL
        assert len(left) <= 1 and all(n.endswith(".stage") for n in left)
        # The next run in the same folder removes the leftover it can prove is its own.
        time.sleep(STALE_MIN_AGE_S)
        r = run(
            work,
            "animate",
            str(work / "ball.vtp"),
            "--motion",
            "breathing",
            "--frames",
            "6",
            "--export-dir",
            str(out),
        )
        assert r.returncode == 0, r.stderr
        assert not [p for p in tmp_path.iterdir() if p.name.startswith(TMP_PREFIX)]
        check_series(out, 6)
        assert (out / "README").read_text() == "the user's too"
    else:
        assert proc.returncode == 128 + getattr(signal, sig), err
        assert "medideform: cancelled" in err and "Traceback" not in err
        assert left == [], "a caught signal cleans up like Ctrl-C"
    assert (tmp_path / "notes.txt").read_text() == "the user's"


def test_a_complete_export_replaces_the_old_series_and_keeps_other_files(work, tmp_path):
    out = tmp_path / "series"
    _old_series(work, out)
    (out / "README").write_text("mine")
    r = run(
        work,
        "animate",
        str(work / "ball.vtp"),
        "--motion",
        "breathing",
        "--frames",
        "7",
        "--export-dir",
        str(out),
        "--metrics",
        str(out / "m.csv"),
    )
    assert r.returncode == 0, r.stderr
    times = check_series(out, 7)
    assert len(times) == 7 and (out / "README").read_text() == "mine"
    assert (out / "m.csv").read_text().count("\n") == 8
    assert not [p for p in tmp_path.rglob(f"{TMP_PREFIX}*")]


# ------------------------------------------------------------------ malformed values (case 7)
def _session_with(work: Path, folder: Path, edit) -> Path:
    """A real session of the ball saved by the program, then edited as a user might."""
    import json

    from medideform.session import Session

    s = Session(cache_dir=False)
    s.open_mesh(work / "ball.vtp")
    s.set_motion("breathing")
    s.camera = {
        "position": [0.0, -120.0, 0.0],
        "focal_point": [0.0, 0.0, 0.0],
        "view_up": [0.0, 0.0, 1.0],
        "view_angle": 30.0,
    }
    path = folder / "s.mdf.json"
    s.save_session(path)
    doc = json.loads(path.read_text())
    edit(doc)
    path.write_text(json.dumps(doc))
    return path


@pytest.mark.parametrize(
    "case,edit,words",
    [
        (
            "load_options is a string",
            lambda d: d["extra"].__setitem__("load_options", "fast"),
            ["extra.load_options must be an object"],
        ),
        (
            "400-digit coordinate",
            lambda d: d["controls"]["points"][0].__setitem__(1, 10**400),
            ["controls.points must be finite"],
        ),
        (
            "400-digit motion parameter",
            lambda d: d["motion"]["params"].__setitem__("amplitude", 10**400),
            None,
        ),
    ],
)
def test_malformed_session_values_are_one_line(work, tmp_path, case, edit, words):
    path = _session_with(work, tmp_path, edit)
    before = snapshot(tmp_path)
    r = run(work, "weights", str(path))
    if words is None:  # a bad parameter is reset to its default, with a warning
        assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
        assert "medideform: warning: motion parameters reset to defaults" in r.stderr
    else:
        one_line_error(r, *words)
    assert snapshot(tmp_path) == before


def test_camera_view_angle_wide_is_ignored_with_a_warning(work, tmp_path):
    path = _session_with(work, tmp_path, lambda d: d["camera"].__setitem__("view_angle", "wide"))
    r = run(
        work,
        "animate",
        str(path),
        "--frames",
        "2",
        "--video",
        str(tmp_path / "v.mp4"),
        "--size",
        "64x48",
    )
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
    assert (
        "medideform: warning: the stored camera is ignored: view_angle 'wide' is not a "
        "number of degrees"
    ) in r.stderr
    assert (tmp_path / "v.mp4").stat().st_size > 0


@pytest.mark.parametrize(
    "markup,words",
    [
        (
            '{"markups":[{"type":"Fiducial","coordinateUnits":[],'
            '"controlPoints":[{"position":[1,2,3]}]}]}',
            ["coordinateUnits [] not supported"],
        ),
        (
            '{"markups":[{"type":"Fiducial","controlPoints":[{"position":[1,2,'
            + "9" * 400
            + "]}]}]}",
            ["control point 1 has a coordinate too large"],
        ),
        (
            '{"markups":[{"type":"Fiducial","coordinateUnits":{"a":1},'
            '"controlPoints":[{"position":[1,2,3]}]}]}',
            ["coordinateUnits", "not supported"],
        ),
    ],
)
def test_malformed_markups_values_are_one_line(work, tmp_path, markup, words):
    f = tmp_path / "c.mrk.json"
    f.write_text(markup)
    before = snapshot(tmp_path)
    one_line_error(run(work, "weights", str(work / "ball.vtp"), "--controls", str(f)), *words)
    one_line_error(
        run(
            work,
            "animate",
            str(work / "ball.vtp"),
            "--motion",
            "breathing",
            "--controls",
            str(f),
            "--metrics",
            str(tmp_path / "m.csv"),
        ),
        *words,
    )
    assert snapshot(tmp_path) == before


def test_mount_point_as_series_folder_is_refused_up_front(work, tmp_path):
    """Its staging folder would be on another file system: no one-step swap is possible."""
    mnt = tmp_path / "usb"
    mnt.mkdir()
    r = _ns_run(
        work,
        f"mount -t tmpfs tmpfs '{mnt}'",
        mnt,
        "animate",
        str(work / "ball.vtp"),
        "--motion",
        "breathing",
        "--frames",
        "3",
        "--export-dir",
        str(mnt),
        "--metrics",
        str(tmp_path / "m.csv"),
    )
    one_line_error(r, "--export-dir", "mount point")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["usb"]
