"""The compiled vertex normals (float32 sums, faces reordered once) against VTK's area-weighted
point normals and a float64 numpy reference, on real meshes far from the origin; and the
series writer's one-pass frame kernel against numpy."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import pyvista as pv
from vtkmodules.util.numpy_support import vtk_to_numpy
from vtkmodules.vtkFiltersCore import vtkTriangleMeshPointNormals

from medideform.core._mesh_kernels import faces_by_lowest_vertex_kernel, frame_arrays_kernel
from medideform.core.normals import NormalsMaker, vertex_normals

MESHES = Path(__file__).resolve().parents[1] / "data" / "meshes"
#: Scanner coordinates (mm) put the organ far from the origin, where float32 would lose digits.
OFFSET = np.array([400.0, -250.0, 900.0])


def _surface(name: str):
    m = pv.read(str(MESHES / name))
    m = m.extract_surface(algorithm="dataset_surface").triangulate().clean()
    pts = np.asarray(m.points, dtype=np.float64) + OFFSET
    return pts, m.faces.reshape(-1, 4)[:, 1:].astype(np.int64)


def _float64_normals(p, faces):
    a, b, c = (p[faces[:, k]] for k in range(3))
    fn = np.cross(b - a, c - a)
    acc = np.zeros_like(p)
    for k in range(3):
        np.add.at(acc, faces[:, k], fn)
    length = np.linalg.norm(acc, axis=1, keepdims=True)
    return acc / np.where(length == 0.0, 1.0, length)


def _vtk_normals(p, faces):
    poly = pv.PolyData(p, np.hstack([np.full((len(faces), 1), 3), faces]).ravel())
    f = vtkTriangleMeshPointNormals()  # VTK's area-weighted point normals of a triangle mesh
    f.SetInputData(poly)
    f.Update()
    return vtk_to_numpy(f.GetOutput().GetPointData().GetNormals()).astype(np.float64)


@pytest.mark.parametrize("name", ["liver_sofa.vtk", "left_atrium_ls-prior.ply"])
def test_normals_match_vtk_and_float64_to_float32_precision(name):
    pts, faces = _surface(name)
    rng = np.random.default_rng(3)
    maker = NormalsMaker(faces, len(pts))
    out = np.empty((len(pts), 3), dtype=np.float32)
    for k in range(3):
        p = pts + rng.normal(scale=0.05 * k, size=pts.shape)
        got = maker(p, out=out).astype(np.float64)
        assert got.dtype == np.float64 and out.dtype == np.float32
        ref = _float64_normals(p, faces)
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-6)
        # Both agree with each other and with us to float32's rounding (about 1.2e-7 here).
        np.testing.assert_allclose(got, _vtk_normals(p, faces), rtol=0, atol=1e-6)
        np.testing.assert_allclose(np.linalg.norm(got, axis=1), 1.0, atol=1e-6)
        # The one-off function gives the same numbers as the reusable maker.
        np.testing.assert_array_equal(vertex_normals(p, faces), out)


def test_unused_and_degenerate_vertices_get_a_zero_normal():
    p = np.array(
        [[0, 0, 0], [1, 0, 0], [0, 1, 0], [5, 5, 5], [2, 2, 2], [3, 3, 3], [4, 4, 4]], float
    )
    # Vertex 3 is on no face; 4, 5 and 6 only on a face of zero area (collinear).
    faces = np.array([[0, 1, 2], [4, 5, 6]])
    n = vertex_normals(p, faces)
    np.testing.assert_array_equal(n[:3], [[0, 0, 1]] * 3)
    np.testing.assert_array_equal(n[3:], np.zeros((4, 3)))


@pytest.mark.parametrize(
    "faces",
    [np.array([[0, 1, -1]]), np.array([[0, 1, 3]]), np.array([[0.0, 1.0, 2.0]]), np.arange(3)],
)
def test_face_indices_outside_the_vertices_are_refused(faces):
    # The kernel indexes without bounds checks, so the maker must refuse these up front.
    with pytest.raises(ValueError):
        NormalsMaker(faces, 3)


def test_faces_reordered_by_lowest_vertex_keep_every_face_as_it_is():
    _, faces = _surface("liver_sofa.vtk")
    rng = np.random.default_rng(1)
    faces = faces[rng.permutation(len(faces))]
    out = faces_by_lowest_vertex_kernel(faces, int(faces.max()) + 1)
    assert out.dtype == np.uint32 and out.shape == faces.shape
    low = out.min(axis=1)
    assert (np.diff(low.astype(np.int64)) >= 0).all()
    # The same rows, each with its vertex order (so its orientation) untouched; stable.
    order = np.argsort(faces.min(axis=1), kind="stable")
    np.testing.assert_array_equal(out, faces[order])


def test_frame_arrays_kernel_matches_numpy_and_finds_non_finite_points():
    rng = np.random.default_rng(5)
    p = rng.normal(size=(1000, 3)) * 100.0 + OFFSET
    rest = rng.normal(size=(1000, 3))
    none = np.empty((0, 3))
    disp, copy = np.empty_like(p), np.empty_like(p)
    assert frame_arrays_kernel(p, rest, disp, copy)
    np.testing.assert_array_equal(disp, p - rest)
    np.testing.assert_array_equal(copy, p)
    disp2, copy2 = np.empty_like(p), np.empty_like(p)
    assert frame_arrays_kernel(p, rest, disp2, none)
    np.testing.assert_array_equal(disp2, p - rest)
    assert frame_arrays_kernel(p, none, none, copy2)
    np.testing.assert_array_equal(copy2, p)
    assert frame_arrays_kernel(p, none, none, none)
    for bad in (np.nan, np.inf, -np.inf):
        q = p.copy()
        q[417, 2] = bad
        assert not frame_arrays_kernel(q, rest, disp, copy)
        assert not frame_arrays_kernel(q, rest, disp, none)
        assert not frame_arrays_kernel(q, none, none, copy)
        assert not frame_arrays_kernel(q, none, none, none)
