"""Issue 9 item 6: fuzzed session (.mdf.json) and markups (.mrk.json) files give a result or
one line (a ``MedideformError``), never a traceback, and change no existing file.

Each case starts from a valid file and mutates it (a value replaced, removed or inserted
anywhere in the JSON tree, huge integers, wrong types, NaN, truncation, stray bytes). It is then
read by the real readers and handed to a real Session the way opening it would: its motion and
parameters chosen, its controls installed, the motion evaluated. A handful are also opened
end to end with ``Session.open_session`` (which reloads the mesh and takes about a second).
The number of cases run is printed when the module's tests end (``pytest -s``).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from medideform.errors import MedideformError
from medideform.io.controls import read_controls, write_controls
from medideform.io.project import load_session
from medideform.session import Session

#: Examples per reader (the issue asks for a fuzz test; these run in a few seconds).
SESSION_CASES = 300
MARKUPS_CASES = 300
END_TO_END_CASES = 6
COUNT = {"session": 0, "markups": 0, "open_session": 0, "errors": 0}

json_leaf = (
    st.none()
    | st.booleans()
    | st.integers(min_value=-(10**420), max_value=10**420)
    | st.sampled_from([0, 1, -1, 2**31, 2**63, 10**400, -(10**400)])
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=12)
    | st.sampled_from(
        [
            "",
            "mm",
            "um",
            "RAS",
            "LPS",
            "Fiducial",
            "wide",
            "heartbeat",
            "keyframes",
            "\x00",
            "../../etc/passwd",
            "defined",
            "undefined",
            "medideform:hull",
        ]
    )
)
json_value = st.recursive(
    json_leaf,
    lambda children: (
        st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=8), children, max_size=4)
    ),
    max_leaves=8,
)


@st.composite
def mutations(draw) -> list[tuple[list[int], str, object]]:
    """A few edits, each a path of child choices, an operation and a value."""
    n = draw(st.integers(min_value=1, max_value=3))
    return [
        (
            draw(st.lists(st.integers(min_value=0, max_value=50), min_size=0, max_size=6)),
            draw(st.sampled_from(["replace", "delete", "insert"])),
            draw(json_value),
        )
        for _ in range(n)
    ]


def apply(doc: object, edits) -> object:
    for path, op, value in edits:
        if not path:
            doc = value if op == "replace" else doc
            continue
        node = doc
        for depth, choice in enumerate(path):
            if not isinstance(node, (dict, list)) or not node:
                break
            keys = list(node) if isinstance(node, dict) else list(range(len(node)))
            key = keys[choice % len(keys)]
            last = depth == len(path) - 1 or not isinstance(node[key], (dict, list))
            if last:
                if op == "replace":
                    node[key] = value
                elif op == "delete":
                    del node[key]
                elif isinstance(node, list):
                    node.insert(choice % (len(node) + 1), value)
                else:
                    node[f"x{choice}"] = value
                break
            node = node[key]
    return doc


def dumps(doc: object) -> bytes:
    try:
        return json.dumps(doc, allow_nan=True).encode()
    except (ValueError, TypeError, RecursionError):
        return b"{"


byte_damage = st.one_of(
    st.none(),
    st.tuples(st.just("truncate"), st.floats(min_value=0, max_value=1)),
    st.tuples(st.just("insert"), st.floats(min_value=0, max_value=1), st.binary(max_size=8)),
)


def damage(data: bytes, how) -> bytes:
    if how is None:
        return data
    at = int(how[1] * len(data))
    return data[:at] if how[0] == "truncate" else data[:at] + how[2] + data[at:]


def snapshot(folder: Path) -> dict[str, str]:
    return {
        p.name: hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.iterdir())
        if p.is_file()
    }


def expect_one_line(fn) -> object:
    """Run ``fn``; a failure must be a ``MedideformError`` of one non-empty line."""
    try:
        return fn()
    except MedideformError as exc:
        text = str(exc)
        assert text.strip() and "\n" not in text and "\r" not in text, repr(text)
        COUNT["errors"] += 1
        return None


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    """A folder with a mesh, a valid session and a valid markups file, and one open Session."""
    import pyvista as pv

    root = tmp_path_factory.mktemp("fuzz")
    ball = pv.Sphere(radius=20.0, theta_resolution=10, phi_resolution=10).triangulate().clean()
    ball.save(str(root / "ball.vtp"))
    s = Session(cache_dir=False)
    s.open_mesh(root / "ball.vtp")
    s.set_motion("heartbeat")
    s.use_suggested_controls()
    s.camera = {
        "position": [0.0, -100.0, 0.0],
        "focal_point": [0.0, 0.0, 0.0],
        "view_up": [0.0, 0.0, 1.0],
        "view_angle": 30.0,
    }
    s.save_session(root / "base.mdf.json")
    write_controls(root / "base.mrk.json", s.controls)
    (root / "precious.txt").write_text("the user's own file")
    yield root, s
    total = COUNT["session"] + COUNT["markups"] + COUNT["open_session"]
    print(
        f"\nfuzz cases: {COUNT['session']} session files, {COUNT['markups']} markups files, "
        f"{COUNT['open_session']} sessions opened end to end ({total} in all; "
        f"{COUNT['errors']} ended in a one-line error, the rest loaded)"
    )


def _use_session_doc(session: Session, path: Path) -> None:
    """Read a session file and hand its contents to the Session as opening it would."""
    state, warnings = load_session(path)
    assert all(isinstance(w, str) and "\n" not in w for w in warnings)
    session.set_motion(state.motion if state.motion in session.motion_names() else None)
    if state.motion in session.motion_names():
        session.set_motion(state.motion, state.motion_params)
    session.set_controls(state.controls)
    if session.motion is not None:
        session.controls_at(0.37 * session.period)


@settings(
    max_examples=SESSION_CASES,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(edits=mutations(), how=byte_damage)
def test_fuzzed_session_files(folder, edits, how):
    root, session = folder
    base = json.loads((root / "base.mdf.json").read_text())
    target = root / "fuzz.mdf.json"
    target.write_bytes(damage(dumps(apply(base, edits)), how))
    before = snapshot(root)
    expect_one_line(lambda: _use_session_doc(session, target))
    assert snapshot(root) == before, "a file changed"
    COUNT["session"] += 1


@settings(
    max_examples=MARKUPS_CASES,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(edits=mutations(), how=byte_damage)
def test_fuzzed_markups_files(folder, edits, how):
    root, session = folder
    base = json.loads((root / "base.mrk.json").read_text())
    target = root / "fuzz.mrk.json"
    target.write_bytes(damage(dumps(apply(base, edits)), how))
    before = snapshot(root)

    def use() -> None:
        cp = read_controls(target)
        assert np.isfinite(cp.points).all() and cp.points.shape[1] == 3
        assert all(isinstance(x, str) for x in cp.labels)
        session.import_controls(target)

    expect_one_line(use)
    assert snapshot(root) == before, "a file changed"
    COUNT["markups"] += 1


@settings(
    max_examples=END_TO_END_CASES,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(edits=mutations())
def test_fuzzed_sessions_opened_end_to_end(folder, edits):
    root, _ = folder
    base = json.loads((root / "base.mdf.json").read_text())
    target = root / "fuzz2.mdf.json"
    target.write_bytes(dumps(apply(base, edits)))
    before = snapshot(root)
    fresh = Session(cache_dir=False)
    warnings = expect_one_line(lambda: fresh.open_session(target))
    assert warnings is None or all("\n" not in w for w in warnings)
    assert snapshot(root) == before
    COUNT["open_session"] += 1
