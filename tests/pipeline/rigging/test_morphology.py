"""Morphology from skeleton structure, with confidence and the options override."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from pipeline.config import AnimateOptions
from pipeline.rigging.drawing import rig_drawing
from pipeline.rigging.morphology import (classify_morphology, confidence_from_scores, morphology_features,
                                        outline_rectilinearity)
from tools.synthetic import make_rig
from pipeline.types import Skeleton
from tests.pipeline.rigging import sketches


@pytest.mark.parametrize("kind,expect", [("biped", "biped"), ("quadruped", "quadruped"),
                                         ("flying", "flying"), ("aquatic", "aquatic"),
                                         ("non-living", "non-living"), ("many-limbed", "biped")])
def test_synthetic_characters(kind, expect):
    rig = make_rig(kind)
    plain = Skeleton([f"j{j}" for j in range(rig.skeleton.num_joints)], rig.skeleton.parents,
                     rig.skeleton.rest_positions)  # labels must not leak into the decision
    morph, conf = classify_morphology(plain, mesh_vertices=rig.mesh.vertices)
    assert morph == expect
    assert 0.5 < conf <= 1.0


def test_sketches_are_classified(sketch_rigs):
    for name, (sk, dr) in sketch_rigs.items():
        assert dr.rig.morphology == sk.morphology, name
        assert dr.rig.morphology_confidence > 0.5, name


def test_real_drawings_are_bipeds(real_rigs):
    for name, (_, dr) in real_rigs.items():
        assert dr.rig.morphology == "biped", name


def test_features_count_ground_limbs_and_body_axis():
    quad = morphology_features(make_rig("quadruped").skeleton)
    assert quad.ground_limbs == 4 and quad.horizontal and quad.has_tail
    biped = morphology_features(make_rig("biped").skeleton)
    assert biped.ground_limbs == 2 and not biped.horizontal and biped.symmetry == 1.0
    lamp = morphology_features(make_rig("non-living").skeleton)
    assert lamp.ground_limbs == 0 and lamp.end_chains == 1


def test_override_wins_and_relabels_limbs():
    assert classify_morphology(make_rig("biped").skeleton, override="aquatic") == ("aquatic", 1.0)
    sk = sketches.six_armed()
    dr = rig_drawing(sk.image, AnimateOptions(morphology="flying", rig={"face_budget": 2000}))
    assert dr.rig.morphology == "flying" and dr.rig.morphology_confidence == 1.0
    labels = dr.rig.skeleton.labels
    assert labels.count("wing") >= 6 and "hand" not in labels
    assert np.isin(["foot"], labels).all()


# --- many limbs, furniture, conflicting evidence ---------------------------------------------

@pytest.fixture(scope="module")
def body_plan_rigs():
    out = {}
    for make in sketches.MORPHOLOGY:
        sk = make()
        out[sk.name] = (sk, rig_drawing(sk.image, AnimateOptions(rig={"face_budget": 2000})))
    return out


def test_many_limbed_and_furniture_sketches(body_plan_rigs):
    for name, (sk, dr) in body_plan_rigs.items():
        assert dr.rig.morphology == sk.morphology, (name, dr.rig.morphology)
    spider = body_plan_rigs["spider"][1].rig.skeleton
    assert spider.labels.count("foot") == 8            # walks on all its legs
    stiff = body_plan_rigs["octopus_straight"][1].rig
    assert stiff.skeleton.labels.count("foot") >= 6
    # An octopus's body on stiff legs: the rules disagree, so the prompt's subject may decide
    # (stages override below 0.75); the spider is unambiguous.
    assert stiff.morphology_confidence <= 0.7
    assert body_plan_rigs["spider"][1].rig.morphology_confidence > 0.9
    octo = body_plan_rigs["octopus"][1].rig.skeleton
    tail_tips = [j for j in range(octo.num_joints) if octo.labels[j] == "fin"
                 and octo.labels[octo.parents[j]] == "tail"]
    assert len(tail_tips) >= 6 and "foot" not in octo.labels  # swims with its arms
    chair = body_plan_rigs["chair"][1].rig
    assert chair.morphology == "non-living" and "head" not in chair.skeleton.labels


def _star(limb_points: list[np.ndarray]) -> Skeleton:
    """A body joint at the origin with one chain per (n, 3) array of limb joints."""
    pos, parents = [np.zeros(3)], [-1]
    for pts in limb_points:
        parent = 0
        for p in pts:
            pos.append(p)
            parents.append(parent)
            parent = len(pos) - 1
    P = np.array(pos) + [0, 1.0, 0]
    P[:, 1] -= P[:, 1].min()
    return Skeleton([f"j{j}" for j in range(len(P))], np.array(parents), P)


def _radial_limbs(curved: bool) -> list[np.ndarray]:
    limbs = []
    for k in range(8):
        a = np.radians(-160 + 140 * k / 7)              # all below and to the sides of the body
        d, n = np.array([np.cos(a), np.sin(a), 0.0]), np.array([-np.sin(a), np.cos(a), 0.0])
        t = np.linspace(0.25, 1.0, 5)[:, None]
        bend = 0.12 * np.sin(2 * np.pi * t) if curved else 0.0 * t
        limbs.append(t * d + bend * n)
    return limbs


def test_radial_limbs_walk_when_straight_and_swim_when_wavy():
    straight = morphology_features(_star(_radial_limbs(False)))
    assert straight.radial_limbs == 8 and straight.radial_walker and straight.curved_fraction == 0.0
    assert classify_morphology(_star(_radial_limbs(False)))[0] == "quadruped"
    wavy = morphology_features(_star(_radial_limbs(True)))
    assert wavy.radial_walker and wavy.curved_fraction == 1.0 and wavy.below_fraction == 1.0
    assert classify_morphology(_star(_radial_limbs(True)))[0] == "aquatic"


def test_outline_rectilinearity_by_shape():
    rect = np.zeros((400, 400), bool)
    rect[100:300, 80:320] = True
    assert outline_rectilinearity(rect) > 0.9
    M = cv2.getRotationMatrix2D((200, 200), 30, 1.0)            # tilted: still two perpendicular axes
    tilted = cv2.warpAffine(rect.astype(np.uint8), M, (400, 400), flags=cv2.INTER_NEAREST) > 0
    assert outline_rectilinearity(tilted) > 0.85
    disc = np.zeros((400, 400), np.uint8)
    cv2.circle(disc, (200, 200), 150, 1, -1)
    # No preferred directions: about 2·8° of every 90° (pixel stairs make it a little lumpy).
    assert outline_rectilinearity(disc > 0) < 0.3


def test_confidence_is_capped_when_classes_are_close():
    name, conf = confidence_from_scores({"biped": 3.0, "quadruped": 2.5, "aquatic": -9.0})
    assert name == "biped" and conf == pytest.approx(0.7)       # softmax alone would say 0.73
    name, conf = confidence_from_scores({"biped": 3.0, "quadruped": 1.0, "aquatic": -9.0})
    z = np.exp([0.0, -4.0, -24.0])
    assert name == "biped" and conf == pytest.approx(z[0] / z.sum())
    # Far ahead, but on weak evidence (under 3): capped, so a prompt naming the subject decides.
    name, conf = confidence_from_scores({"aquatic": 2.7, "non-living": 0.8, "biped": 0.0})
    z = np.exp([0.0, -3.8, -5.4])
    assert name == "aquatic" and z[0] / z.sum() > 0.97 and conf == pytest.approx(0.7)


def test_a_snake_is_one_winding_body_that_swims_and_a_pencil_is_not():
    """A limbless winding body (the root in its head, one long chain) is no wing however far it
    spans: it is aquatic, its body labelled tail so the swim wave runs down it. A straight
    limbless stick of the same length does not wind and is not a snake."""
    rig = rig_drawing(sketches.snake().image, AnimateOptions(rig={"face_budget": 2000})).rig
    assert rig.morphology == "aquatic"
    labels = rig.skeleton.labels
    assert labels.count("tail") >= 4 and "wing" not in labels
    c = sketches._Canvas()
    c.capsule((150, 420), (850, 420), 22)
    c.polygon([(850, 398), (930, 420), (850, 442)])
    pencil, _ = sketches._render(c, 16)
    f = morphology_features(rig_drawing(pencil, AnimateOptions(rig={"face_budget": 2000})).rig.skeleton)
    assert not f.serpentine


def test_the_confidence_cap_and_the_prompt_threshold_stay_consistent():
    """Every capped confidence yields to a prompt naming another subject; a confident drawing and
    a class the prompt imposed (given the threshold as its confidence) do not."""
    from pipeline.rigging.morphology import (CONFLICT_MARGIN, PROMPT_SUBJECT_WINS_BELOW, UNCERTAIN_CAP,
                                            WEAK_EVIDENCE, class_from_prompt)
    from pipeline.types import MORPHOLOGIES

    assert 0.5 < UNCERTAIN_CAP < PROMPT_SUBJECT_WINS_BELOW < 1.0
    rng = np.random.default_rng(7)
    capped = confident = 0
    for _ in range(3000):
        raw = rng.uniform(-3.0, 8.0, len(MORPHOLOGIES))
        scores = dict(zip(MORPHOLOGIES, raw))
        name, conf = confidence_from_scores(scores)
        assert name == MORPHOLOGIES[int(np.argmax(raw))]
        other = next(m for m in MORPHOLOGIES if m != name)
        runner_up = np.sort(raw)[-2]
        if runner_up > raw.max() - CONFLICT_MARGIN or raw.max() < WEAK_EVIDENCE:
            capped += 1
            assert conf <= UNCERTAIN_CAP
            assert class_from_prompt(name, conf, other) == other
        elif conf >= PROMPT_SUBJECT_WINS_BELOW:
            confident += 1
            assert class_from_prompt(name, conf, other) is None
        assert class_from_prompt(name, conf, name) is None and class_from_prompt(name, conf, None) is None
    assert capped > 500 and confident > 500  # both sides of the rule were exercised
    imposed = next(iter(MORPHOLOGIES))
    assert class_from_prompt(imposed, PROMPT_SUBJECT_WINS_BELOW, "quadruped") is None
