"""Morphology from skeleton structure, with confidence and the options override."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.config import AnimateOptions
from pipeline.rigging.drawing import rig_drawing
from pipeline.rigging.morphology import classify_morphology, morphology_features
from pipeline.synthetic import make_rig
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
