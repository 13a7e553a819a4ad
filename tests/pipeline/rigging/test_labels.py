"""Joint labels and sides: from names (imported rigs) and from geometry (drawings, meshes)."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest

from pipeline.rigging.labels import chains, label_by_geometry, label_from_name, label_skeleton, side_from_name
from tools.synthetic import make_rig
from pipeline.types import Skeleton, joint_radius_from_mesh

NAMES = [
    ("mixamorig:Hips", "root", None), ("mixamorig:LeftUpLeg", "leg_upper", "left"),
    ("mixamorig:LeftLeg", "leg_lower", "left"), ("mixamorig:RightFoot", "foot", "right"),
    ("mixamorig:RightToeBase", "foot", "right"), ("mixamorig:Spine2", "spine", None),
    ("mixamorig:Neck", "neck", None), ("mixamorig:HeadTop_End", "head", None),
    ("mixamorig:LeftShoulder", "arm_upper", "left"), ("mixamorig:LeftArm", "arm_upper", "left"),
    ("mixamorig:LeftForeArm", "arm_lower", "left"), ("mixamorig:RightHandIndex1", "hand", "right"),
    ("l_knee", "leg_lower", "left"), ("r_elbow", "arm_lower", "right"), ("L_Wrist", "hand", "left"),
    ("Bip01 L Thigh", "leg_upper", "left"), ("Bip01 R Calf", "leg_lower", "right"),
    ("Bip01 Pelvis", "root", None), ("Bip01 L UpperArm", "arm_upper", "left"),
    ("Bip01 R Forearm", "arm_lower", "right"), ("Bip01 HeadNub", "head", None),
    ("LeftHip", "leg_upper", "left"), ("tail_03", "tail", None), ("wing.L", "wing", "left"),
    ("ear_R", "ear", "right"), ("rear_leg_l", "leg_upper", "left"), ("thing", None, None),
]


@pytest.mark.parametrize("name,label,side", NAMES)
def test_conventional_names(name, label, side):
    assert label_from_name(name) == label
    assert side_from_name(name) == side


def test_chains_split_the_tree_at_branch_points():
    #      0
    #    / | \
    #   1  3  5
    #   |  |
    #   2  4 - 6, 7
    parents = np.array([-1, 0, 1, 0, 3, 0, 4, 4])
    cs = chains(parents)
    got = sorted((c.joints, c.base, c.terminal) for c in cs)
    assert got == [([1, 2], 0, True), ([3, 4], 0, False), ([5], 0, True), ([6], 4, True), ([7], 4, True)]


@pytest.mark.parametrize("kind", ["biped", "quadruped", "flying", "aquatic", "many-limbed"])
def test_geometry_recovers_the_labels_of_synthetic_characters(kind):
    rig = make_rig(kind)
    sk = rig.skeleton
    radius = joint_radius_from_mesh(sk.rest_positions, rig.mesh.vertices)
    got = label_by_geometry(sk.rest_positions, sk.parents, radius, rig.morphology)
    assert got.labels == sk.labels
    assert got.sides == sk.sides
    assert sorted(got.foot_joints) == sorted(j for j, l in enumerate(sk.labels) if l == "foot")


def test_names_first_geometry_for_the_rest():
    rig = make_rig("biped")
    sk = rig.skeleton
    # Rename with Mixamo names where we can, meaningless names elsewhere.
    mixamo = {"pelvis": "mixamorig:Hips", "left_hip": "mixamorig:LeftUpLeg", "left_knee": "mixamorig:LeftLeg",
              "left_foot": "mixamorig:LeftFoot", "right_hip": "mixamorig:RightUpLeg",
              "right_knee": "mixamorig:RightLeg", "right_foot": "mixamorig:RightFoot",
              "head": "mixamorig:Head", "neck": "mixamorig:Neck"}
    names = [mixamo.get(n, f"bone{j}") for j, n in enumerate(sk.names)]
    out = label_skeleton(Skeleton(names, sk.parents, sk.rest_positions))
    assert out.labels == sk.labels
    assert out.sides == sk.sides
    # Meaningless names only: geometry alone still labels it.
    blind = label_skeleton(Skeleton([f"b{j}" for j in range(sk.num_joints)], sk.parents, sk.rest_positions))
    assert blind.labels == sk.labels


def test_six_armed_sketch_gets_six_hands_and_two_feet(sketch_rigs):
    sk = sketch_rigs["six_armed"][1].rig.skeleton
    c = Counter(zip(sk.labels, sk.sides))
    assert c[("hand", "left")] == 3 and c[("hand", "right")] == 3
    assert c[("foot", "left")] == 1 and c[("foot", "right")] == 1
    assert Counter(sk.labels)["head"] == 1
    # The character's left is +X: the image's right.
    for j, (lab, side) in enumerate(zip(sk.labels, sk.sides)):
        if side != "center":
            assert np.sign(sk.rest_positions[j, 0]) == (1 if side == "left" else -1)
    assert len(sk.symmetric_pairs()) >= 8


def test_real_drawings_have_two_arms_two_legs_and_a_head(real_rigs):
    for name, (_, dr) in real_rigs.items():
        c = Counter(zip(dr.rig.skeleton.labels, dr.rig.skeleton.sides))
        assert c[("foot", "left")] == 1 and c[("foot", "right")] == 1, (name, c)
        assert c[("hand", "left")] >= 1 and c[("hand", "right")] >= 1, (name, c)
        assert c[("head", "center")] == 1, (name, c)


def test_sketch_labels_make_sense(sketch_rigs):
    def count(name):
        return Counter(sketch_rigs[name][1].rig.skeleton.labels)
    assert count("quadruped")["foot"] == 4 and count("quadruped")["tail"] >= 1
    assert count("bird")["wing"] >= 4 and count("bird")["foot"] == 2
    assert count("fish")["fin"] >= 2 and count("fish")["foot"] == 0
    assert count("lamp")["head"] == 1
    # ROM categories follow the labels: the spine is stiff, limbs loose.
    sk = sketch_rigs["six_armed"][1].rig.skeleton
    rom = dict(zip(sk.labels, sk.rom_limits()))
    assert rom["spine"] == pytest.approx(0.4) and rom["arm_lower"] == pytest.approx(1.5)


def test_pigtails_on_a_blob_head_are_hair(real_rigs):
    sk = real_rigs["char2"][1].rig.skeleton
    c = Counter(zip(sk.labels, sk.sides))
    assert c[("hair", "left")] >= 2 and c[("hair", "right")] >= 2
    head = sk.labels.index("head")
    # The head joint is the centre of the head blob, the parent of both pigtails.
    hair_roots = [j for j in range(sk.num_joints) if sk.labels[j] == "hair" and sk.labels[sk.parents[j]] != "hair"]
    assert all(sk.parents[j] == head for j in hair_roots)


def test_a_tree_crowns_lobes_are_branches_not_hair():
    """The joints of the example tree (trunk, a fork in the crown, a lobe either side): as a
    character the left lobe would be hair beside the head; as an object it is a branch."""
    from pipeline.rigging.assemble import labelled_skeleton

    P = np.array([[-0.01, 0.097, 0], [-0.015, 0.264, 0], [-0.014, 0.431, 0], [-0.021, 0.598, 0],
                  [-0.01, 0.763, 0], [-0.128, 0.709, 0], [0.104, 0.712, 0], [-0.219, 0.708, 0],
                  [0.192, 0.712, 0]])
    parents = np.array([-1, 0, 1, 2, 3, 4, 4, 5, 6])
    radius = np.array([0.05, 0.05, 0.05, 0.06, 0.15, 0.1, 0.1, 0.08, 0.08])
    as_object, morph, _ = labelled_skeleton(P, parents, radius, "non-living")
    assert morph == "non-living"
    assert not {"hair", "ear", "neck"} & set(as_object.labels)
    assert as_object.labels[5] == as_object.labels[7] == "other"


def _polyline_chain(turns_deg):
    """Joints 0..n along unit steps from the origin, turning by each signed angle in turn
    (counter-clockwise positive in the drawing's x, y) → (P (n+1, 3), Chain from joint 0)."""
    from pipeline.rigging.labels import Chain

    heading, p, pts = 0.0, np.zeros(2), [np.zeros(2)]
    for t in [0.0] + list(turns_deg):
        heading += np.radians(t)
        p = p + [np.cos(heading), np.sin(heading)]
        pts.append(p)
    P = np.column_stack([np.array(pts), np.zeros(len(pts))])
    return P, Chain(list(range(1, len(P))), 0, True)


@pytest.mark.parametrize("turns, wavy", [
    ([30, -40], True),            # snakes both ways: a tentacle
    ([-30, 40, 10], True),
    ([60, 60, 40], True),         # curls 160° one way
    ([37, 38, 35, 4], False),     # a spider's leg from above: folds one way only (114°)
    ([40, 10, -20], False),       # the back-turn is under 25°
    ([30], False),                # one knee: too few segments to tell
])
def test_a_tentacle_snakes_or_curls_and_a_leg_folds_one_way(turns, wavy):
    from pipeline.rigging.labels import limb_is_wavy

    P, chain = _polyline_chain(turns)
    assert limb_is_wavy(P, chain) is wavy
    assert limb_is_wavy(P * [-1, 1, 1], chain) is wavy          # mirrored: the same answer


def test_a_hand_drawn_with_fingers_and_a_foot_with_toes_end_their_limbs():
    """Two digits on the left hand and two toes on the right foot make those limbs chains between
    junctions (the trunk's kind): they must still be an arm and a leg, their digits hand and foot."""
    sk = make_rig("biped").skeleton
    names, P, parents = list(sk.names), sk.rest_positions.copy(), list(sk.parents)
    digits = {"left_hand": [(0.04, -0.05, 0.0), (0.0, -0.06, 0.01)],
              "right_foot": [(0.0, -0.035, 0.06), (-0.025, -0.035, 0.05)]}
    for end, offsets in digits.items():
        for offset in offsets:
            parents.append(names.index(end))
            P = np.vstack([P, P[names.index(end)] + np.array(offset)])
            names.append(f"{end}_digit{len(names)}")
    got = label_by_geometry(P, np.array(parents))
    by_name = dict(zip(names, zip(got.labels, got.sides)))
    for side, sign in (("left", 1), ("right", -1)):
        assert [by_name[f"{side}_{j}"] for j in ("shoulder", "elbow", "hand")] == [
            ("arm_upper", side), ("arm_lower", side), ("hand", side)]
        assert [by_name[f"{side}_{j}"] for j in ("hip", "knee", "foot")] == [
            ("leg_upper", side), ("leg_lower", side), ("foot", side)]
    new = names[len(sk.names):]
    assert [by_name[n] for n in new] == [("hand", "left")] * 2 + [("foot", "right")] * 2
    assert by_name["head"] == ("head", "center")
    # the feet the ground contacts follow are the foot joints, not the toes
    assert sorted(names[j] for j in got.foot_joints) == ["left_foot", "right_foot"]


def test_a_tail_drawn_with_a_forked_fin_is_not_taken_for_an_arm():
    """The synthetic fish with two short lobes on its tail: the lobes are tail tips, so the tail
    stays part of the body (not joined into a side fin), and the side fins stay fins."""
    rig = make_rig("aquatic")
    sk = rig.skeleton
    names, P, parents = list(sk.names), sk.rest_positions.copy(), list(sk.parents)
    end = names.index("tail_fin")
    for offset in ((0.0, 0.02, -0.02), (0.0, -0.02, -0.02)):   # short: digits by size
        parents.append(end)
        P = np.vstack([P, P[end] + np.array(offset)])
        names.append(f"lobe{len(names)}")
    radius = joint_radius_from_mesh(P, rig.mesh.vertices)
    got = dict(zip(names, label_by_geometry(P, np.array(parents), radius, "aquatic").labels))
    assert all(got[n] not in ("fin", "arm_upper", "arm_lower") for n in ("tail_1", "tail_2", "tail_fin"))
    assert got["left_fin"] == got["right_fin"] == "fin" and got["head"] == "head"
