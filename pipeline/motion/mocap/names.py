"""What a motion capture bone is, from its name: a joint label, a side and, for legs, front or
hind.

Built on the rig's own name rules (`pipeline.rigging.labels`: Mixamo ``mixamorig:LeftUpLeg``,
Rokoko ``LeftThigh``/``LeftShin``, Blender ``thigh.L``, Unreal-style names) and extended with the
CMU ASF names (``lfemur``, ``rtibia``, ``lhumerus``, ``lowerback``, ``thorax``...) and the
qualifiers of quadruped rigs (``FrontLeftLeg``, ``HindLeg_R``, ``BackLeftUpLeg``).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from pipeline.rigging.labels import _normalise_name, label_from_name, side_from_name

# CMU's ASF bone names, after a one-letter side prefix.
_CMU_SIDED = {"hipjoint": "leg_upper", "femur": "leg_upper", "tibia": "leg_lower", "foot": "foot",
              "toes": "foot", "clavicle": "arm_upper", "humerus": "arm_upper", "radius": "arm_lower",
              "wrist": "hand", "hand": "hand", "fingers": "hand", "thumb": "hand"}
_CMU_CENTRE = {"lowerback": "spine", "upperback": "spine", "thorax": "spine", "lowerneck": "neck",
               "upperneck": "neck"}
_CMU = re.compile(r"([lr])(" + "|".join(_CMU_SIDED) + r")")
_FRONT = frozenset({"front", "fore"})
_HIND = frozenset({"hind", "rear"})


@dataclass(frozen=True)
class BoneRole:
    """label: a `pipeline.types.JOINT_LABELS` entry or None (unknown); side: left / right /
    center or None; end: "front" / "hind" for a quadruped's legs named so, else None."""

    label: str | None
    side: str | None
    end: str | None = None


def bone_role(name: str) -> BoneRole:
    """The role a conventional bone name gives (see module doc); unknown parts are None."""
    compact = _normalise_name(name).replace("_", "")
    cmu = _CMU.fullmatch(compact)
    if cmu:
        return BoneRole(_CMU_SIDED[cmu.group(2)], "left" if cmu.group(1) == "l" else "right")
    if compact in _CMU_CENTRE:
        return BoneRole(_CMU_CENTRE[compact], "center")
    tokens = _normalise_name(name).split("_")
    side = side_from_name(name)
    end = None
    kept = []
    for k, token in enumerate(tokens):
        if token in _FRONT and tokens[k + 1:k + 2] != ["arm"]:   # "fore_arm" is a forearm
            end = "front"
        elif token in _HIND or (token == "back" and side in ("left", "right")):
            end = "hind"     # "BackLeftLeg" is a hind leg; a bare "LowerBack" is the spine
        else:
            kept.append(token)
    label = label_from_name("_".join(kept)) if kept else None
    return BoneRole(label, side, end)
