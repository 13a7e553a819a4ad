"""The semantic suite: every prompt's exported GLB, read back joint by joint, does what the
sentence says (≥ 90 % of the cases); the GLB reader agrees with the pipeline's own forward
kinematics; the checks give the hand-computed answers on made-up motions."""

from __future__ import annotations

import time

import numpy as np
from scipy.spatial.transform import Rotation
import pytest

from pipeline.io.gltf_export import export_glb
from pipeline.kinematics import pose_numpy
from tools.synthetic import make_rig
from pipeline.types import Animation, MotionParams
from tests.semantic import checks as C
from tests.semantic.cases import CASES
from tests.semantic.glb_motion import GlbMotion, read_glb
from tests.semantic.harness import EXAMPLES, available, shared_dir
from tests.semantic.run import run_all, table


def test_glb_reader_matches_forward_kinematics(tmp_path):
    """Joint world positions read from the file = the pipeline's FK of the same motion (the reader
    composes quaternion TRS down the node tree; the pipeline composes axis-angle 4×4s)."""
    rig = make_rig("quadruped")
    rng = np.random.default_rng(3)
    T, J = 9, rig.skeleton.num_joints
    rot = rng.normal(0, 0.4, (T, J, 3)).astype(np.float32)
    root = np.cumsum(rng.normal(0, 0.05, (T, 3)), 0).astype(np.float32)
    offsets = rng.normal(0, 0.01, (T, J, 3)).astype(np.float32)
    export_glb(Animation(rig, MotionParams(rot, root, offsets), 24.0), tmp_path / "a.glb")
    m = read_glb(tmp_path / "a.glb")
    _, G = pose_numpy(rig, rot, root, offsets)
    assert m.labels == list(rig.skeleton.labels) and m.sides == list(rig.skeleton.sides)
    assert np.array_equal(m.parents, rig.skeleton.parents)
    np.testing.assert_allclose(m.positions, G[:, :, :3, 3], atol=2e-5)
    np.testing.assert_allclose(m.world[:, :, :3, :3], G[:, :, :3, :3], atol=2e-5)
    np.testing.assert_allclose(m.times, np.arange(T) / 24.0, atol=1e-6)
    assert abs(m.height - rig.mesh.height) < 1e-5


def _motion(positions: np.ndarray, labels, sides, parents, yaw=None) -> GlbMotion:
    """A hand-made GlbMotion: positions (T, J, 3), identity rotations except the root's yaw."""
    T, J = positions.shape[:2]
    world = np.tile(np.eye(4), (T, J, 1, 1))
    world[:, :, :3, 3] = positions
    if yaw is not None:
        c, s = np.cos(yaw), np.sin(yaw)
        world[:, 0, 0, 0], world[:, 0, 0, 2], world[:, 0, 2, 0], world[:, 0, 2, 2] = c, s, -s, c
    return GlbMotion(np.arange(T) / 24.0, world, list(labels), list(sides), np.asarray(parents), 1.0, 0.0)


def test_checks_on_made_up_motions():
    T = 11
    labels = ["root", "leg_upper", "foot", "leg_upper", "foot"]
    sides = ["center", "left", "left", "right", "right"]
    parents = [-1, 0, 1, 0, 3]
    rest = np.array([[0, 0.5, 0], [0.1, 0.5, 0], [0.1, 0, 0], [-0.1, 0.5, 0], [-0.1, 0, 0]], float)
    pos = np.tile(rest, (T, 1, 1))
    pos[:, 2, 1] = np.linspace(0, 0.4, T)                    # the left foot rises 0.4 h
    m = _motion(pos, labels, sides, parents)
    assert C.foot_rises("left", 0.3)(m)[0] and not C.foot_rises("right", 0.3)(m)[0]
    hop = np.tile(rest, (T, 1, 1))
    hop[:, :, 1] += np.array([0, .1, .1, 0, 0, .1, .1, 0, 0, .1, 0])[:, None]   # three separate lifts
    assert C.airborne(3)(_motion(hop, labels, sides, parents))[0]
    assert not C.airborne(4)(_motion(hop, labels, sides, parents))[0]
    sit = np.tile(rest, (T, 1, 1))
    sit[:, [0, 1, 3], 1] -= np.linspace(0, 0.2, T)[:, None]  # hips down 0.2 h
    assert C.hips_lower(0.15)(_motion(sit, labels, sides, parents))[0]
    assert not C.hips_lower(0.25)(_motion(sit, labels, sides, parents))[0]
    turning = _motion(np.tile(rest, (T, 1, 1)), labels, sides, parents, yaw=np.linspace(0, np.pi, T))
    ok, detail = C.turns(150, sign=1)(turning)
    assert ok and "180°" in detail and not C.turns(150, sign=-1)(turning)[0]
    walk = np.tile(rest, (T, 1, 1))
    walk[:, :, 2] += np.linspace(0, 0.5, T)[:, None]
    assert C.travels(0.4)(_motion(walk, labels, sides, parents))[0]
    assert C.travels(0.4, "backward")(_motion(walk[::-1].copy(), labels, sides, parents))[0]
    assert C.travels(0.2).during(0, 0.5)(_motion(walk, labels, sides, parents))[0]
    assert not C.travels(0.3).during(0, 0.5)(_motion(walk, labels, sides, parents))[0]


def test_suite_covers_every_body_class_and_drawing():
    sources = {c.source for c in CASES}
    assert len(CASES) >= 80 and len({c.prompt for c in CASES}) == len(CASES)
    assert {f"synthetic:{k}" for k in ("biped", "quadruped", "flying", "aquatic", "non-living",
                                       "many-limbed")} <= sources
    assert {f"example:{p.stem}" for p in EXAMPLES.glob("*.png")} <= sources
    shared = {f"shared:{p.name}" for p in shared_dir().glob("char*")}
    assert shared <= sources


@pytest.mark.slow
def test_prompts_do_what_they_say(gltf_validator, tmp_path):
    t0 = time.perf_counter()
    outcomes = run_all(tmp_path)
    seconds = time.perf_counter() - t0
    assert len(outcomes) == sum(available(c) for c in CASES) >= 80
    passed = sum(o.passed for o in outcomes)
    report = table(outcomes)
    (tmp_path / "semantic.md").write_text(report)
    assert passed / len(outcomes) >= 0.9, report
    gltf_validator(*[o.glb for o in outcomes])
    print(f"\nsemantic suite: {passed}/{len(outcomes)} in {seconds:.0f} s")


def _posed(positions: np.ndarray, rotations: np.ndarray, labels, sides, parents) -> GlbMotion:
    """A hand-made GlbMotion: positions (T, J, 3) and the root's rotation matrices (T, 3, 3)."""
    m = _motion(positions, labels, sides, parents)
    m.world[:, 0, :3, :3] = rotations
    return m


def test_path_and_whole_body_checks_on_made_up_motions():
    T = 13
    labels = ["root", "spine", "head"]
    sides = ["center"] * 3
    parents = [-1, 0, 1]
    rest = np.array([[0, 0.5, 0], [0, 0.7, 0], [0, 0.9, 0]], float)
    still = np.tile(np.eye(3), (T, 1, 1))
    side = np.tile(rest, (T, 1, 1))
    side[:, :, 0] += np.linspace(0, 0.3, T)[:, None]        # 0.3 h to the left (+X), facing +Z
    m = _posed(side, still, labels, sides, parents)
    assert C.travels_sideways(0.2, "left")(m)[0] and not C.travels_sideways(0.2, "right")(m)[0]
    assert not C.travels(0.1)(m)[0]
    fwd = np.tile(rest, (T, 1, 1))
    fwd[:, :, 2] += np.linspace(0, 0.3, T)[:, None]
    assert not C.travels_sideways(0.1)(_posed(fwd, still, labels, sides, parents))[0]
    zig = np.radians(30) * np.sin(np.linspace(0, 3 * np.pi, T))  # left, right, left
    zz = _motion(fwd, labels, sides, parents, yaw=zig)
    ok, detail = C.zigzags(15, 2, 0.2)(zz)
    assert ok and "2 side changes" in detail
    assert not C.zigzags(15, 2, 0.2)(_posed(fwd, still, labels, sides, parents))[0]
    rolled = Rotation.from_rotvec(np.linspace(0, 1.2 * np.pi, T)[:, None] * [0, 0, 1.0]).as_matrix()
    assert C.rolls_over(180)(_posed(np.tile(rest, (T, 1, 1)), rolled, labels, sides, parents))[0]
    thrown = np.tile(rest, (T, 1, 1))
    thrown[:, :, 1] += 0.5 * np.sin(np.linspace(0, np.pi, T))[:, None]    # the same turn, in the air
    assert not C.rolls_over(180)(_posed(thrown, rolled, labels, sides, parents))[0]
    half = Rotation.from_rotvec(np.linspace(0, 0.5 * np.pi, T)[:, None] * [0, 0, 1.0]).as_matrix()
    assert not C.rolls_over(180)(_posed(np.tile(rest, (T, 1, 1)), half, labels, sides, parents))[0]
    lying = np.tile(rest, (T, 1, 1))
    lying[-1] = [[0, 0.1, 0], [0, 0.12, -0.2], [0, 0.14, -0.4]]   # torso along −Z, 6° up
    ok, detail = C.lies_flat(20, 0.2)(_motion(lying, labels, sides, parents))
    assert ok and "torso 6°" in detail
    assert not C.lies_flat(20, 0.2)(_motion(np.tile(rest, (T, 1, 1)), labels, sides, parents))[0]
