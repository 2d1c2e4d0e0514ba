"""Transfer of a learned motion to another organ of the same kind, through landmark pairs.

A map ``y = A x + b`` (a similarity: rotation, uniform scale, translation; or a general
affine) is fitted to landmark pairs from the source (the series' frame 0) to the target mesh.
The source's free controls are mapped by it, the target gets its own 8 hull points, and each
control's displacement over the cycle is mapped by the linear part ``A``: the target's
controls move as the patient's did, turned, scaled and (affine) sheared into its frame.

Landmarks come from ``.mrk.json`` files (paired by label when both files use the same labels,
otherwise by order), or automatically from the shape as the heartbeat motion finds them: the
long axis (principal axis, narrower end = apex), apex and base on it, the centroid, and one
point along each of the two other principal axes. Nothing here imports Qt or VTK.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from medideform.core.hull import hull_points
from medideform.core.motion import principal_frame
from medideform.learn.fit import inside_hull

#: Map kinds: a similarity needs 3 non-collinear pairs, an affine 4 non-coplanar.
MAPS = ("similarity", "affine")
#: Names of the automatic landmarks, in order.
AUTO_LANDMARKS = ("apex", "base", "centroid", "lateral", "anterior")
#: Singular-value ratio below which landmarks count as collinear/coplanar.
DEGENERATE_RATIO = 1e-6
#: Transfer methods: refit the target's own controls to the mapped deformation field
#: (default), or map the source's controls themselves.
METHODS = ("refit", "controls")


def auto_landmarks(points: ArrayLike) -> dict[str, list[float]]:
    """Apex, base, centroid and two lateral points of an organ shape (mesh units).

    The long axis is the principal axis, pointing from base to apex toward the end whose
    cross-sections are narrower (the heartbeat's rule). Apex and base are the axis' ends over
    the shape; ``lateral`` and ``anterior`` lie one standard deviation along the second and
    third principal axes, each signed so the shape's third moment along it is positive (a
    property of the shape, not of its orientation in the scanner).
    """
    p = np.asarray(points, dtype=np.float64)
    centre, axes, spread = principal_frame(p)
    rel = p - centre
    a = axes[0]
    s = rel @ a
    r = np.linalg.norm(rel - np.outer(s, a), axis=1)
    middle = 0.5 * (s.min() + s.max())
    low, high = r[s < middle], r[s > middle]
    if len(low) and len(high) and np.mean(low) < np.mean(high):
        a, s = -a, -s
    out = {"apex": centre + a * s.max(), "base": centre + a * s.min(), "centroid": centre}
    for name, k in (("lateral", 1), ("anterior", 2)):
        e = axes[k]
        if float(np.mean((rel @ e) ** 3)) < 0:
            e = -e
        out[name] = centre + e * max(float(spread[k]), 1e-9)
    return {k: np.asarray(v, dtype=float).tolist() for k, v in out.items()}


def landmark_arrays(auto_source: dict, auto_target: dict) -> tuple[NDArray, NDArray]:
    """(k, 3) source and target arrays of the automatic landmarks, in the same order."""
    src = np.array([auto_source[k] for k in AUTO_LANDMARKS], dtype=np.float64)
    dst = np.array([auto_target[k] for k in AUTO_LANDMARKS], dtype=np.float64)
    return src, dst


def pair_markups(
    src_labels: list[str], src: ArrayLike, dst_labels: list[str], dst: ArrayLike
) -> tuple[NDArray, NDArray]:
    """Landmark pairs: by label when both sets use the same labels, else by order."""
    s = np.asarray(src, dtype=np.float64)
    d = np.asarray(dst, dtype=np.float64)
    if sorted(src_labels) == sorted(dst_labels) and len(set(src_labels)) == len(src_labels):
        order = [dst_labels.index(label) for label in src_labels]
        return s, d[order]
    if len(s) != len(d):
        raise ValueError(
            f"the source has {len(s)} landmarks and the target {len(d)}, with "
            "different labels: give the same number, in the same order"
        )
    return s, d


@dataclass(frozen=True)
class Map:
    """``y = linear @ x + offset``; ``rms`` is the landmark residual (mesh units)."""

    linear: NDArray[np.float64]
    offset: NDArray[np.float64]
    kind: str
    rms: float

    def __call__(self, x: ArrayLike) -> NDArray[np.float64]:
        return np.asarray(x, dtype=np.float64) @ self.linear.T + self.offset

    def inverse(self, y: ArrayLike) -> NDArray[np.float64]:
        """Source coordinates of target points ``y``."""
        return np.linalg.solve(self.linear, (np.asarray(y, dtype=np.float64) - self.offset).T).T

    @property
    def scale(self) -> float:
        """Cube root of the volume ratio the map applies."""
        return float(abs(np.linalg.det(self.linear)) ** (1.0 / 3.0))


def fit_map(src: ArrayLike, dst: ArrayLike, kind: str = "similarity") -> Map:
    """Least-squares similarity (Umeyama) or affine map taking ``src`` to ``dst``.

    Raises
    ------
    ValueError
        Unknown kind, too few or degenerate landmarks (one line).
    """
    if kind not in MAPS:
        raise ValueError(f"map {kind!r}: allowed: {', '.join(MAPS)}")
    s = np.asarray(src, dtype=np.float64).reshape(-1, 3)
    d = np.asarray(dst, dtype=np.float64).reshape(-1, 3)
    need = 3 if kind == "similarity" else 4
    if len(s) < need or len(s) != len(d):
        raise ValueError(
            f"a {kind} map needs at least {need} landmark pairs, got {min(len(s), len(d))}"
        )
    cs, cd = s.mean(axis=0), d.mean(axis=0)
    xs, xd = s - cs, d - cd
    sv = np.linalg.svd(xs, compute_uv=False)
    rank_needed = 2 if kind == "similarity" else 3
    if sv[0] == 0 or sv[rank_needed - 1] < DEGENERATE_RATIO * sv[0]:
        shape = "collinear" if kind == "similarity" else "coplanar"
        raise ValueError(f"the source landmarks are {shape}: a {kind} map needs them spread out")
    if kind == "similarity":
        u, sig, vt = np.linalg.svd(xd.T @ xs / len(s))
        fix = np.eye(3)
        if np.linalg.det(u) * np.linalg.det(vt) < 0:
            fix[2, 2] = -1.0  # a reflection would turn the heart inside out: keep a rotation
        rot = u @ fix @ vt
        scale = float(np.trace(np.diag(sig) @ fix) / (np.einsum("ij,ij->", xs, xs) / len(s)))
        linear = scale * rot
    else:
        sol, *_ = np.linalg.lstsq(np.c_[xs, np.ones(len(xs))], xd, rcond=None)
        linear = sol[:3].T
    offset = cd - linear @ cs
    res = s @ linear.T + offset - d
    return Map(
        linear=linear,
        offset=offset,
        kind=kind,
        rms=float(np.sqrt(np.mean(np.einsum("ij,ij->i", res, res)))),
    )


def transfer_trajectory(
    controls: ArrayLike,
    is_hull: ArrayLike,
    trajectory: ArrayLike,
    target_points: ArrayLike,
    mapping: Map,
) -> tuple[NDArray[np.float64], NDArray[np.bool_], NDArray[np.float64]]:
    """The target's rest controls, hull flags and trajectory for a source trajectory.

    Parameters
    ----------
    controls : (n, 3) source rest controls; ``is_hull`` (n,) marks the hull
    trajectory : (F, n, 3) source control positions per frame
    target_points : (M, 3) target mesh vertices at rest
    mapping : Map from source to target coordinates

    Returns
    -------
    controls : (8 + k, 3) the target's 8 hull points then the k mapped free controls
    is_hull : (8 + k,) bool
    trajectory : (F, 8 + k, 3), hull rows fixed, free rows displaced by ``A @ displacement``
    """
    v = np.asarray(controls, dtype=np.float64)
    hull = np.asarray(is_hull, dtype=bool)
    traj = np.asarray(trajectory, dtype=np.float64)
    tp = np.asarray(target_points, dtype=np.float64)
    free = ~hull
    thull = hull_points(tp)
    tfree = inside_hull(mapping(v[free]), thull, tp.mean(axis=0))
    disp = (traj[:, free] - v[free][None]) @ mapping.linear.T
    rest = np.vstack([thull, tfree])
    flags = np.r_[np.ones(8, dtype=bool), np.zeros(int(free.sum()), dtype=bool)]
    out = np.repeat(rest[None], len(traj), axis=0)
    out[:, 8:] += disp
    return rest, flags, out


def resampled_frames(
    controls: ArrayLike,
    is_hull: ArrayLike,
    trajectory: ArrayLike,
    target_points: ArrayLike,
    mapping: Map,
) -> NDArray[np.float64]:
    """The target's frames under the source's deformation field, mapped by ``mapping``.

    Each target vertex is taken back into the source (``mapping.inverse``; pulled inside the
    source's hull box if it falls outside), moved there by the learned source motion
    (``W_src(x) @ V_src(t)``: the fitted, smooth field, defined everywhere inside the hull),
    and its displacement is mapped by the linear part: ``y(t) = y + A (x(t) - x)``.

    Returns
    -------
    (F, M, 3) float64, frame 0 the target at rest
    """
    from medideform.core.celestial import s_celestial_weights

    v = np.asarray(controls, dtype=np.float64)
    hull = np.asarray(is_hull, dtype=bool)
    traj = np.asarray(trajectory, dtype=np.float64)
    tp = np.asarray(target_points, dtype=np.float64)
    x = inside_hull(
        mapping.inverse(tp), v[hull], v[~hull].mean(axis=0) if (~hull).any() else v.mean(axis=0)
    )
    w = s_celestial_weights(x, v)
    disp = np.einsum("in,fnc->fic", w, traj - v[None], optimize=True)
    return tp[None] + disp @ mapping.linear.T
