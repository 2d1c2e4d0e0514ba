"""medideform.core.topology against VTK's own edge and connectivity filters on real meshes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import pyvista as pv
from vtkmodules.util.numpy_support import vtk_to_numpy
from vtkmodules.vtkFiltersCore import (
    vtkExtractEdges,
    vtkFeatureEdges,
    vtkPolyDataConnectivityFilter,
)

from medideform.core import topology as T

MESHES = Path(__file__).resolve().parents[1] / "data" / "meshes"


def _triangles(poly: pv.PolyData) -> np.ndarray:
    poly = poly.triangulate()
    return poly.faces.reshape(-1, 4)[:, 1:].astype(np.int64)


def _vtk_edges(poly: pv.PolyData, boundary: bool, non_manifold: bool) -> pv.PolyData:
    fe = vtkFeatureEdges()
    fe.SetInputData(poly)
    fe.SetBoundaryEdges(boundary)
    fe.SetNonManifoldEdges(non_manifold)
    fe.FeatureEdgesOff()
    fe.ManifoldEdgesOff()
    fe.Update()
    return pv.wrap(fe.GetOutput())


def _vtk_regions(poly) -> int:
    conn = vtkPolyDataConnectivityFilter()
    conn.SetInputData(poly)
    conn.SetExtractionModeToAllRegions()
    conn.Update()
    return conn.GetNumberOfExtractedRegions()


@pytest.fixture(scope="module")
def atrium() -> pv.PolyData:
    """A left atrium with its vein and valve openings cut: an open surface with holes."""
    return pv.read(MESHES / "left_atrium_ls-prior.ply").triangulate().clean()


def test_edges_and_holes_match_vtk(atrium):
    faces = _triangles(atrium)
    e = T.edges(faces)
    ex = vtkExtractEdges()
    ex.SetInputData(atrium)
    ex.Update()
    assert len(e.keys) == ex.GetOutput().GetNumberOfCells()
    boundary = _vtk_edges(atrium, boundary=True, non_manifold=False)
    assert int((e.use == 1).sum()) == boundary.n_cells > 0
    # each VTK boundary loop is one hole
    assert T.count_holes(faces) == _vtk_regions(boundary) >= 2
    components, holes, non_manifold = T.summary(atrium.n_points, faces)
    assert (components, holes) == (_vtk_regions(atrium), T.count_holes(faces))
    assert non_manifold == _vtk_edges(atrium, boundary=False, non_manifold=True).n_cells
    assert not T.is_closed_oriented(faces)


def test_boundary_loops_follow_the_winding_and_cover_vtks_boundary(atrium):
    faces = _triangles(atrium)
    loops = T.boundary_loops(faces)
    assert loops is not None and len(loops) == T.count_holes(faces)
    a, b = T.half_edges(faces)
    half = set(zip(a.tolist(), b.tolist(), strict=True))
    walked = set()
    for loop in loops:
        assert len(np.unique(loop)) == len(loop) >= 3
        for u, v in zip(loop.tolist(), np.roll(loop, -1).tolist(), strict=True):
            assert (u, v) in half and (v, u) not in half  # a boundary edge, as the faces run it
            walked.add((min(u, v), max(u, v)))
    boundary = _vtk_edges(atrium, boundary=True, non_manifold=False)
    # VTK's boundary edges, mapped back to the mesh's vertex ids by position
    ids = atrium.find_closest_point  # exact: the boundary points are the mesh's own points
    lines = vtk_to_numpy(boundary.GetLines().GetConnectivityArray()).reshape(-1, 2)
    pts = np.asarray(boundary.points)
    vtk_edges = {tuple(sorted((ids(pts[i]), ids(pts[j])))) for i, j in lines.tolist()}
    assert walked == vtk_edges
    # a loop starts at its first boundary half-edge in face order
    first = [int(np.flatnonzero(a == loop[0])[0]) for loop in loops]
    assert first == sorted(first)


def test_components_match_vtk_on_two_copies_of_the_liver():
    liver = pv.read(MESHES / "liver_sofa.vtk").triangulate().clean()
    faces = _triangles(liver)
    one = _vtk_regions(liver)
    assert T.count_components(liver.n_points, faces) == one
    assert T.is_closed_oriented(faces) == (_vtk_edges(liver, True, True).n_cells == 0)
    two = liver.merge(liver.translate((500.0, 0.0, 0.0), inplace=False), merge_points=False)
    faces2 = _triangles(two)
    assert T.count_components(two.n_points, faces2) == _vtk_regions(two) == 2 * one
    # no component spans both copies: the first copy's faces and the second's share no label
    labels = T.face_components(faces2, two.n_points)
    assert len(labels) == 2 * len(faces)
    assert not set(labels[: len(faces)].tolist()) & set(labels[len(faces) :].tolist())
    assert len(np.unique(labels)) == 2 * one


def test_boundary_that_is_not_simple_loops():
    # two triangles touching at one vertex: two boundary edges start at vertex 0
    bowtie = np.array([[0, 1, 2], [0, 3, 4]])
    assert T.boundary_loops(bowtie) is None
    # a single triangle: one loop in its own winding
    (loop,) = T.boundary_loops(np.array([[4, 7, 9]]))
    assert loop.tolist() == [4, 7, 9]
    assert T.boundary_loops(np.zeros((0, 3), np.int64)) == []


def test_closed_oriented_from_one_sort_agrees_with_the_edge_counts() -> None:
    """is_closed_oriented sorts the half-edges once; its answer is the edge counts' (every
    edge used twice, once each way) on closed, holed, flipped, doubled and random faces."""

    def by_counts(f: np.ndarray) -> bool:
        undirected, directed = T.edge_counts(f)
        return bool(np.all(undirected == 2) and np.all(directed == 1))

    ball = _triangles(pv.Icosphere(nsub=3))
    flipped = ball.copy()
    flipped[5] = flipped[5, [0, 2, 1]]
    other = ball + ball.max() + 1
    cases = [
        ball,
        flipped,
        ball[:-1],
        np.vstack([ball, ball[:1]]),
        np.vstack([ball, ball[:1, [0, 2, 1]]]),
        np.vstack([ball, other]),
        np.vstack([ball, other[:, [0, 2, 1]]]),
        _triangles(pv.Tetrahedron()),
    ]
    rng = np.random.default_rng(0)
    cases += [rng.integers(0, 6, size=(rng.integers(4, 12), 3)) for _ in range(300)]
    answers = [T.is_closed_oriented(f) for f in cases]
    assert answers == [by_counts(f) for f in cases]
    assert answers[0] and answers[5] and answers[6] and answers[7]
    assert not any(answers[1:5])
