"""S- and T-Celestial coordinates of points with respect to freely placed control points.

The method is from *3D Model Deformations With Arbitrary Control Points* (Celestial coordinates,
sections 3-6): positive generalized barycentric coordinates that need no cage, only control
points whose convex hull holds the points. How we solve it, and why, is in ``_kernels.py``.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from medideform.core import constants as C
from medideform.core.errors import CancelledError, ConvergenceError, OutsideHullError
from medideform.core.hull import hull_facets

Progress = Callable[[int, int], "bool | None"]

#: Per-call diagnostics of the last solve, for benchmarks: iterations mean/max, residual.
last_stats: dict[str, float] = {}


def warmup() -> float:
    """Compile the kernels (or load them from numba's on-disk cache); returns seconds taken.

    The application calls this on a background thread at launch so the first weight
    computation does not wait for the compiler.
    """
    import time

    t0 = time.perf_counter()
    from medideform.core import _kernels, _mesh_kernels

    _kernels.compile_all()
    _mesh_kernels.compile_all()  # normals, volumes, displacements of every frame
    # One small solve through the public path: the first call of scipy's qhull (the hull
    # test) and numba's thread pool at full width otherwise cost the first real solve
    # ~0.13 s, doubling the first 100k-vertex weights after launch.
    rng = np.random.default_rng(0)
    pts = rng.uniform(-0.5, 0.5, size=(512, 3))
    cube = np.array([[x, y, z] for x in (-1.0, 1.0) for y in (-1.0, 1.0) for z in (-1.0, 1.0)])
    s_celestial_weights(pts, cube)
    return time.perf_counter() - t0


def kernels_cached() -> bool:
    """Whether numba's on-disk cache holds the weights kernel for this source and numba version
    (so :func:`warmup` loads rather than compiles). Reads only the cache's index."""
    from medideform.core import _kernels, _lanes

    try:
        indices = [
            k._cache._cache_file._load_index()
            for k in (_kernels.s_celestial_rows, _lanes.s_celestial_lanes)
        ]
    except Exception:  # numba's cache layout is private: on any surprise, assume it is there
        return True
    # One entry per output dtype that compile_all() builds, for each weights kernel.
    return all(len(index) >= 2 for index in indices)


def _check_inputs(points: ArrayLike, controls: ArrayLike) -> tuple[NDArray, NDArray]:
    p = np.ascontiguousarray(points, dtype=np.float64)
    v = np.ascontiguousarray(controls, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"points must be an (N, 3) array, got shape {p.shape}")
    if v.ndim != 2 or v.shape[1] != 3 or len(v) < 4:
        raise ValueError(
            f"controls must be an (n, 3) array with n >= 4 (a volume), got shape {v.shape}"
        )
    if not (np.isfinite(p).all() and np.isfinite(v).all()):
        raise ValueError("points and controls must be finite (found NaN or infinity)")
    return p, v


class SolverState:
    """Opaque per-point S-Celestial solver state, from ``return_state=True``.

    Holds each point's solution in the solver's own variable (the centre of its wrapping
    sphere, which does not depend on the order of the controls) and its derivative with
    respect to the point (3x3, row-major; NaN where the solver did not leave one), together
    with the points and controls it was solved for. Pass it as ``start=`` to re-solve after a
    small edit. Internally the per-point arrays are kept in the solver's processing order
    (``order``), which the next solve reuses so it reads them in sequence.
    """

    __slots__ = ("points", "controls", "order", "y_seq", "jac_seq")

    def __init__(
        self, points: NDArray, controls: NDArray, order: NDArray, y_seq: NDArray, jac_seq: NDArray
    ) -> None:
        self.points = points
        self.controls = controls
        self.order = order
        self.y_seq = y_seq
        self.jac_seq = jac_seq

    @property
    def y(self) -> NDArray:
        """(N, 3) each point's solution, by point (NaN for a point on a control)."""
        y = np.empty_like(self.y_seq)
        y[self.order] = self.y_seq
        return y

    def __repr__(self) -> str:
        return f"SolverState({len(self.points)} points, {len(self.controls)} controls)"


def _rows_equal(a: NDArray, b: NDArray) -> NDArray:
    return (a == b).all(axis=1)


def _one_row_apart(old: NDArray, new: NDArray) -> bool:
    """True when ``new`` is ``old`` with one row moved (same count: rows matched by index), or
    one row added or removed (rows matched by equal coordinates), or no change at all."""
    if len(old) == len(new):
        return int((~_rows_equal(old, new)).sum()) <= 1
    if abs(len(old) - len(new)) != 1:
        return False
    small, big = (old, new) if len(old) < len(new) else (new, old)
    # Every row of the smaller set must be found in the larger one, each used once.
    free = np.ones(len(big), dtype=bool)
    for row in small:
        hit = np.flatnonzero(free & _rows_equal(big, row[None, :]))
        if not len(hit):
            return False
        free[hit[0]] = False
    return True


def _usable_start(start: SolverState | None, p: NDArray, v: NDArray) -> SolverState | None:
    """``start`` when it was solved for these points and controls one edit apart, else None
    (a cold solve)."""
    if start is None:
        return None
    if not isinstance(start, SolverState):
        raise TypeError(
            "start must be the state returned by s_celestial_weights(..., return_state=True)"
        )
    if start.points.shape != p.shape or not np.array_equal(start.points, p):
        return None
    m = len(p)
    if start.order.shape != (m,) or start.y_seq.shape != (m, 3) or start.jac_seq.shape != (m, 9):
        return None  # the kernel indexes these unchecked
    if m and not (start.order.min() >= 0 and start.order.max() < m):
        return None
    if not _one_row_apart(start.controls, v):
        return None
    return start


def _describe(indices: NDArray, total: int) -> str:
    shown = ", ".join(str(i) for i in indices[:10])
    more = f" and {len(indices) - 10} more" if len(indices) > 10 else ""
    return f"{len(indices)} of {total} points (indices {shown}{more})"


def _solve(
    scheme: str,
    points: ArrayLike,
    controls: ArrayLike,
    s: NDArray | None,
    progress: Progress | None,
    dtype: type,
    chunk_size: int | None,
    warm_start: bool,
    start_state: SolverState | None = None,
    want_state: bool = False,
) -> NDArray | tuple[NDArray, SolverState]:
    from medideform.core import _kernels, _lanes

    p, v = _check_inputs(points, controls)
    init = _usable_start(start_state, p, v)
    y_out = np.empty((len(p), 3))
    # dy/dp of every point only when a state is returned (the next incremental call uses it).
    j_out = np.empty((len(p) if want_state else 0, 9))
    n_pts, n = len(p), len(v)
    if dtype not in (np.float64, np.float32):
        raise ValueError("dtype must be numpy.float64 or numpy.float32")
    out = np.empty((n_pts, n), dtype=dtype)
    if n_pts == 0:
        state = SolverState(p.copy(), v.copy(), np.arange(0, dtype=np.intp), y_out, j_out)
        return (out, state) if want_state else out
    extent = float(np.linalg.norm(v.max(axis=0) - v.min(axis=0)))
    v_rel = v - v.mean(axis=0)
    p_rel = p - v.mean(axis=0)
    coincident = C.COINCIDENT_TOL * extent

    # Containment first: outside the hull there is no solution, on its boundary the solution
    # escapes to infinity. Points on a control are interpolated exactly and always allowed.
    outside, order = _kernels.prepare(p_rel, hull_facets(v_rel), C.HULL_TOL * extent)
    if outside.any():
        cand = np.flatnonzero(outside)
        d = np.linalg.norm(p_rel[cand, None, :] - v_rel[None, :, :], axis=2).min(axis=1)
        bad = cand[d > coincident]
        if len(bad):
            raise OutsideHullError(
                f"{_describe(bad, n_pts)} lie outside or on the convex hull of the "
                f"{n} control points; enlarge the hull margin or add control points around them",
                indices=bad,
            )
    if init is not None:
        # The order the state was solved in: its per-point arrays are read in sequence, and
        # each point's predecessor is the one whose change predicts its own.
        order = init.order
    elif not warm_start:
        order = np.arange(n_pts, dtype=np.intp)
    chunk = max(1, int(chunk_size or C.CHUNK_SIZE))
    status = np.empty(n_pts, dtype=np.int8)
    iters = np.empty(n_pts, dtype=np.int32)
    err = np.empty(n_pts)
    # The kernels stop on the reproduction error |sum beta_i q_i| / sum w_i, a length.
    tol = C.RESIDUAL_TOL * extent
    if scheme == "s":
        # In processing order: the kernel reads them in sequence.
        p_seq = _kernels.gather_rows(p_rel, order)
    for start in range(0, n_pts, chunk):
        stop = min(n_pts, start + chunk)
        if scheme == "s" and (init is not None or warm_start):
            _lanes.s_celestial_lanes(
                p_seq,
                order,
                start,
                stop,
                v_rel,
                tol,
                coincident,
                C.LANE_RUN,
                y_out if init is None else init.y_seq,
                j_out if init is None else init.jac_seq,
                init is not None,
                y_out,
                j_out,
                C.LANE_MAX_STEPS,
                C.LANE_MIN_ACTIVE,
                C.WARM_MAX_ITER,
                C.MAX_ITER,
                C.MAX_BACKTRACK,
                out,
                status,
                iters,
                err,
            )
        elif scheme == "s":
            # Only a cold solve with no start state comes here (the lanes take the others).
            _kernels.s_celestial_rows(
                p_seq,
                order,
                start,
                stop,
                v_rel,
                tol,
                coincident,
                C.WARM_BLOCK,
                False,
                y_out,
                j_out,
                False,
                y_out,
                j_out,
                C.WARM_MAX_ITER,
                C.MAX_ITER,
                C.MAX_BACKTRACK,
                out,
                status,
                iters,
                err,
            )
        else:
            _kernels.t_celestial_rows(
                p_rel,
                order,
                start,
                stop,
                v_rel,
                s,
                tol,
                coincident,
                C.WARM_BLOCK,
                C.MAX_ITER,
                C.MAX_BACKTRACK,
                out,
                status,
                iters,
                err,
            )
        if progress is not None and progress(stop, n_pts) is False:
            raise CancelledError("weight computation cancelled")
    # Every row is verified from the row itself (the kernel recomputes |W @ V - p| from the
    # normalized weights, NaN for a negative weight): a row that fails is never returned.
    bad = (status == 0) | ~(err <= C.REPRODUCTION_TOL * extent)
    worst = float(err[~bad].max(initial=0.0)) / extent
    last_stats.clear()
    last_stats.update(
        mean_iter=float(iters.mean()),
        max_iter=int(iters.max()),
        worst_residual=worst,
        incremental=float(init is not None),
    )
    if bad.any():
        bad = np.flatnonzero(bad)
        raise ConvergenceError(
            f"the solver did not converge for {_describe(bad, n_pts)}; they lie extremely "
            "close to the controls' hull: move the nearest hull points outward",
            indices=bad,
        )
    if want_state:
        return out, SolverState(p.copy(), v.copy(), order, y_out, j_out)
    return out


def s_celestial_weights(
    points: ArrayLike,
    controls: ArrayLike,
    *,
    progress: Progress | None = None,
    dtype: type = np.float64,
    chunk_size: int | None = None,
    warm_start: bool = True,
    return_state: bool = False,
    start: SolverState | None = None,
) -> NDArray | tuple[NDArray, SolverState]:
    """S-Celestial coordinates (paper section 5) of ``points`` with respect to ``controls``.

    Parameters
    ----------
    points : (N, 3) float
        Points strictly inside the convex hull of ``controls`` (or on a control).
    controls : (n, 3) float, n >= 4
        Control points enclosing a volume.
    progress : callable(done, total) -> bool, optional
        Called after each chunk; returning ``False`` cancels with ``CancelledError``.
    dtype : numpy.float64 or numpy.float32
        Storage type of the result (the solve is always float64; float32 halves memory).
    chunk_size : int, optional
        Points per chunk (bounds temporary memory and sets the progress granularity).
    warm_start : bool
        Order points along a space-filling curve and start each from its neighbour's
        solution (capped, with a cold restart); every row is verified either way.
    return_state : bool
        Also return the solver state of every point (for ``start=`` after an edit).
    start : SolverState, optional
        The state of an earlier call on the same points whose controls differ from
        ``controls`` by one moved row (same count, rows matched by index), or one added or
        removed row (matched by equal coordinates). Each point then starts from its own
        previous solution plus the change its neighbour along the space-filling curve saw,
        to first order in the step between them (capped, with a cold restart), and the rows
        are verified as always;
        the result equals a cold solve's to the solver's tolerance. A state that does not
        match is ignored (a cold solve).

    Returns
    -------
    (N, n) dtype
        Rows non-negative, summing to one, with ``W @ controls == points``.
    SolverState
        Only with ``return_state=True``.

    Raises
    ------
    OutsideHullError
        Points outside or on the boundary of the controls' convex hull (with their indices).
    ConvergenceError
        Points for which the solver could not reach the tolerance (never returned silently).
    CancelledError
        The progress callback returned ``False``.
    """
    return _solve(
        "s", points, controls, None, progress, dtype, chunk_size, warm_start, start, return_state
    )


def t_celestial_weights(
    points: ArrayLike,
    controls: ArrayLike,
    s: ArrayLike | None = None,
    *,
    progress: Progress | None = None,
    dtype: type = np.float64,
    chunk_size: int | None = None,
) -> NDArray:
    """T-Celestial coordinates (paper section 4, eq. 8-9) with per-handle biases ``s``.

    Parameters
    ----------
    points : (N, 3) float
    controls : (n, 3) float, n >= 4
    s : (n,) float >= 0, optional
        Per-handle bias of eq. 8 (default 0): a larger ``s_i`` widens handle i's influence.
    progress, dtype, chunk_size
        As for :func:`s_celestial_weights`.

    Returns
    -------
    (N, n) dtype
        Rows non-negative, summing to one, reproducing the points.
    """
    n = np.asarray(controls).shape[0] if np.ndim(controls) == 2 else 0
    if s is None:
        bias = np.zeros(n)
    else:
        bias = np.ascontiguousarray(s, dtype=np.float64).reshape(-1)
        if bias.shape != (n,) or not np.isfinite(bias).all() or (bias < 0).any():
            raise ValueError(f"s must hold {n} finite values >= 0, one per control")
    return _solve("t", points, controls, bias, progress, dtype, chunk_size, False)
