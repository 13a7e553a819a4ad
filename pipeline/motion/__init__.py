"""Motion initialisation: prompt → action, procedural base motion per morphology, cubic NURBS.

Public API: `init_motion(rig, prompt, options) -> MotionInit`, `parse_prompt(text) -> ActionSpec`,
the containers `MotionInit`, `NurbsMotion`, `ContactSchedule`, `ActionSpec`, and
`pipeline.motion.nurbs.evaluate_nurbs`.
"""

from importlib import import_module

_LAZY = {"init_motion": "pipeline.motion.init", "evaluate_nurbs": "pipeline.motion.nurbs",
         "parse_prompt": "pipeline.motion.prompt", "ActionSpec": "pipeline.motion.spec",
         "ContactSchedule": "pipeline.motion.types", "MotionInit": "pipeline.motion.types",
         "NurbsMotion": "pipeline.motion.types"}


def __getattr__(name: str):
    """Lazy exports: reading a prompt (`pipeline.motion.program`) does not load torch."""
    if name in _LAZY:
        return getattr(import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'pipeline.motion' has no attribute {name!r}")


__all__ = ["ActionSpec", "ContactSchedule", "MotionInit", "NurbsMotion", "evaluate_nurbs", "init_motion",
           "parse_prompt"]

