"""`pipeline.motion.library.reach`: two-bone inverse kinematics on arms of three joints and on
a drawing's longer chains (several joints per bone), checked by forward kinematics."""

import numpy as np
import pytest

from pipeline.motion.body import analyse_body
from pipeline.motion.library.contacts import joint_positions
from pipeline.motion.library.reach import elbow_joint, limb_reach, point_limb, pose_with
from pipeline.types import Rig, Skeleton
from tools.synthetic import make_rig


def _long_armed_biped() -> Rig:
    """The synthetic biped with each arm re-jointed as shoulder, elbow, two forearm joints and
    a hand (as a drawing's skeleton can come out), the mesh and skin unchanged."""
    rig = make_rig("biped")
    sk = rig.skeleton
    names, parents, pos = list(sk.names), list(sk.parents), sk.rest_positions.copy()
    labels, sides = list(sk.labels), list(sk.sides)
    for side in ("left", "right"):
        elbow, hand = names.index(f"{side}_elbow"), names.index(f"{side}_hand")
        prev = elbow
        for k, f in enumerate((1 / 3, 2 / 3)):
            names.append(f"{side}_forearm_{k}")
            parents.append(prev)
            pos = np.vstack([pos, pos[elbow] + f * (pos[hand] - pos[elbow])])
            labels.append("arm_lower")
            sides.append(side)
            prev = len(names) - 1
        parents[hand] = prev
    order = _topological(parents)
    remap = {old: new for new, old in enumerate(order)}
    skel = Skeleton([names[i] for i in order], [-1 if parents[i] < 0 else remap[parents[i]] for i in order],
                    pos[order], labels=[labels[i] for i in order], sides=[sides[i] for i in order])
    return Rig(rig.mesh, skel, np.vectorize(remap.get)(rig.skin_indices), rig.skin_weights,
               morphology="biped", morphology_confidence=1.0)


def _topological(parents: list[int]) -> list[int]:
    order, placed = [], set()
    while len(order) < len(parents):
        for j, p in enumerate(parents):
            if j not in placed and (p < 0 or p in placed):
                order.append(j)
                placed.add(j)
    return order


@pytest.mark.parametrize("rig", [make_rig("biped"), make_rig("biped-arms-out"), _long_armed_biped()],
                         ids=["arms down", "arms out", "five-joint arms"])
def test_point_limb_puts_the_hand_on_the_target_and_bends_at_the_elbow(rig):
    body = analyse_body(rig)
    for arm in body.arms:
        S, reach = body.rest[arm.joints[0]], limb_reach(body, arm)
        elbow = elbow_joint(body, arm)
        assert body.labels[elbow] == "arm_lower" and rig.skeleton.names[elbow].endswith("elbow")
        for offset in ([0.3, 0.8, 0.2], [0.0, -0.5, 0.6], [0.7, 0.1, -0.3]):
            target = S + 0.85 * reach * np.array([arm.sign * offset[0], *offset[1:]]) / np.linalg.norm(offset)
            rotations = point_limb(body, arm, target, np.array([arm.sign, -0.3, 0.0]))
            assert set(rotations) == {arm.joints[0], elbow}
            P = joint_positions(body, pose_with(body, rotations)[None])[0] + body.rest[0]
            np.testing.assert_allclose(P[arm.end], target, atol=1e-6 * reach + 1e-9)
            # the bones keep their lengths: the forearm joints move with the forearm
            np.testing.assert_allclose(np.linalg.norm(P[elbow] - P[arm.joints[0]]),
                                       np.linalg.norm(body.rest[elbow] - S), rtol=1e-9)
