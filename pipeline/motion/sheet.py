"""A quick contact sheet of a motion (side and front views of skinned vertices and bones) for
looking at procedural actions; matplotlib, no GPU, no renderer."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pipeline.kinematics import pose_numpy
from pipeline.types import MotionParams, Rig


def contact_sheet(rig: Rig, motion: MotionParams, path: str | Path, title: str = "",
                  panels: int = 8, planted: np.ndarray | None = None,
                  foot_joints: list[int] | None = None) -> Path:
    """Write a PNG: side view (Z→, Y↑), front view (X→, Y↑) and top view (Z→, X↑) at ``panels``
    evenly spaced frames, then all of them overlaid in world space (travel and foot placement).
    Planted feet are drawn as red dots; ground ticks every 10 cm show sliding."""
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    verts, G = pose_numpy(rig, motion.rot, motion.root, motion.offsets)
    joints = G[:, :, :3, 3]
    T = motion.num_frames
    frames = np.linspace(0, T - 1, panels).round().astype(int)
    H = max(float(np.ptp(rig.mesh.vertices, axis=0).max()), 1e-3)   # largest extent
    parents = rig.skeleton.parents
    fig, axes = plt.subplots(4, panels, figsize=(2.0 * panels, 9.5), squeeze=False)
    views = ((2, 1, "side"), (0, 1, "front"), (2, 0, "top"))
    for row, (axis, up, name) in enumerate(views):
        for k, t in enumerate(frames):
            ax = axes[row, k]
            cx = joints[t, 0, axis]
            ax.scatter(verts[t, ::3, axis], verts[t, ::3, up], s=0.3, c="0.65")
            for j in range(1, len(parents)):
                p = parents[j]
                ax.plot(joints[t, [p, j], axis], joints[t, [p, j], up], "-", c="tab:blue", lw=1.2)
            if planted is not None and foot_joints:
                for f, j in enumerate(foot_joints):
                    if planted[t, f]:
                        ax.plot(joints[t, j, axis], joints[t, j, up], "o", c="red", ms=3)
            ax.set_xlim(cx - 0.65 * H, cx + 0.65 * H)
            if up == 1:
                ax.axhline(0, c="k", lw=0.8)
                ticks = np.arange(np.floor((cx - H) * 10), np.ceil((cx + H) * 10) + 1) / 10
                ax.plot(ticks, np.zeros_like(ticks), "|", c="k", ms=4)
                ax.set_ylim(-0.1 * H, 1.2 * H)
            else:
                cy = joints[t, 0, up]
                ax.set_ylim(cy - 0.65 * H, cy + 0.65 * H)
            ax.set_aspect("equal")
            ax.set_xticks([]); ax.set_yticks([])
            ax.set_title(f"{name} t={t}", fontsize=7)
    gs = axes[3, 0].get_gridspec()
    for ax in axes[3]:
        ax.remove()
    strip = fig.add_subplot(gs[3, :])
    cmap = plt.get_cmap("viridis")
    for k, t in enumerate(frames):
        for j in range(1, len(parents)):
            p = parents[j]
            strip.plot(joints[t, [p, j], 2], joints[t, [p, j], 1], "-", c=cmap(k / max(panels - 1, 1)), lw=1)
    if planted is not None and foot_joints:
        for f, j in enumerate(foot_joints):
            m = planted[:, f]
            strip.plot(joints[m, j, 2], joints[m, j, 1], ".", c="red", ms=2)
    strip.axhline(0, c="k", lw=0.8)
    strip.set_aspect("equal")
    strip.set_title("side view, world space, frames overlaid (red: planted feet)", fontsize=8)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path
