"""A motion program → one dense `Design`: segments generated one by one and joined with
blended transitions, layers written over the joints they move.

Each segment gets a share of the frames by its weight; neighbouring segments share their
boundary frame. Around a boundary the rotations and the lift above the ground cross-fade over
`BLEND_FRAMES` (each side held at its end pose outside its own span), a foot counts as planted
only where both sides plant it, and the heading carries on from where the previous segment
left it. Root travel and height are derived afterwards from the whole joined design
(`pipeline.motion.grounding`), so planted feet stay put across the boundaries too.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from pipeline.motion.body import Body
from pipeline.motion.feasibility import feasible_action
from pipeline.motion.library import REGISTRY, Design, generate
from pipeline.motion.library.base import PART_KINDS, limbs_for_part
from pipeline.motion.library.base import keyed
from pipeline.motion.library.contacts import replan_contacts
from pipeline.motion.library.poses import kneel_pose, lies_flat, sit_pose
from pipeline.motion.program import HELD, LOCOMOTION, MotionProgram
from pipeline.motion.spec import ActionSpec

BLEND_FRAMES = 4          # frames either side of a boundary over which two segments cross-fade
MIN_SEGMENT_FRAMES = 6
COUNTED_INSIDE = {"clap", "swing", "scratch", "flap", "shake_head", "peck"}   # read spec.count themselves


@dataclass
class Span:
    """Frames [start, end] (inclusive) of one performed segment; spec: what was performed."""

    start: int
    end: int
    spec: ActionSpec
    layers: list[ActionSpec] = field(default_factory=list)

    def to_dict(self) -> dict:
        return {"start": self.start, "end": self.end, "verb": self.spec.action,
                "layers": [l.action for l in self.layers]}


def frame_bounds(weights: list[float], frames: int) -> list[tuple[int, int]]:
    """[start, end] per segment, consecutive segments sharing a frame, each ≥ MIN_SEGMENT_FRAMES
    long when the clip allows."""
    n = len(weights)
    w = np.asarray(weights, float) / sum(weights)
    cuts = np.round(np.cumsum(w)[:-1] * (frames - 1)).astype(int)
    lo = min(MIN_SEGMENT_FRAMES, (frames - 1) // n)
    for k in range(len(cuts)):           # keep every segment at least `lo` frames long
        cuts[k] = max(cuts[k], (cuts[k - 1] if k else 0) + lo)
    for k in reversed(range(len(cuts))):
        cuts[k] = min(cuts[k], (cuts[k + 1] if k + 1 < len(cuts) else frames - 1) - lo)
    edges = [0, *cuts.tolist(), frames - 1]
    return [(edges[k], edges[k + 1]) for k in range(n)]


def _performed(body: Body, spec: ActionSpec, notes: list[str]) -> ActionSpec:
    action, note = feasible_action(body, spec.action)
    if note:
        notes.append(note)
    if spec.path == "in_place" and action not in LOCOMOTION:
        spec = replace(spec, path=None)
    if spec.part in PART_KINDS:
        kind, _ = limbs_for_part(body, spec.part)
        wanted = PART_KINDS[spec.part][0]
        if kind != wanted:
            found = {"front_leg": "front paw", "side_fin": "fin", "": "whole body"}.get(kind, kind)
            notes.append(f"this {body.morphology} body has no {spec.part}: using its {found} instead")
    return replace(spec, action=action)


def _layer(body: Body, base: Design, spec: ActionSpec, frames: int, fps: int, notes: list[str]) -> None:
    """Write a layer's rotations over the joints it moves (never the root, nor a leg the base
    stands or walks on)."""
    over = generate(body, spec, frames, fps)
    moved = np.abs(over.rot).max(axis=(0, 2)) > 1e-6                     # (J,)
    moved[0] = False
    busy_legs = [l for l in body.legs if not base.planted[:, body.contact_joints.index(l.end)].all()
                 or base.rot[:, l.joints].std() > 1e-4] if body.contact_joints else []
    for leg in busy_legs:
        if moved[leg.joints].any():
            notes.append(f"{spec.action}: the {leg.side} leg is busy with the base motion and keeps it")
            moved[leg.joints] = False
    base.rot[:, moved] = over.rot[:, moved]
    for col, foot in enumerate(body.contact_joints):
        if moved[foot]:
            base.planted[:, col] &= over.planted[:, col]
    if not moved.any():
        notes.append(f"{spec.action}: this body has no part to do it with while doing something else")


def _segment(body: Body, spec: ActionSpec, layers: list[ActionSpec], frames: int, fps: int,
             notes: list[str]) -> Design:
    if spec.count > 1 and spec.action not in COUNTED_INSIDE and REGISTRY[spec.action].label != "walk":
        bounds = frame_bounds([1.0] * spec.count, frames)
        parts = [generate(body, replace(spec, count=1), e - s + 1, fps) for s, e in bounds]
        design = join(parts, bounds, frames, blend=1)
    else:
        design = generate(body, spec, frames, fps)
    if spec.action not in LOCOMOTION:     # gaits plan their own steps; a pose may drag a foot
        replan_contacts(body, design, 0, frames)
    for layer in layers:
        _layer(body, design, layer, frames, fps, notes)
    return design


def compose(body: Body, program: MotionProgram, frames: int, fps: int) -> tuple[Design, list[Span], list[str]]:
    """The program's dense design, the frame span of each segment and notes on what was changed
    (substitutions the body needed, parts it lacks)."""
    notes: list[str] = []
    bounds = frame_bounds([s.weight for s in program.segments], frames) if len(program.segments) > 1 \
        else [(0, frames - 1)]
    designs: list[Design] = []
    spans: list[Span] = []
    for k, (seg, (s, e)) in enumerate(zip(program.segments, bounds)):
        spec = _performed(body, seg.spec, notes)
        if spec.action == "roll" and k + 1 < len(program.segments):
            spec = replace(spec, style="and_back")
            notes.append("roll: onto the back and back again, so the next step starts the right way up")
        layers = [_performed(body, l, notes) for l in seg.layers]
        prev = spans[-1].spec.action if spans else None
        n = e - s + 1
        if prev in HELD and spec.action in REGISTRY and REGISTRY[spec.action].parts and spec.action not in HELD:
            # "sits down, then wags its tail": the held pose stays and the gesture is layered on it
            design = _hold_last(designs[-1], n)
            layers = [spec] + layers
            for layer in layers:
                _layer(body, design, layer, n, fps, notes)
            spec = spans[-1].spec
        elif spec.action == "stand_up" and designs:
            design = _return_to_rest(body, designs[-1], n)
        else:
            design = _segment(body, spec, layers, n, fps, notes)
        notes += design.notes
        designs.append(design)
        spans.append(Span(s, e, spec, layers))
    if len(designs) == 1:
        return designs[0], spans, notes
    joined = join(designs, bounds, frames)
    for s, _ in bounds[1:]:
        replan_contacts(body, joined, max(0, s - BLEND_FRAMES - 1), min(frames, s + BLEND_FRAMES + 2))
    return joined, spans, notes


def _hold_last(d: Design, n: int) -> Design:
    """A design of ``n`` frames holding the last pose (and contacts) of ``d``."""
    J = d.rot.shape[1]
    return Design(np.repeat(d.rot[-1:], n, 0).reshape(n, J, 3), np.repeat(d.planted[-1:], n, 0), False, 1,
                  np.zeros((n - 1, 3)), np.full(n, d.air[-1]), np.full(n, d.heading[-1]), root_limit=d.root_limit)


def _return_to_rest(body: Body, d: Design, n: int) -> Design:
    """From the last pose of ``d`` back to rest (smoothstep over the first two thirds). A person
    lying flat sits up first: straight back up would swing the body up like a plank."""
    held = _hold_last(d, n)
    s = np.arange(n) / max(n - 1, 1)
    last = d.rot[-1]
    if lies_flat(body) and abs(last[0, 0]) > 1.0:
        via = sit_pose(body, 0.8) if last[0, 0] < 0 else kneel_pose(body, ActionSpec("kneel", side="both"))
        held.rot = keyed([0.0, 0.35, 0.66, 1.0], [last, via, np.zeros_like(last), np.zeros_like(last)], s, False)
    else:
        x = np.clip(s / 0.66, 0.0, 1.0)
        held.rot = held.rot * (1.0 - (3 * x ** 2 - 2 * x ** 3))[:, None, None]
    held.planted[:] = True
    return held


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)


def join(designs: list[Design], bounds: list[tuple[int, int]], frames: int, blend: int = BLEND_FRAMES) -> Design:
    """Concatenate designs over their frame spans (consecutive spans share a frame), cross-fading
    rotations and lift over ``blend`` frames either side of each boundary."""
    J = designs[0].rot.shape[1]
    C = designs[0].planted.shape[1]
    t = np.arange(frames)

    def extended(d: Design, s: int, e: int, attr: str) -> np.ndarray:
        """d.<attr> over the whole clip, held at its end values outside [s, e]."""
        a = getattr(d, attr)
        return a[np.clip(t - s, 0, e - s)]

    rot = extended(designs[0], *bounds[0], "rot").astype(float)
    air = extended(designs[0], *bounds[0], "air").astype(float)
    planted = extended(designs[0], *bounds[0], "planted").copy()
    for k in range(1, len(designs)):
        s, e = bounds[k]
        w = max(0, min(blend, (bounds[k - 1][1] - bounds[k - 1][0]) // 3, (e - s) // 3))
        alpha = _smoothstep((t - (s - w) + 0.5) / (2 * w + 1)) if w else (t >= s).astype(float)
        alpha[t < s - w] = 0.0
        nxt_rot, nxt_air = extended(designs[k], s, e, "rot"), extended(designs[k], s, e, "air")
        rot = rot * (1 - alpha)[:, None, None] + nxt_rot * alpha[:, None, None]
        air = air * (1 - alpha) + nxt_air * alpha
        nxt_planted = extended(designs[k], s, e, "planted")
        window = (t >= s - w) & (t <= s + w)
        planted = np.where((t > s + w)[:, None], nxt_planted, planted)
        planted[window] &= nxt_planted[window]
    heading = np.zeros(frames)
    flight = np.zeros((frames - 1, 3))
    offset = 0.0
    for d, (s, e) in zip(designs, bounds):
        heading[s:e + 1] = offset + d.heading - d.heading[0]
        offset = heading[e]
        flight[s:e] = d.flight_step
    cycles = sum(d.cycles for d in designs)
    notes = [n for d in designs for n in d.notes]
    out = Design(rot, planted.astype(bool), False, cycles, flight, air, heading, notes)
    out.num_ctrl = _ctrl_budget(designs, bounds, frames)
    out.root_limit = max((d.root_limit for d in designs if d.root_limit is not None), default=None)
    assert out.rot.shape == (frames, J, 3) and out.planted.shape == (frames, C)
    return out


def _ctrl_budget(designs: list[Design], bounds: list[tuple[int, int]], frames: int) -> int:
    """NURBS control points for a joined design: each segment's own need, pro rata of its frames,
    plus two per boundary for the transition."""
    from pipeline.motion.init import num_control_points  # noqa: PLC0415 (init imports this module)

    total = 0.0
    for d, (s, e) in zip(designs, bounds):
        own = d.num_ctrl or num_control_points(frames, d.cycles, d.cyclic, bool(np.ptp(d.heading) > 0))
        total += own * (e - s + 1) / frames
    return int(min(frames, max(12, round(total) + 2 * (len(designs) - 1))))
