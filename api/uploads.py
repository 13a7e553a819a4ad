"""Job uploads: a streaming multipart reader with a hard size limit, and checks by content.

The request body is never buffered whole: parts are written chunk by chunk into a private
temporary directory, and the request is refused with 413 the moment the running total passes the
limit. A file's type is decided by its first bytes (magic numbers / structure), never by its name or
its declared Content-Type. Cheap structural checks (pixel count before decoding, full decode,
glTF URIs, vertex and face budgets, non-finite coordinates) run here so bad input is refused
before anything is stored; `pipeline.stages.validate_upload` adds the pipeline's own checks.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import struct
import unicodedata
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, BinaryIO

import numpy as np
from python_multipart.exceptions import FormParserError
from python_multipart.multipart import MultipartParser, parse_options_header
from starlette.requests import ClientDisconnect, Request

from api.errors import ApiError
from pipeline.errors import InputError

if TYPE_CHECKING:
    from python_multipart.multipart import MultipartCallbacks

    from pipeline.config import AnimateOptions

FILE_FIELDS = ("sketch", "mesh", "mask")
TEXT_FIELDS = ("prompt", "options")
IMAGE_FORMATS = ("png", "jpeg", "webp")
MESH_FORMATS = ("glb", "gltf", "obj", "ply")
ALLOWED_FORMATS = {"sketch": IMAGE_FORMATS, "mask": IMAGE_FORMATS, "mesh": MESH_FORMATS}
MEDIA_TYPES = {"png": "image/png", "jpeg": "image/jpeg", "webp": "image/webp",
               "glb": "model/gltf-binary", "gltf": "model/gltf+json", "obj": "model/obj",
               "ply": "application/ply"}
SNIFF_BYTES = 64 * 1024
log = logging.getLogger(__name__)
_OBJ_KEYWORDS = {b"v", b"vt", b"vn", b"vp", b"f", b"l", b"p", b"o", b"g", b"s", b"usemtl",
                 b"mtllib", b"#"}


@dataclass
class UploadLimits:
    max_upload_bytes: int = 25 * 1024 * 1024
    max_text_bytes: int = 64 * 1024
    max_prompt_chars: int = 500
    max_image_pixels: int = 40_000_000
    max_vertices: int = 200_000
    max_faces: int = 400_000


@dataclass
class UploadedFile:
    field: str
    filename: str
    path: Path
    size: int = 0
    sha256: str = ""
    head: bytes = b""
    format: str = ""  # sniffed by `require_format`


@dataclass
class JobForm:
    """The parsed multipart body of ``POST /v1/jobs``."""

    files: dict[str, UploadedFile] = field(default_factory=dict)
    texts: dict[str, str] = field(default_factory=dict)
    total_bytes: int = 0


@dataclass
class CheckedUpload:
    """A request that passed every check: what the worker needs to create the job."""

    kind: str  # "sketch" | "mesh"
    upload: UploadedFile
    mask: UploadedFile | None
    prompt: str
    options: AnimateOptions
    options_json: dict

    def fingerprint(self) -> str:
        """Hash of everything that defines the job: same body → same fingerprint."""
        digest = hashlib.sha256()
        for part in (self.kind, self.upload.sha256, self.mask.sha256 if self.mask else "",
                     self.prompt, json.dumps(self.options_json, sort_keys=True)):
            digest.update(part.encode() + b"\0")
        return digest.hexdigest()


# ----------------------------------------------------------------------------------------------
# Streaming multipart reader


class _FormCollector:
    """python-multipart callbacks that write file parts to disk and keep text parts in memory."""

    def __init__(self, tmpdir: Path, limits: UploadLimits):
        self.tmpdir = tmpdir
        self.limits = limits
        self.form = JobForm()
        self._header_name = b""
        self._header_value = b""
        self._disposition = b""
        self._name: str | None = None
        self._file: UploadedFile | None = None
        self._handle: BinaryIO | None = None
        self._hash: hashlib._Hash | None = None
        self._text = bytearray()
        self.error: ApiError | None = None

    # python-multipart swallows nothing: an exception raised in a callback aborts `write`.
    def on_part_begin(self) -> None:
        self._disposition, self._name, self._file, self._text = b"", None, None, bytearray()

    def on_header_field(self, data: bytes, start: int, end: int) -> None:
        self._header_name += data[start:end]

    def on_header_value(self, data: bytes, start: int, end: int) -> None:
        self._header_value += data[start:end]

    def on_header_end(self) -> None:
        if self._header_name.strip().lower() == b"content-disposition":
            self._disposition = self._header_value
        self._header_name, self._header_value = b"", b""

    def on_headers_finished(self) -> None:
        _, params = parse_options_header(self._disposition)
        name = params.get(b"name", b"").decode("utf-8", "replace")
        if name not in FILE_FIELDS and name not in TEXT_FIELDS:
            raise ApiError(422, "invalid_request", f"unknown form field {name!r}; expected one of "
                           f"{', '.join(FILE_FIELDS + TEXT_FIELDS)}", field=name or None)
        if name in self.form.files or name in self.form.texts:
            raise ApiError(422, "invalid_request", f"form field {name!r} given twice", field=name)
        self._name = name
        if name in FILE_FIELDS:
            filename = params.get(b"filename", b"").decode("utf-8", "replace")
            # The user's file name is kept for display only; the path on disk is ours.
            self._file = UploadedFile(name, filename[:200], self.tmpdir / f"{name}.upload")
            self._handle = open(self._file.path, "wb")
            self._hash = hashlib.sha256()

    def on_part_data(self, data: bytes, start: int, end: int) -> None:
        chunk = data[start:end]
        if self._file is None:
            if len(self._text) + len(chunk) > self.limits.max_text_bytes:
                raise ApiError(422, "invalid_request", f"form field {self._name!r} is longer than "
                               f"{self.limits.max_text_bytes} bytes", field=self._name)
            self._text.extend(chunk)
            return
        if len(self._file.head) < SNIFF_BYTES:
            self._file.head += chunk[: SNIFF_BYTES - len(self._file.head)]
        self._file.size += len(chunk)
        assert self._hash is not None and self._handle is not None  # opened with the file part
        self._hash.update(chunk)
        self._handle.write(chunk)

    def on_part_end(self) -> None:
        if self._file is not None:
            assert self._hash is not None and self._handle is not None and self._name is not None
            self._handle.close()
            self._handle = None
            self._file.sha256 = self._hash.hexdigest()
            self.form.files[self._name] = self._file
        elif self._name is not None:
            try:
                self.form.texts[self._name] = self._text.decode("utf-8")
            except UnicodeDecodeError:
                raise ApiError(422, "invalid_request", f"form field {self._name!r} is not UTF-8",
                               field=self._name) from None

    def close(self) -> None:
        if self._handle is not None:
            self._handle.close()

    def callbacks(self) -> MultipartCallbacks:
        return {"on_part_begin": self.on_part_begin, "on_header_field": self.on_header_field,
                "on_header_value": self.on_header_value, "on_header_end": self.on_header_end,
                "on_headers_finished": self.on_headers_finished, "on_part_data": self.on_part_data,
                "on_part_end": self.on_part_end}


def too_large(limit: int) -> ApiError:
    return ApiError(413, "upload_too_large", f"the request body is larger than {limit} bytes")


async def read_job_form(request: Request, tmpdir: Path, limits: UploadLimits) -> JobForm:
    """Stream a ``multipart/form-data`` body into ``tmpdir``; 413 as soon as it passes the limit."""
    content_type = request.headers.get("content-type", "")
    media_type, params = parse_options_header(content_type)
    if media_type != b"multipart/form-data":
        raise ApiError(415, "unsupported_media_type", "the body must be multipart/form-data")
    boundary = params.get(b"boundary")
    if not boundary:
        raise ApiError(400, "malformed_body", "multipart body without a boundary")
    declared = request.headers.get("content-length")
    if declared and declared.isdigit() and int(declared) > limits.max_upload_bytes:
        raise too_large(limits.max_upload_bytes)

    collector = _FormCollector(tmpdir, limits)
    parser = MultipartParser(boundary, collector.callbacks())
    received = 0
    try:
        async for chunk in request.stream():
            received += len(chunk)
            if received > limits.max_upload_bytes:
                raise too_large(limits.max_upload_bytes)
            parser.write(chunk)
        parser.finalize()
    except FormParserError:
        raise ApiError(400, "malformed_body", "the multipart body could not be parsed") from None
    except ClientDisconnect:
        raise ApiError(400, "malformed_body", "the client disconnected during the upload") from None
    finally:
        collector.close()
    collector.form.total_bytes = received
    return collector.form


# ----------------------------------------------------------------------------------------------
# Content sniffing


def sniff_format(head: bytes) -> str | None:
    """The format of a file from its first bytes: png, jpeg, webp, glb, gltf, ply, obj or None."""
    if head.startswith(b"\x89PNG\r\n\x1a\n"):
        return "png"
    if head.startswith(b"\xff\xd8\xff"):
        return "jpeg"
    if len(head) >= 12 and head[:4] == b"RIFF" and head[8:12] == b"WEBP":
        return "webp"
    if len(head) >= 12 and head[:4] == b"glTF":
        return "glb"
    if head.startswith((b"ply\n", b"ply\r\n")):
        return "ply"
    if b"\0" in head:
        return None
    text = head.lstrip(b"\xef\xbb\xbf \t\r\n")
    if text.startswith(b"{") and b'"asset"' in head:
        return "gltf"
    if _looks_like_obj(head):
        return "obj"
    return None


def _looks_like_obj(head: bytes) -> bool:
    lines = head.splitlines()
    if len(head) == SNIFF_BYTES and lines:
        lines = lines[:-1]  # the last line may be cut off by the sniff window
    has_vertex = False
    for line in lines:
        tokens = line.split()
        if not tokens:
            continue
        word = tokens[0]
        if word.startswith(b"#"):
            continue
        if word not in _OBJ_KEYWORDS:
            return False
        has_vertex |= word == b"v"
    return has_vertex


def require_format(upload: UploadedFile) -> str:
    """Sniff ``upload`` and check it is a format its field accepts (415 otherwise)."""
    if upload.size == 0:
        raise ApiError(422, "empty_upload", f"the {upload.field} file is empty", field=upload.field)
    fmt = sniff_format(upload.head)
    allowed = ALLOWED_FORMATS[upload.field]
    if fmt not in allowed:
        found = f"looks like {fmt.upper()}" if fmt else "is not a recognised format"
        raise ApiError(415, "unsupported_media_type",
                       f"the {upload.field} file {found}; accepted: {', '.join(allowed)}",
                       field=upload.field)
    upload.format = fmt
    return fmt


# ----------------------------------------------------------------------------------------------
# Form fields


def check_prompt(text: str | None, limits: UploadLimits) -> str:
    prompt = unicodedata.normalize("NFC", (text or "")).strip()
    if not prompt:
        raise InputError("prompt_empty", "the prompt is empty; describe the motion, e.g. "
                         "'a dog running happily'", field="prompt")
    if len(prompt) > limits.max_prompt_chars:
        raise InputError("prompt_too_long", f"the prompt has {len(prompt)} characters; at most "
                         f"{limits.max_prompt_chars} are allowed", field="prompt")
    if any(unicodedata.category(c) in ("Cc", "Cs") and c not in "\t\n\r" for c in prompt):
        raise InputError("prompt_invalid", "the prompt contains control characters", field="prompt")
    return prompt


def check_options(text: str | None) -> tuple[AnimateOptions, dict]:
    """Parse the ``options`` field with the shared `AnimateOptions` (422 invalid_options)."""
    from pipeline.config import AnimateOptions

    if text is None or not text.strip():
        return AnimateOptions(), {}
    try:
        raw = json.loads(text)
    except (ValueError, RecursionError):
        raise InputError("invalid_options", "options must be a JSON object", field="options") from None
    if not isinstance(raw, dict):
        raise InputError("invalid_options", "options must be a JSON object", field="options")
    return AnimateOptions.parse(raw), raw


def check_form(form: JobForm, limits: UploadLimits) -> CheckedUpload:
    """Cheap checks of the form's shape, in the order a client would fix them."""
    sketch, mesh, mask = (form.files.get(name) for name in FILE_FIELDS)
    if sketch is None and mesh is None:
        raise ApiError(422, "missing_upload", "send a drawing as `sketch` or a mesh as `mesh`",
                       field="sketch")
    if sketch is not None and mesh is not None:
        raise ApiError(422, "invalid_request", "send either `sketch` or `mesh`, not both",
                       field="mesh")
    if mask is not None and mesh is not None:
        raise ApiError(422, "invalid_request", "`mask` goes with a `sketch`, not a mesh",
                       field="mask")
    upload = sketch if sketch is not None else mesh
    assert upload is not None  # one of them, checked above
    prompt = check_prompt(form.texts.get("prompt"), limits)
    options, options_json = check_options(form.texts.get("options"))
    require_format(upload)
    if mask is not None:
        require_format(mask)
    return CheckedUpload("sketch" if sketch is not None else "mesh", upload, mask, prompt,
                         options, options_json)


# ----------------------------------------------------------------------------------------------
# Content checks (blocking; run them in a thread)


def check_contents(checked: CheckedUpload, limits: UploadLimits) -> None:
    """Decode-level checks of the files, then the pipeline's own `validate_upload`.

    The bytes are the client's, so any failure to read them is answered as unreadable input
    (422), never as a server error; an exception that is not an `InputError` is still logged,
    because it points at a parser bug worth fixing.
    """
    try:
        _check_contents(checked, limits)
    except InputError as exc:
        if exc.field in (None, "file"):  # the pipeline does not know the form's field names
            exc.field = checked.kind
        raise
    except Exception as exc:  # noqa: BLE001 (RecursionError, MemoryError, parser bugs: see above)
        log.warning("reading a %s upload failed unexpectedly", checked.kind, exc_info=True)
        code = "invalid_mesh" if checked.kind == "mesh" else "invalid_image"
        raise InputError(code, f"the {checked.kind} file cannot be read "
                         f"({type(exc).__name__})", field=checked.kind) from None


def _check_contents(checked: CheckedUpload, limits: UploadLimits) -> None:
    from pipeline import stages

    if checked.kind == "sketch":
        max_pixels = min(limits.max_image_pixels, checked.options.rig.max_image_pixels)
        check_image(checked.upload.path, checked.upload.format, max_pixels, "sketch")
        if checked.mask is not None:  # the pipeline resizes a mask to the drawing
            check_image(checked.mask.path, checked.mask.format, max_pixels, "mask")
    else:
        check_mesh(checked.upload.path, checked.upload.format, limits)
    stages.validate_upload(checked.upload.path, checked.kind, checked.options)


def check_image(path: Path, fmt: str, max_pixels: int, field_name: str) -> tuple[int, int]:
    """Pixel budget from the header (before any decoding), then a full decode. Returns (w, h)."""
    from PIL import Image

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", Image.DecompressionBombWarning)
            with Image.open(path) as image:
                if (image.format or "").lower() != fmt:
                    raise InputError("invalid_image", f"the {field_name} file is not a valid "
                                     f"{fmt.upper()} image", field=field_name)
                width, height = image.size
                if width * height > max_pixels:
                    raise InputError("image_too_large", f"the {field_name} image has "
                                     f"{width}×{height} pixels; at most {max_pixels} pixels "
                                     "are allowed", field=field_name)
                image.load()
    except InputError:
        raise
    except (Image.DecompressionBombError, Image.DecompressionBombWarning):
        raise InputError("image_too_large", f"the {field_name} image decompresses to too many "
                         "pixels", field=field_name) from None
    except (OSError, SyntaxError, ValueError, EOFError, struct.error, MemoryError):
        raise InputError("invalid_image", f"the {field_name} image is truncated or cannot be "
                         "decoded", field=field_name) from None
    if width < 8 or height < 8:
        raise InputError("invalid_image", f"the {field_name} image is only {width}×{height} "
                         "pixels", field=field_name)
    return width, height


def check_mesh(path: Path, fmt: str, limits: UploadLimits) -> None:
    """Parse enough of the mesh to enforce the budgets and reject non-finite coordinates."""
    if fmt in ("glb", "gltf"):
        doc, binary = _read_gltf(path, fmt)
        _check_gltf(doc, binary, limits)
    elif fmt == "obj":
        _check_obj(path, limits)
    else:
        _check_ply(path, limits)


def _invalid(message: str) -> InputError:
    return InputError("invalid_mesh", message, field="mesh")


def _read_gltf(path: Path, fmt: str) -> tuple[dict, bytes | None]:
    data = path.read_bytes()
    binary = None
    if fmt == "glb":
        if len(data) < 20:
            raise _invalid("the GLB file is truncated")
        magic, version, length = struct.unpack_from("<4sII", data, 0)
        if version != 2:
            raise _invalid(f"GLB version {version} is not supported (glTF 2.0 only)")
        if length != len(data):
            raise _invalid(f"the GLB header says {length} bytes but the file has {len(data)}")
        chunk_len, chunk_type = struct.unpack_from("<II", data, 12)
        if chunk_type != 0x4E4F534A or 20 + chunk_len > len(data):
            raise _invalid("the GLB file has no valid JSON chunk")
        json_bytes = data[20:20 + chunk_len]
        offset = 20 + chunk_len
        if offset + 8 <= len(data):
            bin_len, bin_type = struct.unpack_from("<II", data, offset)
            if bin_type != 0x004E4942 or offset + 8 + bin_len > len(data):
                raise _invalid("the GLB file has a broken BIN chunk")
            binary = data[offset + 8: offset + 8 + bin_len]
    else:
        json_bytes = data
    try:
        doc = json.loads(json_bytes.decode("utf-8-sig"))
    except (UnicodeDecodeError, ValueError, RecursionError):
        raise _invalid("the glTF JSON cannot be parsed") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("asset"), dict):
        raise _invalid("the glTF JSON has no `asset` object")
    if not str(doc["asset"].get("version", "")).startswith("2"):
        raise _invalid("only glTF 2.0 is supported")
    return doc, binary


def _check_uris(doc: dict) -> None:
    for group in ("buffers", "images"):
        for index, item in enumerate(_list(doc, group)):
            uri = item.get("uri") if isinstance(item, dict) else None
            if uri is not None and not (isinstance(uri, str) and uri.startswith("data:")):
                raise InputError("unsupported_format", f"{group}[{index}] points at {str(uri)[:80]!r}; "
                                 "only embedded data is accepted (use GLB or data: URIs)",
                                 field="mesh")


def _list(doc: dict, key: str) -> list:
    value = doc.get(key, [])
    if not isinstance(value, list):
        raise _invalid(f"`{key}` must be an array")
    return value


def _buffer_bytes(doc: dict, index: int, binary: bytes | None) -> bytes:
    import base64
    import binascii

    buffers = _list(doc, "buffers")
    if not (isinstance(index, int) and 0 <= index < len(buffers)) or not isinstance(buffers[index], dict):
        raise _invalid(f"buffer {index!r} does not exist")
    uri = buffers[index].get("uri")
    if uri is None:
        if binary is None:
            raise _invalid("a buffer refers to a BIN chunk that is missing")
        return binary
    try:
        return base64.b64decode(uri.split(",", 1)[1], validate=False)
    except (IndexError, binascii.Error, ValueError):
        raise _invalid(f"buffer {index} has a malformed data: URI") from None


def _check_gltf(doc: dict, binary: bytes | None, limits: UploadLimits) -> None:
    _check_uris(doc)
    accessors = _list(doc, "accessors")
    vertices = faces = 0
    positions: list[int] = []
    for mesh in _list(doc, "meshes"):
        if not isinstance(mesh, dict):
            raise _invalid("a mesh must be an object")
        for prim in _list(mesh, "primitives"):
            attrs = prim.get("attributes") if isinstance(prim, dict) else None
            if not isinstance(attrs, dict):
                raise _invalid("a mesh primitive needs an `attributes` object")
            pos = attrs.get("POSITION")
            if pos is None:
                continue
            count = _as_count(_accessor(accessors, pos).get("count", 0))
            vertices += count
            index_acc = prim.get("indices")
            corners = (_as_count(_accessor(accessors, index_acc).get("count", 0))
                       if index_acc is not None else count)
            faces += corners // 3 if prim.get("mode", 4) == 4 else max(corners - 2, 0)
            positions.append(pos)
    if vertices == 0:
        raise _invalid("the glTF has no mesh with vertex positions")
    _check_budget(vertices, faces, limits)
    for pos in positions:
        values = _read_float_accessor(doc, accessors, pos, binary)
        if not np.isfinite(values).all():
            raise InputError("invalid_mesh", "the mesh has NaN or infinite vertex coordinates",
                             field="mesh")


def _as_count(value) -> int:
    if not isinstance(value, int) or isinstance(value, bool) or value < 0:
        raise _invalid(f"accessor count {value!r} is not a non-negative integer")
    return value


def _accessor(accessors: list, index) -> dict:
    if not isinstance(index, int) or not 0 <= index < len(accessors) or not isinstance(accessors[index], dict):
        raise _invalid(f"accessor {index!r} does not exist")
    return accessors[index]


def _read_float_accessor(doc: dict, accessors: list, index: int, binary: bytes | None) -> np.ndarray:
    """(count, 3) float32 positions of a VEC3 FLOAT accessor (sparse accessors read their base)."""
    acc = _accessor(accessors, index)
    if acc.get("componentType") != 5126 or acc.get("type") != "VEC3":
        raise _invalid(f"POSITION accessor {index} must be VEC3 FLOAT")
    count = acc["count"]
    if "bufferView" not in acc:
        return np.zeros((count, 3), np.float32)
    views = _list(doc, "bufferViews")
    view_index = acc["bufferView"]
    if not isinstance(view_index, int) or not 0 <= view_index < len(views) or not isinstance(views[view_index], dict):
        raise _invalid(f"bufferView {view_index!r} does not exist")
    view = views[view_index]
    data = _buffer_bytes(doc, view.get("buffer"), binary)
    start = _as_count(view.get("byteOffset", 0)) + _as_count(acc.get("byteOffset", 0))
    stride = view.get("byteStride") or 12
    if not isinstance(stride, int) or stride < 12:
        raise _invalid(f"bufferView {view_index} has an invalid byteStride")
    end = start + stride * (count - 1) + 12 if count else start
    view_end = _as_count(view.get("byteOffset", 0)) + _as_count(view.get("byteLength", 0))
    if end > min(len(data), view_end):
        raise _invalid(f"POSITION accessor {index} reads past the end of its buffer")
    raw = np.frombuffer(data, dtype=np.uint8, count=end - start, offset=start) if count else np.zeros(0, np.uint8)
    if not count:
        return np.zeros((0, 3), np.float32)
    rows = np.lib.stride_tricks.as_strided(raw, shape=(count, 12), strides=(stride, 1))
    return rows.copy().view("<f4").reshape(count, 3)


def _check_budget(vertices: int, faces: int, limits: UploadLimits) -> None:
    if vertices > limits.max_vertices or faces > limits.max_faces:
        raise InputError("mesh_too_large", f"the mesh has {vertices} vertices and {faces} faces; "
                         f"the budget is {limits.max_vertices} vertices and {limits.max_faces} faces",
                         field="mesh")


def _check_obj(path: Path, limits: UploadLimits) -> None:
    vertices = faces = 0
    with open(path, "rb") as handle:
        for line in handle:
            tokens = line.split()
            if not tokens:
                continue
            if tokens[0] == b"v":
                vertices += 1
                try:
                    coords = [float(t) for t in tokens[1:4]]
                except ValueError:
                    raise _invalid(f"vertex {vertices} has unreadable coordinates") from None
                if len(coords) < 3 or not all(math.isfinite(c) for c in coords):
                    raise InputError("invalid_mesh", f"vertex {vertices} has NaN, infinite or "
                                     "missing coordinates", field="mesh")
            elif tokens[0] == b"f":
                faces += max(len(tokens) - 3, 0)
            if vertices > limits.max_vertices or faces > limits.max_faces:
                _check_budget(vertices, faces, limits)
    if vertices == 0 or faces == 0:
        raise _invalid("the OBJ file has no vertices or no faces")


def _check_ply(path: Path, limits: UploadLimits) -> None:
    header, counts = _ply_header(path)
    _check_budget(counts.get("vertex", 0), counts.get("face", 0), limits)
    if counts.get("vertex", 0) == 0:
        raise _invalid("the PLY file has no vertices")
    import trimesh

    try:
        mesh = trimesh.load(path, file_type="ply", force="mesh", process=False)
        vertices = np.asarray(getattr(mesh, "vertices", ()), dtype=np.float64)  # none: a bare scene
    except Exception:  # trimesh raises many types for corrupt files; all mean "unreadable"
        raise _invalid("the PLY file cannot be parsed") from None
    if len(vertices) == 0:
        raise _invalid("the PLY file has no vertices")
    if not np.isfinite(vertices).all():
        raise InputError("invalid_mesh", "the mesh has NaN or infinite vertex coordinates",
                         field="mesh")


def _ply_header(path: Path) -> tuple[list[bytes], dict[str, int]]:
    with open(path, "rb") as handle:
        head = handle.read(SNIFF_BYTES)
    end = head.find(b"end_header")
    if end < 0:
        raise _invalid("the PLY header has no end_header line")
    lines = head[:end].splitlines()
    counts: dict[str, int] = {}
    for line in lines:
        tokens = line.split()
        if len(tokens) == 3 and tokens[0] == b"element":
            try:
                counts[tokens[1].decode("ascii", "replace")] = int(tokens[2])
            except ValueError:
                raise _invalid("the PLY header has a malformed element line") from None
    return lines, counts
