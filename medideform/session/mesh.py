"""The session's mesh: loading (converted to LPS mm), its unit and space, its hashes, its volume.

Qt-free and VTK-free (files go through ``medideform.io``).
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from psygnal import Signal

from medideform.errors import MedideformError
from medideform.formats import CONTROLS_SUFFIX
from medideform.metrics import VolumeMeter, preload_kernels


def label_options(labels, target_vertices, label_table) -> dict:
    """Label-map loading options in the form ``load_mesh`` and the session file take."""
    return {
        "labels": None if labels is None else [str(x) for x in labels],
        "target_vertices": None if target_vertices is None else int(target_vertices),
        "label_table": None if label_table is None else str(label_table),
    }


def organ_path(path: Path, slug: str) -> Path:
    """``liver.stl`` + ``kidney`` -> ``liver_kidney.stl`` (two-part suffixes kept whole)."""
    name = path.name
    for suffix in (CONTROLS_SUFFIX, ".nii.gz"):
        if name.lower().endswith(suffix):
            return path.with_name(f"{name[: -len(suffix)]}_{slug}{name[-len(suffix) :]}")
    return path.with_name(f"{path.stem}_{slug}{path.suffix}")


class SessionMesh:
    """The open mesh: rest vertices and faces (read-only), where it came from and in which unit.

    Parameters
    ----------
    unit : {"auto", "mm", "cm", "m"}
        Length unit of the files opened (``--unit``).
    export_unit, export_space : str, optional
        Unit and patient space of exports; ``None`` keeps the input file's.

    Signals
    -------
    loaded(report)
        A mesh was installed (``MeshReport``); emitted by the session once the controls and
        history that go with it are in place.
    """

    loaded = Signal(object)

    def __init__(
        self, unit: str = "auto", export_unit: str | None = None, export_space: str | None = None
    ) -> None:
        from medideform.io import units

        try:
            self.unit_option = units.check_unit(unit or "auto", "--unit")
        except ValueError as exc:
            raise MedideformError(str(exc)) from None
        self.set_export_frame(export_unit, export_space, ("--export-unit", "--export-space"))
        self.source_frame = units.INTERNAL
        self.rest: NDArray[np.float64] | None = None
        self.faces: NDArray[np.int64] | None = None
        self.path: Path | None = None
        self.report = None
        #: Hash of the loaded vertices and faces (what the weights depend on).
        self.key = ""
        self._sha256: str | None = None
        self.load_options: dict = {}
        self.volume: VolumeMeter | None = None
        self.rest_volume_mm3: float | None = None

    @property
    def is_open(self) -> bool:
        return self.rest is not None

    def need(self) -> None:
        """MedideformError unless a mesh is open."""
        if self.rest is None:
            raise MedideformError("open a mesh first")

    @property
    def sha256(self) -> str | None:
        """SHA-256 of the mesh file as opened (``None`` before a mesh is open), computed lazily."""
        if self._sha256 is None and self.path is not None:
            from medideform.io.project import sha256_file

            self._sha256 = sha256_file(self.path)
        return self._sha256

    @property
    def is_closed(self) -> bool:
        """True when the mesh encloses a volume (every edge shared by two triangles)."""
        return bool(self.volume is not None and self.volume.closed)

    @property
    def volume_basis(self) -> str | None:
        """What a volume is measured on: ``"closed surface"``, ``"N holes capped"``, or
        ``None`` (no volume can be measured)."""
        if self.volume is None:
            return None
        if self.volume.closed:
            return "closed surface"
        holes = self.volume.holes
        if holes:
            return f"{holes} hole{'s' if holes > 1 else ''} capped"
        return None

    # ------------------------------------------------------------------ units
    @property
    def export_unit(self) -> str | None:
        return self._export_unit

    @property
    def export_space(self) -> str | None:
        return self._export_space

    @property
    def export_frame(self):
        """The ``FileFrame`` exports are written in: the input's unit and space unless
        ``set_export_frame`` chose others."""
        from medideform.io.units import resolve_export

        return resolve_export(self.source_frame, self._export_unit, self._export_space)

    def set_export_frame(
        self,
        unit: str | None = None,
        space: str | None = None,
        names: tuple[str, str] = ("export unit", "export space"),
    ) -> None:
        """Write exports in ``unit`` (mm/cm/m) and ``space`` (LPS/RAS); None: the input's."""
        from medideform.io import units

        try:
            self._export_unit = units.check_unit(unit, names[0], allow_auto=False)
            self._export_space = units.check_space(space, names[1], allow_auto=False)
        except ValueError as exc:
            raise MedideformError(str(exc)) from None

    def unit_notice(self) -> str | None:
        """One line announcing a guessed unit other than mm for the open mesh, else None."""
        if self.report is None or self.path is None:
            return None
        return self.report.notice(self.path.name)

    # ------------------------------------------------------------------ loading
    def read(
        self,
        path: str | Path,
        *,
        decimate: int | float | None = None,
        keep: str = "all",
        unit: str | None = None,
        space: str = "auto",
        labels: Sequence[str] | None = None,
        target_vertices: int | None = None,
        label_table: str | Path | None = None,
    ) -> None:
        """Load ``path`` (``unit`` default: ``unit_option``) and install it; see ``install``."""
        from medideform.io.meshes import load_mesh

        # The kernels that install() needs load while the sandboxed reader runs.
        preload_kernels()
        opts = label_options(labels, target_vertices, label_table)
        loaded = load_mesh(
            path, decimate=decimate, keep=keep, unit=unit or self.unit_option, space=space, **opts
        )
        self.install(
            loaded,
            Path(path),
            {
                "decimate": decimate,
                "keep": keep,
                **{k: v for k, v in opts.items() if v is not None},
            },
        )

    def install(self, loaded, path: Path, options: dict) -> None:
        """Make ``loaded`` (a ``LoadedMesh``) the open mesh; ``options`` reopen it the same way."""
        pts = np.array(loaded.points, dtype=np.float64)
        faces = np.array(loaded.faces, dtype=np.int64)
        pts.setflags(write=False)
        faces.setflags(write=False)
        self.rest, self.faces = pts, faces
        self.path = path.resolve()
        self.report = loaded.report
        self.source_frame = loaded.frame
        self._sha256 = None
        self.load_options = options
        # The cache key hashes what the weights depend on: the loaded vertices (after any
        # cleaning or decimation), not the file bytes.
        h = hashlib.sha256()
        h.update(pts.tobytes())
        h.update(faces.tobytes())
        self.key = h.hexdigest()
        self.volume = VolumeMeter(faces, len(pts))
        self.rest_volume_mm3 = self.volume.volume_mm3(pts)

    # ------------------------------------------------------------------ organs
    @property
    def organs(self) -> list:
        """The organs of a mesh made from several labels of a label map (``labelmaps.Organ``,
        with vertex and face ranges), else ``[]``."""
        return [] if self.report is None else list(self.report.organs)

    def series_parts(self) -> list[tuple[str, int, int, int, int]] | None:
        """Per-organ ``parts`` for ``write_frame_series`` (None for a one-organ mesh)."""
        organs = self.organs
        if len(organs) < 2:
            return None
        return [(o.slug, o.vertex_start, o.vertex_stop, o.face_start, o.face_stop) for o in organs]

    def protected(self) -> tuple[Path, ...]:
        """Files an export must never overwrite (the input mesh)."""
        return (self.path,) if self.path is not None else ()
