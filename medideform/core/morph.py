"""Morph targets of a cage-free animation: a low-rank basis of the control displacements.

The deformation is linear in the controls, ``X(t) = W @ V(t)``, so with ``D(t) = V(t) - V_rest``
every frame is ``X_rest + W @ D(t)``. A rank-r basis ``B_1..B_r`` of the displacements (each
``(n, 3)``) with per-frame coefficients ``c(t)`` gives morph targets ``W @ B_k``; the animation
is exact when the motion spans r dimensions. The basis is the SVD of the displacements measured
in *vertex* space (through a QR of ``W``), so it is the best rank-r fit of the vertices in the
least-squares sense; the reported error is the worst vertex distance over all frames.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from medideform.core import normals

#: Coefficients above -this x their largest magnitude count as non-negative (rounding).
SIGN_EPS = 1e-9


@dataclass(frozen=True)
class MorphFit:
    """Morph targets of an animation: ``modes`` SVD modes, plus one offset target when a mode's
    weight changes sign.

    Every weight lies in [0, 1] (Blender 3.x's importer clamps a shape key to the range of the
    first key's weight, and other viewers clamp to [0, 1]): a mode whose coefficient ranges over
    [lo, hi] becomes the target ``(hi - lo) B`` with weight ``(c - lo) / (hi - lo)``, and the
    constant ``sum lo_k B_k`` is one more target (``offset``) held at weight 1. The frames are
    the same; the mesh at weights 0 is still the rest pose.

    Attributes
    ----------
    basis : (R, n, 3) float64
        Control displacements of the targets; target k moves the vertices by ``W @ basis[k]``.
    coefficients : (F, R) float64
        Weight of each target at each frame, in [0, 1].
    errors : (modes + 1,) float64
        ``errors[m]`` is the worst vertex error over the frames with m modes, in mesh units.
    modes : int
        SVD modes used (``R - 1`` when ``offset``, else ``R``).
    offset : bool
        The last target is the constant offset.
    """

    basis: NDArray[np.float64]
    coefficients: NDArray[np.float64]
    errors: NDArray[np.float64]
    modes: int
    offset: bool

    @property
    def rank(self) -> int:
        """Number of morph targets."""
        return int(self.basis.shape[0])

    @property
    def error(self) -> float:
        """Worst vertex error (mesh units) of this fit."""
        return float(self.errors[self.modes])


def _nonnegative(
    basis: NDArray[np.float64], coef: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64], bool]:
    """Re-parameterize ``sum_k coef[:, k] basis[k]`` with weights in [0, 1] (see MorphFit)."""
    m = coef.shape[1]
    if m == 0:
        return basis[:0], coef[:, :0], False
    mag = np.abs(coef).max(axis=0)
    mag[mag == 0] = 1.0
    # Flip each mode so its larger excursion is positive: the offset stays small.
    flip = np.where(-coef.min(axis=0) > coef.max(axis=0), -1.0, 1.0)
    c, b = coef * flip, basis * flip[:, None, None]
    c = np.where(c > -SIGN_EPS * mag, np.maximum(c, 0.0), c)
    lo = np.minimum(c.min(axis=0), 0.0)
    hi = c.max(axis=0)
    span = hi - lo
    span[span == 0] = 1.0
    w = (c - lo) / span
    targets = b * span[:, None, None]
    if not (lo < 0).any():
        return targets, w, False
    offset = np.einsum("k,kic->ic", lo, b)
    return (
        np.concatenate([targets, offset[None]]),
        np.concatenate([w, np.ones((len(w), 1))], axis=1),
        True,
    )


def _svd(
    weights: NDArray[np.float64], disp: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """SVD of the displacements in vertex space: ``(U, S, B)`` with ``B`` in control space."""
    F, n, _ = disp.shape
    # |W @ D|_F = |R @ D|_F for W = Q R, so the SVD of R @ D_f is the SVD of the vertex motion,
    # at the cost of an (n x n) problem instead of an (N x F) one.
    r_mat = np.linalg.qr(weights, mode="r")
    g = np.einsum("ij,fjc->fic", r_mat, disp).reshape(F, -1)
    u, s, _ = np.linalg.svd(g, full_matrices=False)
    keep = s > s[0] * 1e-12 if s.size and s[0] > 0 else np.zeros(s.shape, dtype=bool)
    u, s = u[:, keep], s[keep]
    # Vt_k = (1/s_k) sum_f U_fk (R D_f) and R is linear, so the control-space basis is the same
    # combination of the D_f: no inverse of R (which can be singular) is needed.
    basis = np.einsum("fk,fic->kic", u, disp) / s[:, None, None]
    return u, s, basis


def _worst_errors(
    weights: NDArray[np.float64],
    disp: NDArray[np.float64],
    basis: NDArray[np.float64],
    coef: NDArray[np.float64],
    *,
    r_max: int,
    stop_below: float | None,
) -> NDArray[np.float64]:
    """``out[r]``: worst vertex distance over frames of the rank-r reconstruction, for r from 0
    up to ``r_max`` or to the first r whose error is at most ``stop_below``."""
    F, n, _ = disp.shape
    resid = disp.copy()
    out: list[float] = []
    for r in range(r_max + 1):
        if r > 0:
            resid -= coef[:, r - 1, None, None] * basis[r - 1]
        # (N, n) @ (n, 3F): every vertex of every frame at once.
        v = (weights @ resid.transpose(1, 2, 0).reshape(n, 3 * F)).reshape(-1, 3, F)
        out.append(float(np.sqrt(np.einsum("icf,icf->if", v, v).max(initial=0.0))))
        if stop_below is not None and out[-1] <= stop_below:
            break
    return np.array(out)


def fit_morph_targets(
    weights: ArrayLike,
    rest_controls: ArrayLike,
    frame_controls: ArrayLike,
    *,
    tolerance: float,
    forced: int | None = None,
) -> MorphFit:
    """The fewest morph targets keeping every vertex of every frame within ``tolerance``.

    Parameters
    ----------
    weights : (N, n) float
        The deformation weights ``W``.
    rest_controls : (n, 3) float
        Controls of the rest pose (``W @ rest_controls`` is the rest mesh).
    frame_controls : (F, n, 3) float
        Controls of every frame.
    tolerance : float
        Largest vertex error accepted, in mesh units.
    forced : int, optional
        Use at most this many targets (and as many modes as fit in them) whatever the error.

    Returns
    -------
    MorphFit
        The smallest fit within ``tolerance`` (the caller refuses one with more targets than
        viewers blend, saying how many would be needed), or the forced one.

    Raises
    ------
    ValueError
        ``forced`` is 1 and the first mode's weight changes sign (it needs the offset too).
    """
    w = np.asarray(weights, dtype=np.float64)
    disp = (
        np.asarray(frame_controls, dtype=np.float64)
        - np.asarray(rest_controls, dtype=np.float64)[None]
    )
    u, s, basis = _svd(w, disp)
    coef = u * s
    full = basis.shape[0]
    if forced is None:
        errors = _worst_errors(w, disp, basis, coef, r_max=full, stop_below=tolerance)
        modes = len(errors) - 1
    else:
        modes = min(int(forced), full)
        errors = _worst_errors(w, disp, basis, coef, r_max=modes, stop_below=None)
    targets, weights01, offset = _nonnegative(basis[:modes], coef[:, :modes])
    if forced is not None and len(targets) > forced:
        if modes <= 1:
            raise ValueError(
                "the weight of this motion's first mode changes sign, so it needs "
                "an offset target beside it: 2 targets at least"
            )
        modes -= 1
        targets, weights01, offset = _nonnegative(basis[:modes], coef[:, :modes])
    return MorphFit(
        basis=targets,
        coefficients=weights01,
        errors=errors[: modes + 1],
        modes=modes,
        offset=offset,
    )


def vertex_normals(points: ArrayLike, faces: ArrayLike) -> NDArray[np.float64]:
    """(N, 3) unit area-weighted vertex normals; a vertex on no (or only degenerate) triangle
    gets +z, so every normal is unit length as glTF requires.

    Parameters
    ----------
    points : (N, 3) float
    faces : (M, 3) int
    """
    n = normals.vertex_normals(points, faces, dtype=np.float64)
    n[~np.any(n != 0, axis=1)] = (0.0, 0.0, 1.0)
    return n
