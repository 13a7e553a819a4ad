"""GLB export validity (Khronos validator), round trips, and import of other tools' and hostile files."""

from __future__ import annotations

import base64
import json
import struct

import numpy as np
import pygltflib
import pytest
import trimesh

from pipeline.errors import InputError
from pipeline.io.gltf_export import build_glb, compress_residuals, export_glb
from pipeline.io.inputs import load_asset, load_asset_bytes
from pipeline.io.limits import InputLimits
from pipeline.kinematics import pose_numpy
from tools.synthetic import make_rig
from pipeline.types import Animation, Mesh, MotionParams, Rig, SecondaryMotion


def _animation(kind="quadruped", T=20, seed=0, dynamic=60, with_offsets=True):
    rig = make_rig(kind)
    J = rig.skeleton.num_joints
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 2 * np.pi, T)[:, None, None]
    rot = 0.6 * np.sin(t + rng.uniform(0, 6, (1, J, 3))) * rng.uniform(0, 1, (1, J, 3))
    root = np.c_[np.zeros(T), 0.05 * np.sin(t[:, 0, 0]), np.linspace(0, 0.5, T)]
    off = np.zeros((T, J, 3))
    if with_offsets:
        off[:, 4] = 0.02 * np.sin(t[:, 0])
    sec = None
    if dynamic:
        ids = np.arange(0, dynamic * 3, 3)
        base = rng.normal(0, 0.01, (3, dynamic, 3))
        sec = SecondaryMotion(ids, np.einsum("tk,kdc->tdc", np.c_[np.sin(t[:, 0, 0]), np.cos(t[:, 0, 0]),
                                                                   np.sin(2 * t[:, 0, 0])], base))
    return Animation(rig, MotionParams(rot, root, off), fps=24, secondary=sec)


def _posed(rig, motion, secondary=None):
    v, _ = pose_numpy(rig, motion.rot, motion.root, motion.offsets, dtype=__import__("torch").float64)
    if secondary is not None:
        v[:, secondary.vertex_ids] += secondary.residuals
    return v


@pytest.mark.parametrize("kind", ["biped", "quadruped", "flying", "aquatic", "non-living", "many-limbed"])
def test_exported_animation_is_valid_and_round_trips(kind, tmp_path, gltf_validator):
    anim = _animation(kind)
    path = tmp_path / f"{kind}.glb"
    report = export_glb(anim, path, morph_targets=8)
    rep = gltf_validator(path)
    assert rep["issues"]["numErrors"] == 0
    asset = load_asset(path)
    assert asset.rig.skeleton.names == anim.rig.skeleton.names
    assert asset.rig.skeleton.labels == anim.rig.skeleton.labels
    assert asset.rig.morphology == anim.rig.morphology
    assert asset.fps == 24 and asset.motion.num_frames == anim.num_frames
    assert report.morph_targets == 3 and report.morph_max_error < 1e-6    # rank-3 residuals
    expected = _posed(anim.rig, anim.motion, anim.secondary)
    got = _posed(asset.rig, asset.motion, asset.secondary)
    assert np.abs(expected - got).max() <= 1e-4 * anim.rig.mesh.height


def test_accessor_bounds_match_data(tmp_path):
    anim = _animation("biped")
    data, _ = build_glb(anim)
    gl = pygltflib.GLTF2.load_from_bytes(data)
    pos = gl.accessors[gl.meshes[0].primitives[0].attributes.POSITION]
    assert np.allclose(pos.min, anim.rig.mesh.vertices.min(0), atol=1e-6)
    assert np.allclose(pos.max, anim.rig.mesh.vertices.max(0), atol=1e-6)
    assert pos.count == len(anim.rig.mesh.vertices)
    assert len(gl.skins[0].joints) == anim.rig.skeleton.num_joints
    channels = {(c.target.node, c.target.path) for c in gl.animations[0].channels}
    assert (0, "translation") in channels and (4, "translation") in channels
    assert (5, "translation") not in channels                   # δ = 0 there: no channel


def test_export_is_deterministic(tmp_path):
    a, b = build_glb(_animation("flying"))[0], build_glb(_animation("flying"))[0]
    assert a == b


def test_morph_compression_reports_error():
    rng = np.random.default_rng(1)
    res = rng.normal(0, 0.01, (30, 40, 3))                     # full rank: K=4 cannot be exact
    comp = compress_residuals(SecondaryMotion(np.arange(40), res), 4)
    assert comp.targets.shape == (4, 40, 3) and comp.weights.shape == (30, 4)
    approx = np.einsum("tk,kdc->tdc", comp.weights, comp.targets)
    assert comp.max_error == pytest.approx(np.linalg.norm(approx - res, axis=-1).max(), rel=1e-5)
    full = compress_residuals(SecondaryMotion(np.arange(40), res), 30)
    assert full.max_error < 1e-9 < comp.max_error
    assert np.abs(comp.weights).max() <= 1.0 + 1e-6


def test_rest_rig_export_and_textured_mesh(tmp_path, gltf_validator):
    rig = make_rig("biped")
    tex = np.zeros((32, 32, 3), np.uint8)
    tex[:16] = [255, 0, 0]
    uv = np.c_[np.linspace(0, 1, len(rig.mesh.vertices)), np.full(len(rig.mesh.vertices), 0.25)]
    rig = Rig(Mesh(rig.mesh.vertices, rig.mesh.faces, uv=uv, texture=tex), rig.skeleton,
              rig.skin_indices, rig.skin_weights)
    export_glb(rig, tmp_path / "rig.glb")
    gltf_validator(tmp_path / "rig.glb")
    back = load_asset(tmp_path / "rig.glb")
    assert back.motion is None
    assert np.array_equal(back.mesh.texture, tex)
    assert np.allclose(back.mesh.uv, uv, atol=1e-6)
    assert np.allclose(back.mesh.vertices, rig.mesh.vertices, atol=1e-6)


def test_a_texture_read_from_a_glb_is_written_again_without_encoding_it(tmp_path, monkeypatch):
    """The render stage writes the texture it read from rig.glb into animation.glb: the file's
    own PNG goes in (same pixels); a texture that was not read from a PNG is encoded."""
    from pipeline.io import png

    rig = make_rig("biped")
    tex = np.random.default_rng(0).integers(0, 255, (24, 40, 3), dtype=np.uint8)
    uv = np.c_[np.linspace(0, 1, len(rig.mesh.vertices)), np.full(len(rig.mesh.vertices), 0.5)]
    rig = Rig(Mesh(rig.mesh.vertices, rig.mesh.faces, uv=uv, texture=tex), rig.skeleton,
              rig.skin_indices, rig.skin_weights)
    encoded = []
    real = png.png_bytes
    monkeypatch.setattr(png, "png_bytes", lambda image, level=3: encoded.append(level) or real(image, level))
    export_glb(rig, tmp_path / "first.glb")
    assert encoded == [6]                                   # a new texture is encoded once
    back = load_asset(tmp_path / "first.glb").rig
    assert not back.mesh.texture.flags.writeable
    export_glb(back, tmp_path / "second.glb")
    assert encoded == [6]                                   # the read texture's file is reused
    again = load_asset(tmp_path / "second.glb").rig
    assert np.array_equal(again.mesh.texture, tex)
    copy = np.array(back.mesh.texture)                      # the same pixels, but not that file's array
    assert png.png_of(copy, 6) == real(copy, 6) and encoded == [6, 6]


def test_import_trimesh_written_files(tmp_path):
    box = trimesh.creation.box(extents=(1, 2, 3))
    box.visual.vertex_colors = np.tile([255, 0, 0, 255], (len(box.vertices), 1))
    for ext in ("glb", "obj", "ply"):
        p = tmp_path / f"box.{ext}"
        box.export(p)
        asset = load_asset(p)
        assert asset.rig is None
        assert np.allclose(asset.mesh.vertices.min(0), [-0.5, -1, -1.5], atol=1e-6)
        assert np.allclose(asset.mesh.vertices.max(0), [0.5, 1, 1.5], atol=1e-6)
        assert len(asset.mesh.faces) == 12
    # node transforms are baked: a translated, scaled mesh inside a scene
    scene = trimesh.Scene()
    scene.add_geometry(trimesh.creation.box(extents=(1, 1, 1)),
                       transform=trimesh.transformations.compose_matrix(scale=[2, 2, 2],
                                                                       translate=[0, 5, 0]))
    scene.export(tmp_path / "scene.glb")
    v = load_asset(tmp_path / "scene.glb").mesh.vertices
    assert np.allclose(v.min(0), [-1, 4, -1], atol=1e-5) and np.allclose(v.max(0), [1, 6, 1], atol=1e-5)


def _hand_built_skinned_glb(path):
    """Two joints (node 1 at origin, node 2 one metre up, rotated 90° about Z at rest, its IBM
    the inverse of that), a quad skinned half to each, and a two-key animation of node 2."""
    positions = np.array([[0, 0, 0], [1, 0, 0], [1, 2, 0], [0, 2, 0]], np.float32)
    indices = np.array([0, 1, 2, 0, 2, 3], np.uint16)
    joints = np.array([[0, 0, 0, 0], [0, 0, 0, 0], [1, 0, 0, 0], [1, 0, 0, 0]], np.uint8)
    weights = np.array([[1, 0, 0, 0], [1, 0, 0, 0], [1, 0, 0, 0], [1, 0, 0, 0]], np.float32)
    s = np.sqrt(0.5)
    rest_q = [0, 0, s, s]                                        # 90° about +Z
    W1 = np.eye(4)
    W2 = np.eye(4)
    W2[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]
    W2[:3, 3] = [0, 1, 0]
    ibm = np.stack([np.linalg.inv(W1), np.linalg.inv(W2)]).transpose(0, 2, 1).astype(np.float32)
    times = np.array([0, 1], np.float32)
    rots = np.array([rest_q, [0, 0, 0, 1]], np.float32)          # node 2 unrotates over 1 s
    blobs = [positions.tobytes(), indices.tobytes(), joints.tobytes(), weights.tobytes(),
             ibm.tobytes(), times.tobytes(), rots.tobytes()]
    offsets, blob = [], b""
    for b in blobs:
        offsets.append(len(blob))
        blob += b + b"\0" * (-len(b) % 4)
    views = [pygltflib.BufferView(buffer=0, byteOffset=o, byteLength=len(b)) for o, b in zip(offsets, blobs)]
    acc = [
        pygltflib.Accessor(bufferView=0, componentType=5126, count=4, type="VEC3",
                           min=[0, 0, 0], max=[1, 2, 0]),
        pygltflib.Accessor(bufferView=1, componentType=5123, count=6, type="SCALAR"),
        pygltflib.Accessor(bufferView=2, componentType=5121, count=4, type="VEC4"),
        pygltflib.Accessor(bufferView=3, componentType=5126, count=4, type="VEC4"),
        pygltflib.Accessor(bufferView=4, componentType=5126, count=2, type="MAT4"),
        pygltflib.Accessor(bufferView=5, componentType=5126, count=2, type="SCALAR", min=[0], max=[1]),
        pygltflib.Accessor(bufferView=6, componentType=5126, count=2, type="VEC4"),
    ]
    gl = pygltflib.GLTF2(
        scene=0, scenes=[pygltflib.Scene(nodes=[0, 1])],
        nodes=[pygltflib.Node(mesh=0, skin=0),
               pygltflib.Node(name="Hips", children=[2]),
               pygltflib.Node(name="Spine", translation=[0, 1, 0], rotation=rest_q)],
        meshes=[pygltflib.Mesh(primitives=[pygltflib.Primitive(
            attributes=pygltflib.Attributes(POSITION=0, JOINTS_0=2, WEIGHTS_0=3), indices=1)])],
        skins=[pygltflib.Skin(joints=[1, 2], inverseBindMatrices=4)],
        animations=[pygltflib.Animation(
            samplers=[pygltflib.AnimationSampler(input=5, output=6, interpolation="LINEAR")],
            channels=[pygltflib.AnimationChannel(sampler=0, target=pygltflib.AnimationChannelTarget(
                node=2, path="rotation"))])],
        accessors=acc, bufferViews=views, buffers=[pygltflib.Buffer(byteLength=len(blob))])
    gl.set_binary_blob(blob)
    gl.save_binary(str(path))
    return positions


def test_import_hand_built_skinned_glb(tmp_path):
    positions = _hand_built_skinned_glb(tmp_path / "hand.glb")
    asset = load_asset(tmp_path / "hand.glb")
    rig = asset.rig
    assert rig.skeleton.names == ["Hips", "Spine"]
    assert np.allclose(rig.skeleton.rest_positions, [[0, 0, 0], [0, 1, 0]])
    assert np.allclose(rig.mesh.vertices, positions)             # bind pose = rest pose here
    # at t = 1 s the Spine node's world rotation is identity, i.e. −90° about Z from its rest
    T = asset.motion.num_frames
    assert T == 2 and asset.fps == 1.0
    assert np.allclose(asset.motion.rot[0], 0, atol=1e-6)
    assert np.allclose(asset.motion.rot[1, 1], [0, 0, -np.pi / 2], atol=1e-6)
    v = _posed(rig, asset.motion)
    # vertex (1, 2) skinned to Spine rotates −90° about Z around (0, 1): → (1, 0) + (0, 1)... = (1, 0)
    assert np.allclose(v[1, 2], [1, 0, 0], atol=1e-6)
    assert np.allclose(v[1, 0], positions[0], atol=1e-6)


def _glb_with_json(doc: dict, blob: bytes = b"") -> bytes:
    js = json.dumps(doc).encode()
    js += b" " * (-len(js) % 4)
    blob += b"\0" * (-len(blob) % 4)
    body = struct.pack("<I4s", len(js), b"JSON") + js
    if blob:
        body += struct.pack("<I4s", len(blob), b"BIN\0") + blob
    return struct.pack("<4sII", b"glTF", 2, 12 + len(body)) + body


def _triangle_doc(count=3, uri=None, length=36):
    buf = {"byteLength": length}
    if uri:
        buf["uri"] = uri
    return {"asset": {"version": "2.0"}, "buffers": [buf],
            "bufferViews": [{"buffer": 0, "byteLength": length}],
            "accessors": [{"bufferView": 0, "componentType": 5126, "count": count, "type": "VEC3"}],
            "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}],
            "nodes": [{"mesh": 0}], "scenes": [{"nodes": [0]}]}


@pytest.mark.parametrize("make, code", [
    (lambda: _glb_with_json(_triangle_doc(uri="../../etc/passwd")), "unsupported_format"),
    (lambda: json.dumps(_triangle_doc(uri="http://example.invalid/a.bin")).encode(), "unsupported_format"),
    (lambda: _glb_with_json(_triangle_doc(), np.array([[0, 0, 0], [1, 0, 0], [0, np.nan, 0]],
                                                      np.float32).tobytes()), "invalid_mesh"),
    (lambda: _glb_with_json(_triangle_doc(count=3), np.zeros(5, np.float32).tobytes()), "invalid_mesh"),
    (lambda: _glb_with_json(_triangle_doc(count=3_000_000, length=36_000_000), b""), "mesh_too_large"),
    (lambda: build_glb(make_rig("biped"))[0][:5000], "invalid_mesh"),
    (lambda: b"\x89PNG\r\n\x1a\n" + b"\0" * 100, "unsupported_format"),
    (lambda: b"solid ascii stl\nfacet normal 0 0 1\n", "unsupported_format"),
    (lambda: b"ply\nformat ascii 1.0\nelement vertex 900000000\nend_header\n", "mesh_too_large"),
    (lambda: b"v 0 0 0\nv 1 0 0\nv nan 1 0\nf 1 2 3\n", "invalid_mesh"),
    (lambda: b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n", "invalid_mesh"),
])
def test_hostile_files_give_typed_errors(make, code):
    with pytest.raises(InputError) as e:
        load_asset_bytes(make(), InputLimits(max_vertices=100_000, max_faces=200_000))
    assert e.value.code == code, e.value.message


def test_data_uri_gltf_is_accepted():
    blob = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32).tobytes()
    doc = _triangle_doc(uri="data:application/octet-stream;base64," + base64.b64encode(blob).decode())
    asset = load_asset_bytes(json.dumps(doc).encode())
    assert asset.format == "gltf" and np.allclose(asset.mesh.vertices[1], [1, 0, 0])


def test_obj_mtllib_is_never_read(tmp_path):
    secret = tmp_path / "secret.mtl"
    secret.write_text("newmtl leak\nKd 1 0 0\n")
    obj = f"mtllib {secret}\nusemtl leak\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n".encode()
    asset = load_asset_bytes(obj)
    assert asset.mesh.colors is None and len(asset.mesh.faces) == 1


def test_skeleton_with_two_roots_gets_a_common_root(tmp_path):
    rig = make_rig("biped")
    data, _ = build_glb(rig)
    # re-parent: make node 'left_hip' (index 9) a scene root instead of a child of the pelvis
    n_json = struct.unpack_from("<I", data, 12)[0]
    doc = json.loads(data[20:20 + n_json])
    hip = rig.skeleton.names.index("left_hip")
    doc["nodes"][0]["children"].remove(hip)
    doc["nodes"][hip]["translation"] = [float(x) for x in rig.skeleton.rest_positions[hip]]
    doc["scenes"][0]["nodes"].append(hip)
    blob = data[20 + n_json + 8:]
    asset = load_asset_bytes(_glb_with_json(doc, blob))
    s = asset.rig.skeleton
    assert s.names[0] == "root" and s.num_joints == rig.skeleton.num_joints + 1
    assert np.allclose(asset.mesh.vertices, rig.mesh.vertices, atol=1e-5)
