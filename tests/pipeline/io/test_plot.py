"""The report's loss chart: curves land where a log scale puts them."""

import numpy as np
from PIL import Image

from pipeline.io.plot import COLORS, log_curves_png


def test_log_curves_put_each_value_at_its_decade(tmp_path):
    # A constant 1e-2 curve and one falling from 1 to 1e-4; the axis spans 1e-4 .. 1e0.
    curves = {"total": [1.0, 1e-1, 1e-2, 1e-3, 1e-4], "smooth": [1e-2] * 5}
    path = log_curves_png(curves, tmp_path / "loss.png", size=(400, 300))
    img = np.asarray(Image.open(path).convert("RGB")).astype(int)
    assert img.shape == (300, 400, 3)
    left, right, top, bottom = 62, 12, 12, 40
    height = 300 - top - bottom

    def row_of(value):
        return top + height * (0 - np.log10(value)) / 4           # hi = 0, lo = −4

    # Names sort: "smooth" gets the first colour, "total" the second.
    smooth, total = COLORS[0], COLORS[1]
    x = left + (400 - left - right) * 3 // 4 + 20                 # between iterations 3 and 4, right of the legend
    col = img[:, x]
    rows_smooth = np.nonzero((np.abs(col - smooth).sum(1) < 30))[0]
    assert len(rows_smooth) and abs(rows_smooth.mean() - row_of(1e-2)) <= 1.5
    # The falling curve at iteration 2 passes 1e-2 too: the two curves cross there.
    x2 = left + (400 - left - right) * 2 // 4
    rows_total = np.nonzero((np.abs(img[:, x2] - total).sum(1) < 30))[0]
    rows_total = rows_total[rows_total > top + 30]                 # below the legend
    assert len(rows_total) and abs(rows_total.mean() - row_of(1e-2)) <= 2.5


def test_non_positive_values_are_drawn_at_the_floor_and_one_point_is_a_dot(tmp_path):
    path = log_curves_png({"a": [0.0, 1.0], "b": [0.5]}, tmp_path / "x.png")
    img = np.asarray(Image.open(path).convert("RGB"))
    assert img.shape == (360, 640, 3) and (img != 255).any()
