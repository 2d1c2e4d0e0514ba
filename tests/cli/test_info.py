"""``medideform info`` and ``medideform convert``: the report, one-line errors, safe conversion."""

from __future__ import annotations

import hashlib
import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest
import pyvista as pv

from medideform.cli import main

HERE = Path(__file__).resolve()
MESHES = HERE.parents[1] / "data" / "meshes"
LIVER = MESHES / "liver_sofa.vtk"
ATRIUM = MESHES / "left_atrium_ls-prior.ply"

_spec = importlib.util.spec_from_file_location(
    "hostile_corpus_cli", HERE.parents[1] / "io" / "hostile_corpus.py"
)
corpus = importlib.util.module_from_spec(_spec)
sys.modules[_spec.name] = corpus  # dataclasses look their module up there
_spec.loader.exec_module(corpus)


def _cli(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    """Run the real console entry point in a fresh interpreter."""
    env = dict(os.environ, PYTHONIOENCODING="utf-8")
    return subprocess.run(
        [sys.executable, "-m", "medideform", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
    )


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def corpus_dir(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    return corpus.build(tmp_path_factory.mktemp("cli-corpus"))


def test_info_prints_the_report_and_exits_0() -> None:
    done = _cli("info", str(LIVER))
    assert done.returncode == 0, done.stderr
    out = done.stdout.splitlines()
    assert (
        "vertices: 5,008" in out and "components: 4" in out and "holes (boundary loops): 0" in out
    )
    assert "normals: were inward, flipped outward" in out
    assert any(line.startswith("file unit: mm") for line in out)
    assert any(line.startswith("volume: ") and " mL " in line for line in out)
    assert done.stderr == ""


def test_info_on_a_segfaulting_file_is_one_stderr_line_and_exit_2(tmp_path: Path) -> None:
    bad = tmp_path / "claims_1e8.ply"
    bad.write_bytes(corpus._PLY_1E8)
    done = _cli("info", str(bad))
    assert done.returncode == 2
    assert done.stdout == ""
    lines = done.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("medideform: error: ")
    assert "declares 100,000,000 vertices" in lines[0]


@pytest.mark.timeout(60)
@pytest.mark.parametrize("case", corpus.CASES, ids=[c.name for c in corpus.CASES])
def test_info_on_every_corpus_file(
    corpus_dir: dict[str, Path], case, capsys: pytest.CaptureFixture
) -> None:
    code = main(["info", str(corpus_dir[case.name])])
    out, err = capsys.readouterr()
    if case.error:
        assert code == 2
        assert out == ""
        lines = err.splitlines()
        assert len(lines) == 1 and lines[0].startswith("medideform: error: ")
        assert all(part in lines[0] for part in case.error)
        assert "Traceback" not in err
    else:
        # Nothing on stderr but, for a guessed unit other than mm, its one-line announcement.
        notes = [ln for ln in err.splitlines() if ln]
        assert code == 0 and all(
            ln.startswith("medideform: note: ") and "unit guessed as" in ln for ln in notes
        )
        assert len(notes) <= 1
        assert any(line.startswith("vertices: ") for line in out.splitlines())


def test_convert_decimates_and_the_output_opens_in_vtk(tmp_path: Path) -> None:
    out = tmp_path / "atrium small.vtp"
    done = _cli("convert", str(ATRIUM), str(out), "--decimate", "2000")
    assert done.returncode == 0, done.stderr
    assert "wrote" in done.stdout
    poly = pv.read(out)
    assert 1_800 <= poly.n_points <= 2_200 and poly.is_all_triangles
    assert poly.n_open_edges > 0  # the vein ostia and the valve are still open


@pytest.mark.parametrize("suffix", [".stl", ".ply", ".obj"])
def test_convert_between_formats_keeps_the_mesh(
    tmp_path: Path, suffix: str, capsys: pytest.CaptureFixture
) -> None:
    out = tmp_path / f"liver{suffix}"
    assert main(["convert", str(LIVER), str(out)]) == 0
    capsys.readouterr()
    poly = pv.read(out)
    assert poly.n_cells == 10_000
    assert poly.clean().n_points == 5_008
    assert main(["info", str(out)]) == 0
    assert "normals: outward" in capsys.readouterr().out.splitlines()


def test_convert_refuses_to_overwrite_its_input(tmp_path: Path) -> None:
    src = tmp_path / "in.stl"
    assert main(["convert", str(LIVER), str(src)]) == 0
    before = _sha(src)
    for target in (src, tmp_path / "." / "in.stl"):
        done = _cli("convert", str(src), str(target))
        assert done.returncode == 2
        lines = done.stderr.splitlines()
        assert len(lines) == 1 and "refusing to overwrite the input mesh in.stl" in lines[0]
    assert _sha(src) == before


def test_convert_rejects_an_unknown_output_format(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    assert main(["convert", str(LIVER), str(tmp_path / "x.fbx")]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and "choose one of .stl" in err[0]
    assert not (tmp_path / "x.fbx").exists()


def test_convert_of_a_broken_input_writes_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    bad = tmp_path / "cut.stl"
    bad.write_bytes(corpus.binary_stl(corpus.TETRA_POINTS, corpus.TETRA_FACES)[:100])
    out = tmp_path / "out.stl"
    assert main(["convert", str(bad), str(out)]) == 2
    assert "truncated" in capsys.readouterr().err
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["cut.stl"]
