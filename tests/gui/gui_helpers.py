"""Helpers shared by the GUI tests (a module, not conftest, so tests can import it)."""

from __future__ import annotations

from pathlib import Path

#: Generous: the first run compiles the weights kernel (cached on disk afterwards).
WEIGHTS_TIMEOUT_MS = 240_000


def open_and_wait(qtbot, win, path: Path, **kw) -> None:
    """Open ``path`` as the user does and wait for the load and the weights."""
    assert win.open_path(path, **kw)
    qtbot.waitUntil(lambda: not win.loading, timeout=60_000)
    assert win.session.has_mesh, win.errors.messages
    wait_weights(qtbot, win)


def wait_weights(qtbot, win) -> None:
    qtbot.waitUntil(
        lambda: win.session.weights_ready and not win.weights.busy, timeout=WEIGHTS_TIMEOUT_MS
    )
