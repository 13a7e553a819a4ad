"""Motion capture in: a BVH clip retargeted onto any labelled rig (`retarget`), the bones matched
by name (`names`) and the skeleton understood by its shape (`source`)."""

from pipeline.motion.mocap.retarget import retarget

__all__ = ["retarget"]
