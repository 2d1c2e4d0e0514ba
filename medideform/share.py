"""Share an animation: the session's motion as exact glTF morph targets (.glb) and one offline page.

``plan_morph_export`` fits the targets before anything is written (so a motion the targets
cannot follow is refused with nothing on disk); ``MorphExport.write`` writes the GLB and/or the
page once the frames (and their metrics) are made.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from medideform.core.morph import MorphFit, fit_morph_targets, vertex_normals
from medideform.errors import ExportError, MedideformError
from medideform.formats import GLB_SUFFIXES, HTML_SUFFIXES

#: Worst vertex error accepted by default, as a fraction of the rest mesh's bounding-box diagonal.
MORPH_TOLERANCE = 1e-3
#: Most targets chosen automatically: what many viewers blend at once.
MAX_TARGETS = 8
#: Most targets a user may force with --targets.
MAX_FORCED_TARGETS = 64


def check_targets(value: int | None) -> int | None:
    """Validate a ``--targets`` count (``None``: choose automatically)."""
    if value is not None and not 1 <= value <= MAX_FORCED_TARGETS:
        raise MedideformError(
            f"--targets {value}: give a number of morph targets from 1 to {MAX_FORCED_TARGETS}"
        )
    return value


def key_times(times: ArrayLike, period: float) -> NDArray[np.float64]:
    """Frame times plus the time that closes the loop (where the next cycle's frame 0 would be),
    so a viewer looping the clip plays the cycle at its real length without a jump."""
    t = np.asarray(times, dtype=np.float64).reshape(-1)
    step = t[1] - t[0] if len(t) > 1 else period
    return np.append(t, t[-1] + step)


@dataclass
class MorphExport:
    """A fitted morph animation of a session, ready to write.

    Attributes
    ----------
    fit : the morph basis (control space) and per-key weights.
    times : (K,) key times, s: the frames' times and the loop end.
    frames : number of animation frames (``K - 1``).
    diagonal_mm : the rest mesh's bounding-box diagonal.
    tolerance : accepted error, fraction of the diagonal.
    forced : True when the user fixed the number of targets.
    """

    session: object
    fit: MorphFit
    times: NDArray[np.float64]
    frames: int
    diagonal_mm: float
    tolerance: float
    forced: bool

    @property
    def rank(self) -> int:
        return self.fit.rank

    @property
    def relative_error(self) -> float:
        """Worst vertex error over the frames as a fraction of the diagonal."""
        return self.fit.error / self.diagonal_mm if self.diagonal_mm > 0 else 0.0

    def summary(self) -> str:
        """One line: the number of targets and the worst error."""
        how = "forced" if self.forced else f"tolerance {self.tolerance:.0e} of the diagonal"
        parts = f"{self.fit.modes} modes + 1 offset, " if self.fit.offset else ""
        return (
            f"morph targets: {self.rank} ({parts}{how}), worst vertex error "
            f"{self.relative_error:.2e} of the {self.diagonal_mm:.1f} mm bounding-box "
            f"diagonal ({self.fit.error:.4f} mm) over {self.frames} frames"
        )

    def animation(self, name: str = "organ", extras: dict | None = None):
        """The ``MorphAnimation`` (targets in mm, normals fitted over the frames)."""
        from medideform.io.gltf import MorphAnimation

        s = self.session
        w = s.weights
        rest = np.asarray(s.rest_points)
        faces = np.asarray(s.faces)
        n0 = vertex_normals(rest, faces)
        r = self.rank
        targets = np.einsum("ij,kjc->kic", w, self.fit.basis)
        coef = self.fit.coefficients
        # Normals are not linear in the positions, so each target's normal delta is the
        # least-squares fit, over the frames, of the true frame normals' change (normal
        # equations accumulated frame by frame: memory stays one frame).
        gram = coef.T @ coef
        rhs = np.zeros((r, len(rest), 3))
        for k, t in enumerate(self.times):
            nk = vertex_normals(s.deformed_points(controls=s.controls_at(float(t))), faces)
            rhs += coef[k][:, None, None] * (nk - n0)[None]
        tn = (
            np.linalg.lstsq(gram, rhs.reshape(r, -1), rcond=None)[0].reshape(r, -1, 3)
            if r
            else np.zeros((0, len(rest), 3))
        )
        return MorphAnimation(
            rest=rest,
            faces=faces,
            normals=n0,
            target_positions=targets,
            target_normals=tn,
            times=self.times,
            weights=coef,
            name=name,
            target_names=[f"mode{k + 1}" for k in range(self.fit.modes)]
            + (["offset"] if self.fit.offset else []),
            extras=extras or {},
        )

    def write(
        self,
        glb: Path | None = None,
        html: Path | None = None,
        *,
        rows: Sequence[dict] = (),
        ejection: tuple | None = None,
        title: str = "",
        protect: Sequence[Path] = (),
    ) -> list[Path]:
        """Write the GLB and/or the page; returns the files written."""
        from medideform.io.atomic import same_file
        from medideform.io.gltf import glb_bytes, write_glb

        for out in (glb, html):
            if out is not None and any(same_file(out, p) for p in protect):
                raise ExportError(f"{out} is an input file; choose another name")
        s = self.session
        motion = s.motion.name if s.motion is not None else "none"
        name = Path(s.mesh_path).stem if s.mesh_path is not None else "organ"
        extras = {
            "source": name,
            "motion": motion,
            "motionParameters": dict(s.motion_params),
            "units": "metres; converted from LPS millimetres",
            "axes": "+X patient left, +Y superior, +Z anterior (proper rotation of LPS)",
            "frames": self.frames,
            "period_s": float(s.period),
            "morphTargets": self.rank,
            "worstErrorOfDiagonal": self.relative_error,
        }
        anim = self.animation(name=name, extras=extras)
        written: list[Path] = []
        if glb is not None:
            written.append(write_glb(glb, anim))
        if html is not None:
            from medideform.io.page import write_page

            data = glb_bytes(anim)
            written.append(
                write_page(
                    html,
                    data,
                    times=self.times[:-1],
                    rows=rows,
                    ejection=ejection,
                    title=title or f"{name}: {motion}",
                    duration=float(self.times[-1]),
                    period=float(s.period),
                    subtitle=(
                        f"{len(anim.rest)} vertices, {self.frames} frames over "
                        f"{self.times[-1]:.3g} s, {self.rank} morph targets "
                        f"(worst error {self.relative_error:.1e} of the diagonal) · "
                        "made with medideform"
                    ),
                )
            )
        return written


def plan_morph_export(
    session, times: ArrayLike, targets: int | None = None, tolerance: float = MORPH_TOLERANCE
) -> MorphExport:
    """Fit the morph targets of the session's motion over ``times`` (weights must be ready).

    Raises
    ------
    ExportError
        No number of targets up to ``MAX_TARGETS`` keeps the worst vertex within ``tolerance``
        of the diagonal (and ``targets`` was not given): the message says how many would.
    """
    check_targets(targets)
    w = session.weights
    if w is None:
        raise MedideformError("the weights are not computed yet; compute them first")
    kt = key_times(times, session.period)
    rest = np.asarray(session.rest_points)
    diag = float(np.linalg.norm(rest.max(axis=0) - rest.min(axis=0))) if len(rest) else 0.0
    frame_controls = np.stack([session.controls_at(float(t)) for t in kt])
    try:
        fit = fit_morph_targets(
            w, session.control_points, frame_controls, tolerance=tolerance * diag, forced=targets
        )
    except ValueError as exc:
        raise MedideformError(f"--targets {targets}: {exc}") from exc
    exp = MorphExport(
        session=session,
        fit=fit,
        times=kt,
        frames=len(kt) - 1,
        diagonal_mm=diag,
        tolerance=tolerance,
        forced=targets is not None,
    )
    if targets is None and fit.rank > MAX_TARGETS:
        # The most modes that fit in MAX_TARGETS targets, with the offset target beside them.
        worst = fit.errors[MAX_TARGETS - 1] / diag
        raise ExportError(
            f"--gltf: {MAX_TARGETS} morph targets leave a worst vertex error of {worst:.1e} of "
            f"the bounding-box diagonal (tolerance {tolerance:.0e}); this motion needs "
            f"{fit.rank} targets: add --targets {fit.rank} to write them (some viewers blend "
            f"only {MAX_TARGETS}), or --targets {MAX_TARGETS} to accept the error"
        )
    if not math.isfinite(exp.relative_error):
        raise ExportError("--gltf: the motion gave non-finite vertex positions")
    return exp


# ---------------------------------------------------------------------------- the CLI's part
# The file name endings accepted for the outputs: GLB_SUFFIXES, HTML_SUFFIXES (formats).


def check_share_outputs(
    glb: str | None, html: str | None, targets: int | None, inputs: Sequence[Path]
) -> tuple[Path | None, Path | None]:
    """Validate ``--gltf``/``--html``/``--targets`` before anything is written."""
    from medideform.io.atomic import same_file

    check_targets(targets)
    if targets is not None and glb is None and html is None:
        raise MedideformError("--targets needs --gltf OUT.glb or --html OUT.html")
    out: list[Path | None] = []
    for flag, value, suffixes, what in (
        ("--gltf", glb, GLB_SUFFIXES, "binary glTF"),
        ("--html", html, HTML_SUFFIXES, "page"),
    ):
        if value is None:
            out.append(None)
            continue
        path = Path(value)
        if path.suffix.lower() not in suffixes:
            raise MedideformError(f"{flag} {value}: name the {what} {' or '.join(suffixes)}")
        if path.is_dir():
            raise MedideformError(f"{flag} {value}: is a folder; give a file name")
        if any(same_file(path, p) for p in inputs):
            raise MedideformError(f"{flag} {value}: is an input file; choose another name")
        out.append(path)
    if html is not None:
        from medideform.io.page import check_library

        check_library()
    return out[0], out[1]


def export_animation(
    session,
    times: ArrayLike,
    *,
    glb: str | Path | None = None,
    html: str | Path | None = None,
    targets: int | None = None,
    progress=None,
) -> tuple[list[Path], MorphExport]:
    """Fit, measure and write in one call (the window's File > Export animation).

    Parameters
    ----------
    session : Session with weights ready.
    times : (F,) frame times, s.
    glb, html : the files to write (at least one).
    targets : force this many morph targets.
    progress : ``progress(done, total)`` over the frames' metrics; False cancels.

    Returns
    -------
    (files written, the fitted export): its ``summary()`` is the line to show.
    """
    from medideform.errors import Cancelled

    if glb is None and html is None:
        raise MedideformError("choose a .glb or an .html file to export the animation to")
    exp = plan_morph_export(session, times, targets)
    rows: list[dict] = []
    t = np.asarray(times, dtype=np.float64).reshape(-1)
    if html is not None:
        for k, tk in enumerate(t):
            rows.append({"time_s": float(tk), **session.metrics(session.deformed_points(t=tk))})
            if progress is not None and progress(k + 1, len(t)) is False:
                raise Cancelled("export cancelled")
    ejection = (
        session.ejection_fraction()
        if (html is not None and session.requested_ejection_fraction() is not None)
        else None
    )
    protect = (Path(session.mesh_path),) if session.mesh_path is not None else ()
    written = exp.write(
        Path(glb) if glb else None,
        Path(html) if html else None,
        rows=rows,
        ejection=ejection,
        protect=protect,
    )
    return written, exp
