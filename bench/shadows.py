"""Silhouettes under sharp steps in the paper's light: a hard-edged shadow across a phone photo,
and a photographed drawing pasted on a lighter page.

    .venv/bin/python bench/shadows.py [--out bench/out/shadows.md]

For every photo of `tests/pipeline/shape/photos.py`'s set: the silhouette IoU against the warped
truth, as photographed and with a sharp-edged shadow 30 % deep across the sheet
(`photos.with_hard_shadow`). For the annotated drawings: IoU against their hand masks when the
photo is pasted on a page of grey 235 (lighter than its paper) with a margin of 15 % and 35 % of
its long side. Run it on two checkouts to compare (it imports the code of the checkout it is in).
"""

from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "bench")]

from common import OUT, machine, print_table  # noqa: E402

MARGINS = (0.15, 0.35)


def photo_iou(displayed: np.ndarray, truth: np.ndarray) -> float:
    from pipeline.shape.photo import prepare_photo  # noqa: PLC0415
    from pipeline.shape.silhouette import find_silhouette, mask_iou  # noqa: PLC0415

    work, frame = prepare_photo(displayed[..., :3], 1024)
    found = find_silhouette(np.dstack([work[..., :3], np.full(work.shape[:2], 255, np.uint8)]))
    return mask_iou(frame.mask_to_displayed(found.mask), truth)


def pasted_iou(name: str, margin: float) -> float:
    """IoU of an annotated drawing pasted on a lighter page, at the working size."""
    from pipeline.shape.image_io import load_image, load_mask, resize_long_side  # noqa: PLC0415
    from pipeline.shape.silhouette import mask_iou, silhouette_from_rgba  # noqa: PLC0415
    from tests.pipeline.shape import photos  # noqa: PLC0415

    image = load_image(photos.SHARED_DRAWINGS / name / "texture.png")
    h, w = image.shape[:2]
    m = int(margin * max(h, w))
    page = np.full((h + 2 * m, w + 2 * m, 4), 255, np.uint8)
    page[..., :3] = 235
    page[m:m + h, m:m + w] = image
    work, s = resize_long_side(page, 1024)
    M, th, tw = (int(round(v * s)) for v in (m, h, w))
    truth = np.zeros(work.shape[:2], bool)
    inside = truth[M:M + th, M:M + tw]                 # rounded sizes may overrun by a pixel
    inside[:] = load_mask(photos.SHARED_DRAWINGS / name / "mask.png", (th, tw))[:inside.shape[0], :inside.shape[1]]
    return mask_iou(silhouette_from_rgba(work), truth)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=OUT / "shadows.md")
    args = parser.parse_args()
    from tests.pipeline.shape import photos  # noqa: PLC0415

    rows, plain_all, shaded_all = [], [], []
    for photo in photos.photo_set((900, 1200)):
        plain = photo_iou(photo.displayed, photo.mask)
        shaded = photo_iou(photos.with_hard_shadow(photo, photos._seed(photo.name)).displayed, photo.mask)
        plain_all.append(plain)
        shaded_all.append(shaded)
        rows.append([photo.name, round(plain, 3), round(shaded, 3), f"{shaded - plain:+.3f}"])
        print(rows[-1], flush=True)
    rows.append(["median", round(statistics.median(plain_all), 3), round(statistics.median(shaded_all), 3),
                 f"{statistics.median(shaded_all) - statistics.median(plain_all):+.3f}"])
    text = print_table(["photo", "IoU", "IoU, sharp shadow", "Δ"], rows,
                       title=f"Phone photos with a sharp-edged shadow · {machine()}")
    if photos.SHARED_DRAWINGS.is_dir():
        pasted = [[name, *[round(pasted_iou(name, m), 3) for m in (0.0, *MARGINS)]] for name in photos.ANNOTATED]
        text += "\n\n" + print_table(["drawing", "as scanned", *[f"on a lighter page, {int(100 * m)} % margin"
                                                                 for m in MARGINS]], pasted,
                                     title="Annotated drawings pasted on a lighter page (IoU vs hand mask)")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text + "\n")


if __name__ == "__main__":
    main()
