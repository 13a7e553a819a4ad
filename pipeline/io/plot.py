"""Small line charts drawn with Pillow: the report's loss curves.

matplotlib would draw the same chart, but importing it and laying one figure out costs 1–3 s of
a job's time on a busy two-core machine; this costs milliseconds.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from pipeline.io.png import write_png

# matplotlib's default cycle, so the chart looks as it used to.
COLORS = ((31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189), (140, 86, 75),
          (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207))


def log_curves_png(curves: dict[str, list[float]], path: Path, size: tuple[int, int] = (640, 360),
                   bold: str = "total", floor: float = 1e-12) -> Path:
    """Save a log-scale chart of named curves (each a list of values over iterations).

    Values ≤ ``floor`` are drawn at ``floor``; y ticks at every power of ten in range; the curve
    named ``bold`` is drawn thicker. Returns ``path``.
    """
    W, H = size
    left, right, top, bottom = 62, 12, 12, 40
    img = Image.new("RGB", (W, H), (255, 255, 255))
    draw = ImageDraw.Draw(img)
    font = ImageFont.load_default()
    logs = {k: np.log10(np.maximum(np.asarray(v, dtype=float), floor)) for k, v in sorted(curves.items())}
    lo = math.floor(min(float(v.min()) for v in logs.values()))
    hi = math.ceil(max(float(v.max()) for v in logs.values()))
    hi = max(hi, lo + 1)
    n = max(max(len(v) for v in logs.values()) - 1, 1)

    def xy(i: float, y: float) -> tuple[float, float]:
        return (left + (W - left - right) * i / n, top + (H - top - bottom) * (hi - y) / (hi - lo))

    step = max(1, (hi - lo) // 8)
    for e in range(lo, hi + 1, step):                                   # decades: grid and labels
        _, y = xy(0, e)
        draw.line([(left, y), (W - right, y)], fill=(225, 225, 225))
        draw.text((4, y - 6), f"1e{e}", fill=(60, 60, 60), font=font)
    for i in _ticks(n):
        x, _ = xy(i, lo)
        draw.line([(x, H - bottom), (x, H - bottom + 4)], fill=(60, 60, 60))
        draw.text((x - 6, H - bottom + 6), str(i), fill=(60, 60, 60), font=font)
    draw.rectangle([left, top, W - right, H - bottom], outline=(60, 60, 60))
    draw.text(((W - 50) / 2, H - 14), "iteration", fill=(60, 60, 60), font=font)
    for c, (name, v) in enumerate(logs.items()):
        color = COLORS[c % len(COLORS)]
        points = [xy(i, float(y)) for i, y in enumerate(v)]
        if len(points) == 1:
            points = points * 2
        draw.line(points, fill=color, width=2 if name == bold else 1)
        lx, ly = left + 8 + (c % 3) * 150, top + 6 + (c // 3) * 12           # legend in three columns
        draw.line([(lx, ly + 5), (lx + 16, ly + 5)], fill=color, width=2)
        draw.text((lx + 20, ly), name, fill=(40, 40, 40), font=font)
    return write_png(path, img)


def _ticks(n: int) -> list[int]:
    """About six round iteration numbers in [0, n]."""
    raw = n / 6
    mag = 10 ** math.floor(math.log10(max(raw, 1)))
    step = max(1, min((1, 2, 5, 10), key=lambda m: abs(m * mag - raw)) * mag)
    return list(range(0, n + 1, int(step)))
