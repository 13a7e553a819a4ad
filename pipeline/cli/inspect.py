"""`sketch2motion inspect FILE`: a summary of any GLB / glTF / OBJ / PLY file."""

from __future__ import annotations

import sys
from pathlib import Path

import click
import numpy as np

from pipeline.errors import InputError
from pipeline.io.gltf_import import LoadedAsset
from pipeline.io.inputs import load_asset
from pipeline.io.jsonio import dumps


def summarise(asset: LoadedAsset) -> dict:
    """A JSON-able summary: mesh sizes, bounds, joint tree, weight statistics, animation."""
    mesh = asset.mesh
    lo, hi = mesh.vertices.min(0), mesh.vertices.max(0)
    out: dict = {
        "format": asset.format,
        "vertices": int(len(mesh.vertices)), "faces": int(len(mesh.faces)),
        "bounds_min": [round(float(x), 5) for x in lo], "bounds_max": [round(float(x), 5) for x in hi],
        "height": round(float(hi[1] - lo[1]), 5),
        "textured": mesh.texture is not None, "vertex_colors": mesh.colors is not None,
        "rigged": asset.rig is not None,
    }
    if asset.rig is not None:
        rig, skel = asset.rig, asset.rig.skeleton
        w = rig.skin_weights
        influences = (w > 1e-6).sum(1)
        out["morphology"] = rig.morphology
        out["joints"] = [{"name": skel.names[j], "parent": int(skel.parents[j]),
                          "label": skel.labels[j], "side": skel.sides[j],
                          "position": [round(float(x), 5) for x in skel.rest_positions[j]]}
                         for j in range(skel.num_joints)]
        per_joint = np.bincount(rig.skin_indices[w > 1e-6], minlength=skel.num_joints)
        out["weights"] = {
            "influences_mean": round(float(influences.mean()), 3),
            "influences_max": int(influences.max()),
            "row_sum_max_error": float(np.abs(w.sum(1) - 1).max()),
            "unused_joints": int((per_joint == 0).sum()),
        }
    if asset.motion is not None:
        T = asset.motion.num_frames
        travel = asset.motion.root[-1] - asset.motion.root[0]
        out["animation"] = {"frames": T, "fps": asset.fps,
                            "duration_s": round((T - 1) / asset.fps, 5) if asset.fps else None,
                            "max_rotation_rad": round(float(np.linalg.norm(asset.motion.rot, axis=-1).max()), 5),
                            "root_travel_m": round(float(np.linalg.norm(travel)), 5),
                            "morph_animated_vertices": int(len(asset.secondary.vertex_ids))
                            if asset.secondary is not None else 0}
    return out


def _tree_lines(joints: list[dict]) -> list[str]:
    kids: dict[int, list[int]] = {}
    for j, jt in enumerate(joints):
        kids.setdefault(jt["parent"], []).append(j)
    lines: list[str] = []

    def walk(j: int, prefix: str, last: bool) -> None:
        jt = joints[j]
        branch = "" if jt["parent"] == -1 else ("└─ " if last else "├─ ")
        side = "" if jt["side"] == "center" else f" {jt['side']}"
        lines.append(f"{prefix}{branch}{jt['name']}  [{jt['label']}{side}]")
        ch = kids.get(j, [])
        for k, c in enumerate(ch):
            walk(c, prefix + ("" if jt["parent"] == -1 else ("   " if last else "│  ")), k == len(ch) - 1)

    for r in kids.get(-1, []):
        walk(r, "", True)
    return lines


@click.command("inspect")
@click.argument("file", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option("--json", "as_json", is_flag=True, help="print the summary as JSON")
def command(file: Path, as_json: bool) -> None:
    """Print a rig summary (joint tree, vertex count, weight stats, animation length) of FILE."""
    try:
        info = summarise(load_asset(file))
    except InputError as exc:
        click.echo(f"error [{exc.code}]: {exc.message}", err=True)
        sys.exit(2)
    if as_json:
        click.echo(dumps(info, indent=2))
        return
    click.echo(f"{file.name}: {info['format'].upper()}, {info['vertices']} vertices, "
               f"{info['faces']} faces, height {info['height']:.3f} m"
               + (", textured" if info["textured"] else "")
               + (", vertex colours" if info["vertex_colors"] else ""))
    if info["rigged"]:
        w = info["weights"]
        click.echo(f"skeleton: {len(info['joints'])} joints, morphology {info['morphology']}")
        for line in _tree_lines(info["joints"]):
            click.echo("  " + line)
        click.echo(f"weights: {w['influences_mean']:.2f} influences per vertex on average "
                   f"(max {w['influences_max']}), row-sum error {w['row_sum_max_error']:.1e}, "
                   f"{w['unused_joints']} joints without vertices")
    else:
        click.echo("no skin (static mesh)")
    if "animation" in info:
        a = info["animation"]
        click.echo(f"animation: {a['frames']} frames at {a['fps']} fps = {a['duration_s']} s, "
                   f"max rotation {a['max_rotation_rad']} rad, root travel {a['root_travel_m']} m, "
                   f"{a['morph_animated_vertices']} morph-animated vertices")
    else:
        click.echo("no animation")
