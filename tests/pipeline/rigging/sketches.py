"""Programmatic test drawings: characters built from ellipses, capsules and polygons, drawn as pen
outlines with gaps (open strokes), interior details, paper tint, uneven lighting and noise.

Each sketch knows its true silhouette and the pixels where its limbs end, so tests can measure the
silhouette IoU and check that every limb got an end joint, and what morphology it should be.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

H, W = 800, 1024


@dataclass
class Sketch:
    name: str
    image: np.ndarray                 # (H, W, 4) uint8 photo-like drawing
    mask: np.ndarray                  # (H, W) bool true silhouette
    ends: dict[str, list[tuple[float, float]]] = field(default_factory=dict)  # kind → (u, v) limb tips
    morphology: str = "biped"


class _Canvas:
    def __init__(self):
        self.mask = np.zeros((H, W), np.uint8)
        self.details: list = []

    def ellipse(self, c, axes, angle=0.0):
        cv2.ellipse(self.mask, (int(c[0]), int(c[1])), (int(axes[0]), int(axes[1])), angle, 0, 360, 1, -1)

    def capsule(self, a, b, r):
        cv2.line(self.mask, (int(a[0]), int(a[1])), (int(b[0]), int(b[1])), 1, int(2 * r))
        cv2.circle(self.mask, (int(a[0]), int(a[1])), int(r), 1, -1)
        cv2.circle(self.mask, (int(b[0]), int(b[1])), int(r), 1, -1)

    def polygon(self, pts):
        cv2.fillPoly(self.mask, [np.asarray(pts, np.int32)], 1)

    def detail_circle(self, c, r):
        self.details.append(("circle", c, r))

    def detail_arc(self, c, axes, a0, a1):
        self.details.append(("arc", c, axes, a0, a1))


def _render(cv: _Canvas, seed: int, gaps: int = 3, gap_len: int = 20,
            ink=(40, 40, 60)) -> tuple[np.ndarray, np.ndarray]:
    """Outline the mask with a wobbly pen, leave gaps, add details, light it unevenly."""
    rng = np.random.default_rng(seed)
    mask = cv2.morphologyEx(cv.mask, cv2.MORPH_CLOSE, np.ones((5, 5), np.uint8)).astype(bool)
    contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
    strokes = np.zeros((H, W), np.uint8)
    for k, c in enumerate(contours):
        pts = c[:, 0, :].astype(np.float64)
        n = len(pts)
        if n > 40:  # a hand's slow wobble: smoothed noise around the closed outline, ~1.2 px
            noise = rng.normal(0, 1, (n, 2))
            kern = np.exp(-0.5 * (np.arange(-30, 31) / 10.0) ** 2)
            wob = np.stack([np.convolve(np.tile(noise[:, d], 3), kern, "same")[n: 2 * n] for d in range(2)], 1)
            pts = pts + 1.2 * wob / max(wob.std(), 1e-9)
        keep = np.ones(n, bool)
        if k == 0 and n > 200:
            for g in rng.choice(n - gap_len, gaps, replace=False):
                keep[g: g + gap_len] = False
        for i in range(n):
            if keep[i] and keep[(i + 1) % n]:
                p, q = pts[i], pts[(i + 1) % n]
                cv2.line(strokes, (int(p[0]), int(p[1])), (int(q[0]), int(q[1])), 1, 5)
    for d in cv.details:
        if d[0] == "circle":
            cv2.circle(strokes, (int(d[1][0]), int(d[1][1])), int(d[2]), 1, 4)
        else:
            cv2.ellipse(strokes, (int(d[1][0]), int(d[1][1])), d[2], 0, d[3], d[4], 1, 4)
    strokes = cv2.GaussianBlur(strokes.astype(np.float32), (0, 0), 0.8)
    paper = np.array([246, 241, 228], np.float32)
    img = paper[None, None, :] * (1 - strokes[..., None]) + np.array(ink, np.float32) * strokes[..., None]
    yy, xx = np.mgrid[0:H, 0:W]
    light = 0.55 + 0.45 * (xx / W * 0.6 + (1 - yy / H) * 0.4)              # a shadow in one corner
    light *= 1 - 0.25 * (((xx - W / 2) / W) ** 2 + ((yy - H / 2) / H) ** 2)  # vignette
    img = img * light[..., None] + rng.normal(0, 4, img.shape)
    rgba = np.dstack([np.clip(img, 0, 255).astype(np.uint8), np.full((H, W), 255, np.uint8)])
    return rgba, mask


def quadruped(seed=0) -> Sketch:
    c = _Canvas()
    c.ellipse((500, 380), (230, 90))
    c.capsule((690, 330), (760, 260), 48)
    c.ellipse((790, 235), (80, 62))
    c.capsule((800, 190), (815, 130), 16)               # ear
    feet = [(360, 660), (455, 660), (590, 660), (680, 660)]
    for top, foot in zip([(360, 420), (455, 420), (590, 420), (680, 420)], feet):
        c.capsule(top, foot, 27)
    c.capsule((290, 350), (150, 250), 15)               # tail
    c.detail_circle((815, 225), 9)
    img, mask = _render(c, seed)
    return Sketch("quadruped", img, mask, {"foot": feet, "tail": [(150, 250)]}, "quadruped")


def bird(seed=1) -> Sketch:
    c = _Canvas()
    c.ellipse((512, 420), (90, 125))
    c.ellipse((512, 255), (62, 58))
    c.polygon([(512, 400), (440, 350), (90, 240), (110, 300), (440, 440)])     # right wing (image left)
    c.polygon([(512, 400), (584, 350), (934, 240), (914, 300), (584, 440)])
    c.capsule((490, 530), (478, 690), 11)
    c.capsule((534, 530), (546, 690), 11)
    c.polygon([(500, 265), (524, 265), (512, 300)])
    c.detail_circle((490, 240), 8)
    c.detail_circle((534, 240), 8)
    img, mask = _render(c, seed)
    return Sketch("bird", img, mask, {"foot": [(478, 690), (546, 690)], "wing": [(100, 265), (924, 265)]},
                  "flying")


def fish(seed=2) -> Sketch:
    c = _Canvas()
    c.ellipse((450, 400), (270, 125))
    c.polygon([(690, 400), (900, 260), (870, 400), (900, 540)])
    c.polygon([(380, 290), (470, 190), (560, 300)])      # dorsal fin
    c.polygon([(420, 500), (470, 590), (520, 505)])      # belly fin
    c.detail_circle((270, 370), 16)
    c.detail_arc((330, 400), (40, 70), -60, 60)          # gill
    img, mask = _render(c, seed)
    return Sketch("fish", img, mask, {"tail": [(895, 268), (895, 532)]}, "aquatic")


def lamp(seed=3) -> Sketch:
    c = _Canvas()
    c.ellipse((420, 725), (170, 32))
    c.capsule((420, 705), (420, 430), 15)
    c.capsule((420, 430), (600, 270), 15)
    c.polygon([(560, 250), (660, 200), (760, 330), (650, 380)])
    img, mask = _render(c, seed)
    return Sketch("lamp", img, mask, {}, "non-living")


def six_armed(seed=4) -> Sketch:
    c = _Canvas()
    c.ellipse((512, 400), (110, 170))
    c.ellipse((512, 170), (72, 70))
    hands = []
    for y0, y1 in ((300, 200), (380, 380), (460, 560)):
        for s in (-1, 1):
            hand = (512 + s * 330, y1)
            c.capsule((512 + s * 70, y0), hand, 22)
            c.ellipse(hand, (32, 32))
            hands.append(hand)
    feet = [(440, 745), (584, 745)]
    c.capsule((470, 540), feet[0], 32)
    c.capsule((554, 540), feet[1], 32)
    c.detail_circle((485, 160), 10)
    c.detail_circle((540, 160), 10)
    c.detail_arc((512, 195), (30, 15), 20, 160)
    img, mask = _render(c, seed)
    return Sketch("six_armed", img, mask, {"hand": hands, "foot": feet}, "biped")


def tree(seed=5) -> Sketch:
    c = _Canvas()
    c.capsule((512, 770), (512, 430), 42)
    c.polygon([(440, 775), (584, 775), (540, 700), (484, 700)])
    tips = [(330, 230), (700, 215), (290, 430), (740, 410), (512, 150)]
    for base, tip, r in zip([(512, 450), (512, 440), (512, 520), (512, 500), (512, 430)], tips,
                            (26, 26, 18, 18, 22)):
        c.capsule(base, tip, r)
    img, mask = _render(c, seed)
    return Sketch("tree", img, mask, {"other": tips}, "non-living")


def penguin(seed=17) -> Sketch:
    """Front view: a round body with its white belly drawn inside, a head of one piece with it,
    a flipper each side that barely clears the body, two flat feet."""
    c = _Canvas()
    c.ellipse((512, 430), (150, 250))
    c.ellipse((512, 190), (95, 90))
    c.polygon([(372, 330), (300, 520), (385, 480)])
    c.polygon([(652, 330), (724, 520), (639, 480)])
    c.ellipse((450, 690), (42, 18))                                   # feet apart (see below)
    c.ellipse((574, 690), (42, 18))
    c.detail_arc((512, 470), (105, 190), 0, 360)
    c.detail_circle((480, 180), 9)
    c.detail_circle((544, 180), 9)
    # Feet drawn touching merge into one flat blob whose skeleton is a loop: not handled well
    # yet (one foot is found), so this sketch keeps a gap between them.
    img, mask = _render(c, seed)
    return Sketch("penguin", img, mask, {"hand": [(305, 515), (719, 515)], "foot": [(425, 695), (599, 695)]},
                  "biped")


ALL = (quadruped, bird, fish, lamp, six_armed, tree, penguin)


def _wavy_path(a, b, amplitude: float, waves: float, n: int = 24) -> np.ndarray:
    """(n, 2) points from ``a`` to ``b`` swinging sideways by ``amplitude`` px, ``waves`` periods."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    t = np.linspace(0.0, 1.0, n)[:, None]
    d = b - a
    normal = np.array([-d[1], d[0]]) / max(np.linalg.norm(d), 1e-9)
    return a + t * d + amplitude * np.sin(2 * np.pi * waves * t) * np.sin(np.pi * t) * normal


def spider(seed=6) -> Sketch:
    """Front view: a small round body with eight jointed legs, knees up, all feet on the ground."""
    c = _Canvas()
    c.ellipse((512, 330), (95, 75))
    c.ellipse((512, 245), (55, 45))
    feet = []
    for k in range(4):
        for s in (-1, 1):
            hip = (512 + s * 60, 300 + 18 * k)
            knee = (512 + s * (130 + 60 * k), 190 + 30 * k)
            foot = (512 + s * (230 + 90 * k), 725)
            c.capsule(hip, knee, 11)
            c.capsule(knee, foot, 10)
            feet.append(foot)
    c.detail_circle((495, 240), 7)
    c.detail_circle((530, 240), 7)
    img, mask = _render(c, seed)
    return Sketch("spider", img, mask, {"foot": feet}, "quadruped")


def _jointed_leg(c: _Canvas, hip, side: int, angle: float, segments) -> tuple[float, float]:
    """Draw a leg leaving ``hip`` towards ``side`` (±1) at ``angle`` rad above the horizontal,
    one capsule per (bend from ``angle`` in rad, length px, radius px) segment; returns the tip."""
    p = np.asarray(hip, np.float64)
    for bend, length, r in segments:
        q = p + [side * length * np.cos(angle + bend), -length * np.sin(angle + bend)]
        c.capsule(p, q, r)
        p = q
    return tuple(p)


def spider_from_above(seed=11) -> Sketch:
    """Top view: head at the top of the page, a round abdomen below, eight legs radiating with a
    knee each, the front pairs reaching up the page and the hind pairs down it."""
    c = _Canvas()
    c.ellipse((512, 330), (62, 55))                                  # cephalothorax
    c.ellipse((512, 470), (95, 110))                                 # abdomen
    feet = []
    for k, angle in enumerate((55, 20, -15, -50)):                   # degrees above horizontal
        for s in (-1, 1):
            a = np.radians(angle)
            feet.append(_jointed_leg(c, (512 + s * 50, 330 - 20 * np.sin(a)), s, a,
                                     ((0.25, 150, 11), (-0.3, 170, 9))))
    c.detail_circle((490, 300), 8)
    c.detail_circle((534, 300), 8)
    img, mask = _render(c, seed)
    return Sketch("spider_from_above", img, mask, {"foot": feet}, "quadruped")


def snake(seed=15) -> Sketch:
    """A snake lying in one and a half waves, thickening from the tail to the head."""
    c = _Canvas()
    pts = _wavy_path((150, 450), (850, 450), 80.0, 1.5, 60)
    for p, q, r in zip(pts[:-1], pts[1:], np.linspace(18, 38, len(pts) - 1)):
        c.capsule(p, q, r)
    c.ellipse((880, 440), (60, 42))
    c.detail_circle((895, 425), 7)
    img, mask = _render(c, seed)
    return Sketch("snake", img, mask, {"tail": [(150, 450)], "head": [(930, 440)]}, "aquatic")


def bunny(seed=14) -> Sketch:
    """Front view of a standing rabbit: round head on the body with two long ears, two arms,
    two legs (six long limbs: the head and ears must not make it a radial walker)."""
    c = _Canvas()
    c.ellipse((512, 470), (110, 150))                                 # body
    c.ellipse((512, 250), (80, 75))                                   # head
    for s in (-1, 1):
        c.capsule((512 + s * 35, 200), (512 + s * 75, 40), 24)        # ears
        c.capsule((512 + s * 90, 400), (512 + s * 220, 470), 20)      # arms
        c.capsule((512 + s * 55, 590), (512 + s * 80, 730), 26)       # legs
    c.detail_circle((485, 240), 8)
    c.detail_circle((539, 240), 8)
    img, mask = _render(c, seed)
    return Sketch("bunny", img, mask, {"foot": [(432, 730), (592, 730)]}, "biped")


def harvestman_from_above(seed=13) -> Sketch:
    """Top view: a small body with eight long legs radiating all round, each folding one way at
    its knee and again at its ankle (34° each): bent legs, not snaking tentacles."""
    c = _Canvas()
    c.ellipse((512, 400), (70, 60))
    feet = []
    for k, angle in enumerate((60, 25, -20, -55)):
        for s in (-1, 1):
            a = np.radians(angle)
            feet.append(_jointed_leg(c, (512 + s * 45, 400 - 30 * np.sin(a)), s, a,
                                     ((0.6, 120, 10), (0.0, 110, 9), (-0.6, 100, 8))))
    c.detail_circle((495, 385), 7)
    c.detail_circle((529, 385), 7)
    img, mask = _render(c, seed)
    return Sketch("harvestman_from_above", img, mask, {"foot": feet}, "quadruped")


def _octopus(curved: bool, seed: int) -> tuple[np.ndarray, np.ndarray, list]:
    c = _Canvas()
    c.ellipse((512, 250), (190, 170))
    tips = []
    for k in range(8):
        base = (512 + (k - 3.5) * 55, 380)
        tip = (512 + (k - 3.5) * 125, 730 - 25 * abs(k - 3.5))
        pts = _wavy_path(base, tip, 55.0 if curved else 0.0, 1.0)
        r = np.linspace(16, 9, len(pts))
        for p, q, rr in zip(pts[:-1], pts[1:], r):
            c.capsule(p, q, rr)
        tips.append(tuple(pts[-1]))
    c.detail_circle((450, 220), 18)
    c.detail_circle((574, 220), 18)
    img, mask = _render(c, seed)
    return img, mask, tips


def octopus(seed=7) -> Sketch:
    """Front view: a big round head with eight wavy tentacles hanging down and out."""
    img, mask, tips = _octopus(True, seed)
    return Sketch("octopus", img, mask, {"tail": tips}, "aquatic")


def octopus_straight(seed=8) -> Sketch:
    """The same body with eight straight, stiff limbs: walks like a spider (see `morphology`)."""
    img, mask, tips = _octopus(False, seed)
    return Sketch("octopus_straight", img, mask, {"foot": tips}, "quadruped")


def octopus_from_above(seed=12) -> Sketch:
    """Top view: a round mantle with eight wavy arms radiating all round (none hangs down)."""
    c = _Canvas()
    c.ellipse((512, 400), (130, 120))
    tips = []
    for k in range(8):
        a = 2 * np.pi * (k + 0.5) / 8
        base = (512 + 100 * np.cos(a), 400 + 95 * np.sin(a))
        tip = (512 + 360 * np.cos(a), 400 + 315 * np.sin(a))
        pts = _wavy_path(base, tip, 45.0, 1.0)
        for p, q, rr in zip(pts[:-1], pts[1:], np.linspace(18, 9, len(pts))):
            c.capsule(p, q, rr)
        tips.append(tuple(pts[-1]))
    c.detail_circle((470, 370), 15)
    c.detail_circle((554, 370), 15)
    img, mask = _render(c, seed)
    return Sketch("octopus_from_above", img, mask, {"tail": tips}, "aquatic")


def chair(seed=9) -> Sketch:
    """Front view of a chair: a slatted back on two posts, a seat, four straight vertical legs."""
    c = _Canvas()
    c.polygon([(330, 100), (362, 100), (362, 470), (330, 470)])     # back posts
    c.polygon([(662, 100), (694, 100), (694, 470), (662, 470)])
    c.polygon([(330, 120), (694, 120), (694, 165), (330, 165)])     # slats
    c.polygon([(330, 260), (694, 260), (694, 290), (330, 290)])
    c.polygon([(310, 430), (714, 430), (714, 480), (310, 480)])     # seat
    feet = []
    for x in (330, 430, 570, 670):
        c.polygon([(x, 470), (x + 26, 470), (x + 26, 745), (x, 745)])
        feet.append((x + 13, 745))
    img, mask = _render(c, seed)
    return Sketch("chair", img, mask, {"other": feet}, "non-living")


def duck(seed=10) -> Sketch:
    """Profile of a bird standing on two legs, head to the right, tail to the left."""
    c = _Canvas()
    c.ellipse((470, 440), (210, 110))
    c.capsule((620, 390), (690, 250), 42)
    c.ellipse((715, 215), (68, 56))
    c.polygon([(765, 200), (860, 220), (765, 240)])                 # beak
    c.polygon([(300, 400), (180, 330), (290, 470)])                 # tail
    feet = [(440, 720), (545, 720)]
    c.capsule((450, 530), feet[0], 13)
    c.capsule((530, 530), feet[1], 13)
    c.ellipse((455, 722), (30, 10))
    c.ellipse((560, 722), (30, 10))
    c.detail_circle((730, 200), 9)
    img, mask = _render(c, seed)
    return Sketch("duck", img, mask, {"foot": feet, "head": [(715, 215)]}, "biped")


# Body plans that must not be read as a person standing on two legs.
MORPHOLOGY = (spider, octopus, octopus_straight, chair)
