"""Generate the synthetic organ meshes of this folder (seeded, deterministic).

Each organ is an implicit surface (a smooth union of ellipsoids and tubes, negative inside)
sampled on a regular grid in millimetres, contoured with VTK's flying edges, remeshed to near-
uniform triangles with pymeshlab's isotropic remeshing, oriented with outward normals and
checked (watertight, manifold, one component, vertex count in range) before it is written as
VTP. See README.md for what each organ is for and its axes.

Usage::

    python datasets_synthetic/generate.py            # all four, into this folder
    python datasets_synthetic/generate.py heart --out /tmp/x
"""

from __future__ import annotations

import argparse
import math
import os
import sys

# One thread for pymeshlab's OpenMP loops and VTK's SMP filters: threaded float reductions
# can finish in any order, which would make the meshes differ from run to run. Set before
# either library is loaded (both are imported lazily below).
os.environ["OMP_NUM_THREADS"] = "1"
os.environ["VTK_SMP_BACKEND_IN_USE"] = "Sequential"
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

HERE = Path(__file__).resolve().parent
#: Seed of the small organic bumps; changing it changes the meshes.
SEED = 20261214
#: Grid step of the implicit sampling, mm.
GRID_STEP = 1.5
#: Allowed vertex count of every mesh.
MIN_VERTICES, MAX_VERTICES = 5_000, 30_000
#: Isotropic remeshing passes.
REMESH_ITERATIONS = 6

Field = Callable[[NDArray, NDArray, NDArray], NDArray]


# ------------------------------------------------------------------------ implicit toolkit


def ellipsoid(x, y, z, center, radii):
    """Approximate signed distance to an ellipsoid (Quilez's bound), mm."""
    px = (x - center[0]) / radii[0]
    py = (y - center[1]) / radii[1]
    pz = (z - center[2]) / radii[2]
    k0 = np.sqrt(px * px + py * py + pz * pz)
    k1 = np.sqrt((px / radii[0]) ** 2 + (py / radii[1]) ** 2 + (pz / radii[2]) ** 2)
    return k0 * (k0 - 1.0) / np.maximum(k1, 1e-12)


def ellipsoid_rotated_y(x, y, z, center, radii, degrees):
    """:func:`ellipsoid` whose long (z) axis is tilted by ``degrees`` about the y axis."""
    c, s = math.cos(math.radians(degrees)), math.sin(math.radians(degrees))
    dx, dz = x - center[0], z - center[2]
    xr = c * dx - s * dz
    zr = s * dx + c * dz
    return ellipsoid(xr, y - center[1], zr, (0.0, 0.0, 0.0), radii)


def smin(a, b, k):
    """Polynomial smooth minimum (union) with blend radius ``k`` mm."""
    h = np.maximum(k - np.abs(a - b), 0.0) / k
    return np.minimum(a, b) - h * h * k * 0.25


def smax(a, b, k):
    """Smooth maximum (intersection; ``smax(a, -b)`` subtracts b)."""
    return -smin(-a, -b, k)


def bumps(x, y, z, rng: np.random.Generator, n: int, box, amplitude: float, width: float):
    """Sum of ``n`` seeded smooth bumps (mm, Wendland C2 profile of radius ``3 * width``)
    centred in ``box`` = (lo, hi). Polynomial, so no transcendental function enters."""
    lo, hi = np.asarray(box[0], float), np.asarray(box[1], float)
    centers = lo + rng.random((n, 3)) * (hi - lo)
    amps = amplitude * (2.0 * rng.random(n) - 1.0)
    support = 3.0 * width
    out = np.zeros_like(x)
    for c, a in zip(centers, amps, strict=True):
        d = np.sqrt((x - c[0]) ** 2 + (y - c[1]) ** 2 + (z - c[2]) ** 2) / support
        t = np.maximum(1.0 - d, 0.0)
        out += a * (t * t * t * t) * (4.0 * d + 1.0)
    return out


def catmull_rom(nodes: NDArray, per_mm: float) -> NDArray:
    """Dense points of a uniform Catmull-Rom spline through ``nodes`` (k, d).

    Only + and * (no linear solve, no libm), so the samples are bit-identical on every
    machine; each segment gets samples in proportion to its chord length.
    """
    nodes = np.asarray(nodes, float)
    padded = np.vstack([2 * nodes[0] - nodes[1], nodes, 2 * nodes[-1] - nodes[-2]])
    out = []
    for i in range(len(nodes) - 1):
        p0, p1, p2, p3 = padded[i : i + 4]
        chord = float(np.sqrt(((p2[:3] - p1[:3]) ** 2).sum()))
        m = max(2, int(chord * per_mm))
        t = (np.arange(m) / m)[:, None]
        t2, t3 = t * t, t * t * t
        out.append(
            0.5
            * (
                2 * p1
                + (p2 - p0) * t
                + (2 * p0 - 5 * p1 + 4 * p2 - p3) * t2
                + (3 * p1 - p0 - 3 * p2 + p3) * t3
            )
        )
    out.append(nodes[-1:])
    return np.vstack(out)


def tube(x, y, z, nodes: NDArray, radii: NDArray, per_mm: float = 1.5, k: int = 16):
    """Signed distance-like field of a tube of varying radius along a smooth centre line.

    The centre line and its radius are one Catmull-Rom spline through (node, radius); the
    field is ``min_i |p - c_i| - r_i`` over the dense samples nearest each point (a KD-tree
    gives the ``k`` nearest). Returns the field and the dense centre line with its radii.
    """
    from scipy.spatial import cKDTree

    dense = catmull_rom(np.column_stack([nodes, radii]), per_mm)
    line, rad = np.ascontiguousarray(dense[:, :3]), dense[:, 3]
    pts = np.column_stack([x.ravel(), y.ravel(), z.ravel()])
    tree = cKDTree(line)
    # Far from the tube any positive value will do (no surface there): the nearest-sample
    # distance minus the largest radius is one. Only points near it get the k-sample minimum.
    reach = float(rad.max()) + 10.0
    d1, _ = tree.query(pts, k=1, distance_upper_bound=reach, workers=1)
    f = np.where(np.isfinite(d1), 0.0, reach - float(rad.max()))
    near = np.flatnonzero(np.isfinite(d1))
    dist, idx = tree.query(pts[near], k=k, workers=1)
    f[near] = (dist - rad[idx]).min(axis=1)
    return f.reshape(x.shape), line, rad


# ------------------------------------------------------------------------------ the organs


@dataclass
class Organ:
    name: str
    bounds: tuple[tuple[float, float, float], tuple[float, float, float]]
    target_vertices: int
    field: Callable[[NDArray, NDArray, NDArray, np.random.Generator], NDArray]
    meta: dict = field(default_factory=dict)
    #: Grid step of the implicit sampling, mm (the remeshing sets the final edge length).
    step: float = GRID_STEP


#: Right ventricle: centre, semi-axes and tilt (its lower pole leans in toward the LV), mm/deg.
RV_CENTER = (-20.0, -9.0, 6.0)
RV_RADII = (27.0, 27.0, 50.0)
RV_TILT_DEG = -14.0
RV_BLEND = 6.0


def heart_field(x, y, z, rng):
    # Left ventricle: a prolate ellipsoid whose cross-section narrows toward the apex (-z).
    below = np.clip(-z / 65.0, 0.0, None)
    taper = 1.0 + 0.45 * below * np.sqrt(below)  # (-z/65)^1.5 without pow
    lv = ellipsoid(x * taper, y * taper, z, (0.0, 0.0, -5.0), (30.0, 30.0, 65.0))
    # Right ventricle: a shorter, flatter ellipsoid on the patient's right (-x) and anterior
    # (-y) side; its bulge outside the LV is the crescent, and the creases where the two meet
    # are the anterior and posterior interventricular grooves.
    rv = ellipsoid_rotated_y(x, y, z, RV_CENTER, RV_RADII, RV_TILT_DEG)
    f = smin(lv, rv, RV_BLEND)
    # Base: a flat cut at z = +50 (where the atria and great vessels would attach).
    return smax(f, z - 50.0, 4.0)


def stomach_field(x, y, z, rng, meta):
    # J-shaped centre line in the coronal plane: fundus high on the patient's left (+x), body
    # descending, antrum turning to the right (-x), pylorus rising slightly at the right end.
    nodes = np.array(
        [
            [48.0, 8.0, 92.0],  # fundus
            [52.0, 4.0, 48.0],  # upper body
            [42.0, -2.0, 2.0],  # body
            [18.0, -10.0, -42.0],  # lower body / angular incisure
            [-22.0, -16.0, -60.0],  # antrum
            [-58.0, -16.0, -48.0],  # distal antrum
            [-80.0, -12.0, -28.0],  # pylorus
            [-90.0, -10.0, -18.0],  # pyloric canal end
        ]
    )
    radii = np.array([44.0, 40.0, 36.0, 32.0, 26.0, 18.0, 10.0, 9.0])
    body, line, rad = tube(x, y, z, nodes, radii)
    # Oesophagus stub entering at the cardia, medial to the fundus dome.
    eso, _, _ = tube(
        x,
        y,
        z,
        np.array([[14.0, 8.0, 88.0], [8.0, 10.0, 118.0], [4.0, 12.0, 142.0]]),
        np.array([11.0, 10.0, 10.0]),
        k=8,
    )
    f = smin(body, eso, 10.0)
    f = f + bumps(x, y, z, rng, 12, ((-80, -40, -80), (80, 40, 120)), 1.5, 18.0)
    keep = np.linspace(0, len(line) - 1, 41).round().astype(int)
    meta["centerline"] = line[keep]
    meta["centerline_radius"] = rad[keep]
    meta["landmarks"] = {
        "fundus": nodes[0],
        "body": nodes[2],
        "antrum": nodes[4],
        "pylorus": nodes[6],
        "cardia": np.array([14.0, 8.0, 88.0]),
    }
    return f


def liver_field(x, y, z, rng):
    # Right lobe (patient right = -x) large and tall; left lobe thin, reaching across to +x.
    right = ellipsoid(x, y, z, (-40.0, 8.0, 0.0), (62.0, 72.0, 80.0))
    left = ellipsoid(x, y, z, (38.0, -12.0, 26.0), (64.0, 46.0, 28.0))
    f = smin(right, left, 28.0)
    # Visceral (inferior) face: a plane tilted up toward the front, giving the wedge profile.
    n = np.array([0.0, 0.45, -1.0])
    n /= math.sqrt(float((n * n).sum()))
    plane = x * n[0] + y * n[1] + (z + 38.0) * n[2]
    f = smax(f, plane, 12.0)
    # Diaphragmatic dome flattened slightly on top.
    f = smax(f, z - 70.0, 18.0)
    return f + bumps(x, y, z, rng, 16, ((-100, -60, -60), (100, 60, 60)), 2.5, 22.0)


def kidney_field(x, y, z, rng):
    # A left kidney: long axis z, hilum facing medially (-x); the poles bend toward the hilum.
    xb = x + 0.0035 * z * z
    f = ellipsoid(xb, y, z, (0.0, 0.0, 0.0), (29.0, 20.0, 55.0))
    hilum = ellipsoid(x, y, z, (-36.0, 0.0, 0.0), (18.0, 13.0, 22.0))
    f = smax(f, -hilum, 7.0)
    return f + bumps(x, y, z, rng, 6, ((-25, -18, -50), (25, 18, 50)), 0.8, 14.0)


ORGANS: dict[str, Organ] = {
    "heart": Organ(
        "heart",
        ((-62, -44, -80), (40, 40, 58)),
        12_000,
        heart_field,
        {"long_axis": np.array([0.0, 0.0, 1.0])},
    ),
    "stomach": Organ("stomach", ((-108, -50, -92), (104, 62, 160)), 15_000, None, step=2.0),
    "liver": Organ(
        "liver",
        ((-112, -75, -90), (112, 90, 80)),
        15_000,
        liver_field,
        {"craniocaudal_axis": np.array([0.0, 0.0, 1.0])},
    ),
    "kidney": Organ(
        "kidney",
        ((-40, -26, -64), (36, 26, 64)),
        8_000,
        kidney_field,
        {"long_axis": np.array([0.0, 0.0, 1.0]), "hilum_direction": np.array([-1.0, 0.0, 0.0])},
    ),
}
ORGANS["stomach"].field = lambda x, y, z, rng: stomach_field(x, y, z, rng, ORGANS["stomach"].meta)


# ---------------------------------------------------------------------------- the pipeline


def _rng(name: str) -> np.random.Generator:
    # One stream per organ, so regenerating one organ does not shift the others.
    return np.random.default_rng([SEED, sum(ord(c) * 131**i for i, c in enumerate(name))])


def sample_and_contour(organ: Organ):
    """Sample the field on the grid and contour its zero level (returns a pyvista PolyData)."""
    import pyvista as pv

    lo, hi = np.asarray(organ.bounds[0], float), np.asarray(organ.bounds[1], float)
    step = organ.step
    dims = np.ceil((hi - lo) / step).astype(int) + 1
    axes = [lo[i] + step * np.arange(dims[i]) for i in range(3)]
    x, y, z = np.meshgrid(*axes, indexing="ij")
    f = organ.field(x, y, z, _rng(organ.name))
    border = np.concatenate([f[[0, -1]].ravel(), f[:, [0, -1]].ravel(), f[:, :, [0, -1]].ravel()])
    if border.min() <= 0:
        raise RuntimeError(f"{organ.name}: the shape touches the sampling box; enlarge it")
    grid = pv.ImageData(dimensions=dims, spacing=(step,) * 3, origin=lo)
    grid.point_data["f"] = f.ravel(order="F")
    surf = grid.contour([0.0], scalars="f", method="flying_edges")
    return surf.triangulate().clean()


def remesh(surf, target_vertices: int):
    """Near-uniform triangles of about ``target_vertices`` vertices (pymeshlab)."""
    import pymeshlab

    faces = surf.faces.reshape(-1, 4)[:, 1:]
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(np.asarray(surf.points, float), faces.astype(np.int32)))
    area = float(surf.area)
    # A regular triangulation has about 2 faces per vertex of area sqrt(3)/4 L^2 each.
    length = float(np.sqrt(2.0 * area / (np.sqrt(3.0) * target_vertices)))
    ms.meshing_isotropic_explicit_remeshing(
        iterations=REMESH_ITERATIONS, targetlen=pymeshlab.PureValue(length), featuredeg=180.0
    )
    ms.apply_coord_taubin_smoothing(stepsmoothnum=10)
    m = ms.current_mesh()
    return np.asarray(m.vertex_matrix(), float), np.asarray(m.face_matrix(), np.int64)


def signed_volume(points: NDArray, faces: NDArray) -> float:
    """Volume enclosed by a closed triangle mesh; positive when its normals point outward."""
    a, b, c = points[faces[:, 0]], points[faces[:, 1]], points[faces[:, 2]]
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def edge_counts(faces: NDArray) -> NDArray:
    """How many faces use each undirected edge (2 everywhere on a closed manifold)."""
    e = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    _, counts = np.unique(e, axis=0, return_counts=True)
    return counts


def n_components(n_points: int, faces: NDArray) -> int:
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    i = np.concatenate([faces[:, 0], faces[:, 1], faces[:, 2]])
    j = np.concatenate([faces[:, 1], faces[:, 2], faces[:, 0]])
    g = coo_matrix((np.ones(len(i)), (i, j)), shape=(n_points, n_points))
    return int(connected_components(g, directed=False)[0])


def check(points: NDArray, faces: NDArray, name: str) -> None:
    """Raise unless the mesh is a clean closed outward surface with an allowed vertex count."""
    counts = edge_counts(faces)
    problems = []
    if not (MIN_VERTICES <= len(points) <= MAX_VERTICES):
        problems.append(f"{len(points)} vertices")
    if (counts != 2).any():
        problems.append(
            f"{int((counts == 1).sum())} boundary and {int((counts > 2).sum())} non-manifold edges"
        )
    if n_components(len(points), faces) != 1:
        problems.append("several components")
    if np.unique(faces, axis=None).size != len(points):
        problems.append("unused vertices")
    if signed_volume(points, faces) <= 0:
        problems.append("inward normals")
    if problems:
        raise RuntimeError(f"{name}: " + ", ".join(problems))


def build(name: str):
    """The finished organ as a pyvista PolyData (points float64, triangles, field data)."""
    import pyvista as pv

    organ = ORGANS[name]
    surf = sample_and_contour(organ)
    points, faces = remesh(surf, organ.target_vertices)
    if signed_volume(points, faces) < 0:
        faces = faces[:, ::-1].copy()
    check(points, faces, name)
    mesh = pv.PolyData(points, np.column_stack([np.full(len(faces), 3), faces]).ravel())
    if name == "heart":
        # Measured on the mesh: the lowest vertex, and the centre of the flat basal cut.
        mesh.field_data["apex"] = points[np.argmin(points[:, 2])].reshape(1, 3)
        top = points[points[:, 2] > points[:, 2].max() - 1.0]
        mesh.field_data["base_center"] = top.mean(axis=0).reshape(1, 3)
    mesh.field_data["organ"] = [name]
    mesh.field_data["units"] = ["mm"]
    mesh.field_data["generator_seed"] = np.array([SEED])
    for key, value in organ.meta.items():
        if isinstance(value, dict):
            for sub, v in value.items():
                mesh.field_data[f"landmark_{sub}"] = np.asarray(v, float).reshape(1, 3)
        else:
            mesh.field_data[key] = np.asarray(value, float)
    return mesh


def write(mesh, path: Path) -> None:
    """Binary, compressed VTP written atomically (temp file + rename)."""
    import tempfile

    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=".vtp", dir=path.parent)
    os.close(fd)
    try:
        mesh.save(tmp, binary=True)
        os.chmod(tmp, 0o644)  # mkstemp makes 0600; these files are meant to be shared
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("organs", nargs="*", help=f"any of {', '.join(ORGANS)} (default all)")
    parser.add_argument("--out", type=Path, default=HERE)
    args = parser.parse_args(argv)
    unknown = sorted(set(args.organs) - set(ORGANS))
    if unknown:
        parser.error(f"unknown organ {', '.join(unknown)}; choose from {', '.join(ORGANS)}")
    for name in args.organs or list(ORGANS):
        mesh = build(name)
        write(mesh, args.out / f"{name}.vtp")
        b = np.asarray(mesh.bounds).reshape(3, 2)
        print(
            f"{name:8s} {mesh.n_points:6d} vertices {mesh.n_cells:6d} triangles  "
            f"size {b[0, 1] - b[0, 0]:.0f} x {b[1, 1] - b[1, 0]:.0f} x "
            f"{b[2, 1] - b[2, 0]:.0f} mm  volume {mesh.volume / 1000:.0f} mL"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
