"""PNG written in bands of rows (`PngRows`) read back by Pillow: exact pixels, every colour type."""

from __future__ import annotations

import io

import numpy as np
import pytest
from PIL import Image

from pipeline.io.png import PngRows


@pytest.mark.parametrize("channels, mode", [(1, "L"), (3, "RGB"), (4, "RGBA")])
def test_bands_of_rows_decode_to_the_same_pixels(channels, mode):
    rng = np.random.default_rng(channels)
    image = rng.integers(0, 256, (37, 23, channels), dtype=np.uint8)
    png = PngRows(23, 37, channels)
    for band in (image[:1], image[1:20], image[20:]):
        png.write(band if channels > 1 else band[..., 0])
    decoded = Image.open(io.BytesIO(png.finish()))
    assert decoded.mode == mode and decoded.size == (23, 37)
    np.testing.assert_array_equal(np.asarray(decoded).reshape(image.shape), image)


def test_rows_not_written_are_transparent_and_bad_rows_are_refused():
    png = PngRows(4, 6, 4)
    png.write(np.full((2, 4, 4), 200, np.uint8))
    with pytest.raises(ValueError):
        png.write(np.zeros((2, 5, 4), np.uint8))              # another width
    with pytest.raises(ValueError):
        png.write(np.zeros((2, 4, 3), np.uint8))              # RGB rows in an RGBA file
    with pytest.raises(ValueError):
        png.write(np.zeros((2, 8, 2), np.uint8))              # as many bytes, another shape
    with pytest.raises(ValueError):
        png.write(np.zeros((5, 4, 4), np.uint8))              # past the last row
    with pytest.raises(ValueError):
        png.write(np.zeros((1, 4, 4), np.float32))
    decoded = np.asarray(Image.open(io.BytesIO(png.finish())))
    assert (decoded[:2] == 200).all() and (decoded[2:] == 0).all()
    with pytest.raises(ValueError):
        PngRows(0, 3)
