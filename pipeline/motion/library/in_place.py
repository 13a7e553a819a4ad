"""Actions on the spot: idle, wave, dance, wag, spin, nod, sway and the ears' flop and twitch."""

from __future__ import annotations

import numpy as np

from pipeline.motion.body import Body
from pipeline.motion.library.base import (
    Builder,
    Design,
    X,
    Y,
    Z,
    limbs_for_part,
    pick_side,
    raised,
    register,
)
from pipeline.motion.library.movers import backbone
from pipeline.motion.library.reach import elbow_joint, limb_reach, point_limb
from pipeline.motion.spec import ActionSpec

# ----------------------------------------------------------------------------- in place

@register("idle")
def idle(body: Body, spec: ActionSpec, frames: int, fps: int) -> Design:
    """Breathing, a slow look around, a relaxed tail and fins."""
    b = Builder(body, spec, frames, fps)
    b.set_cycles(0.4)
    a = spec.intensity
    u = b.phase()
    b.add(body.spine, X, 0.03 * a * np.sin(2 * np.pi * u))
    for arm in body.arms:
        b.add(arm.joints[0], X, 0.05 * a * np.sin(2 * np.pi * u + 0.5))
        b.add(arm.joints[0], Z, -arm.sign * 0.04 * a * raised(u))
    for j in body.neck + body.head:
        b.add(j, Y, 0.12 * a * np.sin(2 * np.pi * u + 1.0))
    for tail in body.limbs_of("tail"):
        for k, j in enumerate(tail.joints):
            b.add(j, Y, 0.15 * a * np.sin(2 * np.pi * (u - 0.1 * k)))
    for limb in body.limbs_of("wing") + body.limbs_of("fin"):
        b.add(limb.joints[0], Z if limb.sign else Y, (limb.sign or 1.0) * 0.08 * a * np.sin(2 * np.pi * u))
    if not body.legs:
        b.add(body.spine, Z, 0.05 * a * np.sin(2 * np.pi * u))
    if all(l in ("root", "other") for l in body.labels):
        _sway_unlabelled(b, body, u, 0.05 * a)
    return b.design(cyclic=True)


# Where a waving hand is held: (out, up, forward) from its shoulder, in arm lengths.
WAVE_HAND = (0.55, 0.7, 0.1)


@register("wave", parts=("arm", "hand", "paw", "wing", "fin"))
def wave(body: Body, spec: ActionSpec, frames: int, fps: int) -> Design:
    """Hand held up, forearm waving — the right hand unless the prompt names a side, both hands
    for "both"; a quadruped waves a front paw, a bird a wing, a fish a fin. The hand is raised
    to a point above and beside the shoulder (`point_limb`), whatever direction the drawing's
    arm rests in: an arm drawn held out is raised from there, not swung over the head."""
    b = Builder(body, spec, frames, fps)
    b.set_cycles(1.5)
    a = spec.intensity
    u = b.phase()
    w = np.sin(2 * np.pi * u)
    # the limb goes up over the first 15 % and down over the last: the clip starts and ends at rest
    up = np.clip(b.s / 0.15, 0.0, 1.0) * np.clip((1.0 - b.s) / 0.15, 0.0, 1.0)
    up = up * up * (3 - 2 * up)
    w = w * up
    kind, limbs = limbs_for_part(body, spec.part, "hand")
    for limb in pick_side(limbs, spec.side):
        if kind == "arm":
            S = body.rest[limb.joints[0]]
            target = S + limb_reach(body, limb) * np.array([WAVE_HAND[0] * limb.sign, *WAVE_HAND[1:]])
            raised_arm = point_limb(body, limb, target, np.array([limb.sign, -0.3, 0.0]))
            for j, r in raised_arm.items():
                b.rot[:, j] += up[:, None] * r[None]
            if len(limb.joints) > 1:      # the forearm swings side to side about the forward axis,
                # more outwards than in: a big-headed drawing's hand would pat its head
                b.add(elbow_joint(body, limb), Z, limb.sign * a * (0.4 * w + 0.16 * up))
            if len(limb.joints) > 2:      # and the hand a little after it
                b.add(limb.end, Z, limb.sign * 0.3 * a * np.sin(2 * np.pi * u - 0.8))
            for j in body.head:
                b.add(j, Z, limb.sign * 0.08 * up)
        elif kind == "front_leg":
            b.add(limb.joints[0], X, -1.35 * up)
            if len(limb.joints) > 1:     # the paw waves from the elbow, the shin held forward
                b.add(limb.joints[1], X, -0.1 * up - 0.3 * a * w)
            b.unplant(limb.end, up > 0.02)
        else:
            b.add(limb.joints[0], Z, limb.sign * (0.6 * up + 0.4 * a * w))
            for k, j in enumerate(limb.joints[1:], 1):
                b.add(j, Z, limb.sign * 0.3 * a * np.sin(2 * np.pi * u - 0.8 * k))
    return b.design(cyclic=True)


# tail styles: (beats per second, amplitude scale, lag per joint (cycles), share at the base)
TAIL_STYLES = {None: (2.5, 1.0, 0.1, 1.0), "swish": (0.8, 1.35, 0.18, 1.0), "twitch": (4.5, 0.55, 0.05, 0.3)}


@register("wag", parts=("tail",))
def wag(body: Body, spec: ActionSpec, frames: int, fps: int) -> Design:
    """Tail wag (a wave down the tail chain); the hips follow a little. A swish is slow, wide and
    whip-like (more lag down the tail); a twitch quick and small, mostly at the tip."""
    b = Builder(body, spec, frames, fps)
    freq, scale, lag, base = TAIL_STYLES.get(spec.style, TAIL_STYLES[None])
    b.set_cycles(freq)
    a = spec.intensity * scale
    u = b.phase()
    chain = [j for t in body.limbs_of("tail") for j in t.joints]
    if not body.legs:            # a fish wags from the middle of its back: all of it behind the root
        chain = list(dict.fromkeys(backbone(body) + chain))
    for k, j in enumerate(chain):
        share = base + (1.0 - base) * k / max(len(chain) - 1, 1)      # base → 1 at the tip
        b.add(j, Y, share * min(0.45 + 0.1 * k, 0.75) * a / max(len(chain) / 3, 1.0) ** 0.5
              * np.sin(2 * np.pi * (u - lag * k)))
    for j in body.head:
        b.add(j, Z, 0.05 * a * np.sin(2 * np.pi * u))
    return b.design(cyclic=True)


@register("spin")
def spin(body: Body, spec: ActionSpec, frames: int, fps: int) -> Design:
    """Turn on the spot about the vertical axis, arms out; the feet pivot (no planted contact)."""
    b = Builder(body, spec, frames, fps)
    turns = max(1, int(round(spec.speed * spec.intensity)))
    b.turn((-1.0 if spec.direction == "right" else 1.0) * 2 * np.pi * turns)
    for arm in body.arms:
        b.add(arm.joints[0], Z, arm.sign * 0.7 * raised(b.s))
    for wing in body.limbs_of("wing"):
        b.add(wing.joints[0], Z, wing.sign * 0.3 * raised(b.s))
    b.planted[:] = False
    b.notes.append(f"spin: {turns} full turn(s) of the root about +Y; feet pivot (not planted)")
    return b.design(cyclic=False)


@register("nod", parts=("head", "neck"))
def nod(body: Body, spec: ActionSpec, frames: int, fps: int) -> Design:
    """Nods of the head and neck; with intensity above 1.2 (a bow) the spine bends too."""
    b = Builder(body, spec, frames, fps)
    b.set_cycles(1.0 if spec.intensity <= 1.2 else 0.5)
    a = spec.intensity
    u = b.phase()
    r = raised(u)
    for j in body.neck:
        b.add(j, X, 0.35 * a * r)
    for j in body.head:
        b.add(j, X, (0.3 if body.neck else 0.35) * a * r)
    if body.spine and (a > 1.2 or not (body.neck or body.legs)):
        b.add(body.spine, X, 0.3 * min(a, 1.3) * r)
    if not (body.neck or body.head or body.spine):
        b.add(0, X, 0.3 * a * r)
    return b.design(cyclic=True)


@register("sway")
def sway(body: Body, spec: ActionSpec, frames: int, fps: int) -> Design:
    """Side-to-side rocking; a chain (a lamp, a stalk) sways with a lag down its length."""
    b = Builder(body, spec, frames, fps)
    b.set_cycles(0.5)
    a = spec.intensity
    u = b.phase()
    if body.legs and body.arms:      # upright: the upper body sways over planted feet
        b.add(body.spine, Z, 0.2 * a * np.sin(2 * np.pi * u))
        b.add(body.neck + body.head, Z, -0.1 * a * np.sin(2 * np.pi * u))
        for arm in body.arms:
            b.add(arm.joints[0], Z, -0.15 * a * np.sin(2 * np.pi * u))
    elif body.legs:                  # on all fours: the body rolls, the head and tail swing
        b.add(0, Z, 0.08 * a * np.sin(2 * np.pi * u))
        b.add(body.neck + body.head, Y, 0.25 * a * np.sin(2 * np.pi * u))
    else:
        chain = body.spine + body.head
        on_trunk = [j for j in chain if j in trunk(body)]
        if len(on_trunk) >= 2:       # a trunk under a crown; a chair forks at once and rocks whole
            chain = slender(body, on_trunk)
        for k, j in enumerate(chain):
            b.add(j, Z, 0.25 * a * np.sin(2 * np.pi * (u - 0.08 * k)))
        if not chain:
            _sway_unlabelled(b, body, u, 0.15 * a)
    for tail in body.limbs_of("tail"):
        for k, j in enumerate(tail.joints):
            b.add(j, Y, 0.3 * a * np.sin(2 * np.pi * (u - 0.1 * (k + 1))))
    return b.design(cyclic=True)


def trunk(body: Body) -> set[int]:
    """Joints from the root up to the first fork (a tree's trunk up to its crown, a lamp's whole
    arm). Above a fork the branches ride on it: swaying each with its own lag would fold a
    crown drawn as one round blob."""
    children: list[list[int]] = [[] for _ in range(body.num_joints)]
    for j in range(1, body.num_joints):
        children[int(body.parents[j])].append(j)
    out, j = {0}, 0
    while len(children[j]) == 1:
        j = children[j][0]
        out.add(j)
    return out


SLENDER_RATIO = 1.6   # a joint this much thicker than the chain's thinnest is inside a blob


def slender(body: Body, chain: list[int]) -> list[int]:
    """The joints of ``chain`` where the body is thin (girth within `SLENDER_RATIO` of the
    chain's thinnest). A tree bends in its trunk: trunk joints that run up into the crown bend
    it like a sheet, so they ride on the last thin joint instead."""
    if body.girth is None or not chain:
        return chain
    g = body.girth[chain]
    return [j for j, gj in zip(chain, g) if gj <= SLENDER_RATIO * max(float(g.min()), 1e-9)]


def _sway_unlabelled(b: Builder, body: Body, u: np.ndarray, amp: float) -> None:
    """A rig without semantic labels still moves: the root rocks and every unlabelled joint
    follows with a lag growing with its depth in the tree."""
    b.add(0, Z, amp * np.sin(2 * np.pi * u))
    depth = np.zeros(body.num_joints, dtype=int)
    for j in range(1, body.num_joints):
        depth[j] = depth[body.parents[j]] + 1
    for j in range(1, body.num_joints):
        if body.labels[j] == "other":
            b.add(j, Z, 0.5 * amp * np.sin(2 * np.pi * (u - 0.08 * depth[j])))



# ----------------------------------------------------------------------------- ears

EAR_FLOP_HZ, EAR_FLOP = 1.2, 0.9        # heavy drops forward and down (rad at intensity 1)
EAR_TWITCH_HZ, EAR_TWITCH = 4.0, 0.35   # quick small flicks (rad)


def _ear_chains(body: Body) -> list:
    return sorted(body.limbs_of("ear"), key=lambda l: -l.sign)


@register("ear_flop", "wag", parts=("ear",))
def ear_flop(body: Body, spec: ActionSpec, frames: int, fps: int) -> Design:
    """Ears flop: each drops forward and out from the head and swings back up, the tip lagging
    the base (a floppy ear bends along its length); the two ears a little out of step."""
    b = Builder(body, spec, frames, fps)
    b.set_cycles(EAR_FLOP_HZ)
    a = min(spec.intensity, 1.2)
    for e, ear in enumerate(_ear_chains(body)):
        for k, j in enumerate(ear.joints):
            drop = raised(b.phase(-0.12 * k - 0.15 * e))
            share = 1.0 if k == 0 else 0.5
            b.add(j, X, share * EAR_FLOP * a * drop)
            b.add(j, Z, -(ear.sign or 1.0) * share * 0.4 * EAR_FLOP * a * drop)
    return b.design(cyclic=True)


@register("ear_twitch", "wag", parts=("ear",))
def ear_twitch(body: Body, spec: ActionSpec, frames: int, fps: int) -> Design:
    """Ears twitch: quick small swivels and flicks, one ear and then the other, in bursts."""
    b = Builder(body, spec, frames, fps)
    b.set_cycles(EAR_TWITCH_HZ)
    a = min(spec.intensity, 1.4)
    u = b.phase()
    bursts = max(1, int(round(b.cycles / 4)))                   # an ear's turn every 4 flicks
    for e, ear in enumerate(_ear_chains(body)):
        turn = raised(bursts * b.s + 0.5 * e) ** 0.5              # (T,) 0…1: this ear's turn
        flick = np.sin(2 * np.pi * u) * turn
        # about the ear's own length (Y) a flick would only twist it: out-and-in about Z, forward about X
        b.add(ear.joints[0], Z, -(ear.sign or 1.0) * EAR_TWITCH * a * flick)
        b.add(ear.joints[0], X, 0.5 * EAR_TWITCH * a * np.abs(flick))
    return b.design(cyclic=True)
