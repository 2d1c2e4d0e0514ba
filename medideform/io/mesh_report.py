"""What the loader found and did to a mesh: counts, topology, orientation, a unit guess."""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np

#: A bounding-box diagonal below this is taken as metres (organs are 0.02-0.5 m across).
UNIT_METRES_BELOW = 2.5
#: ... below this (and above the metre bound) as centimetres; larger as millimetres.
UNIT_CENTIMETRES_BELOW = 40.0

_SPACE_TAG = re.compile(rb"SPACE\s*=\s*(LPS|RAS)", re.IGNORECASE)


def find_space(header: bytes) -> str | None:
    """The ``SPACE=LPS`` / ``SPACE=RAS`` tag 3D Slicer writes into mesh headers, if any."""
    match = _SPACE_TAG.search(header)
    return match.group(1).decode("ascii").upper() if match else None


def guess_unit(diag: float, space: str | None) -> tuple[str, str]:
    """Guess the length unit from the bounding-box diagonal; returns (unit, reason)."""
    if space is not None:
        return "mm", f"3D Slicer header (SPACE={space}) means millimetres"
    if diag < UNIT_METRES_BELOW:
        return "m", f"bounding-box diagonal {diag:.3g} is organ-sized only in metres"
    if diag < UNIT_CENTIMETRES_BELOW:
        return "cm", f"bounding-box diagonal {diag:.3g} is organ-sized in centimetres"
    return "mm", f"bounding-box diagonal {diag:.3g} is organ-sized in millimetres"


@dataclass
class MeshReport:
    """Facts about a loaded, cleaned mesh.

    Attributes
    ----------
    vertices, faces : int
        Counts after cleaning (and decimation).
    components : int
        Connected pieces (through shared vertices).
    holes : int
        Boundary loops; 0 for a closed surface.
    non_manifold_edges : int
        Edges shared by more than two faces.
    bounds : (6,) float64
        ``xmin, xmax, ymin, ymax, zmin, zmax`` (pyvista order).
    diagonal : float
        Length of the bounding-box diagonal.
    closed : bool
        No boundary edges.
    volume : float or None
        Signed enclosed volume after orientation (positive = outward normals); None if open.
    flipped : bool
        The file's normals pointed inward and were turned outward.
    unit_guess, unit_reason : str
        ``"mm"``, ``"cm"`` or ``"m"`` and why.
    source_format : str
        E.g. ``"binary PLY"``, ``"legacy VTK 5.1 ascii"``.
    space : str or None
        ``"LPS"`` or ``"RAS"`` from a header tag; None when untagged (taken as LPS).
    welded, dropped_faces, dropped_vertices, reoriented_faces, dropped_components : int
        What cleaning changed.
    decimated_from : int or None
        Vertex count before decimation, when decimated.
    """

    vertices: int
    faces: int
    components: int
    holes: int
    non_manifold_edges: int
    bounds: np.ndarray
    diagonal: float
    closed: bool
    volume: float | None
    flipped: bool
    unit_guess: str
    unit_reason: str
    source_format: str
    space: str | None = None
    welded: int = 0
    dropped_faces: int = 0
    dropped_vertices: int = 0
    reoriented_faces: int = 0
    dropped_components: int = 0
    decimated_from: int | None = None
    notes: list[str] = field(default_factory=list)
    #: Organs of a mesh made from several labels of a label map (``labelmaps.Organ``), in order.
    organs: list = field(default_factory=list)

    def lines(self) -> list[str]:
        """Human-readable report, one fact per line (what ``medideform info`` prints)."""
        b = self.bounds
        out = [
            f"format: {self.source_format}",
            f"vertices: {self.vertices:,}",
            f"faces: {self.faces:,} triangles",
            f"components: {self.components}",
            f"holes (boundary loops): {self.holes}",
            f"non-manifold edges: {self.non_manifold_edges}",
            f"closed: {'yes' if self.closed else 'no'}",
            "volume: " + (f"{self.volume:.6g}" if self.volume is not None else "n/a (open surface)"),
            f"bounds: x [{b[0]:.6g}, {b[1]:.6g}]  y [{b[2]:.6g}, {b[3]:.6g}]  z [{b[4]:.6g}, {b[5]:.6g}]",
            f"diagonal: {self.diagonal:.6g}",
            f"unit guess: {self.unit_guess} ({self.unit_reason})",
            f"space: {self.space or 'untagged (taken as LPS)'}",
            f"normals: {'were inward, flipped outward' if self.flipped else 'outward'}",
        ]
        cleaned = []
        if self.welded:
            cleaned.append(f"welded {self.welded:,} duplicate vertices")
        if self.dropped_vertices:
            cleaned.append(f"dropped {self.dropped_vertices:,} unused vertices")
        if self.dropped_faces:
            cleaned.append(f"dropped {self.dropped_faces:,} degenerate/duplicate faces")
        if self.reoriented_faces:
            cleaned.append(f"re-wound {self.reoriented_faces:,} inconsistent faces")
        if self.dropped_components:
            cleaned.append(f"kept the largest component, dropped {self.dropped_components}")
        if self.decimated_from is not None:
            cleaned.append(f"decimated from {self.decimated_from:,} vertices")
        out.append("cleaning: " + ("; ".join(cleaned) if cleaned else "nothing to fix"))
        for o in self.organs:
            out.append(f"organ: {o.name} (label {o.value}): {o.vertex_stop - o.vertex_start:,} vertices, "
                       f"{o.face_stop - o.face_start:,} faces")
        out.extend(f"note: {n}" for n in self.notes)
        return out
