"""Rolling over: the whole body turns about its forward axis on the floor.

A person first lies flat on the back (`poses.lie_flat_keys`) and rolls about the long axis of
the lying body, a tall object tips over first and does the same; anything else lowers itself
(legs folded under, `poses.lie_pose`) and rolls about the forward axis, legs tucked, then gets
back up. In every case the roll axis is the character's starting forward axis (+Z) and the
root turns a full turn, so the roll ends the right way up. The lowest vertex stays on the
floor (root height is derived from it, see `pipeline.motion.grounding`) and the body travels
sideways by the distance a cylinder of the body's girth covers rolling that far.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from pipeline.motion.body import Body
from pipeline.motion.library.base import Builder, Design, X, Z, keyed, pose, raised, register
from pipeline.motion.library.poses import lie_flat_keys, lie_pose, lies_flat, stands_tall, tipped_over
from pipeline.motion.spec import ActionSpec

ROLL_TURN = 2 * np.pi            # radians turned about the forward axis
ROLL_ROOT_LIMIT = ROLL_TURN + 0.3
ROLL_CONTROL_POINTS = 36


def continuous_rotvecs(R: Rotation) -> np.ndarray:
    """(T, 3) axis-angle vectors of rotations R (T,), each the equivalent (θ + 2πk about the
    same axis) nearest the previous one, so a full turn reads 0 → 2π instead of jumping at π."""
    r = R.as_rotvec()
    for t in range(1, len(r)):
        angle = np.linalg.norm(r[t])
        if angle < 1e-9:
            axis = r[t - 1] / max(np.linalg.norm(r[t - 1]), 1e-9)
        else:
            axis = r[t] / angle
        cands = [(angle + 2 * np.pi * k) * axis for k in (-2, -1, 0, 1, 2)]
        r[t] = min(cands, key=lambda c: float(np.linalg.norm(c - r[t - 1])))
    return r


def _tucked(body: Body) -> np.ndarray:
    """The rolling pose of a body that is not a person: legs folded under, arms and wings in."""
    p = lie_pose(body) if body.legs else pose(body)
    for wing in body.limbs_of("wing"):
        p[wing.joints[0], Z] -= wing.sign * 0.2
    for arm in body.arms:
        p[arm.joints[0], Z] -= arm.sign * 0.1
    return p


def _phases(body: Body) -> tuple[float, float, float]:
    """(lie down by, roll from, roll until) as fractions of the segment."""
    return (0.3, 0.3, 0.9) if lies_flat(body) or stands_tall(body) else (0.2, 0.2, 0.78)


@register("roll", "spin")
def roll(body: Body, spec: ActionSpec, frames: int, fps: int) -> Design:
    """Roll over once (a full turn about the forward axis) — to the character's right unless
    the prompt says left. Style "and_back" (a roll that more motion follows): onto the back
    and back again, so the root's turn ends where it began and the next segment blends from
    the rest orientation instead of unwinding a full turn."""
    b = Builder(body, spec, frames, fps)
    down, start, end = _phases(body)
    if lies_flat(body):
        times, poses = lie_flat_keys(body, face_down=False)
        b.rot += keyed(np.asarray(times) * (down / times[2]), poses, np.minimum(b.s, down), False)
    elif stands_tall(body):            # a bottle, a lamp: tips over onto its back, then rolls
        b.rot += keyed([0.0, down, 1.0], [pose(body), tipped_over(body), tipped_over(body)], b.s, False)
    else:
        tuck = _tucked(body)
        b.rot += keyed([0.0, down, end, 1.0], [pose(body), tuck, tuck, pose(body)], b.s, False)
    x = np.clip((b.s - start) / (end - start), 0.0, 1.0)
    # a positive turn about +Z tips the top towards −X, the character's right
    turn = (-1.0 if spec.direction == "left" or spec.side == "left" else 1.0) * ROLL_TURN
    if spec.style == "and_back":        # onto the back and back again: ends the right way up at 0
        x = 0.5 * raised(x)
    phi = turn * x * x * (3 - 2 * x) if spec.style != "and_back" else turn * x   # (T,) roll angle
    # world rotation of the root: the roll about +Z after the body's own (lying) orientation
    own = Rotation.from_rotvec(b.rot[:, 0])
    b.rot[:, 0] = continuous_rotvecs(Rotation.from_rotvec(phi[:, None] * np.array([0.0, 0.0, 1.0])) * own)
    rolling = (b.s > start) & (b.s < end)
    b.planted[rolling] = False
    radius = float(body.girth[0]) if body.girth is not None else 0.1 * body.height
    # rolling without slipping: the top goes the way the body travels (−X for a roll to +Z's right)
    b.flight_step[:, X] = -radius * np.diff(phi)
    b.root_limit = ROLL_ROOT_LIMIT
    b.notes.append(f"roll: the root turns {np.degrees(abs(turn)):.0f}° about the forward axis on the floor")
    design = b.design(cyclic=False)
    # the height of a rolling body changes with every quarter turn: more control points than a
    # one-off gesture's 20 keep its lowest point on the floor after the fit
    design.num_ctrl = min(frames, ROLL_CONTROL_POINTS)
    return design
