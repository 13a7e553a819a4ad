"""Movers without legs: the swimming body wave and flapping flight."""

from __future__ import annotations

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
    raised,
    register,
)
from pipeline.motion.spec import ActionSpec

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


@register("swim")
def swim(body: Body, spec: ActionSpec, frames: int, fps: int) -> Design:
    """A travelling body wave: joint yaw grows from the head to the tail and lags with the
    distance along the backbone, so the tail tip swings far while the head barely turns (the
    root yaws against the tail to keep the head on course); fins stroke. A vertical stroke
    (whales) is the same wave in pitch: the flukes beat up and down."""
    b = Builder(body, spec, frames, fps)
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
    apply_direction(b, spec)
    return b.design(cyclic=loops(spec))


FLAP_SHARE = (0.7, 0.2, 0.1)   # flap per wing joint, shoulder to tip: the wing stays nearly straight
# The chord beats from ~25° below the horizontal to ~60° above at intensity 1: a bird's
# downstroke ends not far below the body, its upstroke goes high.
FLAP_CENTRE = 0.3              # radians above horizontal the chord of the wing oscillates about
FLAP_AMPLITUDE = 0.9           # radians of shoulder-joint-equivalent swing either way at intensity 1


def _wing_elevation(body: Body, wing: Limb) -> float:
    """Rest angle (radians, + up) of the shoulder-to-tip chord above the horizontal."""
    v = body.rest[wing.end] - body.rest[wing.joints[0]]
    return float(np.arctan2(v[Y], max(abs(v[X]), 1e-9)))


@register("fly")
def fly(body: Body, spec: ActionSpec, frames: int, fps: int) -> Design:
    """Wing flaps, legs tucked, a small bob, forward flight. All wing joints beat in phase with
    most of the swing at the shoulder: rotations about Z stack along the chain, so equal or
    lagged amplitudes at every joint would fold the wing through the body. The chord swings
    about FLAP_CENTRE whatever the drawn wing's rest angle."""
    b = Builder(body, spec, frames, fps)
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
    apply_direction(b, spec)
    return b.design(cyclic=loops(spec))

