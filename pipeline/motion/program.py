"""Prompt → motion program: segments in sequence, each a base verb with layers on body parts.

"a girl walks forward and then jumps three times while waving her left hand" becomes

    walk forward, then jump ×3 + left hand: wave

Clauses are split at connectives ("then", "and then", "after that", "before", "after",
"while", commas and "and"); in each clause the verb is found with the single-action rules of
`pipeline.motion.prompt` (lemmas, phrases, typos, negation), then refined by the finer verbs of
the library (`VERB_OF_WORD`, `VERB_OF_PHRASE`, `VERB_WITH_PART`), and its body part, side
(the character's own left and right), count, tempo, amplitude and path are read. "while" — and
"and" between a gesture of one part and a base motion — layers the gesture on the base; the
other connectives make a sequence. `MotionProgram.main` is the single-action classification of
the whole prompt, so the old label stays reported; `MotionProgram.main_verb` is the verb the
program performs for the mention that classification goes by ("sits down": class idle, verb sit).
Body-part words (a knee, a heel, a fist: the leg, foot, hand of the side named) are read from
the one table `prompt.PART_WORDS`.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field, replace

from pipeline.motion import prompt as P
from pipeline.motion import styles
from pipeline.motion.library import REGISTRY
from pipeline.motion.spec import ActionSpec

NUMBERS = {"one": 1, "two": 2, "three": 3, "four": 4, "five": 5, "six": 6, "seven": 7, "eight": 8,
           "nine": 9, "ten": 10, "a": 1, "couple": 2, "few": 3, "several": 3}
COUNT_WORDS = {"once": 1, "twice": 2, "thrice": 3, "repeatedly": 3}
LOCOMOTION = {"walk", "run", "crawl", "swim", "fly", "hop"}
HELD = {"sit", "lie", "crouch", "kneel", "reach"}
FLIGHT_WORDS = {"fly", "flying", "flies", "flew", "soar", "soaring", "air", "sky", "airborne", "takes", "take"}
STOP_WORDS = {"stop", "stops", "stopped", "stopping", "halt", "halts", "freeze", "freezes", "pause", "pauses"}
CONNECTIVE_WORDS = {"then", "and", "while", "whilst", "before", "after", "afterwards", "afterward",
                    "next", "finally", "meanwhile", "later"}
# Words that carry no motion of their own: never listed as unused.
FILLER = P._COMMON | P.DETERMINERS | {"is", "are", "am", "was", "were", "starts", "start", "begins",
                                      "begin", "keeps", "keep", "does", "do", "doing", "goes", "go", "going",
                                      "just", "also", "again", "there", "here", "s", "times", "time", "him",
                                      "them", "me", "us", "itself", "herself", "himself", "slightly",
                                      "that", "same", "own", "which", "who", "like", "gets", "get"}


@dataclass
class Segment:
    """One step of the program: ``spec`` is the base (``spec.action`` a verb of the library),
    ``layers`` the gestures on body parts done at the same time; weight: relative duration."""

    spec: ActionSpec
    layers: list[ActionSpec] = field(default_factory=list)
    weight: float = 1.0

    def to_dict(self) -> dict:
        return {"spec": self.spec.to_dict(), "layers": [l.to_dict() for l in self.layers],
                "weight": self.weight}

    @classmethod
    def from_dict(cls, d: dict) -> "Segment":
        return cls(ActionSpec.from_dict(d["spec"]), [ActionSpec.from_dict(l) for l in d.get("layers", [])],
                   float(d.get("weight", 1.0)))


@dataclass
class MotionProgram:
    """What a prompt asks for: segments in order; main: the single-action classification of the
    whole prompt (its ``action`` is one of `ACTIONS`); main_verb: the program's main action, the
    library verb of the mention that classification goes by ("sits down" is the class ``idle``
    and the verb ``sit``); unused: words of the prompt no rule read; negated: verbs the prompt
    rules out ("without jumping")."""

    segments: list[Segment]
    main: ActionSpec
    unused: list[str] = field(default_factory=list)
    negated: list[str] = field(default_factory=list)
    main_verb: str = ""

    def __post_init__(self) -> None:
        self.main_verb = self.main_verb or self.segments[0].spec.action

    def to_dict(self) -> dict:
        return {"segments": [s.to_dict() for s in self.segments], "main": self.main.to_dict(),
                "main_verb": self.main_verb, "unused": list(self.unused), "negated": list(self.negated)}

    @classmethod
    def from_dict(cls, d: dict) -> "MotionProgram":
        return cls([Segment.from_dict(s) for s in d["segments"]], ActionSpec.from_dict(d["main"]),
                   list(d.get("unused", [])), list(d.get("negated", [])), str(d.get("main_verb", "")))

    @classmethod
    def single(cls, spec: ActionSpec) -> "MotionProgram":
        return cls([Segment(spec, [], 1.0)], spec)

    def describe(self, seconds: list[float] | None = None) -> str:
        """Readable text: "walk forward (2.0 s), then jump ×3 (1.0 s) + left hand: wave"."""
        parts = []
        for k, seg in enumerate(self.segments):
            text = describe_spec(seg.spec)
            if seconds is not None and k < len(seconds):
                text += f" ({seconds[k]:.1f} s)"
            for layer in seg.layers:
                text += f" + {_part_phrase(layer)}: {describe_spec(layer, with_part=False)}"
            parts.append(text)
        out = ", then ".join(parts)
        if self.negated:
            out += "; not: " + ", ".join(self.negated)
        return out


def _part_phrase(spec: ActionSpec) -> str:
    part = spec.part or {"wag": "tail", "shake_head": "head", "look_around": "head", "nod": "head",
                         "peck": "head", "flap": "wings", "clap": "hands", "ear_flop": "ears",
                         "ear_twitch": "ears"}.get(spec.action, "arm")
    if spec.side == "both":
        return f"both {part}s" if not part.endswith("s") else f"both {part}"
    side = f"{spec.side} " if spec.side in ("left", "right") else ""
    return f"{side}{part}"


def describe_spec(spec: ActionSpec, with_part: bool = True) -> str:
    words = [spec.action.replace("_", " ")]
    if with_part and (spec.part or spec.side):
        words.append(f"({_part_phrase(spec)})")
    if spec.style:
        words.append({"front": "on its front", "and_back": "onto its back and back"}.get(spec.style, f"({spec.style})"))
    if spec.path == "sideways":
        words.append(f"sideways to the {'right' if spec.direction == 'right' else 'left'}")
    elif spec.action == "turn":
        words.append("around" if spec.path == "around" else spec.direction)
    elif spec.action == "roll":
        words.append("to the left" if spec.direction == "left" else "to the right")
    elif spec.action in LOCOMOTION or spec.direction != "forward":
        words.append({"forward": "forward", "backward": "backward", "left": "turning left",
                      "right": "turning right", "circle": "in a circle"}[spec.direction])
    if spec.path and spec.action != "turn" and spec.path != "sideways":
        words.append(spec.path.replace("_", " "))
    if spec.count > 1:
        words.append(f"×{spec.count}")
    if spec.speed < 0.9:
        words.append("slowly")
    elif spec.speed > 1.1:
        words.append("fast")
    if spec.intensity < 0.9:
        words.append("gently")
    elif spec.intensity > 1.1:
        words.append("strongly")
    return " ".join(words)


# ----------------------------------------------------------------------------- parsing

@dataclass
class _Clause:
    link: str                       # how it joins the previous clause: start | then | and | while | after
    tokens: list[str]
    start: int                      # index of its first token in the prompt
    spec: ActionSpec | None = None
    position: int = 0               # prompt index of the verb
    tier: int = P.IDLE              # how the verb was read (`prompt.EXACT` … `prompt.IDLE`)
    used: set[int] = field(default_factory=set)


def prompt_tokens(text: str) -> list[str]:
    """Words and clause punctuation of a prompt (apostrophes dropped, like `prompt.tokenize`)."""
    return re.findall(r"[a-z0-9]+|[,;.!?]", text.lower().replace("'", "").replace("’", ""))


def _split(tokens: list[str]) -> list[_Clause]:
    """Clauses at connectives and punctuation; ``link`` records the connective."""
    clauses = [_Clause("start", [], 0)]
    i = 0
    while i < len(tokens):
        t = tokens[i]
        nxt = tokens[i + 1] if i + 1 < len(tokens) else ""
        link, skip = None, 0
        if t in ",;.!?":
            link, skip = ("then", 2) if nxt == "then" else (",", 1)
        elif t == "and" and nxt in ("then", "finally", "afterwards"):
            link, skip = "then", 2
        elif t in ("then", "afterwards", "afterward", "next", "finally", "later"):
            link, skip = "then", 1
        elif t == "after" and nxt == "that":
            link, skip = "then", 2
        elif t in ("while", "whilst", "meanwhile"):
            link, skip = "while", 1
        elif t == "before":
            link, skip = "then", 1
        elif t == "after":
            link, skip = "after", 1
        elif t == "and":
            link, skip = "and", 1
        if link is None:
            clauses[-1].tokens.append(t)
            i += 1
            continue
        if link == "," and clauses[-1].link == "start" and not clauses[-1].tokens:
            i += skip
            continue
        clauses.append(_Clause(link, [], i + skip))
        i += skip
    return [c for c in clauses if c.tokens or c.link == "start"]


def _lemmas(tokens: list[str]) -> list[str]:
    vocab = set(P.LEXICON) | {w for p in P.PHRASES for w in p[0]} | {key[0] for key in P.VERB_WITH_PART}
    return [P.lemma(t, vocab) for t in tokens]


def _find_part(tokens: list[str], lemmas: list[str], used: set[int]) -> tuple[str | None, str | None]:
    """(part, side) named in a clause (`prompt.PART_WORDS`): "her left hand" → ("hand", "left"),
    "raises the right knee" → ("leg", "right"), "its left front hoof" → ("paw", "left"); plural
    parts without a side → "both"."""
    for i, t in enumerate(tokens):
        word = P.PART_WORDS.get(t)
        if word is None:
            continue
        if tokens[i + 1:i + 2] == ["of"] and any(t2 in P.PART_WORDS for t2 in tokens[i + 2:i + 5]):
            used.add(i)                 # "the fingers of her left hand": the hand, with its side
            continue
        side, side_at = _side_before(tokens, i)
        if word.sided and side is None:
            continue                    # "swinging its hips": the pelvis, not a leg
        used |= {i, *side_at}
        part = word.part
        before = range(max(0, i - 2), i)
        if part in ("leg", "foot") and any(tokens[k] in P.FRONT_WORDS for k in before):
            part = "paw"
        used |= {k for k in before if tokens[k] in P.FRONT_WORDS | P.HIND_WORDS}
        if side is None and word.plural:
            side = "both"
        return part, side
    for i, t in enumerate(tokens):     # "kick with the left", "on his right side"
        if t in ("left", "right") and (i == 0 or tokens[i - 1] not in ("turn", "turns", "turning", "turned", "to")):
            used.add(i)
            return None, t
    return None, None


def _side_before(tokens: list[str], i: int) -> tuple[str | None, list[int]]:
    """The side named in the three words before a part ("her left front paw"), and where."""
    side, at = None, []
    for k in range(max(0, i - 3), i):
        if tokens[k] in ("left", "right"):
            side = tokens[k]
            at.append(k)
        elif tokens[k] in ("both", "two", "each"):
            side = "both"
            at.append(k)
    return side, at


def _find_count(tokens: list[str], used: set[int]) -> int:
    for i, t in enumerate(tokens):
        if t in COUNT_WORDS:
            used.add(i)
            return COUNT_WORDS[t]
        if t in ("times", "time") and i > 0:
            prev = tokens[i - 1]
            n = int(prev) if prev.isdigit() else NUMBERS.get(prev)
            if n:
                used |= {i - 1, i} | ({i - 2} if i > 1 and tokens[i - 2] in ("a", "of") else set())
                return max(1, min(int(n), 12))
        if t == "over" and tokens[i + 1:i + 3] == ["and", "over"]:
            used |= {i, i + 1, i + 2}
            return 3
    return 1


def _find_path(tokens: list[str], used: set[int]) -> str | None:
    text = " ".join(tokens)
    for pattern, path in ((r"\bin place\b|\bon the spot\b|\bon the same spot\b", "in_place"),
                          (r"\bsideways\b|\bsidestep\w*|\bside ?ways\b|\bsideward\w*|\bside step\w*"
                           r"|\bcrab ?walk\w*|\bto (the|its|his|her|their) (left|right) side\b", "sideways"),
                          (r"\bzig ?zag\w*|\bzig-zag\w*|\bweav(e|es|ing)\b", "zigzag")):
        found = list(re.finditer(pattern, text))
        for m in found:
            start = len(text[:m.start()].split())
            used |= set(range(start, start + len(m.group(0).split())))
        if found:
            return path
    return None


def _modifier_words(tokens: list[str], used: set[int]) -> tuple[float, float, str]:
    """Speed, intensity, direction of a clause (`prompt._modifiers`), marking the words read."""
    speed, intensity, direction = P._modifiers(tokens, [])
    for i, t in enumerate(tokens):
        if t in P.SPEED_WORDS or t in P.INTENSITY_WORDS:
            used.add(i)
            if i > 0 and tokens[i - 1] in P.BOOSTERS:
                used.add(i - 1)
        if t in ("backward", "backwards", "reverse", "circle", "circles", "circling", "forward", "forwards",
                 "ahead", "towards", "toward", "viewer", "camera", "leftwards", "rightwards"):
            used.add(i)
    text = " ".join(tokens)
    for m in re.finditer(r"\ba (little|bit)\b", text):
        start = len(text[:m.start()].split())
        used |= {start, start + 1}
        intensity *= 0.7
    return speed, intensity, direction


def _verb_for(mention, tokens: list[str], lemmas: list[str], part: str | None, side: str | None,
              flight: bool) -> tuple[str, set[int]]:
    """The library verb for a rule mention (tier, position, label, ...), and the tokens it used."""
    _, i, label, _, _, _ = mention
    for phrase, *_ in P.PHRASES:
        n = len(phrase)
        if tuple(lemmas[i:i + n]) == phrase:
            verb = P.VERB_OF_PHRASE.get(phrase, label)
            verb = P.verb_with_part(lemmas[i], part, side) or verb
            return verb, set(range(i, i + n))
    lem = lemmas[i]
    verb = label
    if lem in P.LEXICON and P.LEXICON[lem][0] == label:
        verb = P.VERB_OF_WORD.get(lem, label)
    verb = P.verb_with_part(lem, part, side) or verb
    if verb == "flap" and flight:
        verb = "fly"                   # "flapping its wings as it flies": flight, not a flap on the spot
    if verb == "look_around" and not any(w in tokens for w in ("around", "left", "right", "about", "round")):
        verb = "idle"                  # "looking at the flowers": standing and looking
    return verb, {i}


def _parse_clause(clause: _Clause, subject: str | None, flight: bool, negated: list[str]) -> None:
    toks = clause.tokens
    lemmas = _lemmas(toks)
    used: set[int] = set()
    part, side = _find_part(toks, lemmas, used)
    count = _find_count(toks, used)
    path = _find_path(toks, used)
    speed, intensity, direction = _modifier_words(toks, used)
    evidence: list[str] = []
    mentions = [m for m in P._match_actions(toks, lemmas, subject, evidence)]
    for i, l in enumerate(lemmas):      # verbs the clause rules out
        if (l in P.LEXICON or l in P.VERB_OF_WORD) and P._negated(lemmas, i):
            negated.append(P.VERB_OF_WORD.get(l, P.LEXICON.get(l, (l,))[0]))
            used |= {i} | {k for k in range(max(0, i - 2), i) if lemmas[k] in P.NEGATIONS}
    turn = next((i for i, l in enumerate(lemmas) if l in ("turn", "rotate")), None)
    if turn is not None and (direction in ("left", "right") or "around" in toks or "round" in toks):
        around = "around" in toks or "round" in toks
        span = {turn} | {i for i, t in enumerate(toks) if t in ("left", "right", "around", "round", "to", "the")}
        if not mentions or mentions[0][2] in ("spin", "idle"):
            mentions = []
            direction = direction if direction in ("left", "right") else "left"
            clause.spec = ActionSpec("turn", speed, intensity, direction, 0.9, [f"'{toks[turn]}' → turn"],
                                     path="around" if around else None)
            clause.position, clause.tier = clause.start + turn, P.EXACT
            clause.used = {clause.start + k for k in used | span}
            return
    stop = next((i for i, t in enumerate(toks) if t in STOP_WORDS), None)
    mentions = [m for m in mentions if m[1] != stop]     # "stops" is a halt, never a typo of "steps"
    if not mentions:
        verb, style = styles.refine(None, toks, part)
        if verb is not None:            # "rolls in the grass", "doing the twist": words the rules lack
            first = min(styles.matched_tokens(toks) or {0})
            mentions = [(P.IDLE, first, verb, None, None, 0.8)]
        elif stop is None:
            clause.used = {clause.start + k for k in used}
            return
        else:
            mentions = [(P.IDLE, stop, "idle", None, None, 0.8)]
            used.add(stop)
    mention = mentions[0]
    verb, span = _verb_for(mention, toks, lemmas, part, side, flight)
    refined, style = styles.refine(verb, toks, part)
    verb = refined or verb
    if style is not None or verb in styles.STYLED_VERBS:
        span |= styles.matched_tokens(toks)
    used |= span
    for other in mentions[1:]:          # words that name the same verb again: "standing idle"
        other_verb, other_span = _verb_for(other, toks, lemmas, part, side, flight)
        if other_verb == verb:
            used |= other_span
    _, pos, label, sp, it, conf = mention
    if sp is not None and verb == label:
        speed *= sp
    if it is not None and verb == label:     # "kneel" as a nod is a deep one; as a kneel, a kneel
        intensity *= it
    if verb == "turn" and direction == "forward":
        direction = "left"
    if verb == "turn" and ("around" in toks or "round" in toks):
        path = "around"
    if verb in LOCOMOTION and direction == "forward" and path is None and ("around" in toks or "round" in toks):
        direction = "circle"            # "runs around", "flies round and round": a circle
        used |= {i for i, t in enumerate(toks) if t in ("around", "round")}
    if verb == "roll" and side in ("left", "right"):     # "rolls to the left": the way it rolls
        direction, side, part = side, None, None
    if path == "sideways":              # "to the left / right" is the side travelled to, not a turn
        direction = direction if direction in ("left", "right") else side if side in ("left", "right") else "left"
        side = None
    stroke = "vertical" if P.VERTICAL_SWIMMERS.intersection(toks) else "lateral"
    clause.spec = ActionSpec(verb, P._clip(speed, 0.4, 2.0), P._clip(intensity, 0.5, 1.6), direction, conf,
                             [f"'{' '.join(toks[k] for k in sorted(span))}' → {verb}"], stroke,
                             side=side, part=part, count=count, path=path, style=style)
    clause.position, clause.tier = clause.start + pos, mention[0]
    clause.used = {clause.start + k for k in used}


def _layerable(spec: ActionSpec) -> bool:
    verb = REGISTRY.get(spec.action)
    return bool(verb and verb.parts) and spec.action not in ("kick", "punch")


def _is_base(spec: ActionSpec) -> bool:
    return spec.action in LOCOMOTION or spec.action in HELD or spec.action in ("idle", "dance", "sway")


def _weight(spec: ActionSpec) -> float:
    if spec.action in LOCOMOTION:
        w = 2.0
    elif spec.action in HELD or spec.action in ("stand_up", "stretch", "bow"):
        w = 1.5
    elif spec.action in ("jump", "kick", "punch", "throw", "turn"):
        w = 1.0
    else:
        w = 1.5
    return w * (spec.count if spec.count > 1 and spec.action in ("jump", "kick", "punch", "throw", "nod", "hop",
                                                                  "bow") else 1) / max(spec.speed, 0.5) ** 0.5


def parse_program(text: str, use_model: bool = True) -> MotionProgram:
    """Prompt → `MotionProgram`. Raises InputError ``prompt_empty`` / ``prompt_too_long``."""
    return parse_programs([text], use_model)[0]


def parse_programs(texts: list[str], use_model: bool = True) -> list[MotionProgram]:
    """Batch `parse_program` (the sentence model, when needed, encodes every prompt at once)."""
    mains = P.parse_prompts(texts, use_model=use_model)
    return [_program(P.check_prompt(t), main) for t, main in zip(texts, mains)]


def _program(text: str, main: ActionSpec) -> MotionProgram:
    tokens = prompt_tokens(text)
    subject = P.subject_morphology([t for t in tokens if t.isalpha()])
    flight = bool(FLIGHT_WORDS.intersection(tokens)) and "flap" not in " ".join(tokens[:1])
    negated: list[str] = []
    clauses = _split(tokens)
    for c in clauses:
        _parse_clause(c, subject, flight, negated)
    used = set().union(*(c.used for c in clauses))
    with_verb = [c for c in clauses if c.spec is not None]
    if not with_verb:           # nothing the rules read clause by clause: the whole-prompt class
        program = MotionProgram.single(replace(main, evidence=list(main.evidence)))
        for c in clauses:       # its modifiers still count as read
            used |= c.used
        program.unused = _unused(tokens, used | _class_words(tokens, main), subject)
        program.negated = sorted(set(negated))
        return program
    # A clause without a verb lends its part, side and count to the verb before it.
    for k, c in enumerate(clauses):
        if c.spec is None and k > 0:
            prev = next((p for p in reversed(clauses[:k]) if p.spec is not None), None)
            if prev is not None and prev.spec is not None:
                extra: set[int] = set()
                part, side = _find_part(c.tokens, _lemmas(c.tokens), extra)
                if part and prev.spec.part is None:
                    prev.spec = replace(prev.spec, part=part, side=side or prev.spec.side)
                    used |= {c.start + e for e in extra}
    segments = _arrange(with_verb)
    # The main verb is found as the single-action class is: the earliest mention of the best tier.
    first = min(with_verb, key=lambda c: (c.tier, c.position))
    assert first.spec is not None
    program = MotionProgram(segments, main, negated=sorted(set(negated)), main_verb=first.spec.action)
    program.unused = _unused(tokens, used, subject)
    return program


def _arrange(clauses: list[_Clause]) -> list[Segment]:
    """Sequence and layers from the clauses' links."""
    order: list[_Clause] = []
    for c in clauses:
        if c.link == "after" and order and c is not clauses[0]:
            order.insert(len(order) - 1, c)       # "jumps after running": run, then jump
        else:
            order.append(c)
    segments: list[Segment] = []
    for c in order:
        spec = c.spec
        assert spec is not None
        if segments and c.link in ("while", "and", ","):
            seg = segments[-1]
            if _layerable(spec) and (c.link == "while" or seg.spec.action in LOCOMOTION
                                     or seg.spec.action in HELD or seg.spec.action == "idle"):
                seg.layers.append(spec)
                continue
            if c.link == "while" and _is_base(spec) and _layerable(seg.spec) and not seg.layers:
                seg.layers.append(seg.spec)        # "waving while walking": walk is the base
                seg.spec = spec
                seg.weight = _weight(spec)
                continue
        segments.append(Segment(spec, [], _weight(spec)))
    return segments


def _class_words(tokens: list[str], main: ActionSpec) -> set[int]:
    """Token indices the whole-prompt classification read (its evidence quotes them)."""
    quoted = {w for e in main.evidence for w in re.findall(r"'([a-z ]+)'", e) for w in w.split()}
    return {i for i, t in enumerate(tokens) if t in quoted}


def _unused(tokens: list[str], used: set[int], subject: str | None) -> list[str]:
    out = []
    for i, t in enumerate(tokens):
        if i in used or not t.isalpha() or t in FILLER or t in CONNECTIVE_WORDS or t in P.NEGATIONS:
            continue
        if P._SUBJECT_OF.get(P.lemma(t, set(P._SUBJECT_OF))):
            continue
        out.append(t)
    return out
