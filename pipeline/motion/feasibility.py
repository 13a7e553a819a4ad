"""What each verb means for a body that cannot do it literally, written down per body class (a
fish asked to walk swims, a lamp asked to wave sways), and the nearest verb when a rig lacks
the limbs. Every substitution comes with a sentence saying what is performed instead; nothing
is replaced silently."""

from __future__ import annotations

from pipeline.motion.body import Body

# (morphology, verb) → (verb performed, what it means for that body). Checked before the
# body-feature rules below; used only when the body can perform the replacement.
MEANINGS: dict[tuple[str, str], tuple[str, str]] = {
    ("biped", "fly"): ("jump", "a biped cannot fly: it jumps up with its arms raised"),
    ("biped", "swim"): ("walk", "a biped out of water cannot swim: it walks forward"),
    ("quadruped", "fly"): ("jump", "a quadruped cannot fly: it leaps"),
    ("quadruped", "swim"): ("walk", "a quadruped swims by paddling as it walks"),
    ("quadruped", "clap"): ("clap", "a quadruped claps by patting a front paw up and down"),
    ("quadruped", "wave"): ("wave", "a quadruped waves by lifting a front paw"),
    ("flying", "swim"): ("fly", "a bird does not swim here: it flies"),
    ("flying", "crawl"): ("walk", "a bird cannot crawl: it walks"),
    ("flying", "punch"): ("nod", "a bird strikes with its beak: a quick peck forward"),
    ("flying", "clap"): ("clap", "a bird claps by beating its wings together in front of it"),
    ("flying", "wave"): ("wave", "a bird waves a wing"),
    ("aquatic", "walk"): ("swim", "a fish cannot walk: it swims forward"),
    ("aquatic", "run"): ("swim", "a fish cannot run: it swims forward"),
    ("aquatic", "crawl"): ("swim", "a fish cannot crawl: it swims"),
    ("aquatic", "fly"): ("jump", "a fish cannot fly: it jumps out of the water"),
    ("aquatic", "hop"): ("jump", "a fish cannot hop: it jumps out of the water"),
    ("aquatic", "jump"): ("jump", "a fish jumps out of the water: the body arcs up and falls back"),
    ("aquatic", "kick"): ("wag", "a fish kicks by flicking its tail"),
    ("aquatic", "punch"): ("nod", "a fish strikes by lunging its head forward"),
    ("aquatic", "sit"): ("sit", "a fish cannot sit: it settles, its body curling"),
    ("aquatic", "lie"): ("lie", "a fish lies down by settling on the bottom, its body curling"),
    ("aquatic", "kneel"): ("sit", "a fish cannot kneel: it settles, its body curling"),
    ("non-living", "walk"): ("hop", "an object without legs moves by hopping on its base"),
    ("non-living", "run"): ("hop", "an object without legs moves by hopping on its base"),
    ("non-living", "crawl"): ("hop", "an object without legs moves by hopping on its base"),
    ("non-living", "fly"): ("jump", "an object cannot fly: it jumps"),
    ("non-living", "swim"): ("sway", "an object cannot swim: it sways"),
    ("non-living", "wave"): ("sway", "an object without arms waves by swaying its top"),
    ("non-living", "wag"): ("sway", "an object without a tail wags by swaying"),
    ("non-living", "kick"): ("nod", "an object without legs kicks by snapping its top forward"),
    ("non-living", "punch"): ("nod", "an object without arms punches by snapping its top forward"),
    ("non-living", "nod"): ("nod", "an object nods by bending at its joints"),
    ("non-living", "sit"): ("sit", "an object sits by curling down at its joints"),
    ("non-living", "lie"): ("lie", "an object lies down by tipping over if it stands tall, else by curling "
                                   "down at its joints"),
    ("non-living", "clap"): ("nod", "an object without hands claps by bobbing its top"),
}


def _can(body: Body, action: str) -> bool:
    legs, arms = body.legs, body.arms
    wings, tails = body.limbs_of("wing"), body.limbs_of("tail")
    side_fins = [f for f in body.limbs_of("fin") if f.sign]
    front = any(l.front for l in legs)
    head = bool(body.neck or body.head or body.spine)
    needs = {
        "walk": len(legs) >= 2, "run": len(legs) >= 2, "crawl": len(legs) >= 2,
        "fly": bool(wings), "swim": bool(tails or side_fins or legs),
        "wag": bool(tails), "wave": bool(arms or front or wings or side_fins),
        "kick": len(legs) >= 2, "punch": bool(arms or front),
        "nod": head, "hop": bool(body.contact_joints),
        "jump": bool(body.contact_joints or tails),
        "clap": len(arms) >= 2 or front or len(wings) >= 2, "throw": bool(arms or front or wings),
        "swing": bool(arms or front or wings), "scratch": bool((arms and body.head) or legs),
        "flap": bool(wings or arms or front), "shake_head": head, "look_around": head, "peck": head or bool(legs),
        "ear_flop": bool(body.limbs_of("ear")), "ear_twitch": bool(body.limbs_of("ear")),
        "kneel": bool(legs) or not tails, "sit": bool(legs or body.spine), "lie": bool(legs or body.spine),
    }
    return needs.get(action, True)


_FALLBACKS = {"walk": ("hop", "swim", "sway"), "run": ("hop", "swim", "sway"), "crawl": ("walk", "swim", "sway"),
              "fly": ("jump", "hop", "sway"), "swim": ("walk", "sway"), "wag": ("sway",),
              "wave": ("sway",), "kick": ("nod", "sway"), "punch": ("nod", "sway"), "nod": ("sway",),
              "hop": ("jump", "sway"), "jump": ("hop", "sway"), "clap": ("wave", "nod", "sway"),
              "throw": ("punch", "nod", "sway"), "swing": ("wave", "sway"), "scratch": ("shiver", "sway"),
              "flap": ("wave", "sway"), "shake_head": ("sway",), "look_around": ("sway",), "peck": ("nod", "sway"),
              "ear_flop": ("nod", "sway"), "ear_twitch": ("shake_head", "sway"),
              "sit": ("crouch", "sway"), "lie": ("crouch", "sway"), "kneel": ("crouch", "sway")}


def feasible_action(body: Body, action: str) -> tuple[str, str | None]:
    """(verb to perform, a sentence saying what is performed instead, or None)."""
    meaning = MEANINGS.get((body.morphology, action))
    if meaning is not None and _can(body, meaning[0]):
        performed, sentence = meaning
        said = f"{body.morphology}: {sentence}"
        return performed, (f"{said} (performing '{performed}')" if performed != action else said)
    if _can(body, action):
        return action, None
    sub = next((a for a in _FALLBACKS.get(action, ()) if _can(body, a)), "sway")
    return sub, (f"this {body.morphology} rig has no limb that can {action.replace('_', ' ')}; "
                 f"performing '{sub}' instead")
