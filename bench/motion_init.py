"""Motion initialisation checks per (morphology, action), prompt-parsing speed and accuracy.

    .venv/bin/python bench/motion_init.py [--sheets DIR] [--frames 48] [--fps 24]

Prints one table row per (synthetic rig, action): the action performed after the feasibility
mapping, loop seam error (rad), largest |rotation| / ROM limit, planted-foot slide (fraction of
leg length per frame), frame-0 ground gap and deepest penetration (fraction of height), root
travel (m), left/right anti-phase error (fraction of half a cycle) and init time. Then the
prompt test set's accuracy and the parse timings (model load, 100 prompts after load).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pipeline.config import AnimateOptions  # noqa: E402
from pipeline.motion import init_motion  # noqa: E402
from pipeline.motion.checks import evaluate_init  # noqa: E402
from pipeline.motion.prompt import ACTIONS, embedding_model, parse_prompts  # noqa: E402
from tools.synthetic import make_rig  # noqa: E402

KINDS = ("biped", "quadruped", "flying", "aquatic", "non-living", "many-limbed")


def motion_table(frames: int, fps: int, sheets: Path | None) -> None:
    print(f"{'rig':11s} {'asked':6s} {'done':6s} {'seam':>8s} {'rom':>5s} {'skate':>6s} {'ground0':>8s} "
          f"{'penetr':>7s} {'travel':>6s} {'antiph':>6s} {'ms':>5s}")
    for kind in KINDS:
        rig = make_rig(kind)
        for action in ACTIONS:
            t0 = time.perf_counter()
            init = init_motion(rig, action, AnimateOptions(action=action, frames=frames, fps=fps))
            ms = 1000 * (time.perf_counter() - t0)
            r = evaluate_init(rig, init)
            print(f"{kind:11s} {action:6s} {init.action.action:6s} {r['seam']:8.1e} {r['rom']:5.2f} "
                  f"{r['skate']:6.3f} {r['ground0']:8.1e} {r['penetration']:7.4f} {r['travel']:6.2f} "
                  f"{r['antiphase']:6.3f} {ms:5.0f}")
            if sheets is not None:
                from pipeline.motion.sheet import contact_sheet  # noqa: PLC0415

                contact_sheet(rig, init.motion_params(), sheets / f"{kind}_{action}.png",
                              f"{kind}: '{action}' → {init.action.action}", planted=init.contacts.planted,
                              foot_joints=init.contacts.foot_joints)


def prompt_report() -> None:
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "pipeline" / "motion"))
    from prompt_cases import CASES, HELDOUT  # noqa: PLC0415

    t0 = time.perf_counter()
    embedding_model()
    load = time.perf_counter() - t0
    texts = [t for t, _ in CASES]
    t0 = time.perf_counter()
    parse_prompts(["a fish exploring the coral reef"])   # prototype embeddings + first forward pass
    warm = time.perf_counter() - t0
    t0 = time.perf_counter()
    specs = parse_prompts(texts[:100])
    batch = time.perf_counter() - t0
    specs = parse_prompts(texts)
    right = sum(s.action == a for s, (_, a) in zip(specs, CASES))
    rules = parse_prompts(texts, use_model=False)
    right_rules = sum(s.action == a for s, (_, a) in zip(rules, CASES))
    print(f"\nprompt test set: {len(CASES)} prompts, accuracy {right / len(CASES):.1%} "
          f"(rules only: {right_rules / len(CASES):.1%})")
    held = parse_prompts([t for t, _ in HELDOUT])
    right_held = sum(s.action == a for s, (_, a) in zip(held, HELDOUT))
    print(f"held-out set: {len(HELDOUT)} prompts, accuracy {right_held / len(HELDOUT):.1%}")
    print(f"model load {load:.2f} s; prototypes + first pass {warm:.2f} s; 100 prompts after load {batch:.2f} s")
    for s, (t, a) in list(zip(specs, CASES)) + list(zip(held, HELDOUT)):
        if s.action != a:
            print(f"  miss: {t!r}: expected {a}, got {s.action} ({s.confidence:.2f})")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sheets", type=Path, default=None, help="write a contact sheet PNG per pair here")
    ap.add_argument("--frames", type=int, default=48)
    ap.add_argument("--fps", type=int, default=24)
    ap.add_argument("--no-prompts", action="store_true")
    args = ap.parse_args()
    motion_table(args.frames, args.fps, args.sheets)
    if not args.no_prompts:
        prompt_report()


if __name__ == "__main__":
    main()
