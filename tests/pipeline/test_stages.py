"""Stage orchestration: skipping done stages, invalidation, the prompt's say on the body class."""

from __future__ import annotations

import json

import pytest

from pipeline.config import AnimateOptions
from pipeline.io.gltf_export import export_glb
from pipeline.stages import (_morphology_from_prompt, prepare_job_dir, run_stage, stage_is_done,
                             stage_record)
from tools.synthetic import make_rig
from pipeline.types import Rig, Skeleton


def _uncertain(kind: str, confidence: float, morphology: str | None = None) -> Rig:
    """A synthetic rig with unlabelled, unnamed joints (as a drawing's skeleton starts out)."""
    r = make_rig(kind)
    s = r.skeleton
    bare = Skeleton([f"j{i}" for i in range(s.num_joints)], s.parents, s.rest_positions)
    return Rig(r.mesh, bare, r.skin_indices, r.skin_weights, morphology=morphology or r.morphology,
               morphology_confidence=confidence)


def test_prompt_subject_settles_an_uncertain_body_class():
    rig, note = _morphology_from_prompt(_uncertain("aquatic", 0.5), "a whale swimming", AnimateOptions())
    assert rig.morphology == "aquatic" and note is None             # agrees: nothing to say
    rig, note = _morphology_from_prompt(_uncertain("flying", 0.5, "biped"), "a bird flapping its wings",
                                        AnimateOptions())
    assert rig.morphology == "flying" and "biped (0.50)" in note
    assert rig.skeleton.labels.count("wing") == 6                    # limbs relabelled for flight
    # A drawing's rig is named after its labels: those names are not evidence, and the arms of
    # a bird first read as a person's are relabelled (and renamed) as wings too.
    from pipeline.rigging.assemble import joint_names
    from pipeline.rigging.labels import label_skeleton

    bare = _uncertain("flying", 0.5, "biped")
    as_biped = label_skeleton(bare.skeleton, morphology="biped")
    named = Skeleton(joint_names(as_biped.labels, as_biped.sides), as_biped.parents,
                     as_biped.rest_positions, as_biped.labels, as_biped.sides)
    assert "wing" not in named.labels
    drawn = Rig(bare.mesh, named, bare.skin_indices, bare.skin_weights, morphology="biped",
                morphology_confidence=0.5)
    rig, note = _morphology_from_prompt(drawn, "a bird flapping its wings", AnimateOptions())
    assert rig.skeleton.labels.count("wing") == 6
    assert all(n.endswith(("wing", "wing_2", "wing_3")) for n, l in zip(rig.skeleton.names, rig.skeleton.labels)
               if l == "wing")
    rig, note = _morphology_from_prompt(_uncertain("biped", 0.9), "a dog running", AnimateOptions())
    assert rig.morphology == "biped" and note is None                # confident drawing wins
    rig, note = _morphology_from_prompt(_uncertain("biped", 0.9), "a dog running",
                                        AnimateOptions(morphology="quadruped"))
    assert (rig.morphology, rig.morphology_confidence, note) == ("quadruped", 1.0, None)


@pytest.mark.slow
def test_done_stage_is_skipped_and_changed_inputs_rerun_it(tmp_path):
    glb = tmp_path / "dog.glb"
    export_glb(make_rig("quadruped"), glb)
    job = tmp_path / "job"
    opts = AnimateOptions.parse({"frames": 12})
    prepare_job_dir(job, glb, "mesh", "a dog walking", opts)
    assert not stage_is_done("init", job)
    first = run_stage("init", job)
    assert stage_is_done("init", job) and set(first) >= {"rig.glb", "init.npz", "init.json"}
    stamp = (job / "init.npz").stat().st_mtime_ns
    seen = []
    assert run_stage("init", job, lambda f, m="": seen.append(m)) == first
    assert seen == ["already done"] and (job / "init.npz").stat().st_mtime_ns == stamp
    assert json.loads((job / "init.json").read_text())["action"] == "walk"
    import pipeline

    real = pipeline.__version__
    try:                                                              # another release: stale too
        pipeline.__version__ = real + ".post1"
        assert not stage_is_done("init", job)
    finally:
        pipeline.__version__ = real
    assert stage_is_done("init", job)
    prepare_job_dir(job, glb, "mesh", "a dog jumping", opts)       # new prompt: init is stale
    assert not stage_is_done("init", job)
    run_stage("init", job)
    assert json.loads((job / "init.json").read_text())["action"] == "jump"
    assert stage_record("init", job)["seconds"] > 0
    (job / "init.npz").unlink()                                      # a lost output: not done
    assert not stage_is_done("init", job)
    with pytest.raises(FileNotFoundError, match="needs init.npz"):
        run_stage("optimize", job)


def test_the_stages_read_the_upload_under_the_limits_in_job_json(tmp_path):
    from pipeline.errors import InputError
    from pipeline.io.limits import InputLimits
    from pipeline.stages import job_limits

    glb = tmp_path / "dog.glb"
    rig = make_rig("quadruped")
    export_glb(rig, glb)
    vertices = len(rig.mesh.vertices)
    opts = AnimateOptions.parse({"frames": 8})
    tight = tmp_path / "tight"
    prepare_job_dir(tight, glb, "mesh", "a dog walking", opts, limits=InputLimits(max_vertices=100))
    with pytest.raises(InputError) as err:
        run_stage("init", tight)
    assert err.value.code == "mesh_too_large"
    assert f"{vertices} vertices" in err.value.message and "the limit is 100 vertices" in err.value.message
    exact = tmp_path / "exact"
    prepare_job_dir(exact, glb, "mesh", "a dog walking", opts, limits=InputLimits(max_vertices=vertices))
    assert "rig.glb" in run_stage("init", exact)
    job = json.loads((exact / "job.json").read_text())
    assert job_limits(job).max_vertices == vertices
    del job["limits"]  # a job folder written before the limits were carried: the defaults
    assert job_limits(job) == InputLimits()


def test_the_input_thumbnail_is_the_drawing_scaled_down_with_its_aspect_kept():
    import numpy as np

    from pipeline.stages import INPUT_THUMBNAIL_SIDE, _thumbnail

    # 800 × 400: four 200-px columns of flat colours; scaled 1/5 they stay flat, 40 px wide.
    colours = np.array([[250, 10, 10], [10, 250, 10], [10, 10, 250], [200, 200, 40]], np.uint8)
    image = np.repeat(np.repeat(colours[None], 400, 0), 200, 1)                  # (400, 800, 3)
    small = _thumbnail(image)
    assert small.shape == (INPUT_THUMBNAIL_SIDE // 2, INPUT_THUMBNAIL_SIDE, 3) == (80, 160, 3)
    for k, colour in enumerate(colours):
        np.testing.assert_array_equal(small[:, 40 * k:40 * k + 40], np.broadcast_to(colour, (80, 40, 3)))
    tiny = np.zeros((50, 30, 3), np.uint8)
    assert _thumbnail(tiny).shape == (50, 30, 3)                                  # never made larger
