"""Non-living bodies are rooted at their ground contact: trees and lamps bend about their base."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.rigging.grounding import reroot, root_at_ground_contact


@pytest.mark.parametrize("name", ["tree", "lamp"])
def test_tree_and_lamp_root_at_the_base_without_toes(sketch_rigs, name):
    _, dr = sketch_rigs[name]
    rig = dr.rig
    assert rig.morphology == "non-living"
    y = rig.mesh.vertices[:, 1]
    height = float(np.ptp(y))
    root_y = rig.skeleton.rest_positions[0, 1]
    assert root_y - y.min() < 0.12 * height          # was ~0.75 of the height (in the crown)
    assert "foot" not in rig.skeleton.labels and "leg_lower" not in rig.skeleton.labels
    # The root is the only joint near the floor, and the base's vertices follow it.
    low_joints = rig.skeleton.rest_positions[:, 1] - y.min() < 0.12 * height
    assert np.nonzero(low_joints)[0].tolist() == [0]
    base = y - y.min() < 0.03 * height
    dominant = rig.skin_indices[base, np.argmax(rig.skin_weights[base], axis=1)]
    assert np.mean(dominant == 0) > 0.9
    assert len(dr.joint_pixels) == rig.skeleton.num_joints


def test_reroot_reverses_the_path_and_keeps_a_topological_order():
    # 0 ─ 1 ─ 2 and 0 ─ 3: rooted at 2 the chain reverses, 3 hangs from 0.
    order, parents = reroot(np.array([-1, 0, 1, 0]), 2)
    assert order.tolist() == [2, 1, 0, 3]
    assert parents.tolist() == [-1, 0, 1, 2]


def test_base_spread_is_dropped_and_several_legs_are_left_alone():
    # A trunk (0 at the top, down to 2 at y = 0.1) whose base splits into two toes on the floor.
    P = np.array([[0, 1.0, 0], [0, 0.5, 0], [0, 0.1, 0], [-0.2, 0.0, 0], [0.2, 0.0, 0], [0.3, 0.9, 0]])
    keep, parents = root_at_ground_contact(P, np.array([-1, 0, 1, 2, 2, 0]))
    assert keep.tolist() == [2, 1, 0, 5]               # toes 3 and 4 dropped
    assert parents.tolist() == [-1, 0, 1, 2]
    # A stool: a seat with three legs reaching the floor separately keeps its rig.
    stool = np.array([[0, 0.5, 0], [-0.3, 0.0, 0], [0.0, 0.0, 0.3], [0.3, 0.0, 0]])
    assert root_at_ground_contact(stool, np.array([-1, 0, 0, 0])) is None


def test_a_biped_with_legs_below_its_root_is_rerooted_at_the_hips():
    from pipeline.rigging.grounding import root_at_hips

    # chest(0) → neck(1) → head(2); chest → arm(3); chest → belly(4) → leg(5) → foot(6), leg(7).
    labels = ["root", "neck", "head", "arm_upper", "spine", "leg_upper", "foot", "leg_upper"]
    parents = np.array([-1, 0, 1, 0, 0, 4, 5, 4])
    P = np.array([[0, 1.2, 0], [0, 1.5, 0], [0, 1.8, 0], [0.4, 1.2, 0], [0, 0.9, 0],
                  [0.1, 0.5, 0], [0.1, 0.0, 0], [-0.1, 0.0, 0]])
    order, new_parents = root_at_hips(labels, parents, P)
    assert order[0] == 4 and sorted(order.tolist()) == list(range(8))
    old_parent = {int(order[k]): (int(order[p]) if p >= 0 else -1) for k, p in enumerate(new_parents)}
    # Same edges, hanging the other way up from the hips: the chest is now the belly's child.
    assert old_parent == {4: -1, 0: 4, 5: 4, 7: 4, 1: 0, 3: 0, 2: 1, 6: 5}
    assert all(p < k for k, p in enumerate(new_parents))
    # Legs already on the root, or legs from two different joints: nothing to do.
    assert root_at_hips(["root", "leg_upper", "leg_upper"], np.array([-1, 0, 0]), P[:3]) is None
    assert root_at_hips(["root", "spine", "leg_upper", "leg_upper"], np.array([-1, 0, 1, 0]),
                        P[:4]) is None
    # Legs drawn as one block parting only at the feet: the "hips" (0.1 of the height up) are
    # where the toes split, and the body keeps its root.
    low = P.copy()
    low[4, 1] = 0.18
    assert root_at_hips(labels, parents, low) is None
