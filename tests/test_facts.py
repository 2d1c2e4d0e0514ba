"""One home per fact: formats, limits and control labels are defined once, and used as saved."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np

from medideform import formats, limits
from medideform.core import labels
from medideform.io.controls import ControlPoints, write_controls
from medideform.metrics import as_fraction, ejection_fraction, ejection_ratio

REPO = Path(__file__).resolve().parents[1]
#: Where each fact lives; nothing else may define it.
HOMES = {"medideform/formats.py", "medideform/limits.py", "medideform/core/labels.py"}
#: A definition (or a literal) of a fact that has a home, by the fact's name.
COPIES = {
    "frame side": re.compile(r"^\s*[\w, ]*(SIDE|SIZE)[\w, ]*=.*\b(4096|8192)\b"),
    "default frame size": re.compile(r"\(1280,\s*720\)"),
    "session suffix": re.compile(r"[\"']\.mdf\.json[\"']"),
    "max fps": re.compile(r"^\s*MAX_FPS\s*="),
    "default fps": re.compile(r"^\s*DEFAULT_FPS\s*=\s*\d|default_fps: float = \d"),
    "max frames": re.compile(r"^\s*MAX_FRAMES\s*=|\b100_?000\b"),
    "control label": re.compile(r"f\"[HPC]\{"),
    "percent guess": re.compile(r"(requested|pct|ef)\w*\s*/=?\s*100"),
}
#: Copies in files other helpers were rewriting this session; the lead moves them to the homes
#: after merging, then deletes the entry here (the test fails on a stale entry too).
PENDING: set[tuple[str, str]] = set()


def _copies() -> set[tuple[str, str, int]]:
    found = set()
    sources = sorted((REPO / "medideform").rglob("*.py")) + sorted((REPO / "plugins").glob("*.py"))
    for path in sources:
        rel = path.relative_to(REPO).as_posix()
        if rel in HOMES:
            continue
        for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            if line.lstrip().startswith("#"):
                continue
            for fact, pattern in COPIES.items():
                if pattern.search(line):
                    found.add((rel, fact, number))
    return found


def test_each_fact_is_defined_in_its_home_only():
    copies = _copies()
    pending = {
        (rel, fact, n)
        for rel, fact, n in copies
        if any(rel.startswith(prefix) and fact == f for prefix, f in PENDING)
    }
    assert sorted(copies - pending) == []
    stale = {
        (prefix, f)
        for prefix, f in PENDING
        if not any(c[0].startswith(prefix) and c[1] == f for c in copies)
    }
    assert stale == set(), "these copies are gone: remove them from PENDING"


def test_the_patterns_find_the_copies_they_guard():
    # each pattern matches the kind of line it was written for
    samples = {
        "frame side": "MIN_SIZE, MAX_SIZE = 16, 8192",
        "default frame size": "    size: tuple[int, int] = (1280, 720),",
        "session suffix": 'SESSION_SUFFIX = ".mdf.json"',
        "max fps": "MAX_FPS = 240",
        "default fps": "DEFAULT_FPS = 30.0",
        "max frames": "MAX_FRAMES = 100_000",
        "control label": 'labels = [f"C{i + 1}" for i in range(n)]',
        "percent guess": "            requested /= 100.0",
    }
    assert samples.keys() == COPIES.keys()
    for fact, line in samples.items():
        assert COPIES[fact].search(line), fact


def test_free_points_are_labelled_as_the_saved_files_and_the_session_do(tmp_path):
    hull = np.array([[x, y, z] for x in (0, 9) for y in (0, 9) for z in (0, 9)], float)
    cp = ControlPoints.from_hull_and_free(hull, [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]])
    assert (
        cp.labels
        == labels.control_labels(cp.is_hull)
        == [
            *(f"H{k}" for k in range(1, 9)),
            "P1",
            "P2",
        ]
    )
    assert ControlPoints(np.zeros((2, 3))).labels == ["P1", "P2"]
    path = tmp_path / f"points{formats.CONTROLS_SUFFIX}"
    write_controls(path, cp)
    doc = json.loads(path.read_text(encoding="utf-8"))
    assert [p["label"] for p in doc["markups"][0]["controlPoints"]] == cp.labels
    # interleaved: hull and free points are numbered separately
    assert labels.control_labels([False, True, False, True]) == ["P1", "H1", "P2", "H2"]
    assert labels.next_free_label(["H1", "P1", "P3"]) == "P2"


def test_formats_and_limits():
    assert formats.is_session_path("/a/Heart.MDF.JSON") and not formats.is_session_path("a.json")
    assert formats.has_suffix("x.nii.gz", formats.LABELMAP_SUFFIXES)
    assert set(formats.MESH_WRITE_SUFFIXES) <= set(formats.MESH_READ_SUFFIXES)
    w, h = limits.DEFAULT_FRAME_SIZE
    assert w % limits.FRAME_SIDE_STEP == 0 and h % limits.FRAME_SIDE_STEP == 0
    assert limits.MIN_FRAME_SIDE <= min(w, h) and max(w, h) <= limits.MAX_FRAME_SIDE
    assert 0 < limits.DEFAULT_FPS <= limits.MAX_FPS


def test_ejection_fraction_is_a_fraction_inside_and_percent_for_people():
    vols = [120.0, 80.0, 48.0, 100.0]
    assert ejection_ratio(vols) == 0.6
    assert ejection_fraction(vols) == 60.0
    assert ejection_ratio([0.0, 0.0]) is None and ejection_fraction([1.0, None]) is None
    assert as_fraction(0.6) == 0.6 and as_fraction(60.0) == 0.6 and as_fraction(1.0) == 1.0
