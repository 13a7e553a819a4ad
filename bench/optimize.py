"""Optimisation and secondary-motion benchmark: physics metrics before/after, the ablation table,
and timings. Prints markdown tables.

    .venv/bin/python bench/optimize.py [--quick] [--skip-mosds]

Lengths are in character heights H. Skating: mean horizontal speed of planted feet (H/s);
penetration: deepest vertex below the floor (H); floating: mean gap of the lowest vertex in frames
that should touch (H); jitter: mean ‖Δ²x‖ of joint positions (H/frame²); ROM: fraction of
(frame, joint) rotations beyond their limit; seam: loop seam error (rad); MLD: mesh Laplacian
distortion including secondary motion.
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pipeline.config import AnimateOptions  # noqa: E402
from pipeline.metrics import physics_metrics  # noqa: E402
from pipeline.motion.init import init_motion  # noqa: E402
from pipeline.motion.nurbs import clamped_uniform_knots, fit_nurbs  # noqa: E402
from pipeline.motion.types import ActionSpec, ContactSchedule, MotionInit, NurbsMotion  # noqa: E402
from pipeline.optimize import optimize_motion  # noqa: E402
from pipeline.physics.secondary import simulate_secondary  # noqa: E402
from tools.synthetic import make_rig, random_rig  # noqa: E402
from pipeline.types import Mesh, Rig  # noqa: E402

PROMPTS = {"walk": "a character walking", "run": "running fast", "jump": "a big jump"}
COLUMNS = [("foot_skating", "skating"), ("penetration_max", "penetr."), ("floating", "floating"),
           ("jitter", "jitter"), ("rom_violation_rate", "ROM"), ("loop_seam_error", "seam"), ("mld", "MLD")]


def fmt(x: float) -> str:
    return "—" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.4f}"


def row(cells) -> str:
    return "| " + " | ".join(str(c) for c in cells) + " |"


def metrics_of(rig, motion, init, options, secondary=None):
    return physics_metrics(rig, motion, options.fps, init.contacts, cyclic=init.cyclic, secondary=secondary)


def before_after(kinds, actions, options) -> list[dict]:
    print("\n## Physics metrics before → after optimisation (guidance `none`)\n")
    print(row(["rig", "action", "iters", "s"] + [c[1] for c in COLUMNS]))
    print(row(["---"] * (4 + len(COLUMNS))))
    out = []
    for kind in kinds:
        rig = make_rig(kind)
        for action in actions:
            init = init_motion(rig, PROMPTS[action], options)
            m0 = metrics_of(rig, init.motion_params(), init, options)
            res = optimize_motion(rig, init, options)
            m1 = metrics_of(rig, res.motion, init, options)
            print(row([kind, action, res.iterations, f"{res.seconds:.1f}"]
                      + [f"{fmt(m0[k])} → {fmt(m1[k])}" for k, _ in COLUMNS]))
            out.append({"kind": kind, "action": action, "init": m0, "opt": m1, "rig": rig, "init_obj": init})
    return out


def ablation(kinds, actions, options):
    print("\n## Ablation (paper's table layout; mean over rigs × actions)\n")
    variants = [("w/o motion initialization", dict(no_motion_init=True)),
                ("w/o physics-based regularization", dict(no_physics=True)),
                ("w/o secondary motion", dict(no_secondary=True)),
                ("full method", {})]
    print(row(["Methods \\ Metrics"] + [c[1] for c in COLUMNS]))
    print(row(["---"] * (1 + len(COLUMNS))))
    for name, change in variants:
        opts = options.with_updates(**change)
        acc: dict[str, list[float]] = {k: [] for k, _ in COLUMNS}
        for kind in kinds:
            rig = make_rig(kind)
            for action in actions:
                init = init_motion(rig, PROMPTS[action], options)
                res = optimize_motion(rig, init, opts)
                sec = simulate_secondary(rig, res.motion, opts)
                m = metrics_of(rig, res.motion, init, opts, secondary=sec)
                for k, _ in COLUMNS:
                    acc[k].append(m[k])
        print(row([name] + [fmt(float(np.nanmean(v)) if not np.all(np.isnan(v)) else math.nan)
                            for v in acc.values()]))


def standing(rig: Rig) -> Rig:
    """The same rig lifted so its lowest vertex is on the floor."""
    lift = -rig.mesh.vertices[:, 1].min()
    mesh = Mesh(rig.mesh.vertices + [0, lift, 0], rig.mesh.faces)
    sk = rig.skeleton
    skel = type(sk)(sk.names, sk.parents, sk.rest_positions + [0, lift, 0], sk.labels, sk.sides)
    return Rig(mesh, skel, rig.skin_indices, rig.skin_weights, morphology="non-living")


def sway_init(rig: Rig, frames: int, num_ctrl: int = 12) -> MotionInit:
    """Every joint swings 0.2 rad, phase by depth: a stand-in motion for a rig without labels."""
    J = rig.skeleton.num_joints
    s = np.arange(frames) / (frames - 1)
    depth = rig.skeleton.depth()
    rot = np.zeros((J, frames, 3))
    rot[1:, :, 0] = 0.2 * np.sin(2 * np.pi * s[None] - 0.5 * depth[1:, None])
    knots = clamped_uniform_knots(num_ctrl)
    w = np.ones((J, num_ctrl))
    nurbs = NurbsMotion(fit_nurbs(rot, w, knots), w, np.zeros((num_ctrl, 3)), np.ones(num_ctrl), knots)
    return MotionInit(ActionSpec("sway"), nurbs, ContactSchedule.none(frames), cyclic=True, frames=frames,
                      morphology=rig.morphology)


def timed(fn):
    """(result, wall seconds, CPU seconds of this process): CPU time tells a busy machine apart."""
    w0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - w0, time.process_time() - c0


def speed(options, repeats: int):
    print("\n## Speed (guidance `none`, default options, T = 48)\n")
    print(row(["case", "V", "J", "iterations", "wall s", "CPU s", "wall ms / iteration"]))
    print(row(["---"] * 7))
    rig = standing(random_rig(40, 10_000, seed=0))
    init = sway_init(rig, options.frames)
    best = None
    for _ in range(repeats):
        res, wall, cpu = timed(lambda: optimize_motion(rig, init, options))
        best = (res, wall, cpu) if best is None or wall < best[1] else best
    res, wall, cpu = best
    print(row(["random tree, sway", 10_000, 40, res.iterations, f"{wall:.2f}", f"{cpu:.2f}",
               f"{1000 * wall / res.iterations:.0f}"]))
    dense = make_rig("many-limbed", rings=22, segs=16)
    init = init_motion(dense, PROMPTS["walk"], options)
    res, wall, cpu = timed(lambda: optimize_motion(dense, init, options))
    print(row(["many-limbed biped, walk", len(dense.mesh.vertices), dense.skeleton.num_joints, res.iterations,
               f"{wall:.2f}", f"{cpu:.2f}", f"{1000 * wall / res.iterations:.0f}"]))
    secondary_speed(options, repeats)


def secondary_speed(options, repeats: int):
    print("\n## Secondary motion speed (48 frames at 24 fps, default substeps)\n")
    print(row(["rig", "V", "dynamic vertices", "wall s", "CPU s"]))
    print(row(["---"] * 5))
    for rings, segs in ((40, 26), (20, 12)):
        quad = make_rig("quadruped", rings=rings, segs=segs)
        init = init_motion(quad, PROMPTS["walk"], options)
        motion = init.motion_params()
        runs = [timed(lambda quad=quad, motion=motion: simulate_secondary(quad, motion, options))
                for _ in range(repeats)]
        sec, wall, cpu = min(runs, key=lambda r: r[1])
        print(row([f"quadruped {rings}×{segs}", len(quad.mesh.vertices), len(sec.vertex_ids), f"{wall:.2f}",
                   f"{cpu:.2f}"]))


def mosds_tiny(options):
    print("\n## MoSDS on the tiny random test model (CPU), one iteration\n")
    from tests.pipeline.guidance.tiny_t2v import build_tiny_t2v  # noqa: PLC0415
    from pipeline.guidance.registry import make_guidance  # noqa: PLC0415

    rig = make_rig("quadruped")
    with tempfile.TemporaryDirectory() as d, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        build_tiny_t2v(Path(d))
        print(row(["render size", "frames", "iterations", "seconds / iteration"]))
        print(row(["---"] * 4))
        for size, frames in ((64, 8), (256, 16)):
            opts = options.with_updates(guidance={"backend": "mosds", "render_size": size, "guidance_frames": frames},
                                        optimize={"iterations": 3})
            guidance = make_guidance("mosds", opts.guidance, model_dir=d, device="cpu")
            init = init_motion(rig, PROMPTS["walk"], opts)
            res = optimize_motion(rig, init, opts, prompt="a dog walking", guidance=guidance)
            print(row([size, frames, res.iterations, f"{res.seconds / res.iterations:.2f}"]))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="biped walk only, one repeat")
    ap.add_argument("--skip-mosds", action="store_true")
    ap.add_argument("--only", choices=["quality", "ablation", "speed", "secondary", "mosds"])
    args = ap.parse_args()
    options = AnimateOptions()
    kinds = ["biped"] if args.quick else ["biped", "quadruped"]
    actions = ["walk"] if args.quick else ["walk", "run", "jump"]
    print("machine: see the caller's note; torch threads:", __import__("torch").get_num_threads())
    if args.only in (None, "quality"):
        before_after(kinds, actions, options)
    if args.only in (None, "ablation"):
        ablation(kinds, actions, options)
    if args.only in (None, "speed"):
        speed(options, 1 if args.quick else 2)
    if args.only == "secondary":
        secondary_speed(options, 1 if args.quick else 2)
    if args.only in (None, "mosds") and not args.skip_mosds:
        mosds_tiny(options)


if __name__ == "__main__":
    main()
