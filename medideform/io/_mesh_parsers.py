"""Readers for the simple mesh formats, in numpy, validating every declared count first.

STL (binary and ASCII), PLY (ASCII and binary, either byte order), OBJ, OFF and legacy VTK
POLYDATA (the classic layout and 5.1's OFFSETS/CONNECTIVITY) are read here: their layouts are
small enough to check completely against the file size before allocating anything, which VTK's
own readers do not do (they segfault on a PLY claiming 1e8 vertices). Anything else goes to
VTK in a sandbox (``_sandbox``). Every reader returns a ``RawMesh``: points plus polygons as
offsets/connectivity, not yet checked for index ranges or finiteness (``_mesh_clean`` does).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from medideform.core.errors import quote_bytes
from medideform.errors import MeshLoadError
from medideform.io.units import find_space, find_unit

#: Bytes of an OBJ/OFF file whose leading comment lines are searched for the space/unit tags.
HEADER_SCAN_BYTES = 4096
#: Bytes of a binary STL header (where Slicer writes ``SPACE=...``).
STL_HEADER_BYTES = 80
#: Longest PLY header we accept (real ones are a few hundred bytes).
PLY_MAX_HEADER_BYTES = 65536


class Unsupported(Exception):
    """A valid-looking layout this module does not parse; the caller falls back to VTK."""


@dataclass
class RawMesh:
    """Geometry as read, before validation and cleaning.

    Attributes
    ----------
    points : (N, 3) float64
    offsets : (M + 1,) int64
        Polygon ``i`` is ``conn[offsets[i]:offsets[i + 1]]``.
    conn : (K,) int64
    n_other_cells : int
        Lines and points (not surfaces), reported when there is no polygon.
    fmt : str
        Human-readable format name, e.g. ``"binary STL"``.
    space, unit : str or None
        The ``SPACE=`` / ``UNITS=`` tags found where the format keeps them (the STL header,
        PLY comments, leading OBJ/OFF comments, the legacy VTK header line, VTK field data).
    """

    points: np.ndarray
    offsets: np.ndarray
    conn: np.ndarray
    n_other_cells: int
    fmt: str
    space: str | None = None
    unit: str | None = None

    def tagged(self, text: str | bytes | None) -> RawMesh:
        """Set ``space`` and ``unit`` from the tags in ``text``; returns self."""
        self.space = find_space(text)
        self.unit = find_unit(text)
        return self


def fmt_count(n: int) -> str:
    return f"{n:,}"


def _fmt_bytes(n: float) -> str:
    for unit in ("bytes", "KB", "MB", "GB", "TB"):
        if n < 1024 or unit == "TB":
            return f"{n:.0f} {unit}" if unit == "bytes" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n} bytes"


def triangles_raw(points: np.ndarray, tris: np.ndarray, fmt: str, n_other: int = 0) -> RawMesh:
    tris = np.asarray(tris, np.int64).reshape(-1, 3)
    offsets = np.arange(0, 3 * len(tris) + 1, 3, dtype=np.int64)
    return RawMesh(
        np.asarray(points, np.float64).reshape(-1, 3), offsets, tris.ravel(), n_other, fmt
    )


def _float_array(tokens, name: str, what: str) -> np.ndarray:
    try:
        return np.array(tokens, dtype=np.float64)
    except (ValueError, OverflowError):
        raise MeshLoadError(f"{name} has a malformed number in its {what}") from None


def _int_array(tokens, name: str, what: str) -> np.ndarray:
    try:
        return np.array(tokens, dtype=np.int64)
    except (ValueError, OverflowError):
        # Integers written as "3.0" are legal in some writers; reject real fractions only.
        vals = _float_array(tokens, name, what)
        if (
            not np.all(np.isfinite(vals))
            or np.any(vals != np.round(vals))
            or np.any(np.abs(vals) > 2**62)
        ):
            raise MeshLoadError(f"{name} has a non-integer value in its {what}") from None
        return vals.astype(np.int64)


def _lists_from_counts(
    flat: np.ndarray, n_cells: int, name: str, what: str
) -> tuple[np.ndarray, np.ndarray]:
    """Split ``[k0, i.., k1, i.., ...]`` into offsets/connectivity, checking every length.

    Parameters
    ----------
    flat : (S,) int64
    n_cells : int
    """
    if n_cells == 0:
        return np.zeros(1, np.int64), np.zeros(0, np.int64)
    if flat.size == 0:
        raise MeshLoadError(
            f"{name} declares {fmt_count(n_cells)} {what} but holds no data for them"
        )
    k0 = int(flat[0])
    # Fast path: all cells have the same length (true for nearly every real file).
    if k0 >= 0 and flat.size == n_cells * (k0 + 1) and np.all(flat[:: k0 + 1] == k0):
        table = flat.reshape(n_cells, k0 + 1)[:, 1:]
        offsets = (
            np.arange(0, k0 * n_cells + 1, k0, dtype=np.int64)
            if k0
            else np.zeros(n_cells + 1, np.int64)
        )
        return offsets, table.ravel().copy()
    counts = np.empty(n_cells, np.int64)
    pos = 0
    size = flat.size
    # Mixed-length cells (rare) are walked one at a time: each start depends on the previous.
    for i in range(n_cells):
        if pos >= size:
            raise MeshLoadError(
                f"{name} declares {fmt_count(n_cells)} {what} but the data ends after "
                f"{fmt_count(i)}"
            )
        k = int(flat[pos])
        if k < 0:
            raise MeshLoadError(
                f"{name}: entry {i} of its {what} has a negative vertex count ({k})"
            )
        counts[i] = k
        pos += k + 1
    if pos > size:
        raise MeshLoadError(f"{name}: the last of its {what} runs past the end of the data")
    starts = np.concatenate([[0], np.cumsum(counts + 1)[:-1]])
    offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    # Positions of the index entries: every position except the count slots.
    mask = np.ones(pos, bool)
    mask[starts] = False
    return offsets, flat[:pos][mask]


# --------------------------------------------------------------------------------------- STL


_STL_RECORD = np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])
_STL_VERTEX = re.compile(rb"vertex\s+(\S+)\s+(\S+)\s+(\S+)")


def read_stl(data: bytes, name: str) -> RawMesh:
    """Binary or ASCII STL; binary when the size matches the declared triangle count."""
    size = len(data)
    n_binary = int(np.frombuffer(data[80:84], "<u4")[0]) if size >= 84 else -1
    is_binary_size = n_binary >= 0 and size == 84 + 50 * n_binary
    starts_solid = data.lstrip()[:5].lower() == b"solid"
    if starts_solid and not is_binary_size:
        if _STL_VERTEX.search(data) is not None or not (0 < n_binary and size > 84 + 50 * n_binary):
            return _read_stl_ascii(data, name)
        # A binary STL whose free-text header happens to start with "solid", padded at the end.
    if size < 84:
        raise MeshLoadError(
            f"{name} is too short for a binary STL ({size} bytes, the header alone is 84)"
        )
    need = 84 + 50 * n_binary
    if size < need:
        raise MeshLoadError(
            f"{name} is truncated: its binary STL header declares {fmt_count(n_binary)} triangles "
            f"({_fmt_bytes(need)}) but the file has {_fmt_bytes(size)}"
        )
    records = np.frombuffer(data, _STL_RECORD, count=n_binary, offset=84)
    points = records["v"].reshape(-1, 3).astype(np.float64)
    tris = np.arange(3 * n_binary, dtype=np.int64).reshape(-1, 3)
    return triangles_raw(points, tris, "binary STL").tagged(data[:STL_HEADER_BYTES])


def _read_stl_ascii(data: bytes, name: str) -> RawMesh:
    found = _STL_VERTEX.findall(data)
    if not found:
        raise MeshLoadError(
            f"{name} starts with 'solid' but holds no 'facet ... vertex' triangle data"
        )
    if len(found) % 3:
        raise MeshLoadError(
            f"{name} is truncated or malformed: {fmt_count(len(found))} vertices is not a whole "
            "number of triangles"
        )
    points = _float_array(found, name, "vertex coordinates")
    tris = np.arange(len(found), dtype=np.int64).reshape(-1, 3)
    # The tag sits on the "solid NAME" line (the header of an ASCII STL).
    first = data.lstrip().split(b"\n", 1)[0]
    return triangles_raw(points, tris, "ASCII STL").tagged(first)


# --------------------------------------------------------------------------------------- PLY


_PLY_TYPES = {
    "char": "i1",
    "int8": "i1",
    "uchar": "u1",
    "uint8": "u1",
    "short": "i2",
    "int16": "i2",
    "ushort": "u2",
    "uint16": "u2",
    "int": "i4",
    "int32": "i4",
    "uint": "u4",
    "uint32": "u4",
    "float": "f4",
    "float32": "f4",
    "double": "f8",
    "float64": "f8",
}


@dataclass
class _PlyProp:
    name: str
    dtype: str  # numpy code without byte order
    count_dtype: str | None = None  # set for list properties


@dataclass
class _PlyElement:
    name: str
    count: int
    props: list[_PlyProp]


def _ply_header(data: bytes, name: str) -> tuple[str, list[_PlyElement], int, str]:
    match = re.search(rb"end_header[ \t]*\r?\n", data[:PLY_MAX_HEADER_BYTES])
    if match is None:
        raise MeshLoadError(
            f"{name} has a PLY header without 'end_header' (truncated or not a PLY file)"
        )
    header = data[: match.start()].decode("latin-1").splitlines()
    fmt = None
    elements: list[_PlyElement] = []
    comments: list[str] = []
    for lineno, line in enumerate(header[1:], start=2):
        tok = line.split()
        if tok and tok[0] in ("comment", "obj_info"):
            comments.append(line)
        if not tok or tok[0] in ("comment", "obj_info"):
            continue
        try:
            if tok[0] == "format":
                fmt = tok[1]
            elif tok[0] == "element":
                count = int(tok[2])
                if count < 0:
                    raise ValueError
                elements.append(_PlyElement(tok[1], count, []))
            elif tok[0] == "property":
                if not elements:
                    raise ValueError
                if tok[1] == "list":
                    elements[-1].props.append(
                        _PlyProp(tok[4], _PLY_TYPES[tok[3]], _PLY_TYPES[tok[2]])
                    )
                else:
                    elements[-1].props.append(_PlyProp(tok[2], _PLY_TYPES[tok[1]]))
            else:
                raise ValueError
        except (ValueError, IndexError, KeyError):
            raise MeshLoadError(
                f"{name} has a malformed PLY header line {lineno}: "
                f"{quote_bytes(line.strip().encode('latin-1'))}"
            ) from None
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        shown = "none" if fmt is None else quote_bytes(fmt.encode("latin-1"))
        raise MeshLoadError(f"{name} has an unknown PLY format {shown}")
    return fmt, elements, match.end(), "\n".join(comments)


def read_ply(data: bytes, name: str) -> RawMesh:
    """ASCII or binary PLY with a ``vertex`` element (x, y, z) and an optional ``face`` list."""
    fmt, elements, start, comments = _ply_header(data, name)
    vertex = next((e for e in elements if e.name == "vertex"), None)
    if vertex is None:
        raise MeshLoadError(f"{name} has no 'vertex' element in its PLY header")
    names = [p.name for p in vertex.props]
    if not all(c in names for c in "xyz") or any(
        p.count_dtype for p in vertex.props if p.name in "xyz"
    ):
        raise MeshLoadError(f"{name}: the PLY vertex element has no x, y, z coordinates")
    if any(p.count_dtype for p in vertex.props):
        raise MeshLoadError(
            f"{name}: PLY vertices with list properties are not supported; re-export without them"
        )
    body = memoryview(data)[start:]
    if fmt == "ascii":
        values = _read_ply_ascii(bytes(body), elements, name)
    else:
        values = _read_ply_binary(
            body, elements, "<" if fmt.endswith("little_endian") else ">", name
        )
    vx = values["vertex"]
    points = np.column_stack([vx[c] for c in "xyz"]).astype(np.float64)
    face = next((e for e in elements if e.name == "face"), None)
    n_other = sum(e.count for e in elements if e.name in ("edge", "line"))
    if face is None or "face" not in values:
        offsets, conn = np.zeros(1, np.int64), np.zeros(0, np.int64)
    else:
        offsets, conn = values["face"]
    kind = "ASCII PLY" if fmt == "ascii" else "binary PLY"
    return RawMesh(points, offsets, conn, n_other, kind).tagged(comments)


def _face_list_prop(el: _PlyElement) -> _PlyProp | None:
    lists = [p for p in el.props if p.count_dtype]
    for p in lists:
        if p.name in ("vertex_indices", "vertex_index"):
            return p
    return lists[0] if lists else None


def _check_min_size(elements: list[_PlyElement], available: int, per_value_min, name: str) -> None:
    for el in elements:
        min_row = sum(per_value_min(p) for p in el.props)
        if min_row and el.count * min_row > available:
            held = available // min_row
            raise MeshLoadError(
                f"{name}: its PLY header declares {fmt_count(el.count)} {_plural(el.name)} "
                f"(at least {_fmt_bytes(el.count * min_row)}) but the file holds data for at most "
                f"{fmt_count(held)}"
            )


def _plural(word: str) -> str:
    return {"vertex": "vertices"}.get(word, word + "s")


def _read_ply_binary(body: memoryview, elements: list[_PlyElement], bo: str, name: str) -> dict:
    size = len(body)
    _check_min_size(
        elements,
        size,
        lambda p: np.dtype(p.count_dtype).itemsize if p.count_dtype else np.dtype(p.dtype).itemsize,
        name,
    )
    out: dict = {}
    pos = 0
    for el in elements:
        if el.name in out:
            continue
        has_list = any(p.count_dtype for p in el.props)
        if not has_list:
            dt = np.dtype([(f"p{i}_{p.name}", bo + p.dtype) for i, p in enumerate(el.props)])
            need = dt.itemsize * el.count
            if pos + need > size:
                raise MeshLoadError(f"{name} is truncated inside its PLY '{el.name}' data")
            arr = np.frombuffer(body, dt, count=el.count, offset=pos)
            pos += need
            if el.name == "vertex":
                out["vertex"] = {p.name: arr[f"p{i}_{p.name}"] for i, p in enumerate(el.props)}
            continue
        res, pos = _read_ply_binary_lists(body, pos, el, bo, name)
        if el.name == "face":
            out["face"] = res
        if "vertex" in out and "face" in out:
            break
    return out


def _read_ply_binary_lists(body: memoryview, pos: int, el: _PlyElement, bo: str, name: str):
    """Rows containing list properties; fast when every row has the same list lengths."""
    size = len(body)
    target = _face_list_prop(el)
    if el.count == 0:
        return (np.zeros(1, np.int64), np.zeros(0, np.int64)), pos
    # Guess the row layout from the first row, then verify every row against it.
    fields, cursor, lengths = [], pos, []
    for i, p in enumerate(el.props):
        if p.count_dtype:
            cdt = np.dtype(bo + p.count_dtype)
            if cursor + cdt.itemsize > size:
                raise MeshLoadError(f"{name} is truncated inside its PLY '{el.name}' data")
            k = int(np.frombuffer(body, cdt, count=1, offset=cursor)[0])
            if k < 0:
                raise MeshLoadError(f"{name}: PLY {el.name} 0 has a negative list length ({k})")
            fields.append((f"c{i}", cdt))
            fields.append((f"v{i}", np.dtype(bo + p.dtype), (k,)))
            cursor += cdt.itemsize + k * np.dtype(p.dtype).itemsize
            lengths.append(k)
        else:
            fields.append((f"s{i}", np.dtype(bo + p.dtype)))
            cursor += np.dtype(p.dtype).itemsize
    row = np.dtype(fields)
    if pos + row.itemsize * el.count <= size:
        arr = np.frombuffer(body, row, count=el.count, offset=pos)
        list_idx = [i for i, p in enumerate(el.props) if p.count_dtype]
        if all(np.all(arr[f"c{i}"] == k) for i, k in zip(list_idx, lengths, strict=True)):
            ti = el.props.index(target)
            k = lengths[list_idx.index(ti)]
            conn = arr[f"v{ti}"].reshape(el.count, k).astype(np.int64).ravel()
            offsets = (
                np.arange(0, k * el.count + 1, k, dtype=np.int64)
                if k
                else np.zeros(el.count + 1, np.int64)
            )
            return (offsets, conn), pos + row.itemsize * el.count
    return _read_ply_binary_lists_slow(body, pos, el, bo, name, target)


def _read_ply_binary_lists_slow(body, pos, el, bo, name, target):
    size = len(body)
    counts = np.empty(el.count, np.int64)
    chunks = []
    for r in range(el.count):
        for p in el.props:
            if p.count_dtype:
                cdt = np.dtype(bo + p.count_dtype)
                if pos + cdt.itemsize > size:
                    raise MeshLoadError(
                        f"{name} is truncated inside its PLY '{el.name}' data (row {r})"
                    )
                k = int(np.frombuffer(body, cdt, count=1, offset=pos)[0])
                pos += cdt.itemsize
                if k < 0:
                    raise MeshLoadError(
                        f"{name}: PLY {el.name} {r} has a negative list length ({k})"
                    )
                vdt = np.dtype(bo + p.dtype)
                if pos + k * vdt.itemsize > size:
                    raise MeshLoadError(
                        f"{name} is truncated inside its PLY '{el.name}' data (row {r})"
                    )
                if p is target:
                    counts[r] = k
                    chunks.append(np.frombuffer(body, vdt, count=k, offset=pos).astype(np.int64))
                pos += k * vdt.itemsize
            else:
                pos += np.dtype(p.dtype).itemsize
                if pos > size:
                    raise MeshLoadError(
                        f"{name} is truncated inside its PLY '{el.name}' data (row {r})"
                    )
    conn = np.concatenate(chunks) if chunks else np.zeros(0, np.int64)
    offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    return (offsets, conn), pos


def _read_ply_ascii(body: bytes, elements: list[_PlyElement], name: str) -> dict:
    # Every value is at least one character plus a separator.
    _check_min_size(elements, len(body), lambda p: 4 if p.count_dtype else 2, name)
    tokens = body.split()
    out: dict = {}
    pos = 0
    for el in elements:
        has_list = any(p.count_dtype for p in el.props)
        if not has_list:
            n = el.count * len(el.props)
            if pos + n > len(tokens):
                held = (len(tokens) - pos) // max(len(el.props), 1)
                raise MeshLoadError(
                    f"{name}: its PLY header declares {fmt_count(el.count)} {_plural(el.name)} "
                    f"but the file holds data for only {fmt_count(held)}"
                )
            vals = _float_array(tokens[pos : pos + n], name, f"{el.name} data").reshape(
                el.count, len(el.props)
            )
            pos += n
            if el.name == "vertex":
                out["vertex"] = {p.name: vals[:, i] for i, p in enumerate(el.props)}
            continue
        if el.name == "face" and len(el.props) == 1:
            # The common case: each row is "k i0 i1 ... ik-1".
            rest = (
                _int_array(tokens[pos:], name, "face data")
                if pos < len(tokens)
                else np.zeros(0, np.int64)
            )
            offsets, conn = _lists_from_counts(rest, el.count, name, "faces")
            pos += len(conn) + el.count
            out["face"] = (offsets, conn)
            continue
        # Anything else: walk row by row (rare layouts only).
        res, pos = _ascii_rows_slow(tokens, pos, el, name)
        if el.name == "face":
            out["face"] = res
        if "vertex" in out and "face" in out:
            break
    return out


def _ascii_rows_slow(tokens, pos, el, name):
    target = _face_list_prop(el)
    counts, chunks = np.zeros(el.count, np.int64), []
    try:
        for r in range(el.count):
            for p in el.props:
                if p.count_dtype:
                    k = int(tokens[pos])
                    if k < 0:
                        raise MeshLoadError(
                            f"{name}: PLY {el.name} {r} has a negative list length ({k})"
                        )
                    vals = tokens[pos + 1 : pos + 1 + k]
                    if len(vals) < k:
                        raise IndexError
                    if p is target:
                        counts[r] = k
                        chunks.append(_int_array(vals, name, f"{el.name} data"))
                    pos += 1 + k
                else:
                    tokens[pos]  # noqa: B018 - bounds check
                    pos += 1
    except IndexError:
        raise MeshLoadError(
            f"{name}: its PLY header declares {fmt_count(el.count)} {_plural(el.name)} but the "
            "data ends early"
        ) from None
    except MeshLoadError:
        raise
    except ValueError:
        raise MeshLoadError(f"{name} has a malformed number in its PLY {el.name} data") from None
    conn = np.concatenate(chunks) if chunks else np.zeros(0, np.int64)
    return (np.concatenate([[0], np.cumsum(counts)]).astype(np.int64), conn), pos


# --------------------------------------------------------------------------------------- OBJ


def leading_comments(data: bytes) -> bytes:
    """The ``#`` comment lines before the first data line (where Slicer's OBJ exporter puts its
    ``3D Slicer output. SPACE=...`` header), from the first ``HEADER_SCAN_BYTES``."""
    out = []
    for line in data[:HEADER_SCAN_BYTES].splitlines():
        stripped = line.strip()
        if not stripped:
            continue
        if not stripped.startswith(b"#"):
            break
        out.append(stripped)
    return b"\n".join(out)


_MNI_HEADER = re.compile(
    rb"\A\s*P\s+[-+0-9.eE]+\s+[-+0-9.eE]+\s+[-+0-9.eE]+\s+[-+0-9.eE]+\s+[-+0-9.eE]+\s+\d+\s"
)


#: Binary MNI header: "p", five float32 surface properties, an int32 point count (little-endian).
_MNI_BINARY_HEADER_BYTES = 25


def is_mni_obj(data: bytes) -> bool:
    """An MNI (BIC/CIVET) ``.obj`` polygon surface: ``P ambient diffuse specular shininess
    transparency n_points`` (ASCII) or the same after ``p`` in binary, instead of Wavefront's
    ``v``/``f`` lines."""
    if _MNI_HEADER.match(data[:256]) is not None:
        return True
    if data[:1] == b"p" and len(data) > _MNI_BINARY_HEADER_BYTES:
        n = int(np.frombuffer(data[21:25], "<i4")[0])
        return 0 < n and _MNI_BINARY_HEADER_BYTES + 12 * n <= len(data)
    return False


def read_obj(data: bytes, name: str) -> RawMesh:
    """Wavefront OBJ: ``v`` and ``f`` lines; ``v/vt/vn`` and negative (relative) indices."""
    text = data.decode("utf-8", "replace").replace("\\\r\n", " ").replace("\\\n", " ")
    verts: list[list[bytes]] = []
    face_tokens: list[str] = []
    face_sizes: list[int] = []
    face_nv: list[int] = []  # vertices defined before each face, to resolve negative indices
    n_other = 0
    for lineno, line in enumerate(text.splitlines(), start=1):
        if not line or line[0] in "#\n":
            continue
        tok = line.split()
        if not tok:
            continue
        key = tok[0]
        if key == "v":
            if len(tok) < 4:
                raise MeshLoadError(
                    f"{name} line {lineno}: a vertex needs three coordinates: "
                    f"{quote_bytes(line.strip())}"
                )
            verts.append(tok[1:4])
        elif key == "f":
            if len(tok) < 4:
                raise MeshLoadError(
                    f"{name} line {lineno}: a face needs at least three vertices: "
                    f"{quote_bytes(line.strip())}"
                )
            for t in tok[1:]:
                face_tokens.append(t.split("/", 1)[0])
            face_sizes.append(len(tok) - 1)
            face_nv.append(len(verts))
        elif key in ("l", "p"):
            n_other += 1
    points = _float_array(verts, name, "vertex coordinates") if verts else np.zeros((0, 3))
    idx = _int_array(face_tokens, name, "face indices") if face_tokens else np.zeros(0, np.int64)
    sizes = np.asarray(face_sizes, np.int64)
    if (idx == 0).any():
        raise MeshLoadError(f"{name}: a face uses vertex index 0, but OBJ indices start at 1")
    nv_at_face = np.repeat(np.asarray(face_nv, np.int64), sizes)
    # Negative indices count back from the last vertex defined so far (-1 is the latest).
    resolved = np.where(idx < 0, nv_at_face + idx, idx - 1)
    if resolved.size:
        if resolved.min() < 0:
            bad = int(idx[np.argmin(resolved)])
            raise MeshLoadError(
                f"{name}: a face uses relative index {bad} but only "
                f"{fmt_count(int(nv_at_face[np.argmin(resolved)]))} "
                f"vertices precede it"
            )
        if resolved.max() >= len(points):
            raise MeshLoadError(
                f"{name}: faces reference vertex {int(resolved.max()) + 1} but the file has "
                f"{fmt_count(len(points))} vertices"
            )
    offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    return RawMesh(points.reshape(-1, 3), offsets, resolved, n_other, "OBJ").tagged(
        leading_comments(data)
    )


# --------------------------------------------------------------------------------------- OFF


def read_off(data: bytes, name: str) -> RawMesh:
    """OFF and its COFF/NOFF/CNOFF/STOFF variants (extra per-vertex values are skipped)."""
    text = data.decode("utf-8", "replace")
    lines = [ln.split("#", 1)[0].strip() for ln in text.splitlines()]
    lines = [ln for ln in lines if ln]
    if not lines:
        raise MeshLoadError(f"{name} is an empty OFF file")
    head = lines[0].split()
    keyword = head[0]
    if not keyword.endswith("OFF"):
        raise MeshLoadError(f"{name} does not start with an OFF header")
    if "4" in keyword or keyword.startswith("n"):
        raise Unsupported(keyword)
    counts_tokens = head[1:] if len(head) > 1 else (lines[1].split() if len(lines) > 1 else [])
    body_start = 1 if len(head) > 1 else 2
    try:
        nv, nf = int(counts_tokens[0]), int(counts_tokens[1])
        if nv < 0 or nf < 0:
            raise ValueError
    except (IndexError, ValueError):
        raise MeshLoadError(
            f"{name} has a malformed OFF counts line (expected 'vertices faces edges')"
        ) from None
    available = len(lines) - body_start
    if nv > available:
        raise MeshLoadError(
            f"{name}: its OFF header declares {fmt_count(nv)} vertices but the file has only "
            f"{fmt_count(available)} more lines"
        )
    vlines = lines[body_start : body_start + nv]
    try:
        points = np.array([ln.split()[:3] for ln in vlines], dtype=np.float64).reshape(-1, 3)
    except ValueError:
        raise MeshLoadError(f"{name} has a malformed OFF vertex line") from None
    flines = lines[body_start + nv : body_start + nv + nf]
    if len(flines) < nf:
        raise MeshLoadError(
            f"{name}: its OFF header declares {fmt_count(nf)} faces but the file has only "
            f"{fmt_count(len(flines))}"
        )
    rows = [ln.split() for ln in flines]
    try:
        ks = np.array([int(r[0]) for r in rows], np.int64)
        if (ks < 0).any():
            raise MeshLoadError(
                f"{name}: an OFF face has a negative vertex count ({int(ks.min())})"
            )
        if any(len(r) < k + 1 for r, k in zip(rows, ks, strict=True)):
            raise MeshLoadError(f"{name}: an OFF face lists fewer vertices than its count says")
        conn = np.array([v for r, k in zip(rows, ks, strict=True) for v in r[1 : k + 1]], np.int64)
    except MeshLoadError:
        raise
    except ValueError:
        raise MeshLoadError(f"{name} has a malformed OFF face line") from None
    offsets = np.concatenate([[0], np.cumsum(ks)]).astype(np.int64)
    return RawMesh(points, offsets, conn, 0, "OFF").tagged(leading_comments(data))


# -------------------------------------------------------------------------------- legacy VTK


_VTK_TYPES = {
    "bit": None,
    "unsigned_char": "u1",
    "char": "i1",
    "unsigned_short": "u2",
    "short": "i2",
    "unsigned_int": "u4",
    "int": "i4",
    "unsigned_long": "u8",
    "long": "i8",
    "float": "f4",
    "double": "f8",
    "vtktypeint64": "i8",
    "vtktypeuint64": "u8",
    "vtkidtype": "i8",
}


class _Cursor:
    """Walks a legacy VTK file: keyword lines, then ASCII tokens or big-endian binary blocks."""

    def __init__(self, data: bytes, binary: bool, pos: int, name: str) -> None:
        self.data, self.binary, self.pos, self.name = data, binary, pos, name
        self.size = len(data)

    def line(self) -> list[str] | None:
        """Next non-empty line split into words, or None at the end of the file."""
        while self.pos < self.size:
            end = self.data.find(b"\n", self.pos)
            end = self.size if end < 0 else end
            raw = self.data[self.pos : end]
            self.pos = end + 1
            words = raw.decode("latin-1").split()
            if words:
                return words
        return None

    def values(self, count: int, vtk_type: str, what: str, integer: bool = False) -> np.ndarray:
        code = _VTK_TYPES.get(vtk_type.lower())
        if code is None:
            raise Unsupported(vtk_type)
        if integer and code[0] == "f":
            raise MeshLoadError(f"{self.name}: its {what} values must be integers, not {vtk_type}")
        remaining = self.size - self.pos
        item = np.dtype(code).itemsize
        min_bytes = count * (item if self.binary else 2)
        if min_bytes > remaining:
            raise MeshLoadError(
                f"{self.name}: it declares {fmt_count(count)} {what} values "
                f"(at least {_fmt_bytes(min_bytes)}) but only {_fmt_bytes(remaining)} follow"
            )
        if self.binary:
            arr = np.frombuffer(self.data, ">" + code, count=count, offset=self.pos)
            self.pos += count * item
            if self.pos < self.size and self.data[self.pos : self.pos + 1] == b"\n":
                self.pos += 1
            return arr.astype(np.float64 if code[0] == "f" else np.int64)
        out: list[bytes] = []
        while len(out) < count:
            end = self.data.find(b"\n", self.pos)
            end = self.size if end < 0 else end
            if self.pos >= self.size:
                raise MeshLoadError(
                    f"{self.name}: it declares {fmt_count(count)} {what} values but the file ends "
                    f"after {fmt_count(len(out))}"
                )
            out.extend(self.data[self.pos : end].split())
            self.pos = end + 1
        if len(out) > count:
            raise Unsupported("values not line-aligned")
        if code[0] == "f":
            return _float_array(out, self.name, what)
        return _int_array(out, self.name, what)


def read_vtk_legacy(data: bytes, name: str) -> RawMesh:
    """Legacy VTK POLYDATA, classic or 5.1 layout; other datasets raise ``Unsupported``."""
    header_end = 0
    lines = []
    for _ in range(4):
        end = data.find(b"\n", header_end)
        if end < 0:
            raise MeshLoadError(f"{name} is truncated inside its legacy VTK header")
        lines.append(data[header_end:end].decode("latin-1").strip())
        header_end = end + 1
    version_match = re.search(r"Version\s+(\d+)\.(\d+)", lines[0])
    version = (
        (int(version_match.group(1)), int(version_match.group(2))) if version_match else (3, 0)
    )
    encoding = lines[2].upper()
    if encoding not in ("ASCII", "BINARY"):
        raise MeshLoadError(
            f"{name}: line 3 of a legacy VTK file must be ASCII or BINARY, not "
            f"{quote_bytes(lines[2].encode('latin-1'))}"
        )
    dataset = lines[3].split()
    if len(dataset) < 2 or dataset[0].upper() != "DATASET":
        raise MeshLoadError(f"{name}: line 4 of a legacy VTK file must be 'DATASET ...'")
    kind = dataset[1].upper()
    if kind == "STRUCTURED_POINTS":
        raise MeshLoadError(f"{name} holds a volume image (STRUCTURED_POINTS), not a surface mesh")
    if kind != "POLYDATA":
        raise Unsupported(kind)
    cur = _Cursor(data, encoding == "BINARY", header_end, name)
    points = None
    polys: list[tuple[np.ndarray, np.ndarray]] = []
    strips: list[tuple[np.ndarray, np.ndarray]] = []
    n_other = 0
    while True:
        words = cur.line()
        if words is None:
            break
        key = words[0].upper()
        if key == "POINTS":
            n = _vtk_int(words, 1, name, "POINTS")
            if len(words) < 3:
                raise MeshLoadError(f"{name}: the POINTS line has no data type")
            points = cur.values(3 * n, words[2], "point").reshape(n, 3)
        elif key == "METADATA":
            while True:  # 5.x metadata block ends at an empty line
                end = data.find(b"\n", cur.pos)
                if end < 0:
                    cur.pos = cur.size
                    break
                blank = not data[cur.pos : end].strip()
                cur.pos = end + 1
                if blank:
                    break
        elif key in ("VERTICES", "LINES", "POLYGONS", "TRIANGLE_STRIPS"):
            n_cells = _vtk_int(words, 1, name, key)
            size = _vtk_int(words, 2, name, key)
            if version >= (5, 0):
                off_words = cur.line()
                if not off_words or off_words[0].upper() != "OFFSETS" or len(off_words) < 2:
                    raise MeshLoadError(f"{name}: a 5.x {key} block must start with OFFSETS")
                offsets = cur.values(n_cells, off_words[1], f"{key} offset", integer=True)
                conn_words = cur.line()
                if not conn_words or conn_words[0].upper() != "CONNECTIVITY" or len(conn_words) < 2:
                    raise MeshLoadError(
                        f"{name}: a 5.x {key} block must have CONNECTIVITY after OFFSETS"
                    )
                conn = cur.values(size, conn_words[1], f"{key} connectivity", integer=True)
                offsets = offsets.astype(np.int64)
                if n_cells and (
                    offsets[0] != 0 or offsets[-1] != size or np.any(np.diff(offsets) < 0)
                ):
                    raise MeshLoadError(
                        f"{name}: the {key} offsets are not increasing from 0 to {size}"
                    )
                n_cells = max(n_cells - 1, 0)
                if n_cells == 0:
                    offsets = np.zeros(1, np.int64)
            else:
                flat = cur.values(size, "int", f"{key} cell")
                offsets, conn = _lists_from_counts(flat, n_cells, name, key.lower())
            if key == "POLYGONS":
                polys.append((offsets, conn))
            elif key == "TRIANGLE_STRIPS":
                strips.append((offsets, conn))
            else:
                n_other += n_cells
        elif key in ("POINT_DATA", "CELL_DATA"):
            break  # attributes follow; the geometry is complete
        elif key == "FIELD":
            if points is not None:
                break
            raise Unsupported("FIELD before POINTS")
        else:
            raise MeshLoadError(
                f"{name}: unexpected keyword {quote_bytes(words[0].encode('latin-1'))} in a legacy "
                "VTK POLYDATA "
                "file; the file is corrupt (a binary block shorter or longer than its declared "
                "count?)"
            )
    if points is None:
        raise MeshLoadError(f"{name} has no POINTS section")
    offsets, conn = _merge_cells(polys + [strips_to_triangles(o, c) for o, c in strips])
    fmt = f"legacy VTK {version[0]}.{version[1]} {encoding.lower()}"
    return RawMesh(points, offsets, conn, n_other, fmt).tagged(lines[1])


def _vtk_int(words: list[str], i: int, name: str, key: str) -> int:
    try:
        value = int(words[i])
        if value < 0:
            raise ValueError
        return value
    except (IndexError, ValueError):
        raise MeshLoadError(f"{name}: the {key} line has a missing or invalid count") from None


def _merge_cells(blocks: list[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
    if not blocks:
        return np.zeros(1, np.int64), np.zeros(0, np.int64)
    offs, conns, base = [np.zeros(1, np.int64)], [], 0
    for o, c in blocks:
        offs.append(o[1:] + base)
        conns.append(c)
        base += len(c)
    return np.concatenate(offs), np.concatenate(conns).astype(np.int64)


def strips_to_triangles(offsets: np.ndarray, conn: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Triangle strips to triangles, alternating the winding as VTK does.

    Parameters
    ----------
    offsets : (S + 1,) int64
    conn : (K,) int64
    """
    offsets = np.asarray(offsets, np.int64)
    lengths = np.diff(offsets)
    ntri = np.maximum(lengths - 2, 0)
    strip = np.repeat(np.arange(len(lengths)), ntri)
    j = np.arange(ntri.sum()) - np.repeat(np.cumsum(ntri) - ntri, ntri)
    base = offsets[:-1][strip] + j
    a, b, c = conn[base], conn[base + 1], conn[base + 2]
    odd = (j % 2).astype(bool)
    tris = np.column_stack([a, np.where(odd, c, b), np.where(odd, b, c)])
    return np.arange(0, 3 * len(tris) + 1, 3, dtype=np.int64), tris.ravel()
