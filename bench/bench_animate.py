"""Frames per second of ``medideform animate`` end to end on a 100k-vertex organ.

The mesh is the bundled synthetic heart, Loop-subdivided twice and decimated to about 100k
vertices (written to a temporary folder). Each case runs the real command in a subprocess and
reads the timing split it prints (weights / deformation / rendering / encoding / export), so
the figures are those a user gets. Cases: weights included (an empty weights cache), weights
excluded (the cache filled by the first case), and smaller frames. Prints a table; never
asserts a time (the machine may be shared, so compare figures within one run only).

Then issue 15's figures, each a ratio to a baseline measured in the same run (medians of
``--reps`` runs, alternating with their baselines): the frame-series export per frame, as VTP
frames + .pvd and as one transient VTKHDF file, against numpy writing the same bytes to the
same folder (target <= 2x), also without the normals' arithmetic; and the per-frame metrics
(volume, displacement) against the 5 ms target and against the numpy version they replaced.
The writer computes each frame's normals on a helper thread while the main thread writes the
frame's other arrays and makes the next one: the wall-clock figure gains from that only when a
second core is free, so the CPU time of all threads (the series' whole cost) is printed too.

    python bench/bench_animate.py [--vertices 100000] [--cycles 1] [--mesh PATH] [--reps 10]
"""

from __future__ import annotations

import argparse
import contextlib
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
STAGE_RE = re.compile(r"([a-z]+) ([0-9.]+) s")
#: Frames of each timed series.
SERIES_FRAMES = 30
#: Formats whose export is timed against numpy.
SERIES_FORMATS = ("vtp", "vtkhdf")
#: Issue 15's targets: export <= 2x numpy's write of the same bytes, metrics <= 5 ms/frame.
EXPORT_RATIO_TARGET = 2.0
METRICS_MS_TARGET = 5.0


def make_mesh(target: int, out: Path) -> Path:
    """The synthetic heart refined to about ``target`` vertices, saved as .vtp."""
    import pyvista as pv

    heart = pv.read(str(ROOT / "datasets_synthetic" / "heart.vtp")).triangulate().clean()
    fine = heart
    while fine.n_points < target:
        fine = fine.subdivide(1, subfilter="loop")
    if fine.n_points > target:
        # Faces are about twice the vertices on a closed surface.
        reduction = 1.0 - target / fine.n_points
        fine = fine.decimate(reduction, volume_preservation=True).clean()
    path = out / f"heart_{fine.n_points // 1000}k.vtp"
    fine.save(str(path))
    return path


def run_case(
    mesh: Path, cache: Path, out: Path, *, size: str, cycles: float, series: str | None
) -> dict:
    args = [
        sys.executable,
        "-m",
        "medideform",
        "animate",
        str(mesh),
        "--motion",
        "heartbeat",
        "--cycles",
        str(cycles),
        "--video",
        str(out / "v.mp4"),
        "--metrics",
        str(out / "m.csv"),
        "--size",
        size,
        "--cache-dir",
        str(cache),
    ]
    if series:
        args += ["--export-dir", str(out / "frames"), "--format", series]
    t0 = time.perf_counter()
    proc = subprocess.run(args, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"animate failed: {proc.stderr.strip().splitlines()[-1:]}")
    frames = int(re.search(r"animated (\d+) frames", proc.stdout).group(1))
    vertices = int(re.search(r"(\d+) vertices", proc.stdout).group(1))
    timing_line = next(ln for ln in proc.stdout.splitlines() if ln.startswith("timings:"))
    stages = {k: float(v) for k, v in STAGE_RE.findall(timing_line.split(";")[0])}
    return {"frames": frames, "vertices": vertices, "wall": wall, **stages}


def _mesh_arrays(mesh: Path):
    import numpy as np
    import pyvista as pv

    m = pv.read(str(mesh)).triangulate()
    return (np.asarray(m.points, dtype=np.float64), m.faces.reshape(-1, 4)[:, 1:].astype(np.int64))


def _median_ms(samples: list[float], frames: int) -> float:
    import numpy as np

    return 1000.0 * float(np.median(samples)) / frames


def series_figures(mesh: Path, work: Path, reps: int) -> dict:
    """Export ms/frame of ``write_frame_series`` for each format (frames made beforehand, so
    only the writer is timed: normals, displacement, files, index, the one-step replace)
    against numpy writing the same bytes to the same folder: for VTP one ``ndarray.tofile`` per
    frame file of the same size, for VTKHDF the same bytes as the one file, a frame's worth
    per ``tofile`` into one open file. Every run of every kind alternates with the others
    (the order rotating), and each figure is the median; the vertex normals of the frames are
    timed alone in the same rounds (arithmetic the export does, not bytes it writes). A second
    baseline writes the series' own arrays (each frame's points, normals and displacement,
    computed beforehand) after the fixed bytes, as files of the same sizes: the same bytes
    read from as many different buffers as the writer reads, where the first baseline reads
    one buffer that stays in cache. Also VTK's own XML writer with zlib level 1 (what the
    export did before) on a few frames."""
    import numpy as np

    from medideform.core.normals import NormalsMaker
    from medideform.io import series as S

    rest, faces = _mesh_arrays(mesh)
    wobble = np.sin(rest / max(float(np.ptp(rest)), 1e-9) * 6.0)
    frames = [rest + 0.02 * k * wobble for k in range(SERIES_FRAMES)]
    times = [k / 25.0 for k in range(SERIES_FRAMES)]
    runs: dict[str, list[float]] = {}
    cpu: dict[str, list[float]] = {}
    sizes: dict[str, list[int]] = {}

    @contextlib.contextmanager
    def timed(kind: str):
        # Wall seconds, and CPU seconds of every thread of this process (user + system: the
        # kernel's copy into the page cache included), which the machine's other load
        # disturbs less than the wall clock.
        t0, c0 = time.perf_counter(), time.process_time()
        yield
        runs.setdefault(kind, []).append(time.perf_counter() - t0)
        cpu.setdefault(kind, []).append(time.process_time() - c0)

    for fmt in SERIES_FORMATS:  # compiled, and the sizes the baselines write
        files = S.write_frame_series(work / fmt, frames, faces, times, rest=rest, fmt=fmt)
        sizes[fmt] = [f.stat().st_size for f in files if f.suffix == f".{fmt}"]
    blob = np.frombuffer(os.urandom(max(max(v) for v in sizes.values())), dtype=np.uint8)

    def ours(fmt: str):
        def run() -> None:
            shutil.rmtree(work / fmt, ignore_errors=True)
            with timed(fmt):
                S.write_frame_series(work / fmt, frames, faces, times, rest=rest, fmt=fmt)

        return run

    def numpy_files() -> None:  # the VTP series' bytes, a file per frame
        plain = work / "numpy_vtp"
        shutil.rmtree(plain, ignore_errors=True)
        plain.mkdir()
        with timed("numpy_vtp"):
            for k, n in enumerate(sizes["vtp"]):
                blob[:n].tofile(plain / f"frame_{k:04d}.bin")

    def numpy_one_file() -> None:  # the VTKHDF file's bytes, a frame's worth per call
        plain = work / "numpy_vtkhdf"
        shutil.rmtree(plain, ignore_errors=True)
        plain.mkdir()
        per, left = divmod(sizes["vtkhdf"][0], SERIES_FRAMES)
        with timed("numpy_vtkhdf"), open(plain / "frame.bin", "wb") as fh:
            blob[:left].tofile(fh)
            for _ in range(SERIES_FRAMES):
                blob[:per].tofile(fh)

    normals = NormalsMaker(faces, len(rest))
    out = np.empty((len(rest), 3), dtype=np.float32)

    def normals_run() -> None:
        with timed("normals"):
            for p in frames:
                normals(p, out=out)

    # A second baseline: numpy writing this series' own arrays (each frame's points, normals
    # and displacement, computed beforehand, so read from memory as the writer reads them)
    # after the bytes that never change (the file's layout and topology, from one buffer).
    nrm = [normals(p).copy() for p in frames]
    disp = [p - rest for p in frames]
    per_frame = frames[0].nbytes + nrm[0].nbytes + disp[0].nbytes

    def numpy_arrays_files() -> None:
        plain = work / "numpy_arrays_vtp"
        shutil.rmtree(plain, ignore_errors=True)
        plain.mkdir()
        with timed("arrays_vtp"):
            for k, n in enumerate(sizes["vtp"]):
                with open(plain / f"frame_{k:04d}.bin", "wb") as fh:
                    blob[: n - per_frame].tofile(fh)
                    for a in (frames[k], nrm[k], disp[k]):
                        a.tofile(fh)

    def numpy_arrays_one_file() -> None:
        plain = work / "numpy_arrays_vtkhdf"
        shutil.rmtree(plain, ignore_errors=True)
        plain.mkdir()
        with timed("arrays_vtkhdf"), open(plain / "frame.bin", "wb") as fh:
            blob[: sizes["vtkhdf"][0] - SERIES_FRAMES * per_frame].tofile(fh)
            for k in range(SERIES_FRAMES):
                for a in (frames[k], nrm[k], disp[k]):
                    a.tofile(fh)

    kinds = [
        ours("vtp"),
        numpy_files,
        ours("vtkhdf"),
        numpy_one_file,
        normals_run,
        numpy_arrays_files,
        numpy_arrays_one_file,
    ]
    for rep in range(reps):
        # Rotating the order: the page cache's write-back of one run's dirty pages slows
        # whichever writes next, and the machine may be shared.
        for run in kinds[rep % len(kinds) :] + kinds[: rep % len(kinds)]:
            run()
    # The previous export: VTK's XML writer, appended, zlib level 1 (a few frames suffice).
    from vtkmodules.vtkIOXML import vtkXMLPolyDataWriter

    poly = S._polydata(rest, faces)
    few = 5
    for _ in range(max(1, reps // 4)):
        t0 = time.perf_counter()
        for k in range(few):
            S._set_points(poly, frames[k])
            S._set_point_arrays(poly, normals(frames[k]), frames[k] - rest)
            w = vtkXMLPolyDataWriter()
            w.SetDataModeToAppended()
            w.SetCompressorTypeToZLib()
            w.SetCompressionLevel(1)
            w.SetInputData(poly)
            w.SetFileName(str(work / f"zlib_{k}.vtp"))
            w.Write()
        runs.setdefault("zlib", []).append((time.perf_counter() - t0) / few * SERIES_FRAMES)
    for fmt in SERIES_FORMATS:
        shutil.rmtree(work / fmt, ignore_errors=True)
    figures = {k: _median_ms(v, SERIES_FRAMES) for k, v in runs.items()}
    figures.update({f"cpu_{k}": _median_ms(v, SERIES_FRAMES) for k, v in cpu.items()})
    figures["vertices"] = len(rest)
    figures["reps"] = reps
    figures["mb_vtp"] = float(np.mean(sizes["vtp"])) / 1e6
    figures["mb_vtkhdf"] = sizes["vtkhdf"][0] / SERIES_FRAMES / 1e6
    return figures


def metrics_figures(mesh: Path, reps: int) -> dict:
    """ms/frame of one frame's metrics (what ``Session.metrics`` computes: enclosed volume and
    displacement statistics) against the numpy version they replaced, on the same frames."""
    import numpy as np

    from medideform.metrics import VolumeMeter, displacement_stats

    rest, faces = _mesh_arrays(mesh)
    meter = VolumeMeter(faces, len(rest))
    frames = [rest * (1.0 + 0.001 * k) for k in range(SERIES_FRAMES)]
    cols = tuple(np.ascontiguousarray(faces[:, k]) for k in range(3))

    def old(p):  # the numpy version (gathers per coordinate), for the ratio
        c = p.mean(axis=0)
        x, y, z = (np.ascontiguousarray(p[:, k]) - c[k] for k in range(3))
        f0, f1, f2 = cols
        vol = (
            x[f0] * (y[f1] * z[f2] - z[f1] * y[f2])
            + y[f0] * (z[f1] * x[f2] - x[f1] * z[f2])
            + z[f0] * (x[f1] * y[f2] - y[f1] * x[f2])
        ).sum() / 6.0
        d = p - rest
        d = np.sqrt(np.einsum("ij,ij->i", d, d))
        return abs(vol), d.max(), d.mean()

    ours, base = [], []
    meter.volume_mm3(rest)  # compiled (or loaded from numba's cache) before timing
    displacement_stats(rest, rest)
    for _ in range(reps):
        t0 = time.perf_counter()
        for p in frames:
            meter.volume_mm3(p)
            displacement_stats(p, rest)
        ours.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        for p in frames:
            old(p)
        base.append(time.perf_counter() - t0)
    return {"metrics": _median_ms(ours, SERIES_FRAMES), "numpy": _median_ms(base, SERIES_FRAMES)}


def print_issue15(series: dict, metrics: dict) -> None:
    print(
        f"\nissue 15, frames at disk speed ({series['vertices']} vertices, {SERIES_FRAMES} "
        f"frames, medians of {series['reps']} alternating runs):"
    )
    labels = {
        "vtp": f"VTP + .pvd, {series['mb_vtp']:.1f} MB a frame (topology in every file)",
        "vtkhdf": f"VTKHDF, {series['mb_vtkhdf']:.1f} MB a frame (topology once)",
    }
    for fmt in SERIES_FORMATS:
        ours, base = series[fmt], series[f"numpy_{fmt}"]
        io_only = ours - series["normals"]
        print(
            f"  {labels[fmt]}: export {ours:.1f} ms/frame vs numpy writing the same bytes "
            f"{base:.1f} ms/frame: {ours / base:.2f}x (target <= {EXPORT_RATIO_TARGET:g}x); "
            f"minus the normals' time alone ({series['normals']:.1f} ms/frame, computed "
            f"meanwhile on a helper thread) {io_only:.1f} ms/frame: {io_only / base:.2f}x"
        )
        arrays = series[f"arrays_{fmt}"]
        print(
            f"    vs numpy writing this series' own arrays after the fixed bytes "
            f"{arrays:.1f} ms/frame: {ours / arrays:.2f}x"
        )
        c_ours, c_base = series[f"cpu_{fmt}"], series[f"cpu_numpy_{fmt}"]
        print(
            f"    CPU time (all threads, user + system): export {c_ours:.1f} ms/frame vs numpy "
            f"{c_base:.1f} ms/frame: {c_ours / c_base:.2f}x; without the normals "
            f"({series['cpu_normals']:.1f} ms/frame) "
            f"{(c_ours - series['cpu_normals']) / c_base:.2f}x"
        )
    print(
        f"  before: VTK XML writer, zlib level 1: {series['zlib']:.1f} ms/frame "
        f"(VTP now {series['vtp'] / series['zlib']:.2f}x of it, "
        f"VTKHDF {series['vtkhdf'] / series['zlib']:.2f}x)"
    )
    print(
        f"  metrics {metrics['metrics']:.2f} ms/frame (target <= {METRICS_MS_TARGET:g} ms: "
        f"{metrics['metrics'] / METRICS_MS_TARGET:.2f}x of it) vs the numpy version "
        f"{metrics['numpy']:.2f} ms/frame: {metrics['metrics'] / metrics['numpy']:.2f}x"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vertices", type=int, default=100_000)
    ap.add_argument("--cycles", type=float, default=1.0, help="heartbeat cycles (25 frames each)")
    ap.add_argument("--mesh", type=Path, default=None, help="use this mesh instead")
    ap.add_argument("--reps", type=int, default=10, help="runs per issue-15 figure (median)")
    ap.add_argument(
        "--only-issue15",
        action="store_true",
        help="skip the animate cases, print only the issue-15 ratios",
    )
    args = ap.parse_args()

    with tempfile.TemporaryDirectory(prefix="bench_animate_") as tmp:
        tmp = Path(tmp)
        mesh = args.mesh or make_mesh(args.vertices, tmp)
        cache = tmp / "cache"
        # Metrics first: the series' runs leave gigabytes of dirty pages that the kernel's
        # write-back threads flush for a while afterwards, on the same two cores (measured
        # after them, the metrics took 6.4 ms a frame, 2.2 ms on their own).
        metrics = metrics_figures(mesh, args.reps)
        disk = series_figures(mesh, tmp, args.reps)
        if args.only_issue15:
            print_issue15(disk, metrics)
            return
        cases = [
            ("1280x720 mp4+vtp+csv, weights included", "1280x720", "vtp"),
            ("1280x720 mp4+vtp+csv, weights cached", "1280x720", "vtp"),
            ("1280x720 mp4+vtkhdf+csv, weights cached", "1280x720", "vtkhdf"),
            ("1280x720 mp4+csv, weights cached", "1280x720", None),
            ("640x480 mp4+csv, weights cached", "640x480", None),
        ]
        rows = []
        for label, size, series in cases:
            out = tmp / f"out{len(rows)}"
            r = run_case(mesh, cache, out, size=size, cycles=args.cycles, series=series)
            rows.append((label, r))
            print(f"  ran: {label} ({r['wall']:.1f} s)", file=sys.stderr)

    n = rows[0][1]["vertices"]
    print(
        f"\nmedideform animate, heartbeat (8 hull + suggested controls), {n} vertices, "
        f"{rows[0][1]['frames']} frames per run"
    )
    head = (
        f"{'case':<40} {'weights':>8} {'setup':>6} {'deform':>7} {'metric':>7} "
        f"{'render':>7} {'encode':>7} {'export':>7} {'loop':>7} {'e2e':>7}"
    )
    print(head)
    print(
        f"{'':<40} {'s':>8} {'s':>6} {'ms/fr':>7} {'ms/fr':>7} {'ms/fr':>7} {'ms/fr':>7} "
        f"{'ms/fr':>7} {'fps':>7} {'fps':>7}"
    )
    for label, r in rows:
        f = r["frames"]
        per = {
            k: 1000 * r.get(k, 0.0) / f
            for k in ("deformation", "metrics", "rendering", "encoding", "export")
        }
        loop = sum(per.values()) / 1000 * f
        print(
            f"{label:<40} {r.get('weights', 0):8.2f} {r.get('setup', 0):6.2f} "
            f"{per['deformation']:7.1f} {per['metrics']:7.1f} {per['rendering']:7.1f} "
            f"{per['encoding']:7.1f} {per['export']:7.1f} {f / loop:7.1f} "
            f"{f / r['wall']:7.2f}"
        )
    print(
        "loop fps = frames / (deformation + metrics + rendering + encoding + export); "
        "e2e fps = frames / wall time of the whole command (start-up, loading, weights, "
        "scene set-up included). Metrics include the heartbeat's ejection fraction sampled "
        "densely once per run."
    )
    print_issue15(disk, metrics)


if __name__ == "__main__":
    main()
