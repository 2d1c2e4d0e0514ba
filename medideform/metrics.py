"""Per-frame measurements of a deformed mesh: enclosed volume, displacement, ejection fraction.

Volumes use the divergence theorem over the triangles (sum of signed tetrahedra against the
origin), so they are exact for any closed, consistently oriented triangle mesh. An open mesh
(e.g. a left atrium with its vein openings cut) encloses no volume: its volume is ``None``.
Units are the mesh's units, taken as LPS millimetres: mm^3 / 1000 = ml.
"""

from __future__ import annotations

import threading

import numpy as np
from numpy.typing import ArrayLike, NDArray

# The mesh's topology has one home; these names stay importable from here.
from medideform.core.topology import (  # noqa: F401 - re-exported
    boundary_loops,
    edge_counts,
    face_components,
    is_closed_oriented,
)

#: mm^3 per millilitre.
MM3_PER_ML = 1000.0

_preload_lock = threading.Lock()
_preload: threading.Thread | None = None


def _load_kernels() -> None:
    from medideform.core._mesh_kernels import compile_all

    compile_all()


def preload_kernels() -> None:
    """Start importing numba and loading the per-frame kernels (normals, volumes) on a
    background thread, once per process: about 0.5-0.9 s that a caller about to wait for
    something else (the sandboxed mesh reader) then does not pay; ``VolumeMeter`` waits for
    that thread instead of loading them again. A failure there is only logged: the
    ``VolumeMeter`` asking next loads them itself and reports it."""
    global _preload
    with _preload_lock:
        if _preload is None:
            _preload = threading.Thread(target=_preload_body, name="kernels", daemon=True)
            _preload.start()


def _preload_body() -> None:
    try:
        _load_kernels()
    except Exception:  # noqa: BLE001 - reported by the VolumeMeter that needs them
        import logging

        logging.getLogger(__name__).debug("kernel preload failed", exc_info=True)


class _CappedMesh:
    """An open mesh with each boundary loop closed by a fan around the loop's centroid."""

    def __init__(
        self, faces: NDArray[np.int64], n_points: int, loops: list[NDArray[np.int64]]
    ) -> None:
        caps = []
        for k, loop in enumerate(loops):
            centre = n_points + k
            # The boundary edge a->b belongs to one face; the cap must run it b->a.
            nxt = np.roll(loop, -1)
            caps.append(np.column_stack([nxt, loop, np.full(len(loop), centre)]))
        self.loops = loops
        self.faces = np.vstack([faces, *caps])
        self.meter = VolumeMeter(self.faces, n_points + len(loops), cap_holes=False)

    def volume_mm3(self, points: NDArray[np.float64]) -> float | None:
        centres = np.array([points[loop].mean(axis=0) for loop in self.loops])
        return self.meter.volume_mm3(np.vstack([points, centres]))

    def volumes_mm3(self, frames: NDArray[np.float64]) -> NDArray[np.float64]:
        centres = np.stack([frames[:, loop].mean(axis=1) for loop in self.loops], axis=1)
        return self.meter.volumes_mm3(np.concatenate([frames, centres], axis=1))


class VolumeMeter:
    """Enclosed volume of a fixed-topology mesh, evaluated quickly for many vertex positions.

    The topology analysis (closedness, components) runs once; each call is one compiled pass
    over the faces (:mod:`medideform.core._mesh_kernels`).

    Parameters
    ----------
    faces : (M, 3) int
        Triangles; they never change during an animation.
    n_points : int
        Number of vertices.
    cap_holes : bool
        For an open mesh, also prepare ``capped_volume_mm3``: the volume with every hole
        closed by a fan around its centroid (e.g. an atrium's vein openings), for measures
        that need a volume curve, like an ejection fraction. The plain volume stays ``None``.
    """

    def __init__(self, faces: ArrayLike, n_points: int, cap_holes: bool = True) -> None:
        # numba and the kernels load once per process (about 0.5-0.9 s): with the mesh, not
        # as a delay of the first frame's metrics (or already, by preload_kernels).
        _load_kernels()
        self.faces = np.ascontiguousarray(faces, dtype=np.int64)
        self.closed = is_closed_oriented(self.faces)
        self._capped: _CappedMesh | None = None
        if not self.closed and cap_holes and len(self.faces) >= 4:
            loops = boundary_loops(self.faces)
            if loops:
                capped = _CappedMesh(self.faces, n_points, loops)
                if capped.meter.closed:
                    self._capped = capped
        self._components = (
            face_components(self.faces, n_points)
            if self.closed
            else np.zeros(len(self.faces), dtype=np.int64)
        )
        self._n_components = int(self._components.max()) + 1 if len(self.faces) else 0

    def volume_mm3(self, points: ArrayLike) -> float | None:
        """Enclosed volume in mesh units cubed, or ``None`` for an open mesh.

        Parameters
        ----------
        points : (N, 3) float
        """
        if not self.closed:
            return None
        from medideform.core._mesh_kernels import signed_volumes_kernel

        p = np.ascontiguousarray(points, dtype=np.float64)
        # One compiled pass over the faces (1 ms at 100k vertices; the gathers and
        # temporaries of the numpy version took 10): a per-frame metric must cost little
        # next to the deformation itself. The kernel centres the points (precision).
        per_part = (
            signed_volumes_kernel(p, self.faces, self._components, max(self._n_components, 1)) / 6.0
        )
        # Each component's orientation may differ (a file with inward normals): |sum| per part.
        return float(np.abs(per_part).sum())

    def volumes_mm3(self, frames: ArrayLike) -> NDArray[np.float64] | None:
        """Enclosed volume of each frame, vectorised over the frames; ``None`` for an open mesh.

        Parameters
        ----------
        frames : (F, N, 3) float

        Returns
        -------
        (F,) float64, mesh units cubed
        """
        if not self.closed:
            return None
        from medideform.core._mesh_kernels import signed_volumes_frames_kernel

        p = np.asarray(frames, dtype=np.float64)
        if p.ndim != 3 or p.shape[2] != 3:
            raise ValueError(f"frames must be (F, N, 3), got {p.shape}")
        # Vertex-major (N, F, 3): what ``ejection.deformed_frames`` holds under its transposed
        # view, so usually no copy; one compiled pass over the faces serves every frame.
        vertex_major = np.ascontiguousarray(p.transpose(1, 0, 2))
        per_part = (
            signed_volumes_frames_kernel(
                vertex_major, self.faces, self._components, max(self._n_components, 1)
            )
            / 6.0
        )
        return np.abs(per_part).sum(axis=1)

    def capped_volumes_mm3(self, frames: ArrayLike) -> NDArray[np.float64] | None:
        """``capped_volume_mm3`` of each frame, vectorised: (F, N, 3) -> (F,) or ``None``."""
        if self.closed:
            return self.volumes_mm3(frames)
        if self._capped is None:
            return None
        return self._capped.volumes_mm3(np.asarray(frames, dtype=np.float64))

    @property
    def holes(self) -> int:
        """Holes closed by ``capped_volume_mm3`` (0 when closed or not cappable)."""
        return len(self._capped.loops) if self._capped is not None else 0

    def capped_volume_mm3(self, points: ArrayLike) -> float | None:
        """The volume of a closed mesh, or of an open one with its holes capped; else None."""
        if self.closed:
            return self.volume_mm3(points)
        if self._capped is None:
            return None
        return self._capped.volume_mm3(np.asarray(points, dtype=np.float64))

    def volume_ml(self, points: ArrayLike) -> float | None:
        """Enclosed volume in millilitres (mesh in mm), or ``None`` for an open mesh."""
        v = self.volume_mm3(points)
        return None if v is None else v / MM3_PER_ML


def displacement_stats(points: ArrayLike, rest: ArrayLike) -> tuple[float, float]:
    """Maximum and mean vertex displacement from the rest pose, in mesh units.

    Parameters
    ----------
    points, rest : (N, 3) float
    """
    from medideform.core._mesh_kernels import displacement_stats_kernel

    p = np.ascontiguousarray(points, dtype=np.float64)
    r = np.ascontiguousarray(rest, dtype=np.float64)
    if p.shape != r.shape or p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"points {p.shape} and rest {r.shape} must both be (N, 3)")
    if not len(p):
        return 0.0, 0.0
    # One pass, no (N, 3) temporary: a third of the numpy version's time at 100k vertices.
    top, mean = displacement_stats_kernel(p, r)
    return float(top), float(mean)


def _edv_esv(volumes: ArrayLike) -> tuple[float, float] | None:
    vals = list(volumes)
    if not vals or any(v is None for v in vals):
        return None
    v = np.asarray(vals, dtype=np.float64)
    edv = float(v.max())
    return None if not edv > 0 else (edv, float(v.min()))


def ejection_ratio(volumes: ArrayLike) -> float | None:
    """Ejection fraction as a fraction (0..1), ``(EDV - ESV) / EDV``, over one or more cycles.

    The program keeps ejection fractions as fractions (motion parameters, solves, the session);
    percent is only for what a user reads (:func:`ejection_fraction`, the ``*_pct`` columns).
    EDV is the largest and ESV the smallest volume sampled. ``None`` when any volume is unknown.

    Parameters
    ----------
    volumes : (F,) float or None entries
    """
    ends = _edv_esv(volumes)
    return None if ends is None else (ends[0] - ends[1]) / ends[0]


def ejection_fraction(volumes: ArrayLike) -> float | None:
    """Ejection fraction in percent, ``(EDV - ESV) / EDV``, over one or more cycles.

    EDV is the largest and ESV the smallest volume sampled. ``None`` when any volume is unknown.

    Parameters
    ----------
    volumes : (F,) float or None entries
    """
    ends = _edv_esv(volumes)
    return None if ends is None else 100.0 * (ends[0] - ends[1]) / ends[0]


def as_fraction(ejection: float) -> float:
    """An ejection fraction given either way, as a fraction: above 1 it counts in percent.

    The one place that guesses: the built-in heartbeat declares a fraction (0..0.9), a
    third-party plugin may declare percent (0..90); no ejection fraction exceeds 100 %.
    """
    value = float(ejection)
    return value / 100.0 if value > 1.0 else value


def two_ring_mean(faces: ArrayLike, n_points: int):
    """(N, N) sparse operator averaging each vertex's 2-ring (itself included, uniform weights).

    Parameters
    ----------
    faces : (M, 3) int
    n_points : int
    """
    from scipy.sparse import coo_matrix, diags

    f = np.asarray(faces, dtype=np.int64)
    rows = np.concatenate(
        [f[:, 0], f[:, 1], f[:, 2], f[:, 1], f[:, 2], f[:, 0], np.arange(n_points)]
    )
    cols = np.concatenate(
        [f[:, 1], f[:, 2], f[:, 0], f[:, 0], f[:, 1], f[:, 2], np.arange(n_points)]
    )
    ring = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n_points, n_points)).tocsr()
    ring.data[:] = 1.0
    two = ring @ ring
    two.data[:] = 1.0
    return diags(1.0 / np.asarray(two.sum(axis=1)).ravel()) @ two


def displacement_roughness(
    rest: ArrayLike, frames: ArrayLike, faces: ArrayLike, still: float = 0.01
) -> tuple[float, int, int]:
    """How far a motion's displacement field is from smooth on the surface (0 = smooth).

    For each frame, the displacement of every vertex minus its mean over the vertex's 2-ring,
    divided by the frame's largest displacement; the worst over vertices and frames. A rigid
    or affine motion scores ~0; a crater pulled by one control scores about the share of the
    frame's motion it concentrates in a few vertices. Frames that barely move (below ``still``
    of the largest displacement of all frames) are skipped: their ratio is rounding noise.

    Parameters
    ----------
    rest : (N, 3) float
    frames : (F, N, 3) float
    faces : (M, 3) int

    Returns
    -------
    (worst, frame index, vertex index)
    """
    p0 = np.asarray(rest, dtype=np.float64)
    mean = two_ring_mean(faces, len(p0))
    disp = [np.asarray(f, dtype=np.float64) - p0 for f in frames]
    peaks = [float(np.sqrt(np.einsum("ij,ij->i", d, d)).max()) for d in disp]
    top = max(peaks, default=0.0)
    worst, where = 0.0, (0, 0)
    size = float(np.ptp(p0, axis=0).max()) if len(p0) else 0.0
    if top <= 1e-12 * size:
        return worst, *where  # nothing moves: perfectly smooth, whatever the rounding says
    for k, (d, peak) in enumerate(zip(disp, peaks, strict=True)):
        if peak <= still * top or peak == 0.0:
            continue
        dev = d - mean @ d
        r = np.sqrt(np.einsum("ij,ij->i", dev, dev)) / peak
        v = int(np.argmax(r))
        if r[v] > worst:
            worst, where = float(r[v]), (k, v)
    return worst, *where
