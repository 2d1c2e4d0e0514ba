"""Keyframes: the user's own poses of the control points, looped by a periodic cubic spline.

A keyframe is ``{"t": seconds, "positions": [[x, y, z], ...]}`` with one row per control point
(hull rows included; they stay fixed whatever the keyframe says). Unless a keyframe sits at
t = 0, the rest pose is the keyframe at t = 0, so frame 0 is the rest pose. Without keyframes
the organ stays at rest.
"""

from __future__ import annotations

import numpy as np
from scipy.interpolate import CubicSpline

from medideform.core.motion import Parameter, cycle_phase

NAME = "keyframes"
TITLE = "Keyframes (your own cycle)"
DESCRIPTION = (
    "Poses of the control points at chosen times, interpolated by a smooth periodic spline so "
    "the cycle loops without a jump. Give them as JSON (or a .json file): a list of "
    '{"t": seconds, "positions": [[x, y, z], ...]}. The rest pose is the keyframe at t = 0 '
    "unless one is given there. Without keyframes the organ stays at rest."
)

PARAMETERS = [
    Parameter("period", 4.0, 0.1, 600.0, "s", "Length of the cycle."),
    Parameter(
        "keyframes",
        [],
        kind="json",
        help='List of {"t": seconds, "positions": [[x, y, z], ...]}, one row per control.',
    ),
]

#: Two keyframes closer than this fraction of the period count as the same time.
TIME_TOL = 1e-9


def period(params: dict) -> float:
    """Seconds per cycle."""
    return float(params["period"])


def _frames(params: dict) -> list[tuple[float, np.ndarray]]:
    """Validated (time, (n, 3) positions) pairs sorted by time, times in [0, period)."""
    data = params["keyframes"]
    if isinstance(data, dict) and "keyframes" in data:
        data = data["keyframes"]
    if not isinstance(data, list):
        raise ValueError(
            'keyframes must be a list of {"t": seconds, "positions": [[x, y, z], ...]}'
        )
    period_s = float(params["period"])
    frames, rows = [], None
    for i, item in enumerate(data):
        if not isinstance(item, dict) or "t" not in item or "positions" not in item:
            raise ValueError(f'keyframe {i} needs "t" and "positions"')
        try:
            t = float(item["t"])
            pose = np.asarray(item["positions"], dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(
                f"keyframe {i}: t must be a number and positions rows of 3 numbers"
            ) from None
        if not np.isfinite(t) or not 0 <= t < period_s:
            raise ValueError(
                f"keyframe {i}: t = {item['t']} is outside 0..{period_s:g} s (the period)"
            )
        if pose.ndim != 2 or pose.shape[1] != 3 or not np.isfinite(pose).all():
            raise ValueError(f"keyframe {i}: positions must be finite rows of [x, y, z]")
        if rows is not None and len(pose) != rows:
            raise ValueError(f"keyframe {i} has {len(pose)} rows, keyframe 0 has {rows}")
        rows = len(pose)
        frames.append((t, pose))
    frames.sort(key=lambda f: f[0])
    times = [f[0] for f in frames]
    if any(b - a <= TIME_TOL * period_s for a, b in zip(times, times[1:], strict=False)):
        raise ValueError("two keyframes share the same time")
    return frames


def check_params(params: dict) -> None:
    """Reject malformed keyframes early (the row count is checked against the controls later)."""
    _frames(params)


def positions(rest_controls: np.ndarray, is_hull: np.ndarray, t: float, params: dict) -> np.ndarray:
    """Control positions interpolated between the keyframes.

    Parameters
    ----------
    rest_controls : (n, 3) float64
    is_hull : (n,) bool
    t : float, seconds
    params : dict (validated)

    Returns
    -------
    (n, 3) float64
    """
    frames = _frames(params)
    if not frames:
        return rest_controls.copy()
    n = len(rest_controls)
    if len(frames[0][1]) != n:
        raise ValueError(
            f"keyframes have {len(frames[0][1])} rows but there are {n} control points"
        )
    period_s = float(params["period"])
    if frames[0][0] > TIME_TOL * period_s:
        frames.insert(0, (0.0, rest_controls))
    if len(frames) == 1:
        return frames[0][1].copy()
    times = np.array([f[0] for f in frames] + [period_s])
    poses = np.stack([f[1] for f in frames] + [frames[0][1]])
    spline = CubicSpline(times, poses, bc_type="periodic", axis=0)
    return np.asarray(spline(cycle_phase(t, period_s) * period_s))


def record(params: dict, t: float, positions: list) -> dict:
    """``params`` with the pose ``positions`` recorded at ``t`` seconds (the contract's
    ``record`` hook): a keyframe already at ``t`` is replaced, the list stays sorted by time."""
    frames = [dict(k) for k in params.get("keyframes") or []]
    frames = [k for k in frames if abs(float(k["t"]) - t) > TIME_TOL]
    frames.append({"t": t, "positions": positions})
    frames.sort(key=lambda k: float(k["t"]))
    return {**params, "keyframes": frames}
