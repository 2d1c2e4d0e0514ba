"""``make bench``: every benchmark in turn, then issue 15's figures as ratios to their baselines.

Each bench runs as its own process (its output shown as it comes); each measures its
baselines in the same minutes as the figure they divide (see bench/README.md). The summary
at the end collects the ratios from their outputs, with their targets; a figure a bench did
not print says so instead of being left out.

    python bench/run_all.py [--skip NAME ...]
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
#: The benches ``make bench`` runs, in order (bench_gui needs a display: the Makefile gives one).
BENCHES = ("bench_weights", "bench_animate", "bench_launch", "bench_gui", "bench_batch")

_NUM = r"([0-9][0-9.,]*)"
#: (label, bench, pattern, how to read the match into (figure text, ratio, target text)).
FIGURES = [
    (
        "weights vs TPS basis, {0}",
        "bench_weights",
        re.compile(rf"^\|\s*(sphere|colon)[^|]*\|\s*{_NUM}\s*\|\s*{_NUM}\s*\|\s*{_NUM}\s*\|\s*$"),
        lambda m: (m[1], f"{m[2]} s vs {m[3]} s", m[4], "<= 0.8x"),
    ),
    (
        "incremental vs full solve, {0}",
        "bench_weights",
        re.compile(
            rf"^\|\s*((?:move|add|remove) one control)\s*"
            rf"\|\s*{_NUM}\s*\|\s*{_NUM}\s*\|\s*{_NUM}\s*\|"
        ),
        lambda m: (m[1], f"{m[2]} s vs {m[3]} s", m[4], "<= 0.3x"),
    ),
    (
        "frames vs numpy writing the same bytes, {0}",
        "bench_animate",
        re.compile(
            rf"^\s*(VTP \+ \.pvd|VTKHDF)[^:]*: export {_NUM} ms/frame vs numpy writing the same "
            rf"bytes {_NUM} ms/frame: {_NUM}x"
        ),
        lambda m: (m[1], f"{m[2]} ms vs {m[3]} ms a frame", m[4], "<= 2x"),
    ),
    (
        "metrics per frame vs the 5 ms target{0}",
        "bench_animate",
        re.compile(rf"^\s*metrics {_NUM} ms/frame \(target <= 5 ms: {_NUM}x"),
        lambda m: ("", f"{m[1]} ms a frame", m[2], "<= 1x"),
    ),
    (
        "first launch: first solve vs a warm solve{0}",
        "bench_launch",
        re.compile(rf"first solve {_NUM} s vs a warm solve {_NUM} s: {_NUM}x"),
        lambda m: ("", f"{m[1]} s vs {m[2]} s", m[3], "~1x"),
    ),
    (
        "playback: window (proxy) vs bare pyvistaqt loop at full size{0}",
        "bench_gui",
        re.compile(rf"^\|\s*window proxy / bare loop at full size\s*\|\s*{_NUM}\s*\|"),
        lambda m: ("", "frames/s over frames/s", m[1], "> 1x"),
    ),
    (
        "playback: window (proxy) vs bare loop drawing the proxy at the playing resolution{0}",
        "bench_gui",
        re.compile(
            rf"^\|\s*window proxy / bare loop, proxy at the playing resolution\s*\|\s*{_NUM}\s*\|"
        ),
        lambda m: ("", "frames/s over frames/s (the window's floor)", m[1], "~1x"),
    ),
    (
        "playback at 100k: window frames/s (proxy while playing) vs the 30 fps aim{0}",
        "bench_gui",
        re.compile(rf"^\|\s*window playback, proxy while playing \(frames/s\)\s*\|\s*{_NUM}\s*\|"),
        lambda m: ("", f"{m[1]} frames/s vs 30", f"{float(m[1]) / 30:.2f}", ">= 1x"),
    ),
]


def run(name: str) -> tuple[list[str], int, float]:
    """Run ``bench/<name>.py``, echoing its output; returns its lines, exit code, seconds."""
    print(f"\n=== {name} ===", flush=True)
    t0 = time.perf_counter()
    proc = subprocess.Popen(
        [sys.executable, str(HERE / f"{name}.py")], stdout=subprocess.PIPE, text=True, bufsize=1
    )
    lines = []
    assert proc.stdout is not None
    for line in proc.stdout:
        sys.stdout.write(line)
        sys.stdout.flush()
        lines.append(line.rstrip("\n"))
    return lines, proc.wait(), time.perf_counter() - t0


def summary(outputs: dict[str, list[str]]) -> list[str]:
    """Issue 15's ratios found in the benches' outputs, one line each."""
    rows = []
    for label, bench, pattern, read in FIGURES:
        if bench not in outputs:
            rows.append(f"  {label.format('')}: not run")
            continue
        found = {}
        for line in outputs[bench]:
            m = pattern.search(line)
            if m is not None:
                key, figure, ratio, target = read(m)
                found.setdefault(key, (figure, ratio, target))  # the first table's row
        if not found:
            rows.append(f"  {label.format('')}: not found in {bench}'s output")
        for key, (figure, ratio, target) in found.items():
            rows.append(f"  {label.format(key)}: {figure}: {ratio}x (target {target})")
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--skip", nargs="*", default=[], choices=BENCHES, help="benches not to run")
    args = ap.parse_args()
    outputs, failed = {}, []
    for name in BENCHES:
        if name in args.skip:
            continue
        lines, code, secs = run(name)
        outputs[name] = lines
        print(f"=== {name}: {secs:.0f} s{'' if code == 0 else f', exit {code}'}", flush=True)
        if code != 0:
            failed.append(name)
    print("\n=== issue 15, every figure as a ratio to its baseline of the same run ===")
    print("\n".join(summary(outputs)))
    if failed:
        raise SystemExit(f"failed: {', '.join(failed)}")


if __name__ == "__main__":
    main()
