"""The one reader of hostile input: format sniffing, prompts, options, images and meshes.

Everything a user sends (the API's uploads, the CLI's files) is read here, under one
`InputLimits`, and every failure is an `InputError` with a stable code:

* **Format** by content, never by name: `sniff_format` looks at the first bytes (magic numbers,
  structure); `require_format` checks it is a format the upload's field accepts.
* **Prompts** (`check_prompt`): Unicode NFC, surrounding whitespace and invisible characters
  (zero-width spaces, joiners, BOMs, fillers) stripped, then empty / too long / control characters.
* **Options** (`read_options`): a JSON object validated by `AnimateOptions`.
* **Images** (`check_image`): the pixel budget from the header, then a full decode
  (`pipeline.shape.image_io` decodes).
* **Meshes** (`load_asset`): element counts checked against the budget *before* arrays are
  decoded, then the parse (glTF/GLB by `pipeline.io.gltf_import`, OBJ and PLY here), non-finite
  coordinates, and degenerate geometry (all vertices at one point or on a line, no area).

* **Motion capture** (`load_motion`): BVH only, read by the strict parser `pipeline.io.bvh` under
  the byte, joint and frame budgets.
"""

from __future__ import annotations

import io
import json
import logging
import math
import struct
import unicodedata
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from pipeline.errors import InputError
from pipeline.io.limits import InputLimits, check_mesh_budget

if TYPE_CHECKING:
    from pipeline.config import AnimateOptions
    from pipeline.io.bvh import BvhClip
    from pipeline.io.gltf_import import LoadedAsset

log = logging.getLogger(__name__)

# What the reader decodes. The service accepts the common web image formats and HEIC/HEIF (an
# iPhone's photos, through pillow-heif) only (`ACCEPTED`); the CLI reads any drawing Pillow can
# (GIF, BMP and TIFF too).
IMAGE_FORMATS = ("png", "jpeg", "webp", "heic", "gif", "bmp", "tiff")
_HEIF_BRANDS = (b"heic", b"heix", b"hevc", b"hevx", b"heim", b"heis", b"mif1", b"msf1")
MESH_FORMATS = ("glb", "gltf", "obj", "ply")
MOTION_FORMATS = ("bvh",)
ACCEPTED = {"sketch": ("png", "jpeg", "webp", "heic"), "mask": ("png", "jpeg", "webp", "heic"),
            "mesh": MESH_FORMATS, "motion": MOTION_FORMATS}
SNIFF_BYTES = 64 * 1024  # how much of a file `sniff_format` wants to see
_MIN_IMAGE_SIDE = 8
_MIN_MESH_SPAN = 1e-6
_OBJ_KEYWORDS = {b"v", b"vt", b"vn", b"vp", b"f", b"l", b"p", b"o", b"g", b"s", b"usemtl",
                 b"mtllib", b"#"}


# ----------------------------------------------------------------------------- formats


def sniff_format(head: bytes) -> str | None:
    """The format of a file from its first bytes (`SNIFF_BYTES` of them, or the whole file).

    One of `IMAGE_FORMATS`, `MESH_FORMATS`, ``"heic"``, ``"bvh"`` or None. A glTF must be a JSON object with an
    ``"asset"`` key in that window; an OBJ must consist of OBJ statements and have a vertex.
    """
    if head.startswith(b"\x89PNG\r\n\x1a\n"):
        return "png"
    if head.startswith(b"\xff\xd8\xff"):
        return "jpeg"
    if len(head) >= 12 and head[:4] == b"RIFF" and head[8:12] == b"WEBP":
        return "webp"
    if head.startswith((b"GIF87a", b"GIF89a")):
        return "gif"
    if head.startswith(b"BM") and len(head) >= 26:
        return "bmp"
    if head.startswith((b"II*\x00", b"MM\x00*")):
        return "tiff"
    if len(head) >= 12 and head[4:8] == b"ftyp" and head[8:12] in _HEIF_BRANDS:
        return "heic"
    if len(head) >= 12 and head[:4] == b"glTF":
        return "glb"
    if head.startswith((b"ply\n", b"ply\r\n")):
        return "ply"
    if b"\0" in head:
        return None
    text = head.lstrip(b"\xef\xbb\xbf \t\r\n")
    if text.startswith(b"{") and b'"asset"' in head:
        return "gltf"
    if text.startswith(b"HIERARCHY"):
        return "bvh"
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
        if not tokens or tokens[0].startswith(b"#"):
            continue
        if tokens[0] not in _OBJ_KEYWORDS:
            return False
        has_vertex |= tokens[0] == b"v"
    return has_vertex


def read_head(path: Path) -> bytes:
    with open(path, "rb") as handle:
        return handle.read(SNIFF_BYTES)


def require_format(head: bytes, field: str) -> str:
    """The sniffed format of an upload for ``field`` (a key of `ACCEPTED`), or
    ``unsupported_format`` naming what it looks like and what is accepted."""
    fmt = sniff_format(head)
    allowed = ACCEPTED[field]
    if fmt not in allowed:
        found = f"looks like {fmt.upper()}" if fmt else "is not a recognised format"
        if fmt == "bvh":
            found += " (send motion capture as `motion`)"
        raise InputError("unsupported_format", f"the {field} file {found}; accepted: "
                         f"{', '.join(allowed)}", field=field)
    return fmt


def upload_kind(path: Path) -> str:
    """``"sketch"`` for a drawing, ``"mesh"`` for a 3D file, by content; ``unsupported_format``
    for anything else."""
    path = Path(path)
    if not path.is_file() or path.stat().st_size == 0:
        raise InputError("unsupported_format", "the upload is missing or empty", field="file")
    fmt = sniff_format(read_head(path))
    if fmt in IMAGE_FORMATS:
        return "sketch"
    if fmt in MESH_FORMATS:
        return "mesh"
    found = f"looks like {fmt.upper()}, which is not supported" if fmt else "is not a recognised format"
    raise InputError("unsupported_format", f"{path.name} {found}; send a drawing "
                     f"({', '.join(IMAGE_FORMATS)}) or a mesh ({', '.join(MESH_FORMATS)})", field="file")


# ----------------------------------------------------------------------------- text fields

# Letters that render as nothing although Unicode files them as letters or symbols.
_BLANK_LETTERS = frozenset("\u115f\u1160\u3164\uffa0\u2800")
# Categories that never show a glyph of their own: format characters (zero-width space, joiners,
# BOM, bidi marks), separators, combining marks with nothing to combine with, unassigned.
_INVISIBLE_CATEGORIES = frozenset({"Cf", "Zs", "Zl", "Zp", "Mn", "Me", "Cn"})
_ALLOWED_CONTROLS = "\t\n\r"


def _invisible(char: str) -> bool:
    return (char in _BLANK_LETTERS or char.isspace()
            or unicodedata.category(char) in _INVISIBLE_CATEGORIES)


def check_prompt(text: str | None, limits: InputLimits | None = None) -> str:
    """The normalised prompt: NFC, without surrounding whitespace or invisible characters.

    Raises ``prompt_empty`` when nothing visible is left (zero-width characters alone count as
    empty), ``prompt_too_long`` above ``limits.max_prompt_chars`` characters (counted after
    normalisation) and ``prompt_invalid`` for control characters other than tab and newline.
    """
    limits = limits or InputLimits()
    prompt = unicodedata.normalize("NFC", str(text or ""))
    start, end = 0, len(prompt)
    while start < end and _invisible(prompt[start]):
        start += 1
    while end > start and _invisible(prompt[end - 1]):
        end -= 1
    prompt = prompt[start:end]
    if not prompt:
        raise InputError("prompt_empty", "the prompt is empty; describe the motion, e.g. "
                         "'a dog running happily'", field="prompt")
    if len(prompt) > limits.max_prompt_chars:
        raise InputError("prompt_too_long", f"the prompt has {len(prompt)} characters; at most "
                         f"{limits.max_prompt_chars} are allowed", field="prompt")
    if any(unicodedata.category(c) in ("Cc", "Cs") and c not in _ALLOWED_CONTROLS for c in prompt):
        raise InputError("prompt_invalid", "the prompt contains control characters", field="prompt")
    return prompt


def read_options(text: str | None) -> tuple[AnimateOptions, dict]:
    """Parse an ``options`` JSON object with `AnimateOptions` → (options, the raw object)."""
    from pipeline.config import AnimateOptions  # noqa: PLC0415 (pipeline.config is optional here)

    if text is None or not text.strip():
        return AnimateOptions(), {}
    try:
        raw = json.loads(text)
    except (ValueError, RecursionError):
        raise InputError("invalid_options", "options must be a JSON object", field="options") from None
    if not isinstance(raw, dict):
        raise InputError("invalid_options", "options must be a JSON object", field="options")
    return AnimateOptions.parse(raw), raw


# ----------------------------------------------------------------------------- images


def check_image(path: Path, limits: InputLimits, field: str = "sketch") -> tuple[int, int]:
    """Check a drawing or mask: an image format, the pixel budget, a full decode. Returns (w, h).

    ``image_too_large`` / ``invalid_image`` / ``unsupported_format`` with ``field`` set.
    """
    from pipeline.shape.image_io import load_image  # noqa: PLC0415 (Pillow, lazily)

    fmt = sniff_format(read_head(path))
    if fmt not in IMAGE_FORMATS:
        raise InputError("unsupported_format", f"the {field} file is not an image", field=field)
    try:
        pixels = load_image(path, limits.max_image_pixels)
    except InputError as exc:
        # The bytes were sniffed as an image: one that does not decode is broken, not foreign.
        code = "invalid_image" if exc.code == "unsupported_format" else exc.code
        raise InputError(code, f"the {field} image: {exc.message}" if code == exc.code else
                         f"the {field} {fmt.upper()} image is truncated or cannot be decoded",
                         field=field) from None
    except (struct.error, EOFError, MemoryError):
        raise InputError("invalid_image", f"the {field} {fmt.upper()} image is truncated or "
                         "cannot be decoded", field=field) from None
    height, width = pixels.shape[:2]
    if width < _MIN_IMAGE_SIDE or height < _MIN_IMAGE_SIDE:
        raise InputError("invalid_image", f"the {field} image is only {width}×{height} pixels",
                         field=field)
    return width, height


# ----------------------------------------------------------------------------- meshes


def load_asset(path: str | Path, limits: InputLimits | None = None) -> LoadedAsset:
    """Read a mesh or rig file (GLB, glTF, OBJ, PLY; format from its bytes) within ``limits``."""
    return load_asset_bytes(Path(path).read_bytes(), limits)


def load_asset_bytes(data: bytes, limits: InputLimits | None = None) -> LoadedAsset:
    from pipeline.io.gltf_import import read_gltf  # noqa: PLC0415 (torch, lazily)

    limits = limits or InputLimits()
    fmt = sniff_format(data[:SNIFF_BYTES])
    if fmt not in MESH_FORMATS:
        raise InputError("unsupported_format", "not a GLB, glTF, OBJ or PLY file", field="mesh")
    if fmt in ("glb", "gltf"):
        asset = read_gltf(data, fmt, limits)
    else:
        asset = _read_obj_or_ply(data, fmt, limits)
    asset.format = fmt
    check_mesh_geometry(asset.mesh.vertices, asset.mesh.faces)
    return asset


def check_mesh_geometry(vertices: np.ndarray, faces: np.ndarray) -> None:
    """``invalid_mesh`` unless the triangles span a surface a skeleton can be fitted into.

    vertices: (V, 3) float; faces: (F, 3) int. Refused: no triangle, an index out of range,
    non-finite coordinates, all used vertices at one point, and zero total area (all vertices on
    one line, or every triangle collapsed).
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces)
    if faces.ndim != 2 or faces.shape[1] != 3 or len(faces) == 0:
        raise _invalid("the mesh has no triangles")
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise _invalid("a triangle refers to a vertex the mesh does not have")
    if not np.isfinite(vertices).all():
        raise _invalid("the mesh has NaN or infinite vertex coordinates")
    corners = vertices[faces]                                          # (F, 3, 3)
    span = float(np.linalg.norm(np.ptp(corners.reshape(-1, 3), axis=0)))
    # Below a micrometre, or below what float32 coordinates this far from the origin resolve,
    # the vertices are one point for every later step (voxels, distances, skinning).
    if span <= _MIN_MESH_SPAN * max(1.0, float(np.abs(corners).max())):
        raise _invalid(f"the mesh's triangles are all at one point ({len(np.unique(faces))} "
                       f"vertices, {span:.3g} across)")
    # Twice the area of each triangle; relative to the extent so units do not matter.
    area = 0.5 * float(np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0],
                                               corners[:, 2] - corners[:, 0]), axis=1).sum())
    if area <= 1e-10 * span * span:
        raise _invalid("the mesh has no area: its vertices are all on one line, or every "
                       "triangle is collapsed")


def _invalid(message: str) -> InputError:
    return InputError("invalid_mesh", message, field="mesh")


def _read_obj_or_ply(data: bytes, fmt: str, limits: InputLimits) -> LoadedAsset:
    """OBJ or PLY → `LoadedAsset` (vertex colours kept; UVs dropped, no texture is ever read)."""
    import trimesh  # noqa: PLC0415

    from pipeline.io.gltf_import import LoadedAsset  # noqa: PLC0415
    from pipeline.types import Mesh  # noqa: PLC0415

    vertices, faces = _scan_obj(data, limits) if fmt == "obj" else _ply_counts(data)
    check_mesh_budget(vertices, faces, limits)
    if vertices == 0:
        raise _invalid(f"the {fmt.upper()} file has no vertices")
    try:
        # A file object and no resolver: trimesh cannot open an OBJ's mtllib or textures, so an
        # upload never makes us read another file.
        loaded = trimesh.load(io.BytesIO(data), file_type=fmt, process=False, force="mesh",
                              resolver=None)
    except Exception as exc:  # noqa: BLE001 (trimesh raises many types on malformed input)
        raise _invalid(f"the {fmt.upper()} file cannot be parsed ({type(exc).__name__})") from None
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise _invalid(f"the {fmt.upper()} file has no triangles")
    check_mesh_budget(len(loaded.vertices), len(loaded.faces), limits)
    verts = np.asarray(loaded.vertices, dtype=np.float64)
    colors = None
    visual = getattr(loaded, "visual", None)
    vertex_colors = getattr(visual, "vertex_colors", None)
    if getattr(visual, "kind", None) == "vertex" and vertex_colors is not None \
            and len(vertex_colors) == len(verts):
        colors = np.asarray(vertex_colors, dtype=np.float32)[:, :3] / 255.0
    return LoadedAsset(Mesh(verts, np.asarray(loaded.faces), colors=colors))


def _scan_obj(data: bytes, limits: InputLimits) -> tuple[int, int]:
    """(vertices, triangles) of an OBJ, checking each vertex's coordinates on the way; stops
    with ``mesh_too_large`` as soon as a count passes the budget."""
    vertices = faces = 0
    for line in data.splitlines():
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
                raise _invalid(f"vertex {vertices} has NaN, infinite or missing coordinates")
        elif tokens[0] == b"f":
            faces += max(len(tokens) - 3, 0)  # an n-gon is n - 2 triangles
        if vertices > limits.max_vertices or faces > limits.max_faces:
            check_mesh_budget(vertices, faces, limits)
    if faces == 0:
        raise _invalid("the OBJ file has no faces")
    return vertices, faces


def _ply_counts(data: bytes) -> tuple[int, int]:
    """(vertices, faces) declared by a PLY header."""
    end = data.find(b"end_header", 0, SNIFF_BYTES)
    if end < 0:
        raise _invalid("the PLY header has no end_header line")
    counts: dict[bytes, int] = {}
    for line in data[:end].splitlines():
        tokens = line.split()
        if len(tokens) == 3 and tokens[0] == b"element":
            try:
                counts[tokens[1]] = int(tokens[2])
            except ValueError:
                raise _invalid("the PLY header has a malformed element line") from None
    return counts.get(b"vertex", 0), counts.get(b"face", 0)


# ----------------------------------------------------------------------------- motion capture

MAX_MOTION_FRAMES_OUT = 240   # `AnimateOptions.frames`' upper bound


def load_motion(path: str | Path, limits: InputLimits | None = None) -> BvhClip:
    """Read a motion capture file (BVH, by content) within ``limits``: ``unsupported_format``,
    ``invalid_motion`` or ``motion_too_large`` otherwise (field ``motion``)."""
    from pipeline.io.bvh import read_bvh  # noqa: PLC0415

    limits = limits or InputLimits()
    path = Path(path)
    size = path.stat().st_size if path.is_file() else 0
    if size == 0:
        raise InputError("invalid_motion", "the motion file is missing or empty", field="motion")
    if size > limits.max_motion_bytes:
        raise InputError("motion_too_large", f"the motion file has {size} bytes; the limit is "
                         f"{limits.max_motion_bytes}", field="motion")
    require_format(read_head(path), "motion")
    return read_bvh(path.read_bytes(), limits)


def motion_frames(duration: float, fps: int) -> int:
    """Frames a job needs to play a clip of ``duration`` seconds at ``fps`` (8 to 240: a longer
    clip is cut after its first 240 frames)."""
    return int(min(MAX_MOTION_FRAMES_OUT, max(8, round(duration * fps) + 1)))


# ----------------------------------------------------------------------------- whole uploads


def check_upload(path: Path, kind: str, limits: InputLimits, mask: Path | None = None,
                 crop: tuple[int, int, int, int] | None = None, motion: Path | None = None) -> None:
    """Every check of a job's input files that needs their contents (blocking: decodes them).

    kind: ``"sketch"`` (``mask`` and ``crop`` optional; the crop in the drawing's displayed
    pixels) or ``"mesh"``; ``motion``, a BVH clip to animate with. Raises `InputError` with the
    field set.
    """
    if kind == "sketch":
        width, height = check_image(Path(path), limits, "sketch")
        if crop is not None:
            from pipeline.shape.photo import check_crop  # noqa: PLC0415

            check_crop(crop, (height, width))
        if mask is not None:  # the pipeline resizes a mask to the drawing
            check_image(Path(mask), limits, "mask")
    elif kind == "mesh":
        load_asset(path, limits)
    else:
        raise InputError("unsupported_format", f"unknown upload kind {kind!r}", field="kind")
    if motion is not None:
        load_motion(motion, limits)
