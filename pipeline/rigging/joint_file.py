"""joints.json: a rig's joints in the drawing's pixel frame, the document people correct.

`sketch2motion rig --joints-json` writes it and so does every drawing job's init stage (artifact
``joints.json``); the same document with moved ``pixel`` positions (and changed labels, sides or
parents) comes back as a correction (`pipeline.rigging.corrections`). Pixels are (x, y) in the
upload's *displayed* frame (after EXIF orientation), origin at the top-left pixel's centre.
"""

from __future__ import annotations

import numpy as np

from pipeline.types import JOINT_LABELS, SIDES, Rig


def joints_document(rig: Rig, joint_pixels: np.ndarray | None = None,
                    image_size: tuple[int, int] | None = None, photo: dict | None = None) -> dict:
    """The joints.json document of ``rig``.

    joint_pixels: (J, 2) (x, y) displayed pixels of each joint (drawings only); image_size:
    (width, height) of the displayed drawing; photo: the sheet and crop found (`PhotoFrame.record`
    plus ``left_out``)."""
    sk = rig.skeleton
    joints = []
    for j in range(sk.num_joints):
        p = int(sk.parents[j])
        entry = {"index": j, "name": sk.names[j], "parent": sk.names[p] if p >= 0 else None,
                 "parent_index": p, "label": sk.labels[j], "side": sk.sides[j],
                 "position": [round(float(x), 6) for x in sk.rest_positions[j]]}
        if joint_pixels is not None:
            entry["pixel"] = [round(float(x), 2) for x in joint_pixels[j]]
        joints.append(entry)
    doc: dict = {"morphology": rig.morphology,
                 "morphology_confidence": round(float(rig.morphology_confidence), 4),
                 "label_choices": list(JOINT_LABELS), "side_choices": list(SIDES), "joints": joints}
    if image_size is not None:
        doc["image"] = {"width": int(image_size[0]), "height": int(image_size[1])}
    if photo is not None:
        doc["photo"] = photo
    return doc


def result_joints_document(result) -> dict:
    """joints.json of a `pipeline.rigging.upload.RigResult` (pixels and image size for drawings)."""
    size = None if result.image is None else (result.image.shape[1], result.image.shape[0])
    photo = None if result.frame is None else {**result.frame.record(),
                                              "left_out": [list(b) for b in result.left_out]}
    return joints_document(result.rig, result.joint_pixels, size, photo)
