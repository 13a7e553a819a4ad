"""Drawing → rigged character: silhouette, inflation, 2D skeleton lifted to 3D, labels, skinning.

World frame: the drawing is first laid on the X–Y plane facing the viewer (+Z), so image column u
grows with +X (the image's left is the character's right, −X), image row v grows downwards (−Y),
the feet (lowest silhouette pixel) stand on y = 0 and the silhouette is scaled to
``options.rig.character_height`` metres. Joints lie on the inflation's mid-plane z = 0, which is
inside the mesh wherever the silhouette is. A profile drawing (a dog, a fish, a bird seen from the
side) is then turned about +Y so its head points +Z, the project's forward (`facing`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import cv2
import numpy as np

from pipeline.config import AnimateOptions
from pipeline.progress import Progress, null_progress
from pipeline.rigging.assemble import joint_names, labelled_skeleton, skin_rig
from pipeline.rigging.corrections import JointLayout
from pipeline.rigging.facing import face_forward, profile_heading, profile_sides
from pipeline.rigging.grounding import root_at_ground_contact, root_at_hips
from pipeline.rigging.skeleton2d import silhouette_joint_tree
from pipeline.rigging.top_view import is_top_view, lay_flat, stand_on_legs
from pipeline.shape.inflate import inflate
from pipeline.shape.photo import PhotoFrame, prepare_photo
from pipeline.shape.silhouette import check_mask_area, find_silhouette
from pipeline.shape.texture import rim_clean_texture
from pipeline.types import Mesh, Rig, Skeleton


@dataclass(frozen=True)
class PixelFrame:
    """Similarity between working-image pixels (u, v) and world metres (x, y)."""

    scale: float      # metres per working pixel
    u0: float         # column of x = 0
    v_ground: float   # row of y = 0

    def to_world(self, uv: np.ndarray) -> np.ndarray:
        """(N, 2) (u, v) → (N, 2) (x, y)."""
        return np.column_stack([(uv[:, 0] - self.u0) * self.scale, (self.v_ground - uv[:, 1]) * self.scale])

    def to_pixels(self, xy: np.ndarray) -> np.ndarray:
        """(N, 2) (x, y) → (N, 2) (u, v)."""
        return np.column_stack([xy[:, 0] / self.scale + self.u0, self.v_ground - xy[:, 1] / self.scale])


@dataclass
class DrawingRig:
    rig: Rig
    image: np.ndarray          # (H, W, 3) uint8 working-resolution drawing
    mask: np.ndarray           # (H, W) bool working-resolution silhouette
    joint_pixels: np.ndarray   # (J, 2) (u, v) in the working image
    frame: PhotoFrame          # working pixels ↔ the input's displayed pixels (sheet, crop)
    timings: dict[str, float]
    left_out: list[tuple[int, int, int, int]] = field(default_factory=list)  # marks not used (x, y, w, h), working px

    @property
    def input_scale(self) -> float:
        """Working pixels per input pixel (on average, when the sheet was rectified)."""
        return self.frame.scale

    def input_joint_pixels(self) -> np.ndarray:
        """(J, 2) (x, y) of each joint in the input's displayed pixels."""
        return self.frame.working_to_displayed(self.joint_pixels)


def mask_inside_fn(mask: np.ndarray, frame: PixelFrame):
    """Visibility oracle for skinning: is a world point's (x, y) inside the (slightly eroded-free) mask?"""
    h, w = mask.shape

    def inside(points: np.ndarray) -> np.ndarray:
        uv = frame.to_pixels(points[:, :2])
        u = np.clip(np.round(uv[:, 0]).astype(np.int64), 0, w - 1)
        v = np.clip(np.round(uv[:, 1]).astype(np.int64), 0, h - 1)
        return mask[v, u]

    return inside


def pull_inside(positions: np.ndarray, parents: np.ndarray, mask: np.ndarray, margin: float) -> np.ndarray:
    """Move joints closer than ``margin`` pixels to the outline to the nearest point that is deep
    enough (``margin``, or most of a thin limb's own half-width), so limb tips stay inside the
    inflated mesh, whose outline is a coarser polygon than the mask's."""
    dist = cv2.distanceTransform(np.pad(mask, 1).astype(np.uint8), cv2.DIST_L2, 5)[1:-1, 1:-1]
    h, w = mask.shape
    r = int(np.ceil(2 * margin))
    out = positions.copy()
    for j in range(len(out)):
        u, v = int(np.clip(round(out[j, 0]), 0, w - 1)), int(np.clip(round(out[j, 1]), 0, h - 1))
        if dist[v, u] >= margin:
            continue
        v0, v1, u0, u1 = max(0, v - r), min(h, v + r + 1), max(0, u - r), min(w, u + r + 1)
        window = dist[v0:v1, u0:u1]
        goal = min(margin, 0.6 * float(window.max()))
        vv, uu = np.nonzero(window >= goal)
        if len(vv) == 0:
            continue
        k = int(np.argmin((vv + v0 - out[j, 1]) ** 2 + (uu + u0 - out[j, 0]) ** 2))
        out[j] = [uu[k] + u0, vv[k] + v0]
    return out


def _joints_from_silhouette(mask_w: np.ndarray, max_joints: int):
    """The automatic joint tree: (J, 2) working pixels, (J,) parents, (J,) radius (px)."""
    tree = silhouette_joint_tree(mask_w, max_joints=max_joints)
    positions = pull_inside(tree.positions, tree.parents, mask_w, margin=0.01 * max(mask_w.shape))
    return positions, tree.parents, tree.radius


def _joints_as_placed(mask_w: np.ndarray, photo: PhotoFrame, joints: JointLayout):
    """A person's joints, taken where they were put: (J, 2) working pixels, (J,) parents and
    (J,) radius (the silhouette's half-width there, px)."""
    positions = photo.displayed_to_working(joints.pixels)
    inside = cv2.distanceTransform(np.pad(mask_w, 1).astype(np.uint8), cv2.DIST_L2, 5)[1:-1, 1:-1]
    h, w = mask_w.shape
    u = np.clip(np.round(positions[:, 0]).astype(int), 0, w - 1)
    v = np.clip(np.round(positions[:, 1]).astype(int), 0, h - 1)
    return positions, joints.parents.copy(), np.maximum(inside[v, u], 1.0)


def rig_drawing(image: np.ndarray, options: AnimateOptions, mask: np.ndarray | None = None,
                progress: Progress = null_progress, joints: JointLayout | None = None) -> DrawingRig:
    """(H, W, 4) uint8 drawing (+ optional (H, W) bool mask) → `DrawingRig`.

    ``joints`` (a person's correction, `pipeline.rigging.corrections`) replaces the automatic
    skeleton: its positions, parents, labels and sides are kept as given (no re-rooting)."""
    ro = options.rig
    timings: dict[str, float] = {}
    t = time.perf_counter()

    def lap(name: str) -> None:
        nonlocal t
        now = time.perf_counter()
        timings[name] = now - t
        t = now

    # A photo's sheet is found and rectified, the crop applied; a scan is only resized.
    work, photo = prepare_photo(image, ro.working_size, crop=options.crop)
    lap("photo")
    left_out: list[tuple[int, int, int, int]] = []
    if mask is not None:
        mask_w = photo.mask_to_working(mask)
        check_mask_area(mask_w)
    else:
        found = find_silhouette(work)
        mask_w, left_out = found.mask, found.left_out
    lap("silhouette")
    progress(0.2, "silhouette")
    if joints is None:
        joint_px, parents, radius = _joints_from_silhouette(mask_w, ro.max_joints)
    else:
        joint_px, parents, radius = _joints_as_placed(mask_w, photo, joints)
    lap("skeleton")
    progress(0.35, "skeleton")
    inflated = inflate(mask_w, face_budget=ro.face_budget, thickness=ro.thickness)
    lap("inflation")
    progress(0.55, "inflation")

    cols = np.nonzero(mask_w.any(axis=0))[0]
    v_top, v_bottom = inflated.vertices[:, 1].min(), inflated.vertices[:, 1].max()
    scale = ro.character_height / max(v_bottom - v_top, 1.0)
    frame = PixelFrame(scale, 0.5 * (cols[0] + cols[-1]), float(v_bottom))
    xy = frame.to_world(inflated.vertices[:, :2])
    vertices = np.column_stack([xy, inflated.vertices[:, 2] * scale])
    # The rim samples the outline stroke; its texture holds the interior colour there instead.
    mesh = Mesh(vertices, inflated.faces, uv=inflated.uv, texture=rim_clean_texture(work[..., :3], mask_w))
    joints_xy = frame.to_world(joint_px)
    positions = np.column_stack([joints_xy, np.zeros(len(joints_xy))])
    skeleton, morph, conf = labelled_skeleton(positions, parents, radius * scale,
                                              options.morphology, silhouette=mask_w)
    joint_pixels = joint_px
    if joints is not None:  # the person's tree, labels and sides as they are
        skeleton = Skeleton(joint_names(joints.labels, joints.sides), parents, positions,
                            list(joints.labels), list(joints.sides))
        grounded = None
    elif morph == "non-living":  # a tree or a lamp bends about its base
        grounded = root_at_ground_contact(positions, parents)
    elif morph == "biped":  # a person bends about the hips
        grounded = root_at_hips(skeleton.labels, skeleton.parents, positions)
    else:
        grounded = None
    if grounded is not None:
        keep, parents = grounded
        positions, joint_pixels = positions[keep], joint_pixels[keep]
        skeleton, _, _ = labelled_skeleton(positions, parents, radius[keep] * scale, morph,
                                           silhouette=mask_w)
    top_view = is_top_view(skeleton)
    heading = 0 if top_view else profile_heading(skeleton, morph)
    if heading and joints is None:  # a person's sides stand
        sides = profile_sides(skeleton, heading)
        skeleton = Skeleton(joint_names(skeleton.labels, sides), skeleton.parents, skeleton.rest_positions,
                            skeleton.labels, sides)
    lap("labels")
    progress(0.7, "labels")
    # Skinning sees the drawing plane (its visibility test reads the mask); the turn comes after.
    rig = skin_rig(mesh, skeleton, morph, conf, mask_inside_fn(mask_w, frame))
    rig = stand_on_legs(lay_flat(rig)) if top_view else face_forward(rig, heading)
    lap("skinning")
    progress(1.0, "rigged")
    return DrawingRig(rig, work[..., :3].copy(), mask_w, joint_pixels, photo, timings, left_out)
