"""The little state the window's parts share, in one explicit object.

The file controller, the autosaver, the frame presenter and the window read and write these
fields; nothing else is shared between them (each part gets this object in its constructor).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path


@dataclass
class WindowState:
    """What the window's parts share about the document on screen.

    Attributes
    ----------
    path : Path or None
        The session file Save writes to (None: Save asks where).
    dirty : bool
        The session changed since it was opened, saved or autosaved.
    loading : bool
        A file is being opened on a worker (the views show the old mesh meanwhile).
    closing : bool
        The window is shutting down: nothing may start new work.
    last_loaded : str or None
        The last file opened.
    warnings : list of str
        The warnings of the last open (shown in the mesh report).
    opened_at : float or None
        ``time.perf_counter()`` when the last open was asked for.
    first_frame_s : float or None
        Seconds from that request to the first animated frame.
    time_after_load : float or None
        The command line's ``--time``: the moment shown, paused, once a mesh is in.
    camera_after_load : str or None
        The command line's ``--camera``: the preset used once a mesh is in.
    """

    path: Path | None = None
    dirty: bool = False
    loading: bool = False
    closing: bool = False
    last_loaded: str | None = None
    warnings: list[str] = field(default_factory=list)
    opened_at: float | None = None
    first_frame_s: float | None = None
    time_after_load: float | None = None
    camera_after_load: str | None = None
