"""Key poses (crouch, take-off extension, tuck) and the held states built from them: sit, lie
down, crouch, kneel, bow, stretch, reach up and stand up. A held state is not cyclic: the body
goes there, holds, and comes back only when the verb is a gesture (a bow) — "sits down" stays
down until a later segment ("then stands up") brings it back."""

from __future__ import annotations

import numpy as np

from pipeline.motion.body import Body
from pipeline.motion.library.base import (
    Builder,
    Design,
    X,
    Z,
    chain_bend_axis,
    keyed,
    pick_side,
    pose,
    register,
    upright,
)
from pipeline.motion.library.contacts import joint_positions
from pipeline.motion.library.reach import limb_reach, point_limb
from pipeline.motion.spec import ActionSpec


def crouch(body: Body, depth: float) -> np.ndarray:
    """Legs folded (feet stay under the hips), torso forward, arms back, chains compressed."""
    p = pose(body)
    for leg in body.legs:
        p[leg.joints[0], X] -= 0.55 * depth
        if len(leg.joints) > 1:
            p[leg.joints[1], X] += 1.1 * depth
    for arm in body.arms:
        p[arm.joints[0], X] += 0.5 * depth
    bend = chain_bend_axis(body)
    for k, j in enumerate(body.spine):
        if not body.legs:      # a legless chain (a lamp) folds in a zig-zag: its squash
            p[j] += (0.6 if k % 2 == 0 else -0.6) * depth * bend
        elif upright(body):
            p[j, X] += 0.3 * depth
    for j in body.head:
        p[j, X] -= 0.3 * depth if not body.legs else 0.0
    for wing in body.limbs_of("wing"):
        p[wing.joints[0], Z] -= wing.sign * 0.3 * depth
    for tail in body.limbs_of("tail"):
        for j in tail.joints:
            p[j, X] -= 0.3 * depth
    return p


def extend(body: Body, amount: float) -> np.ndarray:
    """Take-off: legs straight and slightly behind, arms (wings) up, chain stretched back."""
    p = pose(body)
    for leg in body.legs:
        p[leg.joints[0], X] += 0.1 * amount
    for arm in body.arms:
        p[arm.joints[0], X] -= 1.2 * amount
    bend = chain_bend_axis(body)
    for k, j in enumerate(body.spine):
        if not body.legs:
            p[j] += (-0.15 if k % 2 == 0 else 0.15) * amount * bend
        elif upright(body):
            p[j, X] -= 0.08 * amount
    for wing in body.limbs_of("wing"):
        p[wing.joints[0], Z] += wing.sign * 0.9 * amount
    for tail in body.limbs_of("tail"):
        for j in tail.joints:
            p[j, X] += 0.25 * amount
    return p


def tuck(body: Body, amount: float) -> np.ndarray:
    p = crouch(body, 0.5 * amount)
    for arm in body.arms:
        p[arm.joints[0], X] -= 0.9 * amount
    return p



# ----------------------------------------------------------------------------- held states

ARRIVE = 0.35       # fraction of a segment spent getting into a held pose


def hold(b: Builder, target: np.ndarray, returns: bool) -> None:
    """Rest → ``target`` (J, 3) over the first `ARRIVE` of the segment, then held; back to rest
    over the last `ARRIVE` when ``returns``."""
    if returns:
        b.rot += keyed([0.0, ARRIVE, 1 - ARRIVE, 1.0], [pose(b.body), target, target, pose(b.body)], b.s, False)
    else:
        b.rot += keyed([0.0, ARRIVE, 1.0], [pose(b.body), target, target], b.s, False)


def ancestors(body: Body, j: int) -> list[int]:
    out, j = [], int(body.parents[j])
    while j >= 0:
        out.append(j)
        j = int(body.parents[j])
    return out


def legs_stay(p: np.ndarray, body: Body) -> np.ndarray:
    """Undo, at the top of every leg, the pitch (X) its ancestors were given, so a body tipped
    about its hips keeps its legs where they were (adds to ``p`` in place and returns it)."""
    for leg in body.legs:
        p[leg.joints[0], X] -= sum(p[a, X] for a in ancestors(body, leg.joints[0]))
    return p


def pitch_body(body: Body, angle: float) -> np.ndarray:
    """Tip the body forward (+) about the hips: the root, and a little of it in each spine
    joint for an upright body; legs unchanged."""
    p = pose(body)
    p[0, X] += angle
    return legs_stay(p, body)


def sit_pose(body: Body, depth: float = 1.0) -> np.ndarray:
    """Upright: thighs forward, shins down, torso a little forward. On all fours: the rear goes
    down, the hind legs fold under, the front legs stay straight. Legless: the chain folds."""
    if not body.legs:
        return curl_down(body, 0.9 * depth)
    if upright(body):
        p = pose(body)
        arms = bool(body.arms)
        for leg in body.legs:     # a person sits on the floor, feet in front; a bird on its feet
            p[leg.joints[0], X] -= (1.4 if arms else 1.3) * depth
            if len(leg.joints) > 1:
                p[leg.joints[1], X] += (0.4 if arms else 1.42) * depth
        for j in body.spine:
            p[j, X] += 0.25 * depth / max(len(body.spine), 1) * 2
        for arm in body.arms:
            p[arm.joints[0], X] -= 0.4 * depth
        return p
    p = pose(body)
    p[0, X] -= 0.55 * depth                              # nose up, rear down
    legs_stay(p, body)
    for leg in body.legs:        # hind thighs forward under the body, shins down: the rear sits
        if not leg.front:
            p[leg.joints[0], X] -= 1.4 * depth
            if len(leg.joints) > 1:
                p[leg.joints[1], X] += 1.42 * depth
    for j in body.neck + body.head:
        p[j, X] -= 0.15 * depth
    return p


def lie_pose(body: Body) -> np.ndarray:
    """On all fours: every leg folds under the body. Upright: lean back as far as the root and
    spine allow with the legs out in front (a person lies back). Legless: the chain folds."""
    if not body.legs:
        return curl_down(body, 1.1)
    p = pose(body)
    if upright(body) and body.arms:
        p[0, X] -= 0.55
        legs_stay(p, body)
        for leg in body.legs:
            p[leg.joints[0], X] -= 1.0
        for j in body.spine:
            p[j, X] -= 0.36
        for arm in body.arms:
            p[arm.joints[0], Z] += arm.sign * 0.3
        return p
    for leg in body.legs:       # every thigh forward, every shin down: the belly reaches the floor
        p[leg.joints[0], X] -= 1.4
        if len(leg.joints) > 1:
            p[leg.joints[1], X] += 1.42
    for j in body.neck:
        p[j, X] -= 0.1
    return p


def curl_down(body: Body, amount: float) -> np.ndarray:
    """A legless chain (a lamp, a fish) bends every joint the same way, in whichever of the two
    directions of its bend plane brings its top lower."""
    chain = body.spine + body.neck + body.head
    axis = chain_bend_axis(body)
    best, lowest = pose(body), np.inf
    for sign in (1.0, -1.0):
        p = pose(body)
        for j in chain:
            p[j] += sign * amount / max(len(chain), 1) * 2.0 * axis
        top = joint_positions(body, p[None])[0, :, 1].max()
        if top < lowest:
            best, lowest = p, top
    return best


def kneel_pose(body: Body, spec: ActionSpec) -> np.ndarray:
    """Upright: one knee (the right unless named) down, the other foot in front. On all fours:
    the front legs fold, the chest goes down."""
    p = pose(body)
    if not body.legs:
        return crouch(body, 0.8)
    if upright(body):
        down = pick_side(body.legs, spec.side)
        for leg in body.legs:
            if leg in down:
                p[leg.joints[0], X] += 0.0
                if len(leg.joints) > 1:
                    p[leg.joints[1], X] += 1.4
            else:
                p[leg.joints[0], X] -= 1.35
                if len(leg.joints) > 1:
                    p[leg.joints[1], X] += 1.35
        return p
    p[0, X] += 0.3
    legs_stay(p, body)
    for leg in body.legs:
        if leg.front and len(leg.joints) > 1:
            p[leg.joints[1], X] += 1.2
    return p


def bow_pose(body: Body, depth: float) -> np.ndarray:
    """Upright: tip forward at the hips, spine and neck follow. On all fours: a play bow (chest
    down). Legless: the chain folds forward."""
    if not body.legs:
        p = pose(body)
        axis = chain_bend_axis(body)
        for j in body.spine + body.neck + body.head:
            p[j] += 0.35 * depth * axis
        return p
    p = pitch_body(body, 0.55 * depth)
    for j in body.spine:
        p[j, X] += 0.3 * depth
    for j in body.neck + body.head:
        p[j, X] += 0.3 * depth
    if not upright(body):     # play bow: the front legs fold instead of the back tipping
        p[0, X] = 0.35 * depth
        p = legs_stay(p, body)
        for leg in body.legs:
            if leg.front and len(leg.joints) > 1:
                p[leg.joints[1], X] += 0.9 * depth
    return p


def reach_up_pose(body: Body, spec: ActionSpec) -> np.ndarray:
    """Both hands (or the named one) straight up above the shoulders; a wing or front paw up
    when there are no arms; a legless chain stretches tall."""
    p = pose(body)
    arms = body.arms
    if arms:
        for arm in (pick_side(arms, spec.side) if spec.side in ("left", "right") else
                    pick_side(arms, "both")):
            S = body.rest[arm.joints[0]]
            target = S + np.array([0.1 * arm.sign, 0.95, 0.1]) * limb_reach(body, arm)
            for j, r in point_limb(body, arm, target, np.array([arm.sign, 0.0, -1.0])).items():
                p[j] = r
        for j in body.spine:
            p[j, X] -= 0.1
        return p
    for wing in body.limbs_of("wing"):
        p[wing.joints[0], Z] += wing.sign * 1.1
    for leg in pick_side([l for l in body.legs if l.front], spec.side):
        p[leg.joints[0], X] -= 1.1
    if not body.legs:
        return extend(body, 0.8)
    return p


def stretch_pose(body: Body, spec: ActionSpec) -> np.ndarray:
    """Upright: arms up, back arched. On all fours: front legs forward, chest low, rear up
    (a cat's stretch)."""
    if upright(body) or not body.legs:
        p = reach_up_pose(body, spec)
        for j in body.spine:
            p[j, X] -= 0.15
        for wing in body.limbs_of("wing"):
            p[wing.joints[0], Z] += wing.sign * 0.3
        return p
    p = pose(body)
    p[0, X] += 0.3
    legs_stay(p, body)
    for leg in body.legs:
        if leg.front:
            p[leg.joints[0], X] -= 0.9
    for j in body.neck:
        p[j, X] -= 0.2
    return p


def _held(name: str, label: str, make, returns: bool):
    def generator(body: Body, spec: ActionSpec, frames: int, fps: int) -> Design:
        b = Builder(body, spec, frames, fps)
        hold(b, make(body, spec), returns)
        return b.design(cyclic=False)
    generator.__name__ = name
    generator.__doc__ = f"Held state '{name}': {make.__doc__.splitlines()[0] if make.__doc__ else ''}"
    register(name, label)(generator)
    return generator


sit = _held("sit", "idle", lambda body, spec: sit_pose(body, min(spec.intensity, 1.05)), returns=False)


# A person lying flat turns the root a quarter turn, past the rig's standing ROM: the lie-down
# program allows this range (and no other verb does).
LIE_FLAT_PITCH = np.pi / 2
LIE_ROOT_LIMIT = LIE_FLAT_PITCH + 0.2
FRONT_WORDS = ("front", "belly", "stomach", "tummy", "face")


def lies_flat(body: Body) -> bool:
    """A body with arms and legs under a vertical spine (a person) lies down flat."""
    return upright(body) and bool(body.arms)


def lie_flat_pose(body: Body, face_down: bool) -> np.ndarray:
    """Lying flat: the root pitched a quarter turn back (on the back, face up) or forward (on
    the front), legs straight on in line with the body, arms by the sides, the head raised a
    little off the floor."""
    p = pose(body)
    p[0, X] = LIE_FLAT_PITCH if face_down else -LIE_FLAT_PITCH
    for leg in body.legs:
        if len(leg.joints) > 1:
            p[leg.joints[1], X] += 0.1
    for arm in body.arms:
        p[arm.joints[0], Z] += arm.sign * 0.25
    for j in body.neck + body.head:
        p[j, X] += (-0.15 if face_down else 0.15) / max(len(body.neck + body.head), 1)
    return p


def lie_flat_keys(body: Body, face_down: bool) -> tuple[list[float], list[np.ndarray]]:
    """Key times and poses of lying down flat: onto the seat first (or the knees, face down),
    then back (forward) until flat, then held."""
    via = sit_pose(body, 0.8) if not face_down else kneel_pose(body, ActionSpec("kneel", side="both"))
    return [0.0, 0.18, ARRIVE, 1.0], [pose(body), via, lie_flat_pose(body, face_down), lie_flat_pose(body, face_down)]


def stands_tall(body: Body) -> bool:
    """A legless object more than half again as tall as it is wide or deep (a tree, a bottle, a
    lamp): it lies down, or starts a roll, by tipping over along its length."""
    extent = np.ptp(body.rest, axis=0)
    return not body.legs and body.morphology == "non-living" and extent[1] > 1.5 * max(extent[0], extent[2])


def tipped_over(body: Body) -> np.ndarray:
    """A tall object fallen onto its back: the root pitched a quarter turn back, the rest as drawn."""
    p = pose(body)
    p[0, X] = -LIE_FLAT_PITCH
    return p


@register("lie", "idle")
def lie(body: Body, spec: ActionSpec, frames: int, fps: int) -> Design:
    """Lie down. A person lies flat on the back ("on its front": face down), through sitting
    (kneeling): the body ends horizontal with the hips on the floor; a tall object tips over.
    Other bodies fold their legs under them, or their chain down (`lie_pose`)."""
    b = Builder(body, spec, frames, fps)
    if stands_tall(body):
        hold(b, tipped_over(body), returns=False)
        b.root_limit = LIE_ROOT_LIMIT
        return b.design(cyclic=False)
    if not lies_flat(body):
        hold(b, lie_pose(body), returns=False)
        return b.design(cyclic=False)
    times, poses = lie_flat_keys(body, spec.style == "front")
    b.rot += keyed(times, poses, b.s, False)
    b.root_limit = LIE_ROOT_LIMIT
    return b.design(cyclic=False)
crouch_down = _held("crouch", "idle", lambda body, spec: (crouch(body, min(1.3 * spec.intensity, 1.3)) if body.legs
                                                         else curl_down(body, 0.8)), returns=False)
kneel = _held("kneel", "nod", kneel_pose, returns=False)
bow = _held("bow", "nod", lambda body, spec: bow_pose(body, min(spec.intensity, 1.2)), returns=True)
stretch = _held("stretch", "idle", stretch_pose, returns=True)
reach_up = _held("reach", "wave", reach_up_pose, returns=False)


@register("stand_up", "idle")
def stand_up(body: Body, spec: ActionSpec, frames: int, fps: int) -> Design:
    """Stand up from sitting: the sit pose back to rest (after another held state the sequence
    blends from wherever that one ended, see `pipeline.motion.compose`)."""
    b = Builder(body, spec, frames, fps)
    b.rot += keyed([0.0, 1 - ARRIVE, 1.0], [sit_pose(body), pose(body), pose(body)], b.s, False)
    return b.design(cyclic=False)
