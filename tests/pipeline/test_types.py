"""Validation of the data model: every violation is an InputError naming the problem."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.config import AnimateOptions
from pipeline.errors import InputError
from tools.synthetic import make_rig
from pipeline.types import Mesh, MotionParams, Rig, Skeleton, normalise_skin

TRI = dict(vertices=np.eye(3), faces=[[0, 1, 2]])


def test_skeleton_offsets_are_bone_vectors():
    s = Skeleton(["a", "b", "c"], [-1, 0, 1], [[0, 1, 0], [0, 2, 0], [1, 2, 0]])
    assert np.allclose(s.rest_offsets, [[0, 1, 0], [0, 1, 0], [1, 0, 0]])
    assert s.depth().tolist() == [0, 1, 2]


@pytest.mark.parametrize("parents, fragment", [
    ([-1, 2, 0], "topological"), ([0, -1, 0], "root"), ([-1, -1, 0], "topological")])
def test_skeleton_rejects_bad_parents(parents, fragment):
    with pytest.raises(InputError) as e:
        Skeleton(["a", "b", "c"], parents, np.zeros((3, 3)))
    assert e.value.code == "invalid_rig" and fragment in e.value.message


def test_skeleton_rejects_nan_and_duplicate_names():
    with pytest.raises(InputError, match="NaN"):
        Skeleton(["a", "b"], [-1, 0], [[0, 0, 0], [np.nan, 0, 0]])
    with pytest.raises(InputError, match="unique"):
        Skeleton(["a", "a"], [-1, 0], np.zeros((2, 3)))
    with pytest.raises(InputError, match="label"):
        Skeleton(["a", "b"], [-1, 0], np.zeros((2, 3)), labels=["root", "tentacle"])


def test_mesh_validation():
    with pytest.raises(InputError) as e:
        Mesh(np.eye(3), [[0, 1, 3]])
    assert e.value.code == "invalid_mesh" and "out of range" in e.value.message
    with pytest.raises(InputError, match="NaN"):
        Mesh(np.array([[0, 0, 0], [1, 0, 0], [0, np.inf, 0]]), [[0, 1, 2]])
    assert Mesh(**TRI).height == pytest.approx(1.0)


def test_skin_weights_are_normalised_top4_and_validated():
    idx, w = normalise_skin(np.array([[0, 1, 2, 3, 4]]), np.array([[1.0, 2.0, 3.0, 4.0, 10.0]]), 5)
    assert sorted(idx[0].tolist()) == [1, 2, 3, 4]
    assert np.allclose(np.sort(w[0]), np.array([2, 3, 4, 10]) / 19)
    with pytest.raises(InputError, match="non-negative"):
        normalise_skin(np.array([[0, 1]]), np.array([[1.0, -0.5]]), 2)
    with pytest.raises(InputError, match="out of range"):
        normalise_skin(np.array([[0, 7]]), np.array([[0.5, 0.5]]), 2)
    with pytest.raises(InputError, match="no skinning weight"):
        normalise_skin(np.array([[0, 1]]), np.array([[0.0, 0.0]]), 2)


def test_rig_defaults_inverse_bind_to_rest_translation():
    rig = make_rig("biped")
    x = rig.skeleton.rest_positions
    assert np.allclose(rig.inverse_bind[:, :3, 3], -x)
    assert np.allclose(rig.inverse_bind[:, :3, :3], np.eye(3))
    assert np.allclose(rig.skin_weights.sum(1), 1.0, atol=1e-6)


def test_rig_rejects_mismatched_skin():
    rig = make_rig("non-living")
    with pytest.raises(InputError, match="skin rows"):
        Rig(rig.mesh, rig.skeleton, rig.skin_indices[:-1], rig.skin_weights[:-1])


def test_motion_params_shapes():
    with pytest.raises(InputError):
        MotionParams(np.zeros((4, 3, 3)), np.zeros((5, 3)), np.zeros((4, 3, 3)))
    m = MotionParams.rest(6, 3)
    assert m.rot.shape == (6, 3, 3) and m.num_frames == 6


def test_symmetric_pairs_of_biped():
    s = make_rig("biped").skeleton
    pairs = {(s.names[l], s.names[r]) for l, r in s.symmetric_pairs()}
    assert ("left_knee", "right_knee") in pairs and ("left_hand", "right_hand") in pairs
    assert len(pairs) == 6


def test_options_reject_unknown_and_out_of_range():
    with pytest.raises(InputError) as e:
        AnimateOptions.parse({"frames": 4})
    assert e.value.code == "invalid_options" and e.value.field == "options.frames"
    with pytest.raises(InputError) as e:
        AnimateOptions.parse('{"colour": "red"}')
    assert e.value.field == "options.colour"
    assert AnimateOptions.parse({"fps": 30}).fps == 30
