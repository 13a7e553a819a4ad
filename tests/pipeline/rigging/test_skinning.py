"""Bone-heat skinning: partition of unity, smoothness, limb isolation, top-4 storage."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from pipeline.kinematics import pose_numpy
from pipeline.rigging.skinning import bone_heat_weights, limb_radius, point_segment_distance, top4


def _tube():
    """A capsule along x from 0 to 4 (radius 0.5) and joints at 0, 2, 4."""
    tm = trimesh.creation.capsule(height=4.0, radius=0.5, count=[24, 24])
    tm.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0]))
    tm.apply_translation([2.0, 0, 0])
    V, F = trimesh.remesh.subdivide_to_size(tm.vertices, tm.faces, max_edge=0.12)
    tm = trimesh.Trimesh(V, F)
    joints = np.array([[0.0, 0, 0], [2.0, 0, 0], [4.0, 0, 0]])
    return np.asarray(tm.vertices), np.asarray(tm.faces), joints, np.array([-1, 0, 1])


def test_point_segment_distance_by_hand():
    d, c = point_segment_distance(np.array([[1.0, 1.0, 0.0], [3.0, 0.0, 0.0]]),
                                  np.array([[0.0, 0.0, 0.0]]), np.array([[2.0, 0.0, 0.0]]))
    np.testing.assert_allclose(d[:, 0], [1.0, 1.0])
    np.testing.assert_allclose(c[:, 0], [[1, 0, 0], [2, 0, 0]])


def test_weights_are_a_smooth_partition_of_unity_along_a_tube():
    V, F, J, parents = _tube()
    W = bone_heat_weights(V, F, J, parents)
    assert W.shape == (len(V), 3)
    assert (W >= 0).all()
    np.testing.assert_allclose(W.sum(1), 1.0, atol=1e-9)
    x = V[:, 0]
    # Joint 0 owns the first bone, joint 1 the second; the leaf joint 2 its extremity: from one
    # radius (0.5) before it to the cap, so rotating the leaf moves the end of the tube.
    assert W[x < 1.0, 0].min() > 0.9
    assert W[(x > 2.5) & (x < 3.0), 1].min() > 0.75
    assert W[x > 4.0, 2].min() > 0.8
    assert W[(x > 3.6) & (x < 4.0), 2].min() > 0.5
    assert W[x < 3.0, 2].max() < 0.2
    # Smooth: the weight of joint 0 falls monotonically across the elbow at x = 2.
    bins = np.linspace(1.0, 3.0, 9)
    mean_w0 = [W[(x >= a) & (x < b), 0].mean() for a, b in zip(bins[:-1], bins[1:])]
    assert np.all(np.diff(mean_w0) < 1e-6)
    assert 0.3 < W[np.abs(x - 2.0) < 0.1, 0].mean() < 0.7


def test_top4_keeps_the_largest_and_renormalises():
    W = np.array([[0.1, 0.2, 0.3, 0.25, 0.15], [1.0, 0, 0, 0, 0]])
    idx, w = top4(W)
    assert idx[0].tolist() == [2, 3, 1, 4]
    np.testing.assert_allclose(w[0], np.array([0.3, 0.25, 0.2, 0.15]) / 0.9, rtol=1e-6)
    assert idx[1, 0] == 0 and w[1, 0] == pytest.approx(1.0)


def _limb_joints(sk, side, kinds):
    return [j for j, (l, s) in enumerate(zip(sk.labels, sk.sides)) if s == side and l in kinds]


def test_a_hand_carries_no_weight_of_the_other_arm(real_rigs, sketch_rigs):
    arm = ("arm_upper", "arm_lower", "hand")
    rigs = [dr.rig for _, dr in real_rigs.values()] + [sketch_rigs["six_armed"][1].rig]
    for rig in rigs:
        sk = rig.skeleton
        W = rig.dense_weights()
        for side, other in (("left", "right"), ("right", "left")):
            for hand in (j for j in range(sk.num_joints) if sk.labels[j] == "hand" and sk.sides[j] == side):
                near = np.argsort(np.linalg.norm(rig.mesh.vertices - sk.rest_positions[hand], axis=1))[:15]
                assert W[near][:, _limb_joints(sk, other, arm)].max() == 0.0
                assert W[near][:, _limb_joints(sk, side, arm)].sum(1).mean() > 0.7


def test_rig_weights_are_top4_rows_summing_to_one(sketch_rigs):
    for _, (_, dr) in sketch_rigs.items():
        rig = dr.rig
        assert rig.skin_indices.shape == (len(rig.mesh.vertices), 4)
        np.testing.assert_allclose(rig.skin_weights.sum(1), 1.0, atol=1e-5)
        assert (rig.skin_weights >= 0).all()
        # Smooth: neighbouring vertices have similar weights (mean edge jump well below 1).
        W = rig.dense_weights()
        e = rig.mesh.faces[:, :2]
        assert np.abs(W[e[:, 0]] - W[e[:, 1]]).sum(1).mean() < 0.25


_EXTREMITIES = ("hand", "foot", "head", "tail", "wing", "fin")


def test_every_extremity_owns_the_vertices_around_its_end(real_rigs, sketch_rigs):
    """Rotating a leaf joint (a waving hand, a foot, a tail tip) moves its end of the body."""
    rigs = [dr.rig for _, dr in real_rigs.values()] + [dr.rig for _, dr in sketch_rigs.values()]
    for rig in rigs:
        sk = rig.skeleton
        W = rig.dense_weights()
        has_child = np.zeros(sk.num_joints, bool)
        has_child[sk.parents[1:]] = True
        for j in np.nonzero(~has_child)[0]:
            if sk.labels[j] not in _EXTREMITIES:
                continue
            owned = W[:, j] > 0.5
            assert owned.sum() >= 5, (sk.names[j], int(owned.sum()))
            # The 5 vertices nearest the joint belong mostly to it.
            near = np.argsort(np.linalg.norm(rig.mesh.vertices - sk.rest_positions[j], axis=1))[:5]
            assert W[near, j].mean() > 0.5, sk.names[j]
            rot = np.zeros((1, sk.num_joints, 3))
            bone = sk.rest_positions[j] - sk.rest_positions[sk.parents[j]]
            across = [0.0, 0.0, 1.0] if abs(bone[2]) < 0.9 * np.linalg.norm(bone) else [1.0, 0.0, 0.0]
            axis = np.cross(bone, across)
            rot[0, j] = 0.8 * axis / np.linalg.norm(axis)
            verts, _ = pose_numpy(rig, rot, np.zeros((1, 3)), np.zeros((1, sk.num_joints, 3)))
            moved = np.linalg.norm(verts[0] - rig.mesh.vertices, axis=1)
            # A vertex one limb radius r away, fully owned, moves by 2·sin(0.4)·r ≈ 0.78·r.
            r = limb_radius(rig.mesh.vertices, sk.rest_positions, sk.parents)[j]
            assert moved.max() > 0.3 * r, sk.names[j]
