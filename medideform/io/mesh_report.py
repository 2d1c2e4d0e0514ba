"""What the loader found and did to a mesh: counts, topology, orientation, its unit and space.

Every length here is in millimetres and every coordinate in LPS: the loader converted the file
(see ``medideform.io.units``); ``unit`` and ``space`` say what the file itself holds.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from medideform.io.units import find_space, guess_unit, unit_notice  # noqa: F401 - re-exported

#: Millilitres per cubic millimetre.
ML_PER_MM3 = 1e-3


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
        ``xmin, xmax, ymin, ymax, zmin, zmax`` (pyvista order), LPS millimetres.
    diagonal : float
        Length of the bounding-box diagonal in mm.
    closed : bool
        No boundary edges.
    volume : float or None
        Signed enclosed volume in mm^3 after orientation (positive = outward normals); None if
        open.
    flipped : bool
        The file's normals pointed inward and were turned outward.
    unit, unit_reason : str
        The file's unit (``"mm"``, ``"cm"`` or ``"m"``; converted to mm on load) and why.
    source_format : str
        E.g. ``"binary PLY"``, ``"legacy VTK 5.1 ascii"``.
    space : str
        The file's patient space, ``"LPS"`` or ``"RAS"`` (converted to LPS on load).
    unit_source, space_source : str
        How they were decided: ``"option"``, ``"file tag"``, ``"Slicer tag"`` (unit only),
        ``"guess"`` (unit only) or ``"untagged"`` (space only: taken as LPS).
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
    unit: str
    unit_reason: str
    source_format: str
    space: str = "LPS"
    unit_source: str = "guess"
    space_source: str = "untagged"
    welded: int = 0
    dropped_faces: int = 0
    dropped_vertices: int = 0
    reoriented_faces: int = 0
    dropped_components: int = 0
    decimated_from: int | None = None
    notes: list[str] = field(default_factory=list)
    #: Organs of a mesh made from several labels of a label map (``labelmaps.Organ``), in order.
    organs: list = field(default_factory=list)

    @property
    def unit_guess(self) -> str:
        """The file's unit (the name older callers used)."""
        return self.unit

    @property
    def size_mm(self) -> np.ndarray:
        """(3,) extent of the bounding box along x, y, z in mm."""
        b = self.bounds
        return np.array([b[1] - b[0], b[3] - b[2], b[5] - b[4]])

    def notice(self, name: str) -> str | None:
        """The one-line announcement of a guessed unit other than mm, else None."""
        return unit_notice(name, self.unit, self.unit_source, self.unit_reason)

    def lines(self) -> list[str]:
        """Human-readable report, one fact per line (what ``medideform info`` prints).

        Lengths in mm and volumes in mL (and mm^3), coordinates in LPS, whatever the file held.
        """
        b = self.bounds
        sx, sy, sz = self.size_mm
        unit = f"file unit: {self.unit} ({self.unit_reason})"
        if self.unit_source == "guess":
            unit = (
                f"file unit: {self.unit} (guessed: {self.unit_reason}; "
                "give --unit mm|cm|m to override)"
            )
        if self.unit != "mm":
            unit += "; converted to mm"
        space = {
            "option": "as given, e.g. by the session file",
            "file tag": f"SPACE={self.space} tag",
            "untagged": "untagged, taken as LPS",
        }.get(self.space_source, self.space_source)
        space_line = f"file space: {self.space} ({space})" + (
            "; converted to LPS" if self.space != "LPS" else ""
        )
        volume = (
            f"volume: {self.volume * ML_PER_MM3:.6g} mL ({self.volume:.6g} mm^3)"
            if self.volume is not None
            else "volume: n/a (open surface)"
        )
        out = [
            f"format: {self.source_format}",
            unit,
            space_line,
            f"vertices: {self.vertices:,}",
            f"faces: {self.faces:,} triangles",
            f"components: {self.components}",
            f"holes (boundary loops): {self.holes}",
            f"non-manifold edges: {self.non_manifold_edges}",
            f"closed: {'yes' if self.closed else 'no'}",
            volume,
            f"bounds (LPS mm): x [{b[0]:.6g}, {b[1]:.6g}]  y [{b[2]:.6g}, {b[3]:.6g}]  z "
            f"[{b[4]:.6g}, {b[5]:.6g}]",
            f"size: {sx:.4g} x {sy:.4g} x {sz:.4g} mm",
            f"diagonal: {self.diagonal:.6g} mm",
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
            out.append(
                f"organ: {o.name} (label {o.value}): {o.vertex_stop - o.vertex_start:,} vertices, "
                f"{o.face_stop - o.face_start:,} faces"
            )
        out.extend(f"note: {n}" for n in self.notes)
        return out
