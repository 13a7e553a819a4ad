"""How each stage's cost grows with vertices (2k–50k), frames (24–240) and joints (10–100).

    .venv/bin/python bench/scaling.py [--quick] [--iterations 40]

Stages are called directly (no job directory): init = drawing → rig (`rig_from_upload`, mesh size
set by ``rig.face_budget``, so its vertex axis reaches the ~30k vertices the budget allows) plus
`init_motion`; optimize = `optimize_motion` (guidance none, ``--iterations`` iterations, so the
exponent is that of one iteration); secondary = `simulate_secondary`; render = `write_preview`
(MP4, thumbnail, contact sheet; ``--render-size`` px without supersampling, so the curve is
cheap to measure — the default preview is 512 px at 2× supersampling). Apart from init's vertex
axis, the inputs are procedural tube characters (`tools.synthetic`) of the requested size: a
quadruped for vertices and frames, a
centipede of the requested joint count at ~5k vertices for joints. On the frames and joints axes
"init" is `init_motion` alone (rigging a drawing does not depend on either). The preview uses
the fixed three-quarter view: the default "auto" view follows a character once its walk is
long enough, which a longer clip would switch on part-way along the frames axis, mixing two
per-frame costs into one exponent (the following view is measured by `bench/e2e.py`).

Prints one table per axis with the fitted growth exponent k (t ∝ size^k) and the peak RSS of
each stage, and saves bench/out/scaling.png and bench/out/scaling.md.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "bench")]

from common import OUT, growth_exponent, machine, measure, print_table  # noqa: E402

from pipeline import synthetic  # noqa: E402
from pipeline.config import AnimateOptions  # noqa: E402
from pipeline.types import Animation  # noqa: E402

STAGES = ("init", "optimize", "secondary", "render")
PROMPT = "a dog walking"
DRAWING = ROOT / "examples" / "drawings" / "dog.png"


def quadruped_with_vertices(vertices: int):
    """The synthetic quadruped with about ``vertices`` vertices (19 tubes of rings × segs)."""
    per_tube = max(vertices / 19 - 2, 24)
    segs = max(8, round(per_tube ** 0.5))
    rings = max(3, round(per_tube / segs))
    return synthetic.make_rig("quadruped", rings=rings, segs=segs)


def centipede_layout(joints: int):
    """A spine along z with two 2-joint legs per segment, antennae and a tail (soft parts for the
    secondary stage): about ``joints`` joints."""
    segments = max(1, round((joints - 6) / 5))
    J = [("tail", None, (0, 0.40, -0.5), "root", "center", 0.08)]
    for k in range(segments):
        z = -0.5 + (k + 1) / (segments + 1)
        J.append((f"seg{k}", J[-1][0] if k == 0 else f"seg{k - 1}", (0, 0.40, z), "spine", "center", 0.08))
        for side, s in (("left", 1), ("right", -1)):
            J += [(f"{side}_leg{k}", f"seg{k}", (s * 0.12, 0.36, z), "leg_upper", side, 0.03),
                  (f"{side}_foot{k}", f"{side}_leg{k}", (s * 0.22, 0.03, z), "foot", side, 0.03)]
    J.append(("head", f"seg{segments - 1}", (0, 0.42, 0.6), "head", "center", 0.07))
    for side, s in (("left", 1), ("right", -1)):
        J.append((f"{side}_antenna", "head", (s * 0.08, 0.60, 0.72), "ear", side, 0.015))
    J += [("tail_1", "tail", (0, 0.45, -0.7), "tail", "center", 0.03),
          ("tail_2", "tail_1", (0, 0.50, -0.85), "tail", "center", 0.02)]
    return J


def centipede_with_joints(joints: int, vertices: int = 5000):
    layout = centipede_layout(joints)
    # make_rig builds from its LAYOUTS table; register this size there under its own name.
    name = f"bench-centipede-{len(layout)}"
    synthetic.LAYOUTS[name] = lambda: layout
    per_tube = max(vertices / (len(layout) - 1) - 2, 24)
    segs = max(6, round(per_tube ** 0.5))
    rig = synthetic.make_rig(name, rings=max(3, round(per_tube / segs)), segs=segs)
    rig.morphology = "quadruped"
    return rig


def run_stages(rig, options: AnimateOptions, init_from_drawing: bool) -> dict[str, tuple[float, float]]:
    """Seconds and peak RSS (MiB) of each stage for one input."""
    from pipeline.motion import init_motion  # noqa: PLC0415
    from pipeline.optimize import optimize_motion  # noqa: PLC0415
    from pipeline.physics.secondary import simulate_secondary  # noqa: PLC0415
    from pipeline.render.preview import write_preview  # noqa: PLC0415
    from pipeline.rigging import rig_from_upload  # noqa: PLC0415

    out = {}
    with measure() as m:
        if init_from_drawing:
            rig = rig_from_upload(DRAWING, options).rig
        init = init_motion(rig, PROMPT, options)
    out["init"] = (m.seconds, m.peak_mb)
    with measure() as m:
        motion = optimize_motion(rig, init, options, prompt=PROMPT).motion
    out["optimize"] = (m.seconds, m.peak_mb)
    with measure() as m:
        secondary = simulate_secondary(rig, motion, options)
    out["secondary"] = (m.seconds, m.peak_mb)
    with tempfile.TemporaryDirectory() as tmp, measure() as m:
        write_preview(Animation(rig, motion, float(options.fps), secondary), Path(tmp), options.render)
    out["render"] = (m.seconds, m.peak_mb)
    out["_size"] = (len(rig.mesh.vertices), rig.skeleton.num_joints)
    return out


def sweep(axis: str, points: list[int], iterations: int, render_size: int) -> list[dict]:
    rows = []
    for p in points:
        frames = p if axis == "frames" else 48
        options = AnimateOptions.parse({"frames": frames, "optimize": {"iterations": iterations},
                                        "render": {"size": render_size, "supersample": 1,
                                                   "view": "three_quarter"}})
        if axis == "vertices":
            # Init rigs the drawing at a face budget of ~2 faces per vertex; the later stages use
            # a synthetic character of exactly this size.
            init_opts = options.model_copy(update={"rig": options.rig.model_copy(
                update={"face_budget": min(60000, max(500, 2 * p))})})
            r_init = run_stages(None, init_opts, init_from_drawing=True)
            r = run_stages(quadruped_with_vertices(p), options, init_from_drawing=False)
            r["init"], r["_init_vertices"] = r_init["init"], r_init["_size"][0]
        elif axis == "frames":
            r = run_stages(quadruped_with_vertices(5000), options, init_from_drawing=False)
        else:
            r = run_stages(centipede_with_joints(p), options, init_from_drawing=False)
        r["point"], r["frames"] = p, frames
        rows.append(r)
        print(f"{axis}={p}: " + ", ".join(f"{s} {r[s][0]:.2f}s" for s in STAGES), flush=True)
    return rows


def measured_size(axis: str, r: dict, stage: str) -> float:
    if axis == "vertices":
        return r["_init_vertices"] if stage == "init" else r["_size"][0]
    return r["frames"] if axis == "frames" else r["_size"][1]


def tables(results: dict[str, list[dict]]) -> str:
    texts = []
    for axis, rows in results.items():
        header = [axis, "V", "J", *[f"{s} s" for s in STAGES], *[f"{s} MiB" for s in STAGES]]
        body = [[r["point"], r["_size"][0], r["_size"][1], *[r[s][0] for s in STAGES],
                 *[r[s][1] for s in STAGES]] for r in rows]
        body.append(["k (t ∝ n^k)", "", "",
                     *[growth_exponent([measured_size(axis, r, s) for r in rows],
                                       [r[s][0] for r in rows]) for s in STAGES],
                     "", "", "", ""])
        texts.append(print_table(header, body, f"Scaling with {axis} — machine: {machine()}"))
    return "\n\n".join(texts)


def plot(results: dict[str, list[dict]], path: Path) -> None:
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    fig, axes = plt.subplots(1, len(results), figsize=(4.2 * len(results), 3.8), dpi=110)
    for ax, (axis, rows) in zip(list(getattr(axes, "flat", [axes])), results.items()):
        for s in STAGES:
            x = [measured_size(axis, r, s) for r in rows]
            y = [r[s][0] for r in rows]
            ax.loglog(x, y, "o-", label=f"{s} (k={growth_exponent(x, y):.2f})")
        ax.set_xlabel(axis)
        ax.set_ylabel("seconds")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
    fig.suptitle(f"stage cost scaling — {machine()}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="three points per axis")
    parser.add_argument("--iterations", type=int, default=40)
    parser.add_argument("--axes", nargs="*", default=["vertices", "frames", "joints"])
    parser.add_argument("--render-size", type=int, default=256,
                        help="preview size (no supersampling) for the render stage's curve")
    args = parser.parse_args()
    points = {"vertices": [2000, 5000, 10000, 20000, 50000], "frames": [24, 48, 96, 168, 240],
              "joints": [10, 20, 40, 70, 100]}
    if args.quick:
        points = {"vertices": [2000, 10000, 50000], "frames": [24, 96, 240], "joints": [10, 40, 100]}
    results = {a: sweep(a, points[a], args.iterations, args.render_size) for a in args.axes}
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "scaling.md").write_text(tables(results) + "\n")
    plot(results, OUT / "scaling.png")
    print(f"saved {OUT / 'scaling.png'} and {OUT / 'scaling.md'}")


if __name__ == "__main__":
    main()
