from __future__ import annotations

import os
import stat

import pytest

from medideform.io.atomic import FILE_MODE, atomic_path, write_text_atomic


def test_written_files_get_normal_permissions(tmp_path):
    target = tmp_path / "out.json"
    write_text_atomic(target, "{}")
    assert stat.S_IMODE(os.stat(target).st_mode) == FILE_MODE
    assert FILE_MODE & 0o044, "colleagues (group/other) can read what we write under umask 022"


def test_a_failed_write_leaves_the_old_file_and_no_temp(tmp_path):
    target = tmp_path / "mesh.stl"
    target.write_text("original")
    with pytest.raises(RuntimeError):
        with atomic_path(target) as tmp:
            tmp.write_text("half")
            raise RuntimeError("disk full")
    assert target.read_text() == "original"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mesh.stl"]


def _dead_pid() -> int:
    """The pid of a process that has exited (reaped)."""
    import subprocess
    import sys

    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def test_temporaries_are_recognisable_and_keep_the_suffix(tmp_path):
    from medideform.io.atomic import TMP_PREFIX, is_ours

    seen = []
    with atomic_path(tmp_path / "beat.mp4") as tmp:
        seen.append(tmp.name)
        tmp.write_bytes(b"x")
    assert seen[0].startswith(TMP_PREFIX) and seen[0].endswith("-beat.mp4")
    assert is_ours(seen[0]) and not is_ours("beat.mp4") and not is_ours(".beat.abc.mp4")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["beat.mp4"]


def test_sweep_removes_only_provably_stale_leftovers(tmp_path):
    import shutil

    from medideform.io.atomic import STALE_MIN_AGE_S, _owner, sweep_stale, temp_name

    dead = _dead_pid()
    me = _owner()
    mine_now = tmp_path / temp_name("live.vtp")  # this process: alive
    mine_now.write_text("in use")
    stale_name = temp_name("old.vtp").replace(me.split("-", 1)[0] + "-", f"{dead}-", 1)
    stale = tmp_path / stale_name
    stale.write_text("left by a killed run")
    stale_dir = tmp_path / temp_name("frames.stage").replace(
        me.split("-", 1)[0] + "-", f"{dead}-", 1
    )
    stale_dir.mkdir()
    (stale_dir / "frame_0000.vtp").write_text("x")
    young = tmp_path / temp_name("young.vtp").replace(me.split("-", 1)[0] + "-", f"{dead}-", 1)
    young.write_text("too recent to judge")
    other_host = tmp_path / stale_name.replace(me.split("-")[2], "00000000")
    other_host.write_text("another machine's")
    user = tmp_path / ".medideform-tmp-notes.txt"  # our prefix, not our name
    user.write_text("the user's")
    old = 1_000_000_000
    for p in (stale, stale_dir, other_host, user, mine_now):
        os.utime(p, (old, old))
    removed = sweep_stale(tmp_path)
    assert sorted(p.name for p in removed) == sorted([stale.name, stale_dir.name])
    left = sorted(p.name for p in tmp_path.iterdir())
    assert left == sorted([mine_now.name, young.name, other_host.name, user.name])
    assert STALE_MIN_AGE_S > 0
    shutil.rmtree(tmp_path)
