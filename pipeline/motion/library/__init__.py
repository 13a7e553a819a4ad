"""The procedural action library: dense joint-rotation trajectories per (body, verb).

One module per family of actions; each generator registers itself in `REGISTRY` (see
`base.register`), which is the one list of what the library can do:

- `gaits`: walk, run, crawl;           - `leaps`: jump, hop;
- `movers`: swim, fly;                  - `in_place`: idle, wave, wag, spin, nod, sway, ears;
- `dances`: the dance family (default, twist, salsa, disco, breakdance);
- `strikes`: kick, punch;               - `poses`: key poses and held states (sit, lie, ...);
- `rolls`: roll over;
- `gestures`: clap, throw, swing, scratch, flap, shiver, shake_head, look_around, peck, turn;
- `reach`: two-bone aiming used by the gestures.

Conventions (rotation axes, key poses, root travel) are in `base`.
"""

from pipeline.motion.body import Body
from pipeline.motion.library import (  # noqa: F401 (registration)
    dances,
    gaits,
    gestures,
    in_place,
    leaps,
    movers,
    poses,
    rolls,
    strikes,
)
from pipeline.motion.library.base import (
    REGISTRY,
    Design,
    Verb,
    chain_bend_axis,
    gait_wave,
    keyed,
    raised,
    swing_bump,
)
from pipeline.motion.library.gaits import leg_axes, leg_hangs, leg_phase
from pipeline.motion.library.in_place import SLENDER_RATIO, slender, trunk
from pipeline.motion.spec import ActionSpec

GENERATORS = {name: verb.generate for name, verb in REGISTRY.items()}


def generate(body: Body, spec: ActionSpec, frames: int, fps: int) -> Design:
    """Dense design for a verb that `feasibility.feasible_action` accepted for this body."""
    return REGISTRY[spec.action].generate(body, spec, frames, fps)


__all__ = ["GENERATORS", "REGISTRY", "SLENDER_RATIO", "Design", "Verb", "chain_bend_axis", "gait_wave",
           "generate", "keyed", "leg_axes", "leg_hangs", "leg_phase", "raised", "slender", "swing_bump", "trunk"]
