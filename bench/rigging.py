"""Drawing → rig: accuracy on the annotated example drawings, the programmatic sketches, and speed.

    .venv/bin/python bench/rigging.py [--repeat 3]

Tables:
1. per annotated drawing (shared/data/drawings/char*): silhouette IoU against the hand-made mask,
   mean / max distance from each annotated joint to the nearest extracted joint, worst distance
   from an annotated hand or foot to the nearest extracted *end* joint (all / character height);
2. per programmatic sketch (open strokes, uneven light): IoU, expected vs found morphology,
   facing (the drawing normal: +Z front view, ∓X profile turned to face +Z), watertightness;
3. per bundled example drawing (examples/drawings, not a test set): morphology, confidence,
   facing, feet and the label counts;
4. speed: each drawing resized to 1024 px on its long side → rigged GLB (`rig_from_upload` +
   `export_glb`), per-step seconds, median of ``--repeat`` runs;
5. phone photos (`tests/pipeline/shape/photos.py`: each drawing on a sheet, tilted on a table,
   uneven light, shadow, noise, blur, JPEG; every second one stored with EXIF orientation 6),
   rigged from the JPEG file: IoU against the warped truth (with the outline stroke and the paper
   it encloses; and against the gallery's centre-line mask), joint errors in the displayed frame
   (nearest joint; hands and feet to the nearest end joint; / the drawing's photographed
   height), marks left out, seconds;
6. a 4032 × 3024 phone photo (EXIF 6) → rigged GLB, per step, next to the same drawing as a
   1024 px scan, median of ``--repeat`` runs.

    .venv/bin/python bench/rigging.py --only photos      # tables 5 and 6 only
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "bench")]

import cv2  # noqa: E402
import numpy as np  # noqa: E402
import trimesh  # noqa: E402
from PIL import Image  # noqa: E402

from common import machine, print_table  # noqa: E402
from pipeline.config import AnimateOptions  # noqa: E402
from pipeline.io.gltf_export import export_glb  # noqa: E402
from pipeline.rigging import rig_from_upload  # noqa: E402
from pipeline.rigging.drawing import rig_drawing  # noqa: E402
from pipeline.rigging.facing import drawing_normal  # noqa: E402
from pipeline.shape.image_io import load_image, load_mask  # noqa: E402
from pipeline.shape.silhouette import mask_iou  # noqa: E402
from tests.pipeline.rigging import sketches  # noqa: E402
from tests.pipeline.rigging.conftest import DRAWINGS, REAL, _end_joints, joint_errors  # noqa: E402
from tests.pipeline.shape import photos as phone  # noqa: E402


def accuracy_table() -> None:
    rows = []
    for name in REAL:
        image = load_image(DRAWINGS / name / "texture.png")
        dr = rig_drawing(image, AnimateOptions())
        truth = load_mask(DRAWINGS / name / "mask.png", dr.mask.shape)
        err = joint_errors(name, dr)
        ends = [e[1] for j, e in err.items() if "hand" in j or "foot" in j or "head" in j]
        near = [e[0] for e in err.values()]
        rows.append([name, f"{image.shape[1]}×{image.shape[0]}", mask_iou(dr.mask, truth),
                     float(np.mean(near)), float(np.max(near)), float(np.max(ends)),
                     dr.rig.skeleton.num_joints, dr.rig.morphology])
    print_table(["drawing", "size", "mask IoU", "mean joint err / H", "max joint err / H",
                 "worst hand/foot end err / H", "joints", "morphology"], rows,
                "Annotated drawings (targets: IoU ≥ 0.90, mean ≤ 0.06, ends ≤ 0.10)")


def sketch_table() -> None:
    rows = []
    for make in sketches.ALL + sketches.MORPHOLOGY + (sketches.duck,):
        sk = make()
        dr = rig_drawing(sk.image, AnimateOptions())
        truth = cv2.dilate(sk.mask.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
        tm = trimesh.Trimesh(dr.rig.mesh.vertices, dr.rig.mesh.faces, process=False)
        rows.append([sk.name, mask_iou(dr.mask, truth), sk.morphology, dr.rig.morphology,
                     dr.rig.morphology_confidence, facing(dr.rig), dr.rig.skeleton.num_joints,
                     "yes" if tm.is_watertight and tm.is_winding_consistent else "NO"])
    print_table(["sketch", "IoU", "expected", "found", "confidence", "facing", "joints", "watertight"],
                rows, "Programmatic sketches (open strokes, uneven lighting)")


def facing(rig) -> str:
    """'+Z' for a front view, '-X' / '+X' for a profile turned to face +Z."""
    n = drawing_normal(rig)
    k = int(np.argmax(np.abs(n)))
    return f"{'+' if n[k] > 0 else '-'}{'XYZ'[k]}"


def examples_table() -> None:
    rows = []
    for path in sorted((ROOT / "examples" / "drawings").glob("*.png")):
        dr = rig_drawing(load_image(path), AnimateOptions())
        labels = dr.rig.skeleton.labels
        counts = {k: sum(l == k or l.startswith(k + "_") for l in labels)
                  for k in ("foot", "hand", "wing", "fin", "tail", "head")}
        rows.append([path.stem, dr.rig.morphology, dr.rig.morphology_confidence, facing(dr.rig),
                     " ".join(f"{k}={v}" for k, v in counts.items() if v)])
    print_table(["example", "morphology", "confidence", "facing", "end labels"], rows,
                "Bundled example drawings (examples/drawings; a look, not a test set)")


def speed_table(repeat: int) -> None:
    steps = ["load", "silhouette", "skeleton", "inflation", "labels", "skinning", "glb"]
    rows = []
    inputs = [(n, load_image(DRAWINGS / n / "texture.png")[..., :3]) for n in REAL]
    inputs += [(make.__name__, make().image[..., :3]) for make in sketches.ALL[:2]]
    with tempfile.TemporaryDirectory() as tmp:
        for name, image in inputs:
            h, w = image.shape[:2]
            k = 1024 / max(h, w)
            path = Path(tmp) / f"{name}.png"
            Image.fromarray(image).resize((round(w * k), round(h * k)), Image.BICUBIC).save(path)
            runs = []
            for _ in range(repeat):
                t0 = time.perf_counter()
                res = rig_from_upload(path, AnimateOptions())
                t1 = time.perf_counter()
                export_glb(res.rig, Path(tmp) / f"{name}.glb")
                t2 = time.perf_counter()
                runs.append([res.timings.get(s, 0.0) for s in steps[:-1]] + [t2 - t1, t2 - t0])
            med = np.median(np.array(runs), axis=0)
            rows.append([name, len(res.rig.mesh.faces), res.rig.skeleton.num_joints, *med.tolist()])
    print_table(["drawing (1024 px)", "faces", "joints", *[f"{s} s" for s in steps], "total s"], rows,
                f"Speed, default face budget (median of {repeat}; machine: {machine()})")


def photo_table(sheet_path: Path | None = None) -> None:
    """Table 5; with ``sheet_path``, also a contact sheet of the photos' overlays (sheet found in
    green, silhouette outlined in red, skeleton, marks left out in orange) to look at."""
    from pipeline.rigging import skeleton_overlay  # noqa: PLC0415

    rows, ious, joint_means, ends, tiles = [], [], [], [], []
    gallery = {p.stem for p in (ROOT / "examples" / "drawings").glob("*.png")}
    with tempfile.TemporaryDirectory() as tmp:
        for photo in phone.photo_set():
            path = photo.save(Path(tmp) / f"{photo.name}.jpg")
            t0 = time.perf_counter()
            res = rig_from_upload(path, AnimateOptions())
            seconds = time.perf_counter() - t0
            iou = mask_iou(res.mask, photo.mask)
            ious.append(iou)
            centre = float("nan")
            if photo.name in gallery:
                warped = cv2.warpPerspective(phone.centre_line_mask(photo.name).astype(np.uint8),
                                             photo.drawing_to_displayed, res.mask.shape[::-1],
                                             flags=cv2.INTER_NEAREST).astype(bool)
                centre = mask_iou(res.mask, warped)
            mean_err = hand_foot = worst_hand_foot = float("nan")
            if photo.joints:
                px = res.joint_pixels
                tips = px[_end_joints(res.rig.skeleton)]
                near = [np.linalg.norm(px - g, axis=1).min() / photo.height for g in photo.joints.values()]
                hf = [np.linalg.norm(tips - np.array(g), axis=1).min() / photo.height
                      for n, g in photo.joints.items() if "hand" in n or "foot" in n]
                mean_err, hand_foot, worst_hand_foot = float(np.mean(near)), float(np.mean(hf)), float(np.max(hf))
                joint_means.append(mean_err)
                ends.append(worst_hand_foot)
            if sheet_path is not None:
                tile = Image.fromarray(skeleton_overlay(res))
                tile.thumbnail((320, 320))
                tiles.append((photo.name, f"IoU {iou:.3f}", tile))
            rows.append([photo.name, f"{photo.displayed.shape[1]}×{photo.displayed.shape[0]}",
                         photo.orientation, "yes" if res.frame.sheet is not None else "NO", iou, centre,
                         mean_err, hand_foot, worst_hand_foot, len(res.left_out), seconds])
    rows.append(["**mean** / worst IoU", "", "", "", float(np.mean(ious)), float(np.min(ious)),
                 float(np.mean(joint_means)) if joint_means else float("nan"), "",
                 float(np.max(ends)) if ends else float("nan"), "", ""])
    print_table(["photo", "displayed", "EXIF", "sheet", "IoU", "IoU centre line", "mean joint err / h",
                 "hand/foot err / h", "worst hand/foot / h", "left out", "seconds"], rows,
                "Phone photos of drawings (targets: IoU ≥ 0.90 mean, ≥ 0.80 worst; joints ≤ 0.08 h, "
                "hands/feet ≤ 0.12 h); the last row's 'IoU centre line' column is the worst IoU")
    if sheet_path is not None:
        contact_sheet(tiles, sheet_path)
        print(f"overlays of the photos: {sheet_path}\n")


def contact_sheet(tiles: list[tuple[str, str, Image.Image]], path: Path, columns: int = 6) -> None:
    """Labelled thumbnails in a grid, written as PNG."""
    from PIL import ImageDraw  # noqa: PLC0415

    cell = 320
    rows = (len(tiles) + columns - 1) // columns
    sheet = Image.new("RGB", (columns * cell, rows * (cell + 24)), "white")
    draw = ImageDraw.Draw(sheet)
    for k, (name, note, tile) in enumerate(tiles):
        x, y = (k % columns) * cell, (k // columns) * (cell + 24)
        sheet.paste(tile, (x + (cell - tile.width) // 2, y + 22))
        draw.text((x + 6, y + 4), f"{name}  {note}", fill=(20, 20, 20))
    path.parent.mkdir(parents=True, exist_ok=True)
    sheet.save(path, quality=85)  # a JPEG keeps the picture small enough to keep in the repository


def big_photo_table(repeat: int) -> None:
    """A 4032 × 3024 phone photo against the same drawing as a 1024 px scan."""
    drawing = phone.example_drawing("dog")
    # Generated at half size and scaled up (the generator's 2× supersampling at 12 MP is slow);
    # fine noise is added after scaling so the big photo has a photo's grain.
    half = phone.photograph(drawing, 11, (1512, 2016), orientation=6)
    big = cv2.resize(half.displayed, (4032, 3024), interpolation=cv2.INTER_CUBIC).astype(np.float32)
    big += np.random.default_rng(0).normal(0, 2.0, big.shape).astype(np.float32)
    photo = phone.Photo("dog 4032×3024", np.clip(big, 0, 255).astype(np.uint8), np.zeros((1, 1), bool), 6,
                        half.sheet * 2)
    steps = ["load", "photo", "silhouette", "skeleton", "inflation", "labels", "skinning"]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        scan = Path(tmp) / "scan.png"
        Image.fromarray(drawing.rgb).save(scan)
        shot = photo.save(Path(tmp) / "photo.jpg")
        for name, path in (("dog, 1024 px scan (PNG)", scan), ("dog, 4032×3024 photo (JPEG, EXIF 6)", shot)):
            runs = []
            for _ in range(repeat):
                t0 = time.perf_counter()
                res = rig_from_upload(path, AnimateOptions())
                t1 = time.perf_counter()
                export_glb(res.rig, Path(tmp) / "rig.glb")
                t2 = time.perf_counter()
                photo_path = res.timings.get("load", 0.0) + res.timings.get("photo", 0.0)
                runs.append([res.timings.get(s, 0.0) for s in steps] + [photo_path, t2 - t1, t2 - t0])
            med = np.median(np.array(runs), axis=0)
            rows.append([name, Path(path).stat().st_size // 1024, *med.tolist()])
    print_table(["input", "KB", *[f"{s} s" for s in steps], "photo path (load + photo) s", "glb s",
                 "total s"], rows,
                f"A phone photo vs a scan of the same drawing (median of {repeat}; machine: {machine()}; "
                f"load average {os.getloadavg()[0]:.1f})")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--only", choices=["photos"], default=None)
    args = ap.parse_args()
    print(f"machine: {machine()}; load average {os.getloadavg()[0]:.1f}\n")
    if args.only != "photos":
        accuracy_table()
        sketch_table()
        examples_table()
        speed_table(args.repeat)
    photo_table(ROOT / "bench" / "out" / "photo_overlays.jpg")
    big_photo_table(args.repeat)


if __name__ == "__main__":
    main()
