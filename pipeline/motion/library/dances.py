"""The dance family: a default party dance for every body, and styles for a body with arms and
legs chosen from the prompt's words (`pipeline.motion.styles.dance_style`):

- twist: knees bent, the hips swivel one way while the shoulders go the other, feet kept
  pointing forward;
- salsa: the basic step — the left foot forward and back, then the right foot back and
  forward — with the hips rolling over the stepping foot and the arms held up in front;
- disco: one arm (the right unless named) points up high across the body and then down to the
  opposite hip, the other hand on the hip, the hips swaying;
- breakdance: top-rock bounces, a drop to the floor, a spin seated on it with one leg swept
  out (a back spin), and a freeze with an arm up.

A style needs arms and legs under an upright spine; other bodies dance the default dance and
the notes say so.
"""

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
    raised,
    register,
    upright,
)
from pipeline.motion.library.poses import sit_pose
from pipeline.motion.spec import ActionSpec

STYLES = ("twist", "salsa", "disco", "breakdance")


@register("dance")
def dance(body: Body, spec: ActionSpec, frames: int, fps: int) -> Design:
    """A dance in the style the prompt named (see the module), else the default dance."""
    style = spec.style if spec.style in STYLES else None
    if style is None:
        return party(body, spec, frames, fps)
    if not (upright(body) and body.arms and len(body.legs) >= 2):
        design = party(body, spec, frames, fps)
        design.notes.append(f"{style}: this {body.morphology} body has no arms and legs to dance it with; "
                            "it dances its own way")
        return design
    return {"twist": twist, "salsa": salsa, "disco": disco, "breakdance": breakdance}[style](body, spec, frames, fps)


def _bend_knees(b: Builder, body: Body, depth: np.ndarray | float) -> None:
    """Knees bent by ``depth`` (rad at the knee), the thighs half as much forward: a lower
    stance with the feet kept under the hips."""
    for leg in body.legs:
        b.add(leg.joints[0], X, -0.5 * np.asarray(depth))
        if len(leg.joints) > 1:
            b.add(leg.joints[1], X, depth)


TWIST_HZ, TWIST_SWIVEL = 1.25, 0.45


def twist(body: Body, spec: ActionSpec, frames: int, fps: int) -> Design:
    """The twist: the hips swivel (root yaw) and the shoulders counter-swivel, the thighs turn
    back so the feet keep pointing forward; knees bent, pulsing twice a swivel."""
    b = Builder(body, spec, frames, fps)
    b.set_cycles(TWIST_HZ)
    a = spec.intensity
    u = b.phase()
    swivel = TWIST_SWIVEL * a * np.sin(2 * np.pi * u)
    b.add(0, Y, swivel)
    for leg in body.legs:
        b.add(leg.joints[0], Y, -swivel)
    if body.spine:
        b.add(body.spine, Y, -2.0 * swivel / len(body.spine))
    _bend_knees(b, body, 0.6 + 0.15 * a * raised(2 * u))
    for arm in body.arms:
        b.add(arm.joints[0], Z, arm.sign * 0.45)
        b.add(arm.joints[0], X, -0.5 + 0.25 * a * np.sin(2 * np.pi * u) * arm.sign)
        if len(arm.joints) > 1:
            b.add(arm.joints[1], X, -1.2)
    b.notes.append("twist: the hips swivel against the shoulders, the feet pivot")
    b.planted[:] = False        # the feet pivot on their balls
    return b.design(cyclic=True)


SALSA_HZ = 0.75


def salsa(body: Body, spec: ActionSpec, frames: int, fps: int) -> Design:
    """The salsa basic: left foot forward (beats 1–2) and back (3), right foot back (5–6) and
    forward (7); the knee bends as a foot moves; the hips roll over the stepping side; arms
    up in front, elbows bent, moving with the hips."""
    b = Builder(body, spec, frames, fps)
    b.set_cycles(SALSA_HZ)
    a = spec.intensity
    u = np.mod(b.phase(), 1.0)
    keys = [0.0, 0.125, 0.25, 0.375, 0.5, 0.625, 0.75, 0.875, 1.0]
    forward = {+1.0: [0, -0.4, -0.4, 0, 0, 0, 0, 0, 0], -1.0: [0, 0, 0, 0, 0, 0.35, 0.35, 0, 0]}
    moving = {+1.0: ((0.0, 0.125), (0.25, 0.375)), -1.0: ((0.5, 0.625), (0.75, 0.875))}
    for leg in body.legs:
        side = 1.0 if leg.sign >= 0 else -1.0
        b.add(leg.joints[0], X, a * keyed(keys, forward[side], u, periodic=True))
        lift = np.zeros(b.T)                       # (T,) 0…1 while this foot moves
        for s0, s1 in moving[side]:
            lift += np.where((u > s0) & (u < s1), np.sin(np.pi * (u - s0) / (s1 - s0)), 0.0)
        if len(leg.joints) > 1:
            b.add(leg.joints[1], X, 0.25 + 1.2 * a * lift)
        b.add(leg.joints[0], X, -0.12 - 0.6 * a * lift)
        b.unplant(leg.end, lift > 0.05)
    hips = 0.12 * a * np.sin(2 * np.pi * (u - 0.1))
    b.add(0, Z, hips)
    if body.spine:
        b.add(body.spine, Z, -1.5 * hips / len(body.spine))
    for arm in body.arms:
        b.add(arm.joints[0], Z, arm.sign * (0.55 + 0.15 * a * np.sin(2 * np.pi * u) * arm.sign))
        b.add(arm.joints[0], X, -0.35)
        if len(arm.joints) > 1:
            b.add(arm.joints[1], X, -1.3)
    return b.design(cyclic=True)


DISCO_HZ = 1.0


def disco(body: Body, spec: ActionSpec, frames: int, fps: int) -> Design:
    """Disco: the pointing arm goes from the opposite hip up to high across the body and back,
    once a beat pair; the other hand rests on the hip; hips sway, knees bounce."""
    b = Builder(body, spec, frames, fps)
    b.set_cycles(DISCO_HZ)
    a = spec.intensity
    u = b.phase()
    (pointer,) = pick_side(body.arms, spec.side if spec.side in ("left", "right") else "right")[:1]
    # the pointing arm's (raise about Z, forward about X): down across the body, then high up
    keys = [0.0, 0.15, 0.45, 0.6, 1.0]
    up_z = keyed(keys, [-0.35, 2.2, 2.2, -0.35, -0.35], u, periodic=True)
    up_x = keyed(keys, [-0.45, -0.25, -0.25, -0.45, -0.45], u, periodic=True)
    b.add(pointer.joints[0], Z, pointer.sign * up_z)
    b.add(pointer.joints[0], X, a * up_x)
    for arm in body.arms:
        if arm is pointer:
            continue
        b.add(arm.joints[0], Z, arm.sign * 0.5)        # hand on the hip: elbow out, forearm in
        if len(arm.joints) > 1:
            b.add(arm.joints[1], Z, -arm.sign * 0.9)
    hips = 0.1 * a * np.sin(2 * np.pi * u)
    b.add(0, Z, hips)
    if body.spine:
        b.add(body.spine, Z, -hips / len(body.spine))
    _bend_knees(b, body, 0.25 + 0.2 * a * raised(2 * u))
    return b.design(cyclic=True)


def floor_crouch(body: Body) -> np.ndarray:
    """Down on the floor for a spin: seated on it, legs in front (`poses.sit_pose`), leaning
    forward, the hands reaching down beside the hips."""
    p = sit_pose(body, 1.0)
    for j in body.spine:
        p[j, X] += 0.2 / max(len(body.spine), 1)
    for arm in body.arms:
        p[arm.joints[0], X] = 0.3
        p[arm.joints[0], Z] = arm.sign * 0.3
    return p


def breakdance(body: Body, spec: ActionSpec, frames: int, fps: int) -> Design:
    """Breaking: top-rock bounces (first fifth), a drop to the floor, a full spin seated on it
    with one leg swept out to the side (the feet leave the floor), then a freeze: low, one arm
    up."""
    b = Builder(body, spec, frames, fps)
    a = spec.intensity
    s = b.s
    low = floor_crouch(body)
    sweep = low.copy()
    (out_leg,) = pick_side(body.legs, spec.side if spec.side in ("left", "right") else "left")[:1]
    sweep[out_leg.joints[0]] = 0.0
    sweep[out_leg.joints[0], Z] = out_leg.sign * 1.1 * min(a, 1.2)   # the swept leg straight, out
    freeze = low.copy()
    for arm in pick_side(body.arms, "right"):
        freeze[arm.joints[0], Z] = arm.sign * 2.3
    keys = [0.0, 0.2, 0.3, 0.38, 0.8, 0.88, 1.0]
    b.rot += keyed(keys, [pose(body), pose(body), low, sweep, sweep, freeze, freeze], s, False)
    rock = np.where(s < 0.2, raised(5 * s), 0.0)                         # two top-rock bounces
    _bend_knees(b, body, 0.5 * a * rock)
    for arm in body.arms:
        b.add(arm.joints[0], X, -0.6 * rock)
        if len(arm.joints) > 1:
            b.add(arm.joints[1], X, -1.0 * rock)
    x = np.clip((s - 0.38) / (0.8 - 0.38), 0.0, 1.0)
    turn = (-1.0 if spec.direction == "right" else 1.0) * 2 * np.pi
    b.heading = turn * x * x * (3 - 2 * x)
    b.planted[(s > 0.3) & (s < 0.85)] = False
    b.notes.append("breakdance: top-rock, drop, a full spin on the floor, freeze")
    return b.design(cyclic=False)


def party(body: Body, spec: ActionSpec, frames: int, fps: int) -> Design:
    """The default dance: bouncing on the beat (twice a cycle), alternating raised arms or wings,
    swaying, tail wag."""
    b = Builder(body, spec, frames, fps)
    b.set_cycles(0.75)
    a = spec.intensity
    u = b.phase()
    bounce = raised(2 * u)
    for leg in body.legs:
        b.add(leg.joints[0], X, -0.3 * a * bounce)
        if len(leg.joints) > 1:
            b.add(leg.joints[1], X, 0.6 * a * bounce)
    for arm in body.arms:
        ph = 0.5 if arm.sign < 0 else 0.0
        b.add(arm.joints[0], Z, arm.sign * (1.2 + 0.6 * a * np.sin(2 * np.pi * (u + ph + 0.25 * arm.order))))
        if len(arm.joints) > 1:
            b.add(arm.joints[1], Z, arm.sign * 0.6)
    for wing in body.limbs_of("wing"):
        b.add(wing.joints[0], Z, wing.sign * 0.6 * a * raised(u + (0.5 if wing.sign < 0 else 0)))
    if body.legs and not upright(body):
        b.add(0, Z, 0.06 * a * np.sin(2 * np.pi * u))      # on all fours the whole body rolls
    else:
        for k, j in enumerate(body.spine):
            b.add(j, Z, 0.18 * a * np.sin(2 * np.pi * (u - (0.15 * k if not body.legs else 0))))
    if not body.legs and body.spine:    # a lamp bounces by folding its chain
        for k, j in enumerate(body.spine):
            b.add(j, X, (0.2 if k % 2 == 0 else -0.2) * a * bounce)
    for j in body.neck + body.head:
        b.add(j, X, 0.12 * a * np.sin(4 * np.pi * u))
    for tail in body.limbs_of("tail"):
        for k, j in enumerate(tail.joints):
            b.add(j, Y, 0.4 * a * np.sin(4 * np.pi * (u - 0.1 * k)))
    for fin in body.limbs_of("fin"):
        if fin.sign:
            b.add(fin.joints[0], Z, fin.sign * 0.4 * a * np.sin(4 * np.pi * u))
    if not body.legs and not body.spine:
        b.add(0, Z, 0.12 * a * np.sin(2 * np.pi * u))
    return b.design(cyclic=True)


