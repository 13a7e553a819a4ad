"""The verb families added to the motion programs: paths (sideways, zigzag, round), rolling
over, lying flat, the dance styles, ear flops and twitches and the tail's variants — what the
words choose, and what the designed motion does (hand-computed headings, root ranges held,
feet that do not slide, bodies that stay on the floor)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from pipeline.config import AnimateOptions
from pipeline.kinematics import pose_numpy
from pipeline.motion import init_motion
from pipeline.motion.body import analyse_body
from pipeline.motion.checks import foot_skate, rom_ratio
from pipeline.motion.library.base import zigzag_heading
from pipeline.motion.library.poses import LIE_ROOT_LIMIT
from pipeline.motion.library.rolls import ROLL_ROOT_LIMIT, continuous_rotvecs
from pipeline.motion.program import parse_program
from pipeline.motion.types import MotionInit
from tools.synthetic import make_rig


@pytest.fixture(scope="module")
def rigs():
    return {k: make_rig(k) for k in ("biped", "quadruped", "bunny")}


def _first(text: str):
    s = parse_program(text, use_model=False).segments[0].spec
    return s.action, s.path, s.direction, s.style


@pytest.mark.parametrize("text, expected", [
    ("a crab walks sideways to the right", ("walk", "sideways", "right", None)),
    ("steps sideways", ("walk", "sideways", "left", None)),
    ("a girl walking in a zigzag", ("walk", "zigzag", "forward", None)),
    ("the dog runs around", ("run", None, "circle", None)),
    ("a dog rolling over", ("roll", None, "forward", None)),
    ("rolls to the left on the grass", ("roll", None, "left", None)),
    ("a bunny flopping its ears", ("ear_flop", None, "forward", None)),
    ("her ears twitch", ("ear_twitch", None, "forward", None)),
    ("a cat swishing its tail", ("wag", None, "forward", "swish")),
    ("the tail twitches", ("wag", None, "forward", "twitch")),
    ("doing the twist", ("dance", None, "forward", "twist")),
    ("they dance a salsa", ("dance", None, "forward", "salsa")),
    ("disco dancing", ("dance", None, "forward", "disco")),
    ("he is breakdancing", ("dance", None, "forward", "breakdance")),
    ("a man dancing", ("dance", None, "forward", None)),
    ("lies down on its belly", ("lie", None, "forward", "front")),
    ("she lies on her back", ("lie", None, "forward", None)),
])
def test_words_choose_the_verb_path_and_style(text, expected):
    assert _first(text) == expected


def test_the_single_action_class_and_the_words_read_stay():
    p = parse_program("a dog rolling over on the grass", use_model=False)
    assert p.main.action == "spin" and p.unused == []
    assert parse_program("a man dancing the salsa", use_model=False).main.action == "dance"
    assert parse_program("she lies down, then gets back up", use_model=False).describe() == "lie, then stand up"


def test_zigzag_heading_hand_computed():
    tau = np.array([0.0, 1 / 6, 0.5, 5 / 6, 1.0])
    np.testing.assert_allclose(zigzag_heading(tau, 3, 0.6), [0.0, 0.6, -0.6, 0.6, 0.0], atol=1e-12)


def test_continuous_rotvecs_read_a_full_turn_without_a_jump():
    phi = np.linspace(0, 2 * np.pi, 41)
    r = continuous_rotvecs(Rotation.from_rotvec(phi[:, None] * [0.0, 0.0, 1.0]))
    np.testing.assert_allclose(r[:, 2], phi, atol=1e-9)
    assert np.abs(r[:, :2]).max() < 1e-9


def _pose(rig, init):
    m = init.motion_params()
    verts, G = pose_numpy(rig, m.rot, m.root, m.offsets)
    return m, verts, G


def test_sideways_walk_keeps_facing_and_planted_feet(rigs):
    """Sideways: the root moves to the left with the facing kept; planted feet slide no more
    than in the forward walk (the NURBS fit's residue, about 1 % of the leg per frame)."""
    rig = rigs["biped"]
    skate = {}
    for prompt in ("a man steps sideways to his left", "a man walks"):
        init = init_motion(rig, prompt, AnimateOptions(frames=48))
        m, _, G = _pose(rig, init)
        skate[prompt] = foot_skate(G[:, :, :3, 3], init.contacts.foot_joints, init.contacts.planted)
        if "sideways" in prompt:
            d = m.root[-1] - m.root[0]
            assert d[0] > 0.2 and abs(d[2]) < 0.02              # to the left (+X), not forward
            assert np.abs(m.rot[:, 0, 1]).max() < 0.05          # the facing kept
    assert skate["a man steps sideways to his left"] <= 1.25 * skate["a man walks"]
    assert skate["a man steps sideways to his left"] / analyse_body(rig).leg_length < 0.015


def test_lying_flat_widens_only_the_root_and_only_for_that_program(rigs):
    rig = rigs["biped"]
    lie = init_motion(rig, "a man lies down", AnimateOptions(frames=48))
    walk = init_motion(rig, "a man walks", AnimateOptions(frames=48))
    assert lie.root_limit == LIE_ROOT_LIMIT and walk.root_limit is None
    limits = lie.rom_limits(rig.skeleton)
    assert limits[0] == pytest.approx(LIE_ROOT_LIMIT) and np.array_equal(limits[1:], rig.skeleton.rom_limits()[1:])
    m, verts, _ = _pose(rig, lie)
    assert m.rot[-1, 0, 0] == pytest.approx(-np.pi / 2, abs=0.05)      # on its back
    assert rom_ratio(m.rot, limits) <= 0.951
    assert verts[..., 1].min() > -0.01 and m.root[-1, 1] < 0.15         # hips on the floor, not under it


def test_roll_turns_a_full_turn_on_the_floor_and_travels_with_it(rigs):
    rig = rigs["quadruped"]
    init = init_motion(rig, "a dog rolls over", AnimateOptions(frames=48))
    m, verts, _ = _pose(rig, init)
    assert init.root_limit == ROLL_ROOT_LIMIT
    assert np.linalg.norm(m.rot[-1, 0]) == pytest.approx(2 * np.pi, abs=0.1)
    assert verts[..., 1].min() > -0.01 and verts[..., 1].min(1).max() < 0.02   # on the floor throughout
    girth = analyse_body(rig).girth[0]
    assert m.root[-1, 0] - m.root[0, 0] == pytest.approx(-2 * np.pi * girth, rel=0.15)   # rolled to its right
    back = init_motion(rig, "a dog rolls over and then sits", AnimateOptions(frames=48))
    mb = back.motion_params()
    assert np.abs(mb.rot[:, 0]).max() > 2.8 and np.linalg.norm(mb.rot[back.spans[0]["end"], 0]) < 0.1


def test_dance_styles_differ(rigs):
    rig = rigs["biped"]
    body = analyse_body(rig)
    rot = {s: init_motion(rig, p, AnimateOptions(frames=48)).motion_params().rot
           for s, p in (("twist", "doing the twist"), ("disco", "disco dancing"), ("party", "dancing"))}
    assert np.ptp(rot["twist"][:, 0, 1]) > 0.6 and np.ptp(rot["party"][:, 0, 1]) < 0.1     # the hips swivel
    right = [a for a in body.arms if a.side == "right"][0]
    left = [a for a in body.arms if a.side == "left"][0]
    assert np.ptp(rot["disco"][:, right.joints[0], 2]) > 2.0 > np.ptp(rot["disco"][:, left.joints[0], 2])


def test_ears_flop_and_twitch_only_the_ears(rigs):
    rig = rigs["bunny"]
    body = analyse_body(rig)
    ears = [j for e in body.limbs_of("ear") for j in e.joints]
    assert len(body.limbs_of("ear")) == 2
    for prompt, axis, least in (("a bunny flopping its ears", 0, 0.8), ("a bunny twitching its ears", 2, 0.3)):
        rot = init_motion(rig, prompt, AnimateOptions(frames=48)).motion_params().rot
        others = [j for j in range(rig.skeleton.num_joints) if j not in ears]
        assert np.abs(rot[:, ears, axis]).max() > least and np.abs(rot[:, others]).max() < 1e-3, prompt
    no_ears = init_motion(rigs["quadruped"], "a dog flopping its ears", AnimateOptions(frames=24))
    assert any("no ear" in n or "no limb" in n for n in no_ears.notes)


def test_root_limit_survives_save_and_load(rigs, tmp_path):
    init = init_motion(rigs["biped"], "a man lies down", AnimateOptions(frames=24))
    init.save(tmp_path / "init.npz")
    assert MotionInit.load(tmp_path / "init.npz").root_limit == pytest.approx(LIE_ROOT_LIMIT)


def test_a_tall_object_lies_down_by_tipping_over():
    rig = make_rig("non-living")
    init = init_motion(rig, "the lamp lies down", AnimateOptions(frames=24))
    m, verts, _ = _pose(rig, init)
    assert init.root_limit == LIE_ROOT_LIMIT
    assert m.rot[-1, 0, 0] == pytest.approx(-np.pi / 2, abs=0.05)
    # lying: as high as its bend (0.22 h) and the shade (0.1 h) make it, not standing
    assert np.ptp(verts[-1], axis=0)[1] < 0.4 * np.ptp(verts[0], axis=0)[1]
    assert any("tipping over" in n for n in init.notes)
