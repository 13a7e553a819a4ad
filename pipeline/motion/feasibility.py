"""Which actions a body can perform, and the nearest one when it cannot (a fish asked to walk
swims, a lamp asked to wave sways)."""

from __future__ import annotations

from pipeline.motion.body import Body

# Preferred substitute per (morphology, action); checked before the body-feature rules below.
SUBSTITUTES: dict[tuple[str, str], str] = {
    ("biped", "fly"): "jump", ("biped", "swim"): "walk",
    ("quadruped", "fly"): "jump", ("quadruped", "swim"): "walk",
    ("flying", "swim"): "fly", ("flying", "crawl"): "walk", ("flying", "punch"): "nod",
    ("aquatic", "walk"): "swim", ("aquatic", "run"): "swim", ("aquatic", "crawl"): "swim",
    ("aquatic", "fly"): "jump", ("aquatic", "hop"): "jump", ("aquatic", "kick"): "wag",
    ("aquatic", "punch"): "nod",
    ("non-living", "walk"): "hop", ("non-living", "run"): "hop", ("non-living", "crawl"): "hop",
    ("non-living", "fly"): "jump", ("non-living", "swim"): "sway", ("non-living", "wave"): "sway",
    ("non-living", "wag"): "sway", ("non-living", "kick"): "nod", ("non-living", "punch"): "nod",
}


def _can(body: Body, action: str) -> bool:
    legs, arms = body.legs, body.arms
    wings, tails = body.limbs_of("wing"), body.limbs_of("tail")
    side_fins = [f for f in body.limbs_of("fin") if f.sign]
    needs = {
        "walk": len(legs) >= 2, "run": len(legs) >= 2, "crawl": len(legs) >= 2,
        "fly": bool(wings), "swim": bool(tails or side_fins or legs),
        "wag": bool(tails), "wave": bool(arms or any(l.front for l in legs) or wings or side_fins),
        "kick": len(legs) >= 2, "punch": bool(arms or any(l.front for l in legs)),
        "nod": bool(body.neck or body.head or body.spine), "hop": bool(body.contact_joints),
        "jump": bool(body.contact_joints or tails),
    }
    return needs.get(action, True)


def _fallback(body: Body, action: str) -> str:
    chain = {"walk": ("hop", "swim", "sway"), "run": ("hop", "swim", "sway"), "crawl": ("walk", "swim", "sway"),
             "fly": ("jump", "hop", "sway"), "swim": ("walk", "sway"), "wag": ("sway",),
             "wave": ("sway",), "kick": ("nod", "sway"), "punch": ("nod", "sway"), "nod": ("sway",),
             "hop": ("jump", "sway"), "jump": ("hop", "sway")}
    return next((a for a in chain.get(action, ()) if _can(body, a)), "sway")


def feasible_action(body: Body, action: str) -> tuple[str, str | None]:
    """(action to perform, note explaining a substitution or None)."""
    sub = SUBSTITUTES.get((body.morphology, action))
    if sub is not None and _can(body, sub):
        article = "an" if body.morphology[0] in "aeiou" else "a"
        return sub, f"{article} {body.morphology} character cannot {action}; performing '{sub}' instead"
    if _can(body, action):
        return action, None
    sub = _fallback(body, action)
    return sub, f"this {body.morphology} rig lacks the limbs to {action}; performing '{sub}' instead"
