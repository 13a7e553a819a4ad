"""End-to-end time per stage and peak memory on the example drawings.

    .venv/bin/python bench/e2e.py [--only dog fish ...] [--frames 48] [--iterations N]
    .venv/bin/python bench/e2e.py --before ../baseline --repeat 3          # before / after
    .venv/bin/python bench/e2e.py --before ../baseline --repeat 3 --frames 240 \
        --drawing ../shared/data/drawings/char1/texture.png --prompt "a person walking"

Each drawing (with its first prompt) runs all four stages in a fresh Python process, as
`sketch2motion animate` would, so the peak RSS printed is that of one whole job. Prints a
markdown table and saves bench/out/e2e.png (stacked seconds per stage) and bench/out/e2e.md.

With ``--before DIR`` (another checkout of the project, with its own .venv) every job also runs
with that code, before and after alternating run by run so that the machine's load falls on both
alike; the table gives the median of ``--repeat`` fresh processes per drawing and code.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# A child measuring other code (--before) imports the pipeline from that checkout.
CODE = Path(os.environ.get("S2M_BENCH_CODE", ROOT))
sys.path[:0] = [str(CODE), str(ROOT / "bench")]

from common import OUT, machine, print_table  # noqa: E402

STAGES = ("init", "optimize", "secondary", "render")


def child(drawing: Path, prompt: str, frames: int, iterations: int | None, extra: dict | None = None) -> None:
    """Run one job in this process and print its numbers as JSON (the parent parses it).
    ``extra``: more options, merged into the job's (nested dicts merge)."""
    from common import peak_rss_mb  # noqa: PLC0415

    from pipeline.config import AnimateOptions  # noqa: PLC0415
    from pipeline.stages import prepare_job_dir, run_stage  # noqa: PLC0415

    data: dict = {"frames": frames}
    if iterations is not None:
        data["optimize"] = {"iterations": iterations}
    for key, value in (extra or {}).items():
        data[key] = {**data.get(key, {}), **value} if isinstance(value, dict) else value
    options = AnimateOptions.parse(data)
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        t0 = time.perf_counter()
        prepare_job_dir(work, drawing, "sketch", prompt, options)
        seconds, cpu = {}, {}
        for stage in STAGES:
            t, c = time.perf_counter(), time.process_time()
            run_stage(stage, work)
            seconds[stage] = time.perf_counter() - t
            cpu[stage] = time.process_time() - c   # all threads; steadier than wall on a busy host
        wall = time.perf_counter() - t0
        info = json.loads((work / "init.json").read_text())
    print(json.dumps({"seconds": seconds, "cpu": cpu, "wall": wall, "peak_mb": peak_rss_mb(),
                      "vertices": info["vertices"], "faces": info["faces"], "joints": info["joints"],
                      "morphology": info["morphology"], "action": info["action"]}))


def first_prompts(examples: Path) -> dict[str, str]:
    out: dict[str, str] = {}
    with open(examples / "prompts.tsv", newline="") as fh:
        for row in csv.DictReader(fh, delimiter="\t"):
            out.setdefault(row["drawing"], row["prompt"])
    return out


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    names = [r["name"] for r in rows]
    fig, ax = plt.subplots(figsize=(max(6, 0.6 * len(rows) + 2), 4), dpi=110)
    bottom = [0.0] * len(rows)
    for stage in STAGES:
        vals = [r["seconds"][stage] for r in rows]
        ax.bar(names, vals, bottom=bottom, label=stage)
        bottom = [b + v for b, v in zip(bottom, vals)]
    ax.axhline(30, color="k", ls="--", lw=1, label="30 s target")
    ax.set_ylabel("seconds")
    ax.set_title(f"sketch2motion per stage — {machine()}", fontsize=9)
    ax.legend(fontsize=8)
    plt.setp(ax.get_xticklabels(), rotation=40, ha="right")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def run_child(code: Path, drawing: Path, prompt: str, frames: int, iterations: int | None,
              extra: str | None = None) -> dict | None:
    """One job in a fresh process of ``code``'s own interpreter; its numbers, or None on failure.
    ``extra``: JSON of more job options."""
    python = code / ".venv" / "bin" / "python"
    cmd = [str(python if python.exists() else sys.executable), __file__, "--frames", str(frames),
           "--child", str(drawing), prompt]
    if extra:
        cmd[2:2] = ["--options", extra]
    if iterations is not None:
        cmd[2:2] = ["--iterations", str(iterations)]
    # As `sketch2motion` and the worker set it: idle OpenMP threads sleep rather than spin.
    env = {**os.environ, "S2M_BENCH_CODE": str(code), "OMP_WAIT_POLICY": "PASSIVE"}
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=code, env=env)
    if proc.returncode != 0:
        print(f"{drawing.name} ({code}): failed\n{proc.stderr[-2000:]}", file=sys.stderr)
        return None
    return json.loads(proc.stdout.strip().splitlines()[-1])


def jobs(args) -> list[tuple[str, Path, str]]:
    """(name, drawing, prompt) of every job asked for."""
    if args.drawing:
        return [(args.drawing.parent.name if args.drawing.stem == "texture" else args.drawing.stem,
                 args.drawing, args.prompt)]
    return [(name, args.examples / "drawings" / f"{name}.png", prompt)
            for name, prompt in first_prompts(args.examples).items() if not args.only or name in args.only]


def compare(args) -> None:
    """Before (``args.before``) and after (this checkout), interleaved, medians of args.repeat."""
    before, after = args.before.resolve(), ROOT
    rows = []
    for name, drawing, prompt in jobs(args):
        runs: dict[str, list[dict]] = {"before": [], "after": []}
        for _ in range(args.repeat):
            for label, code in (("before", before), ("after", after)):
                r = run_child(code, drawing, prompt, args.frames, args.iterations,
                              args.after_options if label == "after" else None)
                if r is not None:
                    runs[label].append(r)
        if not runs["before"] or not runs["after"]:
            continue
        med = {k: {"wall": statistics.median(r["wall"] for r in v),
                   "peak": statistics.median(r["peak_mb"] for r in v),
                   **{s: statistics.median(r["seconds"][s] for r in v) for s in STAGES}}
               for k, v in runs.items()}
        rows.append((name, med))
        print(f"{name}: before {med['before']['wall']:.2f} s, after {med['after']['wall']:.2f} s "
              f"({med['after']['wall'] / med['before']['wall']:.2f}×), load {os.getloadavg()[0]:.1f}", flush=True)
    if not rows:
        sys.exit("nothing ran")
    header = ["drawing", "before s", "after s", "after / before", "before peak MiB", "after peak MiB",
              *[f"{s} before / after" for s in STAGES]]
    table = [[name, m["before"]["wall"], m["after"]["wall"], m["after"]["wall"] / m["before"]["wall"],
              m["before"]["peak"], m["after"]["peak"],
              *[f"{m['before'][s]:.2f} / {m['after'][s]:.2f}" for s in STAGES]] for name, m in rows]
    ratios = [m["after"]["wall"] / m["before"]["wall"] for _, m in rows]
    table.append(["median", statistics.median(m["before"]["wall"] for _, m in rows),
                  statistics.median(m["after"]["wall"] for _, m in rows), statistics.median(ratios),
                  max(m["before"]["peak"] for _, m in rows), max(m["after"]["peak"] for _, m in rows),
                  *["" for _ in STAGES]])
    options_note = f", after with options {args.after_options}" if args.after_options else ""
    text = print_table(header, table, f"End to end before / after{options_note}, {args.frames} frames, median of "
                                      f"{args.repeat} fresh processes each, interleaved; peak RSS: max "
                                      f"in the last row — machine: {machine()}, load average "
                                      f"{' '.join(f'{x:.1f}' for x in os.getloadavg())} at the end")
    suffix = "_after_options" if args.after_options else ""
    (OUT / f"e2e_compare_{args.frames}{suffix}.md").write_text(text + "\n")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--examples", type=Path, default=ROOT / "examples")
    parser.add_argument("--only", nargs="*")
    parser.add_argument("--frames", type=int, default=48)
    parser.add_argument("--iterations", type=int)
    parser.add_argument("--drawing", type=Path, help="one drawing instead of the examples")
    parser.add_argument("--prompt", default="a person walking", help="the prompt of --drawing")
    parser.add_argument("--before", type=Path, help="checkout of the code to compare with")
    parser.add_argument("--repeat", type=int, default=1, help="fresh processes per drawing (with --before)")
    parser.add_argument("--after-options", help="JSON of job options for this checkout's runs only "
                                                 '(with --before), e.g. \'{"render": {"webm": false}}\'')
    parser.add_argument("--options", help=argparse.SUPPRESS)
    parser.add_argument("--child", nargs=2, metavar=("DRAWING", "PROMPT"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        child(Path(args.child[0]), args.child[1], args.frames, args.iterations,
              json.loads(args.options) if args.options else None)
        return
    OUT.mkdir(parents=True, exist_ok=True)
    if args.before:
        compare(args)
        return
    rows = []
    for name, drawing, prompt in jobs(args):
        r = run_child(ROOT, drawing, prompt, args.frames, args.iterations)
        if r is None:
            continue
        r["name"], r["prompt"] = name, prompt
        rows.append(r)
        print(f"{name}: {r['wall']:.1f} s, {r['peak_mb']:.0f} MiB", flush=True)
    if not rows:
        sys.exit("nothing ran")
    header = ["drawing", "morphology / action", "V", "F", "J", *STAGES, "total s", "CPU s",
              "peak RSS MiB"]
    table = [[r["name"], f"{r['morphology']} / {r['action']}", r["vertices"], r["faces"], r["joints"],
              *[r["seconds"][s] for s in STAGES], r["wall"], sum(r["cpu"].values()), r["peak_mb"]]
             for r in rows]
    n = len(rows)
    table.append(["mean (RSS: max)", "", "", "", "", *[sum(r["seconds"][s] for r in rows) / n for s in STAGES],
                  sum(r["wall"] for r in rows) / n, sum(sum(r["cpu"].values()) for r in rows) / n,
                  max(r["peak_mb"] for r in rows)])
    text = print_table(header, table, f"End to end, {args.frames} frames, default options, "
                                      f"guidance none — machine: {machine()}")
    (OUT / "e2e.md").write_text(text + "\n")
    plot(rows, OUT / "e2e.png")
    print(f"saved {OUT / 'e2e.png'} and {OUT / 'e2e.md'}")


if __name__ == "__main__":
    main()
