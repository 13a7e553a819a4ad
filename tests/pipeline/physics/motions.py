"""Hand-made initial motions with deliberate artefacts, as `MotionInit`s (for optimizer tests
that must not depend on the procedural library).

`walk`: legs swing in anti-phase, knees bend in swing; the root travels forward at a speed that does not
match the stride (so planted feet skate), sits a little too low (so feet penetrate the ground), and
the curves carry a small high-frequency wobble (jitter). The NURBS has one control point per two
frames so that the wobble survives the projection.
"""

from __future__ import annotations

import numpy as np

from pipeline.motion.nurbs import clamped_uniform_knots, fit_nurbs
from pipeline.motion.types import ActionSpec, ContactSchedule, MotionInit, NurbsMotion
from pipeline.types import Rig


def walk(rig: Rig, frames: int = 48, cycles: int = 2, sink: float = 0.03, skate: float = 1.1,
                  wobble: float = 0.015, num_ctrl: int = 24, seed: int = 0) -> MotionInit:
    sk = rig.skeleton
    J = sk.num_joints
    rng = np.random.default_rng(seed)
    s = np.arange(frames) / (frames - 1)
    phase = 2 * np.pi * cycles * s
    rot = np.zeros((frames, J, 3))
    feet = []
    planted = []
    for j, (label, side) in enumerate(zip(sk.labels, sk.sides)):
        sign = 1.0 if side == "left" else -1.0
        if label == "leg_upper":
            rot[:, j, 0] = -0.45 * sign * np.sin(phase)
        elif label == "leg_lower":
            rot[:, j, 0] = 0.5 * np.clip(sign * np.cos(phase), 0, None)
        elif label == "arm_upper":
            rot[:, j, 0] = -0.3 * sign * np.sin(phase)
        elif label == "foot":
            feet.append(j)
            planted.append(sign * np.cos(phase) < 0)
    rot += wobble * rng.standard_normal(rot.shape) * (np.array(sk.labels) != "root")[None, :, None]
    rot[-1] = rot[0]
    root = np.zeros((frames, 3))
    root[:, 2] = skate * s                     # travel that does not match the stride
    root[:, 1] = -sink * rig.mesh.height       # too low: the feet go through the floor
    knots = clamped_uniform_knots(num_ctrl)
    w_rot = np.ones((J, num_ctrl))
    w_root = np.ones(num_ctrl)
    rot_ctrl = fit_nurbs(rot.transpose(1, 0, 2), w_rot, knots)
    root_ctrl = fit_nurbs(root[None], w_root[None], knots)[0]
    nurbs = NurbsMotion(rot_ctrl, w_rot, root_ctrl, w_root, knots)
    contacts = ContactSchedule(feet, np.stack(planted, 1))
    return MotionInit(ActionSpec("walk"), nurbs, contacts, cyclic=True, frames=frames, morphology=rig.morphology)


def jump(rig: Rig, frames: int = 48, apex: float = 0.3, sink: float = 0.02, num_ctrl: int = 16) -> MotionInit:
    """A vertical jump: crouch, flight (frames 18–30, root up to ``apex`` heights), landing.
    The crouch sinks the feet ``sink`` heights below the floor."""
    sk = rig.skeleton
    J, H = sk.num_joints, rig.mesh.height
    t = np.arange(frames)
    flight = (t >= 18) & (t <= 30)
    root = np.zeros((frames, 3))
    root[:, 1] = np.where(flight, apex * H * np.sin(np.pi * (t - 18) / 12), 0.0)
    crouch = np.exp(-0.5 * ((t - 14) / 3.0) ** 2) + np.exp(-0.5 * ((t - 34) / 3.0) ** 2)
    root[:, 1] -= sink * H * crouch
    rot = np.zeros((frames, J, 3))
    for j, label in enumerate(sk.labels):
        if label == "arm_upper":
            rot[:, j, 2] = (1 if sk.sides[j] == "left" else -1) * 0.8 * np.clip(root[:, 1] / (apex * H), 0, 1)
    feet = [j for j, l in enumerate(sk.labels) if l == "foot"]
    planted = np.repeat(~flight[:, None], len(feet), 1)
    knots = clamped_uniform_knots(num_ctrl)
    w_rot, w_root = np.ones((J, num_ctrl)), np.ones(num_ctrl)
    nurbs = NurbsMotion(fit_nurbs(rot.transpose(1, 0, 2), w_rot, knots), w_rot,
                        fit_nurbs(root[None], w_root[None], knots)[0], w_root, knots)
    return MotionInit(ActionSpec("jump"), nurbs, ContactSchedule(feet, planted), cyclic=False, frames=frames,
                      morphology=rig.morphology)


def with_artefacts(init: MotionInit, rig: Rig, sink: float = 0.02, wobble: float = 0.02,
                   travel_scale: float = 0.9, num_ctrl: int = 24, seed: int = 0) -> MotionInit:
    """A procedural initial motion spoiled the way a poor one is: sunk ``sink`` heights into the
    floor, joint rotations shaken by ``wobble`` rad of noise (jitter), the root travel scaled by
    ``travel_scale`` so planted feet skate. Refitted on ``num_ctrl`` control points so the noise
    survives; the contact schedule and cyclicity are kept."""
    m = init.motion_params()
    T, J = m.rot.shape[:2]
    rng = np.random.default_rng(seed)
    rot = m.rot + wobble * rng.standard_normal(m.rot.shape) * (np.arange(J) > 0)[None, :, None]
    if init.cyclic:
        rot[-1] = rot[0]
    root = m.root.copy()
    root[:, [0, 2]] = root[0, [0, 2]] + travel_scale * (root[:, [0, 2]] - root[0, [0, 2]])
    root[:, 1] -= sink * rig.mesh.height
    knots = clamped_uniform_knots(num_ctrl)
    w_rot, w_root = np.ones((J, num_ctrl)), np.ones(num_ctrl)
    nurbs = NurbsMotion(fit_nurbs(rot.transpose(1, 0, 2), w_rot, knots), w_rot,
                        fit_nurbs(root[None], w_root[None], knots)[0], w_root, knots)
    return MotionInit(init.action, nurbs, init.contacts, init.cyclic, list(init.notes), T, init.fps,
                      init.morphology)
