"""Leaving the ground with the legs: a single jump and repeated hops."""

from __future__ import annotations

import numpy as np

from pipeline.motion.body import Body
from pipeline.motion.library.base import (
    Builder,
    Design,
    apply_direction,
    loops,
    keyed,
    pose,
    register,
)
from pipeline.motion.library.poses import crouch, extend, tuck
from pipeline.motion.spec import ActionSpec


def _airborne(b: Builder, s: np.ndarray, start: float, end: float, height: float) -> np.ndarray:
    """Mask of flight frames and a parabolic height over [start, end] of the phase s ∈ [0,1)."""
    s = np.mod(s, 1.0)
    inside = (s > start) & (s < end)
    x = np.clip((s - start) / (end - start), 0.0, 1.0)
    b.air += np.where(inside, 4 * height * x * (1 - x), 0.0)
    return inside


HOP_HEIGHT = 0.22   # apex of a hop above the ground, fraction of the body height at intensity 1


@register("hop")
def hop(body: Body, spec: ActionSpec, frames: int, fps: int) -> Design:
    """Repeated two-footed (or all-footed, or base) hops: crouch, push off, fly, land, absorb."""
    b = Builder(body, spec, frames, fps)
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
    apply_direction(b, spec)
    return b.design(cyclic=loops(spec))


@register("jump")
def jump(body: Body, spec: ActionSpec, frames: int, fps: int) -> Design:
    """One jump: anticipation crouch, take-off, tucked flight, landing, absorb, recover."""
    b = Builder(body, spec, frames, fps)
    a = spec.intensity
    keys = [0.0, 0.2, 0.34, 0.5, 0.64, 0.76, 1.0]
    poses = [pose(body), crouch(body, min(1.0 * a, 1.25)), extend(body, 0.8 * a), tuck(body, 0.7 * a),
             extend(body, 0.25 * a), crouch(body, min(0.8 * a, 1.25)), pose(body)]
    b.rot += keyed(keys, poses, b.s, periodic=False)
    flying = _airborne(b, b.s, 0.36, 0.64, 0.3 * body.height * min(a, 1.6))
    for j in body.contact_joints:
        b.unplant(j, flying)
    return b.design(cyclic=False)

