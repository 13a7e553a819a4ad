"""Gaits: walk, run and crawl on any number of legs."""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import numpy as np

from pipeline.motion.body import Body, Limb
from pipeline.motion.library.base import (
    Builder,
    Design,
    X,
    Y,
    Z,
    apply_direction,
    loops,
    gait_wave,
    lateral_sign,
    raised,
    register,
    swing_bump,
    upright,
)
from pipeline.motion.spec import ActionSpec

# ----------------------------------------------------------------------------- gaits

@dataclass(frozen=True)
class Gait:
    freq: float          # cycles per second at speed 1
    duty: float          # fraction of the cycle a foot is planted
    hip: float           # hip swing amplitude (rad)
    hip_bias: float      # + = legs behind the body
    knee_stance: float
    knee_swing: float
    arm: float
    elbow: float
    lean: float          # forward lean per spine joint
    pelvis_yaw: float
    pattern: str         # alternate | lateral | trot
    leg_lift: float = 0.3   # swing-phase raise about the lift axis (sideways legs)


GAITS = {
    "walk": Gait(1.0, 0.60, 0.30, 0.0, 0.06, 0.85, 0.30, 0.20, 0.03, 0.06, "lateral"),
    "run": Gait(1.5, 0.40, 0.50, -0.05, 0.22, 1.05, 0.55, 1.00, 0.12, 0.05, "trot"),
    "crawl": Gait(0.6, 0.70, 0.22, -0.35, 0.55, 0.55, 0.20, 0.40, 0.25, 0.03, "lateral"),
}


def leg_phase(leg: Limb, body: Body, pattern: str) -> float:
    """Cycle offset of a leg. Bipeds alternate; quadrupeds walk in the lateral sequence
    (LH 0, LF ¼, RH ½, RF ¾) and run at a trot (diagonal pairs together); with more than two
    legs a side, every other leg of a side and the in-between legs of the other side step
    together (an insect's tripod, a spider's tetrapod)."""
    quad = any(l.front for l in body.legs)
    right = 0.5 if leg.sign < 0 else 0.0
    if max(sum(l.side == side for l in body.legs) for side in ("left", "right")) > 2:
        return (right + 0.5 * (leg.order % 2)) % 1.0   # many legs: alternating tetrapods
    if not quad:
        return (right + 0.5 * (leg.order % 2)) % 1.0
    if pattern == "trot":
        return (right + (0.5 if leg.front else 0.0)) % 1.0
    return (right + (0.25 if leg.front else 0.0)) % 1.0


WADDLE_ROLL = 0.12     # side-to-side roll (rad) of a walking bird's body
MIN_STRIDE = 0.08      # hip swing at least this fraction of the body height at the foot (short legs)
MAX_HIP_SWING = 0.6
SIDESTEP_SWING = 0.6      # share of the forward hip swing a leg can swing out to the side
IN_PLACE_SWING = 0.0      # share of the stance sweep kept in place: none, or the feet push the body along
SPLAYED_KNEE_LIFT = 0.2   # rad the knee of a splayed leg adds to the hip's lift in the swing


def leg_axes(body: Body, leg: Limb) -> tuple[np.ndarray, np.ndarray]:
    """(swing, lift) rotation axes of a leg's top joint: a rotation about ``swing`` moves the foot
    forwards (−X for a leg hanging straight down), one about ``lift`` raises it (zero for a
    hanging leg, about ±Z for a spider's sideways leg, where an X rotation would only twist it).
    A splayed leg (see `leg_hangs`) swings about the vertical, which sweeps its foot forwards
    at a constant height: about a tilted axis the planted foot would rise and fall with the
    swing, and with eight feet taking turns the body would bob and sink into the floor."""
    d = body.rest[leg.end] - body.rest[leg.joints[0]]
    d = d / max(np.linalg.norm(d), 1e-9)
    lift = np.cross(d, [0.0, 1.0, 0.0])
    if not leg_hangs(body, leg):
        return np.array([0.0, -1.0 if d[0] >= 0 else 1.0, 0.0]), lift
    swing = np.cross(d, [0.0, 0.0, 1.0])
    swing = swing / np.linalg.norm(swing) if np.linalg.norm(swing) > 1e-6 else np.array([-1.0, 0, 0])
    return swing, lift


def leg_hangs(body: Body, leg: Limb) -> bool:
    """Does the leg hang under the body (within 50° of straight down, hip to tip)? A person's,
    a dog's, a bird's legs and a spider's drawn from the front do; a spider's stood up from a
    drawing seen from above splay out sideways."""
    d = body.rest[leg.end] - body.rest[leg.joints[0]]
    return bool(d[1] < -np.cos(np.radians(50)) * np.linalg.norm(d))


def gait(body: Body, spec: ActionSpec, frames: int, fps: int, name: str) -> Design:
    """walk / run / crawl on any number of legs."""
    g = GAITS[name]
    b = Builder(body, spec, frames, fps)
    sideways = spec.path == "sideways"
    if sideways and not all(leg_hangs(body, l) for l in body.legs):
        b.notes.append("legs splayed out to the sides cannot step sideways: they keep stepping forward")
    b.set_cycles(g.freq)
    a = spec.intensity
    leg_u: dict[str, np.ndarray] = {}
    for leg in body.legs:
        u = b.phase(leg_phase(leg, body, g.pattern))
        top, rest = leg.joints[0], leg.joints[1:]
        swing, lift = leg_axes(body, leg)
        hip = max(g.hip, min(MIN_STRIDE * body.height / leg.length, MAX_HIP_SWING)) * a
        if spec.path == "in_place":      # marching on the spot: the knees lift, the feet stay under
            hip *= IN_PLACE_SWING
        if sideways and leg_hangs(body, leg):
            # stepping sideways: the leg swings out and in about the forward axis, the same way
            # on both sides, so the planted feet push the body across with the facing kept
            swing = np.array([0.0, 0.0, lateral_sign(spec)])
            hip *= SIDESTEP_SWING
        b.rot[:, top] += np.outer(hip * gait_wave(u, g.duty), swing)
        b.rot[:, top] += np.outer(g.leg_lift * a * swing_bump(u, g.duty), lift)
        if leg_hangs(body, leg):
            b.add(top, X, g.hip_bias)
            if spec.path == "in_place":
                b.add(top, X, -0.5 * a * swing_bump(u, g.duty))     # thigh up, as in marching
            if rest:
                b.add(rest[0], X, g.knee_stance + g.knee_swing * a * swing_bump(u, g.duty))
        elif rest:
            # A splayed leg (a spider stood on its legs) keeps the bend of its rest pose; an X
            # rotation would twist it. Its tip lifts clear during the swing.
            b.rot[:, rest[0]] += np.outer(SPLAYED_KNEE_LIFT * a * swing_bump(u, g.duty),
                                          lift / max(np.linalg.norm(lift), 1e-9))
        b.unplant(leg.end, ~(np.mod(u, 1.0) < g.duty))
        if not leg.front and leg.order == 0:
            leg_u.setdefault(leg.side, u)
    left_u = leg_u.get("left", b.phase())
    right_u = leg_u.get("right", left_u + 0.5)
    for arm in body.arms:   # arms swing against the leg of their side; extra pairs alternate
        u = (left_u if arm.sign >= 0 else right_u) + 0.5 * (arm.order % 2)
        b.add(arm.joints[0], X, g.arm * a * np.cos(2 * np.pi * u) * (0.3 if sideways else 1.0))
        if len(arm.joints) > 1:
            b.add(arm.joints[1], X, -(g.elbow + 0.2 * raised(u + 0.5)))
    for wing in body.limbs_of("wing"):   # a walking bird keeps its wings folded
        b.add(wing.joints[0], Z, -wing.sign * 0.25)
    yaw = g.pelvis_yaw * a * np.cos(2 * np.pi * left_u) * (0.0 if sideways else 1.0)
    if body.spine and body.arms:
        b.add(0, Y, -yaw)                                  # pelvis turns with the forward leg
        b.add(body.spine, Y, 2 * yaw / len(body.spine))   # shoulders counter-rotate
    if upright(body) and not body.arms and len(body.legs) == 2:
        # a bird waddles: the body rolls over the planted foot, the neck rights the head
        roll = WADDLE_ROLL * a * np.cos(2 * np.pi * (left_u - g.duty / 2))
        b.add(0, Z, -roll)
        b.add(body.neck[:1] or body.head[:1], Z, roll)
    lean = g.lean if upright(body) else 0.0
    b.add(body.spine, X, lean)
    for j in body.neck + body.head:                        # a small head bob, twice per cycle
        b.add(j, X, 0.04 * a * np.sin(4 * np.pi * left_u) - lean * len(body.spine) / 2
              / max(len(body.neck + body.head), 1))
    for tail in body.limbs_of("tail"):
        for k, j in enumerate(tail.joints):
            b.add(j, Y, 0.12 * a * np.sin(2 * np.pi * (left_u - 0.1 * (k + 1))))
    apply_direction(b, spec)
    return b.design(cyclic=loops(spec))




for _name in GAITS:
    register(_name)(partial(gait, name=_name))
