"""Phone photos: reading any image upright, the sheet on the table, faint pencil, the main figure,
crops and the gap between legs — on generated photos with warped ground truth (`photos.py`)."""

from __future__ import annotations

import io
from functools import lru_cache

import cv2
import numpy as np
import pytest
from PIL import Image

from pipeline.config import AnimateOptions
from pipeline.errors import InputError
from pipeline.shape.image_io import displayed_size, load_image, load_mask
from pipeline.shape.photo import PhotoFrame, check_crop, find_sheet_quad, prepare_photo
from pipeline.shape.silhouette import find_silhouette, mask_iou, open_slits
from tests.pipeline.rigging import sketches
from tests.pipeline.shape import photos


def _asymmetric(h: int = 60, w: int = 90) -> np.ndarray:
    """(h, w, 3) uint8 with distinct quadrants, so any turn or mirror shows."""
    img = np.zeros((h, w, 3), np.uint8)
    img[: h // 2, : w // 2] = (250, 30, 30)
    img[: h // 2, w // 2:] = (30, 250, 30)
    img[h // 2:, : w // 2] = (30, 30, 250)
    img[h // 2:, w // 2:] = (240, 240, 240)
    return img


# The stored pixels of each EXIF orientation, as a function of the displayed picture.
_STORED = {1: lambda a: a, 2: lambda a: a[:, ::-1], 3: lambda a: a[::-1, ::-1], 4: lambda a: a[::-1],
           5: lambda a: np.transpose(a, (1, 0, 2)), 6: lambda a: np.rot90(a, 1),
           7: lambda a: np.transpose(a, (1, 0, 2))[::-1, ::-1], 8: lambda a: np.rot90(a, -1)}


@pytest.mark.parametrize("orientation", range(1, 9))
def test_every_exif_orientation_is_read_upright(tmp_path, orientation):
    shown = _asymmetric()
    stored = np.ascontiguousarray(_STORED[orientation](shown))
    exif = Image.Exif()
    exif[0x0112] = orientation
    path = tmp_path / "photo.jpg"
    Image.fromarray(stored).save(path, quality=95, exif=exif.tobytes())
    assert displayed_size(Image.open(path)) == (90, 60)
    got = load_image(path)
    assert got.shape == (60, 90, 4)
    assert np.abs(got[..., :3].astype(int) - shown).mean() < 6
    # A mask stored the same way lands on the same displayed pixels.
    mask_path = tmp_path / "mask.png"
    Image.fromarray(stored[..., 0]).save(mask_path, exif=exif.tobytes())
    np.testing.assert_array_equal(load_mask(mask_path, (60, 90)), shown[..., 0] >= 128)


@pytest.mark.parametrize("orientation", [1, 6])
def test_heic_is_read_upright(tmp_path, orientation):
    shown = _asymmetric(64, 96)
    exif = Image.Exif()
    exif[0x0112] = orientation
    path = tmp_path / "photo.heic"
    Image.fromarray(np.ascontiguousarray(_STORED[orientation](shown))).save(
        path, format="HEIF", quality=95, exif=exif.tobytes())
    assert path.read_bytes()[4:12] == b"ftypheic"
    got = load_image(path)
    assert got.shape == (64, 96, 4)
    assert np.abs(got[..., :3].astype(int) - shown).mean() < 8


def test_modes_become_8_bit_rgba(tmp_path):
    # 16-bit grey: scaled by its bit depth (a pale scan stays pale, not stretched to black/white).
    grey16 = np.full((20, 30), 50000, np.uint16)
    grey16[5:15, 5:15] = 20000
    Image.fromarray(grey16).save(tmp_path / "g16.png")
    g = load_image(tmp_path / "g16.png")
    assert g[0, 0, 0] == pytest.approx(50000 / 257, abs=1.5) and g[10, 10, 0] == pytest.approx(20000 / 257, abs=1.5)
    assert (g[..., 3] == 255).all()
    # Palette with a transparent entry → alpha 0 there.
    pal = Image.new("P", (20, 20), 0)
    pal.putpalette([255, 255, 255, 10, 10, 10] + [0] * 762)
    pal.paste(1, (5, 5, 15, 15))
    pal.info["transparency"] = 0
    pal.save(tmp_path / "p.png", transparency=0)
    p = load_image(tmp_path / "p.png")
    assert p[0, 0, 3] == 0 and p[10, 10, 3] == 255 and p[10, 10, 0] == 10
    # CMYK JPEG: pure cyan paper.
    Image.new("CMYK", (20, 20), (255, 0, 0, 0)).save(tmp_path / "c.jpg", quality=95)
    c = load_image(tmp_path / "c.jpg")
    assert c[10, 10, 0] < 30 and c[10, 10, 1] > 220 and c[10, 10, 2] > 220
    # Greyscale + alpha, and WebP with alpha.
    la = np.dstack([np.full((20, 20), 90, np.uint8), np.where(np.arange(20)[None] < 10, 0, 255).repeat(20, 0)])
    Image.fromarray(la.astype(np.uint8), "LA").save(tmp_path / "la.png")
    Image.fromarray(np.dstack([_asymmetric(20, 20), la[..., 1]]).astype(np.uint8), "RGBA").save(
        tmp_path / "a.webp", lossless=True)
    for name in ("la.png", "a.webp"):
        img = load_image(tmp_path / name)
        assert img.shape == (20, 20, 4) and img[5, 2, 3] == 0 and img[5, 15, 3] == 255, name


@lru_cache(maxsize=None)
def _photo(name: str) -> photos.Photo:
    by_name = {"char1": lambda: photos.annotated_drawing("char1"), "dog": lambda: photos.example_drawing("dog"),
               "cat-faint-pencil": lambda: photos.medium_drawing("cat-faint-pencil",
                                                                  photos.cat_in("faint_pencil")),
               "horse": lambda: photos.medium_drawing("horse", photos.horse("pencil"))}
    if name == "dog-and-doodle":
        dog = photos.example_drawing("dog")
        d = photos.Drawing(name, photos.doodle_layer(dog.rgb, 7), dog.mask)
    else:
        if name == "char1" and not photos.SHARED_DRAWINGS.is_dir():
            pytest.skip("the annotated drawings are not available")
        d = by_name[name]()
    # The horse's hooves are 8 px of paper apart in the drawing: photographed smaller than this,
    # blur merges its strokes there.
    size = (1200, 1600) if name == "horse" else (900, 1200)
    return photos.photograph(d, photos._seed(d.name), size, orientation=6 if name == "char1" else 1)


def _silhouette(photo: photos.Photo, crop=None) -> tuple[np.ndarray, PhotoFrame, list]:
    """(displayed mask, frame, left-out boxes in working pixels) of a photo."""
    work, frame = prepare_photo(photo.displayed, 1024, crop=crop)
    found = find_silhouette(np.dstack([work, np.full(work.shape[:2], 255, np.uint8)]))
    return frame.mask_to_displayed(found.mask), frame, found.left_out


def test_the_sheet_is_found_where_it_was_laid():
    for name in ("dog", "cat-faint-pencil"):
        p = _photo(name)
        quad = find_sheet_quad(p.displayed)
        assert quad is not None, name
        # Corners within 1 % of the frame of where the generator put them.
        assert np.abs(quad - p.sheet).max() < 0.01 * max(p.displayed.shape), (name, quad, p.sheet)


def test_no_sheet_on_scans_and_pages_that_fill_the_frame():
    for make in sketches.ALL[:4]:
        assert find_sheet_quad(make().image[..., :3]) is None, make.__name__
    d = photos.example_drawing("fish")
    assert find_sheet_quad(d.rgb) is None
    # A white page under a strong light ramp still fills the frame: no sheet, nothing rectified.
    ramp = np.linspace(120, 250, 800)[None, :, None].repeat(600, 0).repeat(3, 2).astype(np.uint8)
    assert find_sheet_quad(ramp) is None
    work, frame = prepare_photo(ramp, 400)
    assert frame.sheet is None and work.shape == (300, 400, 3)


def test_frame_round_trips_points_and_masks():
    p = _photo("dog")
    work, frame = prepare_photo(p.displayed, 1024)
    pts = np.array([[10.0, 20.0], [500.0, 300.0], [900.0, 700.0]])
    np.testing.assert_allclose(frame.working_to_displayed(frame.displayed_to_working(pts)), pts, atol=1e-6)
    back = frame.mask_to_displayed(frame.mask_to_working(p.mask))
    assert mask_iou(back, p.mask) > 0.97
    assert 0.5 < frame.scale < 2.0


@pytest.mark.parametrize("name", ["dog", "char1", "cat-faint-pencil"])
def test_photo_silhouette_matches_the_warped_truth(name):
    mask, frame, _ = _silhouette(_photo(name))
    assert frame.sheet is not None
    assert mask_iou(mask, _photo(name).mask) >= 0.88


@pytest.mark.parametrize("name", ["octopus", "giraffe", "lamp", "duck", "whale"])
def test_a_sharp_shadow_across_the_photo_leaves_the_silhouette_as_without_it(name):
    # A phone's shadow in direct light: its edge is a step in the paper, not a stroke (before
    # the paper estimate kept steps, these fell to IoU 0.12-0.76).
    plain = photos.photograph(photos.example_drawing(name), photos._seed(name), (900, 1200))
    shaded = photos.with_hard_shadow(plain, photos._seed(name))
    assert np.abs(shaded.displayed.astype(int) - plain.displayed).max() > 40       # a real shadow
    without, _, _ = _silhouette(plain)
    mask, _, _ = _silhouette(shaded)
    assert mask_iou(mask, plain.mask) >= mask_iou(without, plain.mask) - 0.03
    assert mask_iou(mask, plain.mask) >= 0.83


def test_faint_pencil_keeps_its_whole_body_with_adaptive_thresholds():
    # With the fixed 0.12 contrast floor of scans, the faint pencil cat lost most of its body.
    from pipeline.shape.silhouette import SilhouetteParams

    p = _photo("cat-faint-pencil")
    work, frame = prepare_photo(p.displayed, 1024)
    rgba = np.dstack([work, np.full(work.shape[:2], 255, np.uint8)])
    fixed = SilhouetteParams(faint_contrast=0.12)
    try:
        fixed_iou = mask_iou(frame.mask_to_displayed(find_silhouette(rgba, fixed).mask), p.mask)
    except InputError:
        fixed_iou = 0.0
    adaptive = mask_iou(frame.mask_to_displayed(find_silhouette(rgba).mask), p.mask)
    assert adaptive >= 0.88 and fixed_iou < 0.6


def test_the_character_is_chosen_and_the_doodle_reported():
    p = _photo("dog-and-doodle")
    mask, frame, left_out = _silhouette(p)
    assert mask_iou(mask, p.mask) >= 0.88
    assert len(left_out) >= 1
    # The largest mark left out is the spiral sun in the top-left of the page.
    x, y, w, h = left_out[0]
    centre = frame.working_to_displayed(np.array([[x + w / 2, y + h / 2]]))[0]
    sheet_tl = p.sheet[0]
    assert np.linalg.norm(centre - sheet_tl) < np.linalg.norm(centre - p.sheet[2])
    assert not mask[int(centre[1]), int(centre[0])]


def test_a_crop_keeps_only_what_it_holds():
    p = _photo("dog-and-doodle")
    ys, xs = np.nonzero(p.mask)
    pad = 30
    crop = (int(xs.min() - pad), int(ys.min() - pad), int(np.ptp(xs) + 2 * pad), int(np.ptp(ys) + 2 * pad))
    mask, frame, left_out = _silhouette(p, crop)
    assert frame.crop == crop and frame.sheet is None  # inside the sheet: no table, no sheet edge
    x, y, w, h = crop
    assert not mask[:y].any() and not mask[y + h:].any() and not mask[:, :x].any() and not mask[:, x + w:].any()
    assert mask_iou(mask, p.mask) >= 0.88 and left_out == []


def test_invalid_crops_are_typed_errors():
    assert check_crop((-10, -10, 50, 60), (100, 100)) == (0, 0, 40, 50)
    for crop in [(200, 0, 50, 50), (0, 0, 10, 100), (0, 0, 0, 20)]:
        with pytest.raises(InputError) as err:
            check_crop(crop, (100, 100))
        assert err.value.code == "invalid_crop"
    with pytest.raises(InputError) as err:
        AnimateOptions.parse({"crop": [0, 0, -5, 10]})
    assert err.value.code == "invalid_options"
    assert AnimateOptions.parse({"crop": [1, 2, 30, 40]}).crop == (1, 2, 30, 40)


def test_paper_between_legs_that_nearly_touch_stays_open():
    p = _photo("horse")
    mask, _, _ = _silhouette(p)
    assert mask_iou(mask, p.mask) >= 0.88
    # The paper between the front legs in the generator's drawing units: x = 655, rows 450–600
    # (the legs' outlines run at x ≈ 645 and 667 there); through the photo's warp.
    drawing = photos.medium_drawing("horse", photos.horse("pencil"))
    column = np.array([[655.0, y] for y in range(450, 600, 10)])
    assert not drawing.mask[column[:, 1].astype(int), 655].any()
    assert drawing.mask[520, 615] and drawing.mask[520, 695]          # the legs themselves
    for x, y in np.round(p.from_drawing(column)).astype(int):
        assert not mask[y, x], (x, y)
    for x, y in np.round(p.from_drawing(np.array([[615.0, 520.0], [695.0, 520.0]]))).astype(int):
        assert mask[y, x]


def test_a_slit_sealed_by_closing_is_paper_again_but_a_broken_outline_is_filled():
    ink = np.zeros((200, 300), bool)
    ink[40:44, 20:280] = True                       # a body's lower edge
    ink[44:190, 100:104] = ink[44:190, 116:120] = True   # two legs' facing strokes, 12 px apart
    sealed = np.zeros_like(ink)
    sealed[44:192, 104:116] = True                  # what closing sealed between them
    filled = ink | sealed
    out = open_slits(filled, ink, max_width=30)
    assert not out[44:190, 105:115].any() and out[ink].all()
    # A wide interior sealed by closing (a broken outline around a body) stays filled.
    ring = np.zeros((200, 300), np.uint8)
    cv2.circle(ring, (150, 100), 80, 1, 3)
    ring[95:105, 225:235] = 0                       # a break in the outline
    ink2 = ring.astype(bool)
    filled2 = ink2.copy()
    cv2.circle(filled2.view(np.uint8), (150, 100), 80, 1, -1)
    np.testing.assert_array_equal(open_slits(filled2, ink2, max_width=30), filled2)


def test_generated_photos_are_deterministic_and_exif_rotated():
    a, b = _photo("dog"), photos.photograph(photos.example_drawing("dog"), photos._seed("dog"), (900, 1200))
    np.testing.assert_array_equal(a.displayed, b.displayed)
    if photos.SHARED_DRAWINGS.is_dir():
        portrait = _photo("char1")       # displayed 1200 × 900, stored turned as 900 × 1200
        img = Image.open(io.BytesIO(portrait.jpeg_bytes()))
        assert img.size == (900, 1200) and img.getexif()[0x0112] == 6
        assert displayed_size(img) == (1200, 900) == portrait.displayed.shape[1::-1]


def test_cli_rigs_an_exif_photo_in_its_displayed_frame_with_crop_and_mask_out(tmp_path):
    import json

    from click.testing import CliRunner

    from pipeline.cli.rig import command as rig_command

    d = photos.example_drawing("dog")
    p = photos.photograph(photos.Drawing("dog-and-doodle", photos.doodle_layer(d.rgb, 7), d.mask),
                          photos._seed("dog-and-doodle"), (900, 1200), orientation=6)
    photo = p.save(tmp_path / "photo.jpg")
    out, joints, overlay, mask_out = (tmp_path / n for n in ("rig.glb", "j.json", "o.png", "m.png"))
    args = [str(photo), "-o", str(out), "--joints-json", str(joints), "--overlay", str(overlay),
            "--mask-out", str(mask_out), "--options", '{"rig": {"face_budget": 2000}}']
    result = CliRunner().invoke(rig_command, args)
    assert result.exit_code == 0, result.output
    assert "left out 1" in result.output or "left out 2" in result.output
    mask = np.asarray(Image.open(mask_out)) > 127
    assert mask.shape == p.displayed.shape[:2] == (900, 1200)        # displayed, not stored (1200 × 900)
    assert mask_iou(mask, p.mask) >= 0.88
    doc = json.loads(joints.read_text())
    assert np.abs(np.array(doc["photo"]["sheet"]) - p.sheet).max() < 20
    pixels = np.array([j["pixel"] for j in doc["joints"]])
    assert mask[np.clip(np.round(pixels[:, 1]).astype(int), 0, 899),
                np.clip(np.round(pixels[:, 0]).astype(int), 0, 1199)].mean() > 0.9
    assert Image.open(overlay).size == (1200, 900)
    # With a crop round the dog only: the crop is reported and nothing else is left out.
    ys, xs = np.nonzero(p.mask)
    crop = f"{xs.min() - 20},{ys.min() - 20},{np.ptp(xs) + 40},{np.ptp(ys) + 40}"
    result = CliRunner().invoke(rig_command, [*args, "--crop", crop])
    assert result.exit_code == 0, result.output
    doc = json.loads(joints.read_text())
    assert doc["photo"]["crop"] == [int(v) for v in crop.split(",")] and doc["photo"]["left_out"] == []
    assert mask_iou(np.asarray(Image.open(mask_out)) > 127, p.mask) >= 0.88
    bad = CliRunner().invoke(rig_command, [*args, "--crop", "5000,0,10,10"])
    assert bad.exit_code == 2 and "invalid_crop" in bad.output
    bad = CliRunner().invoke(rig_command, [*args, "--crop", "1,2,3"])
    assert bad.exit_code == 2 and "invalid_crop" in bad.output
