"""Motion initialisation: prompt → action, procedural base motion per morphology, cubic NURBS.

Public API: `init_motion(rig, prompt, options) -> MotionInit`, `parse_prompt(text) -> ActionSpec`,
the containers `MotionInit`, `NurbsMotion`, `ContactSchedule`, `ActionSpec`, and
`pipeline.motion.nurbs.evaluate_nurbs`.
"""

from pipeline.motion.init import init_motion
from pipeline.motion.nurbs import evaluate_nurbs
from pipeline.motion.prompt import parse_prompt
from pipeline.motion.types import ActionSpec, ContactSchedule, MotionInit, NurbsMotion

__all__ = ["ActionSpec", "ContactSchedule", "MotionInit", "NurbsMotion", "evaluate_nurbs", "init_motion",
           "parse_prompt"]

