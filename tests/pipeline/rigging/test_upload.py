"""rig_from_upload end to end: drawings (world frame, texture, masks), meshes, rigged GLBs, the CLI."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import cv2
import numpy as np
import pytest
import trimesh
from click.testing import CliRunner
from PIL import Image

from pipeline.cli.rig import command as rig_command
from pipeline.config import AnimateOptions
from pipeline.errors import InputError
from pipeline.io.gltf_export import export_glb
from pipeline.rigging import RigResult, rig_from_upload, skeleton_overlay
from pipeline.rigging.overlay import render_mesh
from pipeline.rigging.skinning import point_segment_distance
from tools.synthetic import make_rig
from tests.pipeline.rigging import sketches
from tests.pipeline.rigging.conftest import DRAWINGS, input_pixels

SMALL = {"rig": {"face_budget": 2000}}


@pytest.fixture(scope="module")
def six_armed_png(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("up") / "monster.png"
    Image.fromarray(sketches.six_armed().image).save(path)
    return path


@pytest.mark.parametrize("height", [1.0, 2.5])
def test_world_frame_scale_feet_and_facing(six_armed_png, height):
    res = rig_from_upload(six_armed_png, AnimateOptions.parse({"rig": {"face_budget": 2000,
                                                                      "character_height": height}}))
    V = res.rig.mesh.vertices
    assert V[:, 1].min() == pytest.approx(0.0, abs=1e-6)
    assert res.rig.mesh.height == pytest.approx(height, rel=1e-5)
    sk = res.rig.skeleton
    # The image's left half is the character's right (−X); joint pixels track positions.
    px = res.joint_pixels
    for j in range(sk.num_joints):
        if sk.sides[j] == "right":
            assert sk.rest_positions[j, 0] < 0 and px[j, 0] < res.image.shape[1] / 2
    slope = np.polyfit(px[:, 0], sk.rest_positions[:, 0], 1)[0]
    assert slope == pytest.approx(height / res.mask.any(axis=1).sum(), rel=0.03)
    # Facing +Z: the front sheet (the drawing) has outward normals towards +Z.
    n = res.rig.mesh.vertex_normals()
    assert (n[V[:, 2] > 0.02 * height, 2] > 0).mean() > 0.95
    assert (np.abs(sk.rest_positions[:, 2]) < 1e-6).all()  # joints on the mid-plane


def test_mesh_carries_the_drawing_as_texture(six_armed_png):
    res = rig_from_upload(six_armed_png, AnimateOptions.parse(SMALL))
    mesh = res.rig.mesh
    assert mesh.texture.shape[:2] == res.image.shape[:2]  # 1024 px: no resizing needed here
    assert mesh.uv.min() >= 0 and mesh.uv.max() <= 1
    # The drawing itself, except the outline band along the silhouette (3 % of the long side)
    # and the exterior, which hold the interior colour so the rim shows no dark seam.
    depth = cv2.distanceTransform(res.mask.astype(np.uint8), cv2.DIST_L2, 5)
    deep = depth > 0.03 * max(res.mask.shape) + 2
    np.testing.assert_array_equal(mesh.texture[deep], res.image[deep])
    # The uv of a vertex is the drawing pixel it came from: world (x, y) is an exact similarity of
    # (u, v) with one scale and y pointing up (v down), on the front and the back alike.
    A = np.column_stack([mesh.uv[:, 0], np.ones(len(mesh.uv))])
    (a, _), res_x, *_ = np.linalg.lstsq(A, mesh.vertices[:, 0], rcond=None)
    B = np.column_stack([mesh.uv[:, 1], np.ones(len(mesh.uv))])
    (c, _), res_y, *_ = np.linalg.lstsq(B, mesh.vertices[:, 1], rcond=None)
    assert a > 0 and c < 0
    assert a / mesh.texture.shape[1] == pytest.approx(-c / mesh.texture.shape[0], rel=1e-4)
    assert np.sqrt(res_x[0] / len(A)) < 1e-5 and np.sqrt(res_y[0] / len(A)) < 1e-5


def test_uploaded_mask_overrides_the_silhouette(six_armed_png, tmp_path):
    mask = np.zeros((800, 1024), np.uint8)
    cv2.ellipse(mask, (512, 400), (300, 150), 0, 0, 360, 255, -1)
    mpath = tmp_path / "mask.png"
    Image.fromarray(mask).save(mpath)
    res = rig_from_upload(six_armed_png, AnimateOptions.parse(SMALL), mask_path=mpath)
    np.testing.assert_array_equal(res.mask, mask > 127)
    V = res.rig.mesh.vertices
    # The drawing's width lies along X, or along Z when a profile was turned to face +Z.
    width = max(np.ptp(V[:, 0]), np.ptp(V[:, 2]))
    assert width / np.ptp(V[:, 1]) == pytest.approx(2.0, rel=0.03)


def test_real_drawing_pixels_are_input_pixels(real_rigs):
    if not DRAWINGS.is_dir():
        pytest.skip("example drawings are not available")
    res = rig_from_upload(DRAWINGS / "char2" / "texture.png", AnimateOptions())
    _, dr = real_rigs["char2"]
    np.testing.assert_allclose(res.joint_pixels, input_pixels(dr), atol=1e-6)
    assert res.image.shape[:2] == res.mask.shape == (392, 333)
    assert skeleton_overlay(res).shape == (392, 333, 3)


def test_unskinned_mesh_upload_is_rigged(tmp_path):
    src = make_rig("quadruped")
    path = tmp_path / "dog.obj"
    trimesh.Trimesh(src.mesh.vertices, src.mesh.faces).export(path)
    res = rig_from_upload(path, AnimateOptions())
    rig = res.rig
    assert res.image is None and res.joint_pixels is None
    assert rig.morphology == "quadruped"
    assert rig.mesh.height == pytest.approx(1.0, rel=1e-5) and rig.mesh.vertices[:, 1].min() == pytest.approx(0)
    c = Counter(rig.skeleton.labels)
    assert c["foot"] >= 3 and c["tail"] >= 1 and c["head"] == 1
    # Joints lie on the source's bones (inside its tubes, radius ≤ 0.12), after the rescale.
    k = 1.0 / src.mesh.height
    lo = src.mesh.vertices.min(0)
    shift = np.array([(lo[0] + src.mesh.vertices[:, 0].max()) / 2, lo[1],
                      (lo[2] + src.mesh.vertices[:, 2].max()) / 2])
    bones_a = (src.skeleton.rest_positions[src.skeleton.parents[1:]] - shift) * k
    bones_b = (src.skeleton.rest_positions[1:] - shift) * k
    d, _ = point_segment_distance(rig.skeleton.rest_positions.astype(float), bones_a, bones_b)
    assert np.percentile(d.min(axis=1), 90) < 0.12
    feet = [j for j, l in enumerate(rig.skeleton.labels) if l == "foot"]
    assert rig.skeleton.rest_positions[feet, 1].max() < 0.12


def test_skinned_glb_is_returned_with_labels_from_names(tmp_path):
    src = make_rig("biped")
    path = tmp_path / "biped.glb"
    export_glb(src, path)
    res = rig_from_upload(path, AnimateOptions())
    assert res.rig.skeleton.names == src.skeleton.names
    assert res.rig.skeleton.labels == src.skeleton.labels
    assert res.rig.skeleton.sides == src.skeleton.sides
    np.testing.assert_allclose(res.rig.skin_weights, src.skin_weights, atol=1e-3)
    assert res.rig.morphology == "biped"


@pytest.mark.parametrize("content,suffix,code", [
    (b"hello", ".txt", "unsupported_format"),
    (b"\x89PNG\r\n\x1a\nbroken", ".png", "unsupported_format"),
    (b"solid nothing\n", ".obj", None),
])
def test_bad_uploads(tmp_path, content, suffix, code):
    path = tmp_path / f"up{suffix}"
    path.write_bytes(content)
    with pytest.raises(InputError) as err:
        rig_from_upload(path, AnimateOptions())
    assert err.value.code in ((code,) if code else ("unsupported_format", "invalid_mesh"))


def test_cli_writes_a_valid_glb_and_joints_json(six_armed_png, tmp_path, gltf_validator):
    out, joints, overlay = tmp_path / "rig.glb", tmp_path / "joints.json", tmp_path / "overlay.png"
    result = CliRunner().invoke(rig_command, [str(six_armed_png), "-o", str(out), "--joints-json",
                                              str(joints), "--overlay", str(overlay)])
    assert result.exit_code == 0, result.output
    gltf_validator(out)
    doc = json.loads(joints.read_text())
    assert doc["morphology"] == "biped" and 0 < doc["morphology_confidence"] <= 1
    names = [j["name"] for j in doc["joints"]]
    assert doc["joints"][0]["parent"] is None
    for j in doc["joints"][1:]:
        assert names.index(j["parent"]) < names.index(j["name"])
    hands = [j for j in doc["joints"] if j["label"] == "hand"]
    assert len(hands) == 6
    # Pixels are (column, row) in the input drawing; left hands are on the image's right.
    for h in hands:
        assert (h["pixel"][0] > 512) == (h["side"] == "left") and len(h["position"]) == 3
    assert Image.open(overlay).size == (1024, 800)


def test_cli_reports_input_errors(tmp_path):
    bad = tmp_path / "x.png"
    bad.write_bytes(b"not an image")
    result = CliRunner().invoke(rig_command, [str(bad), "-o", str(tmp_path / "r.glb")])
    assert result.exit_code == 2 and "unsupported_format" in result.output


def test_contact_sheet(real_rigs, sketch_rigs, artifacts_dir):
    """drawing | mask | skeleton overlay | mesh render, one row per character (look at it)."""
    rows = []
    items = [(n, img[..., :3], dr) for n, (img, dr) in real_rigs.items()]
    items += [(n, sk.image[..., :3], dr) for n, (sk, dr) in sketch_rigs.items()]
    h = 260
    for name, image, dr in items:
        tm = trimesh.Trimesh(dr.rig.mesh.vertices, dr.rig.mesh.faces, process=False)
        assert tm.is_watertight and tm.is_winding_consistent and tm.volume > 0, name
        over = skeleton_overlay(RigResult(dr.rig, dr.image, dr.mask, dr.joint_pixels))
        tiles = [image, np.dstack([dr.mask * 255] * 3).astype(np.uint8), over,
                 render_mesh(dr.rig.mesh, 480, 0.6, dr.rig.skeleton)]
        row = np.concatenate([cv2.resize(t, (int(t.shape[1] * h / t.shape[0]), h)) for t in tiles], 1)
        cv2.putText(row, f"{name}: {dr.rig.morphology} {dr.rig.morphology_confidence:.2f}", (6, 22),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.7, (200, 0, 0), 2)
        rows.append(row)
    width = max(r.shape[1] for r in rows)
    sheet = np.concatenate([np.pad(r, ((0, 4), (0, width - r.shape[1]), (0, 0)), constant_values=255)
                            for r in rows])
    out = artifacts_dir / "rigging"
    out.mkdir(parents=True, exist_ok=True)
    Image.fromarray(sheet).save(out / "contact_sheet.png")
    assert sheet.shape[0] == len(items) * (h + 4)


def test_mesh_over_the_budget_is_too_large(tmp_path):
    from pipeline.io.limits import InputLimits

    path = tmp_path / "m.obj"
    src = make_rig("biped")
    trimesh.Trimesh(src.mesh.vertices, src.mesh.faces).export(path)
    with pytest.raises(InputError) as err:
        rig_from_upload(path, AnimateOptions(), limits=InputLimits(max_vertices=100))
    assert err.value.code == "mesh_too_large" and "the limit is 100 vertices" in err.value.message


def test_same_drawing_same_rig(six_armed_png):
    a = rig_from_upload(six_armed_png, AnimateOptions.parse(SMALL)).rig
    b = rig_from_upload(six_armed_png, AnimateOptions.parse(SMALL)).rig
    np.testing.assert_array_equal(a.mesh.vertices, b.mesh.vertices)
    np.testing.assert_array_equal(a.skin_weights, b.skin_weights)
    assert a.skeleton.names == b.skeleton.names
