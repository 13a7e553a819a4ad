"""The batched physics terms against the loss functions of `pipeline.physics.losses` combined
term by term (the optimiser's definitions), values and gradients, on a biped with every term
active, with contacts planned or detected, and with terms missing."""

from __future__ import annotations

import math

import pytest
import torch

from pipeline.config import LossWeights
from pipeline.kinematics import RigTensors
from pipeline.physics import losses as L
from pipeline.physics.objective import TRAVEL_SMOOTHING, MotionProblem, PhysicsObjective
from tools.synthetic import make_rig, random_rig

ALL_TERMS = {"smooth", "rom", "sym", "cyclic", "ground", "floor", "contact", "offset", "prior"}
FPS = 24.0


def reference_terms(pb: MotionProblem, w: LossWeights, rot, root, offsets, names) -> torch.Tensor:
    """Each term from its loss function, as the optimiser defines it (lengths in heights)."""
    h, T, J = pb.height, rot.shape[0], rot.shape[1]
    phi = L.motion_features(rot, root / h)
    pose = torch.cat([rot.reshape(T, -1), root[:, 1:2] / h], 1)
    travel = root[:, [0, 2]] * (TRAVEL_SMOOTHING * math.sqrt(J) / h)
    verts, G = pb.rig.pose(rot, root, offsets)
    verts = verts / h
    foot = G[:, pb.feet, :3, 3] / h
    rest = torch.stack([torch.zeros_like(pb.foot_rest_y), pb.foot_rest_y, torch.zeros_like(pb.foot_rest_y)], -1)
    contact_h = pb.contact_h if pb.contact_h is not None else L.contact_indicator(foot - rest / h, pb.contact_threshold)
    terms = {
        "smooth": lambda: L.smooth_loss(pose, w.vel, w.acc) + L.smooth_loss(travel, 0.0, w.acc),
        "cyclic": lambda: L.cyclic_loss(torch.cat([rot.reshape(T, -1), phi[:, -2:-1]], 1)),
        "offset": lambda: L.offset_loss(offsets / h, w.offset_temporal),
        "prior": lambda: L.prior_loss(phi, torch.cat([pb.phi_init[:, :-3], pb.phi_init[:, -3:] / h], 1)),
        "rom": lambda: L.rom_loss(rot, pb.limits),
        "sym": lambda: L.sym_loss(rot, pb.pairs),
        "ground": lambda: L.ground_loss(verts),
        "floor": lambda: L.floor_loss(verts, pb.grounded),
        "contact": lambda: L.contact_loss(foot * FPS, contact_h),
    }
    return torch.stack([terms[k]() for k in names])


def problem(rig, T: int, seed: int, planned: bool = True, feet=True, grounded=True, cyclic=True,
            dtype=torch.float64):
    """A random problem on ``rig``: the body partly sunk into the floor, some joints at rest."""
    g = torch.Generator().manual_seed(seed)
    J = rig.skeleton.num_joints
    foot_ids = [J - 1, J // 2] if feet else []
    F = len(foot_ids)
    rest_y = torch.from_numpy(rig.skeleton.rest_positions[foot_ids, 1]).to(dtype)
    pb = MotionProblem(
        rig=RigTensors.from_rig(rig, dtype=dtype),
        phi_init=(0.3 * torch.randn(T, 3 * J + 3, generator=g, dtype=torch.float64)).to(dtype),
        limits=(0.2 + 0.4 * torch.rand(J, generator=g, dtype=torch.float64)).to(dtype),
        pairs=rig.skeleton.symmetric_pairs(), feet=foot_ids,
        contact_h=(torch.rand(T, F, generator=g) < 0.5).to(dtype) if planned else None,
        foot_rest_y=rest_y, grounded=(torch.rand(T, generator=g) < 0.6) & grounded,
        cyclic=cyclic, height=max(rig.mesh.height, 1e-3), fps=FPS, contact_threshold=0.03)
    rot = (0.4 * torch.randn(T, J, 3, generator=g, dtype=torch.float64)).to(dtype)
    rot[:, 0] = 0.0                                                     # a joint at rest throughout
    root = (0.05 * torch.randn(T, 3, generator=g, dtype=torch.float64)).to(dtype)
    root[:, 0] += torch.linspace(0, 1, T, dtype=dtype)                  # travel along x
    root[:, 1] -= 0.02                                                  # sunk a little
    offsets = (0.01 * torch.randn(T, J, 3, generator=g, dtype=torch.float64)).to(dtype)
    return pb, [x.requires_grad_(True) for x in (rot, root, offsets)]


def assert_matches(pb, params, active=ALL_TERMS, rtol=1e-10):
    w = LossWeights()
    objective = PhysicsObjective(pb, w, set(active))
    ours = objective(*params)
    ref = reference_terms(pb, w, *params, objective.names)
    assert ours.shape == (len(objective.names),)
    torch.testing.assert_close(ours, ref, rtol=rtol, atol=0)
    seed = torch.linspace(0.5, 1.5, len(objective.names), dtype=ours.dtype)
    for ours_g, ref_g in zip(torch.autograd.grad(ours @ seed, params), torch.autograd.grad(ref @ seed, params)):
        torch.testing.assert_close(ours_g, ref_g, rtol=rtol, atol=rtol * float(ref_g.abs().max()))
    return objective


@pytest.mark.parametrize("planned", [True, False])
def test_every_term_matches_its_loss_function(planned):
    pb, params = problem(make_rig("biped"), T=16, seed=1, planned=planned)
    objective = assert_matches(pb, params)
    assert set(objective.names) == ALL_TERMS
    assert bool((objective(*params).detach() > 0).all()), "every term should be active in this problem"


def test_many_joints_use_the_sparse_skinning_matrix_and_still_match():
    pb, params = problem(random_rig(num_joints=70, num_vertices=300, seed=2), T=10, seed=2)
    assert pb.rig.skin.is_sparse_csr
    assert_matches(pb, params)


def test_terms_without_data_or_weight_are_left_out():
    pb, params = problem(random_rig(num_joints=6, num_vertices=80, seed=3), T=9, seed=3, feet=False,
                         grounded=False, cyclic=False)
    objective = assert_matches(pb, params, active=ALL_TERMS - {"smooth", "rom"})
    assert objective.names == ("offset", "prior", "ground")           # random_rig has no symmetric pairs
    only_rom = PhysicsObjective(pb, LossWeights(), {"rom"})
    assert only_rom.names == ("rom",)


def test_float32_matches_to_rounding():
    pb, params = problem(make_rig("biped"), T=48, seed=4, dtype=torch.float32)
    assert_matches(pb, params, rtol=2e-5)
