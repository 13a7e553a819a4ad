"""The checks of the issue, with values, on the synthetic rigs of every morphology."""

import numpy as np
import pytest
import torch

from pipeline.config import AnimateOptions
from pipeline.kinematics import pose_numpy
from pipeline.motion import init_motion
from pipeline.motion.body import analyse_body
from pipeline.motion.checks import antiphase_error, evaluate_init, seam_error
from pipeline.motion.library import gait_wave, swing_bump
from pipeline.motion.prompt import ACTIONS
from tools.synthetic import make_rig

KINDS = ("biped", "quadruped", "flying", "aquatic", "non-living", "many-limbed")


@pytest.fixture(scope="module")
def rigs():
    return {k: make_rig(k) for k in KINDS}


def _init(rig, action, **opts):
    return init_motion(rig, action, AnimateOptions(action=action, **opts))


@pytest.mark.parametrize("kind", ["biped", "quadruped"])
@pytest.mark.parametrize("action", ["walk", "run"])
def test_gait_checks(rigs, kind, action):
    rig = rigs[kind]
    init = _init(rig, action)
    r = evaluate_init(rig, init)
    assert init.action.action == action and init.cyclic
    assert r["antiphase"] <= 0.10                 # left/right legs half a cycle apart
    assert r["skate"] < 0.02                      # planted feet: < 2 % of leg length per frame
    assert r["rom"] <= 1.0
    assert r["ground0"] <= 0.01                   # lowest vertex of frame 0 on y = 0
    assert r["seam"] <= 1e-3                      # pose and velocity loop
    assert r["travel"] > 0.3                      # it goes somewhere, forwards
    m = init.motion_params()
    assert m.root[-1, 2] > m.root[0, 2] + 0.3


def test_quadruped_gait_patterns(rigs):
    """Walk = lateral sequence (LH, LF, RH, RF a quarter cycle apart), run = trot (diagonals)."""
    rig = rigs["quadruped"]
    body = analyse_body(rig)
    legs = {(l.side, l.front): l.joints[0] for l in body.legs}
    for action, expected in (("walk", {("left", True): 0.25, ("right", False): 0.5, ("right", True): 0.75}),
                             ("run", {("left", True): 0.5, ("right", False): 0.5, ("right", True): 0.0})):
        init = _init(rig, action)
        rot = init.motion_params().rot[:, :, 0]
        ref = rot[:, legs[("left", False)]]
        n = 2 if action == "walk" else 3            # whole cycles in 48 frames at 24 fps
        period = 47 / n
        for key, frac in expected.items():
            sig = rot[:, legs[key]]
            a, b = ref[:-1] - ref[:-1].mean(), sig[:-1] - sig[:-1].mean()
            lag = int(np.argmax([np.dot(a, np.roll(b, -k)) for k in range(47)])) % period
            # the lag of the other leg behind the left hind leg, as a fraction of the cycle
            got = (-lag / period) % 1.0
            assert min(abs(got - frac), 1 - abs(got - frac)) < 0.06, (action, key, got)


def test_arms_swing_against_legs(rigs):
    rig = rigs["biped"]
    names = rig.skeleton.names
    rot = _init(rig, "walk").motion_params().rot
    hip, shoulder = rot[:, names.index("left_hip"), 0], rot[:, names.index("left_shoulder"), 0]
    assert np.corrcoef(hip, shoulder)[0, 1] < -0.8
    pelvis, chest = rot[:, 0, 1], rot[:, names.index("chest"), 1]
    assert np.corrcoef(pelvis, chest)[0, 1] < -0.9      # pelvis–spine counter-rotation


@pytest.mark.parametrize("kind", KINDS)
def test_every_action_on_every_body(rigs, kind):
    rig = rigs[kind]
    for action in ACTIONS:
        init = _init(rig, action)
        r = evaluate_init(rig, init)
        assert r["rom"] <= 1.0, (action, r)
        assert r["ground0"] <= 0.01, (action, r)
        assert r["penetration"] <= 0.03, (action, r)
        if init.cyclic:
            assert r["seam"] <= 1e-3, (action, r)
        if init.action.action in ("walk", "run", "crawl", "hop", "idle", "dance", "wave", "nod", "kick", "punch"):
            assert r["skate"] < 0.025, (action, r)
        rot = init.motion_params().rot
        assert np.abs(np.diff(rot, axis=0)).max() < 0.6, action   # no jumps between frames
        assert np.abs(rot).max() > 0.02, action                   # it moves


def test_unlabelled_rig_still_moves():
    """A rig whose joints are all labelled 'other' gets a feasible, moving, grounded motion."""
    from tools.synthetic import random_rig

    rig = random_rig(12, 300)
    for action in ("walk", "wave", "idle"):
        init = init_motion(rig, action, AnimateOptions(action=action))
        r = evaluate_init(rig, init)
        assert init.action.action in ("sway", "idle") and r["rom"] <= 1.0 and r["ground0"] <= 0.01
        assert np.abs(init.motion_params().rot).max() > 0.02


def test_feasibility_notes(rigs):
    fish = _init(rigs["aquatic"], "walk")
    assert fish.action.action == "swim" and fish.requested_action == "walk"
    assert any("swim" in n for n in fish.notes)
    lamp = _init(rigs["non-living"], "wave")
    assert lamp.action.action == "sway" and any("sway" in n for n in lamp.notes)
    dog = _init(rigs["quadruped"], "wave")          # a dog waves a front paw
    body = analyse_body(rigs["quadruped"])
    paw = [l for l in body.legs if l.front and l.sign < 0][0]
    rot = dog.motion_params().rot
    assert rot[:, paw.joints[0], 0].mean() < -0.8    # raised forwards
    col = dog.contacts.foot_joints.index(paw.end)
    # the paw leaves the ground after the first frame and is back on it at the last (the wave
    # rises from and returns to rest); the other three stay planted throughout
    assert not dog.contacts.planted[1:-1, col].any() and dog.contacts.planted[[0, -1], col].all()
    assert dog.contacts.planted[:, [c for c in range(4) if c != col]].all()
    bird_walk, bird_fly = _init(rigs["flying"], "walk"), _init(rigs["flying"], "fly")
    assert bird_walk.action.action == "walk" and bird_fly.action.action == "fly"
    bird_body = analyse_body(rigs["flying"])
    wing = bird_body.limbs_of("wing")[0].joints[0]
    assert np.ptp(bird_fly.motion_params().rot[:, wing, 2]) > 1.0     # flaps
    assert np.ptp(bird_walk.motion_params().rot[:, wing, 2]) < 0.05   # folded while walking


@pytest.mark.parametrize("kind", ["biped", "biped-arms-out"])
def test_a_wave_holds_each_hand_up_beside_its_shoulder_however_the_arms_rest(kind):
    """Both hands held up beside their shoulders and swung side to side, for arms drawn hanging
    and arms drawn held out level (a fixed swing from the rest pose once carried those over the
    head, across the body's midline)."""
    from pipeline.motion.library.contacts import joint_positions
    from pipeline.motion.library.reach import limb_reach

    rig = make_rig(kind)
    body = analyse_body(rig)
    init = init_motion(rig, "waving both arms", AnimateOptions(frames=48))
    assert init.action.action == "wave"
    P = joint_positions(body, init.motion_params().rot)                    # (T, J, 3)
    held = slice(12, 36)                                                   # raised from 15 % to 85 %
    for arm in body.arms:
        reach = limb_reach(body, arm)
        hand, shoulder = P[held, arm.end], P[held, arm.joints[0]]
        assert (hand[:, 1] - shoulder[:, 1]).min() > 0.5 * reach          # held up
        out = arm.sign * hand[:, 0]                                        # towards its own side
        assert out.min() > arm.sign * shoulder[0, 0] - 0.15 * reach > 0    # beside, never across
        assert np.ptp(hand[:, 0]) > 0.3 * reach                            # and waving
    for frame in (0, -1):                                                  # from and back to rest
        assert np.abs(init.motion_params().rot[frame][[a.joints[0] for a in body.arms]]).max() < 0.05


def test_root_travel_scales_with_the_body():
    """Travel is derived from the feet, so a character twice as tall strides twice as far."""
    small, big = make_rig("biped", height=1.0), make_rig("biped", height=2.0)
    a, b = evaluate_init(small, _init(small, "walk")), evaluate_init(big, _init(big, "walk"))
    assert b["travel"] == pytest.approx(2 * a["travel"], rel=0.03)
    assert b["skate"] < 0.02


def test_speed_and_intensity_scale_frequency_and_amplitude(rigs):
    rig = rigs["biped"]
    hip = rig.skeleton.names.index("left_hip")
    base = _init(rig, "walk").motion_params().rot[:, hip, 0]
    fast = init_motion(rig, "walk quickly", AnimateOptions(action="walk")).motion_params().rot[:, hip, 0]
    big = init_motion(rig, "walk energetically", AnimateOptions(action="walk")).motion_params().rot[:, hip, 0]
    cycles = lambda x: int(np.argmax(np.abs(np.fft.rfft(x[:-1] - x[:-1].mean()))[1:]) + 1)  # noqa: E731
    assert (cycles(base), cycles(fast)) == (2, 3)
    assert np.ptp(big) == pytest.approx(1.3 * np.ptp(base), rel=0.1)


def test_backwards_and_turning(rigs):
    rig = rigs["biped"]
    back = init_motion(rig, "walk backwards", AnimateOptions()).motion_params()
    assert back.root[-1, 2] < back.root[0, 2] - 0.3
    circle = init_motion(rig, "walking in a circle", AnimateOptions())
    m = circle.motion_params()
    assert not circle.cyclic
    assert m.rot[-1, 0, 1] - m.rot[0, 0, 1] == pytest.approx(2 * np.pi, abs=0.05)
    assert np.linalg.norm(m.root[-1, [0, 2]] - m.root[0, [0, 2]]) < 0.5 * np.ptp(m.root[:, 2])
    assert evaluate_init(rig, circle)["skate"] < 0.02
    turn = init_motion(rig, "walking and turning left", AnimateOptions())
    assert turn.motion_params().rot[-1, 0, 1] == pytest.approx(np.pi / 2, abs=0.1)   # ± pelvis sway
    assert evaluate_init(rig, turn)["skate"] < 0.02


def test_transient_actions_have_phases(rigs):
    rig = rigs["biped"]
    m = _init(rig, "jump").motion_params()
    y = m.root[:, 1]
    t_min, t_max = int(np.argmin(y[:24])), int(np.argmax(y))
    assert y[t_min] < -0.02 and t_min < t_max          # anticipation crouch, then take-off
    assert y[t_max] > 0.2                              # a real jump (0.3 × height at intensity 1)
    assert y[-1] == pytest.approx(0.0, abs=0.01)       # recovered
    names = rig.skeleton.names
    kick = _init(rig, "kick")
    hip = kick.motion_params().rot[:, names.index("right_hip"), 0]
    assert hip.max() > 0.3 and hip.min() < -1.0 and np.argmax(hip) < np.argmin(hip)   # wind-up, strike
    col = kick.contacts.foot_joints.index(names.index("right_foot"))
    assert kick.contacts.planted[:, 1 - col].all() and not kick.contacts.planted[24, col]


def test_rest_pose_ablation(rigs):
    rig = rigs["quadruped"]
    init = init_motion(rig, "a dog running", AnimateOptions(no_motion_init=True, frames=30, fps=30))
    rot, root = init.nurbs.evaluate(30)
    assert rot.shape == (30, rig.skeleton.num_joints, 3) and float(rot.abs().max()) == 0.0
    assert float(root.abs().max()) == 0.0
    verts, _ = pose_numpy(rig, rot.numpy(), root.numpy(), np.zeros(rot.shape))
    assert abs(verts[0, :, 1].min()) < 1e-6
    assert init.action.action == "run" and any("rest pose" in n for n in init.notes)


@pytest.mark.parametrize("frames,fps", [(8, 24), (30, 30), (120, 60)])
def test_frames_and_fps(rigs, frames, fps):
    init = init_motion(rigs["biped"], "a man walking", AnimateOptions(frames=frames, fps=fps))
    m = init.motion_params()
    assert m.rot.shape[0] == frames and init.fps == fps and init.contacts.planted.shape[0] == frames
    assert seam_error(m.rot) <= 1e-3
    assert init.nurbs.num_ctrl <= frames


def test_contact_weights(rigs):
    rig = rigs["biped"]
    init = _init(rig, "walk")
    W = init.nurbs.rot_weights.numpy()
    names = rig.skeleton.names
    knee = names.index("left_knee")
    assert set(np.unique(W[knee])) == {1.0, 5.0}          # w ≫ 1 in contact, 1 in swing
    assert np.all(W[names.index("spine")] == 2.0)          # moderate on the torso
    assert np.all(W[names.index("left_elbow")] == 1.0)


def test_antiphase_error_on_known_signals():
    t = np.arange(49)
    a = np.sin(2 * np.pi * 2 * t / 48)
    assert antiphase_error(a, -a, 2) == pytest.approx(0.0, abs=1e-9)
    assert antiphase_error(a, a, 2) == pytest.approx(1.0)


def test_waveforms():
    u = np.linspace(0, 2, 801)
    g = gait_wave(u, 0.6)
    stance = np.mod(u, 1) < 0.6
    du = u[1] - u[0]
    v = np.gradient(g, du)
    assert np.allclose(v[(np.mod(u, 1) > 0.02) & (np.mod(u, 1) < 0.58)], -2 / 0.6, atol=1e-6)
    assert np.abs(np.diff(v)).max() < 0.5          # C¹: no velocity jumps at the junctions
    b = swing_bump(u, 0.6)
    assert np.all(b[stance] == 0) and b.max() == pytest.approx(1.0, abs=1e-3)


def test_wing_flap_stays_straight_and_clear_of_the_body(rigs):
    """The wing chord (shoulder → tip) swings about ±40–50° around a little above horizontal; the
    tip never crosses the body's mid-plane nor drops below the tucked feet."""
    rig = rigs["flying"]
    init = _init(rig, "fly")
    m = init.motion_params()
    _, G = pose_numpy(rig, m.rot, m.root, m.offsets)
    joints = G[:, :, :3, 3]
    feet = joints[:, analyse_body(rig).contact_joints, 1].min(1)
    for wing in analyse_body(rig).limbs_of("wing"):
        chord = joints[:, wing.end] - joints[:, wing.joints[0]]
        angle = np.degrees(np.arctan2(chord[:, 1], np.abs(chord[:, 0])))
        assert 40.0 <= np.ptp(angle) / 2 <= 60.0
        assert -35.0 <= angle.min() and angle.max() <= 70.0    # the downstroke stays short
        side = np.sign(joints[:, wing.end, 0] - joints[:, 0, 0])
        assert np.all(side == wing.sign)
        assert np.all(joints[:, wing.end, 1] > feet)
        tip_rot = m.rot[:, wing.joints[1:], 2] * wing.sign        # distal joints bend gently
        assert np.abs(tip_rot).max() < 0.35


def test_swim_is_a_travelling_body_wave(rigs):
    """Tail tip swings 0.15–0.25 body length (peak to peak), the head little, and the wave lags
    from the root to the tail tip."""
    rig = rigs["aquatic"]
    init = _init(rig, "swim")
    m = init.motion_params()
    _, G = pose_numpy(rig, m.rot, m.root, m.offsets)
    joints = G[:, :, :3, 3]
    body = analyse_body(rig)
    tail = body.limbs_of("tail")[0]
    length = np.ptp(rig.mesh.vertices[:, 2])
    tip = joints[:, tail.end, 0] - joints[:, 0, 0]
    head = joints[:, body.head[0], 0] - joints[:, 0, 0]
    assert 0.15 <= np.ptp(tip) / length <= 0.25
    assert np.ptp(head) < 0.3 * np.ptp(tip)
    first, last = m.rot[:-1, tail.joints[0], 1], m.rot[:-1, tail.joints[-1], 1]
    lag = np.argmax([np.dot(first, np.roll(last, -k)) for k in range(len(first))])
    assert 0 < lag < len(first) / init.action.speed / 2          # the tail follows, not leads


def test_a_whale_beats_its_tail_up_and_down(rigs):
    """The same travelling wave in pitch for a cetacean: the tail tip moves vertically about as
    far as a fish's moves sideways, and hardly sideways at all."""
    rig = rigs["aquatic"]
    init = init_motion(rig, "a whale swimming", AnimateOptions(action="swim"))
    assert init.action.stroke == "vertical"
    m = init.motion_params()
    _, G = pose_numpy(rig, m.rot, m.root, m.offsets)
    joints = G[:, :, :3, 3]
    tail = analyse_body(rig).limbs_of("tail")[0]
    length = np.ptp(rig.mesh.vertices[:, 2])
    up = joints[:, tail.end, 1] - joints[:, 0, 1]
    side = joints[:, tail.end, 0] - joints[:, 0, 0]
    assert 0.15 <= np.ptp(up) / length <= 0.3
    assert np.ptp(side) < 0.02 * length


def test_hop_lifts_the_whole_object(rigs):
    """A lamp's hop clears the ground by 0.15–0.3 of its height, after a crouch of its chain."""
    rig = rigs["non-living"]
    init = _init(rig, "hop")
    m = init.motion_params()
    verts, _ = pose_numpy(rig, m.rot, m.root, m.offsets)
    clearance = verts[..., 1].min(1) / rig.mesh.height
    assert 0.15 <= clearance.max() <= 0.3
    spine = analyse_body(rig).spine
    assert np.abs(m.rot[:, spine, 0]).max() > 0.2          # the chain bends: squash before take-off


def _sideways_legs_body(per_side=4):
    """A spider-like body: legs reaching out sideways (±X) and down, four a side."""
    from pipeline.motion.body import Body, Limb

    rest, labels, parents, legs = [[0.0, 0.5, 0.0]], ["root"], [-1], []
    for side, sign in (("left", 1.0), ("right", -1.0)):
        for k in range(per_side):
            z = 0.3 - 0.2 * k
            top, end = len(rest), len(rest) + 1
            rest += [[sign * 0.1, 0.5, z], [sign * 0.6, 0.0, z]]
            labels += ["leg_upper", "foot"]
            parents += [0, top]
            legs.append(Limb("leg", side, [top, end], sign, length=0.7, order=k))
    body = Body(labels, ["center"] + [l.side for l in legs for _ in (0, 1)], np.array(parents),
                np.array(rest), 1.0, "quadruped", limbs=legs)
    body.contact_joints = [l.end for l in legs]
    return body


def test_many_legs_step_in_alternating_groups():
    from pipeline.motion.library import leg_phase

    body = _sideways_legs_body()
    phase = {(l.side, l.order): leg_phase(l, body, "lateral") for l in body.legs}
    assert [phase["left", k] for k in range(4)] == [0.0, 0.5, 0.0, 0.5]
    assert [phase["right", k] for k in range(4)] == [0.5, 0.0, 0.5, 0.0]


def test_sideways_legs_swing_forwards_and_lift():
    """An X rotation only twists a leg that reaches out along X; the gait swings it about an axis
    that moves the foot forwards and lifts it during the swing."""
    from pipeline.motion.library import generate, leg_axes
    from pipeline.motion.types import ActionSpec

    body = _sideways_legs_body()
    left = body.legs[0]
    swing, lift = leg_axes(body, left)
    d = body.rest[left.end] - body.rest[left.joints[0]]
    assert np.cross(swing, d)[2] / np.linalg.norm(d) > 0.99   # the foot moves straight forwards
    assert np.cross(lift, d)[1] / np.linalg.norm(d) > 0.3     # and up about the lift axis
    biped = analyse_body(make_rig("biped"))
    hang_swing, hang_lift = leg_axes(biped, biped.legs[0])
    assert hang_swing == pytest.approx([-1.0, 0.0, 0.0], abs=0.05)   # a hanging leg: −X, as before
    assert np.linalg.norm(hang_lift) < 0.05
    design = generate(body, ActionSpec("crawl"), 48, 24)
    for leg in body.legs:
        r = design.rot[:, leg.joints[0]]
        assert np.ptp(r @ swing if leg is left else r @ leg_axes(body, leg)[0]) > 0.4


def test_walking_bird_waddles_without_skating(rigs):
    rig = rigs["flying"]
    init = _init(rig, "walk")
    rot = init.motion_params().rot
    assert np.ptp(rot[:, 0, 2]) > 0.15                     # the body rolls side to side
    r = evaluate_init(rig, init)
    assert r["skate"] < 0.02 and r["rom"] <= 1.0 and r["seam"] <= 1e-3 and r["ground0"] <= 0.01


def test_one_leg_a_side_is_never_front_and_hind():
    """A profile bird drawn with staggered legs keeps a biped's alternating gait."""
    rig = make_rig("flying")
    legs = [l.joints for l in analyse_body(rig).legs]
    rig.skeleton.rest_positions[legs[0], 2] += 0.2             # stagger the legs along Z
    assert not any(l.front for l in analyse_body(rig).legs)


def test_flat_chain_folds_in_its_own_plane():
    """A lamp drawn flat (joints in the X–Y plane) squashes about Z, where the fold shows; a
    straight pole falls back to X."""
    from pipeline.motion.library import chain_bend_axis

    body = analyse_body(make_rig("non-living"))
    assert chain_bend_axis(body) == pytest.approx([1.0, 0.0, 0.0])
    body.rest = np.array([[-0.15, 0.06, 0], [-0.16, 0.35, 0], [-0.2, 0.62, 0], [0.02, 0.81, 0], [0.21, 0.73, 0.0]])
    assert chain_bend_axis(body) == pytest.approx([0.0, 0.0, 1.0], abs=0.02)


def test_splayed_legs_sweep_about_the_vertical_and_keep_their_feet_on_the_floor():
    """A spider stood up from a top view has legs reaching out more than down: their swing axis
    is vertical, so a planted foot sweeps forwards at a constant height (about the tilted axis of
    a hanging leg it would rise by |d_y|·(1 − cos θ))."""
    from pipeline.kinematics import axis_angle_to_matrix
    from pipeline.motion.library import leg_axes, leg_hangs

    body = _sideways_legs_body()
    for leg in body.legs:
        hip = body.rest[leg.joints[0]]
        body.rest[leg.end] = hip + [0.9 * leg.sign, -0.3, 0.0]          # 72° from straight down
    for leg in body.legs:
        assert not leg_hangs(body, leg)
        swing, lift = leg_axes(body, leg)
        d = body.rest[leg.end] - body.rest[leg.joints[0]]
        R = axis_angle_to_matrix(torch.as_tensor(0.3 * swing)).numpy()
        moved = R @ d
        assert moved[1] == pytest.approx(d[1], abs=1e-12)               # the foot stays down
        assert moved[2] == pytest.approx(0.9 * np.sin(0.3), abs=1e-9)  # and goes forwards
        assert (axis_angle_to_matrix(torch.as_tensor(0.3 * lift)).numpy() @ d)[1] > d[1]  # lift raises it


def test_a_crown_rides_on_its_trunk_when_a_tree_sways():
    """Only the trunk (root up to the first fork) sways with a lag; the branches of the crown add
    no rotation of their own, so a crown drawn as one blob does not fold."""
    from pipeline.motion.body import Body
    from pipeline.motion.library import generate, trunk
    from pipeline.motion.types import ActionSpec

    # root → trunk 1 → trunk 2 → fork 3 → {branch 4 (spine) → tip 5 (head), branch 6 (hair)}
    rest = np.array([[0, 0.1, 0], [0, 0.3, 0], [0, 0.5, 0], [0, 0.7, 0], [0.2, 0.7, 0], [0.35, 0.7, 0],
                     [-0.2, 0.7, 0]], float)
    labels = ["root", "spine", "spine", "spine", "spine", "head", "hair"]
    body = Body(labels, ["center"] * 7, np.array([-1, 0, 1, 2, 3, 4, 3]), rest, 1.0, "non-living",
                spine=[1, 2, 3, 4], head=[5])
    assert trunk(body) == {0, 1, 2, 3}
    rot = generate(body, ActionSpec("sway"), 48, 24).rot
    assert np.abs(rot[:, [1, 2, 3], 2]).max(0).min() > 0.2          # the trunk sways
    assert np.abs(rot[:, [4, 5, 6]]).max() < 1e-12                   # the crown rides on it


def test_trunk_joints_inside_a_crown_ride_on_the_thin_trunk():
    """A trunk drawn into its crown has joints deep inside the blob (girth 3× the trunk's): they
    add no sway of their own, so the crown does not bend like a sheet; the thin joints do."""
    from pipeline.motion.body import Body
    from pipeline.motion.library import SLENDER_RATIO, generate, slender
    from pipeline.motion.types import ActionSpec

    # root 0 → trunk 1 → trunk 2 → (into the crown) 3 → fork 4 → {5 (head), 6 (hair)}
    rest = np.array([[0, 0.05, 0], [0, 0.2, 0], [0, 0.4, 0], [0, 0.55, 0], [0, 0.7, 0], [0.2, 0.7, 0],
                     [-0.2, 0.7, 0]], float)
    girth = np.array([0.05, 0.05, 0.06, 0.15, 0.2, 0.12, 0.12])
    labels = ["root", "spine", "spine", "spine", "spine", "head", "hair"]
    body = Body(labels, ["center"] * 7, np.array([-1, 0, 1, 2, 3, 4, 4]), rest, 1.0, "non-living",
                spine=[1, 2, 3, 4], head=[5], girth=girth)
    assert 0.06 / 0.05 < SLENDER_RATIO < 0.15 / 0.05
    assert slender(body, [1, 2, 3, 4]) == [1, 2]
    rot = generate(body, ActionSpec("sway"), 48, 24).rot
    assert np.abs(rot[:, [1, 2], 2]).max(0).min() > 0.2              # the thin trunk sways
    assert np.abs(rot[:, 3:]).max() < 1e-12                           # the crown rides on it
    body.girth = None                                                 # girth unknown: all bend
    assert slender(body, [1, 2, 3, 4]) == [1, 2, 3, 4]
