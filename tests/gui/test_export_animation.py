"""File > Export animation in the real window: a .glb another reader rebuilds, and the page."""

from __future__ import annotations

import numpy as np
from gui_helpers import open_and_wait

from tests.io.gltf_helpers import Glb, to_gltf


def test_export_animation_menu_writes_glb_and_page(qtbot, window, liver, tmp_path):
    win = window
    titles = [a.text() for a in win.menuBar().actions()[0].menu().actions()]
    assert "Export &animation (glTF, web page)…" in titles
    open_and_wait(qtbot, win, liver, motion="breathing", suggested=True)
    assert win.acts.export_animation.isEnabled()
    s = win.session
    out = tmp_path / "out"
    for name in ("a.glb", "a.html"):
        assert win.exports.export_animation_to(out / name, fps=8) is not None
        qtbot.waitUntil(lambda: win.status.task is None, timeout=120_000)
    assert not win.errors.messages, win.errors.messages
    assert "morph targets:" in win.statusBar().currentMessage()
    g = Glb(out / "a.glb")
    np.testing.assert_allclose(g.rest(), to_gltf(np.asarray(s.rest_points)), atol=1e-6)
    t, w = g.keys()
    times = s.frame_times(fps=8)
    np.testing.assert_allclose(t[:-1], times, atol=1e-6)
    k = len(times) // 2
    rebuilt = g.rest() + np.einsum("r,rij->ij", w[k], g.targets())
    want = to_gltf(s.deformed_points(t=float(times[k])))
    diag = np.linalg.norm(np.ptp(np.asarray(s.rest_points), axis=0)) / 1000
    assert np.linalg.norm(rebuilt - want, axis=1).max() <= 1e-3 * diag
    page = (out / "a.html").read_text()
    assert "Volume (mL)" in page and '"glb":"' in page
