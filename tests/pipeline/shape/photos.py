"""Phone photos of drawings, generated deterministically, with their ground truth.

    .venv/bin/python -m tests.pipeline.shape.photos --out out/photos   # write them as files

A drawing (the bundled examples, the annotated drawings of the shared data folder, and new ones
drawn here in faint pencil, crayon and marker) is laid on a sheet of paper with a margin, the
sheet is tilted in perspective onto a textured table, a light gradient, a soft shadow, sensor
noise and blur are added, and the result is JPEG-compressed. Half of the photos are stored as
landscape pixels with EXIF orientation 6, the way a phone stores a portrait photo. The ground-truth
mask and the annotated joints go through the same warp and are given in the *displayed* frame.

Nothing is stored in the repository but this code: every photo is rebuilt from a seed.
"""

from __future__ import annotations

import argparse
import importlib.util
import io
import sys
import zlib
from dataclasses import dataclass, replace
from functools import lru_cache
from pathlib import Path

import cv2
import numpy as np
import yaml
from PIL import Image

ROOT = Path(__file__).resolve().parents[3]
EXAMPLES = ROOT / "examples"
SHARED_DRAWINGS = ROOT.parent / "shared" / "data" / "drawings"
ANNOTATED = ("char1", "char2", "char4")


@dataclass
class Photo:
    """One generated photo. ``displayed`` is what a viewer shows (H, W, 3) uint8; ``stored`` the
    pixels in the file (rotated when ``orientation`` is 6); ``mask`` the (H, W) bool character in
    the displayed frame; ``joints`` name → (x, y) displayed pixels; ``height`` the character's
    height in displayed pixels (the joint-error yardstick); ``sheet`` (4, 2) paper corners."""

    name: str
    displayed: np.ndarray
    mask: np.ndarray
    orientation: int
    sheet: np.ndarray
    joints: dict[str, tuple[float, float]] | None = None
    height: float = 0.0
    quality: int = 85
    drawing_to_displayed: np.ndarray | None = None   # (3, 3) source drawing pixels → displayed

    def from_drawing(self, pts: np.ndarray) -> np.ndarray:
        """(N, 2) pixels of the source drawing → (N, 2) displayed pixels of the photo."""
        return cv2.perspectiveTransform(np.asarray(pts, np.float64)[None], self.drawing_to_displayed)[0]

    @property
    def stored(self) -> np.ndarray:
        # EXIF 6 means "turn 90° clockwise to display", so the file holds it turned counter-clockwise.
        return np.ascontiguousarray(np.rot90(self.displayed, 1)) if self.orientation == 6 else self.displayed

    def jpeg_bytes(self) -> bytes:
        """The photo as a phone writes it: JPEG with an EXIF orientation tag."""
        img = Image.fromarray(self.stored)
        exif = Image.Exif()
        exif[0x0112] = self.orientation
        buf = io.BytesIO()
        img.save(buf, format="JPEG", quality=self.quality, exif=exif.tobytes())
        return buf.getvalue()

    def save(self, path: Path) -> Path:
        path.write_bytes(self.jpeg_bytes())
        return path


# ---------------------------------------------------------------------------------------------
# Sources: a drawing on paper with its mask (and joints)


@dataclass
class Drawing:
    name: str
    rgb: np.ndarray                                     # (h, w, 3) uint8 drawing on paper
    mask: np.ndarray                                    # (h, w) bool character
    joints: dict[str, tuple[float, float]] | None = None
    height: float = 0.0                                 # character height in drawing pixels


@lru_cache(maxsize=1)
def _gallery():
    """The examples' generator module (it knows each drawing's true silhouette)."""
    spec = importlib.util.spec_from_file_location("make_drawings", EXAMPLES / "make_drawings.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("make_drawings", module)
    spec.loader.exec_module(module)
    # Media the gallery does not draw with: colour, width, opacity, graininess.
    module.INKS.setdefault("faint_pencil", ((120, 120, 128), 2.4, 0.55, 0.55))
    module.INKS.setdefault("crayon", ((196, 52, 40), 7.0, 0.80, 0.75))
    module.INKS.setdefault("blue_marker", ((30, 80, 190), 6.0, 0.95, 0.05))
    return module


def _gallery_mask(sheet) -> np.ndarray:
    """The drawn character as the project defines it: the shape *with* its outline stroke (the
    gallery's mask is the stroke's centre line) and with the paper its strokes enclose."""
    make = _gallery()
    centre = np.asarray(sheet.mask.resize((make.W, make.H), Image.BILINEAR)) > 127
    r = make.INKS[sheet.ink][1] / 2
    k = int(np.ceil(r))
    yy, xx = np.mgrid[-k:k + 1, -k:k + 1]
    disk = ((xx ** 2 + yy ** 2) <= r * r + 0.25).astype(np.uint8)
    with_stroke = cv2.dilate(centre.astype(np.uint8), disk).astype(bool)
    return _fill_holes(with_stroke)


def _fill_holes(mask: np.ndarray) -> np.ndarray:
    h, w = mask.shape
    canvas = np.zeros((h + 2, w + 2), np.uint8)
    canvas[1:-1, 1:-1] = mask
    cv2.floodFill(canvas, None, (0, 0), 2)
    return canvas[1:-1, 1:-1] != 2


def centre_line_mask(name: str) -> np.ndarray:
    """The gallery's own mask of an example (the outline stroke's centre line, holes kept)."""
    make = _gallery()
    return np.asarray(make.DRAWINGS[name]().mask.resize((make.W, make.H), Image.BILINEAR)) > 127


def example_drawing(name: str) -> Drawing:
    """A bundled example drawing (examples/drawings) and its true silhouette."""
    make = _gallery()
    rgb = np.asarray(Image.open(EXAMPLES / "drawings" / f"{name}.png").convert("RGB"))
    return Drawing(name, rgb, _gallery_mask(make.DRAWINGS[name]()))


def annotated_drawing(name: str) -> Drawing:
    """One of the hand-annotated drawings of the shared data folder, its mask and joints."""
    d = SHARED_DRAWINGS / name
    rgb = np.asarray(Image.open(d / "texture.png").convert("RGB"))
    mask = np.asarray(Image.open(d / "mask.png").convert("L").resize(rgb.shape[1::-1], Image.NEAREST)) > 127
    cfg = yaml.safe_load((d / "char_cfg.yaml").read_text())
    joints = {j["name"]: (float(j["loc"][0]), float(j["loc"][1])) for j in cfg["skeleton"]}
    return Drawing(name, rgb, mask, joints, float(cfg["height"]))


def horse(ink: str = "marker"):
    """A horse in profile whose front legs are drawn side by side, almost touching at the hooves."""
    make = _gallery()
    s = make.Sheet(f"horse-{ink}", ink)
    s.ellipse(500, 360, 220, 90)                                   # body
    s.tube([(690, 320), (760, 210)], 48, 40)                       # neck
    s.ellipse(800, 190, 80, 42, angle=25)                          # head
    s.polygon([(760, 150), (775, 105), (790, 150)])                # ear
    # Front legs side by side, 30 px apart at the shoulder and 14 px at the hooves, where their
    # outline strokes come within a closing radius: the paper between them must stay open.
    s.tube([(615, 400), (622, 540), (630, 650)], 25, 21)
    s.tube([(695, 400), (691, 540), (686, 650)], 25, 21)
    for x in (330, 420):                                           # hind legs, clearly apart
        s.tube([(x, 400), (x - 6, 540), (x - 4, 650)], 27, 21)
    s.tube([(285, 320), (230, 380), (215, 470)], 18, 12)           # tail
    s.dot(815, 175, 8)
    s.line([(560, 300), (600, 330), (640, 310)], 0.6)
    return s


def cat_in(ink: str):
    """The gallery's cat drawn again with another medium (faint pencil, crayon, marker)."""
    make = _gallery()
    s = make.DRAWINGS["cat"]()
    s.ink = ink
    return s


def medium_drawing(name: str, sheet) -> Drawing:
    """A gallery sheet drawn again (another medium or a new character) and its truth."""
    _gallery()  # loads the generator and registers the extra inks a sheet may draw with
    rgb = np.asarray(sheet.render().convert("RGB"))
    return Drawing(name, rgb, _gallery_mask(sheet))


def doodle_layer(rgb: np.ndarray, seed: int) -> np.ndarray:
    """A second, smaller doodle (a spiral sun) and a line of 'writing' in a corner of the page."""
    rng = np.random.default_rng(seed)
    out = rgb.copy()
    h, w = rgb.shape[:2]
    cx, cy, r = int(0.12 * w), int(0.14 * h), int(0.06 * min(h, w))
    t = np.linspace(0, 5 * np.pi, 200)
    pts = np.stack([cx + r * t / t[-1] * np.cos(t), cy + r * t / t[-1] * np.sin(t)], 1).astype(np.int32)
    cv2.polylines(out, [pts], False, (50, 50, 60), 3, cv2.LINE_AA)
    for a in np.linspace(0, 2 * np.pi, 9)[:-1]:
        p0 = (int(cx + 1.3 * r * np.cos(a)), int(cy + 1.3 * r * np.sin(a)))
        p1 = (int(cx + 1.8 * r * np.cos(a)), int(cy + 1.8 * r * np.sin(a)))
        cv2.line(out, p0, p1, (50, 50, 60), 3, cv2.LINE_AA)
    x = int(0.62 * w)
    for k in range(int(rng.integers(5, 8))):                    # a word of scribbled letters
        y0 = int(0.92 * h)
        cv2.ellipse(out, (x, y0), (7, 10), 0, 30, 330, (60, 60, 70), 2, cv2.LINE_AA)
        x += int(rng.integers(18, 26))
    return out


# ---------------------------------------------------------------------------------------------
# The photo


def _paper_colour(rgb: np.ndarray) -> np.ndarray:
    border = np.concatenate([rgb[:4].reshape(-1, 3), rgb[-4:].reshape(-1, 3),
                             rgb[:, :4].reshape(-1, 3), rgb[:, -4:].reshape(-1, 3)])
    return np.median(border, axis=0)


def _on_sheet(d: Drawing, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The drawing on a bigger sheet of its paper colour: (sheet rgb, sheet mask, offset (x, y))."""
    h, w = d.rgb.shape[:2]
    mx, my = int(rng.uniform(0.08, 0.16) * w), int(rng.uniform(0.08, 0.16) * h)
    paper = _paper_colour(d.rgb)
    grain = cv2.GaussianBlur(rng.normal(0, 1.5, (h + 2 * my, w + 2 * mx)).astype(np.float32), (0, 0), 1.0)
    sheet = np.clip(paper[None, None, :] + grain[..., None], 0, 255).astype(np.uint8)
    # Feather the pasted drawing into the sheet so no seam shows.
    yy, xx = np.mgrid[0:h, 0:w]
    edge = np.minimum.reduce([xx, yy, w - 1 - xx, h - 1 - yy]).astype(np.float32)
    alpha = np.clip(edge / max(4, 0.03 * min(h, w)), 0, 1)[..., None]
    inner = sheet[my:my + h, mx:mx + w].astype(np.float32)
    sheet[my:my + h, mx:mx + w] = (alpha * d.rgb + (1 - alpha) * inner).astype(np.uint8)
    mask = np.zeros(sheet.shape[:2], bool)
    mask[my:my + h, mx:mx + w] = d.mask
    return sheet, mask, np.array([mx, my], float)


def _table(shape: tuple[int, int], rng: np.random.Generator) -> np.ndarray:
    """(H, W, 3) float textured table: wood grain, grey laminate or a dark desk."""
    H, W = shape
    kind = int(rng.integers(3))
    base = [np.array([150, 105, 70]), np.array([120, 122, 125]), np.array([70, 60, 55])][kind]
    base = base + rng.uniform(-15, 15, 3)
    y, x = np.mgrid[0:H, 0:W].astype(np.float32)
    angle = rng.uniform(0, np.pi)
    v = -np.sin(angle) * x + np.cos(angle) * y   # across the grain
    wobble = cv2.GaussianBlur(rng.normal(0, 1, (H // 16 + 1, W // 16 + 1)).astype(np.float32), (0, 0), 2)
    wobble = cv2.resize(wobble, (W, H), interpolation=cv2.INTER_LINEAR) * 40
    grain = np.sin((v + wobble) / rng.uniform(6, 14)) * (18 if kind == 0 else 4)
    speckle = cv2.GaussianBlur(rng.normal(0, 8, (H, W)).astype(np.float32), (0, 0), 1.2)
    return base[None, None, :] + (grain + speckle)[..., None]


def _sheet_quad(sheet_size: tuple[int, int], frame: tuple[int, int], rng: np.random.Generator) -> np.ndarray:
    """(4, 2) where the sheet's corners land in the photo: scaled, turned and in perspective."""
    sh, sw = sheet_size
    H, W = frame
    fill = rng.uniform(0.55, 0.75)
    k = fill * min(W / sw, H / sh)
    c = np.array([W / 2, H / 2]) + rng.uniform(-0.05, 0.05, 2) * [W, H]
    corners = (np.array([[0, 0], [sw, 0], [sw, sh], [0, sh]], float) - [sw / 2, sh / 2]) * k
    a = np.radians(rng.uniform(-12, 12))
    R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    corners = corners @ R.T
    # Perspective: the far edge (top) is shorter, plus a little jitter on every corner.
    tilt = rng.uniform(0.04, 0.12)
    corners[:2, 0] *= 1 - tilt
    corners += rng.uniform(-0.02, 0.02, (4, 2)) * [sw * k, sh * k]
    return corners + c


def _lighting(shape: tuple[int, int], rng: np.random.Generator) -> np.ndarray:
    """(H, W) multiplicative light: a gradient across the frame and one soft shadow."""
    H, W = shape
    y, x = np.mgrid[0:H, 0:W].astype(np.float32)
    a = rng.uniform(0, 2 * np.pi)
    ramp = (np.cos(a) * (x / W - 0.5) + np.sin(a) * (y / H - 0.5))
    light = 1.0 - rng.uniform(0.12, 0.25) * (ramp + 0.5)
    shadow = np.zeros((H, W), np.float32)
    cx, cy = rng.uniform(0.1, 0.9) * W, rng.uniform(0.0, 0.3) * H
    cv2.ellipse(shadow, (int(cx), int(cy)), (int(0.35 * W), int(0.22 * H)), float(rng.uniform(0, 180)),
                0, 360, 1.0, -1)
    shadow = cv2.GaussianBlur(shadow, (0, 0), 0.06 * max(H, W))
    return light * (1 - rng.uniform(0.15, 0.3) * shadow)


def photograph(d: Drawing, seed: int, size: tuple[int, int] = (1200, 1600), orientation: int = 1,
               quality: int = 85) -> Photo:
    """Lay ``d`` on a sheet on a table and photograph it (``size`` = displayed (H, W))."""
    rng = np.random.default_rng(seed)
    sheet, sheet_mask, offset = _on_sheet(d, rng)
    H, W = size
    quad = _sheet_quad(sheet.shape[:2], (H, W), rng)
    sh, sw = sheet.shape[:2]
    src = np.array([[0, 0], [sw, 0], [sw, sh], [0, sh]], np.float32) - 0.5
    M = cv2.getPerspectiveTransform(src, quad.astype(np.float32))
    # Supersample the edges of the sheet and mask: warp at 2×, then average down.
    S = np.diag([2.0, 2.0, 1.0])
    S[:2, 2] = 0.5
    warped = cv2.warpPerspective(sheet, S @ M, (2 * W, 2 * H), flags=cv2.INTER_LINEAR)
    cover = cv2.warpPerspective(np.full((sh, sw), 255, np.uint8), S @ M, (2 * W, 2 * H), flags=cv2.INTER_LINEAR)
    truth = cv2.warpPerspective(sheet_mask.astype(np.uint8) * 255, S @ M, (2 * W, 2 * H), flags=cv2.INTER_LINEAR)
    warped = cv2.resize(warped, (W, H), interpolation=cv2.INTER_AREA).astype(np.float32)
    cover = cv2.resize(cover, (W, H), interpolation=cv2.INTER_AREA).astype(np.float32)[..., None] / 255
    truth = cv2.resize(truth, (W, H), interpolation=cv2.INTER_AREA) > 127
    table = _table((H, W), rng)
    # The sheet casts a thin shadow on the table along its lower-right edges.
    drop = cv2.GaussianBlur(np.roll(cover[..., 0], (6, 6), axis=(0, 1)), (0, 0), 5)[..., None]
    table = table * (1 - 0.35 * drop)
    img = cover * warped + (1 - cover) * table
    img = img * _lighting((H, W), rng)[..., None]
    img = cv2.GaussianBlur(img, (0, 0), rng.uniform(0.6, 1.1))
    img = img + rng.normal(0, rng.uniform(2.0, 4.0), img.shape)
    displayed = np.clip(img, 0, 255).round().astype(np.uint8)
    # What the JPEG decoder gives back is what a viewer sees.
    photo = Photo(d.name, displayed, truth, orientation, quad, None, 0.0, quality)
    decoded = np.asarray(Image.open(io.BytesIO(Photo(d.name, displayed, truth, 1, quad).jpeg_bytes()))
                         .convert("RGB"))
    photo.displayed = decoded
    shift = np.array([[1, 0, offset[0]], [0, 1, offset[1]], [0, 0, 1]], np.float64)
    photo.drawing_to_displayed = M.astype(np.float64) @ shift
    if d.joints is not None:
        pts = np.array(list(d.joints.values()), float) + offset
        moved = cv2.perspectiveTransform(pts[None], M.astype(np.float64))[0]
        photo.joints = {n: (float(x), float(y)) for n, (x, y) in zip(d.joints, moved)}
    # The yardstick: the drawing's own height (as for the scans' annotations), as photographed.
    h, w = d.rgb.shape[:2]
    edges = np.array([[[offset[0], offset[1]], [offset[0], offset[1] + h]],
                      [[offset[0] + w, offset[1]], [offset[0] + w, offset[1] + h]]], float)
    ends = cv2.perspectiveTransform(edges.reshape(1, -1, 2), M.astype(np.float64))[0].reshape(2, 2, 2)
    photo.height = float(np.linalg.norm(ends[:, 1] - ends[:, 0], axis=1).mean())
    return photo


def with_hard_shadow(photo: Photo, seed: int, depth: float = 0.3) -> Photo:
    """The same photo with a sharp-edged shadow (a phone held over the sheet in direct light):
    one side of a straight edge through the middle third, ``depth`` darker, 2 px of blur."""
    rng = np.random.default_rng(seed)
    H, W = photo.displayed.shape[:2]
    y, x = np.mgrid[0:H, 0:W].astype(np.float32)
    a = rng.uniform(0, np.pi)
    side = (np.cos(a) * (x - W * rng.uniform(0.35, 0.65)) + np.sin(a) * (y - H * rng.uniform(0.35, 0.65))) > 0
    shade = cv2.GaussianBlur(side.astype(np.float32), (0, 0), 2.0)[..., None]
    shaded = np.clip(photo.displayed * (1 - depth * shade), 0, 255).round().astype(np.uint8)
    return replace(photo, displayed=shaded)


def _seed(name: str) -> int:
    return zlib.crc32(name.encode())


def photo_set(size: tuple[int, int] = (1200, 1600)) -> list[Photo]:
    """The full photo set: examples, annotated drawings, media, a sheet with a second doodle.

    Every second photo is a portrait (``size`` turned) stored with EXIF orientation 6.
    """
    drawings: list[Drawing] = [example_drawing(p.stem) for p in sorted((EXAMPLES / "drawings").glob("*.png"))]
    if SHARED_DRAWINGS.is_dir():
        drawings += [annotated_drawing(n) for n in ANNOTATED]
    drawings += [medium_drawing("cat-faint-pencil", cat_in("faint_pencil")),
                 medium_drawing("cat-crayon", cat_in("crayon")),
                 medium_drawing("horse-blue-marker", horse("blue_marker")),
                 medium_drawing("horse-pencil", horse("pencil"))]
    dog = example_drawing("dog")
    drawings.append(Drawing("dog-and-doodle", doodle_layer(dog.rgb, 7), dog.mask))
    photos = []
    for k, d in enumerate(drawings):
        portrait = k % 2 == 1
        shape = (size[1], size[0]) if portrait else size
        photos.append(photograph(d, _seed(d.name), shape, orientation=6 if portrait else 1))
    return photos


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    for p in photo_set():
        path = p.save(args.out / f"{p.name}.jpg")
        Image.fromarray(p.mask.astype(np.uint8) * 255).save(args.out / f"{p.name}.mask.png")
        print(f"{path} orientation {p.orientation} {p.displayed.shape[1]}×{p.displayed.shape[0]}")


if __name__ == "__main__":
    main()
