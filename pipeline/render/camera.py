"""Perspective look-at cameras, view presets and automatic framing of a whole motion.

Camera space is OpenGL's: the camera looks down −Z, +X is right, +Y is up. Pixels: x right,
y down, pixel (i, j) covers [j, j+1) × [i, i+1) with its centre at (j + ½, i + ½).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from pipeline.errors import InputError

VIEWS = ("auto", "front", "three_quarter", "side", "orbit")

# (azimuth, elevation) in degrees; azimuth 0 looks at the character's front (camera on +Z),
# 90 at its left side (camera on +X). A slight elevation keeps the ground plane in view.
VIEW_ANGLES = {"front": (0.0, 12.0), "three_quarter": (35.0, 16.0), "side": (90.0, 10.0)}


@dataclass(frozen=True)
class Cameras:
    """A batch of pinhole cameras.

    world_to_view: (N, K, 4, 4) with N = 1 (the same K views at every frame) or N = T (one set
    of K views per frame, e.g. an orbit); eye: (N, K, 3) camera centres; fov_y: vertical field
    of view in radians; aspect = width / height.
    """

    world_to_view: torch.Tensor
    eye: torch.Tensor
    fov_y: float
    aspect: float = 1.0
    near: float = 1e-3

    @property
    def num_views(self) -> int:
        return self.world_to_view.shape[1]

    @property
    def focal(self) -> tuple[float, float]:
        """NDC focal lengths (f_x, f_y): ndc = f · x_view / −z_view."""
        fy = 1.0 / math.tan(self.fov_y / 2)
        return fy / self.aspect, fy

    def to(self, device: torch.device | str, dtype: torch.dtype = torch.float32) -> "Cameras":
        return Cameras(self.world_to_view.to(device, dtype), self.eye.to(device, dtype),
                       self.fov_y, self.aspect, self.near)

    def for_frames(self, frames: int) -> torch.Tensor:
        """(T, K, 4, 4) view matrices, broadcasting a single set over T frames."""
        if self.world_to_view.shape[0] not in (1, frames):
            raise ValueError(f"cameras hold {self.world_to_view.shape[0]} frames, need 1 or {frames}")
        return self.world_to_view.expand(frames, -1, -1, -1)

    def eyes_for_frames(self, frames: int) -> torch.Tensor:
        """(T, K, 3) camera centres."""
        return self.eye.expand(frames, -1, -1)


def look_at(eye: torch.Tensor, target: torch.Tensor, up: torch.Tensor | None = None) -> torch.Tensor:
    """World→view matrices. eye, target: (..., 3); up: (3,) default +Y. Returns (..., 4, 4)."""
    if up is None:
        up = torch.tensor([0.0, 1.0, 0.0], dtype=eye.dtype, device=eye.device)
    forward = torch.nn.functional.normalize(target - eye, dim=-1)
    right = torch.linalg.cross(forward, up.expand_as(forward), dim=-1)
    # Looking straight up or down: any horizontal right vector will do.
    degenerate = right.norm(dim=-1, keepdim=True) < 1e-6
    right = torch.where(degenerate, torch.tensor([1.0, 0.0, 0.0], dtype=eye.dtype, device=eye.device), right)
    right = torch.nn.functional.normalize(right, dim=-1)
    true_up = torch.linalg.cross(right, forward, dim=-1)
    R = torch.stack([right, true_up, -forward], dim=-2)               # (..., 3, 3) rows = axes
    M = torch.zeros(eye.shape[:-1] + (4, 4), dtype=eye.dtype, device=eye.device)
    M[..., :3, :3] = R
    M[..., :3, 3] = -(R @ eye.unsqueeze(-1)).squeeze(-1)
    M[..., 3, 3] = 1.0
    return M


def direction(azimuth_deg: torch.Tensor, elevation_deg: torch.Tensor) -> torch.Tensor:
    """Unit vectors from the target towards the camera. (...) degrees → (..., 3)."""
    az, el = torch.deg2rad(azimuth_deg), torch.deg2rad(elevation_deg)
    return torch.stack([torch.sin(az) * torch.cos(el), torch.sin(el), torch.cos(az) * torch.cos(el)], -1)


# An inflated drawing is thin along its drawing's normal. When that normal is horizontal and
# across the body (a profile drawing turned to face +Z), "auto" looks mostly from the side so
# the person sees the drawing they made; otherwise it uses the three-quarter view.
_PROFILE_THINNESS = 0.6
_PROFILE_VIEW = (65.0, 14.0)


def auto_angles(vertices: torch.Tensor, facing=None) -> tuple[float, float]:
    """(azimuth, elevation) in degrees for the "auto" view of a motion.

    vertices: (T, V, 3); facing: optional (3,) normal of the drawing's front face (which side of
    a turned profile shows the drawing the right way round); without it the +X side is used.
    """
    rest = vertices[0].to(torch.float64)
    extent = rest.amax(0) - rest.amin(0)
    if float(extent[0]) < _PROFILE_THINNESS * float(extent[2]):
        side = -1.0 if facing is not None and float(facing[0]) < 0 else 1.0
        return side * _PROFILE_VIEW[0], _PROFILE_VIEW[1]
    return VIEW_ANGLES["three_quarter"]


def preset_angles(view: str, frames: int) -> tuple[torch.Tensor, torch.Tensor]:
    """(azimuth, elevation) in degrees, each (N, 1): N = 1 for fixed views, N = T for the orbit.

    The orbit turns once around over the clip and ends where it began (frame T−1 = frame 0), so a
    looping video loops the camera too.
    """
    if view == "orbit":
        s = torch.arange(frames, dtype=torch.float64) / max(frames - 1, 1)
        az = VIEW_ANGLES["three_quarter"][0] + 360.0 * s
        return az[:, None], torch.full((frames, 1), 18.0, dtype=torch.float64)
    if view not in VIEW_ANGLES:
        raise InputError("invalid_options", f"unknown view {view!r}; valid: {', '.join(VIEWS)}",
                         field="render.view")
    azimuth, elevation = VIEW_ANGLES[view]
    return torch.tensor([[azimuth]], dtype=torch.float64), torch.tensor([[elevation]], dtype=torch.float64)


def motion_bounds(vertices: torch.Tensor, include_ground: bool = True) -> torch.Tensor:
    """Axis-aligned box around every vertex of every frame. vertices: (T, V, 3) → (2, 3) [min, max].

    With ``include_ground`` the box reaches down to y = 0 so the ground contact is framed too.
    """
    v = vertices.detach()
    # Per frame first: one long column-wise reduction over T·V rows is several times slower.
    lo, hi = (v.amin(1).amin(0), v.amax(1).amax(0)) if v.dim() == 3 else (v.amin(0), v.amax(0))
    if include_ground:
        lo = lo.clone()
        lo[1] = torch.minimum(lo[1], torch.zeros((), dtype=lo.dtype, device=lo.device))
    return torch.stack([lo, hi])


def fit_distance(points: torch.Tensor, target: torch.Tensor, dirs: torch.Tensor, fov_y: float,
                 aspect: float = 1.0, fill: float = 0.85) -> torch.Tensor:
    """Smallest camera distance so every point projects within ``fill`` of the half-frame.

    points: (..., P, 3) and target: (..., 3), batched alike (e.g. one set per frame); dirs:
    (..., 3) unit target→camera. Returns the broadcast batch shape (...,) of distances.
    A point q (relative to the target) at lateral offsets x, y and depth offset z (along the
    viewing direction) needs |x|·f_x ≤ fill·(dist + z), i.e. dist ≥ |x|·f_x/fill − z; same for y.
    """
    fy = 1.0 / math.tan(fov_y / 2)
    fx = fy / aspect
    fwd = -dirs
    up = torch.tensor([0.0, 1.0, 0.0], dtype=dirs.dtype, device=dirs.device).expand_as(fwd)
    right = torch.nn.functional.normalize(torch.linalg.cross(fwd, up, dim=-1), dim=-1)
    cam_up = torch.linalg.cross(right, fwd, dim=-1)
    q = (points - target[..., None, :]).to(dirs.dtype)                    # (..., P, 3)
    # One matmul for the three offsets (an einsum per axis is many times slower on a CPU).
    xyz = q @ torch.stack([right, cam_up, fwd], -1)                       # (..., P, 3)
    x, y, z = xyz.unbind(-1)
    need = torch.maximum(x.abs() * fx / fill - z, y.abs() * fy / fill - z).amax(-1)
    # Never closer than just in front of the nearest point.
    clear = (-z).amax(-1) + 0.1 * q.norm(dim=-1).amax(-1) + 1e-3
    return torch.maximum(need, clear)


def _framing_points(vertices: torch.Tensor, limit: int = 100_000) -> torch.Tensor:
    """Up to ``limit`` vertices of the whole motion plus the box's ground corners. (P, 3)."""
    pts = vertices.detach().reshape(-1, 3)
    if len(pts) > limit:
        pts = pts[torch.linspace(0, len(pts) - 1, limit).long()]
    pts = pts.to(torch.float64).cpu()                   # after the subsample: the same values, cheaper
    return torch.cat([pts, _ground_corners(pts.amin(0), pts.amax(0))])


def _ground_corners(lo: torch.Tensor, hi: torch.Tensor) -> torch.Tensor:
    """The four corners on y = 0 under boxes [lo, hi]: (..., 3) each → (..., 4, 3)."""
    x = torch.stack([lo[..., 0], lo[..., 0], hi[..., 0], hi[..., 0]], -1)
    z = torch.stack([lo[..., 2], hi[..., 2], lo[..., 2], hi[..., 2]], -1)
    return torch.stack([x, torch.zeros_like(x), z], -1)


def frame_cameras(vertices: torch.Tensor, view: str = "three_quarter", *, fov_y_deg: float = 35.0,
                  aspect: float = 1.0, fill: float = 0.85, facing=None) -> Cameras:
    """One preset view framed on the whole motion. vertices: (T, V, 3) → Cameras (N, 1).

    The distance is fixed over the clip (computed for the worst frame/azimuth), so the camera
    never zooms and the character never leaves the frame.
    """
    T = vertices.shape[0]
    if view == "auto":
        a, e = auto_angles(vertices, facing)
        if _travels(vertices):
            return follow_cameras(vertices, a, e, fov_y_deg=fov_y_deg, aspect=aspect, fill=fill)
        az, el = torch.tensor([[a]], dtype=torch.float64), torch.tensor([[e]], dtype=torch.float64)
    else:
        az, el = preset_angles(view, T)
    return orbit_cameras(vertices, az, el, fov_y_deg=fov_y_deg, aspect=aspect, fill=fill)


# "auto" follows a character whose path is longer than this many of its own sizes, so a
# running dog stays big in the frame instead of crossing a wide, fixed shot.
_FOLLOW_TRAVEL = 0.75


def _centres(vertices: torch.Tensor) -> torch.Tensor:
    """(T, 3) centre of each frame's bounding box. vertices: (T, V, 3)."""
    v = vertices.detach()
    # Reduced in the vertices' own precision, then widened: the same values as widening first.
    return 0.5 * (v.amin(1).to(torch.float64).cpu() + v.amax(1).to(torch.float64).cpu())


def _travels(vertices: torch.Tensor) -> bool:
    c = _centres(vertices)[:, [0, 2]]
    path = float((c.amax(0) - c.amin(0)).norm())
    v = vertices[0].detach().to(torch.float64).cpu()
    size = float((v.amax(0) - v.amin(0)).norm())
    return path > _FOLLOW_TRAVEL * max(size, 1e-9)


def follow_cameras(vertices: torch.Tensor, azimuth_deg: float, elevation_deg: float, *,
                   fov_y_deg: float = 35.0, aspect: float = 1.0, fill: float = 0.85,
                   per_frame_points: int = 4000) -> Cameras:
    """One view per frame that tracks the character horizontally. vertices: (T, V, 3) →
    Cameras (T, 1).

    The target follows each frame's box centre in x and z (smoothed over a few frames, no
    vertical bob); the distance is the largest any frame needs, so the character never leaves
    the frame and the camera never zooms.
    """
    v = vertices.detach().cpu()                 # widened to float64 only once reduced or subsampled
    c = _centres(v)
    kernel = torch.ones(1, 1, 5, dtype=torch.float64) / 5
    padded = torch.nn.functional.pad(c.T[:, None], (2, 2), mode="replicate")   # (3, 1, T+4)
    smooth = torch.nn.functional.conv1d(padded, kernel)[:, 0].T                # (T, 3)
    lo_y = min(float(v[..., 1].min()), 0.0)
    target = smooth.clone()
    target[:, 1] = 0.5 * (lo_y + float(v[..., 1].max()))
    d = direction(torch.tensor(azimuth_deg, dtype=torch.float64),
                  torch.tensor(elevation_deg, dtype=torch.float64))            # (3,)
    idx = torch.linspace(0, v.shape[1] - 1, min(per_frame_points, v.shape[1])).long()
    fov = math.radians(fov_y_deg)
    # Each frame's points around its own target, 32 frames at a time ((32, P + 4, 3) in float64,
    # whose temporaries would be some 100 MB for a whole 240-frame clip) → the farthest need.
    lo, hi = v.amin(1).to(torch.float64), v.amax(1).to(torch.float64)        # (T, 3)
    dist = torch.stack([
        fit_distance(torch.cat([v[t:t + 32, idx].to(torch.float64), _ground_corners(lo[t:t + 32], hi[t:t + 32])], 1),
                     target[t:t + 32], d, fov, aspect, fill).amax()
        for t in range(0, len(v), 32)]).amax()
    eye = target + d * dist                                                    # (T, 3)
    M = look_at(eye, target)                                                   # (T, 4, 4)
    dev, dt = vertices.device, vertices.dtype if vertices.dtype.is_floating_point else torch.float32
    return Cameras(M[:, None].to(dev, dt), eye[:, None].to(dev, dt), fov, aspect)


def orbit_cameras(vertices: torch.Tensor, azimuth_deg: torch.Tensor, elevation_deg: torch.Tensor,
                  *, fov_y_deg: float = 35.0, aspect: float = 1.0, fill: float = 0.85) -> Cameras:
    """K batched views (e.g. the K views a metric needs) framed on the whole motion.

    vertices: (T, V, 3); azimuth_deg, elevation_deg: (N, K) or (K,) degrees → Cameras (N, K).
    """
    az = torch.as_tensor(azimuth_deg, dtype=torch.float64)
    el = torch.as_tensor(elevation_deg, dtype=torch.float64)
    if az.dim() == 1:
        az, el = az[None], el[None]
    pts = _framing_points(vertices)
    dirs = direction(az, el)                                            # (N, K, 3)
    fov = math.radians(fov_y_deg)
    target = motion_bounds(vertices).to(torch.float64).cpu().mean(0).expand_as(dirs).clone()
    if dirs.shape[0] == 1:
        # Fixed views: re-centre each view on its projected extent, then refit the distance.
        for _ in range(2):
            dist = torch.stack([fit_distance(pts, target[0, k], dirs[0, k], fov, aspect, fill)
                                for k in range(dirs.shape[1])])[None]
            target = _recentre(pts, target, target + dirs * dist[..., None], fov, aspect)
    dist = torch.stack([fit_distance(pts, target[n, k], dirs[n, k], fov, aspect, fill)
                        for n in range(dirs.shape[0]) for k in range(dirs.shape[1])]).amax()
    eye = target + dirs * dist
    M = look_at(eye, target)
    dev, dt = vertices.device, vertices.dtype if vertices.dtype.is_floating_point else torch.float32
    return Cameras(M.to(dev, dt), eye.to(dev, dt), fov, aspect)


def _recentre(points: torch.Tensor, target: torch.Tensor, eye: torch.Tensor, fov_y: float,
              aspect: float) -> torch.Tensor:
    """Move each (1, K) target sideways so the points' projected box is centred in the frame."""
    fy = 1.0 / math.tan(fov_y / 2)
    fx = fy / aspect
    M = look_at(eye, target)                                            # (1, K, 4, 4)
    pv = points @ M[..., :3, :3].transpose(-1, -2) + M[..., None, :3, 3]      # (1, K, P, 3)
    depth = (-pv[..., 2]).clamp(min=1e-6)
    nx, ny = fx * pv[..., 0] / depth, fy * pv[..., 1] / depth
    cx = (nx.amax(-1) + nx.amin(-1)) / 2
    cy = (ny.amax(-1) + ny.amin(-1)) / 2
    dist = (eye - target).norm(dim=-1)
    right, up = M[..., 0, :3], M[..., 1, :3]
    return target + right * (cx * dist / fx)[..., None] + up * (cy * dist / fy)[..., None]


def project(points: torch.Tensor, world_to_view: torch.Tensor, cameras: Cameras,
            height: int, width: int) -> torch.Tensor:
    """World points to pixel coordinates and view depth.

    points: (T, V, 3); world_to_view: (T, K, 4, 4). Returns (T, K, V, 3) = (x_pix, y_pix, w)
    with w = −z_view > 0 in front of the camera. Differentiable.
    """
    R, t = world_to_view[..., :3, :3], world_to_view[..., :3, 3]
    pv = torch.einsum("tkij,tvj->tkvi", R, points) + t[:, :, None, :]
    w = -pv[..., 2]
    fx, fy = cameras.focal
    safe = torch.where(w.abs() < 1e-9, torch.full_like(w, 1e-9), w)
    x = (fx * pv[..., 0] / safe + 1.0) * (0.5 * width)
    y = (1.0 - fy * pv[..., 1] / safe) * (0.5 * height)
    return torch.stack([x, y, w], dim=-1)


def pixel_rays(world_to_view: torch.Tensor, cameras: Cameras, height: int, width: int) -> torch.Tensor:
    """World-space unit ray directions through pixel centres. (N, K, 4, 4) → (N, K, H, W, 3)."""
    fx, fy = cameras.focal
    dev, dt = world_to_view.device, world_to_view.dtype
    xs = ((torch.arange(width, device=dev, dtype=dt) + 0.5) / width * 2 - 1) / fx
    ys = (1 - (torch.arange(height, device=dev, dtype=dt) + 0.5) / height * 2) / fy
    d_view = torch.stack(torch.broadcast_tensors(xs[None, :], ys[:, None],
                                                 -torch.ones((), device=dev, dtype=dt)), -1)  # (H, W, 3)
    # Normalised before the rotation, which keeps lengths: once per image, not once per view.
    d_view = d_view * torch.rsqrt((d_view * d_view).sum(-1, keepdim=True))
    R = world_to_view[..., :3, :3]
    return d_view @ R[..., None, :, :]                                  # R^T · d_view per pixel
