"""Retargeting BVH clips onto rigs: bone names, conventions (scale, up axis, rest pose), limb
trajectories on synthetic and drawn bipeds and quadrupeds, and foot skating after clean-up."""

from pathlib import Path

import numpy as np
import pytest

from pipeline.config import AnimateOptions
from pipeline.errors import InputError
from pipeline.io.bvh import read_bvh
from pipeline.motion import MotionInit, init_motion
from pipeline.motion.body import analyse_body
from pipeline.motion.mocap import retarget
from pipeline.motion.mocap.names import BoneRole, bone_role
from pipeline.motion.mocap.retarget import joint_positions, match_segments
from pipeline.motion.mocap.source import analyse_source, resample
from tools import synthetic_bvh as sb
from tools.synthetic import make_rig

REPO = Path(__file__).resolve().parents[3]
DRAWINGS = Path("/work/shared/data/drawings")
OPTIONS = AnimateOptions.parse({"frames": 49, "fps": 24})
# An end effector (ankle, wrist) relative to its limb's root, in limb lengths, may differ from the
# source's by this much: only bone proportions (a drawn arm with no elbow) and the NURBS fit
# separate them.
TRAJECTORY_TOLERANCE = 0.06


@pytest.mark.parametrize("name, role", [
    ("mixamorig:LeftUpLeg", BoneRole("leg_upper", "left")),
    ("mixamorig:LeftLeg", BoneRole("leg_lower", "left")),
    ("mixamorig:RightForeArm", BoneRole("arm_lower", "right")),
    ("lhumerus", BoneRole("arm_upper", "left")),
    ("rtibia", BoneRole("leg_lower", "right")),
    ("lowerback", BoneRole("spine", "center")),
    ("thigh.L", BoneRole("leg_upper", "left")),
    ("shin.R", BoneRole("leg_lower", "right")),
    ("LeftShin", BoneRole("leg_lower", "left")),           # Rokoko
    ("FrontLeftLeg", BoneRole("leg_lower", "left", "front")),
    ("BackRightUpLeg", BoneRole("leg_upper", "right", "hind")),
    ("HindLeg_L", BoneRole("leg_lower", "left", "hind")),
    ("Tail2", BoneRole("tail", None)),
])
def test_bone_roles_from_names(name, role):
    assert bone_role(name) == role


def _clip(text: str):
    return read_bvh(text.encode())


def test_axes_and_limbs_of_the_conventions():
    mixamo, cmu, quad = (analyse_source(_clip(t)) for t in
                         (sb.mixamo_walk(), sb.cmu_walk(), sb.quadruped_trot_bvh()))
    np.testing.assert_array_equal(mixamo.pose_basis, np.eye(3))
    np.testing.assert_array_equal(cmu.pose_basis, sb.Z_UP.T)    # rows: left, up, forward in file axes
    assert mixamo.leg_length == pytest.approx(82.0)               # cm, hip to ankle
    assert cmu.leg_length == pytest.approx(82.0 / 2.54)
    assert [quad.clip.names[j] for j in quad.limbs_of("tail")[0].joints][0] == "Tail1"
    fronts = sorted((l.side, l.front, quad.clip.names[l.joints[0]]) for l in quad.limbs_of("leg"))
    assert fronts == [("left", False, "LeftUpLeg"), ("left", True, "FrontLeftUpLeg"),
                      ("right", False, "RightUpLeg"), ("right", True, "FrontRightUpLeg")]


def test_conventions_do_not_change_the_result():
    """The same walk in Mixamo's conventions and in CMU's (other names, inches, Z up, A-pose
    rest, ZYX channels) drives the rig the same way."""
    rig = make_rig("biped")
    a = retarget(_clip(sb.mixamo_walk()), rig, OPTIONS).motion_params()
    for other in (sb.cmu_walk(), sb.to_bvh(sb.humanoid_walk(), sb.BLENDER_NAMES, sb.Z_UP, 1.0, "XYZ")):
        b = retarget(_clip(other), rig, OPTIONS).motion_params()
        np.testing.assert_allclose(a.rot, b.rot, atol=2e-3)
        np.testing.assert_allclose(a.root, b.root, atol=1e-3)


def limb_errors(rig, text: str, sheet: Path | None = None) -> dict[str, float]:
    """Per limb: the largest distance over the clip between the rig's end effector and the
    source's, each relative to its limb's root and in its limb's length. ``sheet``: where to
    draw the retargeted motion for a person to look at."""
    clip = _clip(text)
    init = retarget(clip, rig, OPTIONS)
    motion = init.motion_params()
    if sheet is not None:
        from pipeline.motion.sheet import contact_sheet  # noqa: PLC0415

        contact_sheet(rig, motion, sheet, title=sheet.stem, planted=init.contacts.planted,
                      foot_joints=init.contacts.foot_joints)
    P = joint_positions(rig, motion.rot.astype(np.float64), motion.root.astype(np.float64))
    src = analyse_source(clip)
    segments, _ = match_segments(src, analyse_body(rig), rig)
    _, source_pos = resample(src, OPTIONS.frames, OPTIONS.fps)
    rest = rig.skeleton.rest_positions.astype(np.float64)
    out = {}
    for seg in (s for s in segments if s.absolute):
        def length(points):
            return np.linalg.norm(np.diff(points, axis=0), axis=-1).sum()
        mine = (P[:, seg.target[-1]] - P[:, seg.target[0]]) / length(rest[seg.target])
        theirs = (source_pos[:, seg.source[-1]] - source_pos[:, seg.source[0]]) / length(src.rest[seg.source])
        out[seg.name] = float(np.linalg.norm(mine - theirs, axis=-1).max())
    return out


@pytest.mark.parametrize("kind, text, limbs", [
    ("biped", sb.mixamo_walk(), 4),
    ("biped", sb.cmu_walk(), 4),
    ("quadruped", sb.quadruped_trot_bvh(), 4),
])
def test_limbs_follow_the_source_on_synthetic_rigs(kind, text, limbs):
    errors = limb_errors(make_rig(kind), text)
    assert len(errors) == limbs
    assert max(errors.values()) < TRAJECTORY_TOLERANCE, errors


def _drawing_rig(path: Path):
    from pipeline.rigging import rig_from_upload  # noqa: PLC0415

    return rig_from_upload(path, OPTIONS).rig


@pytest.mark.slow
@pytest.mark.parametrize("drawing, text", [
    (REPO / "examples/drawings/kid.png", sb.mixamo_walk()),
    (REPO / "examples/drawings/robot.png", sb.cmu_walk()),
    (DRAWINGS / "char1/texture.png", sb.cmu_walk()),
    (DRAWINGS / "char2/texture.png", sb.mixamo_walk()),
    (DRAWINGS / "char4/texture.png", sb.mixamo_walk()),
    (REPO / "examples/drawings/dog.png", sb.quadruped_trot_bvh()),
    (REPO / "examples/drawings/cat.png", sb.quadruped_trot_bvh()),
])
def test_limbs_follow_the_source_on_drawings(drawing, text, artifacts_dir):
    if not drawing.exists():
        pytest.skip(f"{drawing} is not here")
    rig = _drawing_rig(drawing)
    name = drawing.stem if drawing.stem != "texture" else drawing.parent.name
    errors = limb_errors(rig, text, artifacts_dir / f"mocap_{name}.png")
    legs = [k for k in errors if "leg" in k]
    assert len(legs) >= (4 if rig.morphology == "quadruped" else 2), errors
    assert max(errors.values()) < TRAJECTORY_TOLERANCE, errors


def test_motion_init_contract():
    rig = make_rig("quadruped")
    init = retarget(_clip(sb.quadruped_trot_bvh()), rig, OPTIONS, source_name="trot.bvh")
    assert init.frames == 49 and init.fps == 24 and init.cyclic
    assert init.contacts.foot_joints == analyse_body(rig).contact_joints
    assert init.contacts.planted.shape == (49, 4)
    # a trot: diagonal feet planted together, never all four in the air for long
    planted = init.contacts.planted.mean(0)
    assert (planted > 0.15).all() and (planted < 0.7).all()
    assert init.action.action in ("walk", "run") and "trot.bvh" in init.interpretation
    motion = init.motion_params()
    assert motion.root[-1, 2] - motion.root[0, 2] > 1.0     # it travels forward (+Z), metres
    assert abs(motion.root[-1, 0] - motion.root[0, 0]) < 0.02


def test_short_clip_is_held_and_save_round_trip(tmp_path):
    rig = make_rig("biped")
    options = AnimateOptions.parse({"frames": 96, "fps": 24})   # 4 s of a 2 s clip
    init = retarget(_clip(sb.mixamo_walk()), rig, options)
    rot = init.motion_params().rot
    np.testing.assert_allclose(rot[60], rot[80], atol=0.01)      # held at the last pose
    init.save(tmp_path / "init.npz")
    again = MotionInit.load(tmp_path / "init.npz")
    np.testing.assert_allclose(again.motion_params().rot, rot, atol=1e-6)
    assert again.interpretation == init.interpretation


def test_a_skeleton_with_nothing_to_map_is_refused():
    text = ("HIERARCHY\nROOT Base\n{\n OFFSET 0 0 0\n CHANNELS 6 Xposition Yposition Zposition "
            "Zrotation Xrotation Yrotation\n}\nMOTION\nFrames: 2\nFrame Time: 0.04\n"
            "0 0 0 0 0 0\n0 0 0 5 0 0\n")
    with pytest.raises(InputError) as exc:
        retarget(_clip(text), make_rig("biped"), OPTIONS)
    assert exc.value.code == "motion_unmappable" and exc.value.field == "motion"


@pytest.mark.slow
@pytest.mark.parametrize("kind, text, prompt", [
    ("biped", sb.mixamo_walk(), "a man walking"),
    ("quadruped", sb.quadruped_trot_bvh(), "a dog trotting"),
])
def test_foot_skating_after_clean_up_matches_generated_motion(kind, text, prompt):
    """The optimize stage's physics clean-up leaves retargeted feet sliding no more than 3 mm/s
    (per metre of height) beyond generated motion's on the same rig."""
    from pipeline.metrics import physics_metrics  # noqa: PLC0415
    from pipeline.optimize import optimize_motion  # noqa: PLC0415

    rig = make_rig(kind)
    options = AnimateOptions.parse({"frames": 49, "fps": 24, "optimize": {"iterations": 60}})
    skating = {}
    for source, init in (("mocap", retarget(_clip(text), rig, options)),
                         ("text", init_motion(rig, prompt, options))):
        result = optimize_motion(rig, init, options, prompt=prompt)
        metrics = physics_metrics(rig, result.motion, options.fps, contacts=init.contacts)
        skating[source] = metrics["foot_skating"]
        assert metrics["penetration_max"] < 0.01 and metrics["rom_violation_rate"] == 0.0
    assert skating["mocap"] <= skating["text"] + 0.003, skating


def test_init_stage_retargets_the_jobs_clip(tmp_path):
    import json  # noqa: PLC0415

    from pipeline.stages import prepare_job_dir, run_stage  # noqa: PLC0415

    bvh = tmp_path / "walk.bvh"
    bvh.write_text(sb.cmu_walk())
    job = tmp_path / "job"
    prepare_job_dir(job, REPO / "examples/drawings/kid.png", "sketch", "", OPTIONS, motion=bvh)
    record = json.loads((job / "job.json").read_text())
    assert record["motion"] == "motion.bvh" and len(record["motion_sha256"]) == 64
    run_stage("init", job)
    info = json.loads((job / "init.json").read_text())
    assert info["interpretation"].startswith("motion capture motion.bvh retargeted")
    assert any("+Z up" in note for note in info["notes"])
    init = MotionInit.load(job / "init.npz")
    assert init.frames == OPTIONS.frames and init.contacts.planted.any()


def test_a_tilt_in_the_root_channels_is_taken_out():
    """A Y-up skeleton whose root channels carry a constant quarter turn (a Z-up export) drives
    the rig exactly like the upright file."""
    import copy  # noqa: PLC0415

    rig = make_rig("biped")
    upright = sb.humanoid_walk()
    tilted = copy.deepcopy(upright)
    quarter = sb._rx(np.full(len(upright.rot), np.pi / 2))
    tilted.rot[:, 0] = quarter @ upright.rot[:, 0]
    tilted.root = (quarter @ upright.root[..., None])[..., 0]
    src = analyse_source(_clip(sb.to_bvh(tilted, sb.MIXAMO_NAMES)))
    np.testing.assert_array_equal(src.rest_basis, np.eye(3))
    np.testing.assert_array_equal(src.pose_basis, [[1, 0, 0], [0, 0, 1], [0, -1, 0]])
    a = retarget(_clip(sb.to_bvh(upright, sb.MIXAMO_NAMES)), rig, OPTIONS).motion_params()
    b = retarget(_clip(sb.to_bvh(tilted, sb.MIXAMO_NAMES)), rig, OPTIONS).motion_params()
    np.testing.assert_allclose(a.rot, b.rot, atol=1e-5)
    np.testing.assert_allclose(a.root, b.root, atol=1e-5)


def test_names_that_say_nothing_fall_back_on_the_shape():
    import re  # noqa: PLC0415

    numbers = iter(range(1000))
    text = re.sub(r"(ROOT|JOINT) (\S+)", lambda m: f"{m.group(1)} bone{next(numbers)}", sb.mixamo_walk())
    src = analyse_source(_clip(text))
    assert sorted((l.kind, l.side) for l in src.limbs) == [
        ("arm", "left"), ("arm", "right"), ("leg", "left"), ("leg", "right")]
    np.testing.assert_array_equal(src.pose_basis, np.eye(3))
    init = retarget(_clip(text), make_rig("biped"), OPTIONS)
    assert init.motion_params().root[-1, 2] > 0.2          # still walks forward


def test_across_body_plans():
    """A walk on four legs takes its front legs from the arms; a trot on two, its legs from the
    hind legs and its arms from the front legs; what has no counterpart is said."""
    quad, biped = make_rig("quadruped"), make_rig("biped")
    walk, trot = analyse_source(_clip(sb.mixamo_walk())), analyse_source(_clip(sb.quadruped_trot_bvh()))

    def sources(src, rig):
        segments, notes = match_segments(src, analyse_body(rig), rig)
        return {s.name: src.clip.names[s.source[0]] for s in segments}, notes

    on_quad, notes = sources(walk, quad)
    assert on_quad["left front leg"] == "mixamorig:LeftArm" and on_quad["left leg"] == "mixamorig:LeftUpLeg"
    assert notes == ["the motion has no tail: it follows the body"]
    on_biped, notes = sources(trot, biped)
    assert on_biped["left leg"] == "LeftUpLeg" and on_biped["right arm"] == "FrontRightUpLeg"
    assert notes == []
