"""Motion programs: what the parser reads (sequences, layers, parts, sides, counts, paths,
negation, unused words), how segments are joined (frames, blends, contacts, loops), and the
action list written once in the library."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.config import AnimateOptions
from pipeline.kinematics import pose_numpy
from pipeline.motion import init_motion
from pipeline.motion.body import analyse_body
from pipeline.motion.checks import foot_skate, rom_ratio
from pipeline.motion.compose import frame_bounds
from pipeline.motion.library import REGISTRY
from pipeline.motion.program import MotionProgram, parse_program
from pipeline.motion.prompt import ACTIONS
from tools.synthetic import make_rig


def _read(text: str) -> MotionProgram:
    return parse_program(text, use_model=False)


def _verbs(p: MotionProgram) -> list[str]:
    return [s.spec.action for s in p.segments]


def test_action_list_is_the_library_labels():
    assert set(ACTIONS) == {v.label for v in REGISTRY.values()}
    assert all(a in REGISTRY for a in ACTIONS)           # every class is also a verb of its own
    assert len(REGISTRY) > 2 * len(ACTIONS)


@pytest.mark.parametrize("text, side, part", [
    ("a boy waving his left hand", "left", "hand"), ("wave with the right hand", "right", "hand"),
    ("she waves both hands", "both", "hand"), ("waving hands in the air", "both", "hand"),
    ("a dog kicks with its left hind leg", "left", "leg"), ("punching with the right", "right", None)])
def test_sides_and_parts(text, side, part):
    seg = _read(text).segments[0].spec
    assert (seg.side, seg.part) == (side, part)


def test_sequences_layers_and_order():
    assert _verbs(_read("a girl walks and then jumps")) == ["walk", "jump"]
    assert _verbs(_read("runs, stops and looks around")) == ["run", "idle"]
    assert _read("runs, stops and looks around").segments[1].layers[0].action == "look_around"
    assert _verbs(_read("she jumps after running")) == ["run", "jump"]
    assert _verbs(_read("first he sits down, then he stands up")) == ["sit", "stand_up"]
    layered = _read("a man waving while walking")
    assert _verbs(layered) == ["walk"] and layered.segments[0].layers[0].action == "wave"
    tail = _read("a dog wagging its tail while sitting")
    assert _verbs(tail) == ["sit"] and tail.segments[0].layers[0].action == "wag"
    assert _verbs(_read("walks to the door before jumping")) == ["walk", "jump"]


def test_counts_paths_turns_and_negation():
    assert _read("jumps three times").segments[0].spec.count == 3
    assert _read("nods twice").segments[0].spec.count == 2
    assert _read("hop 4 times").segments[0].spec.count == 4
    assert _read("marching in place").segments[0].spec.path == "in_place"
    turn = _read("the robot turns around").segments[0].spec
    assert (turn.action, turn.path) == ("turn", "around")
    assert _read("turns to the right").segments[0].spec.direction == "right"
    neg = _read("not jumping, just standing")
    assert _verbs(neg) == ["idle"] and neg.negated == ["jump"]


def test_finer_verbs_keep_the_single_action_class():
    for text, verb, label in [("a wolf shaking its head", "shake_head", "nod"),
                              ("a chicken pecking at the ground", "peck", "nod"),
                              ("a dog sitting down", "sit", "idle"), ("a teddy clapping", "clap", "wave"),
                              ("a knight kneels", "kneel", "nod"), ("she swings her right arm", "swing", "sway")]:
        p = _read(text)
        assert p.segments[0].spec.action == verb and p.main.action == label, text


def test_unused_words_and_description():
    p = _read("a dog walks to the door and then starts barking")
    assert _verbs(p) == ["walk"] and "door" in p.unused and "barking" in p.unused
    assert "dog" not in p.unused and "walks" not in p.unused
    text = _read("she walks forward then jumps twice while waving her left hand").describe([1.2, 0.8])
    assert text == "walk forward (1.2 s), then jump ×2 (0.8 s) + left hand: wave"


# (prompt, verb, part, side) of the first segment: joints of a limb name the limb of their side.
BODY_PART_PHRASINGS = [
    ("lifts its right knee", "kick", "leg", "right"), ("raises the left thigh", "kick", "leg", "left"),
    ("he raises his left knee up high", "kick", "leg", "left"), ("kicks with the right shin", "kick", "leg", "right"),
    ("bends the left knee", "kick", "leg", "left"), ("a boy bending his right knee", "kick", "leg", "right"),
    ("stomps its right heel", "kick", "foot", "right"), ("she stamps her left foot", "kick", "foot", "left"),
    ("taps the left toes", "kick", "foot", "left"), ("tapping his right toe", "kick", "foot", "right"),
    ("the girl lifts her left ankle", "kick", "foot", "left"), ("kicking with the left heel", "kick", "foot", "left"),
    ("a man raises his right hip", "kick", "leg", "right"), ("bends its knees", "crouch", "leg", "both"),
    ("shakes its right fist", "wave", "hand", "right"), ("raises her left fist", "reach", "hand", "left"),
    ("punches with the left fist", "punch", "hand", "left"), ("bends the left elbow", "wave", "arm", "left"),
    ("waves the right wrist", "wave", "hand", "right"), ("waving the fingers of her left hand", "wave", "hand", "left"),
    ("lifts the right forearm", "reach", "arm", "right"), ("raises his left shoulder", "reach", "arm", "left"),
    ("claps its palms together", "clap", "hand", "both"), ("swings the left elbow round", "swing", "arm", "left"),
    ("a cat raises its right front leg", "wave", "paw", "right"),
    ("a horse stamps its left front hoof", "wave", "paw", "left"),
    ("the dog lifts its left hind leg", "kick", "leg", "left"),
    ("a horse kicks with its right hind hoof", "kick", "foot", "right"),
]


@pytest.mark.parametrize("text, verb, part, side", BODY_PART_PHRASINGS)
def test_body_part_words_name_the_limb_of_their_side(text, verb, part, side):
    p = _read(text)
    spec = p.segments[0].spec
    assert (spec.action, spec.part, spec.side) == (verb, part, side)
    assert p.main_verb == verb and not {"knee", "heel", "hind", "front", "fist", "elbow"} & set(p.unused)


def test_body_parts_mixed_with_other_gestures():
    p = _read("raises the left knee up high and waves with its right hand")
    assert p.describe() == "kick (left leg) strongly, then wave (right hand)"
    walk = _read("a man walks forward while shaking his left fist")
    assert _verbs(walk) == ["walk"] and (walk.segments[0].layers[0].action, walk.segments[0].layers[0].side) == \
        ("wave", "left")
    lean = _read("she bends her right knee, then waves with her left wrist")
    assert [(s.spec.action, s.spec.part, s.spec.side) for s in lean.segments] == \
        [("kick", "leg", "right"), ("wave", "hand", "left")]


def test_words_that_are_limbs_only_with_a_side():
    assert (_read("swinging its hips").segments[0].spec.part, _read("a palm tree swaying").segments[0].spec.part) \
        == (None, None)
    assert _read("a girl tap dancing").segments[0].spec.action == "dance"
    assert _read("the dinosaur stomps forward").segments[0].spec.action == "walk"
    knees = _read("his knees hurt while he walks")                 # "knees" is no typo of "kneels"
    assert _verbs(knees) == ["walk"] and "kneel" not in [l.action for l in knees.segments[0].layers]


def test_every_part_word_names_a_part_the_library_reads():
    from pipeline.motion.library.base import PART_KINDS
    from pipeline.motion.prompt import PART_WORDS, VERB_WITH_PART

    parts = {w.part for w in PART_WORDS.values()}
    assert parts <= set(PART_KINDS) | {"head", "neck"}
    assert {key[1] for key in VERB_WITH_PART} <= parts
    assert {w for w, pw in PART_WORDS.items() if pw.part == "leg"} >= {"knee", "thigh", "shin", "hip", "calves"}
    assert {w for w, pw in PART_WORDS.items() if pw.part == "foot"} >= {"heel", "toes", "ankle", "hoof"}


def test_main_verb_is_the_program_verb_and_the_class_stays():
    for text, verb, label in [("sits down slowly", "sit", "idle"), ("a man waving while walking", "wave", "wave"),
                              ("runs, stops and looks around", "run", "run"), ("lifts its right knee", "kick", "wave")]:
        p = _read(text)
        assert (p.main_verb, p.main.action) == (verb, label), text
    assert MotionProgram.from_dict(_read("sits down").to_dict()).main_verb == "sit"


def test_frame_bounds_share_boundaries_and_respect_weights():
    assert frame_bounds([2, 1], 49) == [(0, 32), (32, 48)]
    b = frame_bounds([1, 100, 1], 48)
    assert b[0][0] == 0 and b[-1][1] == 47 and all(e - s >= 6 for s, e in b)
    assert all(b[k][1] == b[k + 1][0] for k in range(len(b) - 1))


@pytest.fixture(scope="module")
def biped():
    return make_rig("biped")


def test_sequence_keeps_feet_planted_and_joints_in_range(biped):
    """Across the walk → jump boundary: planted feet do not slide, no joint leaves its range, the
    clip does not pretend to loop, and both segments are there."""
    init = init_motion(biped, "walks forward and then jumps", AnimateOptions(frames=48))
    assert not init.cyclic and [s["verb"] for s in init.spans] == ["walk", "jump"]
    m = init.motion_params()
    _, G = pose_numpy(biped, m.rot, m.root, m.offsets)
    body = analyse_body(biped)
    slide = foot_skate(G[:, :, :3, 3], init.contacts.foot_joints, init.contacts.planted) / body.leg_length
    assert slide < 0.01
    assert rom_ratio(m.rot, biped.skeleton.rom_limits()) <= 0.951
    assert init.interpretation.startswith("walk forward (") and "then jump" in init.interpretation
    walk_end = init.spans[0]["end"]
    around = np.abs(np.diff(m.rot[walk_end - 5:walk_end + 5], axis=0)).max()
    assert around < 0.45      # blended: a cut from mid-stride to the crouch would turn a knee ~0.8 rad at once
    assert init.contacts.planted[:walk_end].any() and (~init.contacts.planted[walk_end:]).all(1).any()


def test_layer_changes_only_its_part(biped):
    body = analyse_body(biped)
    plain = init_motion(biped, "a man walking", AnimateOptions(frames=48)).motion_params().rot
    layered = init_motion(biped, "a man walking while waving his left hand", AnimateOptions(frames=48))
    rot = layered.motion_params().rot
    left = [a for a in body.arms if a.side == "left"][0]
    legs = [j for l in body.legs for j in l.joints]
    assert np.abs(rot[:, left.joints[0]] - plain[:, left.joints[0]]).max() > 1.0
    assert np.abs(rot[:, legs] - plain[:, legs]).max() < 1e-4


def test_missing_part_is_said_in_words():
    fish = make_rig("aquatic")
    init = init_motion(fish, "a fish waving its hands", AnimateOptions(frames=24))
    assert any("no hand" in n and "fin" in n for n in init.notes)
    lamp = init_motion(make_rig("non-living"), "a lamp waves", AnimateOptions(frames=24))
    assert any("sway" in n for n in lamp.notes)
    twist = init_motion(make_rig("quadruped"), "a dog doing the twist", AnimateOptions(frames=24))
    assert any("twist" in n and "its own way" in n for n in twist.notes)


def test_parse_prompt_json_prints_the_program():
    import json

    from click.testing import CliRunner

    from pipeline.cli.prompt import command

    out = CliRunner().invoke(command, ["--json", "--no-model", "a cat walks, then sits and wags its tail"])
    assert out.exit_code == 0, out.output
    rec = json.loads(out.output)
    assert rec["action"] == "walk"                        # the single-action class, as before
    assert rec["main_verb"] == "walk" and rec["program"]["main_verb"] == "walk"
    text = CliRunner().invoke(command, ["--no-model", "sits down slowly"]).output
    assert text.startswith("sit (single-action class idle, confidence 0.95)")
    assert rec["interpretation"] == "walk forward, then sit + tail: wag"
    segs = rec["program"]["segments"]
    assert [s["spec"]["action"] for s in segs] == ["walk", "sit"]
    assert segs[1]["layers"][0]["action"] == "wag" and segs[1]["layers"][0]["part"] == "tail"


@pytest.mark.parametrize("text", ["standing idle", "an idle pose", "the dog stands idle"])
def test_a_word_that_restates_the_verb_is_read_not_left_over(text):
    program = parse_program(text, use_model=False)
    assert [s.spec.action for s in program.segments] == ["idle"] and program.unused == []


@pytest.mark.parametrize("text, factor", [("walks faster", 1.3), ("a dog running faster", 1.3), ("walks slower", 0.75)])
def test_comparative_speed_words_change_the_speed(text, factor):
    plain = parse_program(text.replace(" faster", "").replace(" slower", ""), use_model=False).segments[0].spec
    spec = parse_program(text, use_model=False)
    assert spec.unused == [] and spec.segments[0].spec.speed == pytest.approx(plain.speed * factor)
