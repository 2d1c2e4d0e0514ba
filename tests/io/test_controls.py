"""Control-point files: Slicer markups (validated against Slicer's schema) and CSV."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import jsonschema
import numpy as np
import pytest

from medideform.errors import ControlsFileError
from medideform.io.controls import MARKUPS_SCHEMA_URL, ControlPoints, read_controls, write_controls

SCHEMA = Path(__file__).resolve().parents[1] / "data" / "schemas" / ("markups-schema-v1.0.3.json")


@pytest.fixture(scope="module")
def validator():
    schema = json.loads(SCHEMA.read_text())
    return jsonschema.Draft7Validator(schema)


def _controls() -> ControlPoints:
    rng = np.random.default_rng(3)
    hull = rng.uniform(-100, 100, (8, 3))
    free = np.array([[1.5, -2.25, 3.0], [0.1, 0.2, 0.3], [-0.0, 1e-7, 123456.789]])
    return ControlPoints.from_hull_and_free(hull, free, free_labels=["apex", 'Ünïcode, "q"', ""])


def test_markups_written_validate_against_slicer_schema(tmp_path, validator):
    cp = _controls()
    for system in ("LPS", "RAS"):
        path = tmp_path / f"c_{system}.mrk.json"
        write_controls(path, cp, coordinate_system=system)
        doc = json.loads(path.read_text(encoding="utf-8"))
        errors = list(validator.iter_errors(doc))
        assert errors == []
        assert doc["markups"][0]["coordinateSystem"] == system
        assert doc["markups"][0]["type"] == "Fiducial"


def test_markups_roundtrip_keeps_points_labels_hull_exactly(tmp_path):
    cp = _controls()
    path = tmp_path / "c.mrk.json"
    write_controls(path, cp)
    back = read_controls(path)
    assert back == cp
    assert back.labels[8:] == ["apex", 'Ünïcode, "q"', ""]
    assert back.is_hull.tolist() == [True] * 8 + [False] * 3
    # read -> write gives the same bytes
    path2 = tmp_path / "c2.mrk.json"
    write_controls(path2, back)
    assert path2.read_bytes() == path.read_bytes()


def test_ras_file_is_converted_to_lps(tmp_path):
    cp = _controls()
    path = tmp_path / "ras.mrk.json"
    write_controls(path, cp, coordinate_system="RAS")
    doc = json.loads(path.read_text(encoding="utf-8"))
    written = np.array([p["position"] for p in doc["markups"][0]["controlPoints"]])
    np.testing.assert_array_equal(written[:, :2], -cp.points[:, :2])
    np.testing.assert_array_equal(written[:, 2], cp.points[:, 2])
    assert read_controls(path) == cp


def test_reads_a_slicer_written_file(tmp_path):
    # As Slicer 5 writes it: RAS, orientation, display block, extra keys.
    doc = {
        "@schema": "https://raw.githubusercontent.com/slicer/slicer/master/Modules/Loadable/"
        "Markups/Resources/Schema/markups-schema-v1.0.3.json#",
        "markups": [
            {
                "type": "Fiducial",
                "coordinateSystem": "RAS",
                "coordinateUnits": "mm",
                "locked": False,
                "labelFormat": "%N-%d",
                "lastUsedControlPointNumber": 2,
                "controlPoints": [
                    {
                        "id": "1",
                        "label": "F-1",
                        "description": "",
                        "associatedNodeID": "",
                        "position": [10.0, -20.5, 30.25],
                        "orientation": [-1.0, -0.0, -0.0, -0.0, -1.0, -0.0, 0.0, 0.0, 1.0],
                        "selected": True,
                        "locked": False,
                        "visibility": True,
                        "positionStatus": "defined",
                    },
                    {
                        "id": "2",
                        "label": "F-2",
                        "description": "medideform:hull",
                        "position": [1, 2, 3],
                        "positionStatus": "defined",
                    },
                ],
                "measurements": [],
                "display": {"visibility": True, "opacity": 1.0},
            }
        ],
    }
    path = tmp_path / "slicer.mrk.json"
    path.write_text(json.dumps(doc))
    cp = read_controls(path)
    np.testing.assert_array_equal(cp.points, [[-10.0, 20.5, 30.25], [-1.0, -2.0, 3.0]])
    assert cp.labels == ["F-1", "F-2"]
    assert cp.is_hull.tolist() == [False, True]


def test_micrometre_units_are_scaled(tmp_path):
    doc = {
        "@schema": MARKUPS_SCHEMA_URL,
        "markups": [
            {
                "type": "Fiducial",
                "coordinateUnits": "um",
                "controlPoints": [{"position": [1000, 2000, -500]}],
            }
        ],
    }
    path = tmp_path / "um.mrk.json"
    path.write_text(json.dumps(doc))
    np.testing.assert_allclose(read_controls(path).points, [[1.0, 2.0, -0.5]])


def test_csv_roundtrip_and_independent_reader(tmp_path):
    cp = _controls()
    path = tmp_path / "c.csv"
    write_controls(path, cp)
    with path.open(newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0]) == ["label", "x", "y", "z", "hull"]
    assert [r["label"] for r in rows] == cp.labels
    np.testing.assert_array_equal([[float(r[c]) for c in "xyz"] for r in rows], cp.points)
    assert [r["hull"] == "1" for r in rows] == cp.is_hull.tolist()
    back = read_controls(path)
    assert back == cp
    path2 = tmp_path / "c2.csv"
    write_controls(path2, back)
    assert path2.read_bytes() == path.read_bytes()


def test_fcsv_roundtrip(tmp_path):
    cp = _controls()
    for system in ("LPS", "RAS"):
        path = tmp_path / f"c_{system}.fcsv"
        write_controls(path, cp, coordinate_system=system)
        text = path.read_text(encoding="utf-8")
        assert f"# CoordinateSystem = {system}\n" in text
        assert read_controls(path) == cp
        path2 = tmp_path / f"again_{system}.fcsv"
        write_controls(path2, read_controls(path), coordinate_system=system)
        assert path2.read_bytes() == path.read_bytes()


def test_reads_old_slicer_fcsv(tmp_path):
    # Slicer 4.10 wrote RAS as the numeric code 0 and node-style ids.
    path = tmp_path / "old.fcsv"
    path.write_text(
        "# Markups fiducial file version = 4.10\n"
        "# CoordinateSystem = 0\n"
        "# columns = id,x,y,z,ow,ox,oy,oz,vis,sel,lock,label,desc,associatedNodeID\n"
        "vtkMRMLMarkupsFiducialNode_0,10.5,-20,30,0,0,0,1,1,1,0,F-1,,vtkMRMLModelNode4\n"
        "vtkMRMLMarkupsFiducialNode_1,1,2,3,0,0,0,1,1,1,0,F-2,medideform:hull,\n"
    )
    cp = read_controls(path)
    np.testing.assert_array_equal(cp.points, [[-10.5, 20.0, 30.0], [-1.0, -2.0, 3.0]])
    assert cp.labels == ["F-1", "F-2"] and cp.is_hull.tolist() == [False, True]


def test_csv_ras_comment_honoured(tmp_path):
    cp = _controls()
    path = tmp_path / "ras.csv"
    write_controls(path, cp, coordinate_system="RAS")
    assert path.read_text(encoding="utf-8").startswith("# CoordinateSystem = RAS\n")
    assert read_controls(path) == cp


def test_csv_label_starting_with_hash_is_data(tmp_path):
    cp = ControlPoints(np.zeros((1, 3)), ["#1"], np.array([False]))
    path = tmp_path / "h.csv"
    write_controls(path, cp)
    assert read_controls(path) == cp


def test_hand_written_csv_without_hull_column(tmp_path):
    path = tmp_path / "hand.csv"
    path.write_text("Label, X, Y, Z\na,1,2,3\n\nb,4,5,6e1\n")
    cp = read_controls(path)
    np.testing.assert_array_equal(cp.points, [[1, 2, 3], [4, 5, 60]])
    assert cp.is_hull.tolist() == [False, False]


def test_empty_point_list_roundtrips(tmp_path):
    cp = ControlPoints(np.zeros((0, 3)), [], np.zeros(0, bool))
    for name in ("e.mrk.json", "e.csv"):
        write_controls(tmp_path / name, cp)
        assert read_controls(tmp_path / name).n == 0


def test_helpers():
    cp = _controls()
    assert cp.n == 11
    c2 = cp.copy()
    c2.points[0] = 0
    assert not np.array_equal(c2.points[0], cp.points[0])
    moved = cp.with_hull(cp.points[:8] + 1.0)
    np.testing.assert_array_equal(moved.points[:8], cp.points[:8] + 1.0)
    np.testing.assert_array_equal(moved.points[8:], cp.points[8:])
    free_only = ControlPoints(np.ones((2, 3)), ["a", "b"])
    with_h = free_only.with_hull(np.zeros((8, 3)))
    assert with_h.n == 10 and with_h.is_hull.sum() == 8 and with_h.labels[8:] == ["a", "b"]
    with pytest.raises(ControlsFileError):
        cp.with_hull(np.zeros((7, 3)))


def _write(tmp_path: Path, name: str, content: str | bytes) -> Path:
    p = tmp_path / name
    p.write_bytes(content if isinstance(content, bytes) else content.encode("utf-8"))
    return p


BAD_FILES = {
    "empty.mrk.json": "",
    "garbage.mrk.json": "{not json",
    "list.mrk.json": "[1, 2, 3]",
    "nomarkups.mrk.json": '{"@schema": "x"}',
    "curve.mrk.json": '{"markups": [{"type": "Curve", "controlPoints": []}]}',
    "nan.mrk.json": (
        '{"markups": [{"type": "Fiducial", "controlPoints": [{"position": [NaN, 0, 0]}]}]}'
    ),
    "inf.mrk.json": (
        '{"markups": [{"type": "Fiducial", "controlPoints": [{"position": [1e400, 0, 0]}]}]}'
    ),
    "shortpos.mrk.json": (
        '{"markups": [{"type": "Fiducial", "controlPoints": [{"position": [1, 2]}]}]}'
    ),
    "strpos.mrk.json": (
        '{"markups": [{"type": "Fiducial", "controlPoints": [{"position": ["1", 2, 3]}]}]}'
    ),
    "badsys.mrk.json": (
        '{"markups": [{"type": "Fiducial", "coordinateSystem": "XYZ", "controlPoints": []}]}'
    ),
    "badunit.mrk.json": (
        '{"markups": [{"type": "Fiducial", "coordinateUnits": "inch", "controlPoints": []}]}'
    ),
    "undef.mrk.json": (
        '{"markups": [{"type": "Fiducial", "controlPoints": [{"label": "F-1", '
        '"positionStatus": "undefined"}]}]}'
    ),
    "deep.mrk.json": "[" * 100000 + "]" * 100000,
    "oldschema.mrk.json": '{"@schema": "https://x/markups-schema-v2.0.0.json#", "markups": []}',
    "otherschema.mrk.json": '{"@schema": "https://x/table-schema-v1.0.0.json#", "markups": []}',
    "nolists.mrk.json": '{"markups": []}',
    "allmissing.mrk.json": (
        '{"markups": [{"type": "Fiducial", "controlPoints": [{"label": "F-1", '
        '"positionStatus": "missing"}]}]}'
    ),
    "twolists.mrk.json": (
        '{"markups": [{"type": "Fiducial", "controlPoints": []}, {"type": "Fiducial", '
        '"controlPoints": []}]}'
    ),
    "binary.mrk.json": b"\x89PNG\r\n\x1a\n\x00\x00\xff\xfe",
    "empty.csv": "",
    "noheader.csv": "1,2,3\n",
    "text.csv": "label,x,y,z\na,one,2,3\n",
    "short.csv": "label,x,y,z,hull\na,1,2\n",
    "nan.csv": "label,x,y,z\na,nan,2,3\n",
    "badhull.csv": "label,x,y,z,hull\na,1,2,3,maybe\n",
    "badsys.csv": "# CoordinateSystem = XYZ\nlabel,x,y,z\n",
    "wrong.txt": "label,x,y,z\n",
    "badsys.fcsv": "# CoordinateSystem = 2\n1,2,3,4\n",
    "nocols.fcsv": "# columns = id,label\n1,a\n",
    "text.fcsv": "1,x,2,3\n",
    "short.fcsv": "1,2\n",
}


@pytest.mark.parametrize("name", sorted(BAD_FILES))
def test_bad_files_give_one_line_error(tmp_path, name):
    path = _write(tmp_path, name, BAD_FILES[name])
    with pytest.raises(ControlsFileError) as info:
        read_controls(path)
    msg = str(info.value)
    assert "\n" not in msg and msg
    assert name in msg


def test_missing_and_directory(tmp_path):
    for p in (tmp_path / "nope.mrk.json", tmp_path / "dir.mrk.json"):
        if p.name.startswith("dir"):
            p.mkdir()
        with pytest.raises(ControlsFileError) as info:
            read_controls(p)
        assert "\n" not in str(info.value)


def test_failed_write_leaves_no_file(tmp_path):
    with pytest.raises(ControlsFileError):
        write_controls(tmp_path / "c.mrk.json", _controls(), coordinate_system="XYZ")
    assert list(tmp_path.iterdir()) == []


def test_invalid_construction_rejected():
    with pytest.raises(ControlsFileError):
        ControlPoints(np.array([[0.0, np.nan, 0.0]]), ["a"])
    with pytest.raises(ControlsFileError):
        ControlPoints(np.zeros((2, 3)), ["a"])
    with pytest.raises(ControlsFileError):
        ControlPoints(np.zeros((2, 2)))


def _slicer_doc(schema: str, lists: list) -> dict:
    return {"@schema": schema, "markups": lists}


def _point_list(name: str, points: list, status: list | None = None) -> dict:
    status = status or ["defined"] * len(points)
    return {
        "type": "Fiducial",
        "name": name,
        "coordinateSystem": "LPS",
        "coordinateUnits": "mm",
        "controlPoints": [
            {"id": str(i + 1), "label": f"{name}-{i + 1}", "position": p, "positionStatus": st}
            for i, (p, st) in enumerate(zip(points, status, strict=True))
        ],
    }


@pytest.mark.parametrize(
    "schema",
    [
        MARKUPS_SCHEMA_URL,
        "https://raw.githubusercontent.com/slicer/slicer/master/Modules/Loadable/Markups/Resources/"
        "Schema/markups-schema-v1.0.0.json#",
        "https://raw.githubusercontent.com/Slicer/Slicer/main/Modules/Loadable/Markups/Resources/"
        "Schema/markups-schema-v1.1.0.json#",
        "https://example.org/MARKUPS-SCHEMA-V1.12.7.json",  # Slicer lower-cases before matching
        "markups-schema-v1.0.3.json##",
    ],
)
def test_any_v1_schema_slicer_accepts_is_read(tmp_path, schema):
    path = tmp_path / "p.mrk.json"
    path.write_text(json.dumps(_slicer_doc(schema, [_point_list("F", [[1, 2, 3]])])))
    assert read_controls(path).points.tolist() == [[1.0, 2.0, 3.0]]


@pytest.mark.parametrize(
    "schema",
    [
        "https://x/markups-schema-v2.0.0.json#",
        "https://x/markups-schema-v1.0.json#",
        "https://x/markups-schema-v1.0.3.json#/extra",
        "x",
    ],
)
def test_schemas_slicer_refuses_are_refused_in_one_line(tmp_path, schema):
    path = tmp_path / "p.mrk.json"
    path.write_text(json.dumps(_slicer_doc(schema, [_point_list("F", [[1, 2, 3]])])))
    with pytest.raises(ControlsFileError, match="v1.x markups schema") as info:
        read_controls(path)
    assert "\n" not in str(info.value)


def test_missing_points_are_skipped_with_one_note(tmp_path):
    lst = _point_list(
        "L",
        [[1, 2, 3], [0, 0, 0], [4, 5, 6], [0, 0, 0]],
        ["defined", "missing", "defined", "missing"],
    )
    lst["controlPoints"][1].pop("position")  # Slicer may leave the position out
    path = tmp_path / "landmarks.mrk.json"
    path.write_text(json.dumps(_slicer_doc(MARKUPS_SCHEMA_URL, [lst])))
    notes: list[str] = []
    cp = read_controls(path, notes=notes)
    assert cp.labels == ["L-1", "L-3"]
    np.testing.assert_array_equal(cp.points, [[1, 2, 3], [4, 5, 6]])
    assert len(notes) == 1 and "\n" not in notes[0]
    assert "skipped 2" in notes[0] and "L-2" in notes[0] and "L-4" in notes[0]
    assert read_controls(path) == cp  # without a notes list: same points, nothing printed


def test_several_lists_need_markups_index(tmp_path):
    doc = _slicer_doc(
        MARKUPS_SCHEMA_URL,
        [
            _point_list("A", [[1, 2, 3]]),
            {"type": "Line", "name": "ruler", "controlPoints": []},
            _point_list("B", [[7, 8, 9], [10, 11, 12]]),
        ],
    )
    path = tmp_path / "scene.mrk.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(ControlsFileError) as info:
        read_controls(path)
    msg = str(info.value)
    assert "\n" not in msg and "3 markups lists" in msg and "--markups-index" in msg
    assert "'A' Fiducial" in msg and "'ruler' Line" in msg
    assert read_controls(path, markups_index=0).labels == ["A-1"]
    assert read_controls(path, markups_index=2).labels == ["B-1", "B-2"]
    for bad, expect in ((1, "not a point list"), (3, "out of range"), (-1, "out of range")):
        with pytest.raises(ControlsFileError, match=expect):
            read_controls(path, markups_index=bad)


def test_trajectory_csv_is_read_back(tmp_path):
    from medideform.io.controls import write_trajectory_csv

    times = np.array([0.0, 0.5, 1.0])
    pos = np.arange(18, dtype=float).reshape(3, 2, 3) / 7.0
    path = tmp_path / "traj.csv"
    write_trajectory_csv(path, times, ["H1", "C1"], pos)
    with path.open(newline="") as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["time_s", "label", "x_mm", "y_mm", "z_mm"]
    assert len(rows) == 1 + 6
    assert [r[1] for r in rows[1:]] == ["H1", "C1"] * 3
    got = np.array([[float(v) for v in r[2:]] for r in rows[1:]]).reshape(3, 2, 3)
    np.testing.assert_array_equal(got, pos)  # repr floats: exact
    np.testing.assert_array_equal([float(r[0]) for r in rows[1::2]], times)
    with pytest.raises(ControlsFileError):
        write_trajectory_csv(path, times, ["H1"], pos)
