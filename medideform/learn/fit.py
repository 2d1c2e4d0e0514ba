"""Least-squares fit of a control-point trajectory to a measured series of meshes.

With the weights ``W`` of the rest mesh (frame 0) for controls ``V = [hull; free]``, a frame
``X_k`` is reproduced by ``W @ V_k``. The hull is fixed, so the free controls' displacements
``U_k = V_k[free] - V_0[free]`` solve ``W_free @ U_k ~ X_k - X_0`` in the least-squares sense,
for every frame at once; an optional penalty on their periodic second difference in time
smooths the trajectory. Errors are distances per vertex as fractions of frame 0's bounding-box
diagonal.

Where the free controls stand matters more than how many there are: controls on the surface
(or the heartbeat's rings inside the wall) leave the fit several per cent off, because a
vertex is then pulled almost only by the control it sits on. Controls a little outside the
surface, on an inflated copy of it, spread each vertex over several controls and reproduce
the measured shapes within a fraction of a per cent (see ``docs/learn.md`` for the figures).

Nothing here imports Qt, VTK or pyvista.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from medideform.core import normals
from medideform.core.celestial import s_celestial_weights
from medideform.core.errors import CancelledError
from medideform.core.hull import hull_points, outside_hull_mask

#: Default target: the worst frame's mean error, as a fraction of frame 0's diagonal.
DEFAULT_TARGET_ERROR = 0.01
#: The worst vertex of the worst frame may be this many times the mean target.
MAX_ERROR_FACTOR = 4.0
#: Default smoothness weight (0 = an exact per-frame fit). 0.01 damps frame-to-frame jitter of
#: the controls and costs the bivme LV 0.1 points of ejection fraction; 0.1 costs 0.8.
DEFAULT_SMOOTH = 0.01
#: Candidate free controls sit on the surface inflated along its outward normals by this
#: fraction of the diagonal (measured on the bivme heart: 0 and inward offsets stall at a max
#: error of 6-25 %, 0.15 reaches 0.7 % mean / 3.5 % max with 24 controls).
INFLATE = 0.15
#: Free-control counts tried by ``--controls auto``, in order (nested farthest-point samples).
CONTROL_COUNTS = (8, 12, 16, 24, 32, 48, 64, 96)
#: Tikhonov weight on the control displacements, relative to the mean data weight: it only
#: matters for directions the mesh does not see (a control far from every vertex).
RIDGE = 1e-6
#: The control-count sweep fits on at most this many vertices (a fixed-seed random subsample:
#: farthest-point sampling of 4000 of 100k vertices takes a minute); the chosen controls are
#: then fitted on every vertex.
SWEEP_VERTICES = 4000
#: A candidate control is pulled toward the centroid until it is inside the hull by this
#: fraction of the diagonal (the weights need every vertex strictly inside the controls' hull,
#: and a free control outside the 8 hull points would widen that hull unpredictably).
HULL_INSET = 0.01

Progress = Callable[[int, int], bool]
WeightsFn = Callable[[NDArray[np.float64], NDArray[np.float64]], NDArray[np.float64]]


def diagonal(points: ArrayLike) -> float:
    """Length of the bounding-box diagonal of ``points`` (mesh units)."""
    p = np.asarray(points, dtype=np.float64)
    return float(np.linalg.norm(p.max(axis=0) - p.min(axis=0)))


def vertex_normals(points: ArrayLike, faces: ArrayLike) -> NDArray[np.float64]:
    """Area-weighted unit vertex normals pointing away from the surface's centroid on average.

    Parameters
    ----------
    points : (N, 3) float
    faces : (M, 3) int

    Returns
    -------
    (N, 3) float64
    """
    p = np.asarray(points, dtype=np.float64)
    n = normals.vertex_normals(p, faces, dtype=np.float64)
    # An open surface's winding says nothing about "out": inflate means away from the centroid.
    if float(np.einsum("ij,ij->", n, p - p.mean(axis=0))) < 0:
        n = -n
    return n


def farthest_point_order(points: ArrayLike, k: int) -> NDArray[np.int64]:
    """Indices of ``k`` points chosen by farthest-point sampling (deterministic).

    The first is the point farthest from the centroid; each next one is the farthest from
    those already chosen, so any prefix of the order is itself an even spread.
    """
    p = np.asarray(points, dtype=np.float64)
    k = min(int(k), len(p))
    first = int(np.argmax(np.einsum("ij,ij->i", p - p.mean(axis=0), p - p.mean(axis=0))))
    order = [first]
    dist = np.linalg.norm(p - p[first], axis=1)
    for _ in range(k - 1):
        i = int(np.argmax(dist))
        order.append(i)
        np.minimum(dist, np.linalg.norm(p - p[i], axis=1), out=dist)
    return np.asarray(order, dtype=np.int64)


def inside_hull(
    candidates: ArrayLike, hull: ArrayLike, centre: ArrayLike, inset: float = HULL_INSET
) -> NDArray[np.float64]:
    """``candidates`` pulled toward ``centre`` just enough to lie strictly inside ``hull``."""
    c = np.array(candidates, dtype=np.float64)
    h = np.asarray(hull, dtype=np.float64)
    lo, hi = h.min(axis=0), h.max(axis=0)
    pad = inset * float(np.linalg.norm(hi - lo))
    lo, hi = lo + pad, hi - pad
    centre = np.asarray(centre, dtype=np.float64)
    rel = c - centre
    # Largest s in (0, 1] with centre + s * rel inside the inset box, per candidate.
    with np.errstate(divide="ignore", invalid="ignore"):
        s_hi = np.where(rel > 0, (hi - centre) / rel, np.inf)
        s_lo = np.where(rel < 0, (lo - centre) / rel, np.inf)
    s = np.clip(np.minimum(s_hi, s_lo).min(axis=1), 0.0, 1.0)
    return centre + s[:, None] * rel


def candidate_controls(
    points: ArrayLike, faces: ArrayLike, k: int, inflate: float = INFLATE
) -> NDArray[np.float64]:
    """``k`` free controls spread over the surface inflated by ``inflate`` x diagonal.

    Parameters
    ----------
    points : (N, 3) float, the rest mesh
    faces : (M, 3) int
    k : int
    inflate : float
        Offset along the outward vertex normals, as a fraction of the diagonal.

    Returns
    -------
    (k, 3) float64, inside the 8 hull points' box. The first ``j`` rows of ``k`` are the
    candidates for ``j`` (nested), so a sweep over counts adds controls without moving others.
    """
    p = np.asarray(points, dtype=np.float64)
    shell = p + inflate * diagonal(p) * vertex_normals(p, faces)
    chosen = shell[farthest_point_order(shell, k)]
    return inside_hull(chosen, hull_points(p), p.mean(axis=0))


@dataclass
class Fit:
    """A fitted trajectory and how well it reproduces the series.

    Attributes
    ----------
    controls : (n, 3) rest controls (hull first)
    is_hull : (n,) bool
    trajectory : (F, n, 3) control positions per frame (hull rows fixed)
    mean_error, max_error : (F,) per-frame mean and max vertex error / diagonal
    diagonal : float, frame 0's bounding-box diagonal (mesh units)
    smooth : float, the smoothness weight used
    solve_seconds : float, time of the least-squares solve for all frames (weights excluded)
    weights_seconds : float, time of frame 0's weights for the final controls
    sweep_seconds : float, time of choosing the controls (``auto_fit``; candidates and sweep)
    sweep : list of dict, free-control count and errors of each count tried
    """

    controls: NDArray[np.float64]
    is_hull: NDArray[np.bool_]
    trajectory: NDArray[np.float64]
    mean_error: NDArray[np.float64]
    max_error: NDArray[np.float64]
    diagonal: float
    smooth: float
    solve_seconds: float = 0.0
    weights_seconds: float = 0.0
    sweep_seconds: float = 0.0
    sweep: list[dict] = field(default_factory=list)
    weights: NDArray[np.float64] | None = field(default=None, repr=False)

    def replay(self) -> NDArray[np.float64]:
        """(F, N, 3) the frames the fitted trajectory reproduces, ``W @ V_k``."""
        if self.weights is None:
            raise ValueError("this fit keeps no weights")
        return np.einsum("in,fnc->fic", self.weights, self.trajectory, optimize=True)

    @property
    def n_free(self) -> int:
        return int((~self.is_hull).sum())

    def worst(self) -> tuple[float, float]:
        """(worst frame's mean error, worst vertex error over all frames), fractions."""
        return float(self.mean_error.max()), float(self.max_error.max())


def solve_displacements(
    w_free: ArrayLike, disp: ArrayLike, smooth: float = DEFAULT_SMOOTH, ridge: float = RIDGE
) -> NDArray[np.float64]:
    """Free-control displacements of every frame, by (regularized) least squares.

    Minimizes ``sum_k |W_f U_k - D_k|^2 + s (ridge |U|^2 + smooth |second difference of U in
    k, periodic|^2)`` over frames 1..F-1, with ``U_0 = 0`` (frame 0 is the rest mesh, so the
    motion starts exactly at rest) and ``s`` the mean diagonal entry of ``W_f^T W_f`` (so
    ``smooth`` is dimensionless). The normal equations are a Sylvester equation
    ``G U + s U T = W_f^T D``, diagonal in the eigenvectors of the Gram matrix ``G`` and of the
    temporal operator ``T`` (both small and symmetric).

    Parameters
    ----------
    w_free : (N, m) the weights' free columns
    disp : (F, N, 3) measured displacements from frame 0
    smooth, ridge : float >= 0

    Returns
    -------
    (F, m, 3) float64, row 0 zero
    """
    wf = np.asarray(w_free, dtype=np.float64)
    d = np.asarray(disp, dtype=np.float64)
    n_frames = d.shape[0]
    gram = wf.T @ wf
    scale = float(np.trace(gram)) / max(gram.shape[0], 1) or 1.0
    evals, evecs = np.linalg.eigh(gram)
    # Periodic second difference over the cycle; frame 0 is pinned, so drop its row/column
    # of D^T D (its terms with U_0 = 0 vanish).
    diff = np.zeros((n_frames, n_frames))
    for k in range(n_frames):
        diff[k, (k - 1) % n_frames] += 1.0
        diff[k, k] -= 2.0
        diff[k, (k + 1) % n_frames] += 1.0
    temporal = (diff.T @ diff)[1:, 1:]
    tvals, tvecs = np.linalg.eigh(temporal)
    # (m, F-1, 3): the right-hand side in both eigenbases.
    rhs = np.einsum("im,fic->mfc", wf @ evecs, d[1:], optimize=True)
    rhs = np.einsum("mfc,fj->mjc", rhs, tvecs, optimize=True)
    sol = rhs / (evals[:, None] + scale * (ridge + smooth * tvals[None, :]))[:, :, None]
    sol = np.einsum("mjc,fj->mfc", sol, tvecs, optimize=True)
    out = np.zeros((n_frames, wf.shape[1], 3))
    out[1:] = np.einsum("jm,mfc->fjc", evecs, sol, optimize=True)
    return out


def frame_errors(
    replay: ArrayLike, frames: ArrayLike, diag: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Per-frame mean and max vertex distance between ``replay`` and ``frames``, over ``diag``."""
    e = np.linalg.norm(np.asarray(replay) - np.asarray(frames), axis=2) / diag
    return e.mean(axis=1), e.max(axis=1)


def fit_controls(
    frames: ArrayLike,
    controls: ArrayLike,
    is_hull: ArrayLike,
    *,
    smooth: float = DEFAULT_SMOOTH,
    weights: ArrayLike | None = None,
    weights_fn: WeightsFn | None = None,
) -> Fit:
    """Fit the free controls' trajectory to ``frames`` (frame 0 is the rest mesh).

    Parameters
    ----------
    frames : (F, N, 3) float, vertex order kept over time
    controls : (n, 3) rest controls; ``is_hull`` marks the fixed ones
    is_hull : (n,) bool
    smooth : float, smoothness weight (see :func:`solve_displacements`)
    weights : (N, n), optional, precomputed weights of frame 0 for ``controls``
    weights_fn : callable(points, controls) -> (N, n), optional (default S-Celestial)

    Returns
    -------
    Fit
    """
    x = np.asarray(frames, dtype=np.float64)
    v = np.asarray(controls, dtype=np.float64)
    hull = np.asarray(is_hull, dtype=bool)
    t0 = time.perf_counter()
    if weights is None:
        weights = (weights_fn or s_celestial_weights)(x[0], v)
    w = np.asarray(weights, dtype=np.float64)
    t1 = time.perf_counter()
    free = ~hull
    u = solve_displacements(w[:, free], x - x[0], smooth=smooth)
    traj = np.repeat(v[None], len(x), axis=0)
    traj[:, free] += u
    t2 = time.perf_counter()
    replay = np.einsum("in,fnc->fic", w, traj, optimize=True)
    diag = diagonal(x[0])
    mean, mx = frame_errors(replay, x, diag)
    return Fit(
        controls=v.copy(),
        is_hull=hull.copy(),
        trajectory=traj,
        mean_error=mean,
        max_error=mx,
        diagonal=diag,
        smooth=float(smooth),
        solve_seconds=t2 - t1,
        weights_seconds=t1 - t0,
        weights=w,
    )


def with_hull(points: ArrayLike, free: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """The 8 hull points of ``points`` followed by ``free``; and the hull mask."""
    f = np.asarray(free, dtype=np.float64).reshape(-1, 3)
    hull = hull_points(points)
    return np.vstack([hull, f]), np.r_[np.ones(8, dtype=bool), np.zeros(len(f), dtype=bool)]


def meets(mean: float, mx: float, target: float) -> bool:
    """True when a worst-frame mean error ``mean`` and max ``mx`` reach ``target``."""
    return mean <= target and mx <= MAX_ERROR_FACTOR * target


def auto_fit(
    frames: ArrayLike,
    faces: ArrayLike,
    *,
    target: float = DEFAULT_TARGET_ERROR,
    smooth: float = DEFAULT_SMOOTH,
    counts: Sequence[int] = CONTROL_COUNTS,
    inflate: float = INFLATE,
    progress: Progress | None = None,
    weights_fn: WeightsFn | None = None,
) -> Fit:
    """Choose the number of free controls (on the inflated surface) that reaches ``target``.

    Tries ``counts`` in order on a subsample of at most ``SWEEP_VERTICES`` vertices, stops at
    the first count whose worst-frame mean error is at most ``target`` and whose max error is
    at most ``MAX_ERROR_FACTOR * target``, and fits that count on every vertex. When none
    reaches it, the count with the smallest worst-frame mean error is used. ``Fit.sweep``
    lists every count tried with its errors (on every vertex for the chosen one).

    Raises
    ------
    CancelledError
        ``progress`` returned False.
    """
    x = np.asarray(frames, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    rest = x[0]
    cands = candidate_controls(rest, f, max(counts), inflate)
    t0 = time.perf_counter()
    sub = (
        np.sort(np.random.default_rng(0).choice(len(rest), SWEEP_VERTICES, replace=False))
        if len(rest) > SWEEP_VERTICES
        else np.arange(len(rest))
    )
    diag = diagonal(rest)
    sweep: list[dict] = []
    best = None
    total = len(counts) + 1
    for i, k in enumerate(counts):
        v, hull = with_hull(rest, cands[:k])
        fit = fit_controls(x[:, sub], v, hull, smooth=smooth, weights_fn=weights_fn)
        # The subsample's diagonal can be shorter than frame 0's: express in the full one.
        mean, mx = (e * fit.diagonal / diag for e in fit.worst())
        sweep.append({"free_controls": int(k), "mean_error": mean, "max_error": mx})
        if best is None or mean < best[1]:
            best = (k, mean)
        if progress is not None and progress(i + 1, total) is False:
            raise CancelledError("cancelled")
        if meets(mean, mx, target):
            best = (k, mean)
            break
    k = best[0]
    sweep_s = time.perf_counter() - t0
    v, hull = with_hull(rest, cands[:k])
    fit = fit_controls(x, v, hull, smooth=smooth, weights_fn=weights_fn)
    for row in sweep:
        if row["free_controls"] == k:
            row["mean_error"], row["max_error"] = fit.worst()
    fit.sweep = sweep
    fit.sweep_seconds = sweep_s
    if progress is not None:
        progress(total, total)
    return fit


def check_controls_inside(rest: ArrayLike, controls: ArrayLike) -> int:
    """Number of rest vertices not strictly inside the controls' convex hull."""
    return int(outside_hull_mask(rest, controls).sum())
