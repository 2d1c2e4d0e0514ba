"""Label maps in, organ surfaces out: NIfTI, NRRD, Slicer ``.seg.nrrd`` and MetaImage files.

Most organ models start as a segmentation. This module lists the labels of a label map (value,
name, voxel count, volume, bounds) and turns chosen labels into closed triangle surfaces in the
image's physical frame, LPS millimetres, so control points and Slicer markups line up with the
voxels they were placed on.

Reading uses SimpleITK (ITK's readers): one well-kept library that reads all these formats,
applies spacing, origin and the full direction matrix, converts
NIfTI's RAS and NRRD's ``space`` to LPS, reads a layered (4D) ``.seg.nrrd`` as one component per
layer, and can parse a header without reading the voxels, so declared sizes are checked before
anything is allocated. SimpleITK does not read NIfTI-2; those files go to nibabel, the reference
NIfTI library, whose RAS affine is turned into the same LPS frame. Everything native (ITK, VTK's
surface filters) runs in the sandboxed child process the mesh readers use (``_sandbox``), so a
hostile file ends as one line here.

Surfaces: VTK's discrete flying edges on the label's mask padded by one background voxel (so a
label cut by the image border is capped, as Slicer does), windowed-sinc smoothing (a low-pass
filter that barely shrinks), quadric decimation to a vertex budget, then an offset along the
normals that restores the voxel volume exactly (smoothing and decimation lose up to a few percent
on small labels). Measured and tested: volume within 1 % of the voxel volume, centroid within a
quarter voxel of the voxels' centroid.
"""

from __future__ import annotations

import csv
import io
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from medideform import formats
from medideform.errors import MeshLoadError
from medideform.io import _sandbox
from medideform.io.units import FileFrame

__all__ = [
    "LABELMAP_SUFFIXES",
    "DEFAULT_TARGET_VERTICES",
    "Segment",
    "LabelMap",
    "OrganSurface",
    "is_labelmap",
    "read_labelmap",
    "read_label_table",
    "choose_segments",
    "extract_surfaces",
]

#: Suffixes read as label maps (longest first: ``.seg.nrrd`` before ``.nrrd``).
LABELMAP_SUFFIXES = formats.LABELMAP_SUFFIXES
#: Vertices of all chosen organs together: the window plays this many at interactive rates in
#: software OpenGL (about 25 fps at 30k against 9 fps at 100k on 2 cores).
DEFAULT_TARGET_VERTICES = 30_000
#: Smallest per-organ vertex budget (a tiny label still gets a recognisable shape).
MIN_ORGAN_VERTICES = 200
#: Windowed-sinc smoothing of the voxel staircase, (iterations, pass band, upsampling), tried in
#: order until the surface keeps the voxels' volume and centroid (the best is kept otherwise):
#: smooth first, then less smooth, then on a 2x finer copy of the voxels for thin labels.
SMOOTHING_LADDER = ((20, 0.05, 1), (8, 0.3, 1), (10, 0.1, 2), (0, 0.0, 2))
#: What a surface must keep of its voxels (the checks of every surface, with a margin under the
#: 1 % and quarter-voxel promises).
VOLUME_TOLERANCE = 0.005
CENTROID_TOLERANCE_VOXELS = 0.2
#: More distinct values than this is an intensity image, not a label map.
MAX_LABELS = 1000
#: Seconds the sandboxed reader may take (whole CT label maps take a few seconds).
DEFAULT_TIMEOUT = 120.0
#: Share of the sandbox's memory cap the voxel arrays may claim.
VOXEL_MEMORY_SHARE = 0.5

_WORKER = Path(__file__).with_name("_labelmap_worker.py")


def is_labelmap(path: str | Path) -> bool:
    """True when ``path`` has a label-map suffix (``.nii``, ``.nii.gz``, ``.nrrd``, ...)."""
    name = Path(path).name.lower()
    return name.endswith(LABELMAP_SUFFIXES)


@dataclass
class Segment:
    """One label of a label map.

    Attributes
    ----------
    value, layer : int
        Voxel value and layer (``.seg.nrrd`` layers; 0 elsewhere).
    name : str or None
        From the file (Slicer segment names, a NIfTI label table) or a user's table.
    color : (3,) float in 0..1 or None
    voxels : int
    volume_ml : float
        Voxel count times the voxel volume.
    bounds_mm : (6,) float
        ``xmin, xmax, ymin, ymax, zmin, zmax`` of the voxels' outer faces, LPS mm.
    centroid_mm : (3,) float
        Centroid of the voxel centres, LPS mm.
    """

    value: int
    layer: int
    name: str | None
    color: list[float] | None
    voxels: int
    volume_ml: float
    bounds_mm: list[float]
    centroid_mm: list[float]
    voxel_lo: list[int] = field(repr=False, default_factory=list)
    voxel_hi: list[int] = field(repr=False, default_factory=list)

    @property
    def label(self) -> str:
        """The name shown to the user (``label 5`` when the file names none)."""
        return self.name or f"label {self.value}"

    @property
    def slug(self) -> str:
        """A file-name-safe form of the label (``left_lung``)."""
        slug = re.sub(r"[^A-Za-z0-9]+", "_", self.label).strip("_").lower()
        return slug or f"label_{self.value}"


@dataclass
class LabelMap:
    """What a label map holds: its grid and its labels (no voxels kept)."""

    path: Path
    format: str
    size: list[int]
    layers: int
    spacing: list[float]
    origin: list[float]
    direction: list[float]
    segments: list[Segment]
    named_by: str | None

    def lines(self) -> list[str]:
        """``info``'s text: the grid, then one line per label."""
        sx, sy, sz = self.spacing
        out = [
            f"format: {self.format}",
            f"grid: {self.size[0]} x {self.size[1]} x {self.size[2]} voxels of "
            f"{sx:.4g} x {sy:.4g} x {sz:.4g} mm, "
            f"origin ({', '.join(f'{v:.2f}' for v in self.origin)}) mm LPS",
            f"labels: {len(self.segments)}"
            + ("" if self.named_by else " (no names in the file; give a table with --label-names)"),
        ]
        for s in self.segments:
            b = s.bounds_mm
            layer = f" layer {s.layer}" if self.layers > 1 else ""
            out.append(
                f"  {s.value:>4}{layer}  {s.label:<28} {s.voxels:>9,} voxels  "
                f"{s.volume_ml:9.2f} mL  bounds LPS mm x {b[0]:.1f}..{b[1]:.1f} "
                f"y {b[2]:.1f}..{b[3]:.1f} z {b[4]:.1f}..{b[5]:.1f}"
            )
        return out

    def to_json(self) -> dict:
        return {
            "file": str(self.path),
            "format": self.format,
            "size": self.size,
            "layers": self.layers,
            "spacing_mm": self.spacing,
            "origin_mm": self.origin,
            "direction": self.direction,
            "space": "LPS",
            "labels": [
                {
                    "value": s.value,
                    "layer": s.layer,
                    "name": s.label,
                    "color": s.color,
                    "voxels": s.voxels,
                    "volume_ml": s.volume_ml,
                    "bounds_mm": s.bounds_mm,
                    "centroid_mm": s.centroid_mm,
                }
                for s in self.segments
            ],
        }


@dataclass
class OrganSurface:
    """A closed triangle surface of one label, LPS mm."""

    segment: Segment
    points: np.ndarray
    faces: np.ndarray


def _short(path: Path) -> str:
    return " ".join(path.name.split())[:120]


def _check_input(path: Path) -> None:
    name = _short(path)
    if not path.exists():
        raise MeshLoadError(f"no such file: {name}")
    if not path.is_file():
        raise MeshLoadError(f"{name} is not a regular file")
    if path.stat().st_size == 0:
        raise MeshLoadError(f"{name} is empty (0 bytes)")
    if path.name.lower().endswith(".mhd"):
        # A MetaImage header names its voxel file; it must be a regular file beside it.
        text = path.read_bytes()[:65536].decode("latin-1")
        m = re.search(r"(?im)^\s*ElementDataFile\s*=\s*(.+?)\s*$", text)
        if m and m.group(1) not in ("LOCAL", "LIST") and "%" not in m.group(1):
            data = (path.parent / m.group(1)).resolve()
            if not data.is_file():
                raise MeshLoadError(f"{name} names its voxel file {m.group(1)!r}, which is missing")


def _run(job: dict, path: Path, what: str, timeout: float, outputs: tuple[str, ...] = ()):
    size = path.stat().st_size
    limit = _sandbox.memory_limit(size)
    job = dict(
        job,
        path=str(path.resolve()),
        max_bytes=int(limit * VOXEL_MEMORY_SHARE),
        max_labels=MAX_LABELS,
    )
    return _sandbox.run(
        job, what=what, timeout=timeout, outputs=outputs, input_bytes=size, worker=_WORKER
    )


def read_labelmap(
    path: str | Path, *, label_table: str | Path | None = None, timeout: float = DEFAULT_TIMEOUT
) -> LabelMap:
    """List the labels of a label map.

    Parameters
    ----------
    path : label map file (see ``LABELMAP_SUFFIXES``)
    label_table : optional CSV (``value,name[,r,g,b]``) or Slicer colour table
        (``value name r g b a``); its names replace the file's.
    timeout : seconds the sandboxed reader may take.

    Raises
    ------
    MeshLoadError
        One line for a missing, corrupt, oversized or non-label file.
    """
    path = Path(path)
    _check_input(path)
    table = read_label_table(label_table) if label_table is not None else {}
    result, _ = _run({"task": "labelmap_info"}, path, f"reading {_short(path)}", timeout)
    segments = [Segment(**s) for s in result["segments"]]
    for s in segments:
        if s.value in table:
            s.name, s.color = table[s.value]
    if not segments:
        raise MeshLoadError(f"{_short(path)} holds no labels (every voxel is 0)")
    g = result["geometry"]
    return LabelMap(
        path=path,
        format=result["format"],
        size=list(result["size"]),
        layers=int(result["layers"]),
        spacing=g["spacing"],
        origin=g["origin"],
        direction=g["direction"],
        segments=segments,
        named_by="table" if table else result.get("named_by"),
    )


def read_label_table(path: str | Path) -> dict[int, tuple[str, list[float] | None]]:
    """Names (and colours) of label values from a user's table.

    Accepts a CSV with a ``value,name`` header (optional ``r,g,b`` in 0..1 or 0..255), or a 3D
    Slicer / ITK-SNAP colour table (``value name r g b [a]`` per line, ``#`` comments).
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig", errors="replace")
    except OSError as exc:
        raise MeshLoadError(
            f"cannot read the label table {_short(path)}: {exc.strerror or exc}"
        ) from None
    table: dict[int, tuple[str, list[float] | None]] = {}
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    if lines and "," in lines[0]:
        rows = list(csv.reader(io.StringIO("\n".join(lines))))
        header = [h.strip().lower() for h in rows[0]]
        start = 1 if "value" in header or "name" in header else 0
        vi = header.index("value") if "value" in header else 0
        ni = header.index("name") if "name" in header else 1
        for row in rows[start:]:
            _table_row(table, row, vi, ni, path)
    else:
        for ln in lines:
            parts = ln.split()
            _table_row(table, parts, 0, 1, path)
    if not table:
        raise MeshLoadError(
            f"the label table {_short(path)} names no labels (expected 'value,name' rows)"
        )
    return table


def _table_row(table: dict, row: list[str], vi: int, ni: int, path: Path) -> None:
    try:
        value = int(row[vi])
        name = row[ni].strip()
    except (ValueError, IndexError):
        raise MeshLoadError(
            f"the label table {_short(path)} has a malformed row: {' '.join(row)[:60]!r}"
        ) from None
    color = None
    rest = [c for k, c in enumerate(row) if k not in (vi, ni)]
    try:
        rgb = [float(c) for c in rest[:3]]
        if len(rgb) == 3:
            color = [c / 255.0 for c in rgb] if max(rgb) > 1.0 else rgb
    except ValueError:
        color = None
    table[value] = (name, color)


def choose_segments(labelmap: LabelMap, wanted: list[str] | None) -> list[Segment]:
    """The segments named by ``wanted`` (names, case-insensitive, or values), in that order.

    With nothing wanted, a label map of one label gives it; one of several labels is refused
    with a line saying how to choose.
    """
    segs = labelmap.segments
    name = _short(labelmap.path)
    if not wanted:
        if len(segs) == 1:
            return list(segs)
        shown = ", ".join(f"{s.value} {s.label}" for s in segs[:6]) + (
            ", ..." if len(segs) > 6 else ""
        )
        raise MeshLoadError(
            f"{name} holds {len(segs)} labels ({shown}); choose with --label NAME|VALUE "
            f"(all of them: `medideform info {name}`)"
        )
    chosen: list[Segment] = []
    for item in wanted:
        key = str(item).strip()
        hits = [s for s in segs if s.label.lower() == key.lower()]
        if not hits and re.fullmatch(r"-?\d+", key):
            hits = [s for s in segs if s.value == int(key)]
        if not hits:
            raise MeshLoadError(
                f"{name} has no label {key!r}; it has: "
                + ", ".join(f"{s.value} {s.label}" for s in segs[:12])
            )
        if len(hits) > 1:
            raise MeshLoadError(
                f"label {key!r} is in {len(hits)} layers of {name}; choose it by name: "
                + ", ".join(h.label for h in hits)
            )
        if hits[0] not in chosen:
            chosen.append(hits[0])
    return chosen


def extract_surfaces(
    labelmap: LabelMap,
    segments: list[Segment],
    *,
    target_vertices: int | None = DEFAULT_TARGET_VERTICES,
    timeout: float = DEFAULT_TIMEOUT,
) -> list[OrganSurface]:
    """Closed surfaces of ``segments`` (LPS mm), sharing ``target_vertices`` by surface size."""
    if target_vertices is not None and int(target_vertices) < MIN_ORGAN_VERTICES * len(segments):
        raise MeshLoadError(
            f"--target-vertices {target_vertices}: give at least "
            f"{MIN_ORGAN_VERTICES * len(segments)} for {len(segments)} organ(s)"
        )
    job_segments = [
        {
            "value": s.value,
            "layer": s.layer,
            "voxels": s.voxels,
            "voxel_lo": s.voxel_lo,
            "voxel_hi": s.voxel_hi,
        }
        for s in segments
    ]
    outputs = tuple(f"{kind}_{k}" for k in range(len(segments)) for kind in ("points", "faces"))
    _, arrays = _run(
        {
            "task": "labelmap_surfaces",
            "segments": job_segments,
            "target_vertices": int(target_vertices or 0),
            "min_vertices": MIN_ORGAN_VERTICES,
            "smoothing_ladder": SMOOTHING_LADDER,
            "volume_tolerance": VOLUME_TOLERANCE,
            "centroid_tolerance_voxels": CENTROID_TOLERANCE_VOXELS,
        },
        labelmap.path,
        f"making surfaces from {_short(labelmap.path)}",
        timeout,
        outputs,
    )
    return [
        OrganSurface(
            s,
            arrays[f"points_{k}"].astype(np.float64).reshape(-1, 3),
            arrays[f"faces_{k}"].astype(np.int64).reshape(-1, 3),
        )
        for k, s in enumerate(segments)
    ]


@dataclass(frozen=True)
class Organ:
    """One organ of a multi-organ mesh: its label and its vertex/face ranges in the mesh."""

    name: str
    value: int
    vertex_start: int
    vertex_stop: int
    face_start: int
    face_stop: int
    color: tuple[float, float, float] | None = None

    @property
    def slug(self) -> str:
        slug = re.sub(r"[^A-Za-z0-9]+", "_", self.name).strip("_").lower()
        return slug or f"label_{self.value}"

    def to_json(self) -> dict:
        return {
            "name": self.name,
            "value": self.value,
            "vertices": [self.vertex_start, self.vertex_stop],
            "faces": [self.face_start, self.face_stop],
            "color": None if self.color is None else list(self.color),
        }


def load_labelmap_mesh(
    path: str | Path,
    *,
    labels: list[str] | None = None,
    target_vertices: int | None = DEFAULT_TARGET_VERTICES,
    label_table: str | Path | None = None,
    keep: str = "all",
    timeout: float = DEFAULT_TIMEOUT,
):
    """The chosen labels of a label map as one mesh of several organs (``LoadedMesh``).

    Each organ is cleaned on its own (so organs that touch are never welded together) and then
    appended; ``report.organs`` gives each organ's vertex and face ranges, so exports can write
    one file per organ and the window can colour them apart.
    """
    from medideform.io import _mesh_parsers as parsers
    from medideform.io import meshes

    path = Path(path)
    lm = read_labelmap(path, label_table=label_table, timeout=timeout)
    chosen = choose_segments(lm, labels)
    surfaces = extract_surfaces(lm, chosen, target_vertices=target_vertices, timeout=timeout)
    all_p, all_f, organs = [], [], []
    nv = nf = 0
    for surf in surfaces:
        raw = parsers.triangles_raw(surf.points, surf.faces, lm.format)
        # Already LPS mm: the image's spacing is in millimetres and ITK turned its frame to LPS.
        choice = meshes._FrameChoice(unit="mm", space="LPS")
        p, f, _ = meshes._clean(raw, f"{_short(path)} ({surf.segment.label})", keep, choice)
        color = tuple(surf.segment.color) if surf.segment.color else None
        organs.append(
            Organ(surf.segment.label, surf.segment.value, nv, nv + len(p), nf, nf + len(f), color)
        )
        all_p.append(p)
        all_f.append(f + nv)
        nv += len(p)
        nf += len(f)
    points = np.concatenate(all_p)
    faces = np.concatenate(all_f)
    choice = meshes._FrameChoice(unit="mm", space="LPS")
    choice.frame = FileFrame("mm", "LPS")
    choice.unit_source = choice.space_source = "label map"
    choice.unit_reason = "a label map's spacing is in millimetres"
    report = meshes._report(
        points, faces, f"{lm.format}: " + ", ".join(o.name for o in organs), choice
    )
    report.organs = organs
    report.notes.append(
        f"surfaces from {len(organs)} label(s) of a {lm.size[0]}x{lm.size[1]}x{lm.size[2]} "
        "label map; "
        "volumes match the voxels' within 1 %"
    )
    return meshes.LoadedMesh(points, faces, report, path, FileFrame("mm", "LPS"))
