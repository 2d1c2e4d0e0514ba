"""Weights benchmark: S-Celestial against the alternatives a user could pick, in one run.

First the headline ratio to scipy's thin-plate-spline basis with each method timed in its own
process, processes alternating (ours, TPS, ours, TPS, ...): BLAS and numba thread pools keep
spinning after a call and slow whatever runs next in the same process by up to 2x, so timing
both in one process measures the neighbour as much as the method. Every S-Celestial row is
verified as always (the call raises rather than return an unverified row).

Then a table per case (100k-vertex sphere, the real colon mesh) with the median of several
runs, the per-(vertex x control) cost, the ratios to the plain c-form Newton and to the TPS
basis, iteration counts and linear-reproduction error. It asserts nothing about time.

    .venv/bin/python bench/bench_weights.py [--runs 5] [--points 100000] [--no-table]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from baseline_cform import baseline_weights  # noqa: E402

from medideform.core import (  # noqa: E402
    celestial,
    deform,
    hull_points,
    s_celestial_weights,
    t_celestial_weights,
)

MESHES = Path(__file__).resolve().parents[1] / "tests" / "data" / "meshes"


def sphere(n: int, rng: np.random.Generator) -> np.ndarray:
    p = rng.normal(size=(n, 3))
    return p / np.linalg.norm(p, axis=1)[:, None] * 50.0


def colon() -> np.ndarray | None:
    path = MESHES / "colon_GCA_100k.vtk"
    if not path.exists():
        return None
    import vtk
    from vtk.util.numpy_support import vtk_to_numpy

    r = vtk.vtkPolyDataReader()
    r.SetFileName(str(path))
    r.Update()
    return vtk_to_numpy(r.GetOutput().GetPoints().GetData()).astype(np.float64)


def controls_for(points: np.ndarray, n_free: int, rng: np.random.Generator) -> np.ndarray:
    h = hull_points(points)
    lo, hi = points.min(axis=0), points.max(axis=0)
    free = rng.uniform(lo, hi, size=(n_free, 3))
    return np.vstack([h, free])


def shepard(points: np.ndarray, controls: np.ndarray) -> np.ndarray:
    d2 = ((points[:, None, :] - controls[None, :, :]) ** 2).sum(-1)
    w = 1.0 / np.maximum(d2, 1e-300)
    return w / w.sum(axis=1, keepdims=True)


def tps_basis(points: np.ndarray, controls: np.ndarray) -> np.ndarray:
    from scipy.interpolate import RBFInterpolator

    return RBFInterpolator(controls, np.eye(len(controls)), kernel="thin_plate_spline")(points)


def bbw(points: np.ndarray, controls: np.ndarray) -> np.ndarray | None:
    """libigl bounded biharmonic weights on a Delaunay tetrahedralization of points + controls
    (None when the optional bench extra is not installed)."""
    try:
        import igl
    except ImportError:
        return None
    from scipy.spatial import Delaunay

    allp = np.vstack([controls, points])
    tets = Delaunay(allp).simplices.astype(np.int64)
    b = np.arange(len(controls), dtype=np.int64)
    bc = np.eye(len(controls))
    w = igl.bbw(allp, tets, b, bc)
    if isinstance(w, tuple):
        w = w[-1]
    w = np.asarray(w)[len(controls) :]
    return w / w.sum(axis=1, keepdims=True)


def timed(fn, runs: int):
    times, result = [], None
    for _ in range(runs):
        t0 = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times)), result


def first_compile_seconds() -> tuple[float, float]:
    """Compile time with an empty numba cache, then the load time from that cache."""
    code = (
        "import time; t=time.perf_counter(); from medideform.core import warmup; warmup(); "
        "print(time.perf_counter()-t)"
    )
    with tempfile.TemporaryDirectory() as d:
        env = dict(os.environ, NUMBA_CACHE_DIR=d)
        first = float(
            subprocess.run(
                [sys.executable, "-c", code], env=env, check=True, capture_output=True, text=True
            ).stdout
        )
        again = float(
            subprocess.run(
                [sys.executable, "-c", code], env=env, check=True, capture_output=True, text=True
            ).stdout
        )
    return first, again


CASES = ("sphere", "colon")
SOLO_METHODS = ("ours", "tps")


def case_inputs(case: str, n_points: int, n_free: int) -> tuple[np.ndarray, np.ndarray]:
    """The points and controls of a case, the same in every process (fixed seeds)."""
    rng = np.random.default_rng(7)
    p = sphere(n_points, rng) if case == "sphere" else colon()
    if p is None:
        raise SystemExit(f"{MESHES / 'colon_GCA_100k.vtk'} is missing")
    return p, controls_for(p, n_free, rng)


def solo(method: str, case: str, n_points: int, n_free: int, calls: int) -> None:
    """Child process: one method on one case; one untimed call (compile, first-touch), then the
    median of ``calls`` timed ones, printed as seconds."""
    p, v = case_inputs(case, n_points, n_free)
    fn = {"ours": lambda: s_celestial_weights(p, v), "tps": lambda: tps_basis(p, v)}[method]
    fn()
    times = []
    for _ in range(calls):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    print(float(np.median(times)))


def own_process_ratios(n_points: int, n_free: int, runs: int, calls: int = 3) -> None:
    """Ours against TPS, each in its own process, alternating; medians over the processes."""
    print(
        f"\n## S-Celestial / TPS basis, each in its own process ({runs} alternating processes "
        f"per method, each the median of {calls} calls after one untimed)\n"
    )
    print(f"| {'case':28s} | {'ours s':>7s} | {'TPS s':>7s} | {'ours/TPS':>8s} |")
    print("|" + "|".join("-" * (k + 2) for k in (28, 7, 7, 8)) + "|")
    for case in CASES:
        if case == "colon" and colon() is None:
            continue
        got: dict[str, list[float]] = {m: [] for m in SOLO_METHODS}
        for r in range(runs):
            # Alternate which method starts each round, so neither always follows the other.
            for m in SOLO_METHODS if r % 2 == 0 else SOLO_METHODS[::-1]:
                out = subprocess.run(
                    [
                        sys.executable,
                        __file__,
                        "--solo",
                        m,
                        case,
                        "--points",
                        str(n_points),
                        "--free",
                        str(n_free),
                        "--calls",
                        str(calls),
                    ],
                    check=True,
                    capture_output=True,
                    text=True,
                ).stdout
                got[m].append(float(out.split()[-1]))
        ours, tps = (float(np.median(got[m])) for m in SOLO_METHODS)
        label = f"{case} ({case_inputs(case, n_points, n_free)[0].shape[0]:,} x {n_free + 8})"
        print(f"| {label:28s} | {ours:7.4f} | {tps:7.4f} | {ours / tps:8.2f} |")


def incremental_ratios(n_points: int, n_free: int, runs: int) -> None:
    """``start=state`` after one moved, added or removed control against a full solve of the
    same new controls, both in this process, alternating call by call (the same method, so
    neither inherits the other's thread pools)."""
    p, v = case_inputs("sphere", n_points, n_free)
    _, state = s_celestial_weights(p, v, return_state=True)
    rng = np.random.default_rng(3)
    diag = float(np.linalg.norm(p.max(0) - p.min(0)))
    edits = {
        "move one control": np.vstack([v[:-1], v[-1] + rng.normal(size=3) * 0.03 * diag]),
        "add one control": np.vstack([v, p.mean(0) + rng.normal(size=3) * 0.1 * diag]),
        "remove one control": v[:-1],
    }
    print(
        f"\n## Incremental update vs full solve, sphere {len(p):,} x {len(v)} "
        f"(medians of {runs}, alternating)\n"
    )
    print(
        f"| {'edit':20s} | {'start=state s':>13s} | {'full s':>7s} | {'ratio':>5s} | "
        f"{'max |W - W_cold|':>16s} |"
    )
    print("|" + "|".join("-" * (k + 2) for k in (20, 13, 7, 5, 16)) + "|")
    for label, new in edits.items():
        t_inc, t_full = [], []
        for _ in range(runs):
            t0 = time.perf_counter()
            w_inc = s_celestial_weights(p, new, start=state)
            t_inc.append(time.perf_counter() - t0)
            assert celestial.last_stats["incremental"] == 1.0
            t0 = time.perf_counter()
            w_full = s_celestial_weights(p, new)
            t_full.append(time.perf_counter() - t0)
        a, b = float(np.median(t_inc)), float(np.median(t_full))
        print(
            f"| {label:20s} | {a:13.4f} | {b:7.4f} | {a / b:5.2f} | "
            f"{float(np.abs(w_inc - w_full).max()):16.1e} |"
        )


def run_case(
    name: str, points: np.ndarray, controls: np.ndarray, runs: int, bbw_points: int = 500
) -> None:
    n_pts, n = points.shape[0], controls.shape[0]
    diag = float(np.linalg.norm(points.max(0) - points.min(0)))
    rows = []

    def add(label, seconds, w, iters=None):
        if w is None:
            rows.append((label, None, None, None, None, 0))
            return
        rep = float(np.abs(w @ controls - points).max()) / diag
        rows.append((label, seconds, rep, float(w.min()), iters, n_pts))

    def s_stats(fn):
        def run():
            w = fn()
            st = celestial.last_stats
            return w, f"{st['mean_iter']:.2f}/{st['max_iter']}"

        return run

    def base():
        w, it = baseline_weights(points, controls)
        return w, f"{it.mean():.2f}/{it.max()}"

    methods = [
        ("S-Celestial (ours, warm start)", s_stats(lambda: s_celestial_weights(points, controls))),
        (
            "S-Celestial (ours, cold start)",
            s_stats(lambda: s_celestial_weights(points, controls, warm_start=False)),
        ),
        (
            "S-Celestial (ours, float32 store)",
            lambda: (
                s_celestial_weights(points, controls, dtype=np.float32).astype(np.float64),
                None,
            ),
        ),
        ("plain c-form numba Newton", base),
        (
            "T-Celestial (ours, convex Newton)",
            s_stats(lambda: t_celestial_weights(points, controls)),
        ),
        ("Shepard (inverse distance^2)", lambda: (shepard(points, controls), None)),
        ("TPS basis (scipy RBFInterpolator)", lambda: (tps_basis(points, controls), None)),
    ]
    # Compile first, then interleave the methods run by run, so a burst of load on this shared
    # machine hits every method alike and the ratios stay meaningful.
    s_celestial_weights(points[:10], controls)
    t_celestial_weights(points[:10], controls)
    baseline_weights(points[:10], controls)
    times: dict[str, list[float]] = {label: [] for label, _ in methods}
    last: dict[str, tuple] = {}
    # The order is shuffled every round: whichever method follows a memory-hungry one (Shepard's
    # N x n x 3 temporaries, TPS) pays for the evicted caches, and that must not be one method.
    order = np.random.default_rng(0)
    for _ in range(runs):
        for k in order.permutation(len(methods)):
            label, fn = methods[k]
            last.pop(label, None)
            t0 = time.perf_counter()
            last[label] = fn()
            times[label].append(time.perf_counter() - t0)
    med = {label: float(np.median(v)) for label, v in times.items()}
    t_base = med["plain c-form numba Newton"]
    t_tps = med["TPS basis (scipy RBFInterpolator)"]
    for label, _ in methods:
        w, iters = last[label]
        add(label, med[label], w, iters)
    # BBW solves a QP over a tetrahedralization of every point: on the full set it takes
    # ~15 s for 500 points here, so it runs on a subsample labelled with its size (the time is
    # for that size).
    sub = points[np.random.default_rng(0).choice(n_pts, min(n_pts, bbw_points), replace=False)]
    try:
        t, w = timed(lambda: bbw(sub, controls), 1)
        if w is None:
            rows.append(
                ("libigl BBW: not installed (pip install '.[bench]')", None, None, None, None, 0)
            )
        else:
            diag_sub = float(np.linalg.norm(sub.max(0) - sub.min(0)))
            rows.append(
                (
                    f"libigl BBW (+tets), {len(sub):,} pts only",
                    t,
                    float(np.abs(w @ controls - sub).max()) / diag_sub,
                    float(w.min()),
                    None,
                    len(sub),
                )
            )
    except Exception as exc:  # the optional extra may fail on this input
        rows.append((f"libigl BBW: {type(exc).__name__}", None, None, None, None, 0))

    w_s = last["S-Celestial (ours, warm start)"][0]
    moved = controls + np.random.default_rng(1).normal(size=controls.shape)
    t_def = float(np.median([timed(lambda: deform(w_s, moved), 1)[0] for _ in range(21)]))

    print(f"\n## {name}: {n_pts:,} points x {n} controls (medians of {runs} runs)\n")
    print(f"deform(W, moved controls): {t_def * 1e3:.2f} ms (median of 21)\n")
    print(
        f"| {'method':36s} | {'time s':>8s} | {'us/(v*c)':>8s} | {'/c-form':>7s} | {'/TPS':>6s} "
        f"| {'iter mean/max':>13s} | {'max |WV-P|/diag':>15s} | {'min w':>9s} |"
    )
    print("|" + "|".join("-" * (k + 2) for k in (36, 8, 8, 7, 6, 13, 15, 9)) + "|")
    for label, sec, rep, wmin, iters, n_eff in rows:
        if sec is None:
            print(
                f"| {label:36s} | {'n/a':>8s} | {'':8s} | {'':7s} | {'':6s} | {'':13s} | {'':15s} "
                f"| {'':9s} |"
            )
            continue
        print(
            f"| {label:36s} | {sec:8.3f} | {sec / (n_eff * n) * 1e6:8.4f} | {sec / t_base:7.2f} "
            f"| {sec / t_tps:6.2f} | {iters or '':>13s} | {rep:15.2e} | {wmin:9.2e} |"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--points", type=int, default=100_000)
    ap.add_argument("--free", type=int, default=22)
    ap.add_argument(
        "--bbw-points",
        type=int,
        default=500,
        help="subsample size for libigl BBW (its QP is far slower than the rest)",
    )
    ap.add_argument("--calls", type=int, default=3, help="timed calls per own-process run")
    ap.add_argument(
        "--no-table",
        action="store_true",
        help="only the own-process ratios (no compile timing, no table of every method)",
    )
    ap.add_argument("--solo", nargs=2, metavar=("METHOD", "CASE"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.solo:
        solo(args.solo[0], args.solo[1], args.points, args.free, args.calls)
        return
    import numba

    print(f"numba {numba.__version__}, {numba.config.NUMBA_NUM_THREADS} threads")
    own_process_ratios(args.points, args.free, args.runs, args.calls)
    incremental_ratios(args.points, args.free, args.runs)
    if args.no_table:
        return
    first, again = first_compile_seconds()
    print(f"\nfirst-ever compile {first:.1f} s, load from the on-disk cache {again:.2f} s")
    rng = np.random.default_rng(7)
    p = sphere(args.points, rng)
    run_case("sphere", p, controls_for(p, args.free, rng), args.runs, args.bbw_points)
    c = colon()
    if c is not None:
        run_case(
            "colon_GCA_100k.vtk (file order)",
            c,
            controls_for(c, args.free, rng),
            args.runs,
            args.bbw_points,
        )


if __name__ == "__main__":
    main()
