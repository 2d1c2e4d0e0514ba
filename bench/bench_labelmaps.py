"""Label maps to organ surfaces: per label, the surface's volume against the voxels', the bounds
and centroid error in voxels, the time to surface and the vertex count.

Run: ``.venv/bin/python bench/bench_labelmaps.py [FILE ...]`` (default: the real segmentations in
tests/data/labelmaps). Prints a table per file; asserts nothing.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from medideform.io import labelmaps  # noqa: E402

DATA = Path(__file__).resolve().parents[1] / "tests" / "data" / "labelmaps"


def facts(points: np.ndarray, faces: np.ndarray) -> tuple[float, np.ndarray]:
    a, b, c = points[faces[:, 0]], points[faces[:, 1]], points[faces[:, 2]]
    vt = np.einsum("ij,ij->i", a, np.cross(b, c)) / 6.0
    return float(vt.sum()), (vt[:, None] * (a + b + c)).sum(0) / (4.0 * vt.sum())


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("files", nargs="*", type=Path)
    ap.add_argument(
        "--target-vertices",
        type=int,
        default=labelmaps.DEFAULT_TARGET_VERTICES,
        help="vertex budget per label (each label is surfaced alone, as when chosen alone)",
    )
    args = ap.parse_args()
    files = args.files or sorted(DATA.glob("*.nrrd")) + sorted(DATA.glob("*.nii*"))
    for path in files:
        t0 = time.perf_counter()
        lm = labelmaps.read_labelmap(path)
        t_info = time.perf_counter() - t0
        d = np.asarray(lm.direction).reshape(3, 3)
        sp = np.asarray(lm.spacing)
        print(
            f"\n## {path.name}: {lm.format}, {len(lm.segments)} labels, grid "
            f"{'x'.join(map(str, lm.size))}, spacing {' x '.join(f'{v:.3g}' for v in sp)} mm, "
            f"labels listed in {t_info:.2f} s\n"
        )
        print(
            "| label | voxels | voxel mL | surface mL | volume err | centroid err (vox) "
            "| bounds err (vox) | vertices | time s |"
        )
        print("|---|---|---|---|---|---|---|---|---|")
        worst = [0.0, 0.0]
        for seg in lm.segments:
            t0 = time.perf_counter()
            surf = labelmaps.extract_surfaces(lm, [seg], target_vertices=args.target_vertices)[0]
            dt = time.perf_counter() - t0
            vol, cen = facts(surf.points, surf.faces)
            err = vol / 1000.0 / seg.volume_ml - 1.0
            cen_vox = float(np.max(np.abs(d.T @ (cen - np.asarray(seg.centroid_mm))) / sp))
            # Bounds in the image's own axes: the voxels' outer faces against the surface's extent.
            local = (surf.points - np.asarray(lm.origin)) @ d
            lo_vox = np.asarray(seg.voxel_lo) - 0.5
            hi_vox = np.asarray(seg.voxel_hi) + 0.5
            b_err = float(
                np.max(
                    np.abs(np.concatenate([local.min(0) / sp - lo_vox, local.max(0) / sp - hi_vox]))
                )
            )
            worst = [max(worst[0], abs(err)), max(worst[1], cen_vox)]
            print(
                f"| {seg.label} | {seg.voxels:,} | {seg.volume_ml:.2f} | {vol / 1000:.2f} | "
                f"{100 * err:+.2f} % | {cen_vox:.3f} | {b_err:.2f} | {len(surf.points):,} | "
                f"{dt:.2f} |"
            )
        print(
            f"\nworst volume error {100 * worst[0]:.2f} %, worst centroid error {worst[1]:.3f} "
            "voxel"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
