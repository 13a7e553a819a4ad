"""A MoSDS step moves the skeleton: gradients go guidance → VAE → renderer → LBS → FK → NURBS."""

import warnings

import numpy as np
import torch

from pipeline.config import AnimateOptions
from pipeline.guidance.registry import make_guidance
from pipeline.optimize import _build_problem, _ClipRenderer, _dense_motion, optimize_motion
from tools.synthetic import make_rig
from tests.pipeline.physics.motions import walk


def tiny_setup(model_dir):
    rig = make_rig("quadruped", rings=4, segs=6)
    options = AnimateOptions(frames=12, no_physics=True,
                             guidance={"backend": "mosds", "render_size": 32, "guidance_frames": 4},
                             optimize={"iterations": 2})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        guidance = make_guidance("mosds", options.guidance, model_dir=model_dir, device="cpu")
    return rig, walk(rig, frames=12, num_ctrl=6, wobble=0.0), options, guidance


def test_gradient_reaches_the_rotation_control_points(tiny_t2v_dir):
    rig, init, options, guidance = tiny_setup(tiny_t2v_dir)
    pb = _build_problem(rig, init, options)
    render = _ClipRenderer.build(rig, pb, guidance)
    rot_ctrl = pb.rot_ctrl0.clone().requires_grad_(True)
    rot, root = _dense_motion(pb, rot_ctrl, pb.root_ctrl0)
    frames = render(rot, root, torch.zeros(12, rig.skeleton.num_joints, 3))
    assert frames.shape == (4, 3, 32, 32)
    assert 0.0 <= float(frames.detach().min()) and float(frames.detach().max()) <= 1.0
    out = guidance(frames, "a dog running", torch.Generator().manual_seed(0))
    out.loss.backward()
    g = rot_ctrl.grad
    assert torch.isfinite(g).all()
    moving = g.abs().sum(dim=(1, 2))
    assert int((moving > 0).sum()) >= rig.skeleton.num_joints // 2   # most joints get a signal


def test_mosds_iterations_change_the_joint_rotations(tiny_t2v_dir):
    rig, init, options, guidance = tiny_setup(tiny_t2v_dir)
    res = optimize_motion(rig, init, options, prompt="a dog running", guidance=guidance)
    assert res.iterations == 2 and len(res.history["mosds"]) == 2
    assert "prior" not in res.history                   # guided runs use the diffusion prior instead
    start = init.motion_params().rot
    assert np.abs(res.motion.rot - start).max() > 1e-4
    again = optimize_motion(rig, init, options, prompt="a dog running", guidance=guidance)
    np.testing.assert_allclose(again.motion.rot, res.motion.rot, atol=1e-6)   # deterministic with the seed
