"""Units and patient space through the command line: the same organ in mm, cm and m, and in
LPS and RAS, gives the same metrics; exports come back in the input's unit and space, tagged.

The meshes are written by pyvista (not by us), untagged or tagged as 3D Slicer tags them; the
exports are read back with VTK's readers.
"""

from __future__ import annotations

import csv
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import pyvista as pv
from vtkmodules.util.numpy_support import vtk_to_numpy
from vtkmodules.vtkIOGeometry import vtkSTLReader
from vtkmodules.vtkIOXML import vtkXMLPolyDataReader

from medideform.cli import main
from medideform.io.meshes import load_mesh

ROOT = Path(__file__).resolve().parents[2]
LIVER = ROOT / "tests" / "data" / "meshes" / "liver_sofa.vtk"
HEART = ROOT / "datasets_synthetic" / "heart.vtp"
#: The unit round trip must agree to this (relative to each column's largest value).
RTOL = 1e-6


def _save(path: Path, points: np.ndarray, faces: np.ndarray, space: str | None = None) -> Path:
    poly = pv.PolyData(
        np.asarray(points, np.float64), faces=np.column_stack([np.full(len(faces), 3), faces])
    )
    if space is not None:
        poly.field_data["SPACE"] = np.array([space])  # as 3D Slicer tags a VTP
    poly.save(str(path))
    return path


def _csv(path: Path) -> tuple[list[str], np.ndarray]:
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    return rows[0], np.array([[float(v) if v else np.nan for v in r] for r in rows[1:]])


def _max_rel_diff(a: np.ndarray, b: np.ndarray) -> float:
    # Relative to each column's largest magnitude: the rest frame's displacement is ~1e-10 mm
    # of round-off, which has no meaningful relative difference of its own.
    scale = np.maximum(np.nanmax(np.abs(a), axis=0), 1e-300)
    return float(np.nanmax(np.abs(a - b) / scale))


def _animate(mesh: Path, out: Path, motion: str, *extra: str, cache: Path) -> None:
    code = main(
        [
            "animate",
            str(mesh),
            "--motion",
            motion,
            "--frames",
            "5",
            "--metrics",
            str(out),
            "--cache-dir",
            str(cache),
            *extra,
        ]
    )
    assert code == 0


def _vtp(path: Path):
    r = vtkXMLPolyDataReader()
    r.SetFileName(str(path))
    r.Update()
    poly = r.GetOutput()
    space = poly.GetFieldData().GetAbstractArray("SPACE")
    unit = poly.GetFieldData().GetAbstractArray("UNITS")
    return (
        vtk_to_numpy(poly.GetPoints().GetData()).astype(np.float64),
        space.GetValue(0),
        unit.GetValue(0),
    )


@pytest.mark.parametrize(
    ("source", "motion"),
    [(LIVER, "breathing"), (HEART, "heartbeat")],
    ids=["real liver", "synthetic heart"],
)
def test_the_same_organ_in_mm_cm_and_m_gives_the_same_csv(
    tmp_path: Path, source: Path, motion: str, capsys
) -> None:
    ref = load_mesh(source)
    cache = tmp_path / "cache"
    tables = {}
    for unit, scale in (("mm", 1.0), ("cm", 0.1), ("m", 0.001)):
        mesh = _save(tmp_path / f"organ_{unit}.vtp", ref.points * scale, ref.faces)
        capsys.readouterr()
        _animate(mesh, tmp_path / f"{unit}.csv", motion, cache=cache)
        err = capsys.readouterr().err
        notes = [ln for ln in err.splitlines() if "unit guessed" in ln]
        # A guess other than mm is announced once, on one line.
        assert len(notes) == (0 if unit == "mm" else 1), err
        if unit != "mm":
            assert f"unit guessed as {unit}" in notes[0] and "--unit" in notes[0]
        tables[unit] = _csv(tmp_path / f"{unit}.csv")
    head, mm = tables["mm"]
    assert "volume_ml" in head and "max_displacement_mm" in head
    for unit in ("cm", "m"):
        assert tables[unit][0] == head
        diff = _max_rel_diff(mm, tables[unit][1])
        print(f"{source.name} {motion}: max relative CSV difference mm vs {unit}: {diff:.2e}")
        assert diff <= RTOL, unit
    vol = head.index("volume_ml")
    # The liver holds ~1.48 L, the synthetic heart ~286 mL: millilitres, whatever the file's unit.
    assert mm[0, vol] == pytest.approx(ref.report.volume / 1000.0, rel=5e-6)  # 6 digits in the CSV
    assert np.nanmax(mm[:, head.index("max_displacement_mm")]) > 1.0  # a real motion, in mm


def test_a_ras_tagged_mirror_gives_the_same_metrics_and_mirrored_exports(tmp_path: Path) -> None:
    ref = load_mesh(LIVER)
    lps = _save(tmp_path / "liver_lps.vtp", ref.points, ref.faces)
    ras = _save(tmp_path / "liver_ras.vtp", ref.points * [-1.0, -1.0, 1.0], ref.faces, space="RAS")
    cache = tmp_path / "cache"
    _animate(
        lps, tmp_path / "lps.csv", "breathing", "--export-dir", str(tmp_path / "lps"), cache=cache
    )
    _animate(
        ras, tmp_path / "ras.csv", "breathing", "--export-dir", str(tmp_path / "ras"), cache=cache
    )
    _animate(
        ras,
        tmp_path / "ras2.csv",
        "breathing",
        "--export-dir",
        str(tmp_path / "ras_stl_lps"),
        "--format",
        "stl",
        "--export-space",
        "lps",
        "--export-unit",
        "cm",
        cache=cache,
    )
    head, a = _csv(tmp_path / "lps.csv")
    _, b = _csv(tmp_path / "ras.csv")
    diff = _max_rel_diff(a, b)
    print(f"RAS mirror: max relative CSV difference {diff:.2e}")
    assert diff <= 1e-9
    lps_frames = sorted((tmp_path / "lps").glob("*.vtp"))
    ras_frames = sorted((tmp_path / "ras").glob("*.vtp"))
    stl_frames = sorted((tmp_path / "ras_stl_lps").glob("*.stl"))
    assert len(lps_frames) == len(ras_frames) == len(stl_frames) == 5
    worst = 0.0
    for fl, fr, fs in zip(lps_frames, ras_frames, stl_frames, strict=True):
        pl, space_l, unit_l = _vtp(fl)
        pr, space_r, unit_r = _vtp(fr)
        assert (space_l, unit_l, space_r, unit_r) == ("LPS", "mm", "RAS", "mm")
        worst = max(worst, float(np.abs(pr - pl * [-1.0, -1.0, 1.0]).max()))
        r = vtkSTLReader()
        r.SetFileName(str(fs))
        r.Update()
        assert r.GetHeader().endswith("UNITS=cm SPACE=LPS")
        ps = vtk_to_numpy(r.GetOutput().GetPoints().GetData()).astype(np.float64)
        np.testing.assert_allclose(ps.min(axis=0), pl.min(axis=0) / 10.0, atol=1e-4)
        np.testing.assert_allclose(ps.max(axis=0), pl.max(axis=0) / 10.0, atol=1e-4)
    print(f"RAS mirror: largest |RAS frame - mirrored LPS frame| {worst:.2e} mm")
    assert worst <= 1e-9
    # Frame 2 of a breathing liver has moved: the mirror is checked on a deformed shape.
    assert np.abs(_vtp(lps_frames[2])[0] - ref.points).max() > 1.0


def test_info_and_convert_state_their_units(tmp_path: Path) -> None:
    ref = load_mesh(LIVER)
    cm = _save(tmp_path / "liver_cm.vtp", ref.points / 10.0, ref.faces)
    env = dict(os.environ, PYTHONIOENCODING="utf-8")
    done = subprocess.run(
        [sys.executable, "-m", "medideform", "info", str(cm)],
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
    )
    assert done.returncode == 0, done.stderr
    out = done.stdout.splitlines()
    assert any(ln.startswith("volume: 1477.21 mL") for ln in out), out
    assert any(ln.startswith("bounds (LPS mm): ") for ln in out)
    assert any(ln.startswith("diagonal: 293.009 mm") for ln in out)
    assert any(ln.startswith("size: ") and ln.endswith(" mm") for ln in out)
    assert any(ln.startswith("file unit: cm (guessed") for ln in out)
    assert [ln for ln in done.stderr.splitlines() if ln.strip()] == [
        "medideform: note: liver_cm.vtp: unit guessed as cm (bounding-box diagonal 29.3 is "
        "organ-sized only "
        "in centimetres); converted to mm. Give --unit mm|cm|m to override"
    ]
    # --unit mm takes it at its word: 29 mm across, 1.5 mL.
    assert main(["info", str(cm), "--unit", "mm"]) == 0
    # convert keeps the input's unit unless told, and tags the file.
    out_default = tmp_path / "same.ply"
    out_m_ras = tmp_path / "m_ras.obj"
    assert main(["convert", str(cm), str(out_default)]) == 0
    assert (
        main(["convert", str(cm), str(out_m_ras), "--export-unit", "m", "--export-space", "ras"])
        == 0
    )
    assert b"comment UNITS=cm" in out_default.read_bytes()[:300]
    assert out_m_ras.read_text().splitlines()[0] == "# medideform output. UNITS=m SPACE=RAS"
    for path in (out_default, out_m_ras):
        back = load_mesh(path)
        assert back.report.volume == pytest.approx(ref.report.volume, rel=1e-6)


def test_a_bad_unit_is_a_usage_error(tmp_path: Path, capsys) -> None:
    with pytest.raises(SystemExit) as info:
        main(["info", str(LIVER), "--unit", "inch"])
    assert info.value.code == 2
    assert "--unit" in capsys.readouterr().err
