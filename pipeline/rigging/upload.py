"""`rig_from_upload`: any supported upload (drawing or mesh, rigged or not) → labelled `Rig`."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pipeline.config import AnimateOptions
from pipeline.io.inputs import load_asset, upload_kind
from pipeline.io.limits import InputLimits
from pipeline.progress import Progress, null_progress, sub_progress
from pipeline.rigging.assemble import joint_names
from pipeline.rigging.corrections import JointLayout
from pipeline.rigging.drawing import rig_drawing
from pipeline.rigging.labels import label_by_geometry, label_skeleton
from pipeline.rigging.mesh_rig import rig_mesh
from pipeline.rigging.morphology import classify_morphology
from pipeline.rigging.overlay import draw_photo_frame, draw_skeleton, mask_tint, render_mesh
from pipeline.shape.image_io import load_image, load_mask
from pipeline.shape.photo import PhotoFrame, keep_inside_crop
from pipeline.types import Rig, Skeleton, joint_radius_from_mesh


@dataclass
class RigResult:
    """What the init stage needs from an upload.

    image: (H, W, 3) uint8 input drawing, upright (None for meshes); mask: (H, W) bool silhouette
    in the same pixels; joint_pixels: (J, 2) float (column, row) of each joint in the input
    drawing; frame: the sheet and crop found (working ↔ displayed pixels); left_out: boxes
    (x, y, w, h) of marks on the sheet that were not taken as part of the character.
    All pixels are the upload's *displayed* pixels (after EXIF orientation).
    """

    rig: Rig
    image: np.ndarray | None = None
    mask: np.ndarray | None = None
    joint_pixels: np.ndarray | None = None
    timings: dict[str, float] = field(default_factory=dict)
    frame: PhotoFrame | None = None
    left_out: list[tuple[int, int, int, int]] = field(default_factory=list)


def rig_from_upload(path: Path, options: AnimateOptions, mask_path: Path | None = None,
                    progress: Progress = null_progress, limits: InputLimits | None = None,
                    joints: JointLayout | None = None) -> RigResult:
    """Rig an uploaded drawing or mesh.

    Drawings: silhouette (or ``mask_path``), inflation, skeleton, labels, bone heat. Meshes without
    a skin: voxel curve skeleton + bone heat. Rigged meshes are returned with labels from joint
    names (geometry where names say nothing) and a classified morphology. The kind of file is
    read from its bytes; it is held to ``limits`` (the defaults when None).
    Raises `InputError` no_shape_found / image_too_large / unsupported_format / mesh_too_large /
    invalid_mesh. ``joints``: a drawing's joints as a person placed them (corrections).
    """
    path, limits = Path(path), limits or InputLimits()
    if upload_kind(path) == "sketch":
        return _rig_image(path, options, mask_path, progress, limits, joints)
    return _rig_mesh_file(path, options, progress, limits)


def _rig_image(path: Path, options: AnimateOptions, mask_path: Path | None, progress: Progress,
               limits: InputLimits, joints: JointLayout | None = None) -> RigResult:
    t = time.perf_counter()
    image = load_image(path, limits.max_image_pixels)
    mask = load_mask(mask_path, image.shape[:2], limits.max_image_pixels) if mask_path else None
    load_s = time.perf_counter() - t
    dr = rig_drawing(image, options, mask, sub_progress(progress, 0.0, 1.0), joints=joints)
    full_mask = mask if mask is not None else dr.frame.mask_to_displayed(dr.mask)
    if mask is not None and dr.frame.crop is not None:  # mask.png says what was used
        full_mask = keep_inside_crop(mask, dr.frame.crop)
    left_out = [_box_to_displayed(dr.frame, box) for box in dr.left_out]
    return RigResult(dr.rig, image[..., :3].copy(), full_mask, dr.input_joint_pixels(),
                     {"load": load_s, **dr.timings}, dr.frame, left_out)


def _box_to_displayed(frame: PhotoFrame, box: tuple[int, int, int, int]) -> tuple[int, int, int, int]:
    """A working-pixel box (x, y, w, h) → the displayed-pixel box around its four corners."""
    x, y, w, h = box
    corners = frame.working_to_displayed(np.array([[x, y], [x + w, y], [x + w, y + h], [x, y + h]], float))
    lo, hi = np.floor(corners.min(axis=0)), np.ceil(corners.max(axis=0))
    return int(lo[0]), int(lo[1]), int(hi[0] - lo[0]), int(hi[1] - lo[1])


def _rig_mesh_file(path: Path, options: AnimateOptions, progress: Progress,
                   limits: InputLimits) -> RigResult:
    t = time.perf_counter()
    asset = load_asset(path, limits)
    mesh, rig = asset.mesh, asset.rig
    load_s = time.perf_counter() - t
    if rig is not None:
        return RigResult(relabel_rig(rig, options), timings={"load": load_s})
    new_rig, timings = rig_mesh(mesh, options, progress)
    return RigResult(new_rig, timings={"load": load_s, **timings})


def relabel_rig(rig: Rig, options: AnimateOptions) -> Rig:
    """An imported rig with labels/sides from names (geometry otherwise) and a morphology."""
    radius = joint_radius_from_mesh(rig.skeleton.rest_positions, rig.mesh.vertices)
    skel = label_skeleton(rig.skeleton, radius)
    morph, conf = classify_morphology(skel, radius, override=options.morphology)
    if morph in ("flying", "aquatic"):
        skel = label_skeleton(rig.skeleton, radius, morph)
    return Rig(rig.mesh, skel, rig.skin_indices, rig.skin_weights, rig.inverse_bind, morph, conf)


def with_morphology(rig: Rig, morphology: str, confidence: float) -> Rig:
    """The rig with another body class; flying and aquatic bodies get their limbs relabelled
    (wings, fins, tails) since those labels decide how the limbs move."""
    skel = rig.skeleton
    if morphology in ("flying", "aquatic"):
        radius = joint_radius_from_mesh(skel.rest_positions, rig.mesh.vertices)
        if skel.names == joint_names(skel.labels, skel.sides):
            # Names we made from the old labels (a drawing's rig) are no evidence of their own:
            # read the limbs again from geometry alone and name them after the new labels.
            labels = label_by_geometry(skel.rest_positions, skel.parents, radius, morphology).labels
            skel = Skeleton(joint_names(labels, skel.sides), skel.parents, skel.rest_positions, labels,
                            skel.sides)
        else:
            skel = label_skeleton(skel, radius, morphology)
    return Rig(rig.mesh, skel, rig.skin_indices, rig.skin_weights, rig.inverse_bind, morphology,
               confidence)


def skeleton_overlay(result: RigResult) -> np.ndarray:
    """(H, W, 3) uint8: the drawing with its silhouette outlined and the skeleton drawn on it.

    For mesh uploads (no drawing) a front render of the mesh with the skeleton is returned.
    """
    rig = result.rig
    if result.image is None or result.joint_pixels is None:
        return render_mesh(rig.mesh, 512, yaw=0.0, skeleton=rig.skeleton)
    base = result.image if result.mask is None else mask_tint(result.image, result.mask)
    if result.frame is not None:
        base = draw_photo_frame(base, result.frame.sheet, result.frame.crop, result.left_out)
    return draw_skeleton(base, result.joint_pixels, rig.skeleton)
