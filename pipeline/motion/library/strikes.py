"""Strikes: kicks and punches."""

from __future__ import annotations

import numpy as np

from pipeline.motion.body import Body
from pipeline.motion.library.base import (
    Builder,
    Design,
    X,
    Y,
    Z,
    keyed,
    pick_side,
    pose,
    register,
)
from pipeline.motion.library.reach import limb_reach, point_limb, pose_with
from pipeline.motion.spec import ActionSpec


@register("kick", parts=("leg", "foot"))
def kick(body: Body, spec: ActionSpec, frames: int, fps: int) -> Design:
    """Biped: one leg (the right unless the prompt names one) winds back, snaps forward, follows
    through, returns. Quadruped: both hind legs, or the named one, kick backwards."""
    b = Builder(body, spec, frames, fps)
    a = spec.intensity
    keys = [0.0, 0.08, 0.3, 0.45, 0.57, 0.8, 0.92, 1.0]   # rest held at both ends: contact
    hind = [l for l in body.legs if not l.front]
    quad = any(l.front for l in body.legs)
    if quad:      # both hind legs unless the prompt names one
        kickers = pick_side(hind, spec.side) if spec.side in ("left", "right") else hind
    else:
        kickers = pick_side(body.legs, spec.side)
    for leg in kickers:
        if quad:   # wind up under the body, then extend backwards
            hip, knee = [0, 0, -0.4, 1.2, 1.3, 0.3, 0, 0], [0, 0, 1.0, 0.05, 0.1, 0.6, 0, 0]
        else:
            hip, knee = [0, 0, 0.45, -1.35, -1.45, -0.2, 0, 0], [0, 0, 1.1, 0.05, 0.1, 0.8, 0, 0]
        b.rot[:, leg.joints[0], X] += keyed(keys, np.array(hip) * min(a, 1.1), b.s, False)
        if len(leg.joints) > 1:
            b.rot[:, leg.joints[1], X] += keyed(keys, np.array(knee) * min(a, 1.3), b.s, False)
        b.unplant(leg.end, (b.s > 0.08) & (b.s < 0.92))
    if not quad:
        # the pelvis tips back as the leg goes up (a high kick); the standing leg stays upright
        lean = keyed(keys, np.array([0, 0, 0.05, -0.3, -0.35, -0.1, 0, 0]) * min(a, 1.1), b.s, False)
        b.add(0, X, lean)
        for leg in body.legs:
            if leg not in kickers:
                b.add(leg.joints[0], X, -lean)
        b.rot[:, body.spine, X] += keyed(keys, [0, 0, 0.05, 0.05, 0.05, 0.0, 0, 0], b.s, False)[:, None]
        for arm in body.arms:
            b.rot[:, arm.joints[0], Z] += arm.sign * keyed(keys, [0, 0, 0.3, 0.6, 0.6, 0.3, 0, 0], b.s, False)
    return b.design(cyclic=False)


@register("punch", parts=("arm", "hand"))
def punch(body: Body, spec: ActionSpec, frames: int, fps: int) -> Design:
    """A straight punch with the right arm (or the named one) (chamber, strike, hold, retract) and a torso twist;
    a quadruped strikes with a front paw."""
    b = Builder(body, spec, frames, fps)
    a = min(spec.intensity, 1.1)
    keys = [0.0, 0.08, 0.3, 0.45, 0.6, 0.82, 0.92, 1.0]
    chosen = pick_side(body.arms, spec.side)
    arms = chosen + [l for l in body.arms if l not in chosen]
    front = pick_side([l for l in body.legs if l.front], spec.side)
    if arms:
        arm = arms[0]
        S, reach = body.rest[arm.joints[0]], limb_reach(body, arm)
        hint = np.array([arm.sign, -1.0, -0.3])
        # chamber by the ribs, strike straight ahead at shoulder height, retract
        chamber = pose_with(body, point_limb(body, arm, S + reach * np.array([0.1 * arm.sign, -0.45, 0.25]), hint))
        strike = pose_with(body, point_limb(body, arm, S + reach * np.array([-0.12 * arm.sign, -0.02, 0.97]), hint))
        guard = pose(body)
        for other in arms[1:]:   # the other arms guard the chin
            So, ro = body.rest[other.joints[0]], limb_reach(body, other)
            for j, r in point_limb(body, other, So + ro * np.array([-0.2 * other.sign, 0.0, 0.35]),
                                   np.array([other.sign, -1.0, 0.0])).items():
                guard[j] = r
        poses = [pose(body), pose(body), chamber + guard, strike + guard, strike + guard,
                 0.5 * (chamber + strike) + guard, pose(body), pose(body)]
        b.rot += keyed(keys, np.array(poses) * a, b.s, False)
        if body.spine:
            twist = keyed(keys, np.array([0, 0, -0.15, 0.3, 0.3, 0.05, 0, 0]) * -arm.sign / len(body.spine), b.s, False)
            b.rot[:, body.spine, Y] += twist[:, None]
    elif front:
        paw = front[0]
        b.rot[:, paw.joints[0], X] += keyed(keys, [0, 0, -1.1, -0.6, -0.5, -0.3, 0, 0], b.s, False)
        if len(paw.joints) > 1:
            b.rot[:, paw.joints[1], X] += keyed(keys, [0, 0, 0.9, 0.1, 0.1, 0.4, 0, 0], b.s, False)
        b.unplant(paw.end, (b.s > 0.08) & (b.s < 0.92))
    return b.design(cyclic=False)

