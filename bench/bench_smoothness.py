"""How smooth each built-in motion moves each organ: the 2-ring roughness of the displacement.

For every motion with suggested controls (heartbeat, stomach, breathing; keyframes suggests
none) on every bundled synthetic organ and every real mesh of tests/data/meshes: auto controls,
weights, then ``medideform.metrics.displacement_roughness`` over the frames of one cycle (the
displacement minus its mean over each vertex's 2-ring, over the frame's largest displacement;
the worst over vertices and frames). A crater pulled by a control next to the wall scores
0.15-0.66; a smooth field a few hundredths. Prints a table (motion x mesh) and, per cell, where
the worst vertex is (frame time, nearest control's distance). Never asserts anything.

    python bench/bench_smoothness.py [--frames 24] [--cache-dir DIR] [MESH ...]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
MOTIONS = ("heartbeat", "stomach", "breathing")


def meshes() -> list[Path]:
    """The bundled synthetic organs and the real meshes the tests read."""
    return sorted((ROOT / "datasets_synthetic").glob("*.vtp")) + sorted(
        p
        for p in (ROOT / "tests" / "data" / "meshes").iterdir()
        if p.suffix.lower() in (".vtk", ".vtp", ".ply", ".stl", ".obj")
    )


def roughness(path: Path, motion: str, frames: int, cache_dir: str | None) -> tuple[float, str]:
    """Worst 2-ring roughness of ``motion`` on ``path`` and a note on where it is."""
    from medideform.metrics import displacement_roughness
    from medideform.session import Session

    s = Session(cache_dir=cache_dir)
    s.open_mesh(path)
    s.set_motion(motion)
    s.use_suggested_controls()
    s.compute_weights()
    times = s.frame_times(frames=frames)
    moved = [s.deformed_points(t=float(t)) for t in times]
    worst, k, v = displacement_roughness(s.rest_points, moved, s.faces)
    gap = float(np.linalg.norm(s.control_points - s.rest_points[v], axis=1).min())
    return worst, f"t={times[k]:.2f} s, nearest control {gap:.1f} mm"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("meshes", nargs="*", type=Path)
    ap.add_argument("--frames", type=int, default=24, help="frames over one cycle (default 24)")
    ap.add_argument("--cache-dir", default=None, help="weights cache folder")
    args = ap.parse_args(argv)
    paths = args.meshes or meshes()
    print(f"{'mesh':28s} " + " ".join(f"{m:>10s}" for m in MOTIONS) + "   worst at")
    for path in paths:
        cells, notes = [], []
        for motion in MOTIONS:
            value, where = roughness(path, motion, args.frames, args.cache_dir)
            cells.append(f"{value:10.3f}")
            notes.append(f"{motion}: {where}")
        print(f"{path.name:28s} " + " ".join(cells) + "   " + "; ".join(notes), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
