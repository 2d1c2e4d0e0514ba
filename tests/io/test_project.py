"""Session files (.mdf.json) and the weights cache: data only, checked, atomic."""

from __future__ import annotations

import json
import pickle
import shutil
from pathlib import Path

import numpy as np
import pytest

from medideform.core import hull_points, s_celestial_weights
from medideform.errors import SessionFileError
from medideform.io.controls import ControlPoints
from medideform.io.project import (
    SESSION_VERSION,
    SessionState,
    load_session,
    save_session,
    sha256_file,
)
from medideform.io.weights_cache import WeightsCache, default_cache_dir

MESHES = Path(__file__).resolve().parents[1] / "data" / "meshes"


@pytest.fixture
def mesh(tmp_path) -> Path:
    dst = tmp_path / "data" / "liver.vtk"
    dst.parent.mkdir()
    shutil.copyfile(MESHES / "liver_sofa.vtk", dst)
    return dst


def _state(mesh: Path) -> SessionState:
    cp = ControlPoints.from_hull_and_free(
        np.arange(24, dtype=float).reshape(8, 3) * 0.1, [[1.0, 2.0, 3.0]], free_labels=["apex"]
    )
    return SessionState(
        mesh_path=str(mesh),
        mesh_sha256=sha256_file(mesh),
        controls=cp,
        motion="heartbeat",
        motion_params={"bpm": 72, "amplitude": 0.15, "phases": [0.1, 0.4], "np": np.float32(2)},
        camera={"position": [1.0, 2.0, 3.0], "focal_point": [0, 0, 0], "view_up": [0, 0, 1]},
        extra={"note": "Ünïcode"},
    )


def test_roundtrip(tmp_path, mesh):
    st = _state(mesh)
    path = tmp_path / "sessions" / "s.mdf.json"
    save_session(path, st)
    back, warnings = load_session(path)
    assert warnings == []
    assert Path(back.mesh_path) == mesh.resolve()
    assert back.mesh_sha256 == st.mesh_sha256
    assert back.controls == st.controls
    assert back.motion == "heartbeat"
    assert back.motion_params == {"bpm": 72, "amplitude": 0.15, "phases": [0.1, 0.4], "np": 2.0}
    assert back.camera == st.camera and back.extra == st.extra
    doc = json.loads(path.read_text(encoding="utf-8"))
    assert doc["version"] == SESSION_VERSION
    assert doc["mesh"]["path"] == "../data/liver.vtk"  # relative to the session file


def test_unicode_paths_with_spaces(tmp_path, mesh):
    folder = tmp_path / "Patient Ünï 01" / "mesh dir"
    folder.mkdir(parents=True)
    m = folder / "lëber mesh.vtk"
    shutil.copyfile(mesh, m)
    st = _state(m)
    path = tmp_path / "Patient Ünï 01" / "séance 1.mdf.json"
    save_session(path, st)
    back, warnings = load_session(path)
    assert warnings == [] and Path(back.mesh_path) == m.resolve()
    assert json.loads(path.read_text(encoding="utf-8"))["mesh"]["path"] == "mesh dir/lëber mesh.vtk"


def test_bad_hash_refused_on_save(tmp_path, mesh):
    st = _state(mesh)
    st.mesh_sha256 = None
    with pytest.raises(SessionFileError, match="SHA-256"):
        save_session(tmp_path / "s.mdf.json", st)


def test_sha256_matches_hashlib(mesh):
    import hashlib

    assert sha256_file(mesh) == hashlib.sha256(mesh.read_bytes()).hexdigest()


def test_moved_folder_still_finds_mesh(tmp_path, mesh):
    save_session(tmp_path / "s.mdf.json", _state(mesh))
    moved = tmp_path.parent / (tmp_path.name + "_moved")
    shutil.copytree(tmp_path, moved)
    (mesh).unlink()  # the original is gone: only the relative path can find the copy
    back, warnings = load_session(moved / "s.mdf.json")
    assert warnings == []
    assert Path(back.mesh_path) == (moved / "data" / "liver.vtk").resolve()
    shutil.rmtree(moved)


def test_changed_mesh_warns(tmp_path, mesh):
    path = tmp_path / "s.mdf.json"
    save_session(path, _state(mesh))
    with mesh.open("ab") as fh:
        fh.write(b"\n")
    _, warnings = load_session(path)
    assert warnings == ["the mesh liver.vtk changed since the session was saved (SHA-256 differs)"]


def test_missing_mesh_warns(tmp_path, mesh):
    path = tmp_path / "s.mdf.json"
    save_session(path, _state(mesh))
    mesh.unlink()
    state, warnings = load_session(path)
    assert len(warnings) == 1 and "liver.vtk was not found" in warnings[0]
    assert state.controls.n == 9


def test_refuses_to_overwrite_mesh_or_foreign_files(tmp_path, mesh):
    st = _state(mesh)
    before = mesh.read_bytes()
    link = tmp_path / "link.mdf.json"
    link.symlink_to(mesh)  # a session name that is really the mesh
    for target in (mesh, link, tmp_path / "x.vtp"):
        with pytest.raises(SessionFileError):
            save_session(target, st)
    assert mesh.read_bytes() == before
    other = tmp_path / "controls.mrk.json"
    other.write_text('{"markups": []}')
    with pytest.raises(SessionFileError, match="not a medideform session"):
        save_session(other, st)
    assert other.read_text() == '{"markups": []}'
    # an existing session may be overwritten
    path = tmp_path / "s.mdf.json"
    save_session(path, st)
    st.motion = "breathing"
    save_session(path, st)
    assert load_session(path)[0].motion == "breathing"


def test_unstorable_values_rejected_and_nothing_written(tmp_path, mesh):
    st = _state(mesh)
    st.motion_params = {"f": float("nan")}
    with pytest.raises(SessionFileError):
        save_session(tmp_path / "a.mdf.json", st)
    st.motion_params = {"f": object()}
    with pytest.raises(SessionFileError):
        save_session(tmp_path / "a.mdf.json", st)
    assert not (tmp_path / "a.mdf.json").exists()
    assert [p.name for p in tmp_path.iterdir()] == ["data"]


def _good_doc(tmp_path, mesh) -> dict:
    save_session(tmp_path / "g.mdf.json", _state(mesh))
    return json.loads((tmp_path / "g.mdf.json").read_text(encoding="utf-8"))


def _mutations():
    def drop(*keys):
        def f(d):
            node = d
            for k in keys[:-1]:
                node = node[k]
            del node[keys[-1]]

        return f

    def set_(value, *keys):
        def f(d):
            node = d
            for k in keys[:-1]:
                node = node[k]
            node[keys[-1]] = value

        return f

    return {
        "no_version": drop("version"),
        "newer_version": set_(SESSION_VERSION + 1, "version"),
        "zero_version": set_(0, "version"),
        "string_version": set_("1", "version"),
        "no_format": drop("format"),
        "no_mesh": drop("mesh"),
        "no_sha": drop("mesh", "sha256"),
        "bad_sha": set_("None", "mesh", "sha256"),
        "no_controls": drop("controls"),
        "bad_points": set_([[1, 2]], "controls", "points"),
        "bool_points": set_([[True, 2, 3]], "controls", "points"),
        "label_count": set_(["a"], "controls", "labels"),
        "hull_type": set_([1] * 9, "controls", "is_hull"),
        "motion_name": set_(3, "motion", "name"),
        "params_list": set_([1, 2], "motion", "params"),
        "camera_list": set_([1, 2], "camera"),
        "ras": set_("RAS", "controls", "coordinate_system"),
    }


@pytest.mark.parametrize("case", sorted(_mutations()))
def test_bad_sessions_one_line_error(tmp_path, mesh, case):
    doc = _good_doc(tmp_path, mesh)
    _mutations()[case](doc)
    path = tmp_path / "bad.mdf.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(SessionFileError) as info:
        load_session(path)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize(
    "content",
    [
        b"",
        b"{",
        b"[]",
        b"\x80\x81\xff",
        b"[" * 200000,
        b'{"format": "medideform-session", "version": NaN}',
        pickle.dumps({"format": "medideform-session"}),
    ],
)
def test_unparseable_sessions(tmp_path, content):
    path = tmp_path / "x.mdf.json"
    path.write_bytes(content)
    with pytest.raises(SessionFileError) as info:
        load_session(path)
    assert "\n" not in str(info.value)


def test_session_never_executes_code(tmp_path, mesh):
    # A pickle payload that would create a file if it were ever unpickled, put in every field.
    marker = tmp_path / "pwned"

    class Evil:
        def __reduce__(self):
            return (open, (str(marker), "w"))

    payload = pickle.dumps(Evil()).hex()
    doc = _good_doc(tmp_path, mesh)
    doc["extra"] = {"__reduce__": payload, "py/object": "os.system"}
    doc["motion"]["params"] = {"$type": "System.Diagnostics.Process", "cmd": f"touch {marker}"}
    path = tmp_path / "evil.mdf.json"
    path.write_text(json.dumps(doc))
    state, _ = load_session(path)
    assert not marker.exists()
    assert state.extra["__reduce__"] == payload  # kept as inert text
    with pytest.raises(SessionFileError):
        load_session(tmp_path / "missing.mdf.json")


def test_atomic_save_leaves_old_file_on_failure(tmp_path, mesh):
    path = tmp_path / "s.mdf.json"
    st = _state(mesh)
    save_session(path, st)
    before = path.read_bytes()
    st.extra = {"bad": object()}
    with pytest.raises(SessionFileError):
        save_session(path, st)
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["data", "s.mdf.json"]


# ------------------------------------------------------------------------------ weights cache


@pytest.fixture(scope="module")
def weights():
    rng = np.random.default_rng(0)
    pts = rng.uniform(-1, 1, (300, 3))
    controls = hull_points(pts)
    controls = np.vstack([controls, [[0.1, 0.2, 0.3]]])
    return pts, controls, s_celestial_weights(pts, controls)


def test_default_cache_dir_env(monkeypatch, tmp_path):
    monkeypatch.delenv("MEDIDEFORM_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert default_cache_dir() == tmp_path / "xdg" / "medideform" / "weights"
    monkeypatch.setenv("MEDIDEFORM_CACHE_DIR", str(tmp_path / "mine"))
    assert default_cache_dir() == tmp_path / "mine"
    assert WeightsCache().directory == tmp_path / "mine"
    monkeypatch.delenv("MEDIDEFORM_CACHE_DIR")
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert default_cache_dir() == Path.home() / ".cache" / "medideform" / "weights"


def test_cache_roundtrip_and_keys(tmp_path, weights):
    pts, controls, W = weights
    cache = WeightsCache(tmp_path)
    sha = "ab" * 32
    assert cache.get(sha, controls, len(pts)) is None
    cache.put(sha, controls, W)
    got = cache.get(sha, controls, len(pts), points=pts)
    np.testing.assert_array_equal(got, W)
    # any change of mesh, controls, size or scheme is another key
    moved = controls.copy()
    moved[-1, 0] = np.nextafter(moved[-1, 0], 1)
    assert cache.get(sha, moved, len(pts)) is None
    assert cache.get("cd" * 32, controls, len(pts)) is None
    assert cache.get(sha, controls, len(pts), scheme="t") is None
    assert (
        len(
            {
                cache.key(sha, controls, 300),
                cache.key(sha, moved, 300),
                cache.key(sha, controls, 301),
                cache.key(sha, controls, 300, "t"),
            }
        )
        == 4
    )
    # the file is a plain .npy any numpy reads without pickle
    f = cache.path(cache.key(sha, controls, len(pts)))
    np.testing.assert_array_equal(np.load(f, allow_pickle=False), W)


def test_float32_weights_accepted(tmp_path, weights):
    pts, controls, W = weights
    cache = WeightsCache(tmp_path)
    cache.put("s" * 64, controls, W.astype(np.float32))
    got = cache.get("s" * 64, controls, len(pts), points=pts)
    assert got is not None and got.dtype == np.float32


def _damage_cases(W):
    n_pts, n = W.shape
    bad_rows = W.copy()
    bad_rows[5] *= 1.01
    neg = W.copy()
    neg[3, 0] = -1e-3
    neg[3, 1] += 1e-3
    nan = W.copy()
    nan[0, 0] = np.nan
    obj = np.empty((n_pts, n), dtype=object)
    obj[:] = 0.0

    def save(arr, **kw):
        def f(path: Path):
            with open(path, "wb") as fh:
                np.save(fh, arr, **kw)

        return f

    def truncate(path: Path):
        data = path.read_bytes()
        path.write_bytes(data[: len(data) // 2])

    def flip_bytes(path: Path):
        data = bytearray(path.read_bytes())
        for i in range(200, len(data), 97):
            data[i] ^= 0xFF
        path.write_bytes(bytes(data))

    def garbage(path: Path):
        path.write_bytes(b"\x00" * 64)

    def lying_header(path: Path):
        # a header claiming the right shape, with the data of a smaller array
        header = {"descr": "<f8", "fortran_order": False, "shape": (n_pts, n)}
        with open(path, "wb") as fh:
            np.lib.format.write_array_header_1_0(fh, header)
            fh.write(np.zeros(10).tobytes())

    return {
        "wrong_shape": save(W[:-1]),
        "wrong_columns": save(W[:, :-1]),
        "rows_not_one": save(bad_rows),
        "negative": save(neg),
        "nan": save(nan),
        "int_dtype": save(np.ones((n_pts, n), dtype=np.int64)),
        "object_pickle": save(obj, allow_pickle=True),
        "truncated": truncate,
        "flipped": flip_bytes,
        "garbage": garbage,
        "lying_header": lying_header,
        "empty": lambda p: p.write_bytes(b""),
    }


@pytest.mark.parametrize("case", sorted(_damage_cases(np.full((8, 2), 0.5))))
def test_damaged_cache_rejected_and_removed(tmp_path, weights, case):
    pts, controls, W = weights
    cache = WeightsCache(tmp_path)
    sha = "ee" * 32
    cache.put(sha, controls, W)
    f = cache.path(cache.key(sha, controls, len(pts)))
    _damage_cases(W)[case](f)
    assert cache.get(sha, controls, len(pts)) is None
    assert not f.exists()
    # recomputed and stored again, it is served
    cache.put(sha, controls, W)
    np.testing.assert_array_equal(cache.get(sha, controls, len(pts)), W)


def test_stale_weights_that_do_not_reproduce_are_rejected(tmp_path, weights):
    pts, controls, W = weights
    cache = WeightsCache(tmp_path)
    rolled = np.roll(W, 1, axis=0)  # valid rows, wrong mesh
    cache.put("aa" * 32, controls, rolled)
    assert cache.get("aa" * 32, controls, len(pts)) is not None  # rows alone look fine
    assert cache.get("aa" * 32, controls, len(pts), points=pts) is None


def test_put_rejects_invalid_weights(tmp_path, weights):
    pts, controls, W = weights
    cache = WeightsCache(tmp_path)
    with pytest.raises(ValueError):
        cache.put("a" * 64, controls, W * 2)
    with pytest.raises(ValueError):
        cache.put("a" * 64, controls[:-1], W)
    assert list(tmp_path.iterdir()) == []


def test_size_limit_drops_oldest(tmp_path, weights):
    import os

    pts, controls, W = weights
    cache = WeightsCache(tmp_path, max_bytes=int(W.nbytes * 2.5))
    for i in range(4):
        cache.put(f"{i:064x}", controls, W)
        f = cache.path(cache.key(f"{i:064x}", controls, len(pts)))
        os.utime(f, (1000 + i, 1000 + i))
    remaining = sorted(p.name for p in tmp_path.glob("*.npy"))
    assert len(remaining) == 2
    assert cache.get(f"{3:064x}", controls, len(pts)) is not None
    assert cache.get(f"{0:064x}", controls, len(pts)) is None


def test_unwritable_cache_does_not_raise(tmp_path, weights):
    pts, controls, W = weights
    blocker = tmp_path / "file"
    blocker.write_text("x")
    cache = WeightsCache(blocker / "sub")  # parent is a file: cannot be created
    cache.put("a" * 64, controls, W)
    assert cache.get("a" * 64, controls, len(pts)) is None


def test_cache_removes_only_its_own_files(tmp_path, weights):
    """Issue 9: ``--cache-dir d`` deleted a scan the user kept in d. The size limit and
    clear() now remove only what the manifest names."""
    pts, controls, W = weights
    scan = tmp_path / "scan.npy"
    np.save(scan, np.arange(10_000.0))  # bigger than the cache's limit on its own
    lookalike = tmp_path / ("s-" + "0" * 48 + ".npy")  # our naming, not our file
    np.save(lookalike, W)
    before = {p.name: p.read_bytes() for p in (scan, lookalike)}
    cache = WeightsCache(tmp_path, max_bytes=int(W.nbytes * 1.5))
    for i in range(3):
        cache.put(f"{i:064x}", controls, W)
    cache.clear()
    assert {p.name: p.read_bytes() for p in (scan, lookalike)} == before
    assert not [p for p in tmp_path.glob("s-*.npy") if p != lookalike]
    # a file the cache did not write is never served, even under the right name
    sha = "ab" * 32
    target = cache.path(cache.key(sha, controls, len(pts)))
    np.save(target, W)
    assert cache.get(sha, controls, len(pts), points=pts) is None
    assert target.exists(), "not ours: left alone"


def test_crafted_matrix_is_caught_by_resolving_rows(tmp_path, weights):
    """Issue 9 case 9: a matrix whose rows are non-negative, sum to one and reproduce the
    points, but are not the S-Celestial weights, is rejected on loading."""
    import time

    from scipy.optimize import linprog

    pts, controls, W = weights
    n = len(controls)
    # Another convex combination for every point: the feasible vertex a linear programme
    # finds (W @ controls = p, sum = 1, W >= 0) instead of the S-Celestial one.
    crafted = np.empty_like(W)
    A = np.vstack([controls.T, np.ones(n)])
    for i, p in enumerate(pts):
        res = linprog(np.arange(n, dtype=float), A_eq=A, b_eq=np.r_[p, 1.0], bounds=(0, None))
        crafted[i] = res.x
    crafted /= crafted.sum(axis=1, keepdims=True)
    crafted = np.clip(crafted, 0, None)
    crafted /= crafted.sum(axis=1, keepdims=True)
    assert np.abs(crafted @ controls - pts).max() < 1e-10 * 4, "the crafted rows reproduce"
    assert np.abs(crafted - W).max() > 1e-3, "and differ"
    cache = WeightsCache(tmp_path)
    sha = "cd" * 32
    cache.put(sha, controls, crafted)  # passes every check that does not re-solve
    f = cache.path(cache.key(sha, controls, len(pts)))
    assert f.exists()
    assert cache.get(sha, controls, len(pts), points=pts) is None
    assert not f.exists()
    # A slightly perturbed matrix (1e-6 toward the crafted rows) is caught too; the genuine
    # one and its float32 copy pass, and the check's cost is printed (never asserted).
    cache.put(sha, controls, (1 - 1e-6) * W + 1e-6 * crafted)
    assert cache.get(sha, controls, len(pts), points=pts) is None
    cache.put(sha, controls, W.astype(np.float32))
    assert cache.get(sha, controls, len(pts), points=pts) is not None
    cache.put(sha, controls, W)
    t0 = time.perf_counter()
    assert cache.get(sha, controls, len(pts), points=pts) is not None
    with_check = time.perf_counter() - t0
    t0 = time.perf_counter()
    s_celestial_weights(pts, controls)
    full = time.perf_counter() - t0
    print(
        f"\ncache load re-solving all {len(pts)} rows: {1e3 * with_check:.1f} ms; "
        f"full solve of {len(pts)} rows: {1e3 * full:.1f} ms"
    )
