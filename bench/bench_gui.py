"""Window benchmark: event-loop stalls while 100k x 30 weights compute, playback frames per
second at 100k vertices, time from "open" to the first animated frame, and memory.

Playback is measured in the same run: the window with its level-of-detail proxy (what a user
sees while playing: under software GL rendered at the view's reduced resolution, see
``LOD_RENDER_SCALE``), the window at full detail, and a bare tuned pyvistaqt loop (no MSAA, no
auto-update, points assigned and rendered, nothing else) at the full mesh's and at the proxy's
size, the same view size, and the proxy at the window's playing resolution (the window's
floor). The window's CPU time per frame is split into its stages (motion, deform, normals,
metrics, glyphs, render, and Qt: the rest of the frame), and the CPU time the window's process
and its GUI thread spend per frame outside the render call (software GL rasterizes in helper
threads of the process: the process CPU inside the render is printed too), and the CPU per
frame of the process's threads by kind (the GUI thread, llvmpipe's rasterizer threads, the
others) for every playback. ``--profile`` adds the top functions of a cProfile of one proxy
playback.

Runs a real MainWindow (needs a display: `make bench` uses Xvfb when there is none) and prints
a table; it asserts nothing about time.

    .venv/bin/python bench/bench_gui.py [--vertices 100000] [--free 22] [--play-seconds 4]
                                        [--rounds 3] [--profile]

The five playbacks alternate, ``--rounds`` times (``--play-seconds`` each; each round starts
with the next one), and the median of each is printed: on a shared machine the load drifts
between minutes.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np


def ellipsoid(path: Path, vertices: int) -> None:
    import pyvista as pv

    res = int(np.sqrt(vertices / 2)) + 1
    m = pv.Sphere(radius=1.0, theta_resolution=2 * res, phi_resolution=res).triangulate().clean()
    m.points *= np.array([40.0, 30.0, 55.0])
    m.save(str(path))


def rss_mb() -> float:
    for line in open("/proc/self/status"):
        if line.startswith("VmRSS"):
            return int(line.split()[1]) / 1024
    return float("nan")


STAGES = ("motion", "deform", "normals", "metrics", "glyphs", "render")
#: CPU clocks summed over a playback: the process's (all threads) and the GUI thread's, whole
#: frames and inside the render call alone.
CLOCKS = ("process cpu", "gui thread cpu", "render process cpu", "render gui thread cpu")
#: Kinds of the process's threads whose CPU per frame is printed (by thread name).
THREAD_KINDS = ("gui thread", "llvmpipe", "other threads")


def threads_cpu() -> dict[str, float]:
    """CPU seconds so far of this process's threads by kind (Linux /proc; empty elsewhere)."""
    out = dict.fromkeys(THREAD_KINDS, 0.0)
    task = Path("/proc/self/task")
    if not task.is_dir():
        return {}
    hz = os.sysconf("SC_CLK_TCK")
    for tid in os.listdir(task):
        try:
            name = (task / tid / "comm").read_text().strip()
            fields = (task / tid / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:  # the thread ended meanwhile
            continue
        kind = (
            "gui thread"
            if int(tid) == os.getpid()
            else "llvmpipe"
            if name.startswith("llvmpipe")
            else "other threads"
        )
        out[kind] += (int(fields[11]) + int(fields[12])) / hz  # utime + stime
    return out


def add_cpu(acc: dict[str, float], c0: dict[str, float], c1: dict[str, float]) -> None:
    for kind in c1:
        acc[kind] = acc.get(kind, 0.0) + c1[kind] - c0.get(kind, 0.0)


def bare_loop(
    points_per_frame: list,
    faces: np.ndarray,
    size: tuple[int, int],
    seconds: float,
    scale: float = 1.0,
    cpu: dict[str, float] | None = None,
) -> float:
    """Frames per second of a bare pyvistaqt loop: assign the points, render, repeat.

    ``scale`` < 1 renders at that fraction of the view's side, scaled up by the widget (as the
    window does while playing); ``cpu`` accumulates the threads' CPU seconds by kind and
    ``"frames"``."""
    import pyvista as pv
    from PyQt5 import QtCore
    from pyvistaqt import QtInteractor

    from medideform.core.normals import vertex_normals

    plotter = QtInteractor(None, multi_samples=0, auto_update=False)
    plotter.resize(*size)
    plotter.show()
    mesh = pv.PolyData(
        points_per_frame[0].copy(), np.hstack([np.full((len(faces), 1), 3), faces]).ravel()
    )
    mesh.point_data["Normals"] = vertex_normals(points_per_frame[0], faces)
    mesh.point_data.active_normals_name = "Normals"
    plotter.add_mesh(mesh, color=(0.8, 0.3, 0.27), smooth_shading=True)
    plotter.set_background((0.05, 0.06, 0.08), top=(0.16, 0.18, 0.22))
    plotter.reset_camera()
    QtCore.QCoreApplication.processEvents()
    rw = plotter.ren_win
    rw.Render()
    if scale < 1.0:
        w, h = rw.GetSize()
        rw.SetDPI(round(rw.GetDPI() * scale))
        rw.SetSize(round(w * scale), round(h * scale))
    frames, t0, c0 = 0, time.perf_counter(), threads_cpu()
    while time.perf_counter() - t0 < seconds:
        mesh.points[:] = points_per_frame[frames % len(points_per_frame)]
        mesh.GetPoints().Modified()
        rw.Render()
        QtCore.QCoreApplication.processEvents()
        frames += 1
    fps = frames / (time.perf_counter() - t0)
    if cpu is not None:
        add_cpu(cpu, c0, threads_cpu())
        cpu["frames"] = cpu.get("frames", 0) + frames
    plotter.close()
    return fps


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vertices", type=int, default=100_000)
    ap.add_argument("--free", type=int, default=22)
    ap.add_argument("--play-seconds", type=float, default=4.0)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--profile", action="store_true", help="cProfile one proxy playback")
    args = ap.parse_args()

    from PyQt5 import QtCore

    from medideform.core import warmup
    from medideform.gui.app import MainWindow, create_app
    from medideform.io.controls import ControlPoints
    from medideform.session import Session, limit_blas_threads

    limit_blas_threads()  # as the medideform command does in every process (the window's too)

    tmp = Path(tempfile.mkdtemp())
    mesh = tmp / "ellipsoid.vtp"
    ellipsoid(mesh, args.vertices)
    app = create_app()
    win = MainWindow(Session(cache_dir=False), interactive=False)
    win.resize(1400, 860)
    win.show()
    s = win.session
    results: dict[str, float] = {}
    profile_text: list = []

    def wait(cond, timeout=600.0):
        loop = QtCore.QEventLoop()
        t0 = time.perf_counter()
        chk = QtCore.QTimer()
        chk.setInterval(20)
        chk.timeout.connect(lambda: (cond() or time.perf_counter() - t0 > timeout) and loop.quit())
        chk.start()
        if not cond():
            loop.exec_()
        chk.stop()

    gaps: list[float] = []  # between ticks while the worker runs
    after: list[float] = []  # the gaps once it finished: installing and redrawing the result
    last = [time.perf_counter()]

    def tick():
        now = time.perf_counter()
        worker = win.weights._worker
        running = worker is not None and worker.isRunning()
        (gaps if running else after).append(now - last[0])
        last[0] = now

    probe = QtCore.QTimer()
    probe.setInterval(10)
    probe.timeout.connect(tick)

    def run() -> None:
        warmup()
        t0 = time.perf_counter()
        win.open_path(str(mesh), motion="breathing")
        wait(lambda: not win.loading and s.has_mesh)
        wait(lambda: s.weights_ready and not win.weights.busy)
        results["open to first frame (s)"] = float(win.first_frame_s or time.perf_counter() - t0)
        n = len(s.rest_points)
        rng = np.random.default_rng(0)
        lo, hi = s.rest_points.min(0), s.rest_points.max(0)
        cp = s.controls
        free = lo + (hi - lo) * rng.uniform(0.2, 0.8, size=(args.free, 3))
        win.weights.enabled = False
        s.set_controls(
            ControlPoints(
                points=np.vstack([cp.points, free]),
                labels=list(cp.labels) + [f"B{i}" for i in range(args.free)],
                is_hull=np.r_[cp.is_hull, np.zeros(args.free, bool)],
            )
        )
        win.weights.enabled = True
        gaps.clear()
        after.clear()
        last[0] = time.perf_counter()
        probe.start()
        t1 = time.perf_counter()
        win.weights.start_now()
        wait(lambda: s.weights_ready)
        took = time.perf_counter() - t1
        wait(lambda: False, 1.0)  # let the result be drawn while the probe still ticks
        results[f"weights {n:,} x {len(s.controls.points)} in the window (s)"] = took
        probe.stop()
        g = np.array(gaps[1:]) * 1000
        results["worst event-loop stall while computing (ms)"] = float(g.max()) if len(g) else 0.0
        results["99th percentile stall (ms)"] = float(np.percentile(g, 99)) if len(g) else 0.0
        results["stall when the new weights are drawn (ms)"] = 1000 * max(after, default=0.0)
        wait(lambda: win._curve is None, 300)
        vp = win.viewport
        k = 0 if vp.proxy_rows is None else len(vp.proxy_rows)
        results["proxy vertices (of the mesh's)"] = k
        results["proxy triangles"] = vp.proxy.n_cells if k else 0
        # CPU seconds per stage, frames and wall seconds summed over the rounds
        split = {
            label: {"frames": 0.0, "wall": 0.0, **{st: 0.0 for st in STAGES + CLOCKS}}
            for label in ("full", "proxy")
        }

        threads: dict[str, dict[str, float]] = {}

        def play(label: str, lod: bool) -> float:
            vp.lod_enabled = lod
            f0 = win.timeline.frames_shown
            c0 = dict(vp.cpu)
            t0 = threads_cpu()
            p0, g0 = time.process_time(), time.thread_time()
            win.play(True)
            t2 = time.perf_counter()
            wait(lambda: time.perf_counter() - t2 > args.play_seconds)
            frames = win.timeline.frames_shown - f0
            wall = time.perf_counter() - t2
            p1, g1 = time.process_time(), time.thread_time()
            win.play(False)
            th = threads.setdefault(f"window, {label}", {})
            add_cpu(th, t0, threads_cpu())
            th["frames"] = th.get("frames", 0) + frames
            acc = split[label]
            acc["frames"] += frames
            acc["wall"] += wall
            acc["process cpu"] += p1 - p0
            acc["gui thread cpu"] += g1 - g0
            for st, key in (
                *((st, st) for st in STAGES),
                ("render process cpu", "render_process"),
                ("render gui thread cpu", "render_thread"),
            ):
                acc[st] += vp.cpu[key] - c0.get(key, 0.0)
            vp.lod_enabled = True
            return frames / wall

        times = np.linspace(0, s.period, 12, endpoint=False)
        frames = [s.deformed_points(t=float(t)) for t in times]
        size = (vp.plotter.width(), vp.plotter.height())
        proxy_faces = vp.proxy.faces.reshape(-1, 4)[:, 1:] if k else None
        scale = vp.lod_render_scale if vp.software_gl else 1.0
        fps: dict[str, list[float]] = {
            "full": [],
            "proxy": [],
            "bare": [],
            "bare proxy": [],
            "bare proxy reduced": [],
        }
        proxy_frames = [f[vp.proxy_rows] for f in frames] if k else []
        runs = {
            "full": lambda: play("full", False),
            "proxy": lambda: play("proxy", True),
            "bare": lambda: bare_loop(
                frames,
                np.asarray(s.faces),
                size,
                args.play_seconds,
                cpu=threads.setdefault("bare loop, full mesh", {}),
            ),
        }
        if k:
            runs["bare proxy"] = lambda: bare_loop(
                proxy_frames,
                proxy_faces,
                size,
                args.play_seconds,
                cpu=threads.setdefault("bare loop, proxy", {}),
            )
            if scale < 1.0:
                runs["bare proxy reduced"] = lambda: bare_loop(
                    proxy_frames,
                    proxy_faces,
                    size,
                    args.play_seconds,
                    scale,
                    cpu=threads.setdefault("bare loop, proxy reduced", {}),
                )
        order = list(runs)
        for r in range(args.rounds):
            # Each round starts one later: a load drifting within a round biases none of them.
            for key in order[r % len(order) :] + order[: r % len(order)]:
                fps[key].append(runs[key]())
        med = {key: float(np.median(v)) if v else float("nan") for key, v in fps.items()}
        fps_full, fps_proxy, bare_full, bare_proxy = (
            med["full"],
            med["proxy"],
            med["bare"],
            med["bare proxy"],
        )
        results["window playback, proxy while playing (frames/s)"] = fps_proxy
        results[f"window playback at full detail, {n:,} vertices (frames/s)"] = fps_full
        results[f"bare pyvistaqt loop, {n:,} vertices (frames/s)"] = bare_full
        results[f"bare pyvistaqt loop, proxy's {k:,} vertices (frames/s)"] = bare_proxy
        results["window's render scale while playing (of the view's side)"] = scale
        bare_reduced = med["bare proxy reduced"]
        results["bare pyvistaqt loop, proxy at the playing resolution (frames/s)"] = bare_reduced
        results["window proxy / bare loop at full size"] = fps_proxy / bare_full
        results["window proxy / bare loop at proxy size"] = fps_proxy / bare_proxy
        results["window proxy / bare loop, proxy at the playing resolution"] = (
            fps_proxy / bare_reduced
        )
        results["window full / bare loop at full size"] = fps_full / bare_full
        for label, acc in split.items():
            n_frames = max(acc["frames"], 1.0)
            per = {st: 1000 * acc[st] / n_frames for st in STAGES}
            per["Qt and the rest"] = 1000 * acc["wall"] / n_frames - sum(per.values())
            for st, ms in per.items():
                results[f"{label}: {st} per frame (ms)"] = ms
            per_clock = {c: 1000 * acc[c] / n_frames for c in CLOCKS}
            results[f"{label}: process CPU per frame outside the render (ms)"] = (
                per_clock["process cpu"] - per_clock["render process cpu"]
            )
            outside = per_clock["gui thread cpu"] - per_clock["render gui thread cpu"]
            results[f"{label}: GUI thread CPU per frame outside the render (ms)"] = outside
            # What the GUI thread spends beyond the render and the timed stages: Qt (events,
            # the panels' repaints, composing the view's frame into the window).
            results[f"{label}: Qt, GUI thread CPU per frame beyond render and stages (ms)"] = (
                outside - sum(per[st] for st in STAGES if st != "render")
            )
            results[f"{label}: process CPU per frame inside the render (ms)"] = per_clock[
                "render process cpu"
            ]
        for label, th in threads.items():
            n_frames = max(th.get("frames", 0.0), 1.0)
            for kind in THREAD_KINDS:
                if kind in th:
                    results[f"{label}: {kind} CPU per frame (ms)"] = 1000 * th[kind] / n_frames
        if args.profile:
            import cProfile
            import pstats

            prof = cProfile.Profile()
            prof.enable()
            play("proxy", True)
            prof.disable()
            profile_text.append(pstats.Stats(prof).sort_stats("tottime"))
        results["view size (pixels)"] = size[0] * size[1]
        results["memory, resident (MB)"] = rss_mb()
        win.close()
        app.quit()

    QtCore.QTimer.singleShot(200, run)
    app.exec_()
    print("| measure | value |\n|---|---:|")
    for k, v in results.items():
        print(f"| {k} | {v:.2f} |")
    for stats in profile_text:
        print("\ncProfile of one proxy playback (GUI thread, by own time):")
        stats.print_stats(15)


if __name__ == "__main__":
    main()
