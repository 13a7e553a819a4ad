"""Rigging: skeletons from drawings and meshes, joint labels, skinning weights, morphology.

Public entry points: `rig_from_upload`, `skeleton_overlay`, `classify_morphology`,
`label_skeleton` (names first, geometry otherwise), `label_from_name`, and `drawing_normal`
(which way a drawn rig's drawing faces: +Z for a front view, ∓X for a profile turned to face +Z).
"""

from pipeline.rigging.facing import drawing_normal, face_forward, profile_heading
from pipeline.rigging.labels import label_by_geometry, label_from_name, label_skeleton, side_from_name
from pipeline.rigging.morphology import classify_morphology
from pipeline.rigging.upload import RigResult, relabel_rig, rig_from_upload, skeleton_overlay

__all__ = [
    "RigResult", "classify_morphology", "drawing_normal", "face_forward", "label_by_geometry",
    "label_from_name", "label_skeleton", "profile_heading", "relabel_rig", "rig_from_upload",
    "side_from_name", "skeleton_overlay",
]
