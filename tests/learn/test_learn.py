"""Learning a motion from a 4D series: a known motion recovered, the real bivme heart fitted and
replayed through ``animate`` (files read back with VTK), volume curves compared, and a
transfer onto the bundled heart. Everything runs through the real command line (in process)."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from medideform.cli import main
from medideform.core import hull_points, s_celestial_weights
from medideform.io.controls import ControlPoints, read_controls, write_controls
from medideform.io.series import write_frame_series
from medideform.learn import fit as fitmod
from medideform.learn import motionfile, transfer
from medideform.learn.series import read_series
from medideform.metrics import VolumeMeter, ejection_fraction

REPO = Path(__file__).resolve().parents[2]
BIVME = REPO / "tests" / "data" / "4d" / "bivme-patient1"
HEART = REPO / "datasets_synthetic" / "heart.vtp"
N_FRAMES = 25


def surface(name: str) -> list[Path]:
    return [BIVME / f"patient1_{name}_{k:03d}.vtk" for k in range(N_FRAMES)]


def read_vtp(path: Path) -> np.ndarray:
    from vtkmodules.util.numpy_support import vtk_to_numpy
    from vtkmodules.vtkIOXML import vtkXMLPolyDataReader

    r = vtkXMLPolyDataReader()
    r.SetFileName(str(path))
    r.Update()
    return vtk_to_numpy(r.GetOutput().GetPoints().GetData()).astype(np.float64)


def capped_ml(meter: VolumeMeter, frames) -> np.ndarray:
    return np.array([meter.capped_volume_mm3(x) / 1000.0 for x in frames])


@pytest.fixture(scope="module")
def lv():
    return read_series(surface("LV_ENDOCARDIAL"))


@pytest.fixture(scope="module")
def learned_lv(tmp_path_factory, lv):
    out = tmp_path_factory.mktemp("lv") / "lv.json"
    assert main(["learn", *map(str, surface("LV_ENDOCARDIAL")), "--out", str(out)]) == 0
    return out, json.loads(out.read_text())


# --------------------------------------------------------------------------- a known motion
def known_series(lv, tmp_path: Path):
    """Frames made by moving 12 free controls along known periodic paths."""
    rest = lv.frames[0]
    free = fitmod.candidate_controls(rest, lv.faces, 12)
    controls, is_hull = fitmod.with_hull(rest, free)
    w = s_celestial_weights(rest, controls)
    rng = np.random.default_rng(7)
    amp = rng.normal(scale=4.0, size=(12, 3))
    phase = rng.uniform(0, 2 * math.pi, size=(12, 3))
    n = 12
    traj = np.repeat(controls[None], n, axis=0)
    for k in range(n):
        a = 2 * math.pi * k / n
        traj[k, 8:] += amp * (np.sin(a + phase) - np.sin(phase))
    frames = np.einsum("in,fnc->fic", w, traj)
    write_frame_series(tmp_path / "series", frames, lv.faces, np.arange(n) / n)
    return controls, is_hull, traj, frames


def test_a_known_motion_is_recovered_from_its_series(lv, tmp_path, capsys):
    controls, is_hull, traj, frames = known_series(lv, tmp_path)
    ctl = tmp_path / "known.mrk.json"
    write_controls(
        ctl,
        ControlPoints(
            controls, [f"H{i + 1}" for i in range(8)] + [f"P{i + 1}" for i in range(12)], is_hull
        ),
    )
    out = tmp_path / "known.json"
    assert (
        main(
            [
                "learn",
                str(tmp_path / "series" / "frame.pvd"),
                "--controls",
                str(ctl),
                "--smooth",
                "0",
                "--period",
                "2",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    doc = json.loads(out.read_text())
    got = motionfile.parse(doc)
    diag = fitmod.diagonal(frames[0])
    assert got.period_s == 2.0 and got.n_frames == 12
    np.testing.assert_allclose(got.controls, controls, atol=1e-6)
    # The same controls reproduce the frames exactly, so the trajectory itself comes back.
    assert np.abs(got.trajectory - traj).max() < 1e-4 * diag
    assert max(doc["fit"]["max_error"]) < 1e-6
    # Other controls (auto) reproduce the same series within the default target.
    out2 = tmp_path / "auto.json"
    assert main(["learn", str(tmp_path / "series"), "--out", str(out2)]) == 0
    fit = json.loads(out2.read_text())["fit"]
    assert fit["worst_mean_error"] <= fitmod.DEFAULT_TARGET_ERROR
    assert fit["worst_max_error"] <= fitmod.MAX_ERROR_FACTOR * fitmod.DEFAULT_TARGET_ERROR
    printed = capsys.readouterr().out
    assert "worst frame: mean" in printed and "mm" in printed


def test_smoothing_keeps_frame_0_at_rest_and_costs_little(lv):
    rest = lv.frames[0]
    v, hull = fitmod.with_hull(rest, fitmod.candidate_controls(rest, lv.faces, 24))
    w = s_celestial_weights(rest, v)
    exact = fitmod.fit_controls(lv.frames, v, hull, smooth=0.0, weights=w)
    smooth = fitmod.fit_controls(lv.frames, v, hull, smooth=1.0, weights=w)
    for fit in (exact, smooth):
        np.testing.assert_array_equal(fit.trajectory[0], v)

    # Smoothing trades a little error for a calmer trajectory (smaller second differences).
    def roughness(t):
        return np.abs(np.roll(t, 1, 0) - 2 * t + np.roll(t, -1, 0)).sum()

    assert roughness(smooth.trajectory) < roughness(exact.trajectory)
    assert exact.worst()[0] <= smooth.worst()[0] < 1.5 * exact.worst()[0]


# --------------------------------------------------------------------------- the real heart
def test_bivme_lv_fit_reaches_the_targets(learned_lv, lv):
    _, doc = learned_lv
    fit = doc["fit"]
    print("\nbivme LV sweep (free controls: worst-frame mean, max, fractions of the diagonal):")
    for row in fit["sweep"]:
        print(
            f"  {row['free_controls']:3d}: {100 * row['mean_error']:.2f} %  "
            f"{100 * row['max_error']:.2f} %"
        )
    assert max(fit["mean_error"]) <= 0.01 and max(fit["max_error"]) <= 0.04
    means = [row["mean_error"] for row in fit["sweep"]]
    assert means == sorted(means, reverse=True) and len(means) >= 2  # more controls, less error
    assert abs(fit["measured_ef_pct"] - fit["replayed_ef_pct"]) <= 3.0
    assert doc["source"]["vertices"] == len(lv.frames[0])


def test_bivme_replay_through_animate_matches_each_frame(learned_lv, lv, tmp_path, capsys):
    path, doc = learned_lv
    out = tmp_path / "replay"
    assert (
        main(
            [
                "animate",
                str(surface("LV_ENDOCARDIAL")[0]),
                "--motion",
                "learned",
                "--set",
                f"file={path}",
                "--frames",
                str(N_FRAMES),
                "--export-dir",
                str(out),
                "--cache-dir",
                str(tmp_path / "cache"),
            ]
        )
        == 0
    )
    assert f"{len(doc['controls']['points'])} controls" in capsys.readouterr().out
    files = sorted(out.glob("frame_*.vtp"))
    assert len(files) == N_FRAMES
    replay = np.stack([read_vtp(f) for f in files])
    diag = fitmod.diagonal(lv.frames[0])
    err = np.linalg.norm(replay - lv.frames, axis=2) / diag
    # Frame k of the replay is series frame k, vertex for vertex (order kept).
    np.testing.assert_allclose(err.mean(axis=1), doc["fit"]["mean_error"], atol=1e-5)
    assert err.mean(axis=1).max() <= 0.01 and err.max() <= 0.04
    assert err[0].max() < 1e-6  # frame 0 is the rest mesh
    meter = VolumeMeter(lv.faces, len(lv.frames[0]))
    measured, replayed = capped_ml(meter, lv.frames), capped_ml(meter, replay)
    ef_m, ef_r = ejection_fraction(measured), ejection_fraction(replayed)
    corr = float(np.corrcoef(measured, replayed)[0, 1])
    print(
        f"\nLV cavity (valves capped): measured EF {ef_m:.1f} %, replayed EF {ef_r:.1f} %, "
        f"volume curves r = {corr:.5f}"
    )
    print("  measured ml:", " ".join(f"{v:.1f}" for v in measured))
    print("  replayed ml:", " ".join(f"{v:.1f}" for v in replayed))
    assert abs(ef_m - ef_r) <= 3.0 and corr > 0.999


def test_learned_motion_plays_like_a_motion(learned_lv):
    from medideform.plugins import get_motion

    path, doc = learned_lv
    motion = get_motion("learned")
    params = motion.validate({"file": str(path)})
    got = motionfile.parse(doc)
    rest, hull, _ = motion.own_controls(params)
    period = motion.period(params)
    assert period == got.period_s
    for k in (0, 7, 24):
        np.testing.assert_allclose(
            motion.positions(rest, hull, k * period / N_FRAMES, params),
            got.trajectory[k],
            atol=1e-9,
        )
    # Loops, half amplitude halves the displacement, rate sets the period.
    t = 0.37 * period
    np.testing.assert_allclose(
        motion.positions(rest, hull, t, params),
        motion.positions(rest, hull, t + period, params),
        atol=1e-9,
    )
    half = motion.validate({"file": str(path), "amplitude": "0.5"})
    np.testing.assert_allclose(
        motion.positions(rest, hull, t, half) - rest,
        0.5 * (motion.positions(rest, hull, t, params) - rest),
        atol=1e-9,
    )
    assert motion.period(motion.validate({"file": str(path), "rate": "75"})) == pytest.approx(0.8)


# --------------------------------------------------------------------------- transfer
def test_transfer_onto_the_bundled_heart_keeps_the_volume_curve(tmp_path, capsys):
    epi = tmp_path / "epi.json"
    assert main(["learn", *map(str, surface("EPICARDIAL")), "--out", str(epi)]) == 0
    measured = np.array(json.loads(epi.read_text())["fit"]["measured_volume_ml"])
    heart = tmp_path / "heart.json"
    assert main(["transfer", str(epi), str(HEART), "--out", str(heart)]) == 0
    assert "by a similarity (automatic landmarks" in capsys.readouterr().out
    metrics = tmp_path / "heart.csv"
    assert (
        main(
            [
                "animate",
                str(HEART),
                "--motion",
                "learned",
                "--set",
                f"file={heart}",
                "--frames",
                str(N_FRAMES),
                "--metrics",
                str(metrics),
                "--cache-dir",
                str(tmp_path / "cache"),
            ]
        )
        == 0
    )
    with metrics.open() as fh:
        vols = np.array([float(r["volume_ml"]) for r in csv.DictReader(fh)])
    corr = float(np.corrcoef(measured, vols)[0, 1])
    print(
        f"\nbundled heart with the patient's epicardial motion: volume {vols.min():.0f}.."
        f"{vols.max():.0f} ml, correlation with the patient's curve r = {corr:.4f}"
    )
    assert corr > 0.98
    assert np.argmin(vols) == np.argmin(measured)  # end-systole at the same frame
    assert abs(vols[0] - vols.max()) < 0.02 * vols.max()  # frame 0 is (near) end-diastole


def test_transfer_with_landmark_files_equals_the_same_landmarks_automatic(tmp_path):
    from medideform.io.meshes import load_mesh

    target = load_mesh(HEART).points
    marks = {
        "src": transfer.auto_landmarks(read_series(surface("LV_ENDOCARDIAL")).frames[0]),
        "dst": transfer.auto_landmarks(target),
    }
    files = {}
    for key, lm in marks.items():
        files[key] = tmp_path / f"{key}.mrk.json"
        pts = np.array([lm[k] for k in transfer.AUTO_LANDMARKS])
        write_controls(files[key], ControlPoints(pts, list(transfer.AUTO_LANDMARKS)))
    src = read_controls(files["src"])
    dst = read_controls(files["dst"])
    # Pairing is by label, so another order in the target file changes nothing.
    shuffled = ControlPoints(dst.points[::-1], dst.labels[::-1])
    a, b = transfer.pair_markups(src.labels, src.points, shuffled.labels, shuffled.points)
    m_files = transfer.fit_map(a, b, "affine")
    m_auto = transfer.fit_map(*transfer.landmark_arrays(marks["src"], marks["dst"]), "affine")
    np.testing.assert_allclose(m_files.linear, m_auto.linear, atol=1e-6)
    assert m_files.rms < 1.0 * fitmod.diagonal(target) / 50


def test_fit_map_recovers_a_known_similarity_and_affine():
    rng = np.random.default_rng(3)
    src = rng.normal(size=(6, 3)) * 30
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    sim = 1.3 * q
    m = transfer.fit_map(src, src @ sim.T + [5, -2, 9], "similarity")
    np.testing.assert_allclose(m.linear, sim, atol=1e-9)
    aff = sim @ np.diag([1.0, 0.7, 1.4])
    m = transfer.fit_map(src, src @ aff.T + 1.0, "affine")
    np.testing.assert_allclose(m.linear, aff, atol=1e-9)
    with pytest.raises(ValueError, match="collinear"):
        transfer.fit_map(np.outer(np.arange(4), [1, 2, 3]), np.outer(np.arange(4), [1, 2, 3]))


# --------------------------------------------------------------------------- user errors
def one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("medideform: error: "), err
    return err[0]


def test_frames_with_other_vertices_are_refused_naming_the_frame(tmp_path, capsys):
    files = surface("LV_ENDOCARDIAL")[:3] + [surface("RV_ENDOCARDIAL")[3]]
    out = tmp_path / "m.json"
    assert main(["learn", *map(str, files), "--out", str(out)]) == 2
    line = one_line_error(capsys)
    assert "frame 3 (patient1_RV_ENDOCARDIAL_003.vtk) has 1876 vertices" in line
    assert not out.exists()
    assert main(["learn", str(BIVME), "--out", str(out)]) == 2
    assert "holds 3 series" in one_line_error(capsys)
    assert main(["learn", *map(str, files[:2]), "--out", str(files[0])]) == 2
    assert "--out" in one_line_error(capsys)
    assert main(["learn", *map(str, files[:2]), "--smooth", "-1", "--out", str(out)]) == 2
    assert "--smooth" in one_line_error(capsys)


def test_a_learned_motion_on_another_mesh_asks_for_a_transfer(learned_lv, tmp_path, capsys):
    path, _ = learned_lv
    assert (
        main(
            [
                "animate",
                str(HEART),
                "--motion",
                "learned",
                "--set",
                f"file={path}",
                "--frames",
                "2",
                "--metrics",
                str(tmp_path / "m.csv"),
            ]
        )
        == 2
    )
    assert "medideform transfer" in one_line_error(capsys)
    assert not (tmp_path / "m.csv").exists()
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"format": "something else"}))
    assert (
        main(
            ["animate", str(HEART), "--motion", "learned", "--set", f"file={bad}", "--frames", "2"]
        )
        == 2
    )
    assert "not a learned motion" in one_line_error(capsys)


def test_hull_points_enclose_the_candidates(lv):
    rest = lv.frames[0]
    cands = fitmod.candidate_controls(rest, lv.faces, 96)
    box = hull_points(rest)
    assert (cands > box.min(axis=0)).all() and (cands < box.max(axis=0)).all()


def test_the_fitting_modules_load_no_vtk_or_qt():
    import subprocess
    import sys

    code = (
        "import sys, medideform.learn.fit, medideform.learn.transfer, "
        "medideform.learn.motionfile, medideform.learn.run\n"
        "print(','.join(m for m in sys.modules if m.split('.')[0] in "
        "('vtk', 'vtkmodules', 'pyvista', 'PyQt5')))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


def test_transfer_cli_with_landmark_files(learned_lv, tmp_path, capsys):
    from medideform.io.meshes import load_mesh

    path, doc = learned_lv
    target = load_mesh(HEART).points
    files = []
    for key, lm in (("src", doc["source"]["landmarks"]), ("dst", transfer.auto_landmarks(target))):
        f = tmp_path / f"{key}.mrk.json"
        write_controls(
            f,
            ControlPoints(
                np.array([lm[k] for k in transfer.AUTO_LANDMARKS]), list(transfer.AUTO_LANDMARKS)
            ),
        )
        files.append(f)
    outs = {}
    for how, extra in (
        ("files", ["--source-landmarks", str(files[0]), "--target-landmarks", str(files[1])]),
        ("auto", []),
    ):
        outs[how] = tmp_path / f"{how}.json"
        assert (
            main(
                [
                    "transfer",
                    str(path),
                    str(HEART),
                    "--out",
                    str(outs[how]),
                    "--method",
                    "controls",
                    "--map",
                    "affine",
                    *extra,
                ]
            )
            == 0
        )
    assert "5 landmark pairs from files" in capsys.readouterr().out
    a, b = (json.loads(outs[k].read_text()) for k in ("files", "auto"))
    np.testing.assert_allclose(
        a["source"]["map"]["linear"], b["source"]["map"]["linear"], atol=1e-6
    )
    moved = motionfile.parse(a)
    # The target's own hull, the source's free controls mapped inside it.
    np.testing.assert_allclose(moved.controls[:8], hull_points(target))
    assert len(moved.controls) == len(doc["controls"]["points"])
    assert (
        main(
            [
                "transfer",
                str(path),
                str(HEART),
                "--out",
                str(tmp_path / "x.json"),
                "--source-landmarks",
                str(files[0]),
            ]
        )
        == 2
    )
    assert "give both --source-landmarks and --target-landmarks" in one_line_error(capsys)
    assert not (tmp_path / "x.json").exists()
