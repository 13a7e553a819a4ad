"""What a skeleton offers to the action library: limbs (legs, arms, wings, fins, tail), the
spine, neck and head chains, and the joints that touch the ground.

Rules key on joint labels and sides, never on names, so they work on any labelled rig (the
synthetic test characters, rigs from the drawing, uploaded rigs with extra limbs).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pipeline.types import Rig

# Labels that continue a limb chain of each kind. A chain starts at a joint whose label belongs
# to the family while its parent's label does not.
_FAMILIES = {
    "leg": ("leg_upper", "leg_lower", "foot"),
    "arm": ("arm_upper", "arm_lower", "hand"),
    "wing": ("wing",),
    "fin": ("fin",),
    "tail": ("tail", "fin"),
    "ear": ("ear",),
}
_FAMILY_OF_START = {"leg_upper": "leg", "leg_lower": "leg", "foot": "leg", "arm_upper": "arm",
                    "arm_lower": "arm", "hand": "arm", "wing": "wing", "fin": "fin", "tail": "tail",
                    "ear": "ear"}


@dataclass
class Limb:
    """One chain of joints from the body outwards.

    kind: leg | arm | wing | fin | tail | ear; side: left | right | center; sign: +1 left (+X),
    −1 right, 0 centre; joints: chain from the body outwards; front: legs nearer the head
    (quadrupeds); length: rest length of the chain (metres); order: index among limbs of the
    same kind and side, ordered head to tail (extra arm pairs get 1, 2, ...).
    """

    kind: str
    side: str
    joints: list[int]
    sign: float
    front: bool = False
    length: float = 0.0
    order: int = 0

    @property
    def end(self) -> int:
        return self.joints[-1]


@dataclass
class Body:
    """Analysis of a rig for the action library.

    labels/sides: per joint; rest: (J, 3) rest joint positions; height: mesh extent along Y;
    spine/neck/head: centre chains ordered from the root outwards; limbs: all limb chains;
    contact_joints: joints that touch the ground when standing (feet, or the root of a
    legless object resting on the floor).
    """

    labels: list[str]
    sides: list[str]
    parents: np.ndarray
    rest: np.ndarray
    height: float
    morphology: str
    spine: list[int] = field(default_factory=list)
    neck: list[int] = field(default_factory=list)
    head: list[int] = field(default_factory=list)
    limbs: list[Limb] = field(default_factory=list)
    contact_joints: list[int] = field(default_factory=list)
    girth: np.ndarray | None = None   # (J,) joint-to-surface distance (`Rig.joint_girth`)

    @property
    def num_joints(self) -> int:
        return len(self.labels)

    def limbs_of(self, kind: str) -> list[Limb]:
        return [l for l in self.limbs if l.kind == kind]

    @property
    def legs(self) -> list[Limb]:
        return self.limbs_of("leg")

    @property
    def arms(self) -> list[Limb]:
        return self.limbs_of("arm")

    @property
    def leg_length(self) -> float:
        legs = self.legs
        if legs:
            return float(np.mean([l.length for l in legs]))
        return 0.5 * self.height

    def leg_of_contact(self, joint: int) -> Limb | None:
        return next((l for l in self.legs if joint in l.joints), None)


def _chain(rig_labels: list[str], children: list[list[int]], start: int, family: tuple[str, ...]) -> list[int]:
    """Joints from ``start`` following the first child that stays in the family."""
    out = [start]
    while True:
        nxt = [c for c in children[out[-1]] if rig_labels[c] in family]
        if not nxt:
            return out
        out.append(nxt[0])


def analyse_body(rig: Rig, morphology: str | None = None) -> Body:
    """Limbs and chains of ``rig``; ``morphology`` overrides ``rig.morphology``."""
    sk = rig.skeleton
    labels, sides, parents = list(sk.labels), list(sk.sides), sk.parents
    rest = sk.rest_positions.astype(np.float64)
    morph = morphology or rig.morphology
    J = sk.num_joints
    children = [sk.children(j) for j in range(J)]
    body = Body(labels, sides, parents, rest, max(rig.mesh.height, 1e-6), morph,
                girth=rig.joint_girth())
    body.spine = [j for j in range(J) if labels[j] == "spine"]
    body.neck = [j for j in range(J) if labels[j] == "neck"]
    body.head = [j for j in range(J) if labels[j] == "head"]
    for j in range(1, J):
        kind = _FAMILY_OF_START.get(labels[j])
        if kind is None:
            continue
        family = _FAMILIES[kind]
        parent_label = labels[parents[j]]
        if parent_label in family or (kind == "fin" and parent_label == "tail"):
            continue
        chain = _chain(labels, children, j, _FAMILIES["tail"] if kind == "tail" else family)
        if kind == "arm" and morph == "quadruped":
            kind = "leg"   # front legs labelled as arms walk like legs
        length = float(sum(np.linalg.norm(rest[c] - rest[parents[c]]) for c in chain[1:]))
        sign = {"left": 1.0, "right": -1.0}.get(sides[j], 0.0)
        body.limbs.append(Limb(kind, sides[j], chain, sign, length=max(length, 1e-6)))
    legs = body.legs
    if legs:
        tops_z = np.array([rest[l.joints[0], 2] for l in legs])
        mid = 0.5 * (tops_z.max() + tops_z.min())
        spread = tops_z.max() - tops_z.min()
        # one leg a side (a profile bird drawn with its legs staggered) has no front and hind
        paired = max(sum(l.side == side for l in legs) for side in ("left", "right", "center")) >= 2
        for l, z in zip(legs, tops_z):
            l.front = bool(paired and spread > 0.1 * body.height and z > mid)
    for kind in ("leg", "arm", "wing", "fin"):
        for side in ("left", "right", "center"):
            group = [l for l in body.limbs_of(kind) if l.side == side]
            group.sort(key=lambda l: (-rest[l.joints[0], 1] if kind == "arm" else -rest[l.joints[0], 2]))
            for k, l in enumerate(group):
                l.order = k
    body.contact_joints = [l.end for l in legs]
    if not body.contact_joints and morph == "non-living":
        body.contact_joints = [0]  # a lamp or a box stands on its base
    return body
