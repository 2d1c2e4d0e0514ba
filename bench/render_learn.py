"""Render frames of the bivme epicardial motion transferred onto the bundled heart (PNG).

Learns the epicardium, transfers it (automatic landmarks, similarity, refit), exports 25
frames through ``animate`` and draws frames 0, 5, 10, 15, 20 from the front and the side,
coloured by displacement (mm) over the rest shape (translucent). Needs a display (xvfb-run).

    PYTHONPATH=. xvfb-run -a .venv/bin/python bench/render_learn.py docs/img/learn-transfer.png
"""

from __future__ import annotations

import csv
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
BIVME = REPO / "tests" / "data" / "4d" / "bivme-patient1"
HEART = REPO / "datasets_synthetic" / "heart.vtp"
SHOWN = (0, 5, 10, 15, 20)


def main(out: str) -> None:
    import pyvista as pv

    from medideform.cli import main as cli

    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        frames = [str(BIVME / f"patient1_EPICARDIAL_{k:03d}.vtk") for k in range(25)]
        assert cli(["learn", *frames, "--out", str(d / "epi.json")]) == 0
        assert cli(["transfer", str(d / "epi.json"), str(HEART), "--out", str(d / "h.json")]) == 0
        assert (
            cli(
                [
                    "animate",
                    str(HEART),
                    "--motion",
                    "learned",
                    "--set",
                    f"file={d / 'h.json'}",
                    "--frames",
                    "25",
                    "--export-dir",
                    str(d / "f"),
                    "--metrics",
                    str(d / "m.csv"),
                    "--cache-dir",
                    str(d / "cache"),
                ]
            )
            == 0
        )
        with (d / "m.csv").open() as fh:
            vols = [float(r["volume_ml"]) for r in csv.DictReader(fh)]
        rest = pv.read(str(d / "f" / "frame_0000.vtp"))
        p = pv.Plotter(shape=(2, len(SHOWN)), window_size=(1500, 660), off_screen=True)
        for j, k in enumerate(SHOWN):
            mesh = pv.read(str(d / "f" / f"frame_{k:04d}.vtp"))
            mesh["displacement (mm)"] = np.linalg.norm(mesh.points - rest.points, axis=1)
            for i, view in enumerate(("xz", "yz")):
                p.subplot(i, j)
                if k:  # the rest shape under frame 0 itself would only z-fight
                    p.add_mesh(rest, color="white", opacity=0.15)
                p.add_mesh(
                    mesh,
                    scalars="displacement (mm)",
                    clim=[0, 30],
                    cmap="viridis",
                    show_scalar_bar=(i == 0 and j == len(SHOWN) - 1),
                )
                p.camera_position = view
                p.add_text(f"frame {k}: {vols[k]:.0f} mL", font_size=9)
        p.screenshot(out)
    print(f"wrote {out}")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "learn-transfer.png")
