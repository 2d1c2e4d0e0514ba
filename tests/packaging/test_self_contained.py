"""The repository is self-contained: no source file or document points outside it.

Docstrings, comments and documents cite the repository's own files or public references, never
a folder that exists only on a developer's machine (a sibling ``shared`` folder, ``/work``).
"""

from __future__ import annotations

import os
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
#: Spelled in pieces so that this file does not match itself.
FORBIDDEN = ("../" + "shared", "/" + "work/")
#: Folders that are not the repository's own text: VCS, virtual environments, npm, builds.
SKIP_DIRS = {".git", ".venv", "node_modules", "build", "dist", "__pycache__", ".ruff_cache"}


def _texts() -> list[Path]:
    found = []
    for root, dirs, files in os.walk(REPO):
        dirs[:] = [
            d
            for d in dirs
            if d not in SKIP_DIRS
            and not d.endswith(".egg-info")
            and not (Path(root, d) / "pyvenv.cfg").is_file()
        ]
        found += [Path(root, f) for f in files if f.endswith((".py", ".md"))]
    return found


def test_no_file_mentions_a_folder_outside_the_repository():
    texts = _texts()
    assert REPO / "medideform" / "session.py" in texts or (REPO / "medideform" / "session").is_dir()
    assert len(texts) > 100
    hits = []
    for path in texts:
        for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            hits += [
                f"{path.relative_to(REPO)}:{number}: {line.strip()}" for f in FORBIDDEN if f in line
            ]
    assert hits == [], "\n".join(hits)
