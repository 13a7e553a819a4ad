"""A phone photo of a drawing → the working image: crop, the sheet on the table, its perspective.

The working image is what the silhouette, the skeleton and the texture are computed on. When the
paper does not fill the frame, the sheet is found (bright, low-chroma paper against a darker or
more colourful table; then the largest plausible quadrilateral around it) and its perspective is
rectified; when no sheet is visible the working image is the (cropped) photo resized, exactly as
for a scan. `PhotoFrame` maps working pixels back to the upload's *displayed* pixels (after EXIF
orientation), where every coordinate the project reports or accepts lives.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from pipeline.errors import InputError
from pipeline.shape.image_io import resize_long_side

Crop = tuple[int, int, int, int]   # (x, y, width, height) in displayed pixels

_FIND_SIZE = 480            # long side of the thumbnail the sheet is looked for on
_MIN_SHEET = 0.12           # the sheet covers at least this fraction of the frame...
_MAX_SHEET = 0.92           # ...and at most this (more is a scan: the paper fills the frame)
_MIN_CONTRAST = 0.10        # paper vs table difference (brightness/chroma, 0–1) to trust a sheet
_MIN_EDGE_STEP = 0.12       # paper-likeness drop across the sheet's edge (a lighting ramp is smooth)
_MIN_QUAD_FILL = 0.90       # the paper region fills this much of its quadrilateral
_SHEET_INSET = 0.012        # rectified margin dropped (the sheet's edge and its shadow), of long side


@dataclass(frozen=True)
class PhotoFrame:
    """Working pixels ↔ displayed pixels of the upload.

    to_displayed: (3, 3) homography taking working (u, v, 1) to displayed (x, y, 1) (pixel centres
    at integers); displayed_shape: (H, W) of the upload as shown; sheet: (4, 2) corners (x, y) of
    the sheet found, clockwise from top-left, or None; crop: the crop applied, or None.
    """

    to_displayed: np.ndarray
    displayed_shape: tuple[int, int]
    working_shape: tuple[int, int]
    sheet: np.ndarray | None = None
    crop: Crop | None = None

    @property
    def is_plain_resize(self) -> bool:
        """No sheet and no crop: the working image is the whole upload, resized."""
        return self.sheet is None and self.crop is None

    @property
    def scale(self) -> float:
        """Working pixels per displayed pixel (the mean over the working image)."""
        h, w = self.working_shape
        corners = np.array([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]], float)
        d = self.working_to_displayed(corners)
        span = float(np.linalg.norm(d[1] - d[0]) + np.linalg.norm(d[2] - d[3]))
        return 2 * max(w - 1, 1) / max(span, 1e-9)

    def working_to_displayed(self, uv: np.ndarray) -> np.ndarray:
        """(N, 2) working (u, v) → (N, 2) displayed (x, y)."""
        return _apply(self.to_displayed, uv)

    def displayed_to_working(self, xy: np.ndarray) -> np.ndarray:
        """(N, 2) displayed (x, y) → (N, 2) working (u, v)."""
        return _apply(np.linalg.inv(self.to_displayed), xy)

    def mask_to_displayed(self, mask: np.ndarray) -> np.ndarray:
        """(h, w) bool working mask → (H, W) bool in the displayed frame (outside the sheet: False)."""
        H, W = self.displayed_shape
        if self.is_plain_resize:
            return _resize(mask, (W, H))
        return _warp(mask, self.to_displayed, (W, H))

    def mask_to_working(self, mask: np.ndarray) -> np.ndarray:
        """(H, W) bool displayed mask → (h, w) bool working mask."""
        h, w = self.working_shape
        if self.is_plain_resize:
            return _resize(mask, (w, h))
        return _warp(mask, np.linalg.inv(self.to_displayed), (w, h))

    def record(self) -> dict:
        """JSON-ready description: the sheet's corners and the crop, in displayed pixels."""
        return {"sheet": None if self.sheet is None else np.round(self.sheet, 1).tolist(),
                "crop": list(self.crop) if self.crop is not None else None,
                "working_size": [self.working_shape[1], self.working_shape[0]]}


def _apply(Hm: np.ndarray, pts: np.ndarray) -> np.ndarray:
    p = np.column_stack([np.asarray(pts, float), np.ones(len(pts))]) @ Hm.T
    return p[:, :2] / p[:, 2:3]


def _resize(mask: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    return cv2.resize(mask.astype(np.uint8), size, interpolation=cv2.INTER_NEAREST).astype(bool)


def _warp(mask: np.ndarray, Hm: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    out = cv2.warpPerspective(mask.astype(np.uint8), Hm, size, flags=cv2.INTER_NEAREST,
                              borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    return out.astype(bool)


def check_crop(crop: Crop, shape: tuple[int, int]) -> Crop:
    """The crop clipped to an image of ``shape`` = (H, W); ``invalid_crop`` when it holds too little."""
    x, y, w, h = (int(round(v)) for v in crop)
    H, W = shape
    x0, y0, x1, y1 = max(0, x), max(0, y), min(W, x + w), min(H, y + h)
    if w <= 0 or h <= 0 or x1 - x0 < 16 or y1 - y0 < 16:
        raise InputError("invalid_crop", f"crop (x={x}, y={y}, width={w}, height={h}) leaves less than "
                         f"16×16 pixels of the {W}×{H} image (displayed, after EXIF orientation)",
                         field="options.crop")
    return x0, y0, x1 - x0, y1 - y0


def keep_inside_crop(mask: np.ndarray, crop: Crop) -> np.ndarray:
    """(H, W) bool displayed mask with everything outside the (checked) ``crop`` cleared: the
    part of a given mask the rig can use."""
    x, y, w, h = crop
    kept = np.zeros_like(mask)
    kept[y:y + h, x:x + w] = mask[y:y + h, x:x + w]
    return kept


def prepare_photo(image: np.ndarray, working_size: int, crop: Crop | None = None,
                  find_sheet: bool = True) -> tuple[np.ndarray, PhotoFrame]:
    """(H, W, C) uint8 displayed image → ((h, w, C) uint8 working image, `PhotoFrame`).

    The crop (displayed pixels) comes first; inside it the sheet is looked for and rectified to
    ``working_size`` on its long side. Without a sheet the result is `resize_long_side` of the
    (cropped) image, the same pixels a scan gets.
    """
    H, W = image.shape[:2]
    offset = np.eye(3)
    region = image
    if crop is not None:
        crop = check_crop(crop, (H, W))
        x, y, w, h = crop
        region = image[y:y + h, x:x + w]
        offset[:2, 2] = [x, y]
    # A drawing with a meaningful alpha channel is its own silhouette: no sheet to look for.
    opaque = region.shape[2] < 4 or bool((region[..., 3] >= 128).all())
    quad = find_sheet_quad(region) if find_sheet and opaque else None
    if quad is None:
        work, s = resize_long_side(np.ascontiguousarray(region), working_size)
        # Pixel centres: working u = (x + 0.5) s - 0.5.
        to_region = np.array([[1 / s, 0, 0.5 / s - 0.5], [0, 1 / s, 0.5 / s - 0.5], [0, 0, 1]])
        frame = PhotoFrame(offset @ to_region, (H, W), work.shape[:2], None, crop)
        return work, frame
    work, to_region = rectify(np.ascontiguousarray(region), quad, working_size)
    sheet = _apply(offset, quad)
    return work, PhotoFrame(offset @ to_region, (H, W), work.shape[:2], sheet, crop)


def rectify(image: np.ndarray, quad: np.ndarray, working_size: int) -> tuple[np.ndarray, np.ndarray]:
    """Warp the (4, 2) quadrilateral ``quad`` of ``image`` (H, W, C) to an upright rectangle whose long side
    is ``working_size``, its edge margin dropped. Returns (working image, (3, 3) working → image)."""
    tl, tr, br, bl = quad
    width = 0.5 * float(np.linalg.norm(tr - tl) + np.linalg.norm(br - bl))
    height = 0.5 * float(np.linalg.norm(bl - tl) + np.linalg.norm(br - tr))
    k = working_size / max(width, height)
    w, h = max(16, int(round(width * k))), max(16, int(round(height * k)))
    inset = _SHEET_INSET * max(w, h)
    # Working pixel (u, v) samples the sheet at (u + inset, v + inset) of the full rectified sheet.
    full = np.array([[0, 0], [w - 1 + 2 * inset, 0], [w - 1 + 2 * inset, h - 1 + 2 * inset],
                     [0, h - 1 + 2 * inset]], np.float32) - np.float32(inset)
    to_image = cv2.getPerspectiveTransform(full, quad.astype(np.float32))
    # Average down first so the bilinear warp does not alias: it then reads about 1.25 source
    # pixels per working pixel.
    f = min(1.0, 1.25 * k)
    src = image
    if f < 0.95:
        size = (max(1, round(image.shape[1] * f)), max(1, round(image.shape[0] * f)))
        src = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
    fx, fy = src.shape[1] / image.shape[1], src.shape[0] / image.shape[0]
    S = np.array([[fx, 0, 0.5 * fx - 0.5], [0, fy, 0.5 * fy - 0.5], [0, 0, 1.0]])
    work = cv2.warpPerspective(np.ascontiguousarray(src), S @ to_image, (w, h),
                               flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_REPLICATE)
    return work, to_image


def paper_likeness(rgb: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 → (H, W) float32 in [0, 1]: bright and colourless is paper-like."""
    lab = cv2.cvtColor(rgb, cv2.COLOR_RGB2LAB).astype(np.float32)
    light = lab[..., 0] / 255.0
    chroma = np.hypot(lab[..., 1] - 128, lab[..., 2] - 128) / 128.0
    return np.clip(light - 1.5 * chroma, 0, 1)


def find_sheet_quad(rgb: np.ndarray) -> np.ndarray | None:
    """(H, W, 3 or 4) uint8 photo → (4, 2) float corners (x, y) of the sheet of paper, clockwise
    from the top-left, or None when the paper fills the frame or no plausible sheet stands out."""
    # Every `step`-th pixel first (a 12 MP photo is read in a few ms), then area averaging.
    step = max(1, max(rgb.shape[:2]) // (2 * _FIND_SIZE))
    sub = np.ascontiguousarray(rgb[::step, ::step, :3])
    H, W = sub.shape[:2]
    k = min(1.0, _FIND_SIZE / max(H, W))
    small = cv2.resize(sub, (max(1, round(W * k)), max(1, round(H * k))), interpolation=cv2.INTER_AREA)
    like = paper_likeness(small)
    like = cv2.GaussianBlur(like, (0, 0), 2.0)
    level, _ = cv2.threshold((like * 255).astype(np.uint8), 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    level /= 255.0
    strict = _paper_region(like > level)
    if strict is None:
        return None
    # Hysteresis: paper dimmed by a shadow or vignette (below Otsu's level, but well above the
    # table) still belongs to the sheet when it touches clearly bright paper; unless that lets a
    # pale table in, which then runs into the frame's border.
    below = like[like <= level]
    low = level - 0.5 * (level - float(np.median(below))) if below.size else level
    region = _paper_region(_hysteresis(like > low, like > level))
    if region is None or _border_fraction(region) > _border_fraction(strict) + 0.01:
        region = strict
    frac = float(region.mean())
    if not (_MIN_SHEET <= frac <= _MAX_SHEET):
        return None
    inside, outside = like[region], like[~region]
    if float(np.median(inside) - np.median(outside)) < _MIN_CONTRAST:
        return None
    quad = _quadrilateral(region)
    if quad is None:
        return None
    area = cv2.contourArea(quad.astype(np.float32))
    if area <= 0 or region.sum() / area < _MIN_QUAD_FILL or area / region.size > 0.97:
        return None
    if not _has_sharp_edges(like, _clockwise(quad)):
        return None  # a light falling off across a page that fills the frame, not a sheet's edge
    return step * ((_clockwise(quad) + 0.5) / k - 0.5)  # thumbnail pixels → image pixels (centres)


def _has_sharp_edges(like: np.ndarray, quad: np.ndarray) -> bool:
    """Does the paper-likeness step down across the quadrilateral's edges, as at a sheet's edge?

    Points of the edges are sampled 3 px inside and outside; at most half the outline may run
    along the image border (a sheet partly out of the frame), and the median step across the
    rest must be at least `_MIN_EDGE_STEP`.
    """
    h, w = like.shape
    centre = quad.mean(axis=0)
    steps, on_border, total = [], 0, 0
    for a, b in zip(quad, np.roll(quad, -1, axis=0)):
        t = np.linspace(0.1, 0.9, 24)[:, None]
        pts = a + t * (b - a)
        d = (b - a) / max(np.linalg.norm(b - a), 1e-9)
        inward = np.array([-d[1], d[0]])
        if np.dot(centre - a, inward) < 0:
            inward = -inward
        inside, outside = pts + 3 * inward, pts - 3 * inward
        ok = ((outside[:, 0] >= 0) & (outside[:, 0] <= w - 1) & (outside[:, 1] >= 0) & (outside[:, 1] <= h - 1))
        total += len(pts)
        on_border += int((~ok).sum())
        if ok.any():
            steps.extend(_sample(like, inside[ok]) - _sample(like, outside[ok]))
    if on_border > total / 2 or not steps:
        return False
    return float(np.median(steps)) >= _MIN_EDGE_STEP


def _sample(img: np.ndarray, pts: np.ndarray) -> np.ndarray:
    x = np.clip(np.round(pts[:, 0]).astype(int), 0, img.shape[1] - 1)
    y = np.clip(np.round(pts[:, 1]).astype(int), 0, img.shape[0] - 1)
    return img[y, x]


def _paper_region(paper: np.ndarray) -> np.ndarray | None:
    """The largest region of (H, W) bool paper pixels, strokes closed over and holes filled."""
    r = max(2, int(0.02 * max(paper.shape)))
    paper = cv2.morphologyEx(paper.astype(np.uint8), cv2.MORPH_CLOSE, _ellipse(r))
    paper = cv2.morphologyEx(paper, cv2.MORPH_OPEN, _ellipse(max(1, r // 2)))
    n, lab, stats, _ = cv2.connectedComponentsWithStats(paper, connectivity=4)
    if n <= 1:
        return None
    return _fill_holes(lab == 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA])))


def _border_fraction(region: np.ndarray) -> float:
    """Fraction of the frame's border pixels that ``region`` covers."""
    border = np.concatenate([region[0], region[-1], region[:, 0], region[:, -1]])
    return float(border.mean())


def _hysteresis(weak: np.ndarray, strong: np.ndarray) -> np.ndarray:
    """Components of ``weak`` (H, W) bool that contain a pixel of ``strong``."""
    n, labels = cv2.connectedComponents(weak.astype(np.uint8), connectivity=4)
    lab = np.asarray(labels, np.int32)
    keep = np.zeros(n, bool)
    keep[np.unique(lab[strong & weak])] = True
    keep[0] = False
    return keep[lab]


def _ellipse(r: int) -> np.ndarray:
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))


def _fill_holes(mask: np.ndarray) -> np.ndarray:
    h, w = mask.shape
    canvas = np.zeros((h + 2, w + 2), np.uint8)
    canvas[1:-1, 1:-1] = mask
    cv2.floodFill(canvas, np.zeros((h + 4, w + 4), np.uint8), (0, 0), 2)
    return canvas[1:-1, 1:-1] != 2


def _quadrilateral(region: np.ndarray) -> np.ndarray | None:
    """(4, 2) corners of the quadrilateral best fitting a convex-ish region, or None.

    The hull is simplified to a few sides; the four longest are the sheet's edges, and their
    intersections its corners, so a corner lost in shadow (a chamfer) is put back.
    """
    contours, _ = cv2.findContours(region.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    hull = cv2.convexHull(max(contours, key=cv2.contourArea))
    perimeter = cv2.arcLength(hull, True)
    for eps in (0.01, 0.015, 0.02, 0.03, 0.05):
        poly = cv2.approxPolyDP(hull, eps * perimeter, True)[:, 0, :].astype(np.float64)
        if len(poly) < 4:
            return None
        if len(poly) <= 8:
            return _corners_of_longest_sides(poly)
    return None


def _corners_of_longest_sides(poly: np.ndarray) -> np.ndarray | None:
    """Corners where the four longest sides of a convex (N, 2) polygon (N ≥ 4) meet, in order."""
    ends = np.roll(poly, -1, axis=0)
    lengths = np.linalg.norm(ends - poly, axis=1)
    keep = np.sort(np.argsort(-lengths)[:4])           # the four longest, in order round the hull
    corners = []
    for a, b in zip(keep, np.roll(keep, -1)):
        p, r = poly[a], ends[a] - poly[a]
        q, t = poly[b], ends[b] - poly[b]
        denom = r[0] * t[1] - r[1] * t[0]
        if abs(denom) < 1e-9 * (np.linalg.norm(r) * np.linalg.norm(t) + 1e-12):
            return None                                 # parallel neighbours: not a quadrilateral
        u = ((q[0] - p[0]) * t[1] - (q[1] - p[1]) * t[0]) / denom
        corners.append(p + u * r)
    quad = np.array(corners)
    return quad if np.isfinite(quad).all() else None


def _clockwise(quad: np.ndarray) -> np.ndarray:
    """Corners ordered top-left, top-right, bottom-right, bottom-left (image y grows down)."""
    centre = quad.mean(axis=0)
    angle = np.arctan2(quad[:, 1] - centre[1], quad[:, 0] - centre[0])
    q = quad[np.argsort(angle)]            # clockwise on screen, starting near the left
    start = int(np.argmin(q.sum(axis=1)))  # the top-left has the smallest x + y
    return np.roll(q, -start, axis=0)
