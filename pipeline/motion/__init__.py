"""Motion initialisation: prompt → action, procedural base motion per morphology, cubic NURBS.

Public API: `init_motion(rig, prompt, options) -> MotionInit`, `parse_prompt(text) -> ActionSpec`,
the containers `MotionInit`, `NurbsMotion`, `ContactSchedule`, `ActionSpec`, and
`pipeline.motion.nurbs.evaluate_nurbs`.
"""

from pipeline.motion.init import init_motion
from pipeline.motion.nurbs import evaluate_nurbs
from pipeline.motion.types import ActionSpec, ContactSchedule, MotionInit, NurbsMotion

__all__ = ["ActionSpec", "ContactSchedule", "MotionInit", "NurbsMotion", "evaluate_nurbs", "init_motion",
           "parse_prompt"]


def parse_prompt(text: str, use_model: bool = True) -> ActionSpec:
    """Prompt → `ActionSpec` (see `pipeline.motion.prompt.parse_prompt`)."""
    from pipeline.motion.prompt import parse_prompt as _parse  # noqa: PLC0415

    return _parse(text, use_model=use_model)
