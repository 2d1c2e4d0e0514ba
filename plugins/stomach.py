"""Stomach: peristaltic rings that start in the body and travel to the pylorus, deepening.

The organ's centre line is recovered from the control points alone, so the motion needs
nothing but the rest positions: the suggested layout's centre controls (each surrounded by a
ring at one distance) are found exactly; any other layout gets a principal curve through its
controls. Each ring member moves toward its centre by the local occlusion times a travelling
pulse. Numbers and sources in ``docs/motions.md``.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components, dijkstra, minimum_spanning_tree
from scipy.spatial import cKDTree

from medideform.core.hull import hull_points
from medideform.core.motion import Parameter, axis_vector, cycle_phase, smoothstep
from medideform.placement import stand_off

NAME = "stomach"
TITLE = "Stomach peristalsis"
DESCRIPTION = (
    "Antral contraction waves at about 3 per minute: rings of narrowing start in the gastric "
    "body, travel along the centre line toward the pylorus and deepen toward the antrum; the "
    "fundus stays still. The pylorus is the narrower end of the centre line unless a direction "
    "is given."
)

PARAMETERS = [
    Parameter("rate", 3.0, 1.0, 6.0, "1/min", "Peristaltic waves per minute (gastric slow wave)."),
    Parameter(
        "waves",
        2.0,
        0.5,
        4.0,
        "",
        "Waves on the organ at once, between onset and pylorus (sets the wavelength).",
    ),
    Parameter(
        "body_occlusion",
        0.2,
        0.0,
        0.9,
        "",
        "Fraction of the local radius lost at a wave crest where waves start, in the body.",
    ),
    Parameter(
        "antrum_occlusion",
        0.6,
        0.0,
        0.95,
        "",
        "Fraction of the local radius lost at a wave crest at the pylorus (MRI: ~0.58).",
    ),
    Parameter(
        "onset",
        0.3,
        0.0,
        0.8,
        "",
        "Where waves start along the centre line, fraction from the fundus (the pacemaker).",
    ),
    Parameter(
        "pylorus_direction",
        "auto",
        kind="choice",
        choices=("auto", "+x", "-x", "+y", "-y", "+z", "-z"),
        help="Which end is the pylorus: auto = the narrower end, or the end farther this way.",
    ),
]

#: Sharpness of a wave crest: pulse = cos^(2 * POWER)(pi * phase); 2 gives a crest about a
#: third of a wavelength wide at half depth. Narrower crests would be closer to the antral
#: ring but would fall between the control rings and jump from ring to ring.
PULSE_POWER = 2
#: Length of the fade-in of the contraction after the onset (fraction of the centre line).
ONSET_RAMP = 0.1
#: Degree of the polynomial centre line (a J-shaped stomach needs 3).
CURVE_DEGREE = 3
#: Principal-curve iterations (project, refit) and samples of the curve for projection.
CURVE_ITERATIONS = 3
CURVE_SAMPLES = 256
#: Neighbours in the graph that orders the points from one end to the other.
GRAPH_NEIGHBOURS = 5
#: Mean-shift steps before ordering, the neighbour whose distance sets their width, and the
#: largest point count they are run on (a dense mesh sample needs no blurring).
BLUR_STEPS = 2
BLUR_NEIGHBOUR = 3
BLUR_MAX_POINTS = 400
#: Vertices used to trace a mesh's centre line (a seeded subsample keeps it fast).
MESH_SAMPLE = 2000
#: Suggested layout: ring levels along the centre line, controls per ring, ring depth (fraction
#: of the local wall distance). On the synthetic stomach, rings of 4 at 1.3 gave dimples under
#: the controls (99.9th percentile of the displacement Laplacian 9.5 % of the peak displacement)
#: and 46 % antral occlusion; rings of 5 at 1.6 (with a centre control each) gave 5.1 % and
#: 56 %, with the fundus still (under 3 %).
#: Two levels hold the still fundus; eight are spread where the waves run, about four per
#: wavelength at the default two waves (fewer would alias: the wave would skip rings).
RING_LEVELS = (0.05, 0.18, *np.linspace(0.3, 0.96, 8))
RING_SIZE = 5
RING_DEPTH = 1.6
#: Least distance of a ring member from the wall, as a fraction of the ring's wall distance:
#: where the cross-section is not round, or the centre line runs off-centre in the J bend, a
#: member of a round ring came within 0.2-5 mm of the wall and pulled a crater around itself
#: as the wave passed (2-ring roughness 0.15 of the peak displacement on the synthetic stomach,
#: 0.3-0.66 on the other organs). The whole ring widens, so it stays a ring of one radius.
#: The margin is at least MARGIN_FLOOR of the organ's largest size, so the narrow pylorus's
#: ring does not sit within a few edge lengths of the wall (0.4 x its radius alone gave 4 mm
#: there, and roughness 0.15; the floor gives 0.055). Members the hull's box keeps closer are
#: left out (and a ring with too few to surround its centre).
RING_MARGIN = 0.4
MARGIN_FLOOR = 0.05
#: Relative tolerance of "equal distance" that makes controls a ring around a centre, and the
#: fewest members a ring has. Float rounding is ~1e-16; a dragged control is off by far more.
RING_TOL = 1e-9
RING_MIN = 3
#: Largest length of the mean unit vector from a centre to its ring (0 = evenly surrounded; a
#: pentagon missing one member gives 0.25, a hexagon vertex's equidistant trio 0.67).
RING_BALANCE = 0.5


def period(params: dict) -> float:
    """Seconds between two waves."""
    return 60.0 / float(params["rate"])


def centre_line(
    points: np.ndarray, neighbours: int = GRAPH_NEIGHBOURS
) -> tuple[np.ndarray, np.ndarray]:
    """Arc-length coordinate of each point along a smooth centre line, and the line itself.

    The points are ordered by graph distance from one extreme end (a double sweep), then a
    polynomial curve is fitted and each point re-projected onto it a few times (a principal
    curve), so a ring of points around the line gets one coordinate.

    Parameters
    ----------
    points : (m, 3) float64, m >= 2

    Returns
    -------
    s : (m,) float64 in [0, 1]
        0 at the end reached first by the sweep.
    curve : (CURVE_SAMPLES, 3) float64
        The centre line sampled at equal steps of s.
    """
    d = _graph_distance_from_end(_blurred(points), neighbours)
    s = (d - d.min()) / max(d.max() - d.min(), 1e-300)
    degree = int(min(CURVE_DEGREE, max(1, len(points) // 3 - 1)))
    grid = np.linspace(0.0, 1.0, CURVE_SAMPLES)
    for _ in range(CURVE_ITERATIONS):
        basis = np.polynomial.legendre.legvander(2 * s - 1, degree)
        coef, *_ = np.linalg.lstsq(basis, points, rcond=None)
        curve = np.polynomial.legendre.legvander(2 * grid - 1, degree) @ coef
        seg = np.linalg.norm(np.diff(curve, axis=0), axis=1)
        arc = np.concatenate([[0.0], np.cumsum(seg)])
        arc /= max(arc[-1], 1e-300)
        # Re-sample at equal arc length so s is a fraction of the line's length.
        curve = np.column_stack([np.interp(grid, arc, curve[:, k]) for k in range(3)])
        _, nearest = cKDTree(curve).query(points)
        s = grid[nearest]
        # Keep the fit on the data's own range: a polynomial extrapolated past it runs off.
        s = (s - s.min()) / max(s.max() - s.min(), 1e-300)
    basis = np.polynomial.legendre.legvander(2 * s - 1, degree)
    coef, *_ = np.linalg.lstsq(basis, points, rcond=None)
    curve = np.polynomial.legendre.legvander(2 * grid - 1, degree) @ coef
    return s, curve


def _blurred(points: np.ndarray) -> np.ndarray:
    """Points after a few mean-shift steps: rings of controls shrink toward their centres.

    A ring much wider than the spacing of the rings would otherwise join its neighbours in the
    graph and scramble the order (seen on the synthetic stomach's fundus).
    """
    k = min(BLUR_NEIGHBOUR, len(points) - 1)
    sigma = float(np.median(cKDTree(points).query(points, k + 1)[0][:, -1]))
    if sigma <= 0 or len(points) > BLUR_MAX_POINTS:
        return points
    x = points
    for _ in range(BLUR_STEPS):
        kernel = np.exp(-np.sum((x[:, None] - x[None]) ** 2, axis=2) / (2 * sigma**2))
        x = kernel @ x / kernel.sum(axis=1, keepdims=True)
    return x


def _graph_distance_from_end(points: np.ndarray, neighbours: int) -> np.ndarray:
    m = len(points)
    k = min(neighbours, m - 1)
    dist, idx = cKDTree(points).query(points, k + 1)
    rows = np.repeat(np.arange(m), k)
    graph = coo_matrix((dist[:, 1:].ravel(), (rows, idx[:, 1:].ravel())), shape=(m, m)).tocsr()
    graph = graph.maximum(graph.T)
    n_parts, labels = connected_components(graph, directed=False)
    if n_parts > 1:
        if m <= 400:
            # Few points (controls): join the pieces with the minimum spanning tree.
            full = np.linalg.norm(points[:, None] - points[None], axis=2)
            graph = graph.maximum(
                minimum_spanning_tree(full).maximum(minimum_spanning_tree(full).T)
            )
        else:
            # Many points (a mesh in pieces): trace the largest piece; the rest follows its
            # nearest traced point.
            main = labels == np.bincount(labels).argmax()
            d_main = _sweep(graph[main][:, main])
            _, near = cKDTree(points[main]).query(points)
            return d_main[near]
    return _sweep(graph)


def _sweep(graph) -> np.ndarray:
    d0 = dijkstra(graph, directed=False, indices=0)
    end = int(np.argmax(np.where(np.isfinite(d0), d0, -1)))
    return dijkstra(graph, directed=False, indices=end)


def _oriented(points: np.ndarray, direction: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centre-line coordinate (0 fundus, 1 pylorus), the centre point and tangent per point."""
    s, curve = centre_line(points)
    if direction == "auto":
        centre = curve[np.rint(s * (CURVE_SAMPLES - 1)).astype(int)]
        r = np.linalg.norm(points - centre, axis=1)
        low, high = r[s < 0.5], r[s > 0.5]
        flip = len(low) > 0 and len(high) > 0 and np.mean(high) > np.mean(low)
    else:
        v = axis_vector(direction)
        flip = curve[0] @ v > curve[-1] @ v
    if flip:
        s, curve = 1.0 - s, curve[::-1].copy()
    i = np.rint(s * (CURVE_SAMPLES - 1)).astype(int)
    tangent = np.gradient(curve, axis=0)
    tangent /= np.maximum(np.linalg.norm(tangent, axis=1, keepdims=True), 1e-300)
    return s, curve[i], tangent[i]


def ring_structure(points: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """Centre controls and ring members of the suggested layout, found from positions alone.

    The suggested layout puts a control on the centre line with a ring of controls at exactly
    one distance around it. A control with at least three others at one distance (to a relative
    ``RING_TOL``) that surround it is a centre; those others are its ring. Controls in no ring
    (added or dragged by the user) join the ring of their nearest centre.

    Parameters
    ----------
    points : (m, 3) float64, the free controls

    Returns
    -------
    centres : (k,) int, indices of the centre controls (k >= 3), or None if there are fewer
    owner : (m,) int, for every control the index of its centre (centres own themselves)
    """
    m = len(points)
    dist = np.linalg.norm(points[:, None] - points[None], axis=2)
    owner = np.full(m, -1)
    centres = []
    for c in range(m):
        d = np.sort(dist[c][dist[c] > 0])
        # Runs of equal distances in the sorted row: a run of 3 or more is a ring.
        same = np.abs(np.diff(d)) <= RING_TOL * d[1:]
        run, best = 0, 0.0
        for k, eq in enumerate(same):
            run = run + 1 if eq else 0
            if run >= RING_MIN - 1:
                best = d[k + 1]
        if best > 0:
            members = np.flatnonzero(np.abs(dist[c] - best) <= RING_TOL * best)
            # A centre is surrounded by its ring, even with one member dragged away; a vertex
            # of a hexagon is equidistant from two neighbours and the centre, all to one side.
            unit = (points[members] - points[c]) / best
            if np.linalg.norm(unit.mean(axis=0)) <= RING_BALANCE:
                centres.append(c)
                owner[members] = c
    if len(centres) < 3:
        return None
    centres = np.asarray(centres)
    owner[centres] = centres
    loose = np.flatnonzero(owner < 0)
    if len(loose):
        owner[loose] = centres[np.argmin(dist[np.ix_(loose, centres)], axis=1)]
    return centres, owner


def _structured(
    points: np.ndarray, direction: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
    """Coordinate, centre, tangent and is-centre flag per control, for a ring layout."""
    found = ring_structure(points)
    if found is None:
        return None
    centres, owner = found
    chain = points[centres]
    order = np.argsort(_graph_distance_from_end(chain, 2), kind="stable")
    chain, centres = chain[order], centres[order]
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(chain, axis=0), axis=1))])
    s_chain = arc / max(arc[-1], 1e-300)
    radius = np.array(
        [np.mean(np.linalg.norm(points[owner == c] - points[c], axis=1)) for c in centres]
    )
    if direction == "auto":
        half = s_chain > 0.5
        flip = half.any() and (~half).any() and radius[half].mean() > radius[~half].mean()
    else:
        v = axis_vector(direction)
        flip = chain[0] @ v > chain[-1] @ v
    if flip:
        chain, centres, s_chain = chain[::-1], centres[::-1], 1.0 - s_chain[::-1]
    tangent = np.gradient(chain, axis=0)
    tangent /= np.maximum(np.linalg.norm(tangent, axis=1, keepdims=True), 1e-300)
    slot = np.empty(len(points), dtype=int)
    slot[centres] = np.arange(len(centres))
    k = slot[owner]
    return s_chain[k], chain[k], tangent[k], np.isin(np.arange(len(points)), centres)


def occlusion(s: np.ndarray, params: dict) -> np.ndarray:
    """Depth of a wave crest along the centre line: 0 before the onset, body to antrum after.

    Parameters
    ----------
    s : (m,) float, 0 at the fundus and 1 at the pylorus

    Returns
    -------
    (m,) float64
    """
    onset = float(params["onset"])
    body, antrum = float(params["body_occlusion"]), float(params["antrum_occlusion"])
    u = (np.asarray(s, dtype=np.float64) - onset) / (1.0 - onset)
    return smoothstep((s - onset) / ONSET_RAMP) * (body + (antrum - body) * smoothstep(u))


def pulse(s: np.ndarray, t: float, params: dict) -> np.ndarray:
    """Travelling wave in [0, 1]: 1 at a crest; crests move from the onset toward s = 1.

    Parameters
    ----------
    s : (m,) float
    t : float, seconds

    Returns
    -------
    (m,) float64
    """
    onset = float(params["onset"])
    phase = cycle_phase(t, period(params)) - float(params["waves"]) * (np.asarray(s) - onset) / (
        1 - onset
    )
    return np.cos(math.pi * phase) ** (2 * PULSE_POWER)


def positions(rest_controls: np.ndarray, is_hull: np.ndarray, t: float, params: dict) -> np.ndarray:
    """Free controls pulled toward the centre line by the travelling, deepening wave.

    Parameters
    ----------
    rest_controls : (n, 3) float64
    is_hull : (n,) bool
    t : float, seconds
    params : dict (validated)

    Returns
    -------
    (n, 3) float64
    """
    out = rest_controls.copy()
    free = ~is_hull
    if free.sum() < 3:
        return out
    pts = rest_controls[free]
    layout = _structured(pts, params["pylorus_direction"])
    if layout is None:
        # Not the suggested ring layout: a principal curve through all the controls.
        s, centre, tangent = _oriented(pts, params["pylorus_direction"])
    else:
        s, centre, tangent, _ = layout
    offset = pts - centre
    radial = offset - np.sum(offset * tangent, axis=1, keepdims=True) * tangent
    squeeze = occlusion(s, params) * pulse(s, t, params)
    out[free] = pts - squeeze[:, None] * radial
    return out


def suggest_controls(mesh_points: np.ndarray) -> np.ndarray:
    """A control on the organ's centre line with a ring around it, at levels fundus to pylorus.

    Parameters
    ----------
    mesh_points : (N, 3) float64

    Returns
    -------
    (k, 3) float64, k <= len(RING_LEVELS) * (RING_SIZE + 1)
        Per level: the centre, then its ring (members that cannot stand off the wall left out).
    """
    rng = np.random.default_rng(0)
    pts = mesh_points
    if len(pts) > MESH_SAMPLE:
        pts = pts[np.sort(rng.choice(len(pts), MESH_SAMPLE, replace=False))]
    s, centre, tangent = _oriented(pts, "auto")
    offset = pts - centre
    radial = offset - np.sum(offset * tangent, axis=1, keepdims=True) * tangent
    dist = np.linalg.norm(radial, axis=1)
    controls, origins, margins, groups, centres = [], [], [], [], []
    floor = MARGIN_FLOOR * float(np.ptp(mesh_points, axis=0).max())
    for g, level in enumerate(RING_LEVELS):
        near = np.flatnonzero(np.abs(s - level) <= 0.06)
        if len(near) == 0:
            near = np.argsort(np.abs(s - level))[:12]
        k = near[np.argmin(np.abs(s[near] - level))]
        c, tg = centre[k], tangent[k]
        # A reference direction in the ring's plane; the organ's own spread keeps it stable.
        ref = radial[near][np.argmax(dist[near])]
        e1 = ref - (ref @ tg) * tg
        e1 /= max(np.linalg.norm(e1), 1e-300)
        e2 = np.cross(tg, e1)
        # One radius per ring, so that positions() can recognise the ring (see ring_structure).
        wall = float(np.median(dist[near]))
        rho = RING_DEPTH * wall
        centres.append(c)
        for j in range(RING_SIZE):
            mid = 2 * math.pi * j / RING_SIZE
            controls.append(c + rho * (math.cos(mid) * e1 + math.sin(mid) * e2))
            origins.append(c)
            margins.append(max(RING_MARGIN * wall, floor))
            groups.append(g)
    hull = hull_points(mesh_points)
    rings, clear = stand_off(
        np.asarray(controls),
        np.asarray(origins),
        mesh_points,
        np.asarray(margins),
        groups=np.asarray(groups),
        box=(hull.min(axis=0), hull.max(axis=0)),
    )
    # Rings where the default waves never reach (the fundus) do not move, so they cannot
    # pull a dent wherever they stand.
    still = occlusion(np.asarray(RING_LEVELS), {p.name: p.default for p in PARAMETERS}) == 0
    out = []
    for g, c in enumerate(centres):
        # Members the hull's box keeps too close to the wall would pull dents: leave them out,
        # and the whole ring when too few are left to surround their centre.
        keep = clear[g * RING_SIZE : (g + 1) * RING_SIZE] | still[g]
        members = rings[g * RING_SIZE : (g + 1) * RING_SIZE][keep]
        unit = members - c
        unit /= np.maximum(np.linalg.norm(unit, axis=1, keepdims=True), 1e-300)
        if len(members) >= RING_MIN and np.linalg.norm(unit.mean(axis=0)) <= RING_BALANCE:
            out.append(c)
            out.extend(members)
    return np.asarray(out).reshape(-1, 3)
