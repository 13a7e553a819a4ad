"""Turning an extracted joint tree and a mesh into a labelled, skinned `Rig`."""

from __future__ import annotations

import numpy as np

from pipeline.rigging.labels import label_by_geometry
from pipeline.rigging.morphology import classify_morphology
from pipeline.rigging.skinning import InsideFn, bone_heat_weights, top4
from pipeline.types import Mesh, Rig, Skeleton


def joint_names(labels: list[str], sides: list[str]) -> list[str]:
    """Readable unique names: 'pelvis', 'left_arm_upper', 'left_arm_upper_2', 'spine_3'..."""
    names: list[str] = []
    count: dict[str, int] = {}
    for j, (lab, side) in enumerate(zip(labels, sides)):
        base = "pelvis" if j == 0 else (lab if side == "center" else f"{side}_{lab}")
        count[base] = count.get(base, 0) + 1
        names.append(base if count[base] == 1 else f"{base}_{count[base]}")
    return names


def labelled_skeleton(positions: np.ndarray, parents: np.ndarray, radius: np.ndarray | None,
                      morphology_override: str | None,
                      silhouette: np.ndarray | None = None) -> tuple[Skeleton, str, float]:
    """(J, 3) world joints → (Skeleton with labels, sides and names, morphology, confidence).

    silhouette: the (H, W) bool drawing mask, when the skeleton comes from a drawing."""
    plain = Skeleton([f"j{j}" for j in range(len(parents))], parents, positions)
    morph, conf = classify_morphology(plain, radius, override=morphology_override, silhouette=silhouette)
    geo = label_by_geometry(positions, parents, radius, morph)
    labels = list(geo.labels)
    if morph == "non-living":
        # A lamp's stem is a spine, not a neck; a lobe of a tree's crown beside the "head" is
        # a branch, not hair or an ear (which secondary motion would let float).
        labels = ["spine" if l == "neck" else "other" if l in ("hair", "ear") else l for l in labels]
    skel = Skeleton(joint_names(labels, geo.sides), parents, positions, labels, geo.sides)
    return skel, morph, conf


def skin_rig(mesh: Mesh, skeleton: Skeleton, morphology: str, confidence: float,
             inside: InsideFn | None) -> Rig:
    """Bone-heat weights (top-4) for ``mesh`` and ``skeleton`` → validated `Rig`."""
    W = bone_heat_weights(mesh.vertices, mesh.faces, skeleton.rest_positions, skeleton.parents, inside)
    idx, w = top4(W)
    return Rig(mesh, skeleton, idx, w, morphology=morphology, morphology_confidence=float(confidence))
