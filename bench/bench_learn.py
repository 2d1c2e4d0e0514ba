"""Benchmark of ``medideform learn`` at about 100k vertices, on a real motion.

The bivme LV endocardium (1572 vertices, 25 frames) is subdivided three times by edge
midpoints (about 98.6k vertices). A midpoint of frame k is the midpoint of the same two
vertices in frame k, so the fine series moves exactly as the patient's coarse one did, with
the vertex order kept. The frames are written as a VTP series with a .pvd, then learned
through the command line. Prints the time per phase and the fit errors.

    PYTHONPATH=. .venv/bin/python bench/bench_learn.py [--levels 3]
    PYTHONPATH=. .venv/bin/python bench/bench_learn.py --sweep   # error vs controls, placement

``--sweep`` prints, for the bivme surfaces, the worst-frame mean and max error against the
number of free controls and the offset of the surface they are spread on (negative = inside),
and the heartbeat's suggested controls for comparison.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
BIVME = REPO / "tests" / "data" / "4d" / "bivme-patient1"


def subdivide(faces: np.ndarray, n_points: int) -> tuple[np.ndarray, np.ndarray]:
    """One midpoint subdivision: (edge endpoints (E, 2) of the new vertices, new faces)."""
    e = np.sort(np.vstack([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    edges, inverse = np.unique(e, axis=0, return_inverse=True)
    m = len(faces)
    mid = n_points + inverse.reshape(3, m).T  # midpoints of edges 01, 12, 20 of each face
    a, b, c = faces.T
    ab, bc, ca = mid.T
    new = np.vstack([np.c_[a, ab, ca], np.c_[ab, b, bc], np.c_[ca, bc, c], np.c_[ab, bc, ca]])
    return edges, new


def fine_series(levels: int) -> tuple[np.ndarray, np.ndarray]:
    from medideform.learn.series import read_series

    s = read_series([BIVME / f"patient1_LV_ENDOCARDIAL_{k:03d}.vtk" for k in range(25)])
    frames, faces = s.frames, s.faces
    for _ in range(levels):
        edges, faces = subdivide(faces, frames.shape[1])
        frames = np.concatenate(
            [frames, 0.5 * (frames[:, edges[:, 0]] + frames[:, edges[:, 1]])], axis=1
        )
    return frames, faces


def sweep() -> None:
    from medideform.core import s_celestial_weights
    from medideform.learn import fit as fitmod
    from medideform.learn.run import volume_curves
    from medideform.learn.series import read_series
    from medideform.metrics import ejection_fraction
    from medideform.plugins import get_motion

    counts = (8, 16, 24, 32, 48, 64, 96)
    for name in ("LV_ENDOCARDIAL", "EPICARDIAL"):
        s = read_series([BIVME / f"patient1_{name}_{k:03d}.vtk" for k in range(25)])
        rest = s.frames[0]
        print(
            f"\n{name}: worst-frame mean / max error (% of the diagonal), EF of the replay "
            f"(measured {ejection_fraction(volume_curves(s.faces, s.frames, s.frames)[0]):.1f} %)"
        )
        print("offset  " + "".join(f"{k:>20d}" for k in counts))
        for inflate in (-0.05, 0.0, 0.05, 0.10, 0.15, 0.20, 0.25):
            cells = []
            cands = fitmod.candidate_controls(rest, s.faces, max(counts), inflate)
            for k in counts:
                v, hull = fitmod.with_hull(rest, cands[:k])
                try:
                    fit = fitmod.fit_controls(s.frames, v, hull)
                except Exception as exc:  # a placement the weights cannot take is a result too
                    cells.append(f"{type(exc).__name__:>20}")
                    continue
                mean, mx = fit.worst()
                ef = ejection_fraction(volume_curves(s.faces, s.frames, fit.replay())[1])
                cells.append(f"{100 * mean:5.2f} /{100 * mx:5.2f} EF{ef:5.1f}")
            print(f"{inflate:+6.2f}  " + "".join(f"{c:>20}" for c in cells))
        heart = get_motion("heartbeat").suggest_controls(rest)
        v, hull = fitmod.with_hull(rest, heart)
        fit = fitmod.fit_controls(s.frames, v, hull, weights=s_celestial_weights(rest, v))
        mean, mx = fit.worst()
        print(
            f"heartbeat's suggested controls ({len(heart)} free): mean {100 * mean:.2f} %, "
            f"max {100 * mx:.2f} %"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--levels", type=int, default=3)
    ap.add_argument("--sweep", action="store_true", help="error vs controls and placement")
    ap.add_argument("--in-memory", action="store_true", help="skip writing and reading files")
    args = ap.parse_args()
    if args.sweep:
        sweep()
        return
    from medideform.cli import main as cli
    from medideform.io.series import write_frame_series
    from medideform.learn.fit import auto_fit

    t0 = time.perf_counter()
    frames, faces = fine_series(args.levels)
    print(
        f"series: {frames.shape[0]} frames x {frames.shape[1]} vertices, {len(faces)} faces "
        f"(built in {time.perf_counter() - t0:.1f} s)"
    )
    # In memory first: the fit alone, without reading files.
    t1 = time.perf_counter()
    fit = auto_fit(frames, faces)
    total = time.perf_counter() - t1
    n = len(frames)
    print(
        f"in memory: {fit.n_free} free controls; choosing them {fit.sweep_seconds:.2f} s, "
        f"weights {fit.weights_seconds:.2f} s, least squares {1000 * fit.solve_seconds / n:.1f} "
        f"ms per frame; whole fit {total:.1f} s = {1000 * total / n:.0f} ms per frame; "
        f"worst frame mean {100 * fit.worst()[0]:.2f} %, max {100 * fit.worst()[1]:.2f} %"
    )
    if args.in_memory:
        return
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        write_frame_series(d / "series", frames, faces, np.arange(len(frames)) / len(frames))
        out = d / "motion.json"
        t1 = time.perf_counter()
        assert cli(["learn", str(d / "series" / "frame.pvd"), "--out", str(out)]) == 0
        wall = time.perf_counter() - t1
        fit = json.loads(out.read_text())["fit"]
    print(
        f"learn wall time {wall:.1f} s for {len(frames)} frames (reading, sweep on "
        f"{min(frames.shape[1], 4000)} vertices, final weights, solve, volumes); "
        f"worst frame mean {100 * fit['worst_mean_error']:.2f} %, "
        f"max {100 * fit['worst_max_error']:.2f} %"
    )


if __name__ == "__main__":
    main()
