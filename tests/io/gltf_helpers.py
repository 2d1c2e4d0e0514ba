"""Readers shared by the glTF tests: a GLB's arrays through pygltflib, VTP frames through VTK."""

from __future__ import annotations

from pathlib import Path

import numpy as np

#: glTF (X, Y, Z) from LPS (x, y, z): left, superior, anterior.
LPS_TO_GLTF = np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])


def read_vtp(path: Path) -> np.ndarray:
    from vtkmodules.util.numpy_support import vtk_to_numpy
    from vtkmodules.vtkIOXML import vtkXMLPolyDataReader

    r = vtkXMLPolyDataReader()
    r.SetFileName(str(path))
    r.Update()
    return vtk_to_numpy(r.GetOutput().GetPoints().GetData()).astype(float)


def to_gltf(lps_mm: np.ndarray) -> np.ndarray:
    return lps_mm @ LPS_TO_GLTF.T / 1000.0


class Glb:
    """The arrays of a GLB, read with pygltflib."""

    def __init__(self, path: Path) -> None:
        import pygltflib

        self.doc = pygltflib.GLTF2().load(str(path))
        self.blob = self.doc.binary_blob()

    def accessor(self, i: int) -> np.ndarray:
        a = self.doc.accessors[i]
        view = self.doc.bufferViews[a.bufferView]
        width = {"SCALAR": 1, "VEC3": 3}[a.type]
        dtype = {5126: np.float32, 5125: np.uint32, 5123: np.uint16}[a.componentType]
        out = np.frombuffer(
            self.blob,
            dtype=dtype,
            count=a.count * width,
            offset=view.byteOffset + (a.byteOffset or 0),
        )
        return out.reshape(a.count, width) if width > 1 else out

    @property
    def primitive(self):
        return self.doc.meshes[0].primitives[0]

    def rest(self) -> np.ndarray:
        return self.accessor(self.primitive.attributes.POSITION).astype(float)

    def targets(self, attr: str = "POSITION") -> np.ndarray:
        return np.stack(
            [
                self.accessor(getattr(t, attr) if not isinstance(t, dict) else t[attr]).astype(
                    float
                )
                for t in self.primitive.targets
            ]
        )

    def keys(self) -> tuple[np.ndarray, np.ndarray]:
        s = self.doc.animations[0].samplers[0]
        t = self.accessor(s.input).astype(float)
        return t, self.accessor(s.output).astype(float).reshape(len(t), -1)
