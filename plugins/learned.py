"""Learned: a patient's own motion, fitted to a measured 4D series by ``medideform learn``.

The motion file carries the rest controls it was fitted with and their positions at each
frame of the series; the controls follow a periodic cubic spline through those frames, so
frame k of the series is reproduced at t = k * period / N and the cycle loops without a jump.
Replay needs no control file: the controls come with the motion (``--controls auto``).
On another organ, map the motion onto it first (``medideform transfer``).
"""

from __future__ import annotations

import numpy as np

from medideform.core.motion import Parameter, cycle_phase
from medideform.learn.motionfile import DEFAULT_PERIOD_S, LearnedMotion, parse

NAME = "learned"
TITLE = "Learned from a series (a patient's own cycle)"
DESCRIPTION = (
    "A motion fitted to a measured series of meshes (cine MRI or 4D CT surfaces) by "
    "`medideform learn`: give its MOTION.json as the file parameter. The controls stored in the "
    "file are used, and frame 0 of the series is the rest pose. Without a file the organ "
    "stays at rest."
)

PARAMETERS = [
    Parameter(
        "file",
        {},
        kind="json",
        help="The learned motion (a MOTION.json written by `medideform learn`).",
    ),
    Parameter(
        "rate",
        0.0,
        0.0,
        300.0,
        "1/min",
        "Cycles per minute; 0 plays at the rate stored in the file.",
    ),
]


def _motion(params: dict) -> LearnedMotion | None:
    doc = params["file"]
    if doc in ({}, None, []):
        return None
    return parse(doc)


def period(params: dict) -> float:
    """Seconds per cycle: 60 / rate, or the file's period when rate is 0."""
    if params["rate"] > 0:
        return 60.0 / float(params["rate"])
    motion = _motion(params)
    return motion.period_s if motion is not None else DEFAULT_PERIOD_S


def check_params(params: dict) -> None:
    """Reject a malformed file early (its rows are checked against the controls later)."""
    _motion(params)


def own_controls(params: dict) -> dict | None:
    """The rest controls stored in the motion file (None without a file)."""
    motion = _motion(params)
    if motion is None:
        return None
    return {"points": motion.controls, "is_hull": motion.is_hull, "labels": motion.labels}


def positions(rest_controls: np.ndarray, is_hull: np.ndarray, t: float, params: dict) -> np.ndarray:
    """The stored trajectory at time ``t``, as displacements from the file's rest controls.

    Applied as displacements, so controls nudged by the user after loading keep their offset.
    """
    motion = _motion(params)
    if motion is None:
        return rest_controls.copy()
    n = len(rest_controls)
    if len(motion.controls) != n:
        raise ValueError(
            f"the learned motion has {len(motion.controls)} controls but there are "
            f"{n}; use the controls stored in the file (--controls auto)"
        )
    pose = motion.at_phase(cycle_phase(t, period(params)))
    return rest_controls + (pose - motion.controls)
