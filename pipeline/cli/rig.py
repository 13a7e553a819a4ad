"""`sketch2motion rig INPUT -o rig.glb [--mask MASK] [--crop X,Y,W,H] [--joints-json FILE]
[--overlay PNG] [--mask-out PNG]`.

Rigs a drawing (or a mesh) and writes the rigged rest pose as a GLB; optionally the joints as
JSON (name, parent, label, side, world position and, for drawings, the pixel in the input image),
a picture of the skeleton over the drawing (with the sheet and crop found) and the silhouette
used. Every pixel coordinate is in the input's displayed frame (after EXIF orientation).
"""

from __future__ import annotations

import sys
from pathlib import Path

import click

from pipeline.errors import InputError
from pipeline.io.jsonio import dumps


def parse_crop(text: str | None) -> tuple[int, int, int, int] | None:
    """``"x,y,w,h"`` → (x, y, w, h); `InputError("invalid_crop")` when it is not four integers."""
    if text is None:
        return None
    parts = [p.strip() for p in text.replace(" ", ",").split(",") if p.strip()]
    try:
        values = tuple(int(p) for p in parts)
    except ValueError:
        values = ()
    if len(values) != 4:
        raise InputError("invalid_crop", f"--crop takes X,Y,WIDTH,HEIGHT in pixels, got {text!r}",
                         field="options.crop")
    return values


@click.command("rig")
@click.argument("input_path", metavar="INPUT", type=click.Path(dir_okay=False, path_type=Path))
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path), required=True,
              help="rigged rest-pose GLB to write")
@click.option("--mask", type=click.Path(exists=True, dir_okay=False, path_type=Path),
              help="silhouette image (white inside) overriding the automatic one")
@click.option("--joints-json", type=click.Path(dir_okay=False, path_type=Path),
              help="write joints, labels and morphology as JSON")
@click.option("--overlay", type=click.Path(dir_okay=False, path_type=Path),
              help="write a PNG of the skeleton drawn over the drawing")
@click.option("--mask-out", type=click.Path(dir_okay=False, path_type=Path),
              help="write the silhouette used (white inside) at the input's displayed size")
@click.option("--crop", default=None, metavar="X,Y,W,H",
              help="use only this box of the drawing (displayed pixels, after EXIF orientation)")
@click.option("--options", "options_json", default=None, help="AnimateOptions as JSON")
def command(input_path: Path, output: Path, mask: Path | None, joints_json: Path | None,
            overlay: Path | None, mask_out: Path | None, crop: str | None, options_json: str | None) -> None:
    """Rig INPUT (a drawing or a mesh) and write the rigged rest pose as a GLB."""
    from PIL import Image  # noqa: PLC0415

    from pipeline.config import AnimateOptions  # noqa: PLC0415
    from pipeline.io.gltf_export import export_glb  # noqa: PLC0415
    from pipeline.rigging import rig_from_upload, skeleton_overlay  # noqa: PLC0415
    from pipeline.rigging.joint_file import result_joints_document  # noqa: PLC0415

    from pipeline.shape.image_io import save_mask  # noqa: PLC0415

    try:
        options = AnimateOptions.parse(options_json)
        if crop is not None:
            options = options.with_updates(crop=parse_crop(crop))
        result = rig_from_upload(input_path, options, mask_path=mask)
    except InputError as exc:
        click.echo(f"error [{exc.code}]: {exc.message}", err=True)
        sys.exit(2)
    export_glb(result.rig, output)
    if joints_json is not None:
        joints_json.parent.mkdir(parents=True, exist_ok=True)
        joints_json.write_text(dumps(result_joints_document(result), indent=1))
    if overlay is not None:
        overlay.parent.mkdir(parents=True, exist_ok=True)
        Image.fromarray(skeleton_overlay(result)).save(overlay)
    if mask_out is not None and result.mask is not None:
        mask_out.parent.mkdir(parents=True, exist_ok=True)
        save_mask(mask_out, result.mask)
    if result.left_out:
        click.echo(f"left out {len(result.left_out)} other mark(s) on the sheet (x, y, w, h): "
                   + "; ".join(",".join(map(str, b)) for b in result.left_out[:5]), err=True)
    rig = result.rig
    steps = ", ".join(f"{k} {v:.2f}s" for k, v in result.timings.items())
    click.echo(f"{output}: {rig.skeleton.num_joints} joints, {len(rig.mesh.faces)} faces, "
               f"{rig.morphology} ({rig.morphology_confidence:.2f}); {steps}")
