"""The optimisation loop with guidance `none`: physics-only refinement must clean skating,
penetration and jitter without flattening the motion, ground the body exactly, keep a jump in the
air, be deterministic, report progress and honour the ablation switches."""

import math

import numpy as np
import pytest

from pipeline.config import AnimateOptions
from pipeline.metrics import physics_metrics
from pipeline.optimize import ground_vertex_subset, lr_factor, optimize_motion, ramp
from tools.synthetic import make_rig, random_rig
from pipeline.motion.init import init_motion
from tests.pipeline.physics.motions import jump, walk, with_artefacts

FRAMES = 32


@pytest.fixture(scope="module")
def biped():
    return make_rig("biped")


@pytest.fixture(scope="module")
def walk_runs(biped):
    """The procedural walk, sunk into the floor, shaken and with mismatched travel, refined."""
    options = AnimateOptions(frames=FRAMES)
    init = with_artefacts(init_motion(biped, "a person walking", options), biped)
    full = optimize_motion(biped, init, options)
    bare = optimize_motion(biped, init, options.with_updates(no_physics=True))
    metrics = {name: physics_metrics(biped, m, 24, init.contacts, cyclic=True)
               for name, m in (("init", init.motion_params()), ("full", full.motion), ("bare", bare.motion))}
    return init, full, bare, metrics


def test_ramp_and_learning_rate_schedule():
    sched = {"smooth": (0.5, 1.0)}
    assert ramp(sched, "smooth", 0.0) == 0.5 and ramp(sched, "smooth", 0.5) == 0.75
    assert ramp(sched, "smooth", 2.0) == 1.0 and ramp(sched, "rom", 0.3) == 1.0
    assert lr_factor(0, 100) == pytest.approx(0.1)                 # warm-up
    assert lr_factor(9, 100) == pytest.approx(0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi * 9 / 99)))
    assert lr_factor(99, 100) == pytest.approx(0.1)                # cosine floor


def test_ground_subset(biped):
    assert len(ground_vertex_subset(biped)) == len(biped.mesh.vertices)
    rig = random_rig(12, 6000, seed=3)
    sub = ground_vertex_subset(rig, budget=1000)
    assert len(sub) <= 1000 and np.all(np.diff(sub) > 0)
    np.testing.assert_array_equal(sub, ground_vertex_subset(rig, budget=1000))
    assert int(np.argmin(rig.mesh.vertices[:, 1])) in set(sub.tolist())


def test_physics_refinement_cleans_artefacts(walk_runs):
    _, _, _, m = walk_runs
    init, full = m["init"], m["full"]
    assert full["foot_skating"] < 0.2 * init["foot_skating"]
    assert init["penetration_max"] > 0.015 and full["penetration_max"] == 0.0
    assert full["floating"] < 1e-4                                 # lowest vertex on the floor
    assert full["jitter"] < init["jitter"]
    assert full["loop_seam_error"] < 0.01 < init["loop_seam_error"]
    assert full["rom_violation_rate"] == 0.0
    assert full["bone_length_error_max"] < 0.05                    # offsets stay small


def test_no_physics_ablation_is_worse(walk_runs):
    _, _, _, m = walk_runs
    for key in ("foot_skating", "penetration_max", "jitter"):
        assert m["bare"][key] > m["full"][key], key


def test_motion_is_not_flattened(walk_runs, biped):
    init, full, _, _ = walk_runs
    rot0 = init.motion_params().rot
    legs = [j for j, l in enumerate(biped.skeleton.labels) if l == "leg_upper"]
    swing0 = np.ptp(rot0[:, legs, 0], axis=0)
    swing1 = np.ptp(full.motion.rot[:, legs, 0], axis=0)
    assert np.all(swing1 > 0.7 * swing0)
    assert np.corrcoef(rot0[:, legs[0], 0], full.motion.rot[:, legs[0], 0])[0, 1] > 0.95


def test_history_and_result(walk_runs):
    _, full, bare, _ = walk_runs
    assert 0 < full.iterations <= AnimateOptions().optimize.iterations
    assert len(full.history["total"]) == full.iterations
    for term in ("contact", "floor", "cyclic"):
        assert full.history[term][-1] < 0.1 * full.history[term][0], term
    assert {"smooth", "rom", "cyclic", "ground", "floor", "contact", "offset", "prior"} <= set(full.history)
    assert "smooth" not in bare.history and "prior" in bare.history
    assert bare.iterations < AnimateOptions().optimize.iterations     # nothing to do: early stop
    assert full.motion.rot.shape == (FRAMES, 17, 3) and full.motion.offsets.shape == (FRAMES, 17, 3)


def test_jump_stays_in_the_air(biped):
    init = jump(biped)
    res = optimize_motion(biped, init, AnimateOptions(optimize={"iterations": 80}))
    m = physics_metrics(biped, res.motion, 24, init.contacts)
    root0 = init.motion_params().root
    assert res.motion.root[:, 1].max() > 0.8 * root0[:, 1].max()
    assert m["penetration_max"] == 0.0 and m["floating"] < 1e-4
    frames = np.arange(48)
    assert res.motion.root[(frames >= 21) & (frames <= 27), 1].min() > 0.15 * biped.mesh.height


def test_deterministic_progress_and_rest_start(biped):
    init = walk(biped, frames=16, num_ctrl=8)
    options = AnimateOptions(frames=16, optimize={"iterations": 12}, no_motion_init=True, seed=7)
    calls = []
    a = optimize_motion(biped, init, options, progress=lambda f, msg="": calls.append(f))
    b = optimize_motion(biped, init, options)
    np.testing.assert_array_equal(a.motion.rot, b.motion.rot)
    np.testing.assert_array_equal(a.motion.root, b.motion.root)
    assert len(calls) >= a.iterations and calls[-1] == 1.0 and calls == sorted(calls)
    # from the rest pose nothing pulls the joints away: the character stands still, feet on the floor
    assert np.abs(a.motion.rot).max() < 0.05
    m = physics_metrics(biped, a.motion, 24)
    assert m["penetration_max"] == 0.0 and m["floating"] < 1e-4


def test_flying_body_may_hover():
    rig = make_rig("flying")
    init = walk(rig, frames=16, num_ctrl=8, sink=-0.2, wobble=0.0)   # lifted 0.2 H above the floor
    res = optimize_motion(rig, init, AnimateOptions(frames=16, optimize={"iterations": 10}))
    m = physics_metrics(rig, res.motion, 24)
    assert m["penetration_max"] == 0.0
    assert res.motion.root[:, 1].min() > 0.1 * rig.mesh.height      # not pulled down to the ground
