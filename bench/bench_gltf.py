"""Morph targets needed per motion and organ, and what sharing an animation costs.

For each bundled organ (datasets_synthetic/*.vtp) and real mesh (tests/data/meshes) and each
built-in cyclic motion, runs the real ``medideform animate`` with ``--gltf`` (and, with
``--sizes``, a video, the VTP series and the page of the same animation) and prints a table:
the number of morph targets R it chose, the worst vertex error as a fraction of the
bounding-box diagonal, and the sizes of the GLB, the page, the MP4 and the VTP series. A motion
that needs more than 8 targets is shown as refused with the R it asked for. With ``--page``
it also times headless Chromium opening one page (wall clock, vs an empty page). Prints
figures; never asserts.

    python bench/bench_gltf.py [--sizes] [--page] [--fps 30] [--organs heart.vtp ...]
                               [--motions heartbeat ...]
"""

from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ORGANS = sorted((ROOT / "datasets_synthetic").glob("*.vtp")) + sorted(
    p
    for p in (ROOT / "tests" / "data" / "meshes").iterdir()
    if p.suffix in (".vtk", ".ply", ".vtp", ".stl", ".obj")
)
MOTIONS = ("heartbeat", "breathing", "stomach")
LINE_RE = re.compile(r"morph targets: (\d+) .*?worst vertex error ([0-9.e+-]+) of the")
NEEDS_RE = re.compile(r"needs (\d+) targets")


def size_of(path: Path) -> int:
    if path.is_dir():
        return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())
    return path.stat().st_size if path.exists() else 0


def mb(n: int) -> str:
    return f"{n / 1e6:.2f}" if n else "-"


def run(mesh: Path, motion: str, out: Path, cache: Path, fps: float, sizes: bool) -> dict:
    cmd = [
        sys.executable,
        "-m",
        "medideform",
        "animate",
        str(mesh),
        "--motion",
        motion,
        "--fps",
        str(fps),
        "--gltf",
        str(out / "a.glb"),
        "--cache-dir",
        str(cache),
    ]
    if sizes:
        cmd += [
            "--html",
            str(out / "a.html"),
            "--video",
            str(out / "a.mp4"),
            "--size",
            "640x480",
            "--export-dir",
            str(out / "frames"),
        ]
    t0 = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    m = LINE_RE.search(r.stdout)
    row = {"organ": mesh.name, "motion": motion, "wall": wall}
    if r.returncode == 0 and m:
        row.update(R=m.group(1), err=f"{float(m.group(2)):.1e}")
    else:
        need = NEEDS_RE.search(r.stderr)
        row.update(
            R=f"refused (needs {need.group(1)})" if need else "error",
            err=r.stderr.strip().splitlines()[-1][:60] if r.stderr.strip() else "",
        )
    for key, name in (("glb", "a.glb"), ("html", "a.html"), ("mp4", "a.mp4"), ("vtp", "frames")):
        row[key] = size_of(out / name)
    return row


def page_load(html: Path, prof: Path) -> tuple[float, float]:
    """Wall seconds for headless Chromium to screenshot the page, and an empty page."""

    def shot(url: str) -> float:
        t0 = time.perf_counter()
        subprocess.run(
            [
                "chromium",
                "--headless",
                "--no-sandbox",
                "--disable-gpu",
                "--disable-background-networking",
                "--no-first-run",
                f"--user-data-dir={prof}",
                "--window-size=1280,800",
                "--virtual-time-budget=500",
                f"--screenshot={prof / 'shot.png'}",
                url,
            ],
            capture_output=True,
            check=True,
        )
        return time.perf_counter() - t0

    empty = html.parent / "empty.html"
    empty.write_text("<!DOCTYPE html><title>empty</title>")
    shot(empty.as_uri())  # warm the profile
    # ?t=0: paused after the first frame, so the time is loading + decoding + one render
    # (a playing page renders every frame the virtual-time budget allows).
    return shot(html.as_uri() + "?t=0"), shot(empty.as_uri())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", action="store_true", help="also write MP4, VTP series, page")
    ap.add_argument("--page", action="store_true", help="time Chromium opening the pages")
    ap.add_argument("--fps", type=float, default=30.0)
    ap.add_argument("--organs", nargs="*", default=None, help="file names (default: all)")
    ap.add_argument("--motions", nargs="*", default=list(MOTIONS))
    args = ap.parse_args()
    organs = [m for m in ORGANS if args.organs is None or m.name in args.organs]
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        cache = tmp / "cache"
        print(
            f"{'organ':<28} {'motion':<10} {'R':>18} {'worst err':>10} {'GLB MB':>7} "
            f"{'page MB':>7} {'MP4 MB':>7} {'VTP MB':>7} {'load s':>7}"
        )
        for mesh in organs:
            for motion in args.motions:
                out = tmp / f"{mesh.stem}-{motion}"
                out.mkdir()
                row = run(mesh, motion, out, cache, args.fps, args.sizes)
                load = ""
                if args.page and (out / "a.html").exists() and shutil.which("chromium"):
                    full, empty = page_load(out / "a.html", tmp / "prof")
                    load = f"{full:.2f}/{empty:.2f}"
                print(
                    f"{row['organ']:<28} {row['motion']:<10} {row['R']:>18} {row['err']:>10} "
                    f"{mb(row['glb']):>7} {mb(row['html']):>7} {mb(row['mp4']):>7} "
                    f"{mb(row['vtp']):>7} {load:>7}",
                    flush=True,
                )
                shutil.rmtree(out)
    if args.page:
        print("load s: wall seconds of headless Chromium screenshotting the page / an empty page")


if __name__ == "__main__":
    main()
