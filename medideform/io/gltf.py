"""glTF 2.0 binary (.glb) of a morph-target animation: one mesh, R targets, one weights clip.

glTF's frame is metres with +Y up and +Z the asset's front; ours is LPS millimetres. Both are
right-handed, so the change of axes is a proper rotation (a reflection would mirror the
anatomy): the patient's left (+x) -> +X, superior (+z) -> +Y, anterior (-y) -> +Z.
"""

from __future__ import annotations

import json
import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from medideform.errors import ExportError

#: LPS -> glTF axes (rows: glTF X, Y, Z in LPS components); det = +1.
LPS_TO_GLTF = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
#: Millimetres -> metres (glTF's unit).
MM_TO_M = 1e-3
#: Linear RGBA of the material (a muted tissue red), as glTF's baseColorFactor.
TISSUE_RGBA = (0.62, 0.20, 0.17, 1.0)

_GLB_MAGIC = 0x46546C67  # "glTF"
_CHUNK_JSON = 0x4E4F534A
_CHUNK_BIN = 0x004E4942
_FLOAT = 5126
_UINT16 = 5123
_UINT32 = 5125
_ARRAY_BUFFER = 34962
_ELEMENT_ARRAY_BUFFER = 34963
_TRIANGLES = 4


def lps_mm_to_gltf(xyz: ArrayLike, *, vectors: bool = False) -> NDArray[np.float64]:
    """(..., 3) LPS millimetres -> glTF metres; ``vectors=True`` rotates only (unit normals)."""
    out = np.asarray(xyz, dtype=np.float64) @ LPS_TO_GLTF.T
    return out if vectors else out * MM_TO_M


@dataclass
class MorphAnimation:
    """Everything a GLB of a morph animation holds, in the program's frame (LPS mm).

    Attributes
    ----------
    rest : (N, 3) float rest vertices, mm.
    faces : (M, 3) int triangles.
    normals : (N, 3) float unit rest normals.
    target_positions : (R, N, 3) float vertex displacement of each target at weight 1, mm.
    target_normals : (R, N, 3) float normal change of each target at weight 1.
    times : (K,) float key times, s, strictly increasing.
    weights : (K, R) float target weights at each key.
    target_names : one name per target (Blender's shape keys, three.js's morph names).
    name : name of the mesh, node and clip.
    extras : JSON-able facts stored in the asset's ``extras`` (units, source, motion).
    """

    rest: NDArray[np.float64]
    faces: NDArray[np.int64]
    normals: NDArray[np.float64]
    target_positions: NDArray[np.float64]
    target_normals: NDArray[np.float64]
    times: NDArray[np.float64]
    weights: NDArray[np.float64]
    target_names: list[str] = field(default_factory=list)
    name: str = "organ"
    extras: dict = field(default_factory=dict)


class _Bin:
    """The binary chunk under construction: 4-byte aligned views and their accessors."""

    def __init__(self) -> None:
        self.data = bytearray()
        self.views: list[dict] = []
        self.accessors: list[dict] = []

    def add(
        self,
        array: NDArray,
        kind: str,
        component: int,
        target: int | None = None,
        bounds: bool = False,
    ) -> int:
        raw = np.ascontiguousarray(array).tobytes()
        self.data += b"\0" * (-len(self.data) % 4)
        view = {"buffer": 0, "byteOffset": len(self.data), "byteLength": len(raw)}
        if target is not None:
            view["target"] = target
        self.data += raw
        self.views.append(view)
        acc = {
            "bufferView": len(self.views) - 1,
            "componentType": component,
            "count": int(array.shape[0]),
            "type": kind,
        }
        if bounds:
            # min/max are required on POSITION and animation inputs; they must be the values
            # as stored (float32), or validators flag them.
            a = array.reshape(array.shape[0], -1)
            acc["min"] = [float(v) for v in a.min(axis=0)]
            acc["max"] = [float(v) for v in a.max(axis=0)]
        self.accessors.append(acc)
        return len(self.accessors) - 1


def glb_bytes(anim: MorphAnimation, generator: str = "medideform") -> bytes:
    """Encode ``anim`` as a GLB (positions in metres, glTF axes, float32)."""
    n = len(anim.rest)
    r = len(anim.target_positions)
    b = _Bin()
    f32 = np.float32
    index_type = _UINT16 if n <= 0xFFFF else _UINT32
    idx = np.asarray(anim.faces, dtype=np.uint16 if index_type == _UINT16 else np.uint32)
    i_acc = b.add(idx.reshape(-1), "SCALAR", index_type, _ELEMENT_ARRAY_BUFFER)
    p_acc = b.add(lps_mm_to_gltf(anim.rest).astype(f32), "VEC3", _FLOAT, _ARRAY_BUFFER, True)
    n_acc = b.add(
        lps_mm_to_gltf(anim.normals, vectors=True).astype(f32), "VEC3", _FLOAT, _ARRAY_BUFFER
    )
    targets = []
    for k in range(r):
        tp = b.add(
            lps_mm_to_gltf(anim.target_positions[k]).astype(f32),
            "VEC3",
            _FLOAT,
            _ARRAY_BUFFER,
            True,
        )
        tn = b.add(
            lps_mm_to_gltf(anim.target_normals[k], vectors=True).astype(f32),
            "VEC3",
            _FLOAT,
            _ARRAY_BUFFER,
        )
        targets.append({"POSITION": tp, "NORMAL": tn})
    primitive = {
        "attributes": {"POSITION": p_acc, "NORMAL": n_acc},
        "indices": i_acc,
        "mode": _TRIANGLES,
        "material": 0,
    }
    mesh: dict = {"name": anim.name, "primitives": [primitive]}
    doc: dict = {
        "asset": {"version": "2.0", "generator": generator, "extras": anim.extras},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"name": anim.name, "mesh": 0}],
        "meshes": [mesh],
        # Double-sided: an open mesh (a surface patch, a cut vessel) shows its inside too.
        "materials": [
            {
                "name": "tissue",
                "doubleSided": True,
                "pbrMetallicRoughness": {
                    "baseColorFactor": list(TISSUE_RGBA),
                    "metallicFactor": 0.0,
                    "roughnessFactor": 0.55,
                },
            }
        ],
    }
    if r:
        primitive["targets"] = targets
        mesh["weights"] = [0.0] * r
        # Blender and three.js name the shape keys from this.
        names = list(anim.target_names) or [f"target{k + 1}" for k in range(r)]
        mesh["extras"] = {"targetNames": names}
        t_acc = b.add(np.asarray(anim.times, dtype=f32), "SCALAR", _FLOAT, bounds=True)
        w_acc = b.add(np.asarray(anim.weights, dtype=f32).reshape(-1), "SCALAR", _FLOAT)
        doc["animations"] = [
            {
                "name": anim.name,
                "channels": [{"sampler": 0, "target": {"node": 0, "path": "weights"}}],
                "samplers": [{"input": t_acc, "output": w_acc, "interpolation": "LINEAR"}],
            }
        ]
    b.data += b"\0" * (-len(b.data) % 4)
    doc["buffers"] = [{"byteLength": len(b.data)}]
    doc["bufferViews"] = b.views
    doc["accessors"] = b.accessors
    # numpy scalars or arrays in the extras (motion parameters) become plain JSON values.
    js = json.dumps(
        doc, separators=(",", ":"), default=lambda o: o.tolist() if hasattr(o, "tolist") else str(o)
    ).encode("utf-8")
    js += b" " * (-len(js) % 4)
    total = 12 + 8 + len(js) + 8 + len(b.data)
    return b"".join(
        [
            struct.pack("<III", _GLB_MAGIC, 2, total),
            struct.pack("<II", len(js), _CHUNK_JSON),
            js,
            struct.pack("<II", len(b.data), _CHUNK_BIN),
            bytes(b.data),
        ]
    )


def write_glb(path: str | Path, anim: MorphAnimation, generator: str = "medideform") -> Path:
    """Write ``anim`` to ``path`` atomically."""
    from medideform.io.atomic import write_bytes_atomic

    path = Path(path)
    try:
        write_bytes_atomic(path, glb_bytes(anim, generator))
    except OSError as exc:
        raise ExportError(f"could not write {path}: {exc}") from exc
    return path
