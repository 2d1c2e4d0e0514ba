"""Morph targets from the control displacements: exact for a low-rank motion, weights in [0, 1],
the fewest targets for a tolerance, the axes change a proper rotation."""

from __future__ import annotations

import numpy as np
import pytest

from medideform.core.morph import fit_morph_targets, vertex_normals


def motion(rank: int, frames: int = 30, n: int = 12, verts: int = 200, seed: int = 1):
    """Random convex weights and a motion spanning exactly ``rank`` control modes."""
    rng = np.random.default_rng(seed)
    w = rng.random((verts, n))
    w /= w.sum(axis=1, keepdims=True)
    rest = rng.normal(size=(n, 3)) * 50
    modes = rng.normal(size=(rank, n, 3))
    t = np.linspace(0, 2 * np.pi, frames, endpoint=False)
    coef = np.stack([np.sin((k + 1) * t + k) for k in range(rank)], axis=1)  # two-signed
    frames_ = rest[None] + np.einsum("fk,kic->fic", coef, modes)
    return w, rest, frames_


def rebuild(w, rest, fit):
    return (w @ rest)[None] + np.einsum("fk,ij,kjc->fic", fit.coefficients, w, fit.basis)


@pytest.mark.parametrize("rank", [1, 2, 3])
def test_a_rank_r_motion_is_exact_with_r_modes(rank):
    w, rest, frames = motion(rank)
    fit = fit_morph_targets(w, rest, frames, tolerance=1e-9)
    assert fit.modes == rank
    # The weights change sign, so one constant offset target keeps them in [0, 1].
    assert fit.offset and fit.rank == rank + 1
    assert fit.coefficients.min() >= 0 and fit.coefficients.max() <= 1 + 1e-12
    np.testing.assert_allclose(fit.coefficients[:, -1], 1.0)
    truth = np.einsum("ij,fjc->fic", w, frames)
    assert np.abs(rebuild(w, rest, fit) - truth).max() < 1e-9
    assert fit.error < 1e-9 and fit.errors[rank - 1] > 1e-3


def test_fewer_modes_when_the_tolerance_allows_and_errors_fall():
    w, rest, frames = motion(4)
    errs = fit_morph_targets(w, rest, frames, tolerance=0.0, forced=4).errors
    assert np.all(np.diff(errs) <= 1e-12)  # more modes never fit worse
    loose = fit_morph_targets(w, rest, frames, tolerance=errs[2] * 1.0001)
    assert loose.modes == 2
    truth = np.einsum("ij,fjc->fic", w, frames)
    got = np.linalg.norm(rebuild(w, rest, loose) - truth, axis=2).max()
    assert got == pytest.approx(loose.error, rel=1e-9)


def test_one_signed_motion_needs_no_offset():
    w, rest, _ = motion(1)
    mode = np.random.default_rng(3).normal(size=rest.shape)
    t = np.linspace(0, 1, 20, endpoint=False)
    frames = rest[None] + np.sin(np.pi * t)[:, None, None] ** 2 * mode  # 0 at rest, >= 0
    fit = fit_morph_targets(w, rest, frames, tolerance=1e-9)
    assert fit.modes == 1 and not fit.offset and fit.rank == 1
    assert fit.coefficients.min() >= 0


def test_forcing_one_target_on_a_two_signed_mode_is_refused():
    w, rest, frames = motion(2)
    with pytest.raises(ValueError, match="2 targets at least"):
        fit_morph_targets(w, rest, frames, tolerance=0.0, forced=1)
    fit = fit_morph_targets(w, rest, frames, tolerance=0.0, forced=2)
    assert fit.rank == 2 and fit.modes == 1 and fit.offset


def test_static_motion_has_no_targets():
    w, rest, _ = motion(1)
    fit = fit_morph_targets(w, rest, np.repeat(rest[None], 5, axis=0), tolerance=1e-9)
    assert fit.rank == 0 and fit.error == 0


def test_vertex_normals_unit_and_outward():
    import pyvista as pv

    s = pv.Sphere(radius=3.0, center=(1, 2, 3)).triangulate().clean()
    faces = np.asarray(s.faces).reshape(-1, 4)[:, 1:]
    n = vertex_normals(s.points, faces)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0)
    radial = (np.asarray(s.points) - (1, 2, 3)) / 3.0
    assert np.einsum("ij,ij->i", n, radial).min() > 0.95
    # A vertex on no triangle still gets a unit normal (glTF requires unit normals).
    lone = vertex_normals(np.vstack([s.points, [[9, 9, 9]]]), faces)
    assert np.linalg.norm(lone[-1]) == pytest.approx(1.0)


def test_lps_to_gltf_is_a_proper_rotation_to_metres():
    from medideform.io.gltf import LPS_TO_GLTF, lps_mm_to_gltf

    assert np.linalg.det(LPS_TO_GLTF) == pytest.approx(1.0)
    np.testing.assert_allclose(LPS_TO_GLTF @ LPS_TO_GLTF.T, np.eye(3))
    # left (+x) -> +X, superior (+z) -> +Y, anterior (-y) -> +Z; millimetres -> metres.
    np.testing.assert_allclose(
        lps_mm_to_gltf([[1000, 0, 0], [0, 0, 1000], [0, -1000, 0]]), np.eye(3)
    )
