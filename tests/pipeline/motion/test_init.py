"""init_motion: options, overrides, errors, artifacts."""

import numpy as np
import pytest
import torch

from pipeline.config import AnimateOptions
from pipeline.errors import InputError
from pipeline.motion import MotionInit, init_motion
from tools.synthetic import make_rig


@pytest.fixture(scope="module")
def biped():
    return make_rig("biped")


def test_prompt_to_motion(biped):
    init = init_motion(biped, "a man running quickly", AnimateOptions())
    assert (init.action.action, init.action.speed) == ("run", 1.5)
    assert init.frames == 48 and init.fps == 24 and init.cyclic and init.morphology == "biped"
    rot, root = init.nurbs.evaluate(48)
    assert rot.shape == (48, biped.skeleton.num_joints, 3) and root.shape == (48, 3)
    N = init.nurbs.num_ctrl
    assert init.nurbs.knots.shape == (N + 4,) and N < 48
    assert init.contacts.foot_joints == [biped.skeleton.names.index(n) for n in ("left_foot", "right_foot")]


def test_overrides(biped):
    init = init_motion(biped, "a man running", AnimateOptions(action="wave"))
    assert init.action.action == "wave" and init.action.confidence == 1.0
    dog = make_rig("quadruped")
    lamp_like = init_motion(dog, "walking", AnimateOptions(morphology="non-living"))
    assert lamp_like.morphology == "non-living" and lamp_like.action.action == "hop"
    assert any("non-living" in n for n in lamp_like.notes)
    assert init_motion(biped, "", AnimateOptions(action="jump")).action.action == "jump"  # override, no prompt
    with pytest.raises(InputError) as e:
        init_motion(biped, "a man", AnimateOptions(action="teleport"))
    assert e.value.code == "invalid_options" and e.value.field == "options.action"


def test_prompt_errors_and_unknown(biped):
    for text, code in (("", "prompt_empty"), ("x" * 501, "prompt_too_long")):
        with pytest.raises(InputError) as e:
            init_motion(biped, text, AnimateOptions())
        assert e.value.code == code
    init = init_motion(biped, "qwertyuiop asdfgh", AnimateOptions())
    assert init.action.action == "idle" and init.action.confidence < 0.35
    assert any("not understood" in n for n in init.notes)


def test_save_load_round_trip_keeps_the_motion(biped, tmp_path):
    init = init_motion(biped, "a man kicking", AnimateOptions(frames=36, fps=30))
    path = tmp_path / ".init.tmp.npz"           # any name: the stage writes then renames
    init.save(path)
    back = MotionInit.load(path)
    a, b = init.motion_params(), back.motion_params()
    np.testing.assert_allclose(a.rot, b.rot, atol=1e-6)
    np.testing.assert_allclose(a.root, b.root, atol=1e-6)
    assert back.summary() == init.summary()


def test_evaluate_is_differentiable(biped):
    init = init_motion(biped, "a man walking", AnimateOptions())
    n = init.nurbs
    ctrl = n.rot_ctrl.clone().requires_grad_(True)
    w = n.rot_weights.clone().requires_grad_(True)
    root = n.root_ctrl.clone().requires_grad_(True)
    moved = type(n)(ctrl, w, root, n.root_weights, n.knots)
    rot, tr = moved.evaluate(48)
    (rot.square().sum() + tr.square().sum()).backward()
    assert ctrl.grad.abs().sum() > 0 and w.grad.abs().sum() > 0 and root.grad.abs().sum() > 0
    assert torch.isfinite(ctrl.grad).all() and torch.isfinite(w.grad).all()


def test_deterministic(biped):
    a = init_motion(biped, "a man dancing happily", AnimateOptions())
    b = init_motion(biped, "a man dancing happily", AnimateOptions())
    assert torch.equal(a.nurbs.rot_ctrl, b.nurbs.rot_ctrl) and torch.equal(a.nurbs.root_ctrl, b.nurbs.root_ctrl)


def test_contact_sheet_draws_the_motion(biped):
    from pathlib import Path

    from PIL import Image

    from pipeline.motion.sheet import contact_sheet

    init = init_motion(biped, "a man walking", AnimateOptions())
    out = Path(__file__).resolve().parents[3] / "test-artifacts" / "motion" / "test_biped_walk.png"
    contact_sheet(biped, init.motion_params(), out, "biped walk", planted=init.contacts.planted,
                  foot_joints=init.contacts.foot_joints)
    img = np.asarray(Image.open(out).convert("RGB")).astype(float)
    assert img.shape[0] > 400 and img.shape[1] > 1000
    red = (img[..., 0] > 200) & (img[..., 1] < 80) & (img[..., 2] < 80)     # planted-foot markers
    blue = (img[..., 2] > 150) & (img[..., 0] < 100)                       # bones
    assert red.sum() > 50 and blue.sum() > 500
