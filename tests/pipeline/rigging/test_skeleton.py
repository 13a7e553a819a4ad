"""Skeletons from silhouettes: accuracy on annotated drawings, limb ends on sketches, pruning."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import trimesh

from pipeline.rigging.skeleton2d import silhouette_joint_tree
from tests.pipeline.rigging.conftest import REAL, joint_errors


@pytest.mark.parametrize("name", REAL)
def test_joints_match_the_hand_annotation(real_rigs, name):
    errors = joint_errors(name, real_rigs[name][1])
    mean = np.mean([e[0] for e in errors.values()])
    assert mean <= 0.06, errors
    for joint, (_, to_end) in errors.items():
        if any(k in joint for k in ("hand", "foot", "head")):
            assert to_end <= 0.10, (joint, to_end)


def test_every_limb_of_a_sketch_has_an_end_joint(sketch_rigs):
    for name, (sk, dr) in sketch_rigs.items():
        sk_ = dr.rig.skeleton
        has_child = np.zeros(sk_.num_joints, bool)
        has_child[sk_.parents[1:]] = True
        ends = dr.joint_pixels[~has_child]
        size = max(np.ptp(np.argwhere(sk.mask), axis=0))
        for kind, tips in sk.ends.items():
            for tip in tips:
                d = np.linalg.norm(ends - np.asarray(tip), axis=1).min()
                assert d < 0.09 * size, (name, kind, tip, d / size)


def test_joints_lie_inside_the_silhouette_and_the_mesh(sketch_rigs, real_rigs):
    rigs = [dr for _, dr in sketch_rigs.values()] + [dr for _, dr in real_rigs.values()]
    for dr in rigs:
        u, v = np.round(dr.joint_pixels).astype(int).T
        assert dr.mask[v, u].mean() >= 0.97
        mesh = trimesh.Trimesh(dr.rig.mesh.vertices, dr.rig.mesh.faces, process=False)
        assert mesh.contains(dr.rig.skeleton.rest_positions.astype(np.float64)).mean() >= 0.97


def test_corner_spurs_of_a_rectangle_are_pruned():
    m = np.zeros((300, 700), np.uint8)
    m[100:200, 50:650] = 1
    m[95:100, 300:312] = 1                    # a bump of stroke wobble
    tree = silhouette_joint_tree(m.astype(bool))
    has_child = np.zeros(len(tree.parents), bool)
    has_child[tree.parents[1:]] = True
    assert (~has_child).sum() == 2            # one straight bone chain: two ends
    ends = tree.positions[~has_child]
    assert np.all(np.abs(ends[:, 1] - 149.5) < 6)
    assert sorted(ends[:, 0].round(-1).tolist())[0] < 130 and sorted(ends[:, 0])[-1] > 570


def test_a_cross_is_rooted_at_its_centre_with_four_limbs():
    m = np.zeros((600, 600), np.uint8)
    cv2.line(m, (300, 40), (300, 560), 1, 60)
    cv2.line(m, (40, 300), (560, 300), 1, 60)
    tree = silhouette_joint_tree(m.astype(bool))
    assert np.linalg.norm(tree.positions[0] - [300, 300]) < 12
    assert (np.bincount(tree.parents[1:], minlength=len(tree.parents))[0]) == 4
    # Limbs are subdivided by length: each arm (≈ 0.45 of the size) has at least two bones.
    assert len(tree.parents) >= 1 + 4 * 2


def test_max_joints_option_limits_the_skeleton():
    from pipeline.config import AnimateOptions
    from pipeline.rigging.drawing import rig_drawing
    from tests.pipeline.rigging import sketches

    dr = rig_drawing(sketches.six_armed().image, AnimateOptions.parse({"rig": {"max_joints": 12,
                                                                              "face_budget": 1500}}))
    sk = dr.rig.skeleton
    assert sk.num_joints == 12
    assert all(0 <= sk.parents[j] < j for j in range(1, 12))
    # The joints kept are the ones nearest the tree's root, so the body is still covered by the
    # skin (the rig itself may be re-rooted at the hips afterwards).
    tree = silhouette_joint_tree(dr.mask, max_joints=12)
    depth = np.zeros(12, np.int64)
    for j in range(1, 12):
        depth[j] = depth[tree.parents[j]] + 1
    assert len(tree.parents) == 12 and depth.max() <= 3
    np.testing.assert_allclose(dr.rig.skin_weights.sum(1), 1.0, atol=1e-5)
    assert sk.labels.count("head") == 1


def _straight_path(radius: np.ndarray, length: float) -> np.ndarray:
    return np.stack([np.linspace(0.0, length, len(radius)), np.zeros(len(radius))], axis=1)


def test_a_limb_leaving_a_round_body_gets_its_base_where_it_leaves_the_body():
    from pipeline.rigging.curve_skeleton import _exit_fraction, _limb_base_fraction

    # Thickness 40 at the junction, falling linearly to the arm's 10 at 60 % of the branch, then
    # even: the ball of radius 40 is left at 36 % (0.9 × 40 of 100), still at thickness 22.
    t = np.linspace(0.0, 1.0, 101)
    body_arm = np.where(t < 0.6, 40.0 - 50.0 * t, 10.0)
    pts = _straight_path(body_arm, 100.0)
    assert _exit_fraction(pts, 40.0) == pytest.approx(0.36, abs=0.011)
    # First thickness ≤ 1.3 × 10 is at t = 0.54.
    assert _limb_base_fraction(pts, body_arm, min_length=20.0) == pytest.approx(0.54, abs=0.011)
    # A tail tapering to a point keeps the ball's edge, and so does a short branch (a finger).
    taper = 40.0 * (1.0 - t) + 1.0
    assert _limb_base_fraction(pts, taper, min_length=20.0) == pytest.approx(0.36, abs=0.011)
    assert _limb_base_fraction(pts, body_arm, min_length=150.0) == pytest.approx(0.36, abs=0.011)
    # An arm that is already thin at the ball's edge keeps it too.
    stick = np.where(t < 0.3, 40.0 - 100.0 * t, 10.0)
    assert _limb_base_fraction(pts, stick, min_length=20.0) == pytest.approx(0.36, abs=0.011)
