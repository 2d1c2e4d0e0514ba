"""From INPUTs to cases: expand files, globs, folders and CSV manifests; name and check each case.

Every check that a user can fail on (a glob that matches nothing, an unknown motion or parameter,
a bad option value in a manifest row, an input inside the output folder) is made here, in the
client, before any worker starts or any file is written. A missing or unreadable mesh is *not*
a usage error: it is one failed case of the cohort, and the others go on.

Case names are the file's stem (``liver.vtk`` -> ``liver``), made safe for a folder name. When
several cases would share a name, each of them gets ``-`` and the first eight hex digits of the
SHA-256 of its absolute input path and parameters (``liver-3f2a9c01``), so the name does not
depend on the order of the inputs and is the same on every run of the same cohort (which keeps
a resumed run finding its cases). A manifest's ``case`` column names a case explicitly.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import glob
import hashlib
import json
import re
from collections.abc import Iterable, Sequence
from pathlib import Path

from medideform.batch.constants import (
    CASE_MANIFEST,
    CLASH_HASH_DIGITS,
    FORMATS,
    FRAMES_DIR,
    METRICS_FILE,
)
from medideform.errors import MedideformError
from medideform.formats import SESSION_SUFFIX

#: Manifest columns the batch itself reads; any other column is an ``animate`` option that
#: takes a value (``fps``, ``frames``, ``decimate``, ...) or else a motion parameter.
OWN_COLUMNS = ("path", "case", "motion", "controls", "format", "video", "metrics")
#: ``animate`` options a case must not set itself (the batch chooses where outputs go).
RESERVED_OPTIONS = (
    "mesh",
    "motion",
    "controls",
    "sets",
    "video",
    "export_dir",
    "format",
    "metrics",
    "cache_dir",
    "progress_lines",
    "help",
    "gltf",
)
#: Prefix that forces a manifest column to be a motion parameter (``set:rate``).
SET_PREFIX = "set:"
_TRUE = ("1", "yes", "true", "y", "on")
_FALSE = ("0", "no", "false", "n", "off", "")


class _RaisingParser(argparse.ArgumentParser):
    """An ``argparse`` parser whose errors are exceptions (one line), not ``SystemExit``."""

    def error(self, message: str):  # noqa: D401 - argparse's signature
        raise MedideformError(message)


def animate_parser() -> argparse.ArgumentParser:
    """The ``animate`` subcommand's own parser (so a case accepts exactly its options)."""
    from medideform.cli import animate

    root = _RaisingParser(prog="medideform", add_help=False)
    sub = root.add_subparsers(dest="command")
    animate.register(sub)
    return sub.choices["animate"]


def _value_options(parser: argparse.ArgumentParser) -> dict[str, str]:
    """``{dest: "--option"}`` of the animate options that take one value (manifest columns)."""
    out = {}
    for action in parser._actions:  # argparse has no public listing of its actions
        if (
            action.option_strings
            and action.nargs is None
            and action.const is None
            and action.dest not in RESERVED_OPTIONS
        ):
            out[action.dest] = max(action.option_strings, key=len)
    return out


def has_animate_option(option: str) -> bool:
    """True when ``medideform animate`` in this build accepts ``option`` (e.g. ``--gltf``)."""
    parser = animate_parser()
    return any(option in a.option_strings for a in parser._actions)


@dataclasses.dataclass(frozen=True)
class CaseSpec:
    """One organ to animate: where it comes from, how, and what to write.

    Attributes
    ----------
    name : folder name under the output folder.
    source : absolute path of the mesh (or ``.mdf.json`` session).
    motion : motion name (``None``: a session's own motion).
    sets : motion parameters as given (``KEY=VALUE`` strings, parsed by the motion).
    controls : ``"auto"``, ``"keep"`` (a session's own) or an absolute control-points file.
    options : other ``animate`` options with a value, ``{dest: text}`` (fps, frames, ...).
    fmt : frame series format, or ``"none"``.
    video, metrics, gltf : which other outputs to write.
    origin : where the case was named, for messages (``cohort.csv row 3``).
    """

    name: str
    source: str
    motion: str | None
    sets: tuple[tuple[str, str], ...]
    controls: str
    options: tuple[tuple[str, str], ...]
    fmt: str
    video: bool
    metrics: bool
    gltf: bool
    origin: str

    def parameters(self) -> dict:
        """Everything that decides the outputs besides the input bytes (stored in case.json)."""
        return {
            "motion": self.motion,
            "set": dict(self.sets),
            "controls": self.controls,
            "options": dict(self.options),
            "outputs": {
                "format": self.fmt,
                "video": self.video,
                "metrics": self.metrics,
                "gltf": self.gltf,
            },
        }

    def input_files(self) -> dict[str, str]:
        """``{"mesh": path, "controls": path}``: the files whose bytes the outputs depend on."""
        files = {"mesh": self.source}
        if self.controls not in ("auto", "keep"):
            files["controls"] = self.controls
        return files

    def argv(self, folder: Path, parser_options: dict[str, str]) -> list[str]:
        """The ``medideform animate`` arguments that write this case into ``folder``."""
        args = [self.source]
        if self.motion:
            args += ["--motion", self.motion]
        for k, v in self.sets:
            args += ["--set", f"{k}={v}"]
        if self.controls != "keep":
            args += ["--controls", self.controls]
        for dest, value in self.options:
            args += [parser_options[dest], value]
        if self.fmt != "none":
            args += ["--export-dir", str(folder / FRAMES_DIR), "--format", self.fmt]
        if self.metrics:
            args += ["--metrics", str(folder / METRICS_FILE)]
        if self.video:
            args += ["--video", str(folder / f"{self.name}.mp4")]
        if self.gltf:
            args += ["--gltf", str(folder / f"{self.name}.glb")]
        return [*args, "--progress-lines"]

    def namespace(self, folder: Path) -> argparse.Namespace:
        """Parsed ``animate`` arguments for this case (raises ``MedideformError`` if invalid)."""
        parser = animate_parser()
        return parser.parse_args(self.argv(folder, _value_options(parser)))


@dataclasses.dataclass(frozen=True)
class Defaults:
    """The command line's choices, which a manifest row may override per case."""

    motion: str | None = None
    sets: tuple[tuple[str, str], ...] = ()
    controls: str | None = None
    options: tuple[tuple[str, str], ...] = ()
    fmt: str = "vtp"
    video: bool = False
    metrics: bool = False
    gltf: bool = False


# ------------------------------------------------------------------------------ expansion
@dataclasses.dataclass
class _Row:
    path: Path
    origin: str
    values: dict[str, str] = dataclasses.field(default_factory=dict)
    base: Path | None = None  # folder that relative paths in ``values`` are relative to


def _is_mesh(path: Path) -> bool:
    from medideform.io.labelmaps import is_labelmap
    from medideform.io.meshes import READ_SUFFIXES

    return (
        path.suffix.lower() in READ_SUFFIXES
        or path.name.lower().endswith(SESSION_SUFFIX)
        or is_labelmap(path)
    )


def _inside(path: Path, folder: Path) -> bool:
    try:
        path.resolve().relative_to(folder.resolve())
        return True
    except ValueError:
        return False


def _expand(inputs: Sequence[str], out_dir: Path) -> list[_Row]:
    rows: list[_Row] = []
    for text in inputs:
        path = Path(text).expanduser()
        if glob.has_magic(text):
            found = [Path(p) for p in sorted(glob.glob(str(path), recursive=True))]
            found = [p for p in found if p.is_file() and _is_mesh(p) and not _inside(p, out_dir)]
            if not found:
                raise MedideformError(f"{text}: matches no mesh file")
            rows += [_Row(p, text) for p in found]
        elif path.is_dir():
            found = sorted(
                p
                for p in path.rglob("*")
                if p.is_file()
                and _is_mesh(p)
                and not any(part.startswith(".") for part in p.relative_to(path).parts)
                and not _inside(p, out_dir)
            )
            if not found:
                raise MedideformError(f"{text}: a folder with no mesh file in it")
            rows += [_Row(p, text) for p in found]
        elif path.suffix.lower() == ".csv":
            rows += _read_manifest(path)
        else:
            # A missing or unreadable file is a failed case, not a usage error.
            rows.append(_Row(path, text))
    return rows


def _read_manifest(path: Path) -> list[_Row]:
    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise MedideformError(f"{path}: no such manifest") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise MedideformError(f"{path}: cannot read the manifest ({exc})") from None
    reader = csv.DictReader(text.splitlines())
    header = [h.strip() for h in (reader.fieldnames or [])]
    if "path" not in header:
        raise MedideformError(
            f"{path}: a manifest needs a 'path' column (found: {', '.join(header) or 'no header'})"
        )
    rows = []
    for k, raw in enumerate(reader, start=2):  # row 1 is the header
        values = {str(key).strip(): (v or "").strip() for key, v in raw.items() if key is not None}
        if None in raw:
            raise MedideformError(f"{path} row {k}: more cells than columns")
        if not values.get("path"):
            if not any(values.values()):
                continue  # a blank line
            raise MedideformError(f"{path} row {k}: empty 'path'")
        p = Path(values.pop("path")).expanduser()
        if not p.is_absolute():
            p = path.parent / p
        rows.append(_Row(p, f"{path.name} row {k}", values, base=path.parent))
    if not rows:
        raise MedideformError(f"{path}: the manifest lists no case")
    return rows


# ------------------------------------------------------------------------------ cases
def _flag(text: str, column: str, origin: str) -> bool:
    t = text.strip().lower()
    if t in _TRUE:
        return True
    if t in _FALSE:
        return False
    raise MedideformError(f"{origin}: {column} {text!r}: use yes or no")


def _safe_name(stem: str) -> str:
    name = re.sub(r"[^A-Za-z0-9._-]+", "_", stem).strip("_") or "case"
    return "_" + name if name.startswith(".") else name


def _stem(path: Path) -> str:
    from medideform.io.labelmaps import LABELMAP_SUFFIXES

    name = path.name
    for suffix in (SESSION_SUFFIX, *LABELMAP_SUFFIXES):  # two-part suffixes: .nii.gz, .seg.nrrd
        if name.lower().endswith(suffix):
            return name[: -len(suffix)]
    return path.stem


def _controls(value: str | None, base: Path | None, is_session: bool) -> str:
    if value is None or value == "":
        return "keep" if is_session else "auto"
    if value in ("auto", "keep"):
        return value
    p = Path(value).expanduser()
    if not p.is_absolute() and base is not None:
        p = base / p
    return str(p.absolute())


def _spec(row: _Row, d: Defaults, value_options: dict[str, str]) -> tuple[CaseSpec, str | None]:
    v = dict(row.values)
    is_session = row.path.name.lower().endswith(SESSION_SUFFIX)
    motion = v.pop("motion", "") or d.motion
    controls = _controls(v.pop("controls", None) or d.controls, row.base, is_session)
    fmt = (v.pop("format", "") or d.fmt).lower().lstrip(".")
    if fmt not in FORMATS:
        raise MedideformError(f"{row.origin}: format {fmt!r}: allowed: {', '.join(FORMATS)}")
    video = _flag(v.pop("video"), "video", row.origin) if v.get("video") else d.video
    v.pop("video", None)
    metrics = _flag(v.pop("metrics"), "metrics", row.origin) if v.get("metrics") else d.metrics
    v.pop("metrics", None)
    explicit = v.pop("case", "") or None
    sets = dict(d.sets)
    options = dict(d.options)
    for column, value in v.items():
        if value == "":
            continue  # an empty cell keeps the default
        if column.startswith(SET_PREFIX):
            sets[column[len(SET_PREFIX) :]] = value
        elif column.replace("-", "_") in value_options:
            options[column.replace("-", "_")] = value
        else:
            sets[column] = value
    if not motion and not is_session:
        raise MedideformError(
            f"{row.origin}: no motion for {row.path.name}; give --motion or a 'motion' column"
        )
    spec = CaseSpec(
        name="",
        source=str(row.path.absolute()),
        motion=motion or None,
        sets=tuple(sorted(sets.items())),
        controls=controls,
        options=tuple(sorted(options.items())),
        fmt=fmt,
        video=video,
        metrics=metrics,
        gltf=d.gltf,
        origin=row.origin,
    )
    return spec, explicit


def _clash_suffix(spec: CaseSpec) -> str:
    blob = json.dumps({"source": spec.source, **spec.parameters()}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:CLASH_HASH_DIGITS]


def _name_cases(specs: list[tuple[CaseSpec, str | None]]) -> list[CaseSpec]:
    explicit: dict[str, str] = {}
    for spec, name in specs:
        if name is None:
            continue
        safe = _safe_name(name)
        if safe in explicit:
            raise MedideformError(
                f"{spec.origin}: case name {name!r} is also used by {explicit[safe]}"
            )
        explicit[safe] = spec.origin
    by_stem: dict[str, int] = {}
    for spec, name in specs:
        if name is None:
            stem = _safe_name(_stem(Path(spec.source)))
            by_stem[stem] = by_stem.get(stem, 0) + 1
    out: list[CaseSpec] = []
    seen: dict[str, CaseSpec] = {}
    for spec, name in specs:
        if name is not None:
            final = _safe_name(name)
        else:
            stem = _safe_name(_stem(Path(spec.source)))
            clash = by_stem[stem] > 1 or stem in explicit
            final = f"{stem}-{_clash_suffix(spec)}" if clash else stem
        if final in seen:
            if seen[final].parameters() == spec.parameters() and seen[final].source == spec.source:
                continue  # the same case listed twice (e.g. by a glob and by name): run it once
            raise MedideformError(
                f"{spec.origin}: case {final!r} is also named by "
                f"{seen[final].origin}; give one a 'case' name"
            )
        spec = dataclasses.replace(spec, name=final)
        seen[final] = spec
        out.append(spec)
    return out


def _check_motions(specs: Iterable[CaseSpec]) -> None:
    """Unknown motions and parameters are usage errors, found before anything starts."""
    from medideform.cli.animate import parse_sets
    from medideform.session import Session

    probe = Session(cache_dir=False)
    checked: set = set()
    for spec in specs:
        key = (spec.motion, spec.sets)
        if spec.motion is None or key in checked:
            continue
        try:
            probe.set_motion(spec.motion, parse_sets([f"{k}={v}" for k, v in spec.sets]))
        except MedideformError as exc:
            raise MedideformError(f"{spec.origin}: {exc}") from None
        checked.add(key)


def plan_cohort(inputs: Sequence[str], defaults: Defaults, out_dir: Path) -> list[CaseSpec]:
    """Expand ``inputs`` into named, checked cases.

    Raises
    ------
    MedideformError
        A usage error: nothing matched, a bad manifest, an unknown motion or parameter, a bad
        option value, an input inside the output folder, two cases with one name.
    """
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise MedideformError(f"--out {out_dir}: exists and is not a folder")
    rows = _expand(inputs, out_dir)
    if not rows:
        raise MedideformError("no input: give mesh files, globs, folders or a CSV manifest")
    parser = animate_parser()
    value_options = _value_options(parser)
    specs = _name_cases([_spec(r, defaults, value_options) for r in rows])
    for spec in specs:
        for what, f in spec.input_files().items():
            if _inside(Path(f), out_dir):
                raise MedideformError(
                    f"{spec.origin}: the {what} file {f} is inside --out "
                    f"{out_dir}; choose another output folder"
                )
        try:
            # The case's own arguments, parsed by animate's parser: a bad --frames or a
            # manifest cell 'fps=abc' is a usage error now, not a failure on a worker later.
            spec.namespace(out_dir / spec.name)
        except MedideformError as exc:
            raise MedideformError(f"{spec.origin}: {exc}") from None
    _check_motions(specs)
    return specs


__all__ = [
    "CASE_MANIFEST",
    "CaseSpec",
    "Defaults",
    "animate_parser",
    "has_animate_option",
    "plan_cohort",
]
