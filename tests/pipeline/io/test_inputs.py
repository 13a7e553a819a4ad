"""The reader of hostile input (`pipeline.io.inputs`): content sniffing, prompts, options and
the decode-level checks of images and meshes, on hand-made files."""

from __future__ import annotations

import base64
import io
import json
import struct

import numpy as np
import pytest
from PIL import Image

from pipeline.errors import InputError
from pipeline.io.inputs import check_image, check_prompt, load_asset, read_options, sniff_format
from pipeline.io.limits import InputLimits
from tests.api.conftest import drawing_png, rigged_glb


def _glb(doc: dict, binary: bytes = b"") -> bytes:
    """A GLB container around ``doc`` (and an optional BIN chunk)."""
    js = json.dumps(doc).encode()
    js += b" " * (-len(js) % 4)
    chunks = struct.pack("<II", len(js), 0x4E4F534A) + js
    if binary:
        binary += b"\0" * (-len(binary) % 4)
        chunks += struct.pack("<II", len(binary), 0x004E4942) + binary
    return struct.pack("<4sII", b"glTF", 2, 12 + len(chunks)) + chunks


def _triangle_doc(positions: list[float], uri: str | None = None) -> tuple[dict, bytes]:
    data = struct.pack(f"<{len(positions)}f", *positions)
    buffer = {"byteLength": len(data)}
    if uri is not None:
        buffer["uri"] = uri
    doc = {"asset": {"version": "2.0"}, "buffers": [buffer],
           "bufferViews": [{"buffer": 0, "byteLength": len(data)}],
           "accessors": [{"bufferView": 0, "componentType": 5126, "type": "VEC3",
                          "count": len(positions) // 3}],
           "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}],
           "nodes": [{"mesh": 0}], "scenes": [{"nodes": [0]}], "scene": 0}
    return doc, data


def check_mesh(path, limits: InputLimits):
    return load_asset(path, limits)


@pytest.mark.parametrize(("head", "expected"), [
    (drawing_png(), "png"),
    (drawing_png(fmt="JPEG"), "jpeg"),
    (drawing_png(fmt="WEBP"), "webp"),
    (_glb({"asset": {"version": "2.0"}}), "glb"),
    (b'\xef\xbb\xbf {"asset": {"version": "2.0"}}', "gltf"),
    (b"ply\nformat ascii 1.0\nelement vertex 3\n", "ply"),
    (b"# cube\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "obj"),
    (b"GIF89a\x01\x00\x01\x00", "gif"),
    (b"HIERARCHY\nROOT Hips\n{\n", "bvh"),
    (b"\x00\x00\x00\x18ftypheic\x00\x00\x00\x00mif1heic", "heic"),
    (b"\x00\x00\x00\x18ftypisom\x00\x00\x02\x00isomiso2", None),  # an MP4
    (b"hello, I am a PNG, honestly\n", None),
    (b"%PDF-1.7\n", None),
    (b"{\"not\": \"gltf\"}", None),
    (b"", None),
])
def test_sniff_format_reads_content_not_names(head, expected):
    assert sniff_format(head) == expected


def test_formats_the_service_does_not_take_are_named_in_the_refusal():
    from pipeline.io.inputs import require_format

    for head, words in [(b"HIERARCHY\nROOT Hips\n", "looks like BVH (send motion capture as `motion`)"),
                        (b"GIF89a\x01\x00\x01\x00", "looks like GIF"),
                        (_glb({"asset": {"version": "2.0"}}), "looks like GLB"),
                        (b"%PDF-1.7\n", "is not a recognised format")]:
        with pytest.raises(InputError) as err:
            require_format(head, "sketch")
        assert (err.value.code, err.value.field) == ("unsupported_format", "sketch")
        assert words in err.value.message and "accepted: png, jpeg, webp" in err.value.message
    assert require_format(drawing_png(), "mask") == "png"
    assert require_format(b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "mesh") == "obj"


def test_obj_sniffing_rejects_text_with_foreign_lines():
    assert sniff_format(b"v 0 0 0\nrm -rf /\n") is None
    assert sniff_format(b"# only a comment\n") is None  # no vertex at all


def test_check_image_accepts_a_drawing_and_returns_its_size(tmp_path):
    path = tmp_path / "a.png"
    path.write_bytes(drawing_png(size=120))
    assert check_image(path, InputLimits(), "sketch") == (120, 120)


def test_pixel_budget_is_checked_from_the_header_before_decoding(tmp_path):
    # 20000×20000 1-bit PNG: ~50 kB on disk, 400 megapixels once decoded (a decompression bomb).
    path = tmp_path / "bomb.png"
    Image.new("1", (20000, 20000)).save(path, optimize=True)
    assert path.stat().st_size < 200_000
    with pytest.raises(InputError) as err:
        check_image(path, InputLimits(), "sketch")
    assert (err.value.code, err.value.field) == ("image_too_large", "sketch")
    # Below Pillow's own bomb threshold, our budget (from the header) is what refuses it.
    path = tmp_path / "big.png"
    Image.new("1", (7000, 7000)).save(path)
    with pytest.raises(InputError) as err:
        check_image(path, InputLimits(), "sketch")
    assert err.value.code == "image_too_large" and "7000×7000" in err.value.message


def test_truncated_and_mislabelled_images_are_invalid(tmp_path):
    data = drawing_png(size=256)
    cut = tmp_path / "cut.png"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(InputError) as err:
        check_image(cut, InputLimits(), "sketch")
    assert err.value.code == "invalid_image"
    chimera = tmp_path / "x.png"  # a PNG signature in front of a JPEG's bytes
    chimera.write_bytes(b"\x89PNG\r\n\x1a\n" + drawing_png(fmt="JPEG"))
    with pytest.raises(InputError) as err:
        check_image(chimera, InputLimits(), "mask")
    assert (err.value.code, err.value.field) == ("invalid_image", "mask")
    text = tmp_path / "t.png"
    text.write_bytes(b"not an image at all\n" * 10)
    with pytest.raises(InputError) as err:
        check_image(text, InputLimits(), "sketch")
    assert err.value.code == "unsupported_format"


def test_tiny_images_are_invalid(tmp_path):
    path = tmp_path / "tiny.png"
    Image.new("RGB", (7, 40), "black").save(path)
    with pytest.raises(InputError) as err:
        check_image(path, InputLimits(), "sketch")
    assert err.value.code == "invalid_image" and "7×40" in err.value.message


def test_glb_positions_are_read_and_nan_is_rejected(tmp_path):
    limits = InputLimits()
    good = tmp_path / "good.glb"
    good.write_bytes(_glb(*_triangle_doc([0, 0, 0, 1, 0, 0, 0, 1, 0])))
    mesh = check_mesh(good, limits).mesh
    np.testing.assert_array_equal(mesh.vertices, [[0, 0, 0], [1, 0, 0], [0, 1, 0]])
    np.testing.assert_array_equal(mesh.faces, [[0, 1, 2]])
    bad = tmp_path / "nan.glb"
    bad.write_bytes(_glb(*_triangle_doc([0, 0, 0, float("nan"), 0, 0, 0, 1, 0])))
    with pytest.raises(InputError) as err:
        check_mesh(bad, limits)
    assert (err.value.code, err.value.field) == ("invalid_mesh", "mesh")


def test_gltf_with_external_or_file_uris_is_refused(tmp_path):
    for uri in ("scene.bin", "file:///etc/passwd", "https://example.com/a.bin"):
        doc, _ = _triangle_doc([0, 0, 0, 1, 0, 0, 0, 1, 0], uri=uri)
        path = tmp_path / "ext.gltf"
        path.write_text(json.dumps(doc))
        with pytest.raises(InputError) as err:
            check_mesh(path, InputLimits())
        assert err.value.code == "unsupported_format"
        assert uri[:20] in err.value.message


def test_gltf_with_data_uri_is_read(tmp_path):
    doc, data = _triangle_doc([0, 0, 0, 1, 0, 0, 0, 1, 0])
    doc["buffers"][0]["uri"] = "data:application/octet-stream;base64," + base64.b64encode(data).decode()
    path = tmp_path / "inline.gltf"
    path.write_text(json.dumps(doc))
    assert len(check_mesh(path, InputLimits()).mesh.vertices) == 3
    doc["accessors"][0]["count"] = 5  # now reads past the buffer
    path.write_text(json.dumps(doc))
    with pytest.raises(InputError) as err:
        check_mesh(path, InputLimits())
    assert err.value.code == "invalid_mesh"


def test_mesh_budget_counts_vertices_and_faces(tmp_path):
    path = tmp_path / "rig.glb"
    path.write_bytes(rigged_glb(tmp_path))
    vertices = len(check_mesh(path, InputLimits()).mesh.vertices)
    assert len(check_mesh(path, InputLimits(max_vertices=vertices)).mesh.vertices) == vertices
    with pytest.raises(InputError) as err:
        check_mesh(path, InputLimits(max_vertices=vertices - 1))
    assert err.value.code == "mesh_too_large" and f"{vertices} vertices" in err.value.message
    obj = tmp_path / "m.obj"
    obj.write_text("".join(f"v {i} {i % 3} {i % 2}\n" for i in range(10)) + "f 1 2 3\nf 4 5 6 7\n")
    assert len(check_mesh(obj, InputLimits(max_faces=3)).mesh.faces) == 3
    with pytest.raises(InputError) as err:  # a quad is two triangles: 3 faces in all
        check_mesh(obj, InputLimits(max_faces=2))
    assert err.value.code == "mesh_too_large" and "3 faces" in err.value.message


def test_obj_and_ply_with_non_finite_coordinates(tmp_path):
    obj = tmp_path / "nan.obj"
    obj.write_text("v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n")
    with pytest.raises(InputError) as err:
        check_mesh(obj, InputLimits())
    assert err.value.code == "invalid_mesh" and "vertex 2" in err.value.message
    ply = tmp_path / "inf.ply"
    ply.write_text("ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                   "property float z\nelement face 1\nproperty list uchar int vertex_indices\n"
                   "end_header\n0 0 0\ninf 0 0\n0 1 0\n3 0 1 2\n")
    with pytest.raises(InputError) as err:
        check_mesh(ply, InputLimits())
    assert err.value.code == "invalid_mesh"


def test_prompt_rules():
    limits = InputLimits(max_prompt_chars=20)
    assert check_prompt("  a cat jumping \n", limits) == "a cat jumping"
    for text, code in [("", "prompt_empty"), ("   ", "prompt_empty"), (None, "prompt_empty"),
                       ("x" * 21, "prompt_too_long"), ("a\x00b", "prompt_invalid")]:
        with pytest.raises(InputError) as err:
            check_prompt(text, limits)
        assert (err.value.code, err.value.field) == (code, "prompt")


def test_truncated_glb_is_invalid(tmp_path):
    data = _glb(*_triangle_doc([0, 0, 0, 1, 0, 0, 0, 1, 0]))
    path = tmp_path / "cut.glb"
    path.write_bytes(data[:-10])
    with pytest.raises(InputError) as err:
        check_mesh(path, InputLimits())
    assert err.value.code == "invalid_mesh"
    assert io.BytesIO(data).read(4) == b"glTF"


# ----------------------------------------------------------------------------------------------
# Hostile files: whatever the bytes, the checks answer with an InputError, never anything else.

from hypothesis import HealthCheck, given, settings as hsettings, strategies as st  # noqa: E402

_GOOD_DOC, _GOOD_BIN = _triangle_doc([0, 0, 0, 1, 0, 0, 0, 1, 0])
_GOOD_DOC["bufferViews"].append({"buffer": 0, "byteLength": 6, "byteOffset": 0})
_GOOD_DOC["accessors"].append({"bufferView": 1, "componentType": 5123, "type": "SCALAR", "count": 3})
_GOOD_DOC["meshes"][0]["primitives"][0]["indices"] = 1
_JSON_VALUES = st.recursive(
    st.none() | st.booleans() | st.integers(-2**70, 2**70) | st.floats() | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=5), inner, max_size=3),
    max_leaves=6)


def _paths(value, prefix=()):
    yield prefix
    if isinstance(value, dict):
        for k, v in value.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(value, list):
        for i, v in enumerate(value):
            yield from _paths(v, prefix + (i,))


def _replace(doc, path, new):
    if not path:
        return new
    doc = json.loads(json.dumps(doc))
    node = doc
    for part in path[:-1]:
        node = node[part]
    node[path[-1]] = new
    return doc


def _expect_only_input_errors(tmp_dir, name: str, data: bytes, fmt: str) -> None:
    path = tmp_dir / name
    path.write_bytes(data)
    try:
        check_mesh(path, InputLimits(max_vertices=10_000, max_faces=10_000))
    except InputError as err:
        assert err.code in ("invalid_mesh", "invalid_rig", "mesh_too_large", "unsupported_format")


@hsettings(max_examples=150, deadline=None, suppress_health_check=list(HealthCheck))
@given(data=st.data())
def test_mutated_gltf_documents_only_raise_input_errors(tmp_path_factory, data):
    paths = list(_paths(_GOOD_DOC))
    path = data.draw(st.sampled_from(paths))
    doc = _replace(_GOOD_DOC, path, data.draw(_JSON_VALUES))
    tmp_dir = tmp_path_factory.mktemp("gltf")
    try:
        glb = _glb(doc, _GOOD_BIN) if isinstance(doc, dict) else _glb({"asset": doc}, _GOOD_BIN)
    except (ValueError, TypeError):  # NaN keys etc. that json.dumps refuses: not a file at all
        return
    _expect_only_input_errors(tmp_dir, "m.glb", glb, "glb")


@hsettings(max_examples=150, deadline=None, suppress_health_check=list(HealthCheck))
@given(cut=st.integers(0, 400), flips=st.lists(st.tuples(st.integers(0, 400), st.integers(0, 255)),
                                                max_size=6))
def test_corrupted_glb_bytes_only_raise_input_errors(tmp_path_factory, cut, flips):
    data = bytearray(_glb(_GOOD_DOC, _GOOD_BIN))
    for position, value in flips:
        if position < len(data):
            data[position] = value
    data = bytes(data[: max(cut, 12)] if cut < len(data) else data)
    _expect_only_input_errors(tmp_path_factory.mktemp("glb"), "m.glb", data, "glb")


@hsettings(max_examples=100, deadline=None, suppress_health_check=list(HealthCheck))
@given(lines=st.lists(st.sampled_from(["v 0 0 0", "v 1 2", "v a b c", "v 1e400 0 0", "f 1 2 3",
                                       "f 9 9 9 9 9", "f", "vn 0 1 0", "# x", "v -0 0 1"]),
                      max_size=30))
def test_odd_obj_files_only_raise_input_errors(tmp_path_factory, lines):
    _expect_only_input_errors(tmp_path_factory.mktemp("obj"), "m.obj",
                              "\n".join(lines).encode(), "obj")


def test_deeply_nested_json_is_invalid_not_a_crash(tmp_path):
    with pytest.raises(InputError) as err:
        read_options("[" * 50_000 + "]" * 50_000)
    assert err.value.code == "invalid_options"
    path = tmp_path / "deep.gltf"
    path.write_text('{"asset": {"version": "2.0"}, "x": ' + "[" * 50_000 + "]" * 50_000 + "}")
    with pytest.raises(InputError) as err:
        check_mesh(path, InputLimits())
    assert err.value.code == "invalid_mesh"


# ----------------------------------------------------------------------------------------------
# Degenerate meshes: refused at the door as invalid_mesh, not later as a crash in the rigging.

def _obj(vertices, faces) -> bytes:
    return ("".join(f"v {x} {y} {z}\n" for x, y, z in vertices)
            + "".join("f " + " ".join(str(i + 1) for i in face) + "\n" for face in faces)).encode()


_QUAD = [(0, 1, 2), (0, 2, 3)]


@pytest.mark.parametrize(("label", "data", "words"), [
    ("all vertices at one point", _obj([(0.3, 0.3, 0.3)] * 4, _QUAD), "one point"),
    ("nearly one point (float32 noise)", _obj([(1000, 1000, 1000), (1000.0000001, 1000, 1000),
                                               (1000, 1000.0000001, 1000), (1000, 1000, 1000)], _QUAD),
     "one point"),
    ("all vertices on a line", _obj([(0, 0, 0), (1, 1, 1), (2, 2, 2), (3, 3, 3)], _QUAD), "no area"),
    ("every triangle collapsed", _obj([(0, 0, 0), (1, 0, 0), (0, 1, 0), (0, 0, 1)],
                                      [(0, 0, 1), (2, 3, 3)]), "no area"),
])
def test_degenerate_obj_meshes_are_invalid(tmp_path, label, data, words):
    path = tmp_path / "m.obj"
    path.write_bytes(data)
    with pytest.raises(InputError) as err:
        load_asset(path)
    assert (err.value.code, err.value.field) == ("invalid_mesh", "mesh")
    assert words in err.value.message


def test_a_flat_sheet_and_a_far_away_mesh_are_not_degenerate(tmp_path):
    path = tmp_path / "sheet.obj"
    path.write_bytes(_obj([(0, 0, 0), (1, 0, 0), (1, 2, 0), (0, 2, 0)], _QUAD))
    assert load_asset(path).mesh.faces.shape == (2, 3)
    path.write_bytes(_obj([(500 + x, 500 + y, 500 + z) for x, y, z in
                           [(0, 0, 0), (0.01, 0, 0), (0.01, 0.02, 0), (0, 0.02, 0.01)]], _QUAD))
    assert load_asset(path).mesh.vertices.min() == pytest.approx(500)


@pytest.mark.parametrize(("accessor", "words"), [
    (0, "bufferView"),  # POSITION: glTF reads an accessor without one as all zeros
    (1, "one point"),   # indices all 0: every corner is vertex 0
])
def test_accessors_without_a_buffer_view_are_invalid(tmp_path, accessor, words):
    doc = json.loads(json.dumps(_GOOD_DOC))
    del doc["accessors"][accessor]["bufferView"]
    path = tmp_path / "zeros.glb"
    path.write_bytes(_glb(doc, _GOOD_BIN))
    with pytest.raises(InputError) as err:
        load_asset(path)
    assert err.value.code == "invalid_mesh" and words in err.value.message


def test_a_ply_whose_vertices_are_one_point_is_invalid(tmp_path):
    ply = tmp_path / "point.ply"
    ply.write_text("ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                   "property float z\nelement face 1\nproperty list uchar int vertex_indices\n"
                   "end_header\n2 2 2\n2 2 2\n2 2 2\n3 0 1 2\n")
    with pytest.raises(InputError) as err:
        load_asset(ply)
    assert err.value.code == "invalid_mesh" and "one point" in err.value.message


# ----------------------------------------------------------------------------------------------
# Prompts: one normalisation for the API, the CLI and the prompt parser.

@pytest.mark.parametrize("text", [
    "\u200b", "\u200b\u200c\u200d", "\ufeff", "\u2060\u2060", "\u3164", "\u115f\u1160",
    "\u00a0\u200b\u3000", "\u034f", "\u180e", "\u2800", " \t\u200b\n ",
])
def test_prompts_of_invisible_characters_only_are_empty(text):
    with pytest.raises(InputError) as err:
        check_prompt(text)
    assert (err.value.code, err.value.field) == ("prompt_empty", "prompt")


def test_prompt_normalisation():
    assert check_prompt("\u200b\ufeff a dog running \u200b\n") == "a dog running"
    assert check_prompt("a cafe\u0301 dancer") == "a caf\u00e9 dancer"  # NFC: one character
    assert check_prompt("a\u200bcat") == "a\u200bcat"  # inside the text it is kept
    limits = InputLimits(max_prompt_chars=5)
    assert check_prompt("\u200b" * 40 + "a cat" + "\u200b" * 40, limits) == "a cat"
    with pytest.raises(InputError) as err:
        check_prompt("cafe\u0301s", InputLimits(max_prompt_chars=4))  # 5 characters after NFC
    assert err.value.code == "prompt_too_long" and "5 characters" in err.value.message


def test_the_prompt_parser_uses_the_same_rules():
    from pipeline.motion.prompt import parse_prompt

    with pytest.raises(InputError) as err:
        parse_prompt("\u200b\u200d", use_model=False)
    assert err.value.code == "prompt_empty"
    assert parse_prompt("\u200ba dog running\u200b", use_model=False).action == "run"


def test_the_texture_pixel_limit_both_ways(tmp_path):
    from pipeline.io.gltf_export import export_glb
    from pipeline.types import Mesh, Rig
    from tools.synthetic import make_rig

    rig = make_rig("biped")
    mesh = rig.mesh
    texture = np.random.default_rng(0).integers(0, 255, (48, 64, 3), dtype=np.uint8)
    uv = np.c_[mesh.vertices[:, 0] - mesh.vertices[:, 0].min(), mesh.vertices[:, 1]] / 2.0
    textured = Rig(Mesh(mesh.vertices, mesh.faces, uv=uv, texture=texture), rig.skeleton,
                   rig.skin_indices, rig.skin_weights, morphology=rig.morphology)
    path = tmp_path / "textured.glb"
    export_glb(textured, path)
    with pytest.raises(InputError) as err:
        load_asset(path, InputLimits(max_texture_pixels=48 * 64 - 1))
    assert (err.value.code, err.value.field) == ("image_too_large", "mesh")
    assert "64×48" in err.value.message
    back = load_asset(path, InputLimits(max_texture_pixels=48 * 64)).mesh.texture
    np.testing.assert_array_equal(back[..., :3], texture)  # PNG inside the GLB: lossless


@pytest.mark.parametrize("count", [10**6, 10**9, 2**62])
def test_an_accessor_of_zeros_cannot_claim_unbounded_memory(tmp_path, count):
    """An accessor without a bufferView is `count` zeros: declared, not sent. A colour accessor of
    a billion of them is refused before anything is allocated."""
    doc = json.loads(json.dumps(_GOOD_DOC))
    doc["accessors"].append({"componentType": 5126, "type": "VEC4", "count": count})
    doc["meshes"][0]["primitives"][0]["attributes"]["COLOR_0"] = len(doc["accessors"]) - 1
    path = tmp_path / "claims.glb"
    path.write_bytes(_glb(doc, _GOOD_BIN))
    with pytest.raises(InputError) as err:
        load_asset(path, InputLimits(max_vertices=1000, max_faces=1000))
    assert (err.value.code, err.value.field) == ("mesh_too_large", "mesh")
    assert "accessor 2" in err.value.message


def _rig_document(tmp_path) -> tuple[dict, bytes]:
    """The JSON and BIN chunks of a rigged biped GLB from our exporter."""
    from pipeline.io.gltf_export import export_glb
    from tools.synthetic import make_rig

    path = tmp_path / "rig.glb"
    export_glb(make_rig("biped"), path)
    data = path.read_bytes()
    length = struct.unpack_from("<I", data, 12)[0]
    return json.loads(data[20:20 + length]), data[20 + length + 8:]


@pytest.mark.parametrize(("keys", "refused"), [(1000, False), (10**6, True)])
def test_an_animation_is_held_to_keyframes_times_nodes(tmp_path, keys, refused):
    """Every node is sampled at every keyframe, so a long animation of zeros (declared, not
    sent) in a scene of many nodes used to claim gigabytes."""
    doc, binary = _rig_document(tmp_path)
    first = len(doc["accessors"])
    doc["accessors"] += [{"componentType": 5126, "type": "SCALAR", "count": keys},
                         {"componentType": 5126, "type": "VEC4", "count": keys}]
    doc["animations"] = [{"samplers": [{"input": first, "output": first + 1}],
                          "channels": [{"sampler": 0, "target": {"node": 1, "path": "rotation"}}]}]
    path = tmp_path / "anim.glb"
    path.write_bytes(_glb(doc, binary))
    limits = InputLimits(max_animation_keys=100 * 1000)
    if not refused:
        assert load_asset(path, limits).motion.num_frames == keys
        return
    with pytest.raises(InputError) as err:
        load_asset(path, limits)
    assert err.value.code == "mesh_too_large"
    assert f"{keys} keyframes for {len(doc['nodes'])} nodes" in err.value.message


def test_a_scene_is_held_to_the_node_limit(tmp_path):
    doc, binary = _rig_document(tmp_path)
    doc["nodes"] += [{} for _ in range(50)]
    path = tmp_path / "many.glb"
    path.write_bytes(_glb(doc, binary))
    total = len(doc["nodes"])
    assert load_asset(path, InputLimits(max_nodes=total)).rig is not None
    with pytest.raises(InputError) as err:
        load_asset(path, InputLimits(max_nodes=total - 1))
    assert err.value.code == "mesh_too_large" and f"{total} nodes" in err.value.message
