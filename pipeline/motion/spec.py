"""What a prompt asks one verb to do (`ActionSpec`): no torch here, so the prompt reader and
the API can use it without loading the optimiser's dependencies."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

DIRECTIONS = ("forward", "backward", "left", "right", "circle")


@dataclass
class ActionSpec:
    """The action read from a prompt.

    action: canonical action name (see `pipeline.motion.prompt.ACTIONS`); speed and intensity:
    multipliers around 1.0 (frequency and amplitude); direction: one of `DIRECTIONS`;
    confidence in [0, 1]; evidence: short human-readable reasons (matched words, similarity);
    stroke: the plane a swimming body beats in, "lateral" (fish: side to side) or "vertical"
    (whales, dolphins: flukes up and down); side: "left", "right" or "both" (the character's
    own) for a verb done with one side, None for the verb's default; part: the body part named
    in the prompt ("hand", "tail", ...) or None; count: repetitions asked for ("three times");
    path: "in_place", "sideways", "zigzag" or "around" (a half turn), None for plain travel; with
    "sideways" the direction "left"/"right" is the side travelled to, not a turn; style: the
    variant of a verb family the words chose ("salsa" for a dance, "flop" for ears, "swish"
    for a tail), None for the verb's default.
    """

    action: str
    speed: float = 1.0
    intensity: float = 1.0
    direction: str = "forward"
    confidence: float = 1.0
    evidence: list[str] = field(default_factory=list)
    stroke: str = "lateral"
    side: str | None = None
    part: str | None = None
    count: int = 1
    path: str | None = None
    style: str | None = None

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "ActionSpec":
        return cls(**{k: d[k] for k in ("action", "speed", "intensity", "direction", "confidence",
                                        "evidence", "stroke", "side", "part", "count", "path", "style")
                       if k in d})
