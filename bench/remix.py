"""Remix against the full job: the same drawing's rig animated again with another prompt.

    .venv/bin/python bench/remix.py [--only kid dog fish] [--rounds 3] [--frames 48] [--same-prompt]

In one warm process (as a worker runs them; one untimed job first), for each drawing and round:
a full job (rigging + motion) with the drawing's first prompt, then a remix of it
(`pipeline.stages.prepare_remix_dir`: the motion stages only) with a second prompt (or, with
--same-prompt, the first again: the same motion work, so the difference is the rigging alone),
the two alternating so a change of machine load hits both alike. Prints the median seconds per stage,
the remix's share of the full job's time and the load average before and after; saves
bench/out/remix.md.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "bench")]

from common import OUT, machine, print_table  # noqa: E402

STAGES = ("init", "optimize", "secondary", "render")
REMIX_PROMPT = "jumping up and down happily"


def run_job(workdir: Path) -> dict[str, float]:
    """Every stage of the prepared job in ``workdir``: wall seconds per stage, and ``cpu``: the
    process's CPU seconds for all of them (all threads; steadier than wall on a busy host)."""
    from pipeline.stages import run_stage  # noqa: PLC0415

    seconds, cpu = {}, time.process_time()
    for stage in STAGES:
        t0 = time.perf_counter()
        run_stage(stage, workdir)
        seconds[stage] = time.perf_counter() - t0
    return {**seconds, "cpu": time.process_time() - cpu}


def full_then_remix(drawing: Path, prompt: str, options, tmp: Path, remix_prompt: str) -> tuple[dict, dict]:
    from pipeline.stages import prepare_job_dir, prepare_remix_dir  # noqa: PLC0415

    full, remix = tmp / "full", tmp / "remix"
    t0 = time.perf_counter()
    prepare_job_dir(full, drawing, "sketch", prompt, options)
    full_s = {"prepare": time.perf_counter() - t0, **run_job(full)}
    t0 = time.perf_counter()
    prepare_remix_dir(remix, full / "rig.glb", remix_prompt or prompt, options, source_dir=full)
    remix_s = {"prepare": time.perf_counter() - t0, **run_job(remix)}
    return full_s, remix_s


def _wall(run: dict[str, float]) -> float:
    return sum(v for k, v in run.items() if k != "cpu")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="*", default=["kid", "dog", "fish"])
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--frames", type=int, default=48)
    parser.add_argument("--same-prompt", action="store_true",
                        help="remix with the full job's own prompt (isolates the rigging's share)")
    args = parser.parse_args()
    remix_prompt = "" if args.same_prompt else REMIX_PROMPT

    from e2e import first_prompts  # noqa: PLC0415
    from pipeline.config import AnimateOptions  # noqa: PLC0415

    examples = ROOT / "examples"
    prompts = first_prompts(examples)
    options = AnimateOptions.parse({"frames": args.frames})
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:  # warm-up: imports, torch's first calls
        full_then_remix(examples / "drawings" / f"{args.only[0]}.png", prompts[args.only[0]], options,
                        Path(tmp), remix_prompt)
    rows, shares, cpu_shares = [], [], []
    for name in args.only:
        fulls, remixes = [], []
        for _ in range(args.rounds):
            with tempfile.TemporaryDirectory() as tmp:
                full_s, remix_s = full_then_remix(examples / "drawings" / f"{name}.png", prompts[name],
                                                  options, Path(tmp), remix_prompt)
            fulls.append(full_s)
            remixes.append(remix_s)
        for label, runs in (("full", fulls), ("remix", remixes)):
            med = {k: statistics.median(r[k] for r in runs) for k in ("prepare", *STAGES, "cpu")}
            total = statistics.median(_wall(r) for r in runs)
            rows.append([name, label, *[round(med[k], 3) for k in ("prepare", *STAGES)], round(total, 2),
                         round(med["cpu"], 2)])
        share = statistics.median(_wall(r) / _wall(f) for f, r in zip(fulls, remixes))
        cpu_share = statistics.median(r["cpu"] / f["cpu"] for f, r in zip(fulls, remixes))
        shares.append(share)
        cpu_shares.append(cpu_share)
        rows.append([name, "remix / full", "", "", "", "", "", f"{100 * share:.0f} %",
                     f"{100 * cpu_share:.0f} %"])
    load_after = os.getloadavg()
    header = ["drawing", "job", "prepare s", "init s", "optimize s", "secondary s", "render s",
              "total s (median)", "CPU s"]
    which = "the same prompt" if args.same_prompt else f"remix prompt {REMIX_PROMPT!r}"
    title = (f"{args.frames} frames, default options, {which}, {args.rounds} alternating rounds · "
             f"{machine()} · load average {load_before[0]:.2f} before, {load_after[0]:.2f} after")
    text = print_table(header, rows, title=title)
    verdict = (f"remix / full, median over drawings: wall {100 * statistics.median(shares):.0f} %, "
               f"CPU {100 * statistics.median(cpu_shares):.0f} % (target ≤ 60 %)")
    print(verdict)
    OUT.mkdir(exist_ok=True)
    name = "remix_same_prompt.md" if args.same_prompt else "remix.md"
    (OUT / name).write_text(text + "\n\n" + verdict + "\n")


if __name__ == "__main__":
    main()
