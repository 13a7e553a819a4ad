"""Draw the example gallery: hand-drawn-looking line drawings on paper, deterministically.

    python examples/make_drawings.py [--out examples/drawings] [--only NAME ...]

Each character is modelled as a union of soft primitives (ellipses, tapered tubes along curves,
polygons); the union's boundary is traced and drawn as a few overlapping, slightly wobbly
marker/pen/pencil strokes, then interior details (eyes, mouths, feathers, scales) are added as
open strokes. The result is a closed outline on an unevenly lit, grainy paper — what a phone
photo of a child's drawing looks like — never a filled silhouette. Every random choice comes from
a generator seeded by the drawing's name, so the PNGs are byte-for-byte reproducible.
"""

from __future__ import annotations

import argparse
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw, ImageFilter
from scipy.ndimage import gaussian_filter, gaussian_filter1d, zoom
from skimage.measure import find_contours

W, H = 1024, 768          # output size (design units are output pixels)
SS = 2                    # supersampling of the mask and ink layers

INKS = {  # colour (RGB), stroke width, opacity, graininess
    "marker": ((28, 28, 34), 5.0, 0.93, 0.10),
    "pen": ((28, 44, 112), 3.2, 0.90, 0.15),
    "pencil": ((58, 58, 66), 3.0, 0.85, 0.35),
}


def catmull_rom(points: np.ndarray, samples: int = 12) -> np.ndarray:
    """(N, 2) control points → a smooth open curve through them."""
    p = np.asarray(points, dtype=np.float64)
    if len(p) < 3:
        return p
    p = np.vstack([2 * p[0] - p[1], p, 2 * p[-1] - p[-2]])
    out = []
    for i in range(1, len(p) - 2):
        t = np.linspace(0, 1, samples, endpoint=False)[:, None]
        a, b, c, d = p[i - 1], p[i], p[i + 1], p[i + 2]
        out.append(0.5 * ((2 * b) + (-a + c) * t + (2 * a - 5 * b + 4 * c - d) * t ** 2
                          + (-a + 3 * b - 3 * c + d) * t ** 3))
    out.append(p[-2][None])
    return np.vstack(out)


def resample(path: np.ndarray, spacing: float, closed: bool = False) -> np.ndarray:
    """A polyline resampled at (about) equal arc-length spacing."""
    p = np.vstack([path, path[:1]]) if closed else path
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    s = np.concatenate([[0], np.cumsum(seg)])
    n = max(int(s[-1] / spacing), 2)
    t = np.linspace(0, s[-1], n, endpoint=not closed)
    return np.stack([np.interp(t, s, p[:, 0]), np.interp(t, s, p[:, 1])], 1)


def smooth_noise(rng: np.random.Generator, n: int, scale: float, closed: bool) -> np.ndarray:
    """(n,) low-frequency noise with unit-ish amplitude, `scale` samples per wiggle."""
    x = rng.normal(size=n)
    return gaussian_filter1d(x, scale, mode="wrap" if closed else "reflect") * np.sqrt(scale) * 1.6


@dataclass
class Sheet:
    """One drawing: a silhouette mask (for the outline) plus detail strokes."""

    name: str
    ink: str = "marker"
    rng: np.random.Generator = field(init=False)
    mask: Image.Image = field(init=False)
    details: list[tuple[np.ndarray, float, bool]] = field(default_factory=list)
    fills: list[np.ndarray] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.rng = np.random.default_rng(zlib.crc32(self.name.encode()))
        self.mask = Image.new("L", (W * SS, H * SS), 0)
        self._draw = ImageDraw.Draw(self.mask)

    # -- silhouette primitives (design units: pixels of the 1024 × 768 output) -----------------
    def ellipse(self, cx, cy, rx, ry, angle=0.0, fill=255) -> "Sheet":
        t = np.linspace(0, 2 * np.pi, 120, endpoint=False)
        c, s = np.cos(np.radians(angle)), np.sin(np.radians(angle))
        x, y = rx * np.cos(t), ry * np.sin(t)
        return self.polygon(np.stack([cx + c * x - s * y, cy + s * x + c * y], 1), fill=fill)

    def polygon(self, points, fill=255, smooth=False) -> "Sheet":
        p = np.asarray(points, dtype=np.float64)
        if smooth:
            p = catmull_rom(np.vstack([p, p[:2]]))[6:-6]
        self._draw.polygon([tuple(q) for q in p * SS], fill=fill)
        return self

    def tube(self, points, r0, r1=None, fill=255) -> "Sheet":
        """A limb: discs along a smooth curve through `points`, radius tapering r0 → r1."""
        path = resample(catmull_rom(np.asarray(points, float)), 1.0)
        r = np.linspace(r0, r0 if r1 is None else r1, len(path))
        for (x, y), rad in zip(path * SS, r * SS):
            self._draw.ellipse([x - rad, y - rad, x + rad, y + rad], fill=fill)
        return self

    # -- detail strokes ------------------------------------------------------------------------
    def line(self, points, width=1.0, smooth=True, closed=False) -> "Sheet":
        p = np.asarray(points, dtype=np.float64)
        if smooth and len(p) > 2:
            p = catmull_rom(np.vstack([p, p[:1]]) if closed else p)
        self.details.append((p, width, closed))
        return self

    def arc(self, cx, cy, rx, ry, a0, a1, width=1.0) -> "Sheet":
        t = np.radians(np.linspace(a0, a1, 40))
        return self.line(np.stack([cx + rx * np.cos(t), cy + ry * np.sin(t)], 1), width, smooth=False)

    def circle(self, cx, cy, r, width=1.0) -> "Sheet":
        t = np.linspace(0, 2 * np.pi, 48, endpoint=False)
        return self.line(np.stack([cx + r * np.cos(t), cy + r * np.sin(t)], 1), width,
                         smooth=False, closed=True)

    def dot(self, cx, cy, r) -> "Sheet":
        """A filled pupil (inked solid, slightly irregular)."""
        t = np.linspace(0, 2 * np.pi, 36, endpoint=False)
        rr = r * (1 + 0.08 * smooth_noise(self.rng, len(t), 4, True))
        self.fills.append(np.stack([cx + rr * np.cos(t), cy + rr * np.sin(t)], 1))
        return self

    # -- rendering -----------------------------------------------------------------------------
    def render(self) -> Image.Image:
        colour, width, opacity, grain = INKS[self.ink]
        ink = Image.new("L", (W * SS, H * SS), 0)
        pen = ImageDraw.Draw(ink)
        for contour in self._outline_contours():
            for stroke in self._split_into_strokes(contour):
                self._stroke(pen, stroke, width, closed=False, taper=0.15)
        for path, scale, closed in self.details:
            self._stroke(pen, path, width * scale, closed=closed, taper=0.0 if closed else 0.6)
        for poly in self.fills:
            pen.polygon([tuple(q) for q in poly * SS], fill=255)
        alpha = np.asarray(ink.filter(ImageFilter.GaussianBlur(0.6 * SS)), np.float64) / 255.0
        alpha = alpha.reshape(H, SS, W, SS).mean(axis=(1, 3))
        paper, tooth = self._paper()
        alpha = np.clip(alpha * opacity * (1 - grain * tooth), 0, 1)[..., None]
        img = paper * (1 - alpha) + np.asarray(colour, np.float64) * paper / 245.0 * alpha
        return Image.fromarray(np.clip(img, 0, 255).round().astype(np.uint8))

    def _outline_contours(self) -> list[np.ndarray]:
        m = np.asarray(self.mask.filter(ImageFilter.GaussianBlur(1.5 * SS)), np.float64) / 255.0
        contours = []
        for c in find_contours(m, 0.5):
            c = c[:, ::-1] / SS                                   # (x, y) in design units
            if np.linalg.norm(np.diff(c, axis=0), axis=1).sum() < 40:
                continue                                          # specks, not shapes
            c = resample(c, 1.5, closed=True)
            contours.append(gaussian_filter1d(c, 2.0, axis=0, mode="wrap"))
        return contours

    def _split_into_strokes(self, contour: np.ndarray) -> list[np.ndarray]:
        """A closed outline as 1–4 overlapping strokes, the way it is drawn by hand."""
        n = len(contour)
        pieces = int(np.clip(n * 1.5 / 420, 1, 4))
        start = int(self.rng.integers(n))
        cuts = np.sort((start + np.linspace(0, n, pieces, endpoint=False)
                        + self.rng.uniform(-0.1, 0.1, pieces) * n / pieces).astype(int))
        strokes = []
        for k in range(pieces):
            a, b = cuts[k], cuts[(k + 1) % pieces] + (n if k == pieces - 1 else 0)
            overlap = int(self.rng.integers(10, 20))              # ~20 px past the next start
            idx = np.arange(a - 2, b + overlap) % n
            strokes.append(contour[idx])
        return strokes

    def _stroke(self, pen: ImageDraw.ImageDraw, path: np.ndarray, width: float, closed: bool,
                taper: float) -> None:
        p = resample(path, 1.2, closed=closed)
        if len(p) < 2:
            return
        if closed:
            p = np.vstack([p, p[:3]])
        n = len(p)
        tangent = np.gradient(p, axis=0)
        normal = np.stack([-tangent[:, 1], tangent[:, 0]], 1)
        normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-9)
        p = p + normal * (0.7 * smooth_noise(self.rng, n, 25, False))[:, None]
        pressure = 1 + 0.18 * smooth_noise(self.rng, n, 40, False)
        if taper:
            s = np.linspace(0, 1, n)
            ends = np.minimum(s, 1 - s) * n * 1.2 / max(width * 6, 1)
            pressure *= 1 - taper * (1 - np.clip(ends, 0, 1))
        rad = np.clip(width * pressure / 2, 0.45, None) * SS
        for (x, y), r in zip(p * SS, rad):
            pen.ellipse([x - r, y - r, x + r, y + r], fill=255)

    def _paper(self) -> tuple[np.ndarray, np.ndarray]:
        """(H, W, 3) paper colour under uneven light, and (H, W) tooth texture in [0, 1]."""
        rng = self.rng
        base = np.array([247, 242, 230], np.float64) + rng.uniform(-4, 4, 3)
        y, x = np.mgrid[0:H, 0:W] / np.array([H, W])[:, None, None]
        lx, ly = rng.uniform(0.2, 0.8, 2)
        light = 1.02 - 0.16 * ((x - lx) ** 2 + (y - ly) ** 2)            # a lamp off-centre
        angle = rng.uniform(0, 2 * np.pi)
        light -= 0.05 * np.clip(np.cos(angle) * (x - 0.5) + np.sin(angle) * (y - 0.5) + 0.2, 0, None)
        fibres = gaussian_filter(rng.normal(size=(H // 8 + 1, W // 8 + 1)), 1.5)
        light += 0.012 * zoom(fibres, 8, order=1)[:H, :W]
        grain = gaussian_filter(rng.normal(size=(H, W)), 1.2)
        tooth = np.clip(grain * 4.0 + 0.5, 0, 1)
        # A faint, slightly coarse grain: fine per-pixel noise would triple the PNG size.
        paper = base * light[..., None] + 1.6 * grain[..., None]
        return np.round(paper), tooth


# ================================================================== the characters


def kid() -> Sheet:
    s = Sheet("kid", "marker")
    s.ellipse(512, 170, 92, 98)                                   # head
    s.polygon([(430, 300), (594, 300), (640, 520), (384, 520)], smooth=True)  # dress-ish body
    s.tube([(505, 250), (512, 300)], 28)                          # neck
    s.tube([(440, 320), (370, 400), (320, 470)], 26, 20)          # arms
    s.tube([(584, 320), (660, 390), (712, 450)], 26, 20)
    s.ellipse(312, 482, 26, 24)                                   # hands
    s.ellipse(720, 462, 26, 24)
    s.tube([(462, 505), (455, 620), (452, 690)], 28, 24)          # legs
    s.tube([(562, 505), (570, 620), (574, 690)], 28, 24)
    s.ellipse(432, 705, 50, 24)                                   # shoes
    s.ellipse(596, 705, 50, 24)
    s.dot(478, 160, 9).dot(546, 160, 9)
    s.arc(512, 190, 40, 30, 20, 160)                              # smile
    s.line([(425, 120), (470, 95), (512, 112), (555, 92), (600, 122)])  # fringe
    s.line([(420, 420), (604, 420)], 0.8)                         # belt
    s.circle(512, 360, 8, 0.8)
    return s


def robot() -> Sheet:
    s = Sheet("robot", "pen")
    s.polygon([(440, 80), (584, 80), (584, 205), (440, 205)])      # head
    s.tube([(512, 80), (512, 40)], 5).ellipse(512, 34, 14, 14)     # antenna
    s.tube([(512, 200), (512, 240)], 22)                          # neck
    s.polygon([(400, 235), (624, 235), (610, 470), (414, 470)])    # body
    s.tube([(400, 260), (330, 340), (300, 430)], 24, 20)           # arms
    s.tube([(624, 260), (694, 340), (724, 430)], 24, 20)
    s.polygon([(270, 425), (330, 425), (336, 470), (264, 470)])    # claw hands
    s.polygon([(694, 425), (754, 425), (760, 470), (688, 470)])
    s.tube([(455, 460), (455, 640)], 30)                          # legs
    s.tube([(569, 460), (569, 640)], 30)
    s.polygon([(405, 640), (495, 640), (500, 700), (400, 700)])    # feet
    s.polygon([(529, 640), (619, 640), (624, 700), (524, 700)])
    s.circle(478, 135, 18).dot(478, 135, 6).circle(546, 135, 18).dot(546, 135, 6)
    s.line([(470, 180), (488, 172), (506, 180), (524, 172), (542, 180), (556, 174)], 0.8)
    s.line([(450, 300), (574, 300), (574, 400), (450, 400), (450, 300)], 0.8, smooth=False)
    s.circle(480, 350, 12, 0.8).circle(544, 350, 12, 0.8)
    return s


def dino() -> Sheet:
    s = Sheet("dino", "marker")
    s.ellipse(470, 400, 150, 110, angle=-15)                      # body
    s.tube([(560, 330), (610, 250), (640, 190)], 60, 48)          # neck
    s.ellipse(690, 170, 95, 60, angle=-8)                         # head
    s.tube([(340, 430), (230, 470), (130, 520), (70, 540)], 70, 8)  # tail
    s.tube([(430, 470), (420, 580), (440, 660)], 48, 36)          # legs
    s.tube([(540, 460), (560, 580), (580, 660)], 48, 36)
    s.ellipse(450, 680, 55, 26).ellipse(600, 680, 55, 26)         # feet
    s.tube([(600, 330), (650, 380), (680, 360)], 16, 11)          # tiny arm
    s.dot(720, 150, 9)
    s.line([(735, 200), (760, 196), (778, 185)], 0.9)             # grin
    for x, y in ((360, 335), (430, 305), (500, 290), (565, 280)):
        s.polygon([(x - 26, y + 20), (x - 4, y - 34), (x + 24, y + 16)])   # back plates
    s.arc(480, 410, 80, 50, 20, 160, 0.6)                         # belly line
    return s


def dog() -> Sheet:
    s = Sheet("dog", "marker")
    s.ellipse(470, 380, 210, 95)                                  # body
    s.ellipse(720, 270, 85, 75)                                   # head
    s.tube([(660, 330), (690, 300)], 55)                          # neck
    s.ellipse(800, 300, 55, 38)                                   # snout
    s.tube([(680, 220), (650, 300), (655, 350)], 30, 24)          # floppy ear
    for x in (300, 390, 545, 635):                                # legs, clearly apart
        s.tube([(x, 420), (x + 4, 560), (x + 8, 640)], 26, 22)
        s.ellipse(x + 20, 650, 34, 18)
    s.tube([(270, 350), (200, 290), (180, 220)], 20, 10)          # tail up
    s.dot(735, 245, 10)
    s.ellipse(850, 285, 16, 12).dot(850, 285, 8)                 # nose (outline + fill)
    s.line([(810, 325), (830, 335), (850, 325)], 0.9)             # mouth
    s.line([(580, 350), (600, 390), (585, 420)], 0.6)             # shoulder
    s.line([(380, 330), (420, 350), (460, 335)], 0.6)             # fur tuft
    return s


def cat() -> Sheet:
    s = Sheet("cat", "pencil")
    s.ellipse(500, 420, 190, 90)                                  # body
    s.ellipse(705, 300, 92, 80)                                   # head
    s.tube([(640, 360), (670, 330)], 48)
    s.polygon([(630, 270), (640, 160), (700, 235)])               # ears
    s.polygon([(712, 230), (772, 160), (780, 270)])
    s.line([(648, 240), (652, 195), (675, 228)], 0.6)             # inner ears
    s.line([(735, 225), (762, 192), (762, 240)], 0.6)
    for x in (345, 425, 560, 640):
        s.tube([(x, 460), (x, 590), (x + 6, 650)], 21, 18)
        s.ellipse(x + 14, 658, 26, 14)
    s.tube([(320, 400), (240, 340), (230, 250), (280, 200)], 18, 13)  # curly tail
    s.line([(675, 295), (695, 285)], 1.0).line([(725, 285), (745, 295)], 1.0)  # sleepy eyes
    s.line([(700, 320), (710, 330), (720, 320)], 0.9)              # mouth
    for dy in (-6, 6):
        s.line([(660, 320 + dy), (610, 316 + 2 * dy)], 0.6, smooth=False)   # whiskers
        s.line([(760, 320 + dy), (810, 316 + 2 * dy)], 0.6, smooth=False)
    for x in (440, 500, 560):
        s.line([(x, 340), (x + 10, 370)], 0.6)                    # stripes
    return s


def giraffe() -> Sheet:
    s = Sheet("giraffe", "pen")
    s.ellipse(420, 430, 170, 80, angle=-5)                        # body
    s.tube([(540, 390), (590, 270), (630, 150)], 42, 30)          # long neck
    s.ellipse(670, 118, 62, 38, angle=15)                         # head
    s.tube([(640, 90), (632, 52)], 7).ellipse(632, 48, 11, 11)     # ossicones
    s.tube([(668, 90), (672, 50)], 7).ellipse(672, 46, 11, 11)
    for x, lean in ((285, -6), (355, 4), (470, 0), (540, 8)):
        s.tube([(x, 470), (x + lean, 600), (x + lean * 2, 700)], 18, 15)
        s.ellipse(x + lean * 2 + 10, 708, 22, 12)
    s.tube([(255, 410), (215, 470), (205, 520)], 9, 6)            # tail
    s.dot(690, 108, 7)
    s.line([(712, 134), (726, 138)], 0.8)
    for cx, cy, r in ((380, 420, 22), (450, 400, 20), (330, 450, 18), (510, 440, 18),
                      (575, 300, 14), (600, 220, 12), (420, 470, 15)):
        s.circle(cx, cy, r, 0.7)                                  # spots
    return s


def eagle() -> Sheet:
    s = Sheet("eagle", "marker")
    s.ellipse(512, 400, 75, 130)                                  # body
    s.ellipse(512, 240, 58, 55)                                   # head
    for sign in (-1, 1):                                          # wings spread wide
        pts = [(512 + sign * 50, 330), (512 + sign * 180, 250), (512 + sign * 330, 200),
               (512 + sign * 440, 230), (512 + sign * 380, 300), (512 + sign * 330, 310),
               (512 + sign * 250, 380), (512 + sign * 60, 420)]
        s.polygon(pts, smooth=True)
        for x, y in [(250, 330), (330, 300), (400, 270)]:
            s.line([(512 + sign * (x - 40), y + 20), (512 + sign * x, y - 25)], 0.6)
    s.polygon([(470, 500), (554, 500), (590, 620), (512, 600), (434, 620)], smooth=True)  # tail
    s.tube([(490, 510), (485, 570)], 9).tube([(534, 510), (539, 570)], 9)   # legs tucked
    s.dot(490, 230, 8).dot(534, 230, 8)
    s.line([(498, 258), (512, 285), (526, 258)], 1.0, smooth=False)  # beak
    s.arc(512, 400, 40, 70, 30, 150, 0.6)
    return s


def duck() -> Sheet:
    s = Sheet("duck", "pen")
    s.ellipse(470, 450, 180, 110)                                 # body
    s.ellipse(640, 270, 72, 68)                                   # head
    s.tube([(600, 370), (625, 310)], 45)                          # neck
    s.polygon([(690, 265), (790, 280), (785, 305), (690, 300)], smooth=True)   # bill
    s.polygon([(300, 420), (250, 370), (330, 400)])               # tail tip
    s.tube([(450, 550), (450, 640)], 10).tube([(520, 550), (525, 640)], 10)   # legs
    s.polygon([(415, 640), (485, 640), (470, 665), (420, 665)])    # webbed feet
    s.polygon([(495, 640), (565, 640), (550, 665), (500, 665)])
    s.dot(650, 250, 9)
    s.line([(695, 290), (780, 292)], 0.6)
    s.line([(360, 430), (440, 470), (560, 460), (600, 420)], 0.8)  # wing
    s.line([(380, 450), (450, 490), (540, 485)], 0.6)
    return s


def fish() -> Sheet:
    s = Sheet("fish", "marker")
    s.ellipse(470, 384, 230, 130)                                 # body
    s.polygon([(260, 384), (120, 260), (150, 384), (120, 508)], smooth=True)   # tail fin
    s.polygon([(400, 275), (440, 195), (520, 180), (560, 262)], smooth=True)  # dorsal fin
    s.polygon([(440, 500), (480, 580), (540, 500)], smooth=True)   # belly fin
    s.circle(610, 350, 26).dot(616, 352, 11)
    s.line([(690, 400), (670, 412), (682, 424)], 1.0)              # mouth
    s.arc(520, 384, 50, 100, -60, 60, 0.8)                        # gill
    for x, y in ((420, 340), (460, 380), (420, 420), (380, 380), (500, 340), (500, 430)):
        s.arc(x, y, 20, 20, -60, 60, 0.6)                         # scales
    s.circle(740, 300, 10, 0.6).circle(765, 250, 14, 0.6)       # bubbles (separate shapes)
    s.line([(330, 330), (350, 384), (330, 440)], 0.6)
    return s


def whale() -> Sheet:
    s = Sheet("whale", "pencil")
    s.polygon([(180, 400), (260, 300), (420, 250), (600, 260), (760, 320), (820, 420),
               (760, 500), (560, 520), (360, 500), (240, 460)], smooth=True)
    s.tube([(230, 420), (160, 370), (120, 300)], 30, 12)           # tail stock
    s.polygon([(120, 300), (40, 250), (90, 320), (60, 380), (150, 330)], smooth=True)  # flukes
    s.polygon([(500, 480), (470, 580), (560, 500)], smooth=True)  # flipper
    s.dot(700, 380, 8)
    s.line([(620, 450), (700, 440), (790, 430)], 0.9)             # mouth
    for y in (470, 485, 500):
        s.line([(520, y), (740, y - 25)], 0.5)                    # throat grooves
    s.line([(600, 230), (590, 190), (575, 160)], 0.7).line([(600, 230), (615, 185), (640, 165)], 0.7)
    return s


def lamp() -> Sheet:
    s = Sheet("lamp", "pen")
    s.ellipse(480, 690, 140, 32)                                  # base
    s.tube([(480, 670), (470, 520), (430, 380)], 14)              # lower arm
    s.ellipse(430, 380, 26, 26)                                   # elbow hinge
    s.tube([(430, 380), (550, 260), (620, 220)], 14)              # upper arm
    s.polygon([(580, 170), (660, 140), (790, 300), (640, 380)], smooth=True)  # shade
    s.circle(430, 380, 10, 0.8)
    s.arc(700, 330, 70, 45, -20, 120, 0.7)                        # rim
    s.line([(720, 230), (760, 270)], 0.6)
    s.dot(540, 300, 3)                                            # a screw
    return s


def tree() -> Sheet:
    s = Sheet("tree", "marker")
    s.tube([(512, 700), (505, 520), (512, 400)], 46, 30)          # trunk
    s.tube([(505, 470), (430, 400), (390, 340)], 18, 10)          # branches
    s.tube([(515, 440), (600, 380), (640, 330)], 18, 10)
    s.polygon([(512, 700 + 10), (440, 720), (585, 720)], smooth=False)  # root flare
    for cx, cy, r in ((512, 210, 120), (390, 270, 95), (640, 270, 95), (450, 150, 80),
                      (590, 150, 80), (512, 320, 85)):
        s.ellipse(cx, cy, r, r * 0.9)                             # leafy crown
    s.arc(470, 560, 14, 22, 0, 360, 0.7)                          # knot hole
    for cx, cy in ((420, 220), (560, 200), (500, 280), (640, 280)):
        s.arc(cx, cy, 24, 16, 200, 340, 0.6)                      # leaf clusters
    return s


def chair() -> Sheet:
    s = Sheet("chair", "pencil")
    s.polygon([(400, 420), (640, 420), (660, 470), (380, 470)])    # seat
    s.tube([(412, 430), (400, 120)], 15).tube([(628, 430), (640, 120)], 15)   # back posts
    s.polygon([(395, 120), (645, 120), (640, 200), (400, 200)], smooth=False)  # top rail
    s.polygon([(400, 260), (640, 260), (640, 285), (400, 285)])    # middle rail
    for x0, x1 in ((392, 370), (648, 670), (440, 430), (600, 610)):
        s.tube([(x0, 465), (x1, 700)], 13)                       # legs
    s.line([(420, 160), (620, 160)], 0.6)                         # carving
    s.line([(410, 445), (630, 445)], 0.5)
    return s


def octopus() -> Sheet:
    s = Sheet("octopus", "marker")
    s.ellipse(512, 250, 150, 150)                                 # mantle
    s.ellipse(512, 380, 130, 60)
    for k in range(8):                                            # eight curling arms
        side = -1 if k < 4 else 1
        out = 3 - (k if k < 4 else 7 - k)                         # 3 = outermost
        x0 = 512 + side * (20 + 28 * out)
        end_x, end_y = 512 + side * (55 + 100 * out), 690 - 50 * out
        pts = [(x0, 390), ((x0 + end_x) / 2 + side * 15 * out, (390 + end_y) / 2 + 25),
               (end_x, end_y), (end_x + side * 38, end_y - 28), (end_x + side * 18, end_y - 58)]
        s.tube(pts, 26, 6)
    s.circle(460, 260, 30).dot(468, 266, 13).circle(564, 260, 30).dot(556, 266, 13)
    s.arc(512, 320, 36, 20, 20, 160)                              # smile
    for x, y in ((440, 170), (580, 160), (512, 130)):
        s.circle(x, y, 12, 0.6)                                  # spots
    return s


def spider() -> Sheet:
    s = Sheet("spider", "pen")
    s.ellipse(512, 430, 110, 95)                                  # abdomen
    s.ellipse(512, 300, 70, 60)                                   # head
    for sign in (-1, 1):
        for k, (kx, ky, fx, fy) in enumerate([(200, 210, 290, 130), (230, 280, 330, 300),
                                             (220, 380, 320, 560), (180, 460, 260, 680)]):
            s.tube([(512 + sign * 50, 330 + k * 30), (512 + sign * kx, ky),
                    (512 + sign * fx, fy)], 14, 8)
    s.dot(488, 290, 10).dot(536, 290, 10).dot(470, 265, 5).dot(554, 265, 5)
    s.arc(512, 325, 20, 10, 20, 160, 0.8)
    s.line([(470, 420), (512, 400), (554, 420)], 0.7).line([(480, 460), (512, 445), (544, 460)], 0.7)
    return s


# What each drawing shows, for grouping results (the pipeline classifies on its own).
KINDS = {
    "kid": "biped", "robot": "biped", "dino": "biped", "dog": "quadruped", "cat": "quadruped",
    "giraffe": "quadruped", "eagle": "flying", "duck": "flying", "fish": "aquatic",
    "whale": "aquatic", "lamp": "non-living", "tree": "non-living", "chair": "non-living",
    "octopus": "many-limbed", "spider": "many-limbed",
}

DRAWINGS = {f.__name__: f for f in (kid, robot, dino, dog, cat, giraffe, eagle, duck, fish, whale,
                                    lamp, tree, chair, octopus, spider)}


def render_png(sheet: Sheet) -> Image.Image:
    """The drawing as saved: a 256-colour palette (max error ≈ 4 levels) keeps it under 300 KB."""
    return sheet.render().quantize(256, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "drawings")
    parser.add_argument("--only", nargs="*", default=None)
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    for name, make in DRAWINGS.items():
        if args.only and name not in args.only:
            continue
        path = args.out / f"{name}.png"
        render_png(make()).save(path, optimize=True)
        print(f"{path}  {path.stat().st_size // 1024} KB")


if __name__ == "__main__":
    main()
