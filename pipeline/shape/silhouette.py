"""Silhouette of a drawing photographed or scanned on paper.

Steps: flatten the illumination (divide by a smooth estimate of the paper), threshold the ink
adaptively, bridge small gaps between stroke ends, flood-fill the exterior from the border, keep
the main component, fill its interior and thicken stick-like strokes so they can be inflated.
Sizes are fractions of the image's long side so the result does not depend on resolution.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from skimage.morphology import skeletonize

from pipeline.errors import InputError


@dataclass(frozen=True)
class SilhouetteParams:
    """Tunable fractions (of the image's long side unless noted)."""

    background_kernel: float = 0.06   # paper-illumination estimate; larger than any stroke width
    paper_excess: float = 0.02        # how far the smoothed paper estimate may rise above the closing
    min_contrast: float = 0.12        # ink this much darker than the local paper always counts...
    faint_contrast: float = 0.05      # ...and on quiet paper down to this (faint pencil)
    noise_contrast: float = 6.0       # the floor is this many paper-noise levels, between the two
    close_radius: float = 0.006       # morphological closing of tiny stroke gaps
    bridge_distance: float = 0.06     # stroke end points this close are joined
    min_thickness: float = 0.012      # strokes thinner than this are thickened to it
    outline_margin: float = 0.005     # how far the outline stroke's soft fringe may reach
    fringe: float = 0.25              # fraction of the ink threshold that still counts as fringe
    join_fraction: float = 0.08       # other pieces this large (vs the largest) join the character
    join_gap: float = 0.08            # ... when at most this far from it
    min_area: float = 0.01            # fraction of the image area; smaller shapes are rejected
    keep_open_fraction: float = 0.85  # closing at stroke ends only must keep this much of the shape
    slit_width: float = 0.03          # sealed paper at most this wide and long is between two strokes
    left_out_area: float = 0.001      # fraction of the image area; smaller marks left out go unreported


def _disk(radius: float) -> np.ndarray:
    r = max(1, int(round(radius)))
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))


def ink_map(rgb: np.ndarray, p: SilhouetteParams = SilhouetteParams()) -> np.ndarray:
    """(H, W, 3) uint8 → (H, W) bool ink pixels (see `ink_darkness`)."""
    darkness, thresh = ink_darkness(rgb, p)
    return _clean(darkness > thresh)


def _clean(ink: np.ndarray) -> np.ndarray:
    return cv2.morphologyEx(ink.astype(np.uint8), cv2.MORPH_OPEN, _disk(1)).astype(bool)


def ink_darkness(rgb: np.ndarray, p: SilhouetteParams = SilhouetteParams()) -> tuple[np.ndarray, float]:
    """(H, W, 3) uint8 → ((H, W) float darkness in [0, 1], ink threshold), robust to uneven
    lighting and paper tint. The threshold is > 1 when the page holds no ink.

    Darkness is measured against a local paper estimate (a large grey closing, i.e. the brightest
    nearby value, then blurred), so a shadow across the page is not ink while a faint pencil line
    on bright paper is.
    """
    long_side = max(rgb.shape[:2])
    # Coloured markers are dark in at least one channel: use the per-pixel minimum channel.
    gray = rgb.min(axis=2).astype(np.float32)
    # The paper varies slowly: estimate it at half the resolution (4× less work).
    h, w = gray.shape
    f = 2 if min(h, w) >= 64 else 1
    small = cv2.resize(gray, (max(1, w // f), max(1, h // f)), interpolation=cv2.INTER_AREA)
    closed = cv2.morphologyEx(small, cv2.MORPH_CLOSE, _disk(p.background_kernel * long_side / 2 / f))
    # Smoothed, but at most `paper_excess` above the closing: the closing keeps a sharp step in
    # the paper (the edge of a hard shadow, a photo on a lighter page) where it is, while a blur
    # alone carries the bright side's level over the dark side, where a band of paper would read
    # as a stroke (or as the outline's fringe).
    paper = np.minimum(cv2.GaussianBlur(closed, (0, 0), p.background_kernel * long_side / 3 / f),
                       closed * np.float32(1.0 + p.paper_excess))
    paper = cv2.resize(paper, (w, h), interpolation=cv2.INTER_LINEAR)
    paper = np.maximum(paper, gray)
    darkness = 1.0 - gray / np.maximum(paper, 1.0)  # 0 on paper, → 1 on black ink
    # The contrast floor adapts to the sheet: on clean, quiet paper a faint pencil line a few
    # noise levels darker than the paper is ink; on grainy paper it takes more.
    floor = float(np.clip(p.noise_contrast * _noise_level(darkness), p.faint_contrast, p.min_contrast))
    strong = darkness[darkness > min(floor, p.min_contrast / 2)]
    if strong.size < 0.0005 * darkness.size:
        return darkness, 2.0
    # Otsu between faint and strong darkness, but never below the contrast floor.
    d8 = np.clip(darkness * 255, 0, 255).astype(np.uint8)
    otsu, _ = cv2.threshold(d8, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    thresh = max(floor, min(otsu / 255.0 * 0.6, 0.35))
    # A page that is dark everywhere (photo of nothing, lens cap) has no paper to compare with.
    if np.median(gray) < 40 and np.percentile(gray, 99) < 60:
        return darkness, 2.0
    return darkness, float(thresh)


def _noise_level(darkness: np.ndarray) -> float:
    """Robust standard deviation of the paper's darkness (most pixels are paper), from a sample."""
    sample = darkness.ravel()[:: max(1, darkness.size // 200_000)]
    return 1.4826 * float(np.median(np.abs(sample - np.median(sample))))


def _stroke_ends(ink: np.ndarray, back: int = 12) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """End points of the ink's 1-pixel skeleton and the direction each stroke was heading.

    Returns (skeleton coords (N, 2) (row, col), end indices into them (E,), unit directions (E, 2)).
    """
    sk = skeletonize(ink)
    coords = np.argwhere(sk)
    if len(coords) == 0:
        return coords, np.zeros(0, np.int64), np.zeros((0, 2))
    index = -np.ones(sk.shape, np.int64)
    index[tuple(coords.T)] = np.arange(len(coords))
    padded = np.pad(index, 1, constant_values=-1)
    offs = [(dr, dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1) if dr or dc]
    nbrs = np.stack([padded[coords[:, 0] + 1 + dr, coords[:, 1] + 1 + dc] for dr, dc in offs], 1)
    count = (nbrs >= 0).sum(1)
    # A tip is one neighbour, or two neighbours touching each other (an L-shaped tip).
    first = np.argmax(nbrs >= 0, axis=1)
    last = 7 - np.argmax((nbrs >= 0)[:, ::-1], axis=1)
    off = np.array(offs)
    touching = np.abs(off[first] - off[last]).max(axis=1) <= 1
    ends = np.nonzero((count == 1) | ((count == 2) & touching))[0]
    dirs = np.zeros((len(ends), 2))
    for k, e in enumerate(ends):
        seen, frontier = {int(e)}, [int(e)]
        for _ in range(back):
            nxt = [int(n) for f in frontier for n in nbrs[f] if n >= 0 and int(n) not in seen]
            if not nxt:
                break
            seen.update(nxt)
            frontier = nxt
        d = coords[e] - coords[frontier].mean(axis=0)
        dirs[k] = d / max(np.linalg.norm(d), 1e-9)
    return coords, ends, dirs


def bridge_gaps(ink: np.ndarray, max_distance: float, width: int, cone_deg: float = 60.0) -> np.ndarray:
    """Join each stroke end to the nearest other stroke end ahead of it.

    "Ahead" means within ±``cone_deg`` of the direction the stroke was heading (any direction
    when very close), at most ``max_distance`` pixels away. Open outlines (a pen lifted before the
    shape was closed) then enclose their interior, while the free ends of stick limbs, which have
    no partner ahead, stay free.
    """
    coords, ends, dirs = _stroke_ends(ink)
    if len(ends) < 2:
        return ink
    P = coords[ends].astype(np.float64)
    vec = P[None, :, :] - P[:, None, :]                      # (E, E, 2) from end i to end j
    dist = np.linalg.norm(vec, axis=2)
    ahead = np.einsum("ijk,ik->ij", vec, dirs) > np.cos(np.radians(cone_deg)) * dist
    ok = (dist > 1.5) & (dist <= max_distance) & (ahead | (dist < 0.25 * max_distance))
    out = ink.astype(np.uint8).copy()
    for i in range(len(ends)):
        if not ok[i].any():
            continue
        j = int(np.argmin(np.where(ok[i], dist[i], np.inf)))
        (r0, c0), (r1, c1) = coords[ends[i]], coords[ends[j]]
        cv2.line(out, (int(c0), int(r0)), (int(c1), int(r1)), 1, thickness=width)
    return out.astype(bool)


def close_at_stroke_ends(ink: np.ndarray, radius: float) -> np.ndarray:
    """Morphological closing of ``ink`` that only adds pixels near a stroke end.

    A broken or grainy pencil line has ends on both sides of each break, so its breaks close.
    Two finished strokes that merely pass close to each other (feet drawn almost touching, an arm
    held near the body) have no end there, and the paper between them stays open.
    """
    closed = cv2.morphologyEx(ink.astype(np.uint8), cv2.MORPH_CLOSE, _disk(radius)).astype(bool)
    added = closed & ~ink
    if not added.any():
        return closed
    coords, ends, _ = _stroke_ends(ink, back=1)
    if len(ends) == 0:
        return ink.copy()
    seeds = np.zeros(ink.shape, np.uint8)
    seeds[tuple(coords[ends].T)] = 1
    near_end = cv2.dilate(seeds, _disk(2 * radius)).astype(bool)
    return ink | (added & near_end)


def fill_exterior(closed: np.ndarray) -> np.ndarray:
    """(H, W) bool strokes → (H, W) bool everything not reachable from the border."""
    h, w = closed.shape
    canvas = np.zeros((h + 2, w + 2), np.uint8)
    canvas[1:-1, 1:-1] = closed
    flood = np.zeros((h + 4, w + 4), np.uint8)
    cv2.floodFill(canvas, flood, (0, 0), 2)
    return canvas[1:-1, 1:-1] != 2


def main_component(mask: np.ndarray) -> np.ndarray:
    """Largest 8-connected component of ``mask``, with its interior holes kept as holes."""
    n, lab, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    if n <= 1:
        return np.zeros_like(mask, bool)
    best = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    return lab == best


def figure_scores(lab: np.ndarray, stats: np.ndarray, ink: np.ndarray | None = None) -> np.ndarray:
    """(n,) how much each labelled component looks like the character (label 0 scores 0).

    Large, central and closed wins: the area, halved for a shape that encloses no paper (a
    scribble, a line of writing), reduced towards the edges of the image and, strongly, for a
    shape running along the border (the sheet's edge, the table).
    """
    h, w = lab.shape
    n = len(stats)
    area = stats[:, cv2.CC_STAT_AREA].astype(np.float64)
    scores = np.zeros(n)
    if n <= 1:
        return scores
    ink_area = (np.bincount(lab[ink].ravel(), minlength=n).astype(np.float64) if ink is not None
                else np.zeros(n))
    enclosed = np.clip(1.0 - ink_area / np.maximum(area, 1.0), 0.0, 1.0)
    border = np.concatenate([lab[0], lab[-1], lab[:, 0], lab[:, -1]])
    on_border = np.bincount(border, minlength=n) / border.size
    ys, xs = np.mgrid[0:h, 0:w]
    cy = np.bincount(lab.ravel(), ys.ravel(), minlength=n) / np.maximum(area, 1)
    cx = np.bincount(lab.ravel(), xs.ravel(), minlength=n) / np.maximum(area, 1)
    off_centre = np.hypot((cx - w / 2) / (w / 2), (cy - h / 2) / (h / 2)) / np.sqrt(2)
    scores = area * (0.5 + 0.5 * enclosed) * (1.0 - 0.5 * off_centre) * np.clip(1.0 - 8.0 * on_border, 0.1, 1.0)
    scores[0] = 0.0
    return scores


def join_components(mask: np.ndarray, min_fraction: float, max_gap: float, width: int,
                    ink: np.ndarray | None = None) -> np.ndarray:
    """The character's component (`figure_scores`) plus every other component with at least
    ``min_fraction`` of its area lying within ``max_gap`` pixels of it, joined to it by a bar of
    ``width`` pixels.

    A head drawn apart from its body, or a hat floating above it, stays part of the character.
    """
    n, lab, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    if n <= 1:
        return np.zeros_like(mask, bool)
    best = int(np.argmax(figure_scores(lab, stats, ink)))
    if n == 2:
        return lab == best
    areas = stats[:, cv2.CC_STAT_AREA].copy()
    areas[0] = 0
    order = [best] + [int(k) for k in np.argsort(-areas) if k not in (0, best)]
    out = (lab == best).astype(np.uint8)
    for k in order[1:]:
        if stats[k, cv2.CC_STAT_AREA] < min_fraction * areas[best]:
            break
        # Distance from the current body to this piece, and the closest pair of pixels.
        dist, labels = cv2.distanceTransformWithLabels((1 - out).astype(np.uint8), cv2.DIST_L2, 5,
                                                       labelType=cv2.DIST_LABEL_PIXEL)
        piece = lab == k
        d_piece = np.where(piece, dist, np.inf)
        v, u = np.unravel_index(int(np.argmin(d_piece)), d_piece.shape)
        if d_piece[v, u] > max_gap:
            continue
        src = np.argwhere(out.astype(bool))
        nearest = src[np.argmin(((src - [v, u]) ** 2).sum(1))]
        cv2.line(out, (int(u), int(v)), (int(nearest[1]), int(nearest[0])), 1, thickness=width)
        out |= piece.astype(np.uint8)
    return out.astype(bool)


def left_out_marks(candidates: np.ndarray, used: np.ndarray, min_area: float) -> list[tuple[int, int, int, int]]:
    """Boxes (x, y, w, h) of the components of ``candidates`` (H, W) bool that do not touch the
    ``used`` silhouette and cover at least ``min_area`` of the image."""
    n, lab, stats, _ = cv2.connectedComponentsWithStats(candidates.astype(np.uint8), connectivity=8)
    touched = set(np.unique(lab[used & candidates]).tolist())
    boxes = []
    for k in range(1, n):
        if k in touched or stats[k, cv2.CC_STAT_AREA] < min_area * lab.size:
            continue
        x, y, w, h = (int(v) for v in stats[k, :4])
        boxes.append((x, y, w, h))
    return sorted(boxes, key=lambda b: -b[2] * b[3])


def open_slits(filled: np.ndarray, ink: np.ndarray, max_width: float, min_elongation: float = 3.0,
               max_share: float = 0.25, min_hemmed: float = 0.6) -> np.ndarray:
    """Reopen the paper between parts of the figure (two legs) that closing or bridging sealed.

    Paper that only closing or bridging enclosed (the raw strokes leave it open to the outside)
    is either the inside of a broken outline, which holds a body, or paper between parts of the
    figure whose strokes nearly touch. It goes back to paper when it is

    - a slit: narrow (at most ``max_width`` pixels across) and at least ``min_elongation`` times
      longer than wide, two strokes running side by side; or
    - hemmed in (`_hemmed_in`): wider than a slit, at most ``max_share`` of the shape, and one stroke's width
      beyond its edge lies, at least ``min_hemmed`` of the way round, ink or a part the strokes
      enclose by themselves: the legs around the paper between them, sealed where a bridge
      joined two feet. Beyond a broken outline's stroke lies the paper outside it.
    """
    enclosed = fill_exterior(ink)                   # the strokes and the paper they enclose alone
    sealed = filled & ~enclosed
    if not sealed.any():
        return filled
    n, lab, stats, _ = cv2.connectedComponentsWithStats(sealed.astype(np.uint8), connectivity=4)
    depth = cv2.distanceTransform(np.pad(sealed, 1).astype(np.uint8), cv2.DIST_L2, 5)[1:-1, 1:-1]
    widest = np.zeros(n)
    np.maximum.at(widest, lab.ravel(), depth.ravel())
    area = stats[:, cv2.CC_STAT_AREA]
    width = 2 * widest
    slit = (width <= max_width) & (area >= min_elongation * np.maximum(width, 1.0) ** 2)
    # Wider than a slit only: a narrow sealed piece is a bar `join_components` drew between two parts.
    wide = (width > max_width) & (area <= max_share * filled.sum())
    wide[0] = False
    hemmed = _hemmed_in(lab, stats, ink, enclosed, candidates=wide) >= min_hemmed
    gone = slit | hemmed
    gone[0] = False                                 # label 0: not sealed
    if not gone[1:].any():
        return filled
    return filled & ~gone[lab]


def _hemmed_in(lab: np.ndarray, stats: np.ndarray, ink: np.ndarray, enclosed: np.ndarray,
               candidates: np.ndarray) -> np.ndarray:
    """(n,) for each candidate component of ``lab``: the share of a ring one stroke's width
    beyond its edge that lies in ``enclosed`` (`fill_exterior` of the ink: the strokes and the
    paper they enclose by themselves); 0 for the others.

    The stroke width is 4 × the mean distance of ink pixels to the paper (a stroke w wide has
    distances spread evenly over [0, w/2])."""
    out = np.zeros(len(stats))
    if not candidates[1:].any() or not ink.any():
        return out
    stroke = 4.0 * float(cv2.distanceTransform(np.pad(ink, 1).astype(np.uint8), cv2.DIST_L2, 3)[1:-1, 1:-1][ink].mean())
    inner_r, outer_r = stroke + 1.0, stroke + 4.0
    pad = int(np.ceil(outer_r)) + 1
    h, w = lab.shape
    for k in np.nonzero(candidates)[0]:
        x, y, bw, bh = (int(v) for v in stats[k, :4])
        x0, y0, x1, y1 = max(0, x - pad), max(0, y - pad), min(w, x + bw + pad), min(h, y + bh + pad)
        comp = (lab[y0:y1, x0:x1] == k).astype(np.uint8)
        ring = cv2.dilate(comp, _disk(outer_r)).astype(bool) & ~cv2.dilate(comp, _disk(inner_r)).astype(bool)
        if ring.any():
            out[k] = float(enclosed[y0:y1, x0:x1][ring].mean())
    return out


def thicken_thin_parts(mask: np.ndarray, min_width: float) -> np.ndarray:
    """Grow only the parts of ``mask`` narrower than ``min_width`` pixels to that width.

    Stick arms drawn as one line become tubes; thick bodies keep their outline.
    """
    r = max(1.0, min_width / 2)
    core = cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_OPEN, _disk(r)).astype(bool)
    thin = mask & ~cv2.dilate(core.astype(np.uint8), _disk(1)).astype(bool)
    if not thin.any():
        return mask
    grown = cv2.dilate(thin.astype(np.uint8), _disk(r)).astype(bool)
    return mask | grown


def smooth_mask(mask: np.ndarray, sigma: float) -> np.ndarray:
    """Remove pixel-level jaggies from a binary mask (blur and re-threshold)."""
    if sigma < 0.5:
        return mask
    blurred = cv2.GaussianBlur(mask.astype(np.float32), (0, 0), sigma)
    return blurred > 0.5


def _enclosed_by_strokes(ink: np.ndarray, p: SilhouetteParams, long_side: int,
                         at_ends_only: bool) -> np.ndarray:
    """(H, W) bool ink → (H, W) bool character: strokes closed, gaps bridged, interior filled."""
    radius = p.close_radius * long_side
    if at_ends_only:
        closed = close_at_stroke_ends(ink, radius)
    else:
        closed = cv2.morphologyEx(ink.astype(np.uint8), cv2.MORPH_CLOSE, _disk(radius)).astype(bool)
    closed = bridge_gaps(closed, p.bridge_distance * long_side, width=max(2, int(round(radius))))
    return join_components(fill_exterior(closed), p.join_fraction, p.join_gap * long_side,
                           width=max(3, int(round(p.min_thickness * long_side))), ink=ink)


@dataclass
class Silhouette:
    """mask: (H, W) bool character; left_out: boxes (x, y, w, h) of other marks on the page that
    were not taken as part of it (a second doodle, writing), largest first."""

    mask: np.ndarray
    left_out: list[tuple[int, int, int, int]]


def silhouette_from_rgba(image: np.ndarray, p: SilhouetteParams = SilhouetteParams()) -> np.ndarray:
    """(H, W, 4) uint8 drawing → (H, W) bool silhouette of the main character (`find_silhouette`)."""
    return find_silhouette(image, p).mask


def find_silhouette(image: np.ndarray, p: SilhouetteParams = SilhouetteParams()) -> Silhouette:
    """(H, W, 4) uint8 drawing → the main character's `Silhouette` and the marks left out.

    A meaningful alpha channel (some transparent pixels) is the silhouette; otherwise it is
    extracted from the strokes. Raises ``InputError("no_shape_found")`` when nothing covering
    at least ``p.min_area`` of the image is found.
    """
    h, w = image.shape[:2]
    long_side = max(h, w)
    alpha = image[..., 3]
    left_out: list[tuple[int, int, int, int]] = []
    if (alpha < 128).mean() > 0.01:
        filled = main_component(fill_exterior(alpha >= 128))
    else:
        darkness, thresh = ink_darkness(image[..., :3], p)
        ink = _clean(darkness > thresh)
        filled = _enclosed_by_strokes(ink, p, long_side, at_ends_only=True)
        # Closing only at stroke ends leaves the paper between strokes that nearly touch open (feet
        # drawn almost together). Losing much of the shape means the outline has gaps that are not
        # between stroke ends (a stroke stopping short of another's side): close everywhere.
        everywhere = _enclosed_by_strokes(ink, p, long_side, at_ends_only=False)
        if filled.sum() < p.keep_open_fraction * everywhere.sum():
            filled = everywhere
        filled = open_slits(filled, ink, p.slit_width * long_side)
        filled = thicken_thin_parts(filled, p.min_thickness * long_side)
        # The outline stroke's soft, lighter fringe (blur, antialiasing) is part of the shape.
        near = cv2.dilate(filled.astype(np.uint8), _disk(p.outline_margin * long_side)).astype(bool)
        paper = darkness[darkness < thresh / 2]
        noise = 1.4826 * float(np.median(np.abs(paper - np.median(paper)))) if paper.size else 0.0
        filled = filled | (near & (darkness > max(p.fringe * thresh, 3.0 * noise)))
        filled = smooth_mask(filled, 0.002 * long_side)
        filled = main_component(filled)
        left_out = left_out_marks(fill_exterior(ink), filled, p.left_out_area)
    check_mask_area(filled, p.min_area)
    return Silhouette(filled, left_out)


def check_mask_area(mask: np.ndarray, min_area: float = 0.01) -> None:
    """Raise ``no_shape_found`` when the mask covers less than ``min_area`` of the image."""
    frac = float(mask.mean()) if mask.size else 0.0
    if frac < min_area:
        raise InputError("no_shape_found",
                         f"no character found: the largest shape covers {100 * frac:.2f}% of the "
                         f"image (at least {100 * min_area:.0f}% is needed)", field="file")
    if frac > 0.98:
        raise InputError("no_shape_found", "the whole image is one shape: no outline to follow",
                         field="file")


def mask_iou(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union of two (H, W) bool masks."""
    union = np.logical_or(a, b).sum()
    return float(np.logical_and(a, b).sum() / union) if union else 1.0
