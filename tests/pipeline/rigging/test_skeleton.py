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


def _bone_samples_inside(dr, n: int = 25) -> np.ndarray:
    """(bones,) share of n points along each drawn bone that fall inside the silhouette."""
    P, parents = dr.joint_pixels, dr.rig.skeleton.parents
    h, w = dr.mask.shape
    t = np.linspace(0, 1, n)[:, None]
    out = []
    for j in range(1, len(parents)):
        pts = P[parents[j]] + t * (P[j] - P[parents[j]])
        u = np.clip(np.round(pts[:, 0]).astype(int), 0, w - 1)
        v = np.clip(np.round(pts[:, 1]).astype(int), 0, h - 1)
        out.append(dr.mask[v, u].mean())
    return np.array(out)


def test_bones_follow_a_winding_body_instead_of_cutting_across_the_paper():
    """A snake in one and a half waves is one long branch: bones of a fixed count would cut
    across its bends, outside the body. Every bone stays inside, with a joint in each bend."""
    from pipeline.config import AnimateOptions
    from pipeline.rigging.drawing import rig_drawing
    from tests.pipeline.rigging import sketches

    dr = rig_drawing(sketches.snake().image, AnimateOptions(rig={"face_budget": 2000}))
    inside = _bone_samples_inside(dr)
    assert inside.min() >= 0.95, inside.round(2)
    assert dr.rig.skeleton.num_joints >= 7


def test_sketch_bones_stay_inside_their_bodies(sketch_rigs):
    for name, (_, dr) in sketch_rigs.items():
        assert _bone_samples_inside(dr).min() >= 0.8, name


def test_split_at_bends_adds_a_joint_at_a_corner_and_leaves_straight_limbs_alone():
    from pipeline.rigging.curve_skeleton import split_at_bends

    s = np.linspace(0, 1, 101)[:, None]
    straight = np.hstack([100 * s, 0 * s])
    r = np.full(101, 5.0)
    assert split_at_bends(straight, r, [0.5, 1.0], size=100) == [0.5, 1.0]
    # An L of two 50 px arms: one bone from end to end strays 35 px from its chord → a joint at
    # the corner, half way along; the two arms are then straight.
    ell = np.vstack([np.hstack([100 * s[:51], 0 * s[:51]]), np.hstack([50 + 0 * s[1:51], 100 * s[1:51]])])
    rr = np.full(len(ell), 5.0)
    out = split_at_bends(ell, rr, [1.0], size=100)
    assert len(out) == 2 and out[0] == pytest.approx(0.5, abs=0.02) and out[1] == 1.0
    # The bone ending at a limb's tip is kept whole when asked (the tip joint owns the end).
    assert split_at_bends(ell, rr, [1.0], size=100, keep_last=True) == [1.0]
    # Too short to split: pieces must be two half-widths and 5 % of the size long.
    assert split_at_bends(ell, np.full(len(ell), 30.0), [1.0], size=100) == [1.0]


def test_symmetry_axis_of_a_mirrored_shape_and_none_for_a_lopsided_one():
    from pipeline.rigging.skeleton2d import symmetry_axis

    m = np.zeros((100, 120), bool)
    m[20:80, 40:70] = True                         # body, centre column 54.5
    m[30:36, 20:40] = m[30:36, 70:90] = True       # two arms
    assert symmetry_axis(m) == pytest.approx(54.5, abs=0.01)
    m[30:36, 70:90] = False
    m[0:30, 64:70] = True                          # one arm raised instead: not symmetric
    assert symmetry_axis(m) is None


def test_a_pruned_limb_whose_mirror_image_survived_is_put_back(sketch_rigs):
    """The penguin's flippers both barely clear its round body; pruning alone keeps one of them
    (stroke noise decides which). On a symmetric shape the other is put back: two arms."""
    dr = sketch_rigs["penguin"][1]
    labels = dr.rig.skeleton.labels
    assert labels.count("hand") == 2 and labels.count("foot") == 2
    hands = [j for j, lab in enumerate(labels) if lab == "hand"]
    assert sorted(dr.rig.skeleton.sides[j] for j in hands) == ["left", "right"]
