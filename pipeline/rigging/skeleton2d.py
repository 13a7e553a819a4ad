"""Joint tree of a 2D silhouette (medial axis + radius function)."""

from __future__ import annotations

import cv2
import numpy as np
from skimage.morphology import skeletonize

from pipeline.errors import InputError
from pipeline.rigging.curve_skeleton import (JointTree, build_joint_tree, choose_root, prune_spurs,
                                             skeleton_tree, split_at_thickest)

_SKELETON_LONG_SIDE = 384  # resolution of the medial axis; joints need no more


MIRROR_IOU = 0.8   # a silhouette this close to its mirror image is drawn symmetric


def symmetry_axis(mask: np.ndarray) -> float | None:
    """Column of the vertical mirror axis of a left–right symmetric (H, W) bool mask (through
    its centre of mass), or None when the mask and its mirror image overlap less than
    `MIRROR_IOU` (a profile, a pose with one arm up)."""
    if not mask.any():
        return None
    c = float(np.nonzero(mask)[1].mean())
    w = mask.shape[1]
    src = np.arange(w)
    mirrored = np.zeros_like(mask)
    target = np.round(2 * c - src).astype(int)
    ok = (target >= 0) & (target < w)
    mirrored[:, target[ok]] = mask[:, src[ok]]
    inter, union = np.logical_and(mask, mirrored).sum(), np.logical_or(mask, mirrored).sum()
    return c if union and inter / union >= MIRROR_IOU else None


def silhouette_joint_tree(mask: np.ndarray, max_joints: int = 96) -> JointTree:
    """(H, W) bool silhouette → `JointTree` with positions (J, 2) in (u, v) pixels of ``mask``.

    The mask is downsampled and slightly smoothed first so stroke wobble does not grow spurs.
    """
    h, w = mask.shape
    scale = min(1.0, _SKELETON_LONG_SIDE / max(h, w))
    shrunk = cv2.resize(mask.astype(np.float32), (max(1, round(w * scale)), max(1, round(h * scale))),
                        interpolation=cv2.INTER_AREA)
    small = cv2.GaussianBlur(shrunk, (0, 0), 1.0) > 0.5
    small = np.pad(small, 1)
    if small.sum() < 20:
        raise InputError("no_shape_found", "the silhouette is too small to find a skeleton", field="file")
    dist = cv2.distanceTransform(small.astype(np.uint8), cv2.DIST_L2, 5)
    skel = skeletonize(small)
    coords, radius, nbrs = skeleton_tree(skel, dist)
    rows, cols = np.nonzero(small)
    size = float(max(np.ptp(rows), np.ptp(cols)) + 1)
    # Fingers, crown spikes and stroke wobble shorter than a few % of the character are detail.
    alive, branches = prune_spurs(nbrs, coords, radius, min_length=0.04 * size,
                                  mirror_col=symmetry_axis(small))
    if not branches:  # a blob whose skeleton is one point: a single joint plus a stub
        if len(coords) == 0:
            raise InputError("no_shape_found", "no skeleton found in the silhouette", field="file")
        c = int(np.argmax(radius))
        p = coords[c]
        tree = JointTree(np.array([p, p - [radius[c], 0]]), np.array([-1, 0]),
                         np.array([radius[c]] * 2), np.array([-1, 0]), np.array([False, True]))
    else:
        branches = split_at_thickest(branches, radius)
        root = choose_root(branches, radius, coords)
        tree = build_joint_tree(branches, root, radius, size, max_joints=max_joints)
    # (row, col) of the padded small grid → (u, v) pixels of the input mask.
    rc = (tree.positions - 1.0 + 0.5) / scale - 0.5
    tree.positions = rc[:, ::-1].copy()
    tree.radius = tree.radius / scale
    for b in tree.branches:
        b.points = ((b.points - 1.0 + 0.5) / scale - 0.5)[:, ::-1].copy()
        b.radius = b.radius / scale
    return tree
