"""Morphology (biped / quadruped / flying / aquatic / non-living) from a skeleton's structure.

Features: how many limbs reach the ground pointing down, whether the body's long axis is
upright or horizontal, how wide the non-leg limbs spread compared with the height, left/right
symmetry, branching and the spread of bone lengths. Each class gets a score from these; the
confidence is the softmax probability of the winner.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from pipeline.rigging.labels import _trunk_is_horizontal, label_by_geometry
from pipeline.types import MORPHOLOGIES, Skeleton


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


def morphology_features(skeleton: Skeleton, radius: np.ndarray | None = None) -> MorphologyFeatures:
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
    kids = np.bincount(parents[1:], minlength=len(parents))
    bone = np.linalg.norm(skeleton.rest_offsets[1:], axis=1) if len(parents) > 1 else np.zeros(1)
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
    )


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
    s["quadruped"] = (2.5 * (legs >= 4) + 1.8 * (legs == 3) + 1.5 * (legs == 2 and f.horizontal)
                      + 1.0 * f.horizontal + 0.3 * f.has_tail - 1.5 * (legs <= 1) + 1.0 * profile)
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
    return s


def joint_radius_from_mesh(positions: np.ndarray, vertices: np.ndarray) -> np.ndarray:
    """(J, 3) joints, (V, 3) surface vertices → (J,) distance to the nearest vertex (thickness)."""
    return cKDTree(np.asarray(vertices, np.float64)).query(np.asarray(positions, np.float64))[0]


def classify_morphology(skeleton: Skeleton, radius: np.ndarray | None = None,
                        override: str | None = None,
                        mesh_vertices: np.ndarray | None = None) -> tuple[str, float]:
    """(morphology, confidence in [0, 1]) of a skeleton.

    radius: (J,) optional thickness at each joint (found from ``mesh_vertices`` (V, 3) when
    given instead). An ``override`` wins with confidence 1.
    """
    if override is not None:
        return override, 1.0
    if radius is None and mesh_vertices is not None:
        radius = joint_radius_from_mesh(skeleton.rest_positions, mesh_vertices)
    scores = morphology_scores(morphology_features(skeleton, radius))
    names = list(scores)
    z = np.array([scores[n] for n in names]) * 2.0
    p = np.exp(z - z.max())
    p /= p.sum()
    best = int(np.argmax(p))
    return names[best], float(p[best])
