"""Finer readings of a clause than its verb: the variant of a verb family the words choose
(a salsa or the twist for a dance, floppy or twitching ears, a swishing tail, lying on the
front) and the verbs whose words the single-action rules do not know as motions ("rolls on
the grass", "flopping its ears", "doing the twist").

`refine` is applied by `pipeline.motion.program` to every clause after its verb is found; it
never changes the prompt's single-action class (`MotionProgram.main`).
"""

from __future__ import annotations

import re

# style → pattern on the clause text; the first match wins, no match is the default dance
DANCE_STYLES: tuple[tuple[str, str], ...] = (
    ("breakdance", r"\bbreak ?danc\w*|\bbreaking\b|\bb ?boy\w*|\bb ?girl\w*|\bhead ?spin\w*|\bwindmills?\b"
                   r"|\bhip ?hop\b|\bpower ?moves?\b"),
    ("twist", r"\bthe twist\b|\btwist(s|ing|ed)?\b.*\bdanc|\bdanc\w*\b.*\btwist"),
    ("salsa", r"\bsalsa\w*|\bmambo\w*|\bmerengue\w*|\bcha ?cha\w*|\blatin\b|\bbachata\w*|\brumba\w*"),
    ("disco", r"\bdisco\w*|\bboogie\w*|\bfunk(y)?\b|\b70s\b|\bseventies\b|\bsaturday night\b|\btravolta\b"),
)
DANCE_WORDS = r"\bdanc\w*|\bboogie\w*|\bgroov\w*|\bsalsa\w*|\bdisco\b|\bthe twist\b|\bbreak ?danc\w*"

# ear verbs: a flop is a slow, heavy droop and lift; a twitch a quick small flick
EAR_FLOP = r"\bflop\w*|\bdroop\w*|\bflap\w*|\bbounc\w*|\bfloppy\b|\bswing\w*|\bdangl\w*"
EAR_TWITCH = r"\btwitch\w*|\bwiggl\w*|\bwaggl\w*|\bwag\w*|\bflick\w*|\bshak\w*|\bperk\w*|\bswivel\w*|\bmov\w*" \
             r"|\bjiggl\w*|\bquiver\w*|\bflutter\w*|\bprick\w*"
# tail variants of a wag: a swish is slow and wide, a twitch quick and small at the tip
TAIL_SWISH = r"\bswish\w*|\bsweep\w*|\bswing\w*|\blash\w*|\bswat\w*|\bslowly\b"
TAIL_TWITCH = r"\btwitch\w*|\bflick\w*|\bquiver\w*"
TAIL_WAG = r"\bwag\w*|\bwav\w*|\bshak\w*|\bwiggl\w*|\bwaggl\w*|\bmov\w*|\bthump\w*"

ROLL = r"\broll(s|ing|ed)?\b|\btumbl\w*|\bsomersault\w*"
LIE_BACK = r"\b(on|onto) (its|his|her|their|the) (back|side)\b"
SURFACE = r"\b(on|in|across|along) (the|a) (ground|floor|grass|carpet|mat|bed|sand|mud|snow|lawn|rug)\b"
STYLED_VERBS = ("roll", "ear_flop", "ear_twitch", "dance", "lie", "wag")
LIE_FRONT = r"\b(on|onto) (its|his|her|their|the|a) (front|belly|stomach|tummy|chest)\b|\bface ?down\b|\bprone\b"


def _has(pattern: str, text: str) -> bool:
    return re.search(pattern, text) is not None


STYLE_PATTERNS = (DANCE_WORDS, *(p for _, p in DANCE_STYLES), EAR_FLOP, EAR_TWITCH, TAIL_SWISH, TAIL_TWITCH,
                  TAIL_WAG, ROLL, LIE_FRONT, LIE_BACK, SURFACE)


def matched_tokens(tokens: list[str]) -> set[int]:
    """Indices of the clause's tokens the patterns of this module read (not "unused" words)."""
    text = " ".join(tokens)
    starts = [0]
    for t in tokens[:-1]:
        starts.append(starts[-1] + len(t) + 1)
    out: set[int] = set()
    for pattern in STYLE_PATTERNS:
        for m in re.finditer(pattern, text):
            out |= {k for k, st in enumerate(starts)
                    if m.start() <= st < m.end() or st <= m.start() < st + len(tokens[k])}
    return out


def dance_style(text: str) -> str | None:
    """The dance style a clause names, None for the default dance."""
    return next((style for style, pattern in DANCE_STYLES if _has(pattern, text)), None)


def refine(verb: str | None, tokens: list[str], part: str | None) -> tuple[str | None, str | None]:
    """(verb, style) of a clause: ``verb`` is what the single-action rules found (None: nothing);
    tokens: the clause's words; part: the body part it names."""
    text = " ".join(tokens)
    if part == "ear":
        if _has(EAR_FLOP, text):
            return "ear_flop", None
        if _has(EAR_TWITCH, text) or verb in ("wag", "flap", "shiver", "shake_head", "nod"):
            return "ear_twitch", None
    if part == "tail" and (verb in (None, "wag", "sway", "swing", "shiver", "flap", "idle")
                           and (_has(TAIL_SWISH, text) or _has(TAIL_TWITCH, text) or _has(TAIL_WAG, text))):
        style = "twitch" if _has(TAIL_TWITCH, text) else "swish" if _has(TAIL_SWISH, text) else None
        return "wag", style
    if _has(ROLL, text) and not _has(r"\brock (and|n) roll", text) and verb not in ("walk", "run", "crawl"):
        return "roll", None
    if verb == "dance" or (verb in (None, "idle", "spin", "sway") and _has(DANCE_WORDS, text)) \
            or dance_style(text) in ("twist", "breakdance") and verb in (None, "idle", "spin", "sway"):
        return "dance", dance_style(text)
    if verb == "lie" and _has(LIE_FRONT, text):
        return "lie", "front"
    return verb, None
