"""The session's weights after an edit of one control start from the previous solve and equal
a cold solve of the same controls."""

from __future__ import annotations

import numpy as np

from medideform.core import celestial, s_celestial_weights


def test_edits_of_one_control_start_from_the_last_solve(tmp_path, ball_path, inside_point):
    from medideform.session import Session

    s = Session(cache_dir=False)  # no weights cache: every change is solved
    s.open_mesh(ball_path)
    i = s.add_control(inside_point(s))
    s.compute_weights()
    assert celestial.last_stats["incremental"] == 0.0  # nothing to start from yet
    edits = [
        lambda: s.move_control(i, inside_point(s, (0.1, 0.2, -0.3))),
        lambda: s.add_control(inside_point(s, (-0.4, 0.1, 0.2))),
        lambda: s.remove_control(i),
    ]
    for edit in edits:
        edit()
        w = s.compute_weights()
        assert celestial.last_stats["incremental"] == 1.0
        cold = s_celestial_weights(s.rest_points, s.control_points)
        assert np.abs(w - cold).max() <= 1e-10
    # Another mesh: the state of the old one is never used for it.
    s.open_mesh(ball_path)
    s.add_control(inside_point(s))
    s.compute_weights()
    assert celestial.last_stats["incremental"] == 0.0
