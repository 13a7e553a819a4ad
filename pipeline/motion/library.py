"""The procedural action library: dense joint-rotation trajectories per (morphology, action).

Cyclic actions follow the paper's periodic primitives R_{t,j} = A_j sin(2πωt + φ_j) + b_j, with
left/right limbs half a cycle apart, pelvis–spine counter-rotation and arms swinging against the
legs. One deliberate exception: the hip swing of a gait uses a skewed periodic waveform — linear
(constant angular speed) while the foot is planted, a smooth cubic return while it swings. With a
pure sinusoid the planted foot would slow to a stop at every step, the derived root speed would
drop to zero twice a cycle, and a walking duty factor above one half (double support) would make
the two planted feet move against each other. Transient actions (jump, kick, punch, bow, spin)
are key poses — anticipation, action, follow-through, recovery — joined by monotone cubic
(PCHIP) interpolation, which never overshoots a key and so never leaves the joint limits.

Rotation conventions (the rest pose faces +Z, left is +X, up is +Y): a negative X rotation swings
a downward limb forward, a positive X rotation bends a knee (shin backwards) or tips a neck or
spine forward; a rotation of ``sign * θ`` about Z raises a left (+X) or right (−X) arm or wing.
Root travel and height are not designed here: `pipeline.motion.grounding` derives them from the
feet the design plants.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial

import numpy as np
from scipy.interpolate import CubicSpline, PchipInterpolator

from pipeline.motion.body import Body, Limb
from pipeline.motion.types import ActionSpec

X, Y, Z = 0, 1, 2


@dataclass
class Design:
    """A dense procedural motion before projection onto NURBS.

    rot: (T, J, 3) axis-angle; planted: (T, n_contacts) bool, columns follow
    ``body.contact_joints``; cyclic: joint rotations loop; cycles: whole cycles over the clip;
    flight_step: (T−1, 3) extra root displacement per frame in the character's frame (+Z
    forward), applied only on steps with no planted foot; air: (T,) height added above the
    grounded root; heading: (T,) yaw of the whole body (radians, +left).
    """

    rot: np.ndarray
    planted: np.ndarray
    cyclic: bool
    cycles: int
    flight_step: np.ndarray
    air: np.ndarray
    heading: np.ndarray
    notes: list[str] = field(default_factory=list)


class _Builder:
    """Accumulates rotations for one design; every generator below drives one of these."""

    def __init__(self, body: Body, spec: ActionSpec, frames: int, fps: int):
        self.body, self.spec, self.T, self.fps = body, spec, frames, fps
        self.s = np.arange(frames) / (frames - 1)
        self.rot = np.zeros((frames, body.num_joints, 3))
        self.planted = np.ones((frames, len(body.contact_joints)), dtype=bool)
        self.flight_step = np.zeros((frames - 1, 3))
        self.air = np.zeros(frames)
        self.heading = np.zeros(frames)
        self.cycles = 1
        self.notes: list[str] = []

    @property
    def duration(self) -> float:
        return (self.T - 1) / self.fps

    def set_cycles(self, freq_hz: float) -> int:
        """Whole cycles over the clip closest to ``freq_hz`` × speed (at least one)."""
        self.cycles = max(1, int(round(self.duration * freq_hz * self.spec.speed)))
        return self.cycles

    def phase(self, offset: float = 0.0) -> np.ndarray:
        """(T,) cycle phase u = ±cycles·s + offset (reversed for a backwards direction)."""
        sign = -1.0 if self.spec.direction == "backward" else 1.0
        return sign * self.cycles * self.s + offset

    def add(self, joints, axis: int, values) -> None:
        for j in np.atleast_1d(joints):
            self.rot[:, int(j), axis] += values

    def unplant(self, joint: int, mask: np.ndarray | None = None) -> None:
        if joint in self.body.contact_joints:
            col = self.body.contact_joints.index(joint)
            self.planted[:, col] &= ~(np.ones(self.T, bool) if mask is None else mask)

    def travel(self, metres_per_second: float) -> None:
        """Forward (or backward) root speed on frames with no planted foot."""
        sign = -1.0 if self.spec.direction == "backward" else 1.0
        self.flight_step[:, Z] = sign * metres_per_second * self.spec.speed / self.fps

    def turn(self, total_yaw: float) -> None:
        self.heading = total_yaw * self.s

    def design(self, cyclic: bool) -> Design:
        return Design(self.rot, self.planted, cyclic, self.cycles, self.flight_step, self.air,
                      self.heading, self.notes)


# ----------------------------------------------------------------------------- waveforms

def gait_wave(u: np.ndarray, duty: float) -> np.ndarray:
    """Skewed periodic "forwardness" of a leg: +1 → −1 linearly over the stance [0, duty), then a
    cubic Hermite return matching the stance slope at both ends (C¹; it overshoots ±1 slightly,
    the leg's retraction before touch-down)."""
    u = np.mod(u, 1.0)
    out = np.empty_like(u)
    st = u < duty
    out[st] = 1.0 - 2.0 * u[st] / duty
    tau = (u[~st] - duty) / (1.0 - duty)
    m = -2.0 / duty * (1.0 - duty)                 # stance slope in swing-interval units
    h00, h10 = 2 * tau**3 - 3 * tau**2 + 1, tau**3 - 2 * tau**2 + tau
    h01, h11 = -2 * tau**3 + 3 * tau**2, tau**3 - tau**2
    out[~st] = -h00 + m * h10 + h01 + m * h11
    return out


def swing_bump(u: np.ndarray, duty: float) -> np.ndarray:
    """0 during stance, a sin² bump peaking mid-swing (knee flexion that lifts the foot)."""
    u = np.mod(u, 1.0)
    tau = np.clip((u - duty) / (1.0 - duty), 0.0, 1.0)
    return np.where(u < duty, 0.0, np.sin(np.pi * tau) ** 2)


def raised(u: np.ndarray) -> np.ndarray:
    """(1 − cos 2πu)/2: a sinusoid starting and ending each cycle at 0."""
    return 0.5 * (1.0 - np.cos(2 * np.pi * u))


def keyed(times, poses, s: np.ndarray, periodic: bool) -> np.ndarray:
    """Interpolate key poses (K, ...) at times in [0, 1] to samples s: periodic cubic spline for
    cycles (the last key must equal the first), PCHIP for one-off actions."""
    times, poses = np.asarray(times, float), np.asarray(poses, float)
    if periodic:
        return CubicSpline(times, poses, axis=0, bc_type="periodic")(np.mod(s, 1.0))
    return PchipInterpolator(times, poses, axis=0)(np.clip(s, 0.0, 1.0))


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
    b = _Builder(body, spec, frames, fps)
    b.set_cycles(g.freq)
    a = spec.intensity
    leg_u: dict[str, np.ndarray] = {}
    for leg in body.legs:
        u = b.phase(leg_phase(leg, body, g.pattern))
        top, rest = leg.joints[0], leg.joints[1:]
        swing, lift = leg_axes(body, leg)
        hip = max(g.hip, min(MIN_STRIDE * body.height / leg.length, MAX_HIP_SWING)) * a
        b.rot[:, top] += np.outer(hip * gait_wave(u, g.duty), swing)
        b.rot[:, top] += np.outer(g.leg_lift * a * swing_bump(u, g.duty), lift)
        if leg_hangs(body, leg):
            b.add(top, X, g.hip_bias)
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
        b.add(arm.joints[0], X, g.arm * a * np.cos(2 * np.pi * u))
        if len(arm.joints) > 1:
            b.add(arm.joints[1], X, -(g.elbow + 0.2 * raised(u + 0.5)))
    for wing in body.limbs_of("wing"):   # a walking bird keeps its wings folded
        b.add(wing.joints[0], Z, -wing.sign * 0.25)
    yaw = g.pelvis_yaw * a * np.cos(2 * np.pi * left_u)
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
    _apply_direction(b, spec)
    return b.design(cyclic=spec.direction not in ("left", "right", "circle"))


def _apply_direction(b: _Builder, spec: ActionSpec) -> None:
    """Turn the heading for left / right / circle. The body turns while at most one foot is
    planted (a single foot can pivot; two planted feet would be dragged round)."""
    total = {"left": np.pi / 2, "right": -np.pi / 2, "circle": 2 * np.pi}.get(spec.direction, 0.0)
    if not total:
        return
    step_planted = (b.planted[1:] & b.planted[:-1]).sum(1) if b.planted.shape[1] else np.zeros(b.T - 1)
    rate = np.where(step_planted <= 1, 1.0, 0.02)
    if b.planted.shape[1] > 2 or not (step_planted <= 1).any():
        rate = np.ones(b.T - 1)     # on all fours some feet always pivot; turn evenly
    b.heading = total * np.concatenate([[0.0], np.cumsum(rate)]) / rate.sum()
    b.notes.append(f"turning {spec.direction}: heading changes by {np.degrees(total):.0f}°; "
                   "the clip does not loop in place")


# ----------------------------------------------------------------------------- poses

def pose(body: Body) -> np.ndarray:
    return np.zeros((body.num_joints, 3))


def upright(body: Body) -> bool:
    """Legs under a vertical spine (bipeds, birds). On all fours the front legs hang from the
    spine, so bending it would slide the front feet against the hind ones."""
    return bool(body.legs) and not any(l.front for l in body.legs)


def chain_bend_axis(body: Body) -> np.ndarray:
    """Unit axis a legless chain folds about: the normal of the plane its rest joints lie in (a
    lamp drawn flat folds in the drawing's plane, where the fold shows), X when they span no
    clear plane (a straight pole, a solid object)."""
    pts = body.rest - body.rest.mean(0)
    vals, vecs = np.linalg.eigh(pts.T @ pts)              # ascending
    if vals[1] < 4.0 * vals[0] + 1e-12:
        return np.array([1.0, 0.0, 0.0])
    n = vecs[:, 0]
    return n if n[np.argmax(np.abs(n))] > 0 else -n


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


def _airborne(b: _Builder, s: np.ndarray, start: float, end: float, height: float) -> np.ndarray:
    """Mask of flight frames and a parabolic height over [start, end] of the phase s ∈ [0,1)."""
    s = np.mod(s, 1.0)
    inside = (s > start) & (s < end)
    x = np.clip((s - start) / (end - start), 0.0, 1.0)
    b.air += np.where(inside, 4 * height * x * (1 - x), 0.0)
    return inside


HOP_HEIGHT = 0.22   # apex of a hop above the ground, fraction of the body height at intensity 1


def hop(body: Body, spec: ActionSpec, frames: int, fps: int) -> Design:
    """Repeated two-footed (or all-footed, or base) hops: crouch, push off, fly, land, absorb."""
    b = _Builder(body, spec, frames, fps)
    b.set_cycles(1.0)
    a = spec.intensity
    keys = [0.0, 0.22, 0.38, 0.6, 0.78, 0.9, 1.0]
    poses = [pose(body), crouch(body, 0.6 * a), extend(body, 0.5 * a), tuck(body, 0.4 * a),
             extend(body, 0.2 * a), crouch(body, 0.45 * a), pose(body)]
    u = b.phase()
    b.rot += keyed(keys, poses, u, periodic=True)
    flying = _airborne(b, u, 0.38, 0.78, HOP_HEIGHT * body.height * min(a, 1.6))
    for j in body.contact_joints:
        b.unplant(j, flying)
    b.travel(0.35 * body.height * 2.5)   # about a third of the body height per hop
    _apply_direction(b, spec)
    return b.design(cyclic=spec.direction not in ("left", "right", "circle"))


def jump(body: Body, spec: ActionSpec, frames: int, fps: int) -> Design:
    """One jump: anticipation crouch, take-off, tucked flight, landing, absorb, recover."""
    b = _Builder(body, spec, frames, fps)
    a = spec.intensity
    keys = [0.0, 0.2, 0.34, 0.5, 0.64, 0.76, 1.0]
    poses = [pose(body), crouch(body, min(1.0 * a, 1.25)), extend(body, 0.8 * a), tuck(body, 0.7 * a),
             extend(body, 0.25 * a), crouch(body, min(0.8 * a, 1.25)), pose(body)]
    b.rot += keyed(keys, poses, b.s, periodic=False)
    flying = _airborne(b, b.s, 0.36, 0.64, 0.3 * body.height * min(a, 1.6))
    for j in body.contact_joints:
        b.unplant(j, flying)
    return b.design(cyclic=False)


# ----------------------------------------------------------------------------- movers without legs

SWIM_WAVELENGTH = 0.9    # body lengths per wave travelling head to tail
SWIM_AMPLITUDE = 0.55    # joint yaw (rad) at the tail end of the backbone, intensity 1; ~0.2 body length tip swing


def backbone(body: Body) -> list[int]:
    """Joints from the root to every tail tip (spine joints behind the root and tail chains,
    shared joints once), the chain a swimming body undulates."""
    out: list[int] = []
    for tail in body.limbs_of("tail"):
        path, j = [], tail.end
        while j > 0:
            path.append(j)
            j = int(body.parents[j])
        out += [j for j in reversed(path) if j not in out]
    return out


def swim(body: Body, spec: ActionSpec, frames: int, fps: int) -> Design:
    """A travelling body wave: joint yaw grows from the head to the tail and lags with the
    distance along the backbone, so the tail tip swings far while the head barely turns (the
    root yaws against the tail to keep the head on course); fins stroke. A vertical stroke
    (whales) is the same wave in pitch: the flukes beat up and down."""
    b = _Builder(body, spec, frames, fps)
    beat_axis = X if spec.stroke == "vertical" else Y
    b.set_cycles(1.2)
    a = spec.intensity
    u = b.phase()
    chain = backbone(body)
    front = max(body.rest[:, Z].max(), body.rest[0, Z] + 1e-6)
    length = max(front - body.rest[:, Z].min(), 1e-6)
    b.add(0, beat_axis, 0.07 * a * np.sin(2 * np.pi * u + np.pi))
    for j in body.head:
        b.add(j, beat_axis, -0.05 * a * np.sin(2 * np.pi * u + np.pi))
    for j in chain:
        x = np.clip((front - body.rest[int(body.parents[j]), Z]) / length, 0.0, 1.0)   # 0 head, 1 tail
        amp = SWIM_AMPLITUDE * a * (0.15 + 0.85 * x ** 1.5) / max(len(chain) / 3, 1.0) ** 0.5
        b.add(j, beat_axis, amp * np.sin(2 * np.pi * (u - x / SWIM_WAVELENGTH)))
    for fin in body.limbs_of("fin"):
        if fin.sign:
            b.add(fin.joints[0], Z, fin.sign * (0.1 + 0.35 * a * np.sin(2 * np.pi * u)))
        else:
            b.add(fin.joints[0], Y, 0.12 * a * np.sin(2 * np.pi * (u - 0.2)))
    for leg in body.legs:   # anything with legs paddles
        b.add(leg.joints[0], X, -0.3 * a * np.sin(2 * np.pi * (u + 0.5 * (leg.sign < 0))))
    b.planted[:] = False
    b.travel(0.5)
    _apply_direction(b, spec)
    return b.design(cyclic=spec.direction not in ("left", "right", "circle"))


FLAP_SHARE = (0.7, 0.2, 0.1)   # flap per wing joint, shoulder to tip: the wing stays nearly straight
# The chord beats from ~25° below the horizontal to ~60° above at intensity 1: a bird's
# downstroke ends not far below the body, its upstroke goes high.
FLAP_CENTRE = 0.3              # radians above horizontal the chord of the wing oscillates about
FLAP_AMPLITUDE = 0.9           # radians of shoulder-joint-equivalent swing either way at intensity 1


def _wing_elevation(body: Body, wing: Limb) -> float:
    """Rest angle (radians, + up) of the shoulder-to-tip chord above the horizontal."""
    v = body.rest[wing.end] - body.rest[wing.joints[0]]
    return float(np.arctan2(v[Y], max(abs(v[X]), 1e-9)))


def fly(body: Body, spec: ActionSpec, frames: int, fps: int) -> Design:
    """Wing flaps, legs tucked, a small bob, forward flight. All wing joints beat in phase with
    most of the swing at the shoulder: rotations about Z stack along the chain, so equal or
    lagged amplitudes at every joint would fold the wing through the body. The chord swings
    about FLAP_CENTRE whatever the drawn wing's rest angle."""
    b = _Builder(body, spec, frames, fps)
    b.set_cycles(2.5)
    amp = FLAP_AMPLITUDE * min(spec.intensity, 1.15)
    u = b.phase() if spec.direction != "backward" else b.cycles * b.s
    beat = np.sin(2 * np.pi * u)
    for wing in body.limbs_of("wing"):
        share = np.array([FLAP_SHARE[k] if k < len(FLAP_SHARE) else 0.0 for k in range(len(wing.joints))])
        share /= share.sum()
        # A stronger beat reaches higher, not lower: the downstroke's end stays put.
        centre = FLAP_CENTRE - FLAP_AMPLITUDE + amp
        b.add(wing.joints[0], Z, wing.sign * (centre - _wing_elevation(body, wing)))
        for k, j in enumerate(wing.joints):
            b.add(j, Z, wing.sign * share[k] * amp * beat)
    for leg in body.legs:
        b.add(leg.joints[0], X, 0.7)
        if len(leg.joints) > 1:
            b.add(leg.joints[1], X, 0.9)
    b.add(body.neck, X, -0.1)
    for tail in body.limbs_of("tail"):
        b.add(tail.joints, X, 0.1 * np.sin(2 * np.pi * u - 1.0))
    b.air += 0.25 * body.height * raised(b.s) + 0.02 * body.height * raised(u)   # rise and return: loops
    b.planted[:] = False
    b.travel(1.2)          # backwards (a hummingbird) keeps its forward wing beat
    _apply_direction(b, spec)
    return b.design(cyclic=spec.direction not in ("left", "right", "circle"))


# ----------------------------------------------------------------------------- in place

def idle(body: Body, spec: ActionSpec, frames: int, fps: int) -> Design:
    """Breathing, a slow look around, a relaxed tail and fins."""
    b = _Builder(body, spec, frames, fps)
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


def wave(body: Body, spec: ActionSpec, frames: int, fps: int) -> Design:
    """Hand held up, forearm waving; a quadruped waves a front paw, a bird a wing, a fish a fin."""
    b = _Builder(body, spec, frames, fps)
    b.set_cycles(1.5)
    a = spec.intensity
    u = b.phase()
    w = np.sin(2 * np.pi * u)
    arms = sorted(body.arms, key=lambda l: (l.sign > 0, l.order))      # right arm first
    front = [l for l in body.legs if l.front]
    if arms:
        arm = arms[0]
        b.add(arm.joints[0], Z, arm.sign * 1.9)
        b.add(arm.joints[0], X, -0.25)
        if len(arm.joints) > 1:
            b.add(arm.joints[1], Z, arm.sign * (0.35 + 0.5 * a * w))
        if len(arm.joints) > 2:
            b.add(arm.joints[2], Z, arm.sign * 0.3 * a * np.sin(2 * np.pi * u - 0.8))
        for j in body.head:
            b.add(j, Z, arm.sign * 0.08)
    elif front:
        paw = sorted(front, key=lambda l: l.sign)[0]
        b.add(paw.joints[0], X, -1.0)
        if len(paw.joints) > 1:
            b.add(paw.joints[1], X, 0.5 + 0.4 * a * w)
        b.unplant(paw.end)
    else:
        limbs = sorted(body.limbs_of("wing") + [f for f in body.limbs_of("fin") if f.sign],
                       key=lambda l: l.sign)
        if limbs:
            limb = limbs[0]
            b.add(limb.joints[0], Z, limb.sign * (0.6 + 0.4 * a * w))
            for k, j in enumerate(limb.joints[1:], 1):
                b.add(j, Z, limb.sign * 0.3 * a * np.sin(2 * np.pi * u - 0.8 * k))
    return b.design(cyclic=True)


def dance(body: Body, spec: ActionSpec, frames: int, fps: int) -> Design:
    """Bouncing on the beat (twice a cycle), alternating raised arms or wings, swaying, tail wag."""
    b = _Builder(body, spec, frames, fps)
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


def wag(body: Body, spec: ActionSpec, frames: int, fps: int) -> Design:
    """Tail wag (a wave down the tail chain); the hips follow a little."""
    b = _Builder(body, spec, frames, fps)
    b.set_cycles(2.5)
    a = spec.intensity
    u = b.phase()
    for tail in body.limbs_of("tail"):
        for k, j in enumerate(tail.joints):
            b.add(j, Y, min(0.45 + 0.1 * k, 0.75) * a * np.sin(2 * np.pi * (u - 0.1 * k)))
    for j in body.head:
        b.add(j, Z, 0.05 * a * np.sin(2 * np.pi * u))
    return b.design(cyclic=True)


def spin(body: Body, spec: ActionSpec, frames: int, fps: int) -> Design:
    """Turn on the spot about the vertical axis, arms out; the feet pivot (no planted contact)."""
    b = _Builder(body, spec, frames, fps)
    turns = max(1, int(round(spec.speed * spec.intensity)))
    b.turn((-1.0 if spec.direction == "right" else 1.0) * 2 * np.pi * turns)
    for arm in body.arms:
        b.add(arm.joints[0], Z, arm.sign * 0.7 * raised(b.s))
    for wing in body.limbs_of("wing"):
        b.add(wing.joints[0], Z, wing.sign * 0.3 * raised(b.s))
    b.planted[:] = False
    b.notes.append(f"spin: {turns} full turn(s) of the root about +Y; feet pivot (not planted)")
    return b.design(cyclic=False)


def nod(body: Body, spec: ActionSpec, frames: int, fps: int) -> Design:
    """Nods of the head and neck; with intensity above 1.2 (a bow) the spine bends too."""
    b = _Builder(body, spec, frames, fps)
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


def sway(body: Body, spec: ActionSpec, frames: int, fps: int) -> Design:
    """Side-to-side rocking; a chain (a lamp, a stalk) sways with a lag down its length."""
    b = _Builder(body, spec, frames, fps)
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


def _sway_unlabelled(b: _Builder, body: Body, u: np.ndarray, amp: float) -> None:
    """A rig without semantic labels still moves: the root rocks and every unlabelled joint
    follows with a lag growing with its depth in the tree."""
    b.add(0, Z, amp * np.sin(2 * np.pi * u))
    depth = np.zeros(body.num_joints, dtype=int)
    for j in range(1, body.num_joints):
        depth[j] = depth[body.parents[j]] + 1
    for j in range(1, body.num_joints):
        if body.labels[j] == "other":
            b.add(j, Z, 0.5 * amp * np.sin(2 * np.pi * (u - 0.08 * depth[j])))


# ----------------------------------------------------------------------------- strikes

def kick(body: Body, spec: ActionSpec, frames: int, fps: int) -> Design:
    """Biped: one leg winds back, snaps forward, follows through, returns. Quadruped: both hind
    legs kick backwards."""
    b = _Builder(body, spec, frames, fps)
    a = spec.intensity
    keys = [0.0, 0.08, 0.3, 0.45, 0.57, 0.8, 0.92, 1.0]   # rest held at both ends: contact
    hind = [l for l in body.legs if not l.front]
    quad = any(l.front for l in body.legs)
    kickers = hind if quad else sorted(body.legs, key=lambda l: l.sign)[:1]
    for leg in kickers:
        if quad:   # wind up under the body, then extend backwards
            hip, knee = [0, 0, -0.4, 0.9, 1.0, 0.3, 0, 0], [0, 0, 1.0, 0.1, 0.15, 0.6, 0, 0]
        else:
            hip, knee = [0, 0, 0.45, -1.2, -1.3, -0.2, 0, 0], [0, 0, 1.1, 0.1, 0.2, 0.8, 0, 0]
        b.rot[:, leg.joints[0], X] += keyed(keys, np.array(hip) * min(a, 1.1), b.s, False)
        if len(leg.joints) > 1:
            b.rot[:, leg.joints[1], X] += keyed(keys, np.array(knee) * min(a, 1.3), b.s, False)
        b.unplant(leg.end, (b.s > 0.08) & (b.s < 0.92))
    if not quad:
        b.rot[:, body.spine, X] += keyed(keys, [0, 0, 0.05, -0.12, -0.15, -0.05, 0, 0], b.s, False)[:, None]
        for arm in body.arms:
            b.rot[:, arm.joints[0], Z] += arm.sign * keyed(keys, [0, 0, 0.3, 0.6, 0.6, 0.3, 0, 0], b.s, False)
    return b.design(cyclic=False)


def punch(body: Body, spec: ActionSpec, frames: int, fps: int) -> Design:
    """A straight punch with the right arm (chamber, strike, hold, retract) and a torso twist;
    a quadruped strikes with a front paw."""
    b = _Builder(body, spec, frames, fps)
    a = min(spec.intensity, 1.1)
    keys = [0.0, 0.08, 0.3, 0.45, 0.6, 0.82, 0.92, 1.0]
    arms = sorted(body.arms, key=lambda l: (l.sign > 0, l.order))
    front = sorted([l for l in body.legs if l.front], key=lambda l: l.sign)
    if arms:
        arm = arms[0]
        b.rot[:, arm.joints[0], X] += keyed(keys, np.array([0, 0, 0.4, -1.4, -1.45, -0.3, 0, 0]) * a, b.s, False)
        b.rot[:, arm.joints[0], Z] += arm.sign * keyed(keys, [0, 0, 0, 0.35, 0.35, 0.1, 0, 0], b.s, False)
        # swing the fist in front of the chest, not out to the side
        b.rot[:, arm.joints[0], Y] += -arm.sign * keyed(keys, [0, 0, 0, 0.6, 0.6, 0.15, 0, 0], b.s, False)
        if len(arm.joints) > 1:
            b.rot[:, arm.joints[1], X] += keyed(keys, np.array([0, 0, -1.3, -0.1, -0.1, -0.9, 0, 0]) * a, b.s, False)
        for other in arms[1:]:   # the other arms guard
            b.rot[:, other.joints[0], X] += keyed(keys, [0, 0, -0.5, -0.4, -0.4, -0.3, 0, 0], b.s, False)
            if len(other.joints) > 1:
                b.rot[:, other.joints[1], X] += keyed(keys, [0, 0, -1.2, -1.2, -1.2, -0.8, 0, 0], b.s, False)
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


GENERATORS: dict[str, Callable[[Body, ActionSpec, int, int], Design]] = {
    "idle": idle, "walk": partial(gait, name="walk"), "run": partial(gait, name="run"),
    "crawl": partial(gait, name="crawl"), "jump": jump, "hop": hop, "wave": wave, "dance": dance,
    "fly": fly, "swim": swim, "wag": wag, "spin": spin, "nod": nod, "kick": kick, "punch": punch,
    "sway": sway,
}


def generate(body: Body, spec: ActionSpec, frames: int, fps: int) -> Design:
    """Dense design for an action that `feasibility.feasible_action` accepted for this body."""
    return GENERATORS[spec.action](body, spec, frames, fps)
