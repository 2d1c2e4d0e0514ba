"""The hostile corpus: every broken file ends as one clear line, every odd valid file loads.

The corpus is generated into a temporary directory (``hostile_corpus.py``); nothing binary is
committed. The loader's own sandbox timeout is 20 s; pytest-timeout is only a guard against a
hang taking CI down, not a speed assertion.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from medideform.errors import MeshLoadError
from medideform.io.meshes import load_mesh

sys.path.insert(0, str(Path(__file__).resolve().parent))
import hostile_corpus as corpus  # noqa: E402

HOSTILE = [c for c in corpus.CASES if c.error]
VALID = [c for c in corpus.CASES if not c.error]


@pytest.fixture(scope="module")
def corpus_dir(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    return corpus.build(tmp_path_factory.mktemp("hostile"))


def test_the_corpus_is_big_enough() -> None:
    assert len(HOSTILE) >= 40
    assert len({c.name for c in corpus.CASES}) == len(corpus.CASES)


@pytest.mark.timeout(60)
@pytest.mark.parametrize("case", HOSTILE, ids=[c.name for c in HOSTILE])
def test_hostile_file_gives_its_one_line_error(
    corpus_dir: dict[str, Path], case: corpus.Case
) -> None:
    with pytest.raises(MeshLoadError) as info:
        load_mesh(corpus_dir[case.name], timeout=20.0)
    message = str(info.value)
    for part in case.error:
        assert part in message
    assert "\n" not in message and "Traceback" not in message
    assert 10 < len(message) < 300


@pytest.mark.timeout(60)
@pytest.mark.parametrize("case", VALID, ids=[c.name for c in VALID])
def test_odd_but_valid_file_loads_correctly(corpus_dir: dict[str, Path], case: corpus.Case) -> None:
    m = load_mesh(corpus_dir[case.name], timeout=20.0)
    for key, value in case.ok.items():
        assert getattr(m.report, key) == value, key
    assert m.points.shape == (m.report.vertices, 3) and m.faces.shape == (m.report.faces, 3)
    assert np.isfinite(m.points).all()
    assert m.faces.min() >= 0 and m.faces.max() < len(m.points)
    assert len(np.unique(m.faces)) == len(m.points)  # no unreferenced vertex left
    if m.report.closed:
        assert m.report.volume > 0


def test_the_tetra_comes_back_as_the_same_solid(corpus_dir: dict[str, Path]) -> None:
    # Whatever the format, the tetrahedron is the same solid with outward normals. It is 10 mm
    # across, which the size alone would take for centimetres: its unit is given.
    for name in (
        "TETRA.STL",
        "relative.obj",
        "inward.ply",
        "big_endian.ply",
        "legacy51_bin.vtk",
        "tetra.vtu",
        "colour.off",
        "Leber Prüfung ü 肝臓/mesh with spaces.obj",
    ):
        m = load_mesh(corpus_dir[name], unit="mm")
        assert m.report.volume == pytest.approx(corpus.TETRA_VOLUME, rel=1e-6), name
        np.testing.assert_allclose(
            np.sort(m.points, axis=0), np.sort(corpus.TETRA_POINTS, axis=0), err_msg=name
        )


def test_a_mismatched_extension_is_noted_in_the_report(corpus_dir: dict[str, Path]) -> None:
    m = load_mesh(corpus_dir["ply_as.stl"])
    assert m.report.source_format == "binary PLY"
    assert any("extension says .stl" in n for n in m.report.notes)


# Formats parsed in-process; the sandboxed ones (VTP/VTU) are slower per file and covered above.
_FUZZ_SEEDS = [c.name for c in VALID if not c.name.endswith((".vtu", ".vtp"))]


@pytest.mark.timeout(300)
def test_randomly_damaged_files_never_escape_as_anything_but_a_load_error(
    corpus_dir: dict[str, Path], tmp_path: Path
) -> None:
    """Seeded mutations (cuts, flipped bytes, inserted junk, lying numbers) of every valid file."""
    rng = np.random.default_rng(20261214)
    outcomes = {"loaded": 0, "refused": 0}
    for name in _FUZZ_SEEDS:
        src = corpus_dir[name].read_bytes()
        for k in range(24):
            data = bytearray(src)
            op = k % 4
            if op == 0:
                data = data[: int(rng.integers(1, len(data)))]
            elif op == 1:
                for _ in range(int(rng.integers(1, 6))):
                    data[int(rng.integers(len(data)))] = int(rng.integers(256))
            elif op == 2:
                i = int(rng.integers(len(data)))
                data[i:i] = rng.integers(0, 256, int(rng.integers(1, 20)), dtype=np.uint8).tobytes()
            else:
                digits = [i for i, c in enumerate(data) if 48 <= c <= 57] or [0]
                i = digits[int(rng.integers(len(digits)))]
                data[i : i + 1] = str(rng.choice([0, -1, 10**6, 2**31, 2**40, -(2**31)])).encode()
            path = tmp_path / f"damaged{Path(name).suffix}"
            path.write_bytes(bytes(data))
            try:
                m = load_mesh(path)
            except MeshLoadError as exc:
                assert "\n" not in str(exc), name
                outcomes["refused"] += 1
                continue
            # Whatever survives the damage is still a valid, indexable triangle surface.
            assert np.isfinite(m.points).all(), name
            assert m.faces.min() >= 0 and m.faces.max() < len(m.points), name
            assert m.report.vertices == len(m.points) and m.report.faces == len(m.faces), name
            outcomes["loaded"] += 1
    assert outcomes["refused"] > outcomes["loaded"] > 0
