"""Pictures of a rig for people: skeleton over the drawing, and a quick shaded mesh render."""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from pipeline.types import Mesh, Skeleton

# BGR-free RGB colours per joint label family.
_LABEL_COLOURS = {
    "root": (255, 0, 255), "spine": (255, 220, 0), "neck": (255, 160, 0), "head": (255, 90, 0),
    "tail": (160, 90, 40), "leg_upper": (0, 120, 255), "leg_lower": (0, 170, 255), "foot": (0, 60, 200),
    "arm_upper": (0, 200, 80), "arm_lower": (80, 230, 120), "hand": (0, 140, 40),
    "wing": (0, 220, 220), "fin": (40, 200, 255), "ear": (230, 60, 150), "hair": (200, 120, 220),
    "other": (150, 150, 150),
}


def label_colour(label: str) -> tuple[int, int, int]:
    return _LABEL_COLOURS.get(label, (150, 150, 150))


def draw_skeleton(canvas: np.ndarray, pixels: np.ndarray, skeleton: Skeleton, radius: int = 0) -> np.ndarray:
    """Draw bones and joints at (J, 2) (u, v) pixel positions on an (H, W, 3) uint8 canvas (copy)."""
    out = np.ascontiguousarray(canvas.copy())
    r = radius or max(3, int(round(max(out.shape[:2]) / 150)))
    pts = np.round(pixels).astype(int)
    for j in range(1, skeleton.num_joints):
        p = int(skeleton.parents[j])
        cv2.line(out, tuple(pts[p]), tuple(pts[j]), (30, 30, 30), max(2, r))
        cv2.line(out, tuple(pts[p]), tuple(pts[j]), label_colour(skeleton.labels[j]), max(1, r // 2))
    for j in range(skeleton.num_joints):
        cv2.circle(out, tuple(pts[j]), r + 1, (20, 20, 20), -1)
        cv2.circle(out, tuple(pts[j]), r, label_colour(skeleton.labels[j]), -1)
    cv2.circle(out, tuple(pts[0]), 2 * r + 2, label_colour("root"), max(2, r // 2))
    return out


def mask_tint(image: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(H, W, 3) drawing with the outside of the (H, W) mask dimmed and its outline drawn."""
    out = image.astype(np.float32)
    out[~mask] = out[~mask] * 0.35 + 255 * 0.1
    out = np.clip(out, 0, 255).astype(np.uint8)
    contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
    cv2.drawContours(out, contours, -1, (230, 30, 30), max(1, max(mask.shape) // 400))
    return out


def render_mesh(mesh: Mesh, size: int = 512, yaw: float = 0.5, skeleton: Skeleton | None = None,
                background: tuple[int, int, int] = (238, 240, 245)) -> np.ndarray:
    """(size, size, 3) uint8 orthographic render, rotated ``yaw`` radians about +Y, painter's order.

    Faces are coloured by the texture at their centroid's uv (or grey) times a Lambert term.
    """
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    V = mesh.vertices.astype(np.float64) @ R.T
    lo, hi = V[:, :2].min(0), V[:, :2].max(0)
    k = 0.9 * size / max(float((hi - lo).max()), 1e-9)
    centre = (lo + hi) / 2

    def project(P: np.ndarray) -> np.ndarray:
        return np.column_stack([(P[:, 0] - centre[0]) * k + size / 2, size / 2 - (P[:, 1] - centre[1]) * k])

    px = project(V)
    F = mesh.faces
    fn = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    fn /= np.maximum(np.linalg.norm(fn, axis=1, keepdims=True), 1e-12)
    light = np.array([0.3, 0.5, 0.8]) / np.linalg.norm([0.3, 0.5, 0.8])
    shade = 0.35 + 0.65 * np.clip(fn @ light, 0, 1)
    if mesh.uv is not None and mesh.texture is not None:
        tex = mesh.texture[..., :3]
        uv = mesh.uv[F].mean(axis=1)
        tu = np.clip((uv[:, 0] * tex.shape[1]).astype(int), 0, tex.shape[1] - 1)
        tv = np.clip((uv[:, 1] * tex.shape[0]).astype(int), 0, tex.shape[0] - 1)
        base = tex[tv, tu].astype(np.float64)
    else:
        base = np.full((len(F), 3), 200.0)
    colour = np.clip(base * shade[:, None], 0, 255).astype(np.uint8)
    img = np.empty((size, size, 3), np.uint8)
    img[:] = background
    visible = fn[:, 2] > 0
    order = np.argsort(V[F].mean(axis=1)[:, 2])
    for f in order[visible[order]]:
        cv2.fillConvexPoly(img, np.round(px[F[f]]).astype(np.int32), tuple(int(x) for x in colour[f]))
    if skeleton is not None:
        img = draw_skeleton(img, project(skeleton.rest_positions.astype(np.float64) @ R.T), skeleton,
                            radius=max(2, size // 170))
    return img


def draw_photo_frame(image: np.ndarray, sheet: np.ndarray | None, crop: tuple[int, int, int, int] | None,
                     left_out: Sequence[tuple[int, int, int, int]] = ()) -> np.ndarray:
    """(H, W, 3) overlay with what was used of a photo drawn on it (copy): the sheet found
    ((4, 2) corners, green), the crop (blue) and the marks left out (orange boxes)."""
    out = np.ascontiguousarray(image.copy())
    t = max(2, max(out.shape[:2]) // 300)
    if sheet is not None:
        cv2.polylines(out, [np.round(sheet).astype(np.int32)], True, (40, 200, 60), t, cv2.LINE_AA)
    if crop is not None:
        x, y, w, h = crop
        cv2.rectangle(out, (x, y), (x + w - 1, y + h - 1), (40, 110, 255), t)
    for x, y, w, h in left_out:
        cv2.rectangle(out, (x, y), (x + w - 1, y + h - 1), (255, 150, 0), max(1, t // 2))
    return out
