"""Joint labels and sides, from a skeleton's geometry or from conventional joint names.

Geometry: the tree is split into chains at branching joints. End chains that reach the ground
pointing down are legs; the thickest, highest remaining end chain is the neck and head; an end chain
leaving the trunk opposite the head is a tail; small chains on the head are ears; other end chains
are arms (wings on flying characters, fins on aquatic ones). Many limbs radiating from one body
(`radial_walker`: a spider, an octopus) are all legs of a quadruped or all tails of a swimmer.
Sides come from mirror symmetry about the body's vertical mid-plane (x = root x): the character's
left is +X. (Profile drawings are re-sided by `facing.profile_sides`.)
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from pipeline.types import JOINT_LABELS, Skeleton


@dataclass
class Chain:
    """Joints from a branching joint's child to the next branching joint or a leaf."""

    joints: list[int]
    base: int          # the branching joint (or root) the chain hangs from
    terminal: bool     # ends at a leaf


def chains(parents: np.ndarray) -> list[Chain]:
    """Split a topological joint tree into chains (every non-root joint in exactly one)."""
    J = len(parents)
    kids: list[list[int]] = [[] for _ in range(J)]
    for j in range(1, J):
        kids[int(parents[j])].append(j)
    out: list[Chain] = []
    for j in range(1, J):
        p = int(parents[j])
        if p == 0 or len(kids[p]) != 1:  # j starts a chain
            seq = [j]
            while len(kids[seq[-1]]) == 1:
                seq.append(kids[seq[-1]][0])
            out.append(Chain(seq, p, terminal=not kids[seq[-1]]))
    return out


@dataclass
class LabelResult:
    labels: list[str]
    sides: list[str]
    foot_joints: list[int]
    chain_kind: list[str]   # per chain of `chains(parents)`: leg/arm/head/tail/ear/hair/spine/other,
                            # fingers/toes (the digits a limb ends in)
    chains: list[Chain]


def _limb_labels(n: int, upper: str, lower: str, end: str) -> list[str]:
    if n == 1:
        return [end]
    return [upper] + [lower] * (n - 2) + [end]


def label_by_geometry(positions: np.ndarray, parents: np.ndarray, radius: np.ndarray | None = None,
                      morphology: str | None = None) -> LabelResult:
    """Label a joint tree from its shape.

    positions: (J, 3) world coordinates (Y up, character left = +X); parents: (J,) topological;
    radius: (J,) optional local thickness (bigger = fleshier) used to find the head.
    ``morphology`` renames lateral limbs: wings when "flying", fins when "aquatic".
    """
    P = np.asarray(positions, np.float64)
    J = len(P)
    parents = np.asarray(parents, np.int64)
    r = np.ones(J) if radius is None else np.asarray(radius, np.float64)
    labels, sides = ["root"] + ["spine"] * (J - 1), ["center"] * J
    cs = chains(parents)
    kinds = ["spine" if not c.terminal else "other" for c in cs]
    if J == 1:
        return LabelResult(labels, sides, [], kinds, cs)
    y0, H = P[:, 1].min(), max(float(np.ptp(P[:, 1])), 1e-9)
    size = max(H, float(np.ptp(P[:, 0])), float(np.ptp(P[:, 2])), 1e-9)

    def vec(c: Chain) -> np.ndarray:
        return P[c.joints[-1]] - P[c.base]

    # Legs: end chains whose tip is near the ground and that point down.
    for i, c in enumerate(cs):
        v = vec(c)
        if (c.terminal and P[c.joints[-1], 1] - y0 < 0.08 * H
                and v[1] < -0.45 * np.linalg.norm(v) and np.linalg.norm(v) > 0.18 * H):
            kinds[i] = "leg"
    # Head: the fleshy, high end chain that is not a leg.
    cands = [i for i, c in enumerate(cs) if c.terminal and kinds[i] == "other"]
    head = None
    if cands:
        rmax = max(r.max(), 1e-9)

        def head_score(i: int) -> float:
            c = cs[i]
            v = vec(c)
            up = v[1] / max(np.linalg.norm(v), 1e-9)
            return (0.6 * (P[c.joints[-1], 1] - y0) / H + 0.4 * up + 2.0 * r[c.joints].mean() / rmax
                    - 0.3 * (P[c.base, 1] < P[0, 1] - 0.1 * H))

        head = max(cands, key=head_score)
        kinds[head] = "head"
    if head is not None and radius is not None:
        # A head drawn as a blob with pigtails or antennae has its skeleton junction at its
        # centre: the junction is the head, the chain below it the neck, the thin ends hair.
        hb = cs[head].base
        separate = np.linalg.norm(P[hb] - P[0]) > r[0] + r[hb]  # a neck between body and head
        if hb != 0 and P[hb, 1] > P[0, 1] and separate and r[hb] > 1.5 * r[cs[head].joints].mean():
            below = [i for i, c in enumerate(cs) if c.joints[-1] == hb]
            if below:
                for i, c in enumerate(cs):
                    if c.base == hb and kinds[i] != "leg":
                        kinds[i] = "ear" if vec(c)[1] > 0.5 * np.linalg.norm(vec(c)) else "hair"
                kinds[below[0]] = "head"
                head = below[0]
    head_joints = set(cs[head].joints) if head is not None else set()
    head_dir = None
    if head is not None:
        head_dir = P[cs[head].joints[-1]] - P[0]
        head_dir[1] = 0.0
    trunk_horizontal = _trunk_is_horizontal(P, parents, cs, kinds)
    for i, c in enumerate(cs):
        if kinds[i] != "other":
            continue
        v = vec(c)
        length = float(np.linalg.norm(v))
        # On the head: hanging from a head joint, or from a junction inside the head's blob
        # (pigtails, ears, antennae), or a short sibling of the head rising as high.
        # (The junction must clear the root's own ball: a penguin's flipper leaving beside
        # the root from the junction its head chain starts at is an arm.)
        in_head_blob = (radius is not None and head is not None and c.base == cs[head].base
                        and np.linalg.norm(P[cs[head].joints[-1]] - P[c.base]) < 1.6 * r[c.base]
                        and P[c.base, 1] > P[0, 1] + r[0])
        if c.base in head_joints or in_head_blob or (
                head is not None and c.base == cs[head].base
                and P[c.joints[-1], 1] > P[cs[head].joints[-1], 1] - 0.05 * H
                and length < 0.6 * np.linalg.norm(vec(cs[head]))):
            kinds[i] = "ear" if v[1] > 0 else "hair"
        elif head_dir is not None and np.linalg.norm(head_dir) > 0.1 * size \
                and (trunk_horizontal or _is_central(P, c, size)) \
                and float(np.dot(v, head_dir)) < -0.3 * length * np.linalg.norm(head_dir):
            kinds[i] = "tail"
        elif c.base == 0 and v[1] < -0.3 * length and not trunk_horizontal and _is_central(P, c, size):
            kinds[i] = "tail"
        elif not trunk_horizontal and P[c.base, 1] < P[0, 1] - 0.1 * H:
            kinds[i] = "other"  # hangs below the pelvis without reaching the ground: a skirt, a base
        else:
            kinds[i] = "arm"
    radial = radial_limbs(P, cs, kinds, r, head)
    fleshy_head = upright_head(P, cs, head, radial)
    if morphology in ("quadruped", "aquatic") and radial_walker(P, cs, radial, fleshy_head):
        # A spider walks on all its legs; an octopus swims with all its arms (tail-like chains).
        for i in radial:
            kinds[i] = "leg" if morphology == "quadruped" else "tail"
    lateral = {"flying": ("wing", "wing", "wing"), "aquatic": ("fin", "fin", "fin")}
    arm_names = lateral.get(morphology or "", ("arm_upper", "arm_lower", "hand"))
    if morphology == "aquatic":  # what touches the bottom of a fish drawing is a fin
        kinds = ["arm" if k == "leg" else k for k in kinds]
        # A "fin" holding most of the skeleton is the body of a snake or an eel: it swims with
        # a wave down it, as a tail does.
        total = sum(chain_length(P, c) for c in cs)
        kinds = ["tail" if k == "arm" and c.terminal and chain_length(P, c) > 0.5 * total else k
                 for c, k in zip(cs, kinds)]
    _join_forked_ends(P, cs, kinds, y0, H)
    feet: list[int] = []
    for c, kind in zip(cs, kinds):
        n = len(c.joints)
        if kind in ("fingers", "toes"):
            names = [arm_names[2] if kind == "fingers" else "foot"] * n      # a wing's, a fin's tip
        elif kind == "leg":
            names = _limb_labels(n, "leg_upper", "leg_lower", "foot")
            feet.append(c.joints[-1])
        elif kind == "arm":
            names = _limb_labels(n, *arm_names)
        elif kind == "head":
            names = ["neck"] * (n - 1) + ["head"]
        elif kind in ("tail", "ear", "hair", "spine"):
            names = [kind] * n
        else:
            names = ["other"] * n
        if kind == "tail" and morphology == "aquatic":
            names = ["tail"] * (n - 1) + ["fin"]
        for j, lab in zip(c.joints, names):
            labels[j] = lab
    sides = mirror_sides(P, parents, cs, kinds, trunk_horizontal)
    return LabelResult(labels, sides, feet, kinds, cs)


# A hand drawn with fingers (or a foot with toes) ends its limb in a junction of short tips, which
# makes the limb a chain between junctions, the trunk's kind. Tips at most this share of the
# chain they end, and of the character's height, are such digits.
DIGIT_SHARE_OF_LIMB = 0.5
DIGIT_SHARE_OF_HEIGHT = 0.12


def _join_forked_ends(P: np.ndarray, cs: list[Chain], kinds: list[str], y0: float, H: float) -> None:
    """Relabel, in ``kinds``, a trunk-kind chain whose children are all short end chains (its
    digits) as the limb they end: a leg when its farthest tip is on the ground pointing down
    (its digits "toes"), else an arm (its digits "fingers"). Only where a head was found, so a
    headless trunk with short arms stays a trunk. (A forked tail's lobes are tail chains by the
    rules above, so a tail is never joined.)"""
    if "head" not in kinds:
        return
    for i, c in enumerate(cs):
        if c.terminal or kinds[i] != "spine":
            continue
        tips = [k for k, d in enumerate(cs) if d.base == c.joints[-1]]
        limit = min(DIGIT_SHARE_OF_LIMB * chain_length(P, c), DIGIT_SHARE_OF_HEIGHT * H)
        if len(tips) < 2 or not all(cs[k].terminal and kinds[k] in ("arm", "leg", "other")
                                    and chain_length(P, cs[k]) < limit for k in tips):
            continue
        far = max(tips, key=lambda k: float(np.linalg.norm(P[cs[k].joints[-1]] - P[c.base])))
        v = P[cs[far].joints[-1]] - P[c.base]
        leg = P[cs[far].joints[-1], 1] - y0 < 0.08 * H and v[1] < -0.45 * np.linalg.norm(v)
        kinds[i] = "leg" if leg else "arm"
        for k in tips:
            kinds[k] = "toes" if leg else "fingers"


def chain_length(P: np.ndarray, c: Chain) -> float:
    """Path length from the chain's base through its joints."""
    pts = P[[c.base] + c.joints]
    return float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())


def radial_limbs(P: np.ndarray, cs: list[Chain], kinds: list[str], r: np.ndarray,
                 head: int | None) -> list[int]:
    """End chains radiating from one body: long (> 0.25 of the size) and hanging from a joint
    within half the size from the root (an octopus's outer arms branch off beside its mouth).
    A fleshy head (thicker than 1.3× the limbs) is the body's, not a limb; a thin "head" picked
    among a spider's legs is one more leg."""
    size = max(float(np.ptp(P, axis=0).max()), 1e-9)
    # Ears and hair are the head's, unless the "head" is a fork inside the body that legs leave.
    fork = cs[head].joints[-1] if head is not None and head_inside_body(P, cs, head) else None
    out = [i for i, c in enumerate(cs) if c.terminal and chain_length(P, c) > 0.25 * size
           and np.linalg.norm(P[c.base] - P[0]) < 0.5 * size
           and (kinds[i] not in ("ear", "hair") or c.base == fork)]
    if head is not None and head in out:
        others = [r[cs[i].joints].mean() for i in out if i != head]
        if others and r[cs[head].joints].mean() > 1.3 * float(np.median(others)):
            out.remove(head)
    return out


def limb_reaches_down(P: np.ndarray, c: Chain) -> bool:
    """Tip well below the root (0.3 of the height) on a limb pointing mostly down."""
    H = max(float(np.ptp(P[:, 1])), 1e-9)
    v = P[c.joints[-1]] - P[c.base]
    return bool(P[0, 1] - P[c.joints[-1], 1] > 0.3 * H and v[1] < -0.5 * np.linalg.norm(v))


def head_inside_body(P: np.ndarray, cs: list[Chain], head: int | None) -> bool:
    """The chain picked as the head ends in a fork within 0.15 of the size from the root: a
    joint inside the body from which limbs leave (a long-legged spider seen from above), not a
    head on a neck, which stands clear of the body (a bunny's, with its ears)."""
    if head is None or cs[head].terminal:
        return False
    size = max(float(np.ptp(P, axis=0).max()), 1e-9)
    return bool(np.linalg.norm(P[cs[head].joints[-1]] - P[0]) < 0.15 * size)


def upright_head(P: np.ndarray, cs: list[Chain], head: int | None, radial: list[int]) -> bool:
    """A fleshy head (not counted among the radial limbs) above the root, as a person's is. The
    round abdomen at the bottom of a spider drawn from above may pass for a fleshy head."""
    return bool(head is not None and head not in radial and P[cs[head].joints[-1], 1] > P[0, 1]
                and not head_inside_body(P, cs, head))


def radial_walker(P: np.ndarray, cs: list[Chain], radial: list[int], fleshy_head: bool = False) -> bool:
    """Six or more limbs radiating from the body, spread to both sides, and either three
    reaching down (a spider or an octopus seen from the front) or, with no head of its own,
    radiating all round, two or more ending well above the root and two well below (a spider
    seen from above). A person with many arms stands on two legs and has a head."""
    if len(radial) < 6:
        return False
    dx = np.array([P[cs[i].joints[-1], 0] - P[0, 0] for i in radial])
    size = max(float(np.ptp(P, axis=0).max()), 1e-9)
    if not ((dx > 0.05 * size).sum() >= 2 and (dx < -0.05 * size).sum() >= 2):
        return False
    if sum(limb_reaches_down(P, cs[i]) for i in radial) >= 3:
        return True
    dy = np.array([P[cs[i].joints[-1], 1] - P[0, 1] for i in radial])
    return bool(not fleshy_head and (dy > 0.1 * size).sum() >= 2 and (dy < -0.1 * size).sum() >= 2)


def limb_is_curved(P: np.ndarray, c: Chain, turn: float = np.radians(25)) -> bool:
    """A tentacle bends all along (two or more joints turning by more than ``turn``, or 150° in
    all); a jointed leg bends once, at its knee."""
    pts = P[[c.base] + c.joints]
    d = np.diff(pts, axis=0)
    d = d[np.linalg.norm(d, axis=1) > 1e-9]
    if len(d) < 3:
        return False
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    angles = np.arccos(np.clip((d[1:] * d[:-1]).sum(1), -1.0, 1.0))
    return bool((angles > turn).sum() >= 2 or angles.sum() > np.radians(150))


def limb_is_wavy(P: np.ndarray, c: Chain, turn: float = np.radians(25)) -> bool:
    """A tentacle seen from above snakes (it turns both ways by more than ``turn``) or curls
    (150° in one sense); a spider's leg folds one way only, at its knee and ankle. Turning is
    measured in the drawing plane (x, y), signed."""
    pts = P[[c.base] + c.joints][:, :2]
    d = np.diff(pts, axis=0)
    d = d[np.linalg.norm(d, axis=1) > 1e-9]
    if len(d) < 3:
        return False
    signed = np.arctan2(d[:-1, 0] * d[1:, 1] - d[:-1, 1] * d[1:, 0], (d[:-1] * d[1:]).sum(1))
    return bool((signed.max() > turn and signed.min() < -turn) or abs(signed.sum()) > np.radians(150))


def _is_central(P: np.ndarray, c: Chain, size: float) -> bool:
    return abs(P[c.joints[-1], 0] - P[0, 0]) < 0.08 * size


def _trunk_is_horizontal(P: np.ndarray, parents: np.ndarray, cs: list[Chain], kinds: list[str]) -> bool:
    """Is the body's long axis (root, inner chains, head, and the end chain pointing away from
    the head) horizontal, as for a quadruped or a fish, rather than upright?"""
    body = [0] + [j for c, k in zip(cs, kinds) if k in ("spine", "head", "tail") for j in c.joints]
    heads = [c for c, k in zip(cs, kinds) if k == "head"]
    if heads:
        hd = P[heads[0].joints[-1]] - P[0]
        rest = [c for c, k in zip(cs, kinds) if c.terminal and k in ("other", "tail", "arm")]
        if rest:
            away = min(rest, key=lambda c: float(np.dot(P[c.joints[-1]] - P[0], hd)))
            if float(np.dot(P[away.joints[-1]] - P[0], hd)) < 0:
                body += away.joints
    Q = P[body] - P[body].mean(axis=0)
    if len(Q) < 2 or np.abs(Q).max() < 1e-9:
        return False
    axis = np.linalg.svd(Q, full_matrices=False)[2][0]
    return bool(abs(axis[1]) < 0.6)


def mirror_sides(P: np.ndarray, parents: np.ndarray, cs: list[Chain], kinds: list[str],
                 trunk_horizontal: bool) -> list[str]:
    """Left/right/center per joint by mirror symmetry about the body's mid-plane.

    Upright bodies mirror about x = root x (left = +X). Chains in a profile drawing lie in one
    plane, so legs of a horizontal body are paired front/hind and alternated left/right.
    """
    J = len(P)
    sides = ["center"] * J
    size = max(float(np.ptp(P, axis=0).max()), 1e-9)
    axis_x = P[0, 0]
    limb = [i for i, k in enumerate(kinds) if k in ("leg", "arm", "ear", "hair", "other", "fingers", "toes")]
    lateral = [i for i in limb if abs(P[cs[i].joints[-1], 0] - axis_x) > 0.025 * size
               or abs(P[cs[i].joints[-1], 2] - P[0, 2]) < 0.02 * size]
    flat = np.ptp(P[:, 2]) < 0.02 * size  # every joint on the drawing plane
    if trunk_horizontal and flat:
        legs = sorted((i for i in limb if kinds[i] == "leg"), key=lambda i: P[cs[i].joints[-1], 0])
        # Consecutive legs along the body (front pair, hind pair, ...) are left/right pairs.
        for k, i in enumerate(legs[: len(legs) - len(legs) % 2]):
            for j in cs[i].joints:
                sides[j] = "left" if k % 2 == 0 else "right"
        others = [i for i in limb if kinds[i] != "leg"]
    else:
        others = lateral
    for i in others:
        tip = P[cs[i].joints[-1]]
        off = tip[0] - axis_x
        if abs(off) > 0.025 * size:
            for j in cs[i].joints:
                sides[j] = "left" if off > 0 else "right"
    return sides


# --- names ---------------------------------------------------------------------------------------

# Ordered: the first matching rule wins (so "forearm" is a lower arm before "arm" matches).
_NAME_RULES: list[tuple[str, str]] = [
    (r"hips?$|pelvis|^root$|cog|center_of_mass", "root"),
    (r"toe|foot|ankle|heel|paw|hoof", "foot"),
    (r"^leg\d*$", "leg_lower"),  # Mixamo: UpLeg is the thigh, Leg the shin
    (r"knee|calf|shin|lowerleg|lower_leg|leg_lower|leg1|crus", "leg_lower"),
    (r"thigh|upleg|upperleg|upper_leg|leg_upper|hip", "leg_upper"),
    (r"hand|wrist|palm|finger|thumb|index|middle|ring|pinky|digit", "hand"),
    (r"forearm|elbow|lowerarm|lower_arm|arm_lower", "arm_lower"),
    (r"upperarm|upper_arm|arm_upper|shoulder|clavicle|collar|^arm|[^a-z]arm|arm$", "arm_upper"),
    (r"neck", "neck"),
    (r"head|skull|jaw|eye|nose|mouth|beak|brow", "head"),
    (r"(^|_)ears?(_|\d|$)", "ear"),
    (r"hair|ponytail|braid", "hair"),
    (r"tail", "tail"),
    (r"wing|feather", "wing"),
    (r"fin|flipper", "fin"),
    (r"leg", "leg_upper"),
    (r"spine|chest|torso|back|abdomen|belly|waist|body|trunk", "spine"),
]


def _normalise_name(name: str) -> str:
    """'mixamorig:LeftUpLeg' → 'left_up_leg'; 'Bip01 L Thigh' → 'bip01_l_thigh'."""
    name = name.split(":")[-1].split("|")[-1]
    name = re.sub(r"([a-z0-9])([A-Z])", r"\1_\2", name)
    name = re.sub(r"[^A-Za-z0-9]+", "_", name).strip("_").lower()
    return name


def side_from_name(name: str) -> str | None:
    n = _normalise_name(name)
    tokens = n.split("_")
    if any(t in ("left", "l", "lft") for t in tokens) or n.startswith("left") or n.endswith("_l"):
        return "left"
    if any(t in ("right", "r", "rt", "rgt") for t in tokens) or n.startswith("right") or n.endswith("_r"):
        return "right"
    if re.search(r"(^|_)(center|centre|mid|middle|c)(_|$)", n):
        return "center"
    return None


def label_from_name(name: str) -> str | None:
    """Conventional joint name (Mixamo, Biped, Unreal/Blender style) → label, or None."""
    n = _normalise_name(name)
    tokens = [t for t in n.split("_") if t not in ("left", "right", "l", "r", "mixamorig", "bip01",
                                                    "bip", "def", "org", "mch", "bone", "jnt", "joint")]
    compact = "".join(tokens)
    spaced = "_".join(tokens)
    for pattern, label in _NAME_RULES:
        if re.search(pattern, compact) or re.search(pattern, spaced):
            if label == "root" and side_from_name(name) in ("left", "right"):
                return "leg_upper"  # "LeftHip" is a thigh joint, not the pelvis
            return label
    return None


def label_skeleton(skeleton: Skeleton, radius: np.ndarray | None = None,
                   morphology: str | None = None) -> Skeleton:
    """A copy of ``skeleton`` with labels and sides: names first, geometry for the rest."""
    geo = label_by_geometry(skeleton.rest_positions, skeleton.parents, radius, morphology)
    labels, sides = list(geo.labels), list(geo.sides)
    named = 0
    for j, name in enumerate(skeleton.names):
        lab = label_from_name(name)
        if lab is not None:
            labels[j] = lab
            named += 1
        side = side_from_name(name)
        if side is not None:
            sides[j] = side
    if named < max(2, skeleton.num_joints // 3):  # names carry no meaning: trust geometry
        labels, sides = list(geo.labels), list(geo.sides)
        for j, name in enumerate(skeleton.names):
            side = side_from_name(name)
            if side is not None and labels[j] != "root":
                sides[j] = side
    # A bare "Leg" is Mixamo's shin when an "UpLeg" sits above it, otherwise the thigh.
    for j, name in enumerate(skeleton.names):
        if labels[j] == "leg_lower" and re.fullmatch(r"leg\d*", "".join(
                t for t in _normalise_name(name).split("_") if t not in ("left", "right", "l", "r", "mixamorig"))):
            p = int(skeleton.parents[j])
            while p > 0 and labels[p] != "leg_upper":
                p = int(skeleton.parents[p])
            if p <= 0:
                labels[j] = "leg_upper"
    labels[0] = "root"
    labels = [l if l in JOINT_LABELS else "other" for l in labels]
    return Skeleton(list(skeleton.names), skeleton.parents.copy(), skeleton.rest_positions.copy(),
                    labels, sides)
