"""Label maps in, organ surfaces out: geometry against analytic values, real segmentations,
hostile files.

The synthetic label maps are written by independent writers (nibabel for NIfTI-1/2, pynrrd for
NRRD, SimpleITK for MetaImage) in rotated, axis-permuted, anisotropic frames, so a surface that
lands in the wrong place, mirrored or scaled, fails here.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from medideform.errors import MeshLoadError
from medideform.io import labelmaps
from medideform.io.meshes import load_mesh

DATA = Path(__file__).resolve().parents[1] / "data" / "labelmaps"
SLICER = DATA / "Segmentation.seg.nrrd"
SLICER_LAYERED = DATA / "SegmentationOverlapping.seg.nrrd"
TOTALSEG = DATA / "totalsegmentator_example_seg.nii.gz"

#: LPS <-> RAS: x and y change sign.
FLIP = np.diag([-1.0, -1.0, 1.0])


def rotation(ax: float, ay: float, az: float) -> np.ndarray:
    cx, sx, cy, sy, cz, sz = np.cos(ax), np.sin(ax), np.cos(ay), np.sin(ay), np.cos(az), np.sin(az)
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return rz @ ry @ rx


#: A frame that is rotated, permutes the axes (i runs along z, k along x) and is anisotropic.
DIRECTION = rotation(0.3, -0.5, 0.9) @ np.array([[0, 0, 1], [1, 0, 0], [0, 1, 0]], float)
SPACING = np.array([0.9, 1.4, 2.2])
ORIGIN = np.array([-40.0, 25.0, 310.0])
SHAPE_IJK = (44, 34, 24)


def physical(ijk: np.ndarray) -> np.ndarray:
    """LPS mm of voxel indices (N, 3) in the test frame."""
    return ORIGIN + (ijk * SPACING) @ DIRECTION.T


def sphere_labels(center_lps: np.ndarray, radius: float, value: int = 3) -> np.ndarray:
    """(I, J, K) label array: ``value`` where the voxel centre lies in the sphere."""
    ijk = np.stack(np.meshgrid(*[np.arange(n) for n in SHAPE_IJK], indexing="ij"), axis=-1).reshape(
        -1, 3
    )
    inside = np.linalg.norm(physical(ijk) - center_lps, axis=1) <= radius
    return np.where(inside, value, 0).reshape(SHAPE_IJK).astype(np.uint8)


def voxel_facts(lab: np.ndarray, value: int) -> tuple[float, np.ndarray]:
    """Voxel volume (mm^3) and voxel-centre centroid (LPS mm) of a label, from the array itself."""
    ijk = np.argwhere(lab == value)
    return len(ijk) * float(np.prod(SPACING)), physical(ijk.astype(float)).mean(axis=0)


def surface_facts(points: np.ndarray, faces: np.ndarray) -> tuple[float, np.ndarray]:
    a, b, c = points[faces[:, 0]], points[faces[:, 1]], points[faces[:, 2]]
    vt = np.einsum("ij,ij->i", a, np.cross(b, c)) / 6.0
    return float(vt.sum()), (vt[:, None] * (a + b + c)).sum(0) / (4.0 * vt.sum())


def in_voxels(offset_lps: np.ndarray) -> np.ndarray:
    """An LPS offset expressed along the image axes, in voxels."""
    return np.abs(DIRECTION.T @ offset_lps) / SPACING


def write_nifti(
    path: Path, lab: np.ndarray, version: int = 1, extension_xml: bytes | None = None
) -> Path:
    import nibabel as nib

    affine = np.eye(4)
    affine[:3, :3] = FLIP @ DIRECTION @ np.diag(SPACING)  # NIfTI stores RAS
    affine[:3, 3] = FLIP @ ORIGIN
    cls = nib.Nifti1Image if version == 1 else nib.Nifti2Image
    img = cls(lab, affine)
    img.header.set_sform(affine, code=1)
    img.header.set_qform(affine, code=1)
    if extension_xml is not None:
        img.header.extensions.append(nib.nifti1.Nifti1Extension(0, extension_xml))
    nib.save(img, str(path))
    return path


def write_nrrd(
    path: Path, lab: np.ndarray, space: str = "right-anterior-superior", extra: dict | None = None
) -> Path:
    import nrrd

    frame = FLIP if space.startswith("right") else np.eye(3)
    header = {
        "space": space,
        "space directions": (frame @ DIRECTION @ np.diag(SPACING)).T,
        "space origin": frame @ ORIGIN,
        "kinds": ["domain"] * 3,
        "encoding": "gzip",
        **(extra or {}),
    }
    nrrd.write(str(path), lab, header=header, index_order="F")
    return path


def write_mha(path: Path, lab: np.ndarray) -> Path:
    import SimpleITK as sitk

    img = sitk.GetImageFromArray(np.ascontiguousarray(lab.transpose(2, 1, 0)))
    img.SetSpacing(SPACING.tolist())
    img.SetOrigin(ORIGIN.tolist())
    img.SetDirection(DIRECTION.ravel().tolist())
    sitk.WriteImage(img, str(path))
    return path


CENTER = physical(np.array([21.0, 16.5, 11.3]))
RADIUS = 14.0


@pytest.fixture(scope="module")
def sphere() -> np.ndarray:
    return sphere_labels(CENTER, RADIUS)


@pytest.mark.parametrize("kind", ["nii1", "nii2", "nrrd-ras", "nrrd-lps", "mha"])
def test_sphere_lands_on_its_voxels_in_every_format(tmp_path, sphere, kind):
    writers = {
        "nii1": lambda: write_nifti(tmp_path / "s.nii.gz", sphere, 1),
        "nii2": lambda: write_nifti(tmp_path / "s.nii", sphere, 2),
        "nrrd-ras": lambda: write_nrrd(tmp_path / "s.nrrd", sphere),
        "nrrd-lps": lambda: write_nrrd(tmp_path / "s.nrrd", sphere, "left-posterior-superior"),
        "mha": lambda: write_mha(tmp_path / "s.mha", sphere),
    }
    path = writers[kind]()
    lm = labelmaps.read_labelmap(path)
    assert [s.value for s in lm.segments] == [3]
    seg = lm.segments[0]
    vox_mm3, vox_centroid = voxel_facts(sphere, 3)
    assert seg.voxels == int((sphere == 3).sum())
    # NIfTI keeps its affine in float32: 1e-6 relative is what the file can hold.
    assert seg.volume_ml == pytest.approx(vox_mm3 / 1000.0, rel=1e-6)
    np.testing.assert_allclose(seg.centroid_mm, vox_centroid, atol=1e-4)
    if kind == "nii2":
        assert lm.format.startswith("NIfTI-2")
    mesh = load_mesh(path)
    vol, centroid = surface_facts(mesh.points, mesh.faces)
    assert mesh.report.closed and mesh.report.non_manifold_edges == 0
    assert vol == pytest.approx(vox_mm3, rel=0.01)
    assert np.all(in_voxels(centroid - vox_centroid) <= 0.25)
    # The surface encloses the analytic sphere to within a voxel everywhere.
    r = np.linalg.norm(mesh.points - CENTER, axis=1)
    assert np.abs(r - RADIUS).max() < SPACING.max()
    assert mesh.report.space == "LPS" and mesh.report.unit_guess == "mm"


def test_label_cut_by_the_border_is_capped(tmp_path):
    lab = np.zeros(SHAPE_IJK, np.uint8)
    lab[:10, 5:20, 3:15] = 7  # touches the i = 0 face of the image
    mesh = load_mesh(write_mha(tmp_path / "box.mha", lab))
    assert mesh.report.closed and mesh.report.holes == 0
    vol, centroid = surface_facts(mesh.points, mesh.faces)
    vox_mm3, vox_centroid = voxel_facts(lab, 7)
    assert vol == pytest.approx(vox_mm3, rel=0.01)
    assert np.all(in_voxels(centroid - vox_centroid) <= 0.25)


def test_bounds_are_the_voxels_outer_faces(tmp_path):
    lab = np.zeros(SHAPE_IJK, np.uint8)
    lab[4:9, 6:8, 2:12] = 1
    seg = labelmaps.read_labelmap(write_mha(tmp_path / "b.mha", lab)).segments[0]
    corners = np.array([[i, j, k] for i in (3.5, 8.5) for j in (5.5, 7.5) for k in (1.5, 11.5)])
    phys = physical(corners)
    want = np.column_stack([phys.min(0), phys.max(0)]).ravel()
    np.testing.assert_allclose(seg.bounds_mm, want, atol=1e-6)


def test_names_from_nifti_extension_and_user_table(tmp_path, sphere):
    xml = (
        b'<?xml version="1.0"?><CaretExtension><VolumeInformation Index="0"><LabelTable>'
        b'<Label Key="3" Red="1" Green="0" Blue="0" Alpha="1"><![CDATA[liver]]></Label>'
        b"</LabelTable></VolumeInformation></CaretExtension>"
    )
    path = write_nifti(tmp_path / "named.nii.gz", sphere, 1, xml)
    assert labelmaps.read_labelmap(path).segments[0].label == "liver"
    table = tmp_path / "names.csv"
    table.write_text("value,name\n3,left kidney\n")
    seg = labelmaps.read_labelmap(path, label_table=table).segments[0]
    assert seg.label == "left kidney"
    assert (
        labelmaps.choose_segments(
            labelmaps.read_labelmap(path, label_table=table), ["LEFT KIDNEY"]
        )[0]
        is not None
    )
    ctbl = tmp_path / "colors.txt"
    ctbl.write_text("# Slicer colour table\n0 background 0 0 0 0\n3 spleen 200 10 10 255\n")
    seg = labelmaps.read_labelmap(path, label_table=ctbl).segments[0]
    assert seg.label == "spleen" and seg.color == pytest.approx([200 / 255, 10 / 255, 10 / 255])


def test_slicer_segmentation_names_and_geometry():
    lm = labelmaps.read_labelmap(SLICER)
    names = [s.label for s in lm.segments]
    assert names == [
        "ribs",
        "cervical vertebral column",
        "thoracic vertebral column",
        "lumbar vertebral column",
        "right lung",
        "left lung",
        "tissue",
    ]
    assert lm.spacing == pytest.approx([3.04687595367432, 3.04687595367432, 10.0])
    # LPS file, directions (-1, -1, 1): voxel (0, 0, 0)'s centre is the origin, +i goes right (-x).
    assert lm.direction == pytest.approx([-1, 0, 0, 0, -1, 0, 0, 0, 1])
    lung = next(s for s in lm.segments if s.label == "right lung")
    assert lung.volume_ml == pytest.approx(lung.voxels * 3.04687595367432**2 * 10.0 / 1000.0)
    # The right lung lies on the patient's right: negative x in LPS.
    assert lung.centroid_mm[0] < 0


def test_layered_slicer_segmentation_two_organs_one_mesh():
    mesh = load_mesh(SLICER_LAYERED, labels=["left lung", "overlapping sphere"])
    organs = mesh.report.organs
    assert [o.name for o in organs] == ["left lung", "overlapping sphere"]
    assert organs[0].vertex_stop == organs[1].vertex_start
    assert organs[-1].vertex_stop == len(mesh.points) and organs[-1].face_stop == len(mesh.faces)
    lm = labelmaps.read_labelmap(SLICER_LAYERED)
    spacing = np.array(lm.spacing)
    for organ in organs:
        seg = next(s for s in lm.segments if s.label == organ.name)
        f = mesh.faces[organ.face_start : organ.face_stop]
        vol, centroid = surface_facts(mesh.points, f)
        assert vol / 1000.0 == pytest.approx(seg.volume_ml, rel=0.01), organ.name
        d = np.asarray(lm.direction).reshape(3, 3)
        assert np.all(np.abs(d.T @ (centroid - np.asarray(seg.centroid_mm))) / spacing <= 0.25), (
            organ.name
        )
    with pytest.raises(MeshLoadError, match="2 layers"):
        load_mesh(SLICER_LAYERED, labels=["1"])


@pytest.mark.parametrize("label", ["liver", "spleen", "kidney_left", "pancreas", "aorta"])
def test_totalsegmentator_organs(label):
    lm = labelmaps.read_labelmap(TOTALSEG)
    assert len(lm.segments) == 41 and lm.named_by == "nifti"
    seg = labelmaps.choose_segments(lm, [label])[0]
    surf = labelmaps.extract_surfaces(lm, [seg])[0]
    vol, centroid = surface_facts(surf.points, surf.faces)
    assert vol / 1000.0 == pytest.approx(seg.volume_ml, rel=0.01)
    d = np.asarray(lm.direction).reshape(3, 3)
    assert np.all(
        np.abs(d.T @ (centroid - np.asarray(seg.centroid_mm))) / np.asarray(lm.spacing) <= 0.25
    )
    # NIfTI stores RAS; the file's direction is RAS identity, so LPS has x and y mirrored.
    assert lm.direction == pytest.approx([-1, 0, 0, 0, -1, 0, 0, 0, 1])


def test_liver_lies_on_the_patients_right():
    lm = labelmaps.read_labelmap(TOTALSEG)
    liver = labelmaps.choose_segments(lm, ["liver"])[0]
    spleen = labelmaps.choose_segments(lm, ["spleen"])[0]
    # LPS: +x is the patient's left. The liver is on the right, the spleen on the left.
    assert liver.centroid_mm[0] < 0 < spleen.centroid_mm[0]


def test_several_labels_need_a_choice():
    with pytest.raises(MeshLoadError, match=r"holds 7 labels.*--label"):
        load_mesh(SLICER)
    with pytest.raises(MeshLoadError, match="no label 'heart'"):
        load_mesh(SLICER, labels=["heart"])


def _nrrd_header_only(path: Path, text: str) -> Path:
    path.write_bytes(text.encode() + b"\n\x00\x01")
    return path


@pytest.mark.parametrize(
    "name,content,message",
    [
        (
            "huge.nrrd",
            "NRRD0004\ntype: unsigned char\ndimension: 3\nsizes: 100000 100000 100000\n"
            "encoding: raw\n",
            "voxels",
        ),
        (
            "flat.nrrd",
            "NRRD0004\ntype: unsigned char\ndimension: 2\nsizes: 10 10\nencoding: raw\n",
            "2D",
        ),
        ("junk.nii.gz", None, "could not parse"),
    ],
)
def test_hostile_label_maps_are_one_line(tmp_path, name, content, message):
    path = tmp_path / name
    if content is None:
        path.write_bytes(b"\x1f\x8b\x08\x00garbage" * 10)
    else:
        _nrrd_header_only(path, content)
    with pytest.raises(MeshLoadError) as err:
        labelmaps.read_labelmap(path)
    text = str(err.value)
    assert message in text and "\n" not in text and len(text) < 400


def test_intensity_image_is_refused(tmp_path):
    import SimpleITK as sitk

    img = sitk.GetImageFromArray(
        np.random.default_rng(0).normal(size=(8, 9, 10)).astype(np.float32)
    )
    sitk.WriteImage(img, str(tmp_path / "ct.mha"))
    with pytest.raises(MeshLoadError, match="non-integer"):
        labelmaps.read_labelmap(tmp_path / "ct.mha")


def test_empty_label_map_and_non_files(tmp_path):
    write_mha(tmp_path / "zero.mha", np.zeros(SHAPE_IJK, np.uint8))
    with pytest.raises(MeshLoadError, match="no labels"):
        labelmaps.read_labelmap(tmp_path / "zero.mha")
    (tmp_path / "dir.nii").mkdir()
    with pytest.raises(MeshLoadError, match="not a regular file"):
        labelmaps.read_labelmap(tmp_path / "dir.nii")
    os.mkfifo(tmp_path / "pipe.nrrd")
    with pytest.raises(MeshLoadError, match="not a regular file"):
        labelmaps.read_labelmap(tmp_path / "pipe.nrrd")


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "medideform", *args],
        capture_output=True,
        text=True,
        timeout=300,
        stdin=subprocess.DEVNULL,
    )


def test_info_lists_labels_with_units_and_json():
    r = _cli("info", str(TOTALSEG))
    assert r.returncode == 0, r.stderr
    lines = [ln for ln in r.stdout.splitlines() if " mL " in ln]
    assert len(lines) == 41
    liver = next(ln for ln in lines if " liver " in ln)
    assert "voxels" in liver and "mL" in liver and "LPS mm" in liver
    r = _cli("info", str(SLICER_LAYERED), "--json")
    assert r.returncode == 0, r.stderr
    data = json.loads(r.stdout)
    assert data["space"] == "LPS" and len(data["labels"]) == 8
    assert {x["layer"] for x in data["labels"]} == {0, 1}
    r = _cli("info", str(SLICER))
    assert r.returncode == 0 and "ribs" in r.stdout
    r = _cli("info", str(SLICER), "--label", "nope")
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "no label 'nope'" in r.stderr
