"""FK + LBS speed: ours against the `lbs` function of the PyPI package smplx as a peer.

V = 20,000 vertices, J = 64 joints, T = 48 frames (the batch), float32 on the CPU. smplx gets
the same skeleton, weights and rest vertices, zero shape and pose blend shapes, and a one-hot
joint regressor that picks J extra vertices placed at the joints (its API regresses joints
from vertices). Usage: python bench/kinematics.py [--repeats N]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _util import machine, median_seconds, table  # noqa: E402

from pipeline.kinematics import RigTensors  # noqa: E402
from tools.synthetic import random_rig  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=9)
    ap.add_argument("--vertices", type=int, default=20_000)
    ap.add_argument("--joints", type=int, default=64)
    ap.add_argument("--frames", type=int, default=48)
    args = ap.parse_args()
    from smplx.lbs import lbs  # noqa: PLC0415

    V, J, T = args.vertices, args.joints, args.frames
    rig = random_rig(J, V, seed=0)
    rt = RigTensors.from_rig(rig)
    gen = torch.Generator().manual_seed(0)
    rot = 0.3 * torch.randn(T, J, 3, generator=gen)
    root = torch.zeros(T, 3)
    off = torch.zeros(T, J, 3)

    def ours_fwd():
        with torch.no_grad():
            rt.pose(rot, root, off)

    def ours_fwd_bwd():
        r = rot.clone().requires_grad_()
        v, _ = rt.pose(r, root, off)
        v.sum().backward()

    # smplx: extra J vertices at the joints so its regressor reproduces our rest joints exactly
    v_template = torch.cat([rt.vertices, torch.from_numpy(rig.skeleton.rest_positions)])
    Vs = V + J
    J_regressor = torch.zeros(J, Vs)
    J_regressor[torch.arange(J), V + torch.arange(J)] = 1.0
    weights = torch.cat([rt.weights, torch.eye(J)])
    shapedirs = torch.zeros(Vs, 3, 1)
    posedirs = torch.zeros((J - 1) * 9, Vs * 3)
    parents = torch.tensor(rt.parents, dtype=torch.long)
    betas = torch.zeros(T, 1)

    def smplx_call(pose):
        return lbs(betas, pose, v_template, shapedirs, posedirs, J_regressor, parents, weights)[0]

    def smplx_fwd():
        with torch.no_grad():
            smplx_call(rot.reshape(T, J * 3))

    def smplx_fwd_bwd():
        p = rot.reshape(T, J * 3).clone().requires_grad_()
        smplx_call(p).sum().backward()

    # same result check (smplx has no root translation; ours uses zero here)
    with torch.no_grad():
        ours_v = rt.pose(rot, root, off)[0]
        theirs = smplx_call(rot.reshape(T, J * 3))[:, :V]
    max_diff = float((ours_v - theirs).abs().max())

    rows = []
    for name, a, b in (("forward", ours_fwd, smplx_fwd), ("forward+backward", ours_fwd_bwd, smplx_fwd_bwd)):
        t_ours = median_seconds(a, args.repeats)
        t_smplx = median_seconds(b, args.repeats)
        rows.append([name, t_ours * 1e3, t_smplx * 1e3, t_smplx / t_ours])
    print(f"FK + LBS, V={V}, J={J}, T={T}, float32 · {machine()}")
    print(f"max |ours − smplx| vertex difference: {max_diff:.2e} m")
    print(table(["pass", "ours (ms)", "smplx lbs (ms)", "smplx / ours"], rows))


if __name__ == "__main__":
    main()
