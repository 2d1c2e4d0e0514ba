"""Cases per minute of ``medideform batch`` on 1 and 2 local workers, memory per worker, and the
time of a resumed run with nothing left to do.

The cohort is the bundled synthetic meshes (datasets_synthetic/*.vtp) and the repository's real
meshes (tests/data/meshes), copied under distinct names until there are at least ``--cases``
of them, with a manifest giving each organ its motion (heartbeat for the heart, peristalsis for
the stomach, breathing for the rest). Each run is the real command in a subprocess with no
weights cache (``--no-cache``), so every case computes its own weights as a cohort of distinct
patients would. Memory per worker is the largest peak RSS a worker process reported after a
case (summary.csv's ``worker_peak_rss_mb``; the sandboxed mesh readers are separate processes
and not included). Prints a table; never asserts a time (the machine may be shared: compare
figures within one run only).

    python bench/bench_batch.py [--cases 42] [--decimate 2000] [--frames 10]
"""

from __future__ import annotations

import argparse
import csv
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MOTIONS = {"heart": "heartbeat", "stomach": "stomach"}  # others: breathing


def make_cohort(folder: Path, cases: int) -> Path:
    """Copies of the bundled and repository meshes (>= ``cases``) and a manifest; returns it."""
    sources = sorted((ROOT / "datasets_synthetic").glob("*.vtp")) + sorted(
        p
        for p in (ROOT / "tests" / "data" / "meshes").iterdir()
        if p.suffix.lower() in (".vtk", ".vtp", ".ply", ".stl", ".obj")
    )
    rows = ["path,motion"]
    k = 0
    while k < cases:
        for src in sources:
            dst = folder / f"{src.stem}_{k // len(sources):02d}{src.suffix}"
            shutil.copy(src, dst)
            organ = src.stem.split("_")[0]
            rows.append(f"{dst.name},{MOTIONS.get(organ, 'breathing')}")
            k += 1
    manifest = folder / "cohort.csv"
    manifest.write_text("\n".join(rows) + "\n")
    return manifest


def run(manifest: Path, out: Path, workers: int, args) -> tuple[float, list[dict], str]:
    cmd = [
        sys.executable,
        "-m",
        "medideform",
        "batch",
        str(manifest),
        "--frames",
        str(args.frames),
        "--decimate",
        str(args.decimate),
        "--no-cache",
        "--workers",
        str(workers),
        "--out",
        str(out),
    ]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    # Other work on the machine skews every figure: show how busy it was.
    print(f"  (load average after the run: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores)")
    if proc.returncode not in (0, 1):
        raise SystemExit(f"batch failed: {proc.stderr.strip().splitlines()[-1:]}")
    with open(out / "summary.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    return wall, rows, proc.stdout.strip().splitlines()[0]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", type=int, default=42)
    ap.add_argument("--decimate", type=int, default=2000, help="vertices per mesh")
    ap.add_argument("--frames", type=int, default=10)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench-batch-") as tmp:
        tmp = Path(tmp)
        (tmp / "in").mkdir()
        manifest = make_cohort(tmp / "in", args.cases)
        n = len(manifest.read_text().splitlines()) - 1
        print(
            f"cohort: {n} cases ({args.decimate} vertices each after decimation, "
            f"{args.frames} frames, vtp series, no weights cache); {os.cpu_count()} cores"
        )
        results = {}
        for workers in (1, 2):
            wall, rows, line = run(manifest, tmp / f"out{workers}", workers, args)
            results[workers] = (wall, rows)
            print(f"  {workers} worker(s): {line}")
        resumed_wall, resumed_rows, line = run(manifest, tmp / "out2", 2, args)
        print(f"  resumed: {line}")

    print()
    print(
        f"{'workers':>8} {'wall s':>8} {'cases/min':>10} {'speed-up':>9} "
        f"{'median case s':>14} {'peak RSS/worker MB':>19}"
    )
    base = None
    for workers, (wall, rows) in results.items():
        ok = [r for r in rows if r["status"] == "ok"]
        rate = 60.0 * len(ok) / wall
        base = base or rate
        per_worker: dict[str, float] = {}
        for r in ok:
            if r["worker_peak_rss_mb"]:
                w = r["worker"]
                per_worker[w] = max(per_worker.get(w, 0.0), float(r["worker_peak_rss_mb"]))
        rss = max(per_worker.values()) if per_worker else float("nan")
        med = statistics.median(float(r["total_s"]) for r in ok) if ok else float("nan")
        print(
            f"{workers:>8} {wall:>8.1f} {rate:>10.1f} {rate / base:>8.2f}x {med:>14.2f} "
            f"{rss:>19.0f}"
        )
        failed = [r for r in rows if r["status"] == "failed"]
        for r in failed:
            print(f"         failed: {r['case']}: {r['reason']}")
    skipped = sum(r["status"] == "skipped" for r in resumed_rows)
    print(
        f"resumed run with nothing to do: {resumed_wall:.1f} s ({skipped} of "
        f"{len(resumed_rows)} cases skipped, no worker started)"
    )


if __name__ == "__main__":
    main()
