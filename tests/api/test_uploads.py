"""Content sniffing and the decode-level checks of uploads, on hand-made files."""

from __future__ import annotations

import base64
import io
import json
import struct

import pytest
from PIL import Image

from api.uploads import (UploadLimits, check_image, check_mesh, check_prompt, sniff_format)
from pipeline.errors import InputError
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
           "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}]}
    return doc, data


@pytest.mark.parametrize(("head", "expected"), [
    (drawing_png(), "png"),
    (drawing_png(fmt="JPEG"), "jpeg"),
    (drawing_png(fmt="WEBP"), "webp"),
    (_glb({"asset": {"version": "2.0"}}), "glb"),
    (b'\xef\xbb\xbf {"asset": {"version": "2.0"}}', "gltf"),
    (b"ply\nformat ascii 1.0\nelement vertex 3\n", "ply"),
    (b"# cube\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "obj"),
    (b"GIF89a\x01\x00\x01\x00", None),
    (b"hello, I am a PNG, honestly\n", None),
    (b"%PDF-1.7\n", None),
    (b"{\"not\": \"gltf\"}", None),
    (b"", None),
])
def test_sniff_format_reads_content_not_names(head, expected):
    assert sniff_format(head) == expected


def test_obj_sniffing_rejects_text_with_foreign_lines():
    assert sniff_format(b"v 0 0 0\nrm -rf /\n") is None
    assert sniff_format(b"# only a comment\n") is None  # no vertex at all


def test_check_image_accepts_a_drawing_and_returns_its_size(tmp_path):
    path = tmp_path / "a.png"
    path.write_bytes(drawing_png(size=120))
    assert check_image(path, "png", 40_000_000, "sketch") == (120, 120)


def test_pixel_budget_is_checked_from_the_header_before_decoding(tmp_path):
    # 20000×20000 1-bit PNG: ~50 kB on disk, 400 megapixels once decoded (a decompression bomb).
    path = tmp_path / "bomb.png"
    Image.new("1", (20000, 20000)).save(path, optimize=True)
    assert path.stat().st_size < 200_000
    with pytest.raises(InputError) as err:
        check_image(path, "png", 40_000_000, "sketch")
    assert (err.value.code, err.value.field) == ("image_too_large", "sketch")
    # Below Pillow's own bomb threshold, our budget (from the header) is what refuses it.
    path = tmp_path / "big.png"
    Image.new("1", (7000, 7000)).save(path)
    with pytest.raises(InputError) as err:
        check_image(path, "png", 40_000_000, "sketch")
    assert err.value.code == "image_too_large" and "7000×7000" in err.value.message


def test_truncated_and_mislabelled_images_are_invalid(tmp_path):
    data = drawing_png(size=256)
    cut = tmp_path / "cut.png"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(InputError) as err:
        check_image(cut, "png", 40_000_000, "sketch")
    assert err.value.code == "invalid_image"
    jpeg = tmp_path / "x.png"
    jpeg.write_bytes(drawing_png(fmt="JPEG"))
    with pytest.raises(InputError) as err:
        check_image(jpeg, "png", 40_000_000, "mask")  # sniffed PNG but PIL reads a JPEG
    assert (err.value.code, err.value.field) == ("invalid_image", "mask")


def test_glb_positions_are_read_and_nan_is_rejected(tmp_path):
    limits = UploadLimits()
    good = tmp_path / "good.glb"
    good.write_bytes(_glb(*_triangle_doc([0, 0, 0, 1, 0, 0, 0, 1, 0])))
    check_mesh(good, "glb", limits)
    bad = tmp_path / "nan.glb"
    bad.write_bytes(_glb(*_triangle_doc([0, 0, 0, float("nan"), 0, 0, 0, 1, 0])))
    with pytest.raises(InputError) as err:
        check_mesh(bad, "glb", limits)
    assert (err.value.code, err.value.field) == ("invalid_mesh", "mesh")


def test_gltf_with_external_or_file_uris_is_refused(tmp_path):
    for uri in ("scene.bin", "file:///etc/passwd", "https://example.com/a.bin"):
        doc, _ = _triangle_doc([0, 0, 0, 1, 0, 0, 0, 1, 0], uri=uri)
        path = tmp_path / "ext.gltf"
        path.write_text(json.dumps(doc))
        with pytest.raises(InputError) as err:
            check_mesh(path, "gltf", UploadLimits())
        assert err.value.code == "unsupported_format"
        assert uri[:20] in err.value.message


def test_gltf_with_data_uri_is_read(tmp_path):
    doc, data = _triangle_doc([0, 0, 0, 1, 0, 0, 0, 1, 0])
    doc["buffers"][0]["uri"] = "data:application/octet-stream;base64," + base64.b64encode(data).decode()
    path = tmp_path / "inline.gltf"
    path.write_text(json.dumps(doc))
    check_mesh(path, "gltf", UploadLimits())
    doc["accessors"][0]["count"] = 5  # now reads past the buffer
    path.write_text(json.dumps(doc))
    with pytest.raises(InputError) as err:
        check_mesh(path, "gltf", UploadLimits())
    assert err.value.code == "invalid_mesh"


def test_mesh_budget_counts_vertices_and_faces(tmp_path):
    path = tmp_path / "rig.glb"
    path.write_bytes(rigged_glb(tmp_path))
    check_mesh(path, "glb", UploadLimits())
    with pytest.raises(InputError) as err:
        check_mesh(path, "glb", UploadLimits(max_vertices=50))
    assert err.value.code == "mesh_too_large"
    obj = tmp_path / "m.obj"
    obj.write_text("".join(f"v {i} 0 0\n" for i in range(10)) + "f 1 2 3\nf 4 5 6 7\n")
    check_mesh(obj, "obj", UploadLimits())
    with pytest.raises(InputError) as err:  # a quad is two triangles: 3 faces in all
        check_mesh(obj, "obj", UploadLimits(max_faces=2))
    assert err.value.code == "mesh_too_large" and "3 faces" in err.value.message


def test_obj_and_ply_with_non_finite_coordinates(tmp_path):
    obj = tmp_path / "nan.obj"
    obj.write_text("v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n")
    with pytest.raises(InputError) as err:
        check_mesh(obj, "obj", UploadLimits())
    assert err.value.code == "invalid_mesh" and "vertex 2" in err.value.message
    ply = tmp_path / "inf.ply"
    ply.write_text("ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                   "property float z\nelement face 1\nproperty list uchar int vertex_indices\n"
                   "end_header\n0 0 0\ninf 0 0\n0 1 0\n3 0 1 2\n")
    with pytest.raises(InputError) as err:
        check_mesh(ply, "ply", UploadLimits())
    assert err.value.code == "invalid_mesh"


def test_prompt_rules():
    limits = UploadLimits(max_prompt_chars=20)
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
        check_mesh(path, "glb", UploadLimits())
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
        check_mesh(path, fmt, UploadLimits(max_vertices=10_000, max_faces=10_000))
    except InputError as err:
        assert err.code in ("invalid_mesh", "mesh_too_large", "unsupported_format")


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
    from api.uploads import check_options

    with pytest.raises(InputError) as err:
        check_options("[" * 50_000 + "]" * 50_000)
    assert err.value.code == "invalid_options"
    path = tmp_path / "deep.gltf"
    path.write_text('{"asset": {"version": "2.0"}, "x": ' + "[" * 50_000 + "]" * 50_000 + "}")
    with pytest.raises(InputError) as err:
        check_mesh(path, "gltf", UploadLimits())
    assert err.value.code == "invalid_mesh"


def test_unexpected_parser_failures_become_422_not_500(tmp_path, monkeypatch):
    from api.uploads import CheckedUpload, UploadedFile, check_contents
    from pipeline import stages
    from pipeline.config import AnimateOptions

    def broken(path, kind, options):
        raise IndexError("a bug in a parser")

    monkeypatch.setattr(stages, "validate_upload", broken)
    path = tmp_path / "a.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    upload = UploadedFile("mesh", "a.obj", path, path.stat().st_size, "x", b"", "obj")
    with pytest.raises(InputError) as err:
        check_contents(CheckedUpload("mesh", upload, None, "a cat", AnimateOptions(), {}), UploadLimits())
    assert (err.value.code, err.value.field) == ("invalid_mesh", "mesh")
    assert "IndexError" in err.value.message
