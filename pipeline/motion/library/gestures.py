"""Gestures of one part of the body: clap, throw, swing an arm, scratch, flap the wings while
standing, shiver, shake the head, look around, peck, and turning on the spot. Each moves the
parts it names and leaves the rest at rest, so it can also be layered on another motion."""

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
    limbs_for_part,
    pick_side,
    pose,
    raised,
    register,
    upright,
)
from pipeline.motion.library.poses import crouch, legs_stay
from pipeline.motion.library.reach import chest, limb_reach, point_limb, pose_with
from pipeline.motion.spec import ActionSpec


def _beats(b: Builder, freq_hz: float) -> np.ndarray:
    """(T,) phase with ``spec.count`` whole beats when a count was asked for, else about
    ``freq_hz`` × speed beats over the clip."""
    if b.spec.count > 1:
        b.cycles = b.spec.count
    else:
        b.set_cycles(freq_hz)
    return b.cycles * b.s


@register("clap", "wave", parts=("arm", "hand"))
def clap(body: Body, spec: ActionSpec, frames: int, fps: int) -> Design:
    """Hands apart in front of the chest, then together, once a beat. Without two arms a
    quadruped lifts a front paw and pats it down, a bird claps its wings in front of it."""
    b = Builder(body, spec, frames, fps)
    u = _beats(b, 2.0)
    meet = raised(u)                                        # 0 apart, 1 together
    arms = pick_side(body.arms, "both")
    if len(arms) == 2:
        centre = chest(body)
        apart, together = {}, {}
        for arm in arms:
            gap = np.array([arm.sign * 0.35 * limb_reach(body, arm), 0.0, 0.0])
            hint = np.array([arm.sign, -0.3, 0.0])
            apart.update(point_limb(body, arm, centre + gap, hint))
            together.update(point_limb(body, arm, centre + 0.06 * gap, hint))
        a, t = pose_with(body, apart), pose_with(body, together)
        approach = np.clip(b.s / 0.15, 0.0, 1.0)[:, None, None]     # raise the hands first
        b.rot += approach * (a[None] + (t - a)[None] * meet[:, None, None])
        return b.design(cyclic=False)
    kind, limbs = limbs_for_part(body, "paw")
    for limb in pick_side(limbs, "both" if kind in ("wing", "side_fin") else spec.side):
        if kind == "front_leg":
            b.add(limb.joints[0], X, -0.7 * (1 - meet) - 0.2)
            b.unplant(limb.end)
        else:
            b.add(limb.joints[0], Z, limb.sign * 0.9 * (1 - meet))
    return b.design(cyclic=True)


@register("throw", "punch", parts=("arm", "hand"))
def throw(body: Body, spec: ActionSpec, frames: int, fps: int) -> Design:
    """Overarm throw with the right arm (or the named one): wind up behind the head, whip
    forward and up, follow through low, recover."""
    b = Builder(body, spec, frames, fps)
    arms = pick_side(body.arms, spec.side)
    keys = [0.0, 0.3, 0.5, 0.65, 1.0]
    if arms:
        arm = arms[0]
        S, r = body.rest[arm.joints[0]], limb_reach(body, arm)
        hint = np.array([arm.sign, -0.5, -0.3])
        targets = [S + r * np.array([0.2 * arm.sign, 0.6, -0.6]), S + r * np.array([0.0, 0.7, 0.6]),
                   S + r * np.array([-0.2 * arm.sign, -0.3, 0.8])]
        poses = [pose(body)] + [pose_with(body, point_limb(body, arm, t, hint)) for t in targets] + [pose(body)]
        for j in body.spine:
            for p, lean in zip(poses[1:4], (-0.1, 0.1, 0.2)):
                p[j, X] += lean
        b.rot += keyed(keys, poses, b.s, False)
        return b.design(cyclic=False)
    kind, limbs = limbs_for_part(body, "paw")
    for limb in pick_side(limbs, spec.side):
        lift = keyed(keys, [0, 0.3, 1.0, 0.2, 0], b.s, False)
        if kind == "front_leg":
            b.add(limb.joints[0], X, -1.0 * lift)
            b.unplant(limb.end, lift > 0.05)
        else:
            b.add(limb.joints[0], Z, limb.sign * 1.0 * lift)
    return b.design(cyclic=False)


@register("swing", "punch", parts=("arm", "hand"))
def swing_arm(body: Body, spec: ActionSpec, frames: int, fps: int) -> Design:
    """The right arm (or the named one, or both) swings round in a big vertical circle beside
    the body: down, forward, overhead, back — a windmill, a bat or a sword. A quadruped circles
    a front paw, a bird a wing."""
    b = Builder(body, spec, frames, fps)
    u = _beats(b, 0.8)
    kind, limbs = limbs_for_part(body, spec.part or "arm")
    for limb in pick_side(limbs, spec.side):
        if kind in ("arm", "front_leg"):
            S, r = body.rest[limb.joints[0]], 0.95 * limb_reach(body, limb)
            angles = np.linspace(0.0, 2 * np.pi, 7)     # from straight down, forward first
            hint = np.array([limb.sign, 0.0, 0.0])
            poses = [pose_with(body, point_limb(body, limb, S + r * np.array(
                [0.15 * limb.sign, -np.cos(a), np.sin(a)]), hint)) for a in angles]
            poses[-1] = poses[0]
            b.rot += keyed(angles / (2 * np.pi), poses, u, periodic=True)
            if kind == "front_leg":
                b.unplant(limb.end)
        else:
            b.add(limb.joints[0], Z, limb.sign * 0.9 * np.sin(2 * np.pi * u))
    return b.design(cyclic=True)


@register("scratch", "idle", parts=("arm", "hand", "leg"))
def scratch(body: Body, spec: ActionSpec, frames: int, fps: int) -> Design:
    """A hand (the right unless named) goes to the side of the head and rubs there; a quadruped
    scratches behind its ear with a hind paw."""
    b = Builder(body, spec, frames, fps)
    u = _beats(b, 4.0)
    arrive = np.clip(b.s / 0.25, 0.0, 1.0) * np.clip((1.0 - b.s) / 0.15, 0.0, 1.0)
    arms = pick_side(body.arms, spec.side)
    head = body.head[-1] if body.head else (body.neck[-1] if body.neck else None)
    if arms and head is not None:
        arm = arms[0]
        H = body.rest[head]
        hint = np.array([arm.sign, -0.2, 0.0])
        base = pose_with(body, point_limb(body, arm, H + np.array([arm.sign * 0.12, 0.02, 0.05]) * body.height, hint))
        rub = pose_with(body, point_limb(body, arm, H + np.array([arm.sign * 0.12, 0.07, 0.02]) * body.height, hint))
        w = raised(u)[:, None, None]
        b.rot += arrive[:, None, None] * (base[None] + (rub - base)[None] * w)
        return b.design(cyclic=False)
    hind = pick_side([l for l in body.legs if not l.front], spec.side)
    for leg in hind[:1]:
        b.add(leg.joints[0], X, arrive * (-1.0 - 0.15 * np.sin(2 * np.pi * u)))
        if len(leg.joints) > 1:
            b.add(leg.joints[1], X, arrive * 0.9)
        b.unplant(leg.end, arrive > 0.02)
    for j in body.neck + body.head:
        b.add(j, Z, -0.15 * arrive * (hind[0].sign if hind else 1.0))
    return b.design(cyclic=False)


@register("flap", "fly", parts=("wing", "arm"))
def flap(body: Body, spec: ActionSpec, frames: int, fps: int) -> Design:
    """Standing wing flaps: the folded wings open out from the body and beat while the feet
    stay planted (a flamingo, an owl); a body without wings flaps its arms like a chicken."""
    b = Builder(body, spec, frames, fps)
    u = _beats(b, 2.0)
    a = min(spec.intensity, 1.3)
    kind, limbs = limbs_for_part(body, "wing")
    beat = raised(u)
    opening = np.clip(b.s / 0.12, 0.0, 1.0)
    for limb in pick_side(limbs, "both") if spec.side not in ("left", "right") else pick_side(limbs, spec.side):
        if kind == "front_leg":
            b.add(limb.joints[0], X, -0.5 * beat * a)
            continue
        b.add(limb.joints[0], Z, limb.sign * opening * (0.25 + 0.9 * a * beat))
        if len(limb.joints) > 1:
            b.add(limb.joints[1], Z, limb.sign * 0.25 * a * np.sin(2 * np.pi * u - 0.6))
    return b.design(cyclic=False)


@register("shiver", "wag")
def shiver(body: Body, spec: ActionSpec, frames: int, fps: int) -> Design:
    """A fast small tremble of the whole body (about 8 per second), limbs a little hunched."""
    b = Builder(body, spec, frames, fps)
    b.set_cycles(8.0)
    u = b.phase()
    amp = 0.05 * spec.intensity
    b.add(body.spine or [0], Z, amp * np.sin(2 * np.pi * u))
    b.add(body.neck + body.head, Z, -0.6 * amp * np.sin(2 * np.pi * u))
    for arm in body.arms:
        b.add(arm.joints[0], Z, -arm.sign * (0.15 + 0.6 * amp * np.sin(2 * np.pi * u + 1.0)))
    for limb in body.limbs_of("wing") + body.limbs_of("tail"):
        b.add(limb.joints[0], Z, amp * np.sin(2 * np.pi * u + 2.0))
    return b.design(cyclic=True)


def neck_chain(body: Body) -> list[int]:
    """Joints that carry the head forward of the shoulders: from the joint the front legs hang
    from (exclusive) to the head — a giraffe's long neck may be labelled spine — or the neck
    and head chains on a body without front legs."""
    front = [l for l in body.legs if l.front]
    if not front or not body.head:
        return body.neck + body.head
    attach = int(body.parents[front[0].joints[0]])
    chain, j = [], body.head[-1]
    while j > 0 and j != attach:
        chain.append(j)
        j = int(body.parents[j])
    return list(reversed(chain)) if j == attach else body.neck + body.head


def _head_chain(body: Body) -> list[int]:
    return body.neck + body.head or body.spine[-1:] or [0]


@register("shake_head", "nod", parts=("head", "neck"))
def shake_head(body: Body, spec: ActionSpec, frames: int, fps: int) -> Design:
    """'No': the head turns left and right about the vertical, ±25° at intensity 1; a body
    without a head turns its top joint."""
    b = Builder(body, spec, frames, fps)
    u = _beats(b, 2.0)
    chain = _head_chain(body)
    ramp = np.clip(b.s / 0.1, 0.0, 1.0) * np.clip((1.0 - b.s) / 0.1, 0.0, 1.0)
    for j in chain:
        b.add(j, Y, 0.45 * min(spec.intensity, 1.3) / len(chain) * 1.6 * ramp * np.sin(2 * np.pi * u))
    return b.design(cyclic=False)


@register("look_around", "idle", parts=("head", "neck"))
def look_around(body: Body, spec: ActionSpec, frames: int, fps: int) -> Design:
    """A slow look to the left, then to the right, then ahead again; the upper spine turns a
    little with the head."""
    b = Builder(body, spec, frames, fps)
    yaw = keyed([0.0, 0.2, 0.4, 0.6, 0.8, 1.0], [0, 0.6, 0.6, -0.6, -0.6, 0], b.s, False) * min(spec.intensity, 1.2)
    chain = _head_chain(body)
    for j in chain:
        b.add(j, Y, yaw / len(chain) * 1.4)
    if body.spine and body.legs:
        b.add(body.spine[-1], Y, 0.25 * yaw)
    return b.design(cyclic=False)


@register("peck", "nod", parts=("head", "neck"))
def peck(body: Body, spec: ActionSpec, frames: int, fps: int) -> Design:
    """Quick dips of the head to the ground and back, three unless counted: a bird tips forward
    at the hips and bends its legs; on all fours the neck goes down (grazing); an upright body
    with arms bends forward at the waist."""
    b = Builder(body, spec, frames, fps)
    if spec.count <= 1:
        b.cycles = 3 if b.duration >= 1.2 else 2
    else:
        b.cycles = spec.count
    u = b.cycles * b.s
    dip = np.clip(1.4 * np.sin(np.pi * np.mod(u, 1.0)) ** 2, 0.0, 1.0)     # a held touch at the bottom
    down = pose(body)
    if body.legs:
        down[0, X] += 0.6 if upright(body) else 0.0
        legs_stay(down, body)
        if upright(body):
            down += crouch(body, 0.8) * np.isin(np.arange(body.num_joints),
                                                 [j for l in body.legs for j in l.joints])[:, None]
        for j in body.spine:
            down[j, X] += 0.4 if upright(body) else 0.0
    chain = neck_chain(body)
    for j in chain:
        down[j, X] += (0.6 if upright(body) or not body.legs else 0.55) * min(1.0, 4.0 / max(len(chain), 1))
    if not chain and not body.legs:
        for j in body.spine:
            down[j, X] += 0.35
    b.rot += dip[:, None, None] * down[None]
    return b.design(cyclic=False)


@register("turn", "spin")
def turn(body: Body, spec: ActionSpec, frames: int, fps: int) -> Design:
    """Turn on the spot: a quarter turn left or right, a half turn for "around"; the feet
    pivot (not planted) and the heading eases in and out."""
    b = Builder(body, spec, frames, fps)
    angle = np.pi if spec.path == "around" else np.pi / 2
    sign = -1.0 if spec.direction == "right" else 1.0
    ease = keyed([0.0, 0.15, 0.85, 1.0], [0.0, 0.0, 1.0, 1.0], b.s, False)
    b.heading = sign * angle * ease
    b.planted[:] = False
    b.notes.append(f"turn: {np.degrees(angle):.0f}° to the {'right' if sign < 0 else 'left'} on the spot")
    return b.design(cyclic=False)
