"""Silhouettes: real photos against hand-made masks, programmatic open-stroke sketches, bad inputs."""

from __future__ import annotations

import struct
import zlib

import cv2
import numpy as np
import pytest
from PIL import Image

from pipeline.errors import InputError
from pipeline.shape.image_io import load_image, load_mask, resize_long_side
from pipeline.shape.silhouette import bridge_gaps, mask_iou, silhouette_from_rgba
from tests.pipeline.rigging import sketches
from tests.pipeline.rigging.conftest import DRAWINGS, REAL


@pytest.mark.parametrize("name", REAL)
def test_real_drawing_silhouette_matches_hand_mask(name):
    if not DRAWINGS.is_dir():
        pytest.skip("example drawings are not available")
    image = load_image(DRAWINGS / name / "texture.png")
    work, _ = resize_long_side(image, 1024)
    ours = silhouette_from_rgba(work)
    truth = load_mask(DRAWINGS / name / "mask.png", work.shape[:2])
    assert mask_iou(ours, truth) >= 0.90


@pytest.mark.parametrize("make", sketches.ALL, ids=lambda f: f.__name__)
def test_open_stroke_sketch_under_uneven_light(make):
    sk = make()
    ours = silhouette_from_rgba(sk.image)
    # The true shape includes the pen stroke drawn on its outline (5 px wide).
    truth = cv2.dilate(sk.mask.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    assert mask_iou(ours, truth) >= 0.88


def test_bridging_closes_a_gap_in_an_outline():
    ink = np.zeros((200, 200), np.uint8)
    cv2.ellipse(ink, (100, 100), (60, 60), 0, 20, 360, 1, 3)  # a circle with a 20° (≈21 px) gap
    closed = bridge_gaps(ink.astype(bool), max_distance=30, width=3)
    canvas = np.pad(closed, 1).astype(np.uint8)
    cv2.floodFill(canvas, None, (0, 0), 2)
    inside = (canvas[1:-1, 1:-1] == 0).sum()
    assert inside == pytest.approx(np.pi * 58 ** 2, rel=0.08)


def test_alpha_channel_is_the_silhouette():
    rgba = np.zeros((300, 400, 4), np.uint8)
    rgba[..., :3] = 200                              # flat colour: no strokes at all
    alpha = np.zeros((300, 400), np.uint8)
    cv2.circle(alpha, (200, 150), 90, 255, -1)
    rgba[..., 3] = alpha
    got = silhouette_from_rgba(rgba)
    assert mask_iou(got, rgba[..., 3] > 127) > 0.99


def _page(value=235, noise=0.0, seed=0):
    rng = np.random.default_rng(seed)
    img = np.full((400, 500, 3), value, np.float32) + rng.normal(0, noise, (400, 500, 3))
    return np.dstack([np.clip(img, 0, 255).astype(np.uint8), np.full((400, 500), 255, np.uint8)])


@pytest.mark.parametrize("case", ["blank", "noise", "dark", "tiny"])
def test_nothing_to_find_is_no_shape_found(case):
    if case == "blank":
        img = _page()
    elif case == "noise":
        img = _page(noise=6.0)
    elif case == "dark":
        img = _page(value=8, noise=3.0)
    else:
        img = _page()
        cv2.circle(img, (250, 200), 12, (20, 20, 20, 255), 2)  # ≈0.2% of the page
    with pytest.raises(InputError) as err:
        silhouette_from_rgba(img)
    assert err.value.code == "no_shape_found"


def _png_header_only(width: int, height: int) -> bytes:
    """A tiny PNG claiming a huge canvas (a decompression bomb)."""
    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"\0" * 64)) + chunk(b"IEND", b"")


def test_huge_or_bomb_image_is_too_large(tmp_path):
    bomb = tmp_path / "bomb.png"
    bomb.write_bytes(_png_header_only(60000, 60000))
    with pytest.raises(InputError) as err:
        load_image(bomb)
    assert err.value.code == "image_too_large"
    ok = tmp_path / "ok.png"
    Image.fromarray(np.zeros((100, 120, 3), np.uint8)).save(ok)
    with pytest.raises(InputError) as err:
        load_image(ok, max_pixels=100 * 119)
    assert err.value.code == "image_too_large"
    assert load_image(ok, max_pixels=100 * 120).shape == (100, 120, 4)


def test_bytes_that_are_not_an_image(tmp_path):
    bad = tmp_path / "drawing.png"
    bad.write_bytes(b"this is not a picture at all" * 10)
    with pytest.raises(InputError) as err:
        load_image(bad)
    assert err.value.code == "unsupported_format"


def test_uploaded_mask_is_resized_and_read_white_inside(tmp_path):
    m = np.zeros((50, 80), np.uint8)
    m[10:40, 20:60] = 255
    path = tmp_path / "mask.png"
    Image.fromarray(m).save(path)
    got = load_mask(path, (100, 160))
    assert got.shape == (100, 160)
    assert got.sum() == 60 * 80


def test_a_head_drawn_apart_from_the_body_is_joined_but_specks_are_not():
    img = np.full((800, 600, 3), 240, np.uint8)
    cv2.circle(img, (300, 180), 90, (20, 20, 20), 4)                      # head
    cv2.ellipse(img, (300, 480), (120, 190), 0, 0, 360, (20, 20, 20), 4)  # body, 20 px below
    cv2.circle(img, (60, 60), 8, (20, 20, 20), 2)                         # a speck of dirt
    mask = silhouette_from_rgba(np.dstack([img, np.full((800, 600), 255, np.uint8)]))
    n, _ = cv2.connectedComponents(mask.astype(np.uint8))
    assert n - 1 == 1
    assert mask[180, 300] and mask[480, 300] and not mask[60, 60]


def test_feet_drawn_almost_touching_leave_the_paper_between_the_legs_open():
    # One outline around a body, two legs and two feet whose toes are 10 px apart: the 4 px pen
    # leaves ~6 px of paper between them, less than the closing radius (6 px at 1024).
    shape = np.zeros((768, 1024), np.uint8)
    cv2.ellipse(shape, (512, 300), (200, 120), 0, 0, 360, 1, -1)
    cv2.rectangle(shape, (440, 380), (470, 600), 1, -1)
    cv2.rectangle(shape, (554, 380), (584, 600), 1, -1)
    cv2.rectangle(shape, (400, 600), (507, 630), 1, -1)     # left foot, toes at x = 507
    cv2.rectangle(shape, (517, 600), (624, 630), 1, -1)     # right foot, heel at x = 517
    contours, _ = cv2.findContours(shape, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    page = np.full((768, 1024, 3), 235, np.uint8)
    cv2.drawContours(page, contours, -1, (40, 40, 60), 4)
    mask = silhouette_from_rgba(np.dstack([page, np.full((768, 1024), 255, np.uint8)]))
    between_legs = (slice(420, 590), slice(485, 540))
    assert mask[between_legs].mean() < 0.05
    assert mask[500, 455] and mask[500, 569] and mask[300, 512]     # both legs and the body
    truth = cv2.dilate(shape, np.ones((3, 3), np.uint8)).astype(bool)
    assert mask_iou(mask, truth) >= 0.93


def test_a_pencil_line_broken_into_dashes_still_encloses_its_shape():
    # Every break has a stroke end on each side, so closing at stroke ends seals it.
    page = np.full((600, 600, 3), 235, np.uint8)
    for a0 in range(0, 360, 12):                            # 9° dashes, 3° (≈ 10 px) breaks
        cv2.ellipse(page, (300, 300), (200, 200), 0, a0, a0 + 9, (60, 60, 60), 3)
    mask = silhouette_from_rgba(np.dstack([page, np.full((600, 600), 255, np.uint8)]))
    assert mask.sum() == pytest.approx(np.pi * 201 ** 2, rel=0.05)


def _legs_page(body_gap_deg: float = 0.0) -> np.ndarray:
    """A body (its outline broken over ``body_gap_deg`` at the top left when > 0) on two legs
    drawn as outlines, 60 px apart; the left toes and the right shoe's open end face each other
    27 px apart, so bridging joins them and seals the paper between the legs."""
    page = np.full((1024, 800, 3), 235, np.uint8)
    ink = (40, 40, 50)
    cv2.ellipse(page, (400, 330), (170, 200), 0, 180 + body_gap_deg, 540, ink, 6)
    cv2.rectangle(page, (330, 500), (370, 840), ink, 6)
    cv2.rectangle(page, (430, 500), (470, 840), ink, 6)
    cv2.line(page, (370, 840), (395, 846), ink, 6)                                   # left toes →
    cv2.polylines(page, [np.array([[470, 840], [500, 862], [414, 862]], np.int32)], False, ink, 6)  # ← right shoe
    return np.dstack([page, np.full((1024, 800), 255, np.uint8)])


@pytest.mark.parametrize("body_gap_deg", [0.0, 14.0])
def test_paper_between_outlined_legs_stays_open_when_bridging_joins_the_feet(body_gap_deg):
    mask = silhouette_from_rgba(_legs_page(body_gap_deg))
    assert mask[600:820, 380:420].mean() < 0.02                        # the paper between the legs
    assert mask[700, 350] and mask[700, 450]                            # both legs, filled
    # The body's interior is filled, also where its broken outline was bridged: beyond its
    # stroke lies the paper outside, not more of the figure.
    assert mask[330, 400] and mask[250, 300] and mask[200, 280]


def _drawing_on(paper: int, page: int, margin: int) -> tuple[np.ndarray, np.ndarray]:
    """A stick figure drawn on paper of grey ``paper`` laid on a page of grey ``page`` with
    ``margin`` px around it: (RGBA image, its true silhouette)."""
    shape = np.zeros((700, 500), np.uint8)
    cv2.circle(shape, (250, 140), 70, 1, -1)                                   # head
    cv2.ellipse(shape, (250, 360), (80, 140), 0, 0, 360, 1, -1)                # body
    for a, b in (((180, 300), (60, 200)), ((320, 300), (440, 200)), ((220, 480), (170, 660)),
                 ((280, 480), (330, 660))):
        cv2.line(shape, a, b, 1, 14)                                           # arms, legs
    contours, _ = cv2.findContours(shape, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    sheet = np.full((700, 500, 3), paper, np.uint8)
    cv2.drawContours(sheet, contours, -1, (50, 50, 60), 4)
    img = np.full((700 + 2 * margin, 500 + 2 * margin, 3), page, np.uint8)
    img[margin:margin + 700, margin:margin + 500] = sheet
    truth = np.zeros(img.shape[:2], bool)
    truth[margin:margin + 700, margin:margin + 500] = cv2.dilate(shape, np.ones((3, 3), np.uint8)) > 0
    return np.dstack([img, np.full(img.shape[:2], 255, np.uint8)]), truth


def test_a_drawing_on_darker_paper_laid_on_a_lighter_page_is_found_not_its_sheet():
    # The step from the page to the paper is no ink: the paper estimate keeps sharp steps.
    image, truth = _drawing_on(paper=175, page=235, margin=120)
    assert mask_iou(silhouette_from_rgba(image), truth) >= 0.93


def test_the_sharp_edge_of_a_shadow_across_the_page_is_not_ink():
    image, truth = _drawing_on(paper=230, page=230, margin=60)
    shaded = image.copy()
    shaded[:, :430, :3] = (shaded[:, :430, :3] * 0.72).astype(np.uint8)   # the phone's shadow, cut sharp
    assert mask_iou(silhouette_from_rgba(shaded), truth) >= 0.93


@pytest.mark.parametrize("name", REAL)
def test_real_drawing_photo_pasted_on_a_lighter_page_matches_hand_mask(name):
    if not DRAWINGS.is_dir():
        pytest.skip("example drawings are not available")
    image = load_image(DRAWINGS / name / "texture.png")
    h, w = image.shape[:2]
    m = int(0.15 * max(h, w))
    page = np.full((h + 2 * m, w + 2 * m, 4), 255, np.uint8)
    page[..., :3] = 235                                   # lighter than the photographed paper
    page[m:m + h, m:m + w] = image
    work, s = resize_long_side(page, 1024)
    ours = silhouette_from_rgba(work)
    M, th, tw = (int(round(v * s)) for v in (m, h, w))
    truth = np.zeros(work.shape[:2], bool)
    inside = truth[M:M + th, M:M + tw]                 # rounded sizes may overrun by a pixel
    inside[:] = load_mask(DRAWINGS / name / "mask.png", (th, tw))[:inside.shape[0], :inside.shape[1]]
    assert mask_iou(ours, truth) >= 0.88
