"""The session's weights: their key, the cache, the worker job, the installed matrix.

Qt-free; a :class:`WeightsJob` is a snapshot safe to run on a worker thread.
"""

from __future__ import annotations

import hashlib
import logging
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from psygnal import Signal

from medideform.core import CancelledError, s_celestial_weights
from medideform.errors import Cancelled, MedideformError

log = logging.getLogger(__name__)

#: Largest weight matrix (vertices x controls x 8 bytes) computed or held.
MAX_WEIGHTS_BYTES = 4 * 1024**3
#: Weight scheme stored in the cache key.
WEIGHT_SCHEME = "s"

Progress = Callable[[int, int], bool | None]


@dataclass(frozen=True)
class WeightsJob:
    """A snapshot of what the weights depend on, safe to compute on a worker thread.

    ``run(progress)`` touches no session state; hand its result to ``Session.install_weights``.
    """

    key: str
    points: NDArray[np.float64]
    controls: NDArray[np.float64]
    mesh_key: str
    cache: Any
    # The session's box for the last solve's SolverState: after an edit of one control the
    # next solve starts every point from its previous solution (s_celestial_weights checks
    # that the state matches these points and controls, and solves cold when it does not).
    solver_state: dict | None = None

    def run(self, progress: Progress | None = None) -> NDArray[np.float64]:
        """Weights from the cache, or computed (then stored in the cache).

        Raises
        ------
        OutsideHullError, ConvergenceError, Cancelled
        MedideformError
            The matrix would not fit in memory (refused before it is allocated).
        """
        from medideform.io.outputs import check_weights_memory

        check_weights_memory(len(self.points), len(self.controls))
        if self.cache is not None:
            try:
                cached = self.cache.get(
                    self.mesh_key,
                    self.controls,
                    len(self.points),
                    scheme=WEIGHT_SCHEME,
                    points=self.points,
                )
            except Exception as exc:  # a broken cache must never stop the work
                log.warning("weights cache unreadable: %s", exc)
                cached = None
            if cached is not None and np.shape(cached) == (len(self.points), len(self.controls)):
                if progress is not None:
                    progress(len(self.points), len(self.points))
                return np.asarray(cached, dtype=np.float64)
        cb = None
        if progress is not None:

            def cb(done: int, total: int) -> bool:
                return progress(done, total) is not False

        box = self.solver_state
        try:
            w, state = s_celestial_weights(
                self.points,
                self.controls,
                progress=cb,
                return_state=True,
                start=None if box is None else box.get("last"),
            )
        except CancelledError as exc:
            raise Cancelled("weight computation cancelled") from exc
        w = np.asarray(w, dtype=np.float64)
        if box is not None:
            box["last"] = state
        if self.cache is not None:
            try:
                self.cache.put(self.mesh_key, self.controls, w, scheme=WEIGHT_SCHEME)
            except Exception as exc:
                log.warning("weights cache not written: %s", exc)
        return w


def weights_key(mesh_key: str, controls: NDArray[np.float64]) -> str:
    """Identifies (mesh, controls): a worker's result is valid only while this is unchanged."""
    h = hashlib.sha256(mesh_key.encode())
    h.update(np.ascontiguousarray(controls).tobytes())
    h.update(WEIGHT_SCHEME.encode())
    return h.hexdigest()


class WeightsStore:
    """The weights of the current (mesh, controls), the cache they come from and go to.

    Parameters
    ----------
    cache_dir : str or Path, optional
        Directory of the weights cache (``None``: the cache's default; ``False``: no cache).

    Signals
    -------
    state_changed(state, key)
        ``"stale"`` after every change of the controls, ``"ready"`` when weights for ``key``
        were installed.
    """

    state_changed = Signal(str, str)

    def __init__(self, cache_dir: str | Path | None | bool = None) -> None:
        if cache_dir is False:
            self.cache = None
        else:
            from medideform.io.weights_cache import WeightsCache

            self.cache = WeightsCache(cache_dir)
        self._weights: NDArray[np.float64] | None = None
        self._for = ""
        self._solver_state: dict = {}
        self._rows: tuple[NDArray, NDArray, NDArray] | None = None

    @property
    def cache_dir(self) -> Path | None:
        """Directory of the weights cache (None without one)."""
        return None if self.cache is None else Path(self.cache.directory)

    def forget(self) -> None:
        """A new mesh: no weights, and the last solve's state belongs to the old mesh."""
        self._weights = None
        self._for = ""
        self._solver_state = {}
        self._rows = None

    def ready(self, key: str) -> bool:
        return self._weights is not None and self._for == key

    def get(self, key: str) -> NDArray[np.float64] | None:
        """The weights if they were computed for ``key``, else None."""
        return self._weights if self.ready(key) else None

    def rows(self, key: str, rows: ArrayLike) -> NDArray[np.float64] | None:
        """``W[rows]`` of the weights for ``key`` (None while stale), gathered once and kept
        while the weights and the rows stay the same: a level-of-detail proxy deforms its
        rows every frame, and gathering them each time copied 1.4 MB a frame at 100k."""
        w = self.get(key)
        if w is None:
            return None
        r = np.asarray(rows, dtype=np.intp)
        kept = self._rows
        if kept is not None and kept[0] is w and np.array_equal(kept[1], r):
            return kept[2]
        sub = w[r]
        self._rows = (w, r.copy(), sub)
        return sub

    def mark_stale(self, key: str) -> None:
        self.state_changed.emit("stale", key)

    def job(self, key: str, mesh_key: str, rest: NDArray, controls: NDArray) -> WeightsJob:
        """A snapshot to compute on a worker; refused when the matrix is over the limit."""
        need = len(rest) * len(controls) * 8
        if need > MAX_WEIGHTS_BYTES:
            raise MedideformError(
                f"the weights would take {need / 2**30:.1f} GiB ({len(rest):,} vertices x "
                f"{len(controls)} control points); the limit is "
                f"{MAX_WEIGHTS_BYTES / 2**30:.0f} GiB: decimate the mesh or use fewer points"
            )
        return WeightsJob(
            key=key,
            points=rest,
            controls=np.array(controls),
            mesh_key=mesh_key,
            cache=self.cache,
            solver_state=self._solver_state,
        )

    def install(self, key: str, weights: ArrayLike, shape: tuple[int, int]) -> bool:
        """Keep ``weights`` for ``key`` if they have ``shape``; emits ``state_changed``."""
        w = np.asarray(weights, dtype=np.float64)
        if w.shape != shape:
            return False
        self._weights = w
        self._for = key
        self.state_changed.emit("ready", key)
        return True
