"""Many-legged creatures drawn from above: laid on the ground and stood on their legs."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from pipeline.config import AnimateOptions
from pipeline.kinematics import forward_kinematics
from pipeline.rigging.drawing import rig_drawing
from pipeline.rigging.top_view import (FEMUR_RISE, LAY_FLAT, MAX_CLEARANCE, is_top_view, leg_chains,
                                       standing_rotations)
from tests.pipeline.rigging import sketches


def test_lay_flat_turns_the_page_up_to_forward_and_the_drawn_face_up():
    np.testing.assert_allclose(LAY_FLAT @ LAY_FLAT.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(LAY_FLAT) == pytest.approx(1.0)             # a rotation, not a mirror
    np.testing.assert_allclose(LAY_FLAT @ [0, 1, 0], [0, 0, 1])      # page up → forward (+Z)
    np.testing.assert_allclose(LAY_FLAT @ [0, 0, 1], [0, 1, 0])      # drawn face → up (+Y)
    np.testing.assert_allclose(LAY_FLAT @ [1, 0, 0], [-1, 0, 0])     # page right → the right (−X)


def _flat_star(lengths: list[tuple[float, float]]) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """A body at the origin and one straight hip → knee → tip leg per (L1, L2), radiating evenly
    on the floor plane y = 0."""
    pos, parents, labels = [np.zeros(3)], [-1], ["root"]
    for k, (l1, l2) in enumerate(lengths):
        a = 2 * np.pi * (k + 0.5) / len(lengths)
        d = np.array([np.cos(a), 0.0, np.sin(a)])
        hip = 0.1 * d
        for p, lab in ((hip, "leg_upper"), (hip + l1 * d, "leg_lower"), (hip + (l1 + l2) * d, "foot")):
            parents.append(len(pos) - 1 if lab != "leg_upper" else 0)
            pos.append(p)
            labels.append(lab)
    return np.array(pos), np.array(parents), labels


def _pose(rest: np.ndarray, parents: np.ndarray, rot: np.ndarray) -> np.ndarray:
    """(J, 3) rest joints, (J, 3) local axis-angles → (J, 3) posed joints."""
    offsets = rest - np.vstack([np.zeros(3), rest[parents[1:]]])
    offsets[0] = rest[0]
    G = forward_kinematics(torch.as_tensor(rot[None]), torch.zeros(1, 3, dtype=torch.float64),
                           torch.zeros(1, len(rest), 3, dtype=torch.float64), torch.as_tensor(offsets),
                           parents)
    return G[0, :, :3, 3].numpy()


def test_every_leg_tip_reaches_one_floor_below_the_hips():
    # Eight equal straight legs, L1 = 0.2, L2 = 0.4: every leg could reach 0.4·sin 75° − 0.2·sin 30°
    # = 0.286 below its hip, more than the cap 0.3 × 0.6, so the clearance is h = 0.18 and each
    # tip comes down at β = asin((h + L1·sin 30°) / L2) = asin(0.7).
    rest, parents, labels = _flat_star([(0.2, 0.4)] * 8)
    legs = leg_chains(labels, parents)
    posed = _pose(rest, parents, standing_rotations(rest, legs))
    h = MAX_CLEARANCE * 0.6
    for hip, knee, tip in legs:
        assert posed[hip, 1] == pytest.approx(0.0, abs=1e-12)
        assert posed[knee, 1] == pytest.approx(0.2 * np.sin(FEMUR_RISE), abs=1e-9)
        assert posed[tip, 1] == pytest.approx(-h, abs=1e-9)
        out = np.hypot(*(posed[tip] - posed[knee])[[0, 2]])
        assert out == pytest.approx(0.4 * np.cos(np.arcsin(0.7)), abs=1e-9)
    # Rigid rotations: every bone keeps its length.
    for j in range(1, len(rest)):
        assert np.linalg.norm(posed[j] - posed[parents[j]]) == pytest.approx(
            np.linalg.norm(rest[j] - rest[parents[j]]), abs=1e-9)


def test_unequal_legs_share_the_floor_that_the_shortest_can_reach():
    lengths = [(0.15, 0.25), (0.2, 0.4), (0.2, 0.5), (0.25, 0.6)] * 2
    rest, parents, labels = _flat_star(lengths)
    legs = leg_chains(labels, parents)
    posed = _pose(rest, parents, standing_rotations(rest, legs))
    tips = posed[[c[-1] for c in legs], 1]
    # The shortest leg reaches 0.25·sin 75° − 0.15·sin 30° = 0.166 below the hips, within the
    # clamp [0.12, 0.3] × median 0.6: every tip stands on that floor.
    np.testing.assert_allclose(tips, -(0.25 * np.sin(np.radians(75)) - 0.15 * 0.5), atol=1e-9)


@pytest.fixture(scope="module")
def spider_from_above():
    return rig_drawing(sketches.spider_from_above().image, AnimateOptions(rig={"face_budget": 2000}))


def test_a_spider_drawn_from_above_stands_on_eight_feet(spider_from_above):
    rig = spider_from_above.rig
    sk = rig.skeleton
    assert rig.morphology == "quadruped"
    feet = [j for j, lab in enumerate(sk.labels) if lab == "foot"]
    assert len(feet) == 8
    P = sk.rest_positions
    assert rig.mesh.vertices[:, 1].min() == pytest.approx(0.0, abs=1e-6)
    assert np.ptp(P[feet, 1]) < 0.005 and P[feet, 1].max() < 0.05      # all on one floor
    assert P[0, 1] > 0.1                                                # the body is held up
    # Flat footprint: about as wide as long, lower than it is wide (the page was 1 m tall).
    extent = np.ptp(rig.mesh.vertices, axis=0)
    assert extent[1] < 0.5 * min(extent[0], extent[2])
    # Page up is forward: the legs drawn up the page are the front ones (+Z). The creature's
    # left (+X, facing +Z) is the page's left, and names follow sides.
    assert sum(P[j, 2] > 0.05 for j in feet) == 4      # two pairs drawn up the page, ahead
    assert all(sk.sides[j] == ("left" if P[j, 0] > 0 else "right") for j in feet)
    assert sum(sk.sides[j] == "left" for j in feet) == 4
    assert all(sk.names[j].startswith(sk.sides[j]) for j in feet)
    # The drawn face looks up: the texture's u runs along −X (page right → the creature's right).
    uv = rig.mesh.uv
    assert np.corrcoef(uv[:, 0], rig.mesh.vertices[:, 0])[0, 1] < -0.9


def test_long_legs_folding_twice_and_leaving_from_a_fork_still_stand():
    """A harvestman from above: each leg folds one way at knee and ankle (not a tentacle), and
    two legs leave from a fork inside the small body that the labeller first takes for a head
    with ears. All eight are legs; it is laid flat and stands on them."""
    rig = rig_drawing(sketches.harvestman_from_above().image, AnimateOptions(rig={"face_budget": 2000})).rig
    sk = rig.skeleton
    assert rig.morphology == "quadruped"
    feet = [j for j, lab in enumerate(sk.labels) if lab == "foot"]
    assert len(feet) == 8 and sum(sk.sides[j] == "left" for j in feet) == 4
    P = sk.rest_positions
    assert np.ptp(P[feet, 1]) < 0.005 and P[0, 1] > 0.1
    extent = np.ptp(rig.mesh.vertices, axis=0)
    assert extent[1] < 0.5 * min(extent[0], extent[2])


@pytest.mark.parametrize("make", [sketches.spider, sketches.octopus_straight, sketches.six_armed,
                                  sketches.octopus_from_above, sketches.bunny], ids=lambda f: f.__name__)
def test_front_views_are_not_laid_flat(make):
    """The spider drawn from the front (knees up, feet on the ground), the stiff octopus and the
    six-armed person stay upright in the drawing plane; so do an octopus drawn from above,
    whose wavy arms swim rather than stand, and a rabbit, whose ears leave a head on a neck."""
    sketch = make()
    rig = rig_drawing(sketch.image, AnimateOptions(rig={"face_budget": 2000})).rig
    assert rig.morphology == sketch.morphology
    assert not is_top_view(rig.skeleton)
    # Upright, the drawing's height is the character's (a creature laid flat is a third of it).
    assert np.ptp(rig.mesh.vertices[:, 1]) == pytest.approx(AnimateOptions().rig.character_height, rel=1e-3)


def test_crawl_keeps_splayed_feet_on_the_floor_and_lifts_them_a_little(spider_from_above):
    from pipeline.motion import init_motion
    from pipeline.motion.checks import evaluate_init

    rig = spider_from_above.rig
    init = init_motion(rig, "crawl", AnimateOptions(action="crawl"))
    r = evaluate_init(rig, init)
    assert r["penetration"] < 0.01 and r["skate"] < 0.02 and r["seam"] <= 1e-3
    assert r["travel"] > 0.1
    from pipeline.kinematics import pose_numpy

    m = init.motion_params()
    _, G = pose_numpy(rig, m.rot, m.root, m.offsets)
    feet = [j for j, lab in enumerate(rig.skeleton.labels) if lab == "foot"]
    lift = G[:, feet, 1, 3] - rig.skeleton.rest_positions[feet, 1]
    leg = np.median([np.linalg.norm(np.diff(rig.skeleton.rest_positions[c], axis=0), axis=1).sum()
                     for c in leg_chains(rig.skeleton.labels, rig.skeleton.parents)])
    assert lift.max() > 0.03 * leg                 # feet leave the floor in the swing
    assert lift.max() < 0.5 * leg                  # but are not thrown up into the air
