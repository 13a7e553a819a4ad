"""Spring–mass secondary motion: region choice, physics on hand-checkable systems, stability,
differentiability and the visible lag of a tail."""

import math

import numpy as np
import pytest
import torch

from pipeline.config import AnimateOptions, SecondaryOptions
from pipeline.kinematics import RigTensors, pose_numpy
from pipeline.physics.secondary import (SpringParams, find_dynamic_regions, secondary_residuals,
                                        simulate, simulate_secondary, spring_forces)
from tools.synthetic import make_rig
from pipeline.types import MotionParams


def params(**kw):
    base = dict(k_pos=50.0, k_struct=0.0, damping=0.0, gravity=0.0, mass=1.0, v_max=100.0, d_max=10.0,
                dt=1 / 240, substeps=10)
    base.update(kw)
    return SpringParams(**base)


def one_vertex(targets, p):
    T = len(targets)
    return simulate(targets.reshape(T, 1, 3), torch.zeros(1, dtype=torch.bool), torch.zeros((0, 2), dtype=torch.long),
                    torch.zeros(0), torch.ones(1), p)[:, 0]


@pytest.fixture(scope="module")
def quadruped():
    return make_rig("quadruped")


def swing(rig, frames=48, cycles=2, amp=0.4):
    """The whole body yaws back and forth about the pelvis."""
    J = rig.skeleton.num_joints
    s = np.arange(frames) / (frames - 1)
    rot = np.zeros((frames, J, 3))
    rot[:, 0, 1] = amp * np.sin(2 * np.pi * cycles * s)
    return MotionParams(rot, np.zeros((frames, 3)), np.zeros((frames, J, 3)))


def test_regions_pick_the_tail(quadruped):
    reg = find_dynamic_regions(quadruped)
    names = quadruped.skeleton.names
    assert reg.region_names == ["tail_1"]
    W = quadruped.dense_weights()
    tail = [names.index(n) for n in ("tail_1", "tail_2", "tail_3")]
    assert (W[reg.vertex_ids][:, tail].sum(1) >= 0.5).all()
    # every vertex mostly on the tail is dynamic, nothing else is
    assert set(np.nonzero(W[:, tail].sum(1) >= 0.5)[0]) == set(reg.vertex_ids.tolist())
    assert 0.0 <= reg.blend.min() and reg.blend.max() == pytest.approx(1.0)
    # blend rises from the anchor towards the tip (the tail points to −z)
    z = quadruped.mesh.vertices[reg.vertex_ids, 2]
    assert np.corrcoef(-z, reg.blend)[0, 1] > 0.8
    assert reg.mask("tail_1", len(W)).sum() == reg.num_dynamic


def test_biped_has_no_soft_region_and_gives_empty():
    rig = make_rig("biped")
    assert find_dynamic_regions(rig).num_dynamic == 0
    sec = simulate_secondary(rig, swing(rig), AnimateOptions())
    assert sec.residuals.shape == (48, 0, 3)


def test_no_secondary_ablation(quadruped):
    sec = simulate_secondary(quadruped, swing(quadruped), AnimateOptions(no_secondary=True))
    assert len(sec.vertex_ids) == 0


def test_undamped_spring_period_and_energy():
    # x'' = −k x: period 2π/√k; semi-implicit Euler keeps the amplitude
    k, fps = 50.0, 24
    p = params(k_pos=k, dt=1 / (fps * 40), substeps=40)
    T = 97
    targets = torch.zeros(T, 3, dtype=torch.float64)
    targets[:2, 0] = 0.1           # at rest at 0.1, then the target steps to 0 during frame 1 → 2
    x = one_vertex(targets, p)[2:, 0].numpy()
    crossings = np.nonzero(np.diff(np.sign(x[1:])) > 0)[0]
    period = np.diff(crossings).mean() / fps
    assert period == pytest.approx(2 * math.pi / math.sqrt(k), rel=0.03)
    assert np.abs(x[-48:]).max() == pytest.approx(0.1, rel=0.05)     # no energy gained or lost


def test_gravity_sag_settles_at_mg_over_k():
    p = params(k_pos=100.0, damping=8.0, gravity=9.81, mass=0.5)
    x = one_vertex(torch.zeros(120, 3, dtype=torch.float64), p)
    assert float(x[-1, 1]) == pytest.approx(-9.81 * 0.5 / 100.0, rel=1e-3)
    assert float(x[-1, 0]) == 0.0


def test_clamps_hold():
    T = 48
    t = torch.arange(T, dtype=torch.float64) / 24
    targets = torch.stack([torch.sin(8 * t), torch.zeros(T), torch.zeros(T)], 1)
    # displacement clamp: never further than d_max from the target (it then drags the vertex along)
    x = one_vertex(targets, params(k_pos=5.0, gravity=9.81, d_max=0.02))
    assert float((x - targets).norm(dim=1).max()) <= 0.02 + 1e-9
    assert float((x - targets).norm(dim=1).max()) > 0.019
    # velocity clamp: with room to move, the vertex never goes faster than v_max
    x = one_vertex(targets, params(k_pos=400.0, v_max=0.5))
    assert float(((x[1:] - x[:-1]).norm(dim=1) * 24).max()) <= 0.5 + 1e-6


def test_structural_spring_force_and_stretch_clamp():
    q = torch.tensor([[0.0, 0, 0], [1.5, 0, 0]], dtype=torch.float64)   # rest length 1, stretched 50%
    edges = torch.tensor([[0, 1]])
    p = params(k_pos=0.0, k_struct=10.0)
    f = spring_forces(q, q.clone(), torch.zeros_like(q), edges, torch.tensor([1.0], dtype=torch.float64),
                      torch.zeros(2, dtype=torch.float64), p)
    assert f[0].tolist() == pytest.approx([10.0 * 0.3, 0, 0])            # clamped to 30% of rest
    assert f[1].tolist() == pytest.approx([-3.0, 0, 0])
    q[1, 0] = 1.1
    f = spring_forces(q, q.clone(), torch.zeros_like(q), edges, torch.tensor([1.0], dtype=torch.float64),
                      torch.zeros(2, dtype=torch.float64), p)
    assert f[0, 0].item() == pytest.approx(1.0)


@pytest.mark.parametrize("opts", [
    SecondaryOptions(),
    SecondaryOptions(k_pos=5.0, k_struct=0.0, damping=0.0, substeps=1),
    SecondaryOptions(k_pos=500.0, k_struct=2000.0, damping=30.0, substeps=4, d_max=0.02),
    SecondaryOptions(k_pos=1.0, damping=0.0, gravity=30.0, v_max=20.0),
])
def test_stable_over_48_frames(quadruped, opts):
    options = AnimateOptions(secondary=opts)
    sec = simulate_secondary(quadruped, swing(quadruped, amp=0.6), options)
    assert sec.residuals.shape[0] == 48 and sec.residuals.shape[1] > 50
    assert np.isfinite(sec.residuals).all()
    d_max = opts.d_max * quadruped.mesh.height
    assert np.linalg.norm(sec.residuals, axis=-1).max() <= d_max * (1 + 1e-5)


def test_tail_lags_its_bone(quadruped):
    motion = swing(quadruped)
    sec = simulate_secondary(quadruped, motion, AnimateOptions())
    reg = find_dynamic_regions(quadruped)
    verts, _ = pose_numpy(quadruped, motion.rot, motion.root, motion.offsets)
    tips = reg.blend > 0.9
    lbs = verts[:, sec.vertex_ids[tips], 0].mean(1)
    sim = lbs + sec.residuals[:, tips, 0].mean(1)
    a, b = lbs - lbs.mean(), sim - sim.mean()
    corr = [float(np.dot(a[: len(a) - lag], b[lag:])) for lag in range(6)]
    assert int(np.argmax(corr)) >= 1                       # the simulated tip follows later
    assert np.abs(sim - lbs).max() > 0.005                 # and visibly so (metres)


def test_gradients_reach_the_skeleton(quadruped):
    rt = RigTensors.from_rig(quadruped)
    reg = find_dynamic_regions(quadruped)
    m = swing(quadruped, frames=12)
    rot = torch.from_numpy(m.rot).requires_grad_(True)
    p = SpringParams.from_options(SecondaryOptions(substeps=2), 24, quadruped.mesh.height)
    res = secondary_residuals(rt, reg, rot, torch.zeros(12, 3), torch.zeros(12, rot.shape[1], 3), p)
    res[-1, :, 0].sum().backward()
    assert rot.grad[:, 0, 1].abs().sum() > 0               # the pelvis yaw drives the tail's lag


def test_gradcheck_tiny_chain():
    torch.manual_seed(0)
    T = 4
    targets = (torch.randn(T, 3, 3, dtype=torch.float64) * 0.05 + torch.tensor([[0, 0, 0], [0.3, 0, 0], [0.6, 0, 0.0]],
                                                                                dtype=torch.float64)).requires_grad_(True)
    pinned = torch.tensor([True, False, False])
    edges = torch.tensor([[0, 1], [1, 2]])
    rest = torch.tensor([0.3, 0.3], dtype=torch.float64)
    p = params(k_pos=20.0, k_struct=30.0, damping=1.0, gravity=9.81, dt=1 / 48, substeps=2)
    assert torch.autograd.gradcheck(lambda x: simulate(x, pinned, edges, rest, torch.ones(3, dtype=torch.float64), p),
                                    (targets,))


def test_soft_parts_never_sink_below_the_floor():
    from pipeline.physics.secondary import _above_ground

    targets = torch.tensor([[[0.0, 0.05, 0.0], [0.0, -0.02, 0.0], [0.0, 0.5, 0.0]]])
    res = torch.tensor([[[0.01, -0.2, 0.03], [0.0, -0.1, 0.0], [0.0, -0.1, 0.0]]])
    out = _above_ground(res, targets)
    # first vertex stops at the floor; second (already below) is not pushed further;
    # third has room to sag; x and z are untouched
    assert torch.allclose(out, torch.tensor([[[0.01, -0.05, 0.03], [0.0, 0.0, 0.0], [0.0, -0.1, 0.0]]]))


def _ball_on_stalk(tip_radius):
    """A stalk (root 0 → joint 1 at y = 0.5) carrying an "other" chain 2 → 3 along +x, whose
    flesh is a capsule of ``tip_radius`` about the chain: a crown lobe when fat, a knob when thin."""
    import trimesh

    from pipeline.types import Mesh, Rig, Skeleton

    stalk = trimesh.creation.cylinder(radius=0.03, height=0.5)
    stalk.apply_translation([0, 0.25, 0])
    ball = trimesh.creation.capsule(height=0.15, radius=tip_radius, count=[16, 16])
    ball.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0]))
    ball.apply_translation([0.225, 0.5, 0])             # axis from x = 0.15 to 0.3
    V = np.concatenate([stalk.vertices, ball.vertices])
    F = np.concatenate([stalk.faces, ball.faces + len(stalk.vertices)])
    sk = Skeleton(["root", "stalk", "knob", "knob_tip"], np.array([-1, 0, 1, 2]),
                  np.array([[0, 0, 0], [0, 0.5, 0], [0.15, 0.5, 0], [0.3, 0.5, 0]], np.float32),
                  labels=["root", "spine", "other", "other"], sides=["center"] * 4)
    idx = np.zeros((len(V), 4), np.int64)
    idx[len(stalk.vertices):, 0] = 2
    w = np.zeros((len(V), 4), np.float32)
    w[:, 0] = 1
    return Rig(Mesh(V, F), sk, idx, w, morphology="non-living")


def test_joint_girth_is_the_distance_to_the_surface():
    rig = _ball_on_stalk(0.12)
    g = rig.joint_girth()
    assert g[2] == pytest.approx(0.12, rel=0.02)          # on the capsule's axis: its radius
    assert g[1] == pytest.approx(0.03, rel=0.05)          # the stalk's top rim


def test_a_thin_knob_springs_but_a_fat_lobe_rides_rigidly():
    """girth / chain length: 0.03 / 0.3 = 0.1 is a knob (soft); 0.12 / 0.3 = 0.4 is a lobe of a
    blob (`OTHER_MAX_GIRTH` = 0.35), which would shear its blob if it sprang on its own."""
    from pipeline.physics.secondary import OTHER_MAX_GIRTH, dynamic_joints

    assert 0.1 < OTHER_MAX_GIRTH < 0.4
    region, _ = dynamic_joints(_ball_on_stalk(0.03))
    assert region.tolist() == [-1, -1, 2, 2]
    region, _ = dynamic_joints(_ball_on_stalk(0.12))
    assert region.tolist() == [-1, -1, -1, -1]
    assert find_dynamic_regions(_ball_on_stalk(0.12)).num_dynamic == 0
