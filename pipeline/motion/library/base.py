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

import numpy as np
from scipy.interpolate import CubicSpline, PchipInterpolator

from pipeline.motion.body import Body, Limb
from pipeline.motion.spec import ActionSpec

X, Y, Z = 0, 1, 2


@dataclass
class Design:
    """A dense procedural motion before projection onto NURBS.

    rot: (T, J, 3) axis-angle; planted: (T, n_contacts) bool, columns follow
    ``body.contact_joints``; cyclic: joint rotations loop; cycles: whole cycles over the clip;
    flight_step: (T−1, 3) extra root displacement per frame in the character's frame (+Z
    forward), applied only on steps with no planted foot; air: (T,) height added above the
    grounded root; heading: (T,) yaw of the whole body (radians, +left); num_ctrl: NURBS
    control points to fit it with (None: from cycles, see `init.num_control_points`);
    root_limit: the range (radians) the root's orientation needs beyond the rig's ROM — a
    body lying flat or rolling over turns its root further than standing motions may (None:
    the rig's own limit holds).
    """

    rot: np.ndarray
    planted: np.ndarray
    cyclic: bool
    cycles: int
    flight_step: np.ndarray
    air: np.ndarray
    heading: np.ndarray
    notes: list[str] = field(default_factory=list)
    num_ctrl: int | None = None
    root_limit: float | None = None


class Builder:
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
        self.root_limit: float | None = None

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
        """Forward (backward; sideways for a sideways path) root speed on frames with no
        planted foot."""
        step = metres_per_second * self.spec.speed / self.fps
        if self.spec.path == "sideways":
            self.flight_step[:, X] = lateral_sign(self.spec) * step
        else:
            self.flight_step[:, Z] = (-1.0 if self.spec.direction == "backward" else 1.0) * step

    def turn(self, total_yaw: float) -> None:
        self.heading = total_yaw * self.s

    def design(self, cyclic: bool) -> Design:
        return Design(self.rot, self.planted, cyclic, self.cycles, self.flight_step, self.air,
                      self.heading, self.notes, root_limit=self.root_limit)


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


def lateral_sign(spec: ActionSpec) -> float:
    """+1 when a sideways path goes to the character's left (+X), −1 to its right."""
    return -1.0 if spec.direction == "right" else 1.0


def loops(spec: ActionSpec) -> bool:
    """Does a travelling motion loop (its heading ends where it began)? Not when it turns or
    zigzags; a sideways path keeps the facing, its left / right being the side travelled to."""
    if spec.path == "zigzag":
        return False
    return spec.path == "sideways" or spec.direction not in ("left", "right", "circle")


def pivot_time(b: Builder) -> np.ndarray:
    """(T,) time 0 → 1 that runs only while at most one foot is planted (a single foot can
    pivot; two planted feet would be dragged round), evenly on all fours or without feet."""
    step_planted = (b.planted[1:] & b.planted[:-1]).sum(1) if b.planted.shape[1] else np.zeros(b.T - 1)
    rate = np.where(step_planted <= 1, 1.0, 0.02)
    if b.planted.shape[1] > 2 or not (step_planted <= 1).any():
        rate = np.ones(b.T - 1)     # on all fours some feet always pivot; turn evenly
    return np.concatenate([[0.0], np.cumsum(rate)]) / rate.sum()


ZIGZAG_HEADING = 0.6     # radians either side of the starting facing on each leg of a zigzag
ZIGZAG_LEGS_PER_S = 1.5


def zigzag_heading(tau: np.ndarray, legs: int, amplitude: float = ZIGZAG_HEADING) -> np.ndarray:
    """(T,) heading of a zigzag of ``legs`` legs over tau ∈ [0, 1]: +amplitude (left) on the
    first leg, −amplitude on the next, ...; it swings across between legs and ends at 0."""
    return amplitude * np.clip(1.8 * np.sin(np.pi * legs * tau), -1.0, 1.0)


def apply_direction(b: Builder, spec: ActionSpec) -> None:
    """Turn the heading for left / right / circle, or zigzag it; the turns happen while at most
    one foot is planted (`pivot_time`). A sideways path keeps the facing."""
    if spec.path == "sideways":
        return
    if spec.path == "zigzag":
        legs = max(2, int(round(b.duration * ZIGZAG_LEGS_PER_S)))
        b.heading = zigzag_heading(pivot_time(b), legs)
        b.notes.append(f"zigzag: {legs} legs, heading ±{np.degrees(ZIGZAG_HEADING):.0f}° either side")
        return
    total = {"left": np.pi / 2, "right": -np.pi / 2, "circle": 2 * np.pi}.get(spec.direction, 0.0)
    if not total:
        return
    b.heading = total * pivot_time(b)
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



# ----------------------------------------------------------------------------- the registry

Generator = Callable[[Body, ActionSpec, int, int], "Design"]


@dataclass(frozen=True)
class Verb:
    """One primitive of the library.

    name: the verb (``ActionSpec.action``); label: the single-action class a prompt with this verb
    is reported as (one of `pipeline.motion.prompt.ACTIONS`; e.g. ``sit`` is reported as
    ``idle``); generate(body, spec, frames, fps) -> Design; parts: the body parts the verb moves
    when it is layered on another motion (empty: the whole body, it cannot be a layer).
    """

    name: str
    label: str
    generate: Generator
    parts: tuple[str, ...] = ()


REGISTRY: dict[str, Verb] = {}


def register(name: str, label: str | None = None, parts: tuple[str, ...] = ()):
    """Decorator adding a generator to `REGISTRY` under ``name``."""
    def deco(fn: Generator) -> Generator:
        REGISTRY[name] = Verb(name, label or name, fn, tuple(parts))
        return fn
    return deco


def pick_side(limbs: list[Limb], side: str | None, default: str = "right") -> list[Limb]:
    """The limbs a one-sided verb uses: the first (head-most) limb of the asked side — the
    character's own left is +X — or one per side for "both"; ``default`` when no side was named
    or the named side has none (a one-armed drawing waves with the arm it has)."""
    def first(sign: float) -> list[Limb]:
        same = sorted((l for l in limbs if np.sign(l.sign) == sign), key=lambda l: l.order)
        return same[:1]
    if side == "both":
        return first(1.0) + first(-1.0) or sorted(limbs, key=lambda l: l.order)[:1]
    wanted = {"left": 1.0, "right": -1.0}.get(side or default, -1.0)
    return first(wanted) or first(-wanted) or sorted(limbs, key=lambda l: l.order)[:1]


# Where each named body part is looked for, in order: the first kind the body has is used.
# "front_leg" is a leg nearer the head (a quadruped's paw), "side_fin" a paired fin.
PART_KINDS: dict[str, tuple[str, ...]] = {
    "hand": ("arm", "front_leg", "wing", "side_fin"), "arm": ("arm", "front_leg", "wing", "side_fin"),
    "paw": ("front_leg", "arm", "wing", "side_fin"), "leg": ("leg",), "foot": ("leg",),
    "wing": ("wing", "arm", "side_fin", "front_leg"), "fin": ("side_fin", "wing", "arm"),
    "tail": ("tail",), "ear": ("ear",),
}


def limbs_of_kind(body: Body, kind: str) -> list[Limb]:
    if kind == "front_leg":
        return [l for l in body.legs if l.front]
    if kind == "side_fin":
        return [f for f in body.limbs_of("fin") if f.sign]
    return body.limbs_of(kind)


def limbs_for_part(body: Body, part: str | None, default: str = "hand") -> tuple[str, list[Limb]]:
    """(kind found, its limbs) for a named part, falling back along `PART_KINDS`; ("", [])
    when the body has none of them."""
    for kind in PART_KINDS.get(part or default, PART_KINDS[default]):
        limbs = limbs_of_kind(body, kind)
        if limbs:
            return kind, limbs
    return "", []
