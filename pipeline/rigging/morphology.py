"""Morphology (biped / quadruped / flying / aquatic / non-living) from a skeleton's structure.

Features: how many limbs reach the ground pointing down, whether the body's long axis is
upright or horizontal, how wide the non-leg limbs spread compared with the height, left/right
symmetry, branching and the spread of bone lengths. Each class gets a score from these; the
confidence is the softmax probability of the winner, capped at `UNCERTAIN_CAP` when the runner-up
is close, and a prompt naming its subject replaces any class below `PROMPT_SUBJECT_WINS_BELOW`
(`class_from_prompt`): the numbers of that policy sit together at the end of this module.

Body plans beyond "count the legs":
- many limbs radiating from one body (six or more long end chains, on both sides, three or more
  reaching down) are not a person: jointed legs that bend once make a walker (spider, insect:
  quadruped, animated with all its legs); limbs that bend all along and all hang below the body
  make a swimmer (octopus: aquatic, the limbs labelled as tails). Straight limbs under a body as
  big as an octopus's stay quadruped with a low confidence.
- two legs close together under a horizontal body (a bird or a dinosaur in profile) are a biped
  with a low confidence: it may as well be a bird that flies, which the prompt settles.
- a rectilinear outline (most of it along two perpendicular directions) with no fleshy head and
  no tail is furniture (non-living), surer when its legs are straight vertical sticks; with a
  head or a tail (a robot, a boxy dog) it only weakens the living classes.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from pipeline.rigging.labels import (_trunk_is_horizontal, chain_length, label_by_geometry, limb_is_curved,
                                     limb_is_wavy, radial_limbs, radial_walker, upright_head)
from pipeline.types import MORPHOLOGIES, Skeleton, joint_radius_from_mesh


@dataclass
class MorphologyFeatures:
    ground_limbs: int          # end chains reaching the ground, pointing down
    horizontal: bool           # body's long axis is horizontal
    lateral_span: float        # widest non-leg limb extent across the body / height
    lateral_limbs: int         # non-leg, non-head end chains that are long (> 0.25 height)
    symmetry: float            # fraction of limbs with a mirror partner
    end_chains: int
    junctions: int
    bone_cv: float             # coefficient of variation of bone lengths
    aspect: float              # horizontal extent / height of the joints
    has_head: bool
    has_tail: bool
    leg_spread: float = 0.0    # distance between the joints the legs hang from / height
    radial_limbs: int = 0      # long limbs radiating from the body (see `labels.radial_limbs`)
    radial_walker: bool = False  # ≥ 6 radial limbs to both sides, reaching down or all round
    curved_fraction: float = 0.0  # radial limbs that bend all along (tentacles)
    wavy_fraction: float = 0.0    # radial limbs that snake or curl (tentacles seen from above)
    serpentine: bool = False      # no limbs, the body one long winding chain (a snake, a worm)
    below_fraction: float = 0.0   # radial limbs whose tip is below the root
    fleshy_head: bool = False  # the head end is thicker than the other limbs
    straight_legs: bool = False  # every ground limb is a straight, vertical stick
    rectilinear: float = 0.0   # silhouette outline share along two perpendicular directions
    body_to_limb: float = 0.0  # thickest body joint's radius / mean radial limb length


def morphology_features(skeleton: Skeleton, radius: np.ndarray | None = None,
                        rectilinear: float = 0.0) -> MorphologyFeatures:
    """Structural features of a (J, 3) skeleton; ``radius`` (J,) thickness at each joint and the
    silhouette's `outline_rectilinearity` when a drawing is at hand."""
    P = skeleton.rest_positions.astype(np.float64)
    parents = skeleton.parents
    geo = label_by_geometry(P, parents, radius)
    cs, kinds = geo.chains, geo.chain_kind
    H = max(float(np.ptp(P[:, 1])), 1e-9)
    horiz_extent = float(np.hypot(np.ptp(P[:, 0]), np.ptp(P[:, 2])))
    lateral = [i for i, k in enumerate(kinds) if k == "arm"]
    long_lateral = [i for i in lateral
                    if np.linalg.norm(P[cs[i].joints[-1]] - P[cs[i].base]) > 0.25 * H]
    span = 0.0
    if lateral:
        xs = np.concatenate([P[cs[i].joints, 0] for i in lateral] + [P[[0], 0]])
        span = float(np.ptp(xs)) / H
    pairs = 0
    limbs = [i for i, k in enumerate(kinds) if k in ("arm", "leg")]
    for i in limbs:
        tip = P[cs[i].joints[-1]] * [-1, 1, 1] + [2 * P[0, 0], 0, 0]
        if any(j != i and kinds[j] == kinds[i]
               and np.linalg.norm(P[cs[j].joints[-1]] - tip) < 0.15 * max(H, horiz_extent)
               for j in limbs):
            pairs += 1
    # A biped's legs hang from one pelvis; an animal in profile shows a front and a hind leg
    # hanging from opposite ends of the body.
    hips = np.array([P[c.base] for c, k in zip(cs, kinds) if k == "leg"]).reshape(-1, 3)
    spread = float(np.linalg.norm(np.ptp(hips, axis=0))) / H if len(hips) >= 2 else 0.0
    r = np.ones(len(P)) if radius is None else np.asarray(radius, np.float64)
    head = kinds.index("head") if "head" in kinds else None
    radial = radial_limbs(P, cs, kinds, r, head)
    limb_r = [r[c.joints].mean() for c, k in zip(cs, kinds) if c.terminal and k not in ("head",)]
    # The head joint sits at the centre of a head blob; a chair's backrest ends in a thin corner.
    fleshy = (radius is not None and head is not None and bool(limb_r)
              and r[cs[head].joints[-1]] > 1.4 * float(np.median(limb_r)))
    legs = [c for c, k in zip(cs, kinds) if k == "leg"]
    straight = bool(legs) and all(_is_straight_vertical(P, c) for c in legs)
    kids = np.bincount(parents[1:], minlength=len(parents))
    bone = np.linalg.norm(skeleton.rest_offsets[1:], axis=1) if len(parents) > 1 else np.zeros(1)
    # A snake is all one chain: two ends at most, much longer than it is high, winding.
    ends = [c for c in cs if c.terminal]
    body_len = sum(chain_length(P, c) for c in cs)
    winding = any(chain_length(P, c) > 0.5 * body_len and (limb_is_wavy(P, c) or limb_is_curved(P, c))
                  for c in ends)
    serpentine = bool(len(ends) <= 2 and horiz_extent > 3.0 * H and winding
                      and not any(k == "leg" for k in kinds))
    return MorphologyFeatures(
        ground_limbs=sum(k == "leg" for k in kinds),
        horizontal=_trunk_is_horizontal(P, parents, cs, kinds),
        lateral_span=span,
        lateral_limbs=len(long_lateral),
        symmetry=pairs / max(len(limbs), 1),
        end_chains=sum(c.terminal for c in cs),
        junctions=int((kids >= 2).sum()),
        bone_cv=float(bone.std() / max(bone.mean(), 1e-9)),
        aspect=horiz_extent / H,
        has_head="head" in kinds,
        has_tail="tail" in kinds,
        leg_spread=spread,
        radial_limbs=len(radial),
        radial_walker=radial_walker(P, cs, radial, upright_head(P, cs, head, radial)),
        curved_fraction=float(np.mean([limb_is_curved(P, cs[i]) for i in radial])) if radial else 0.0,
        wavy_fraction=float(np.mean([limb_is_wavy(P, cs[i]) for i in radial])) if radial else 0.0,
        serpentine=serpentine,
        below_fraction=float(np.mean([P[cs[i].joints[-1], 1] < P[0, 1] for i in radial])) if radial else 0.0,
        fleshy_head=bool(fleshy),
        straight_legs=straight,
        rectilinear=rectilinear,
        body_to_limb=_body_to_limb(P, cs, kinds, r, radial) if radius is not None else 0.0,
    )


def _body_to_limb(P: np.ndarray, cs, kinds: list[str], r: np.ndarray, radial: list[int]) -> float:
    """How big the body is next to its radial limbs: an octopus's mantle is about half as wide
    as its arms are long, a spider's body a small fraction of its legs."""
    if not radial:
        return 0.0
    limb_joints = {j for i in radial for j in cs[i].joints}
    body = [j for j in range(len(P)) if j not in limb_joints]
    length = float(np.mean([np.linalg.norm(np.diff(P[[cs[i].base] + cs[i].joints], axis=0), axis=1).sum()
                            for i in radial]))
    return float(r[body].max() / max(length, 1e-9))


def _is_straight_vertical(P: np.ndarray, c, tol_deg: float = 8.0) -> bool:
    """A stick: joints on one line (chord ≥ 0.98 of the path) within ``tol_deg`` of vertical.
    The junction it hangs from is left out: it may sit off the stick's axis (a chair's seat)."""
    pts = P[c.joints] if len(c.joints) >= 2 else P[[c.base] + c.joints]
    path = float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())
    v = pts[-1] - pts[0]
    chord = float(np.linalg.norm(v))
    return bool(path > 0 and chord >= 0.98 * path and abs(v[1]) >= np.cos(np.radians(tol_deg)) * chord)


def outline_rectilinearity(mask: np.ndarray, tol_deg: float = 8.0) -> float:
    """(H, W) bool silhouette → share of its outline running within ``tol_deg`` of one pair of
    perpendicular directions (furniture, boxes, robots built of rectangles ≈ 0.7+; round, organic
    outlines ≈ 0.1–0.5)."""
    contours, _ = cv2.findContours(np.ascontiguousarray(mask, np.uint8), cv2.RETR_EXTERNAL,
                                   cv2.CHAIN_APPROX_NONE)
    segs = []
    step = max(3, int(0.01 * max(mask.shape)))
    for c in contours:
        pts = c[:, 0, :].astype(np.float64)
        if len(pts) > 2 * step:
            segs.append(np.roll(pts, -step, axis=0) - pts)  # chords over `step` px smooth pixel stairs
    if not segs:
        return 0.0
    d = np.vstack(segs)
    w = np.linalg.norm(d, axis=1)
    theta = np.arctan2(d[:, 1], d[:, 0])
    # Orientation modulo 90°: the dominant axis pair is the weighted circular mean of 4θ.
    z = (w * np.exp(4j * theta)).sum()
    if abs(z) < 1e-9:
        return 0.0
    off = np.angle(np.exp(4j * theta) / np.exp(1j * np.angle(z))) / 4
    return float(w[np.abs(off) < np.radians(tol_deg)].sum() / max(w.sum(), 1e-9))


def morphology_scores(f: MorphologyFeatures) -> dict[str, float]:
    """Unnormalised evidence for each morphology from the features."""
    legs = f.ground_limbs
    # Two legs far apart under a horizontal body: a four-legged animal drawn in profile.
    profile = legs == 2 and f.leg_spread > 0.3 and (f.horizontal or f.aspect > 1.0)
    s = {m: 0.0 for m in MORPHOLOGIES}
    # Biped: two legs under an upright body.
    s["biped"] = (2.5 * (legs == 2) + 1.0 * (not f.horizontal) + 0.5 * f.symmetry - 2.0 * profile
                  + 0.3 * (f.lateral_limbs >= 2) - 1.0 * (legs >= 3) - 1.5 * (f.lateral_span > 1.5))
    # Quadruped: three or more legs, or two legs under a horizontal body (a profile drawing).
    # (Two legs close together under a horizontal body are a bird's or a dinosaur's, seen from
    # the side: the profile term, not the body axis alone, makes them a quadruped's.)
    s["quadruped"] = (2.5 * (legs >= 4) + 1.8 * (legs == 3) + 2.5 * profile
                      + 1.0 * f.horizontal + 0.3 * f.has_tail - 1.5 * (legs <= 1))
    # Flying: wide, long lateral limbs (wings) above at most two legs.
    s["flying"] = (2.5 * (f.lateral_span > 1.5) + 1.0 * (f.lateral_span > 2.2)
                   + 0.5 * (f.lateral_limbs >= 2) - 1.5 * (legs >= 3) + 0.3 * (legs == 2)
                   - 1.0 * (f.lateral_limbs == 0))
    # Aquatic: no legs, elongated horizontal body, tail.
    # (A single "leg" under a horizontal body with a tail is a belly fin.)
    s["aquatic"] = (2.2 * (legs == 0) * f.horizontal + 0.8 * (f.aspect > 1.6) * (legs <= 1)
                    + 1.8 * (legs == 1) * f.horizontal * f.has_tail
                    + 0.5 * f.has_tail - 1.5 * (legs >= 2) - 0.5 * (f.lateral_span > 1.6))
    # Non-living: stands on at most one base, asymmetric, or branches like a plant.
    s["non-living"] = (1.5 * (legs <= 1) + 1.0 * (legs == 0 and not f.horizontal)
                       + 0.6 * (f.symmetry < 0.3) + 0.6 * (f.junctions >= 4 and legs <= 1)
                       - 0.8 * f.has_tail - 0.5 * f.horizontal - 0.8 * (legs >= 2))
    # Many limbs radiating from one body, three or more reaching down: not a person (who stands
    # on two). Tentacles swim: bending all along below the body (an octopus from the front), or
    # snaking and curling all round it (from above, where a spider's legs also bend, but each
    # folds one way only). Jointed legs walk (a spider, an insect), all of them.
    # Straight limbs under a big round body look like an octopus but walk like a spider: the
    # drawing is ambiguous and its confidence drops, so a prompt naming the subject decides.
    hanging = f.radial_walker and f.below_fraction >= 0.75
    octopus = f.radial_walker and ((hanging and f.curved_fraction >= 0.5) or f.wavy_fraction >= 0.5)
    if f.radial_walker:
        s["biped"] -= 3.0
        if octopus:  # arms that touch the ground are not legs: undo the ground-limb evidence
            s["aquatic"] += 4.5 + 1.5 * (f.ground_limbs >= 2)
            s["quadruped"] -= 2.5 * (f.ground_limbs >= 4)
        else:
            s["quadruped"] += 4.5
            if hanging and f.body_to_limb >= 0.3:
                s["aquatic"] = max(s["aquatic"], s["quadruped"] - 0.5)
    # A limbless winding body moves by the wave the swim gait sends down it; its one long chain
    # is no wing, however far it spans.
    if f.serpentine:
        s["aquatic"] += 3.0
        s["flying"] -= 2.5
    # Two legs close together under a horizontal body: a bird or a dinosaur seen from the side.
    # It walks like a biped, but whether it also flies only the prompt can say.
    if legs == 2 and f.horizontal and not profile:
        s["flying"] = max(s["flying"], s["biped"] - 0.5)
    # Furniture: a rectilinear outline with no fleshy head and no tail; straight vertical sticks
    # for legs make it surer. A rectilinear outline with a head or a tail (a robot, a boxy dog)
    # only weakens the living classes, so the prompt can decide.
    if f.rectilinear >= _RECTILINEAR:
        if not f.fleshy_head and not f.has_tail:
            s["non-living"] += 4.0 + 1.0 * f.straight_legs
        else:
            s["non-living"] += 1.5
    return s


_RECTILINEAR = 0.6


def classify_morphology(skeleton: Skeleton, radius: np.ndarray | None = None,
                        override: str | None = None,
                        mesh_vertices: np.ndarray | None = None,
                        silhouette: np.ndarray | None = None) -> tuple[str, float]:
    """(morphology, confidence in [0, 1]) of a skeleton.

    radius: (J,) optional thickness at each joint (found from ``mesh_vertices`` (V, 3) when
    given instead); silhouette: optional (H, W) bool drawing mask (its outline's
    rectilinearity tells furniture from animals). An ``override`` wins with confidence 1.
    The confidence is the softmax probability of the winner, capped at `UNCERTAIN_CAP` when the
    runner-up scores within `CONFLICT_MARGIN` of it (rules disagree) or the winner scores under
    `WEAK_EVIDENCE` (no rule is sure): the prompt's subject then settles it (`class_from_prompt`).
    """
    if override is not None:
        return override, 1.0
    if radius is None and mesh_vertices is not None:
        radius = joint_radius_from_mesh(skeleton.rest_positions, mesh_vertices)
    rect = outline_rectilinearity(silhouette) if silhouette is not None else 0.0
    return confidence_from_scores(morphology_scores(morphology_features(skeleton, radius, rect)))


# ----------------------------------------------------------------------------- the policy
# How sure a drawing's class is, and when the prompt's subject ("a dog running") replaces it.
# These numbers are one rule and must stay consistent: every capped confidence lies below the
# threshold, so a drawing whose rules disagree or are weak always yields to a prompt naming its
# subject, and the class a prompt imposes is not itself replaced again
# (tests/pipeline/rigging/test_morphology.py checks both).
CONFLICT_MARGIN = 1.0             # runner-up within this score of the winner: the rules disagree
WEAK_EVIDENCE = 3.0               # winner scoring under this: no strong rule fired
UNCERTAIN_CAP = 0.7               # the confidence in either case is capped here
PROMPT_SUBJECT_WINS_BELOW = 0.75  # below it, the prompt's subject replaces the drawing's class


def class_from_prompt(morphology: str, confidence: float, subject: str | None) -> str | None:
    """The body class the prompt's subject imposes on a rig of ``morphology`` read with
    ``confidence``, or None when the drawing's class stands (no subject, the same class, or a
    drawing at least `PROMPT_SUBJECT_WINS_BELOW` sure). The imposed class is given that
    confidence: a dog drawn from the side shows two legs and looks like a biped to its skeleton."""
    if subject is None or subject == morphology or confidence >= PROMPT_SUBJECT_WINS_BELOW:
        return None
    return subject


def confidence_from_scores(scores: dict[str, float]) -> tuple[str, float]:
    """(winner, confidence): softmax of 2·score, capped at `UNCERTAIN_CAP` when the runner-up is
    within `CONFLICT_MARGIN` or when the winner itself scores under `WEAK_EVIDENCE` (no strong
    rule fired: a butterfly whose wings merge into one blob wins 'aquatic' with 2.7 against 0.8,
    on no real evidence)."""
    names = list(scores)
    raw = np.array([scores[n] for n in names])
    z = raw * 2.0
    p = np.exp(z - z.max())
    p /= p.sum()
    best = int(np.argmax(p))
    conf = float(p[best])
    if np.sort(raw)[-2] > raw[best] - CONFLICT_MARGIN or raw[best] < WEAK_EVIDENCE:
        conf = min(conf, UNCERTAIN_CAP)
    return names[best], conf
