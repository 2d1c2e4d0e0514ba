"""Sandboxed label-map work: run as a child process, never imported by the program.

ITK's image readers and VTK's surface filters are native code that can crash or allocate without
bound on a corrupt header, so ``medideform.io.labelmaps`` runs them here, in a fresh interpreter
with the same memory cap and timeout as the mesh readers (``medideform.io._sandbox``). Protocol:
``python _labelmap_worker.py JOBDIR``, with ``JOBDIR/job.json`` saying what to do; the worker
writes ``result.json`` and plain ``.npy`` arrays, or ``error.json`` with a one-line message.

Geometry follows ITK: a voxel index ``ijk`` (x fastest) lies at the physical point
``origin + D @ (spacing * ijk)`` in LPS millimetres, where ``D`` is the direction matrix. ITK
converts NIfTI's RAS and NRRD's ``space`` to that frame when it reads the file, so everything
returned here is LPS mm.
"""

from __future__ import annotations

import gzip
import json
import os
import re
import struct
import sys

import numpy as np

try:
    import resource
except ImportError:  # not on Windows; the timeout still applies there
    resource = None

#: NIfTI header sizes (NIfTI-1, NIfTI-2) and the extension codes that carry label names.
NIFTI1_HEADER = 348
NIFTI2_HEADER = 540
#: Bytes of a NIfTI file's start read to find its header extensions (label tables are small).
NIFTI_EXTENSION_SCAN = 8 << 20


def _limit_resources(memory_bytes: int) -> None:
    if resource is None:
        return
    resource.setrlimit(resource.RLIMIT_AS, (memory_bytes, memory_bytes))
    resource.setrlimit(resource.RLIMIT_CORE, (0, 0))


def _fail(jobdir: str, message: str) -> int:
    with open(os.path.join(jobdir, "error.json"), "w", encoding="utf-8") as fh:
        json.dump({"message": " ".join(str(message).split())[:300]}, fh)
    return 3


def _save(jobdir: str, name: str, array) -> None:
    import numpy as np

    np.save(os.path.join(jobdir, name + ".npy"), np.ascontiguousarray(array), allow_pickle=False)


def _done(jobdir: str, result: dict) -> int:
    with open(os.path.join(jobdir, "result.json"), "w", encoding="utf-8") as fh:
        json.dump(result, fh)
    return 0


# ---------------------------------------------------------------------------- reading
class Diagnosed(Exception):
    """A failure with a message for the user."""


def _header(path: str, max_bytes: int):
    """ITK's header of ``path`` (no pixels read), checked before anything is allocated."""
    import SimpleITK as sitk

    reader = sitk.ImageFileReader()
    reader.SetFileName(path)
    try:
        reader.ReadImageInformation()
    except RuntimeError as exc:
        raise Diagnosed(
            f"the image reader could not parse the header ({_itk_reason(exc)})"
        ) from None
    dim = reader.GetDimension()
    size = list(reader.GetSize())
    comps = int(reader.GetNumberOfComponents())
    if dim == 4 and size[3] >= 1:
        # A 4D NRRD whose first axis is a 'list' comes in as components; a true 4D series does not.
        raise Diagnosed(
            f"is a 4D image ({'x'.join(map(str, size))}); give one 3D label map "
            "(or a layered Slicer .seg.nrrd)"
        )
    if dim != 3:
        raise Diagnosed(f"is a {dim}D image; a label map must be 3D")
    if min(size) < 1:
        raise Diagnosed(f"declares an empty image ({'x'.join(map(str, size))} voxels)")
    voxels = size[0] * size[1] * size[2]
    need = voxels * comps * 8  # the label array plus int64 work arrays, per component
    if need > max_bytes:
        raise Diagnosed(
            f"declares {size[0]}x{size[1]}x{size[2]} voxels x {comps} layer(s), needing about "
            f"{need / 1e9:.1f} GB, more than the loader allows ({max_bytes / 1e9:.1f} GB)"
        )
    return reader, size, comps


def _read(path: str, max_bytes: int):
    """(K, J, I, L) integer labels, geometry, metadata and layer count of a label map."""
    try:
        reader, _size, comps = _header(path, max_bytes)
    except Diagnosed:
        if _nifti_version(path) == 2:
            # ITK's NIfTI reader in SimpleITK does not take NIfTI-2; nibabel does.
            return _read_nifti2(path, max_bytes)
        raise
    arr, geometry = _labels_array(reader)
    return arr, geometry, _metadata(reader), comps


def _nifti_version(path: str) -> int | None:
    opener = gzip.open if path.lower().endswith(".gz") else open
    try:
        with opener(path, "rb") as fh:
            head = fh.read(4)
    except Exception:  # noqa: BLE001 - zlib.error, OSError, EOFError: not a readable NIfTI
        return None
    if len(head) < 4:
        return None
    for endian in "<>":
        size = struct.unpack(endian + "i", head)[0]
        if size == NIFTI2_HEADER:
            return 2
        if size == NIFTI1_HEADER:
            return 1
    return None


def _read_nifti2(path: str, max_bytes: int):
    import nibabel as nib

    try:
        img = nib.load(path)
    except Exception as exc:  # noqa: BLE001 - nibabel raises many types on a corrupt header
        raise Diagnosed(
            f"the NIfTI-2 header could not be parsed ({' '.join(str(exc).split())[:120]})"
        ) from None
    shape = tuple(int(n) for n in img.shape)
    if len(shape) != 3:
        raise Diagnosed(f"is a {len(shape)}D image; a label map must be 3D")
    need = int(np.prod(shape, dtype=np.float64)) * 8
    if need > max_bytes:
        raise Diagnosed(
            f"declares {'x'.join(map(str, shape))} voxels, needing about {need / 1e9:.1f} GB, "
            f"more than the loader allows ({max_bytes / 1e9:.1f} GB)"
        )
    data = np.asanyarray(img.dataobj)
    if not np.issubdtype(data.dtype, np.integer):
        if not np.all(np.isfinite(data)) or np.any(data != np.round(data)):
            raise Diagnosed("holds non-integer voxel values: an intensity image, not a label map")
        data = data.astype(np.int64)
    lps = np.diag([-1.0, -1.0, 1.0]) @ img.affine[:3, :4]  # NIfTI's world frame is RAS
    spacing = np.linalg.norm(lps[:, :3], axis=0)
    if np.any(spacing <= 0) or not np.all(np.isfinite(lps)):
        raise Diagnosed("has an invalid voxel-to-world transform")
    geometry = {
        "origin": lps[:, 3].tolist(),
        "spacing": spacing.tolist(),
        "direction": (lps[:, :3] / spacing).ravel().tolist(),
    }
    arr = np.ascontiguousarray(data.transpose(2, 1, 0))[..., None]
    return arr, geometry, {"nifti_type": "2"}, 1


def _itk_reason(exc: Exception) -> str:
    text = " ".join(str(exc).split())
    match = re.search(r"(?:Description|description):\s*(.+)", text)
    return (match.group(1) if match else text)[:160]


def _labels_array(reader):
    """(K, J, I, L) integer labels (L layers), and the geometry."""
    import numpy as np
    import SimpleITK as sitk

    try:
        image = reader.Execute()
    except RuntimeError as exc:
        raise Diagnosed(f"its voxels could not be read ({_itk_reason(exc)})") from None
    arr = sitk.GetArrayFromImage(image)
    if arr.ndim == 3:
        arr = arr[..., None]
    if not np.issubdtype(arr.dtype, np.integer):
        finite = np.isfinite(arr)
        if not finite.all() or np.any(arr != np.round(arr)):
            raise Diagnosed("holds non-integer voxel values: an intensity image, not a label map")
        arr = arr.astype(np.int64)
    geometry = {
        "origin": list(image.GetOrigin()),
        "spacing": list(image.GetSpacing()),
        "direction": list(image.GetDirection()),
    }
    if min(geometry["spacing"]) <= 0 or not all(np.isfinite(geometry["spacing"])):
        raise Diagnosed(f"has an invalid voxel spacing {geometry['spacing']}")
    d = np.asarray(geometry["direction"], dtype=np.float64).reshape(3, 3)
    if not np.all(np.isfinite(d)) or abs(abs(np.linalg.det(d)) - 1.0) > 1e-3:
        raise Diagnosed("has a direction matrix that is not a rotation; the file is corrupt")
    return np.asarray(arr), geometry


def _metadata(reader) -> dict[str, str]:
    out = {}
    for key in reader.GetMetaDataKeys():
        try:
            out[key] = reader.GetMetaData(key)
        except RuntimeError:
            continue
    return out


def _nifti_label_table(path: str) -> dict[int, dict]:
    """Label names stored in a NIfTI header extension (TotalSegmentator's Caret XML table)."""
    opener = gzip.open if path.lower().endswith(".gz") else open
    try:
        with opener(path, "rb") as fh:
            head = fh.read(NIFTI_EXTENSION_SCAN)
    except Exception:  # noqa: BLE001 - zlib.error, OSError, EOFError: no readable table
        return {}
    if len(head) < NIFTI1_HEADER + 4:
        return {}
    first = struct.unpack("<i", head[:4])[0]
    endian = "<" if first in (NIFTI1_HEADER, NIFTI2_HEADER) else ">"
    hsize = struct.unpack(endian + "i", head[:4])[0]
    if hsize not in (NIFTI1_HEADER, NIFTI2_HEADER):
        return {}
    off = hsize
    if head[off : off + 1] != b"\x01":
        return {}
    off += 4
    table: dict[int, dict] = {}
    while off + 8 <= len(head):
        esize, _ecode = struct.unpack(endian + "ii", head[off : off + 8])
        if esize < 8 or off + esize > len(head):
            break
        table.update(_caret_labels(head[off + 8 : off + esize]))
        off += esize
    return table


_CARET_LABEL = re.compile(
    rb'<Label\s+Key="(\d+)"(?:\s+Red="([\d.]+)"\s+Green="([\d.]+)"\s+Blue="([\d.]+)")?[^>]*>'
    rb"\s*(?:<!\[CDATA\[(.*?)\]\]>|([^<]*))\s*</Label>",
    re.S,
)


def _caret_labels(data: bytes) -> dict[int, dict]:
    out = {}
    for m in _CARET_LABEL.finditer(data):
        name = (
            (m.group(5) if m.group(5) is not None else m.group(6) or b"")
            .decode("utf-8", "replace")
            .strip()
        )
        color = [float(m.group(k)) for k in (2, 3, 4)] if m.group(2) else None
        if name:
            out[int(m.group(1))] = {"name": name, "color": color}
    return out


def _slicer_segments(meta: dict[str, str]) -> dict[tuple[int, int], dict]:
    """(layer, value) -> name/colour from a Slicer .seg.nrrd header."""
    out = {}
    indices = sorted(
        {int(m.group(1)) for k in meta if (m := re.match(r"Segment(\d+)_LabelValue$", k))}
    )
    for i in indices:
        try:
            value = int(meta[f"Segment{i}_LabelValue"])
            layer = int(meta.get(f"Segment{i}_Layer", "0") or 0)
        except ValueError:
            continue
        color = None
        try:
            c = [float(v) for v in meta.get(f"Segment{i}_Color", "").split()]
            color = c if len(c) == 3 else None
        except ValueError:
            pass
        name = meta.get(f"Segment{i}_Name", "").strip() or f"Segment {value}"
        out[(layer, value)] = {"name": name, "color": color}
    return out


# ---------------------------------------------------------------------------- info
def _corners_physical(lo, hi, geometry):
    """Physical (LPS mm) bounds of the voxel box lo..hi (inclusive indices, i j k)."""
    import numpy as np

    o = np.asarray(geometry["origin"])
    s = np.asarray(geometry["spacing"])
    d = np.asarray(geometry["direction"]).reshape(3, 3)
    a = np.asarray(lo, dtype=np.float64) - 0.5
    b = np.asarray(hi, dtype=np.float64) + 0.5
    corners = np.array(
        [[x, y, z] for x in (a[0], b[0]) for y in (a[1], b[1]) for z in (a[2], b[2])]
    )
    phys = o + (corners * s) @ d.T
    return np.column_stack([phys.min(0), phys.max(0)]).ravel().tolist()


def _info(jobdir: str, job: dict) -> int:
    import numpy as np

    path = job["path"]
    arr, geometry, meta, comps = _read(path, int(job["max_bytes"]))
    size = [int(arr.shape[2]), int(arr.shape[1]), int(arr.shape[0])]
    slicer = _slicer_segments(meta)
    nifti = _nifti_label_table(path) if re.search(r"\.nii(\.gz)?$", path, re.I) else {}
    o = np.asarray(geometry["origin"])
    s = np.asarray(geometry["spacing"])
    d = np.asarray(geometry["direction"]).reshape(3, 3)
    voxel_ml = float(np.prod(s)) / 1000.0
    segments = []
    max_labels = int(job["max_labels"])
    for layer in range(arr.shape[3]):
        lab = arr[..., layer]
        values, counts = np.unique(lab, return_counts=True)
        keep = values != 0
        values, counts = values[keep], counts[keep]
        if len(segments) + len(values) > max_labels:
            raise Diagnosed(
                f"holds more than {max_labels} labels; it is probably an intensity image, "
                "not a label map"
            )
        if len(values) == 0:
            continue
        # One pass per axis: index sums and extents per label (no per-label loop over voxels).
        inv = np.searchsorted(values, lab[lab != 0])
        kji = np.nonzero(lab != 0)
        ijk = [kji[2], kji[1], kji[0]]
        sums = np.stack([np.bincount(inv, weights=c, minlength=len(values)) for c in ijk], axis=1)
        los = np.stack([_group_min(inv, c, len(values)) for c in ijk], axis=1)
        his = np.stack([-_group_min(inv, -c, len(values)) for c in ijk], axis=1)
        for k, (value, count) in enumerate(zip(values.tolist(), counts.tolist(), strict=True)):
            centroid = o + d @ (s * (sums[k] / count))
            named = slicer.get((layer, int(value))) or (
                nifti.get(int(value)) if layer == 0 else None
            )
            segments.append(
                {
                    "value": int(value),
                    "layer": layer,
                    "name": named["name"] if named else None,
                    "color": named["color"] if named else None,
                    "voxels": int(count),
                    "volume_ml": count * voxel_ml,
                    "bounds_mm": _corners_physical(los[k], his[k], geometry),
                    "centroid_mm": centroid.tolist(),
                    "voxel_lo": los[k].tolist(),
                    "voxel_hi": his[k].tolist(),
                }
            )
    fmt = _format_name(path, meta, comps)
    return _done(
        jobdir,
        {
            "size": size,
            "layers": int(arr.shape[3]),
            "geometry": geometry,
            "segments": segments,
            "format": fmt,
            "named_by": "slicer" if slicer else ("nifti" if nifti else None),
        },
    )


def _group_min(groups, values, n):
    import numpy as np

    out = np.full(n, np.iinfo(np.int64).max, dtype=np.int64)
    np.minimum.at(out, groups, values.astype(np.int64))
    return out


def _format_name(path: str, meta: dict[str, str], comps: int) -> str:
    low = path.lower()
    if low.endswith(".seg.nrrd"):
        return f"3D Slicer segmentation ({comps} layer{'s' if comps > 1 else ''})"
    if low.endswith(".nrrd"):
        return "NRRD label volume"
    if re.search(r"\.nii(\.gz)?$", low):
        kind = meta.get("nifti_type", "")
        return {"1": "NIfTI-1", "2": "NIfTI-2"}.get(kind, "NIfTI") + " label map"
    if low.endswith((".mha", ".mhd")):
        return "MetaImage label map"
    return "label map"


# ---------------------------------------------------------------------------- surfaces
def _surfaces(jobdir: str, job: dict) -> int:

    path = job["path"]
    arr, geometry, _meta, _comps = _read(path, int(job["max_bytes"]))
    o = np.asarray(geometry["origin"])
    s = np.asarray(geometry["spacing"])
    d = np.asarray(geometry["direction"]).reshape(3, 3)
    blocks = []
    for seg in job["segments"]:
        lab = arr[..., int(seg["layer"])]
        lo = np.asarray(seg["voxel_lo"], dtype=np.int64)
        hi = np.asarray(seg["voxel_hi"], dtype=np.int64)
        blocks.append(
            (lo, lab[lo[2] : hi[2] + 1, lo[1] : hi[1] + 1, lo[0] : hi[0] + 1] == int(seg["value"]))
        )
    budgets = _budgets(
        [b for _, b in blocks], s, job.get("target_vertices"), int(job["min_vertices"])
    )
    vtol, ctol = job["volume_tolerance"], job["centroid_tolerance_voxels"]
    result = []
    for n, (seg, (lo, sub), budget) in enumerate(
        zip(job["segments"], blocks, budgets, strict=True)
    ):
        # One voxel of background all round: the surface closes where the label meets the
        # image border (Slicer caps it the same way) and flying edges sees both sides.
        mask = np.pad(sub, 1).astype(np.uint8)
        target_mm3 = float(seg["voxels"]) * float(np.prod(s))
        # The voxels' centroid in the padded block's frame (mm along the index axes).
        kk, jj, ii = np.nonzero(mask)
        want_centroid = np.array([ii.mean(), jj.mean(), kk.mean()]) * s

        def score(pts, tris, target_mm3=target_mm3, want_centroid=want_centroid):
            vol, cen = _volume_centroid(pts, tris)
            return max(
                abs(abs(vol) / target_mm3 - 1.0) / vtol,
                float(np.max(np.abs(cen - want_centroid) / s)) / ctol,
            )

        # Choose the smoothest surface that keeps the voxels' volume and centroid (undecimated:
        # cheap), then decimate that one once, and keep the decimated surface if it still does.
        best = None
        for level, (iterations, pass_band, up) in enumerate(job["smoothing_ladder"]):
            grid = mask
            if up > 1:
                # Thin labels (ribs one voxel wide) lose most of their volume to a smoothed iso
                # surface; on a finer copy of the voxels the surface hugs the voxel faces.
                grid = np.pad(sub.repeat(up, 0).repeat(up, 1).repeat(up, 2), 1).astype(np.uint8)
            pts, tris = _extract(grid, s / up, iterations, pass_band)
            if len(tris) == 0 or not _closed(tris):
                continue
            if up > 1:  # back to the padded block's frame (one coarse voxel of padding)
                pts = pts + s * (up - 1) / (2.0 * up)
            pts = _match_volume(pts, tris, target_mm3, max_offset=0.5 * float(s.min()))
            sc = score(pts, tris)
            if best is None or sc < best[0]:
                best = (sc, pts, tris, level)
            if sc <= 1.0:
                break
        if best is None:
            raise Diagnosed(f"label {seg['value']} gave no closed surface")
        sc, pts, tris, level = best
        if budget and len(pts) > budget:
            dp, dt = _decimate(pts, tris, budget)
            if len(dt) and _closed(dt):
                dp = _match_volume(dp, dt, target_mm3, max_offset=0.5 * float(s.min()))
                if score(dp, dt) <= max(1.0, sc):
                    pts, tris = dp, dt
        ijk_scaled = pts + (lo - 1) * s  # back to the whole image's index frame, in mm
        phys = o + ijk_scaled @ d.T
        if np.linalg.det(d) < 0:
            tris = tris[:, ::-1]  # a mirrored frame turns the winding; keep normals outward
        _save(jobdir, f"points_{n}", phys)
        _save(jobdir, f"faces_{n}", tris.astype(np.int64))
        result.append(
            {"vertices": int(len(phys)), "faces": int(len(tris)), "smoothing_level": level}
        )
    return _done(jobdir, {"surfaces": result})


def _budgets(blocks, spacing, total, minimum: int) -> list[int]:
    """Each organ's share of the vertex budget, in proportion to its unsmoothed surface's size
    (thin labels such as ribs have far more surface per voxel than a lung)."""
    if not total:
        return [0] * len(blocks)
    raw = [max(len(_extract(np.pad(b, 1).astype(np.uint8), spacing, 0, 0.0)[0]), 1) for b in blocks]
    return [max(minimum, int(total * r / sum(raw))) for r in raw]


def _closed(tris) -> bool:
    """Every edge is shared by exactly two triangles, in opposite directions."""
    import numpy as np

    t = np.asarray(tris, dtype=np.int64)
    a, b = t.reshape(-1), np.roll(t, -1, axis=1).reshape(-1)
    n = int(t.max()) + 1
    _, counts = np.unique(np.minimum(a, b) * n + np.maximum(a, b), return_counts=True)
    directed = np.unique(a * n + b).size == a.size
    return bool(np.all(counts == 2) and directed)


def _volume_centroid(points, tris):
    """Signed enclosed volume and volume centroid of a closed triangle surface."""
    import numpy as np

    a, b, c = points[tris[:, 0]], points[tris[:, 1]], points[tris[:, 2]]
    vt = np.einsum("ij,ij->i", a, np.cross(b, c)) / 6.0
    vol = float(vt.sum())
    if vol == 0:
        return 0.0, points.mean(axis=0)
    return vol, (vt[:, None] * (a + b + c)).sum(axis=0) / (4.0 * vol)


def _extract(mask, spacing, iterations: int, pass_band: float):
    """Closed, smoothed triangle surface of a binary mask, in index-frame mm."""
    import numpy as np
    from vtkmodules.util.numpy_support import numpy_to_vtk, vtk_to_numpy
    from vtkmodules.vtkCommonDataModel import vtkImageData
    from vtkmodules.vtkFiltersCore import vtkTriangleFilter, vtkWindowedSincPolyDataFilter
    from vtkmodules.vtkFiltersGeneral import vtkDiscreteFlyingEdges3D

    img = vtkImageData()
    nk, nj, ni = mask.shape
    img.SetDimensions(ni, nj, nk)
    img.SetSpacing(*[float(v) for v in spacing])
    img.GetPointData().SetScalars(numpy_to_vtk(mask.ravel(), deep=True))
    fe = vtkDiscreteFlyingEdges3D()
    fe.SetInputData(img)
    fe.SetValue(0, 1)
    fe.ComputeNormalsOff()
    fe.ComputeGradientsOff()
    fe.ComputeScalarsOff()
    fe.Update()
    poly = fe.GetOutput()
    if iterations > 0 and poly.GetNumberOfPoints() > 0:
        # Windowed sinc is a low-pass filter: it removes the voxel staircase without the shrinking
        # of Laplacian smoothing (measured: -0.14 % volume on a 20-voxel sphere).
        sm = vtkWindowedSincPolyDataFilter()
        sm.SetInputData(poly)
        sm.SetNumberOfIterations(iterations)
        sm.SetPassBand(float(pass_band))
        sm.NormalizeCoordinatesOn()
        sm.BoundarySmoothingOff()
        sm.FeatureEdgeSmoothingOff()
        sm.NonManifoldSmoothingOn()
        sm.Update()
        poly = sm.GetOutput()
    tri = vtkTriangleFilter()
    tri.SetInputData(poly)
    tri.Update()
    poly = tri.GetOutput()
    pts = (
        vtk_to_numpy(poly.GetPoints().GetData()).astype(np.float64)
        if poly.GetNumberOfPoints()
        else np.zeros((0, 3))
    )
    polys = poly.GetPolys()
    if polys.GetNumberOfCells() == 0:
        return pts, np.zeros((0, 3), np.int64)
    conn = vtk_to_numpy(polys.GetConnectivityArray()).astype(np.int64)
    offs = vtk_to_numpy(polys.GetOffsetsArray()).astype(np.int64)
    if not np.all(np.diff(offs) == 3):
        raise Diagnosed("surface extraction produced non-triangle cells")
    return pts, conn.reshape(-1, 3)


def _decimate(points, tris, target_vertices: int):
    """Quadric edge collapse that keeps the topology (VTK's quadric decimation opens holes and
    makes non-manifold edges on these surfaces; MeshLab's, with topology preserved, does not)."""
    import numpy as np
    import pymeshlab

    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=points, face_matrix=tris.astype(np.int32)))
    ms.meshing_decimation_quadric_edge_collapse(
        targetfacenum=max(8, int(round(len(tris) * target_vertices / len(points)))),
        qualitythr=0.3,
        preservenormal=True,
        preservetopology=True,
        optimalplacement=True,
        planarquadric=True,
        autoclean=True,
    )
    ms.meshing_remove_unreferenced_vertices()
    mesh = ms.current_mesh()
    return mesh.vertex_matrix().astype(np.float64), mesh.face_matrix().astype(np.int64)


def _match_volume(points, tris, target_mm3: float, rounds: int = 3, max_offset: float = 0.5):
    """Move every vertex along its normal so the enclosed volume equals ``target_mm3``.

    Smoothing and decimation change the volume a little (most on small labels, where a voxel's
    staircase is a large share of the shape); an offset of ``(V_target - V) / area`` along the
    area-weighted vertex normals restores it to first order without changing the shape.
    """
    import numpy as np

    p = points.copy()
    for _ in range(rounds):
        a, b, c = p[tris[:, 0]], p[tris[:, 1]], p[tris[:, 2]]
        cross = np.cross(b - a, c - a)
        volume = float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)
        area = float(0.5 * np.linalg.norm(cross, axis=1).sum())
        if area <= 0 or volume == 0:
            return p
        sign = 1.0 if volume > 0 else -1.0  # outward normals for a positive volume
        delta = (target_mm3 - abs(volume)) / area
        if abs(delta) < 1e-12 * max(area, 1.0):
            break
        # Beyond half a millimetre the first-order offset folds thin parts; leave it to the
        # caller's check (the next, less smoothed, surface).
        delta = float(np.clip(delta, -max_offset, max_offset))
        idx = tris.reshape(-1)
        normals = np.stack(
            [
                np.bincount(idx, weights=np.repeat(cross[:, j], 3), minlength=len(p))
                for j in range(3)
            ],
            axis=1,
        )
        length = np.linalg.norm(normals, axis=1)
        length[length == 0] = 1.0
        p = p + sign * delta * normals / length[:, None]
    return p


def main(argv: list[str]) -> int:
    jobdir = argv[1]
    with open(os.path.join(jobdir, "job.json"), encoding="utf-8") as fh:
        job = json.load(fh)
    _limit_resources(int(job["memory_bytes"]))
    try:
        if job["task"] == "labelmap_info":
            return _info(jobdir, job)
        if job["task"] == "labelmap_surfaces":
            return _surfaces(jobdir, job)
        return _fail(jobdir, f"unknown task {job['task']!r}")
    except Diagnosed as exc:
        return _fail(jobdir, str(exc))
    except MemoryError:
        return _fail(jobdir, "the label map needs more memory than the loader allows")
    except Exception as exc:  # noqa: BLE001 - every failure must reach the parent as one line
        return _fail(jobdir, f"{type(exc).__name__}: {exc}")


if __name__ == "__main__":
    sys.exit(main(sys.argv))
