"""Corrections of a drawing's rig by a person: a corrected silhouette and/or corrected joints.

The joints come back as the job's joints.json (`pipeline.rigging.joint_file`) with moved
``pixel`` positions and, optionally, changed ``label``, ``side`` or ``parent_index``. Pixels and
masks are in the frame the job's review files show: the whole upload's displayed pixels (upright,
at its own size), the frame of input.png, mask.png and overlay.png. A crop does not move that
frame (it is not cut out of input.png); a joint must lie inside it. They are
read against the source job's own joints.json — the same joints (count and indices), a tree
rooted at joint 0 with every parent listed before its child, known labels and sides, every
joint on the silhouette — and every refusal is an `InputError` naming the joint
(``invalid_joints``; a mask of another size is ``invalid_mask``).

The rig then takes the joints as they are (`pipeline.rigging.drawing.rig_drawing` with a
`JointLayout`): the skeleton is built from them, the mesh inflated from the silhouette and
skinned to that skeleton.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from PIL import Image, UnidentifiedImageError

from pipeline.config import AnimateOptions
from pipeline.errors import InputError
from pipeline.io.limits import InputLimits
from pipeline.shape.image_io import displayed_size, load_mask
from pipeline.shape.photo import check_crop, keep_inside_crop
from pipeline.shape.silhouette import check_mask_area
from pipeline.types import JOINT_LABELS, SIDES

# A joint this close (displayed pixels) to the silhouette counts as on it: a dot placed on the
# outline by hand, or a position rounded to 0.01 px, is not refused.
INSIDE_TOLERANCE_PX = 2.0


@dataclass(frozen=True)
class JointLayout:
    """Joints placed by a person, in the drawing's displayed pixels.

    pixels: (J, 2) float (x, y); parents: (J,) int, -1 for the root (joint 0), parents[j] < j;
    labels, sides: J strings each (`pipeline.types.JOINT_LABELS`, `SIDES`)."""

    pixels: np.ndarray
    parents: np.ndarray
    labels: list[str]
    sides: list[str]


def _refuse(message: str) -> InputError:
    return InputError("invalid_joints", message, field="joints")


def _who(j: int, names: list[str]) -> str:
    return f'joint {j} "{names[j]}"'


def read_joint_layout(doc: object, source: dict) -> JointLayout:
    """A corrected joints.json document → `JointLayout`, checked against the source job's
    joints.json ``source`` (the rig being corrected). Raises ``invalid_joints``."""
    if not isinstance(doc, dict) or not isinstance(doc.get("joints"), list):
        raise _refuse("the joints file must be a JSON object with a `joints` list (the job's "
                      "joints.json, edited)")
    names = [str(j.get("name", j.get("index"))) for j in source["joints"]]
    count, given = len(names), doc["joints"]
    if len(given) != count:
        raise _refuse(f"{len(given)} joints given; this rig has {count} (send all of them, "
                      "with the indices of its joints.json)")
    entries: dict[int, dict] = {}
    for position, entry in enumerate(given):
        index = entry.get("index") if isinstance(entry, dict) else None
        if not isinstance(index, int) or isinstance(index, bool) or not 0 <= index < count:
            raise _refuse(f"joints[{position}]: `index` must be one of this rig's joint indices "
                          f"0–{count - 1}")
        if index in entries:
            raise _refuse(f"{_who(index, names)} is given twice")
        entries[index] = entry
    layout = [_read_joint(j, entries[j], source["joints"][j], names) for j in range(count)]
    pixels = np.array([p for p, _, _, _ in layout], float)
    parents = np.array([parent for _, parent, _, _ in layout], int)
    _check_tree(parents, names)
    return JointLayout(pixels, parents, [lab for _, _, lab, _ in layout], [s for _, _, _, s in layout])


def _read_joint(j: int, entry: dict, original: dict, names: list[str]):
    """One joint's (pixel, parent index, label, side); left-out keys keep the original's."""
    pixel = entry.get("pixel")
    if not (isinstance(pixel, list) and len(pixel) == 2 and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in pixel)):
        raise _refuse(f"{_who(j, names)}: `pixel` must be [x, y], two finite numbers")
    label = entry.get("label", original.get("label"))
    if label not in JOINT_LABELS:
        raise _refuse(f"{_who(j, names)}: unknown label {label!r}; one of {', '.join(JOINT_LABELS)}")
    if (label == "root") != (j == 0):
        raise _refuse(f"{_who(j, names)}: " + ("the root joint's label is 'root'" if j == 0 else
                                                "only joint 0 is the root; label it otherwise"))
    side = entry.get("side", original.get("side", "center"))
    if side not in SIDES:
        raise _refuse(f"{_who(j, names)}: unknown side {side!r}; one of {', '.join(SIDES)}")
    parent = entry.get("parent_index", original.get("parent_index"))
    if not isinstance(parent, int) or isinstance(parent, bool):
        raise _refuse(f"{_who(j, names)}: `parent_index` must be an integer (-1 for the root)")
    return [float(pixel[0]), float(pixel[1])], parent, label, side


def _check_tree(parents: np.ndarray, names: list[str]) -> None:
    """One tree rooted at joint 0, every parent listed before its child; cycles named."""
    count = len(parents)
    for j, p in enumerate(parents):
        if p < -1 or p >= count:
            raise _refuse(f"{_who(j, names)}: parent_index {p} is not a joint of this rig")
        if (p == -1) != (j == 0):
            raise _refuse(f"{_who(j, names)}: only joint 0 is the root (parent_index -1)"
                          if p == -1 else f"{_who(0, names)} is the root: its parent_index must be -1")
    for j in range(count):
        chain, k = [j], int(parents[j])
        while k != -1:
            if k in chain:
                loop = chain[chain.index(k):] + [k]
                raise _refuse(f"{_who(j, names)}: its parents form a cycle ("
                              + " → ".join(f'{i} "{names[i]}"' for i in loop) + ")")
            chain.append(k)
            k = int(parents[k])
    for j in range(1, count):
        if parents[j] > j:
            raise _refuse(f"{_who(j, names)}: its parent {_who(int(parents[j]), names)} must come "
                          "before it (parent_index < index)")


def check_on_silhouette(layout: JointLayout, mask: np.ndarray, names: list[str],
                        crop: tuple[int, int, int, int] | None = None) -> None:
    """Every joint inside the (H, W) bool displayed ``mask`` (within `INSIDE_TOLERANCE_PX`) and
    inside the ``crop`` (x, y, w, h) when there is one. Raises ``invalid_joints``."""
    h, w = mask.shape
    # Distance of every pixel to the nearest silhouette pixel (0 inside).
    outside = cv2.distanceTransform((~mask).astype(np.uint8), cv2.DIST_L2, 5)
    for j, (x, y) in enumerate(layout.pixels):
        where = f"{_who(j, names)}: pixel ({x:.1f}, {y:.1f})"
        u, v = int(round(x)), int(round(y))
        if not (0 <= u < w and 0 <= v < h):
            raise _refuse(f"{where} is outside the {w}×{h} drawing")
        # The crop first: outside it the silhouette is empty, and the crop is the real reason.
        if crop is not None:
            cx, cy, cw, ch = crop
            if not (cx <= x < cx + cw and cy <= y < cy + ch):
                raise _refuse(f"{where} is outside the crop {list(crop)} (x, y, width, height)")
        if outside[v, u] > INSIDE_TOLERANCE_PX:
            raise _refuse(f"{where} is outside the silhouette ({outside[v, u]:.0f} px from it)")


def read_corrected_mask(path: Path, image_size: tuple[int, int], limits: InputLimits,
                        crop: tuple[int, int, int, int] | None = None) -> np.ndarray:
    """(H, W) bool silhouette from a corrected mask that must be the drawing's displayed
    ``image_size`` (W, H) exactly (a mask of another size would move every joint); only its
    part inside the (checked) ``crop`` counts, as in the rig."""
    try:
        with Image.open(path) as img:
            size = displayed_size(img)
    except (UnidentifiedImageError, OSError, ValueError) as exc:
        raise InputError("unsupported_format", f"the mask is not a readable image "
                         f"({type(exc).__name__})", field="mask") from None
    if tuple(size) != tuple(image_size):
        raise InputError("invalid_mask", f"the mask is {size[0]}×{size[1]} pixels; the drawing "
                         f"is {image_size[0]}×{image_size[1]} (send a mask of the same size, "
                         "e.g. the job's mask.png, edited)", field="mask")
    mask = load_mask(path, (image_size[1], image_size[0]), limits.max_image_pixels)
    if crop is not None:
        mask = keep_inside_crop(mask, crop)
    try:
        check_mask_area(mask)
    except InputError as exc:
        exc.field = "mask"
        raise
    return mask


def source_joints(source_dir: Path) -> dict:
    """The source job's joints.json (`InputError` when it has none: not a drawing's rig)."""
    path = Path(source_dir) / "joints.json"
    if not path.exists():
        raise InputError("invalid_joints", "this job has no joints.json to correct (its rig was "
                         "not made from a drawing)", field="joints")
    return json.loads(path.read_text())


def parse_joints_file(path: Path) -> object:
    try:
        return json.loads(Path(path).read_bytes())
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise _refuse(f"the joints file is not JSON ({exc})") from None


def check_correction_files(source_dir: Path, *, mask: Path | None, joints: Path | None,
                           options: AnimateOptions, limits: InputLimits) -> JointLayout | None:
    """Everything a correction of the job in ``source_dir`` is checked for, before it is
    stored: the crop against the drawing, the mask's size and shape, the joints against the rig
    and the silhouette (the corrected one, else the one the source used). Returns the joints,
    if any."""
    source = source_joints(source_dir)
    image = source.get("image") or {}
    size = (int(image.get("width", 0)), int(image.get("height", 0)))
    crop = None if options.crop is None else check_crop(options.crop, (size[1], size[0]))
    silhouette = read_corrected_mask(mask, size, limits, crop) if mask is not None else None
    if joints is None:
        return None
    layout = read_joint_layout(parse_joints_file(joints), source)
    if silhouette is None:
        silhouette = load_mask(Path(source_dir) / "mask.png", (size[1], size[0]), limits.max_image_pixels)
    names = [str(j.get("name")) for j in source["joints"]]
    check_on_silhouette(layout, silhouette, names, crop)
    return layout
