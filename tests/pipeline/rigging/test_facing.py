"""Facing: profile drawings are turned about +Y to face +Z, front views stay as drawn, and the
drawing's normal is recovered from the rest mesh alone."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.config import AnimateOptions
from pipeline.rigging.drawing import rig_drawing
from pipeline.rigging.facing import drawing_normal, face_forward, profile_heading, turn_about_y
from tools.synthetic import make_rig
from pipeline.types import Skeleton
from tests.pipeline.rigging import sketches


@pytest.fixture(scope="module")
def duck_rig():
    sk = sketches.duck()
    return sk, rig_drawing(sk.image, AnimateOptions(rig={"face_budget": 2000}))


def test_turn_takes_the_head_side_to_plus_z():
    np.testing.assert_allclose(turn_about_y(1) @ [1.0, 0, 0], [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(turn_about_y(-1) @ [-1.0, 0, 0], [0, 0, 1], atol=1e-12)
    # The drawing's front (+Z) then looks along −X for a head on the right, +X on the left.
    np.testing.assert_allclose(turn_about_y(1) @ [0, 0, 1.0], [-1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(turn_about_y(-1) @ [0, 0, 1.0], [1, 0, 0], atol=1e-12)
    for h in (-1, 1):
        R = turn_about_y(h)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0) and R[1, 1] == 1.0
    np.testing.assert_array_equal(turn_about_y(0), np.eye(3))


def test_face_forward_rotates_mesh_and_joints_and_rebuilds_binds():
    rig = make_rig("quadruped")
    out = face_forward(rig, 1)
    R = turn_about_y(1)
    np.testing.assert_allclose(out.mesh.vertices, rig.mesh.vertices @ R.T, atol=1e-5)
    np.testing.assert_allclose(out.skeleton.rest_positions, rig.skeleton.rest_positions @ R.T, atol=1e-6)
    # Inverse binds are translations by −x_j of the new rest positions; weights are untouched.
    np.testing.assert_allclose(out.inverse_bind[:, :3, 3], -out.skeleton.rest_positions, atol=1e-5)
    np.testing.assert_array_equal(out.skin_weights, rig.skin_weights)
    assert out.skeleton.labels == rig.skeleton.labels and out.morphology == rig.morphology
    assert face_forward(rig, 0) is rig


def test_profile_heading_from_head_and_tail():
    names = ["pelvis", "neck", "head", "tail", "foot_a", "foot_b"]
    parents = np.array([-1, 0, 1, 0, 0, 0])
    labels = ["root", "neck", "head", "tail", "foot", "foot"]
    side = Skeleton(names, parents, np.array([[0, .5, 0], [.3, .7, 0], [.5, .8, 0], [-.5, .6, 0],
                                              [.3, 0, 0], [-.3, 0, 0]], float), labels)
    assert profile_heading(side, "quadruped") == 1
    mirrored = Skeleton(names, parents, side.rest_positions * [-1, 1, 1], labels)
    assert profile_heading(mirrored, "quadruped") == -1
    assert profile_heading(side, "non-living") == 0        # things have no facing
    front = Skeleton(names, parents, np.array([[0, .5, 0], [0, .7, 0], [.02, .9, 0], [0, .4, 0],
                                               [.15, 0, 0], [-.15, 0, 0]], float), labels)
    assert profile_heading(front, "biped") == 0


def _affine_fit(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """Slope of b against a and the worst residual of the straight-line fit."""
    slope, icpt = np.polyfit(a, b, 1)
    return float(slope), float(np.abs(b - (slope * a + icpt)).max())


@pytest.mark.parametrize("name,heading", [("quadruped", 1), ("fish", -1), ("duck", 1)])
def test_profile_drawings_face_plus_z(name, heading, sketch_rigs, duck_rig):
    sk, dr = duck_rig if name == "duck" else sketch_rigs[name]
    rig = dr.rig
    P = rig.skeleton.rest_positions
    H = np.ptp(rig.mesh.vertices[:, 1])
    head = rig.skeleton.labels.index("head")
    assert P[head, 2] - P[0, 2] > 0.2 * H                       # the head leads along +Z
    np.testing.assert_allclose(P[:, 0], 0.0, atol=1e-6)        # joints on the drawing's mid-plane
    V = rig.mesh.vertices
    assert np.ptp(V[:, 0]) < 0.5 * np.ptp(V[:, 2])              # thin across the body
    np.testing.assert_allclose(drawing_normal(rig), [-heading, 0, 0], atol=1e-9)
    # Joint pixels are still the input drawing's: column grows with heading·Z, row falls with Y.
    slope_u, res_u = _affine_fit(P[:, 2], dr.joint_pixels[:, 0])
    slope_v, res_v = _affine_fit(P[:, 1], dr.joint_pixels[:, 1])
    assert np.sign(slope_u) == heading and slope_v < 0
    assert res_u < 0.5 and res_v < 0.5


def test_profile_legs_pair_up_left_right_along_the_body(sketch_rigs):
    sk = sketch_rigs["quadruped"][1].rig.skeleton
    feet = sorted((j for j, l in enumerate(sk.labels) if l == "foot"), key=lambda j: sk.rest_positions[j, 2])
    assert len(feet) == 4
    sides = [sk.sides[j] for j in feet]
    # Hind pair, then front pair, each one left and one right: diagonal gaits have partners.
    assert sorted(sides[:2]) == ["left", "right"] and sorted(sides[2:]) == ["left", "right"]
    assert all(sk.sides[j] == "center" for j, l in enumerate(sk.labels) if l in ("head", "neck", "tail", "spine"))
    for j in feet:
        assert sk.names[j].startswith(sk.sides[j])
    fish = sketch_rigs["fish"][1].rig.skeleton
    tail_chain = [j for j, l in enumerate(fish.labels) if l == "tail"]
    tip = [j for j in range(fish.num_joints) if fish.parents[j] in tail_chain and fish.labels[j] == "fin"]
    assert tip and all(fish.sides[j] == "center" for j in tip)   # a tail fin is on the centre line


def test_front_views_stay_as_drawn(real_rigs, sketch_rigs):
    rigs = [dr.rig for _, dr in real_rigs.values()] + [sketch_rigs[n][1].rig for n in ("six_armed", "bird")]
    for rig in rigs:
        np.testing.assert_allclose(drawing_normal(rig), [0, 0, 1], atol=1e-9)
        np.testing.assert_allclose(rig.skeleton.rest_positions[:, 2], 0.0, atol=1e-6)


def test_drawing_normal_without_texture_is_the_thin_axis():
    rig = make_rig("biped")       # no UVs; wider (arms) than deep
    assert rig.mesh.uv is None
    np.testing.assert_allclose(drawing_normal(rig), [0, 0, 1])
    np.testing.assert_allclose(drawing_normal(face_forward(rig, 1)), [1, 0, 0], atol=1e-9)


def test_a_side_view_two_legged_animal_is_an_uncertain_biped(duck_rig):
    """Bird or dinosaur? It walks on two legs; whether it flies is the prompt's to say (the init
    stage lets a named subject win below 0.75)."""
    rig = duck_rig[1].rig
    assert rig.morphology == "biped" and rig.morphology_confidence <= 0.7
    assert sorted(rig.skeleton.sides[j] for j, l in enumerate(rig.skeleton.labels) if l == "foot") == ["left", "right"]
