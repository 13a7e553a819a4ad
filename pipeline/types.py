"""The data model: meshes, skeletons, rigs and motion.

Conventions (glTF's): right-handed, +Y up, metres, the character faces +Z, ground plane y = 0.
Dimension glossary used in every docstring: T frames, J joints, V vertices, F faces, K morph
targets.

Containers hold numpy arrays (float32 / int64); the differentiable code in `kinematics` works on
torch tensors built from them. Every container validates itself on construction and raises
`InputError(code="invalid_rig" | "invalid_mesh")` naming the problem, because rigs and meshes come
from user uploads.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pipeline.errors import InputError

JOINT_LABELS = (
    "root", "spine", "neck", "head", "tail",
    "leg_upper", "leg_lower", "foot",
    "arm_upper", "arm_lower", "hand",
    "wing", "fin", "ear", "hair", "other",
)
SIDES = ("left", "right", "center")
MORPHOLOGIES = ("biped", "quadruped", "flying", "aquatic", "non-living")

# Range-of-motion limit (radians, on the axis-angle magnitude) per joint label. Spine-like joints
# are stiff (0.4 rad as in the paper), hinge-like limb joints loose (1.5 rad).
ROM_LIMITS: dict[str, float] = {
    "root": 0.6, "spine": 0.4, "neck": 0.6, "head": 0.6, "tail": 1.0,
    "leg_upper": 1.5, "leg_lower": 1.5, "foot": 0.8,
    "arm_upper": 2.2, "arm_lower": 1.5, "hand": 0.8,
    "wing": 1.5, "fin": 1.0, "ear": 1.0, "hair": 1.2, "other": 1.0,
}


def _finite(name: str, a: np.ndarray, code: str) -> None:
    if not np.all(np.isfinite(a)):
        raise InputError(code, f"{name} contains NaN or infinite values")


@dataclass
class Mesh:
    """A triangle mesh.

    vertices: (V, 3) float32; faces: (F, 3) int64 (counter-clockwise = outward);
    uv: (V, 2) float32 or None, glTF convention (origin top-left of the texture);
    texture: (H, W, 3|4) uint8 or None; colors: (V, 3|4) float32 in [0, 1] or None.
    """

    vertices: np.ndarray
    faces: np.ndarray
    uv: np.ndarray | None = None
    texture: np.ndarray | None = None
    colors: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.vertices = np.ascontiguousarray(self.vertices, dtype=np.float32)
        self.faces = np.ascontiguousarray(self.faces, dtype=np.int64)
        code = "invalid_mesh"
        if self.vertices.ndim != 2 or self.vertices.shape[1] != 3:
            raise InputError(code, f"vertices must be (V, 3), got {self.vertices.shape}")
        if self.faces.ndim != 2 or self.faces.shape[1] != 3:
            raise InputError(code, f"faces must be (F, 3), got {self.faces.shape}")
        if len(self.vertices) == 0 or len(self.faces) == 0:
            raise InputError(code, "mesh has no vertices or no faces")
        _finite("vertices", self.vertices, code)
        if self.faces.min() < 0 or self.faces.max() >= len(self.vertices):
            raise InputError(code, "face index out of range")
        V = len(self.vertices)
        if self.uv is not None:
            self.uv = np.ascontiguousarray(self.uv, dtype=np.float32)
            if self.uv.shape != (V, 2):
                raise InputError(code, f"uv must be ({V}, 2), got {self.uv.shape}")
            _finite("uv", self.uv, code)
        if self.texture is not None:
            self.texture = np.ascontiguousarray(self.texture, dtype=np.uint8)
            if self.texture.ndim != 3 or self.texture.shape[2] not in (3, 4):
                raise InputError(code, f"texture must be (H, W, 3|4), got {self.texture.shape}")
        if self.colors is not None:
            self.colors = np.ascontiguousarray(self.colors, dtype=np.float32)
            if self.colors.ndim != 2 or self.colors.shape[0] != V or self.colors.shape[1] not in (3, 4):
                raise InputError(code, f"colors must be ({V}, 3|4), got {self.colors.shape}")
            _finite("colors", self.colors, code)

    @property
    def height(self) -> float:
        """Extent along +Y (metres)."""
        return float(self.vertices[:, 1].max() - self.vertices[:, 1].min())

    def vertex_normals(self) -> np.ndarray:
        """(V, 3) float32 area-weighted unit normals."""
        v, f = self.vertices.astype(np.float64), self.faces
        fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])  # (F, 3), |fn| = 2·area
        n = np.zeros_like(v)
        for k in range(3):
            np.add.at(n, f[:, k], fn)
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
        return n.astype(np.float32)


@dataclass
class Skeleton:
    """A joint tree in topological order (``parents[j] < j``; the root is joint 0, parent -1).

    names: J unique strings; parents: (J,) int64; rest_positions: (J, 3) float32 world positions;
    labels: J entries of `JOINT_LABELS`; sides: J entries of `SIDES`.
    Derived: ``rest_offsets`` (J, 3), o_j = x_j − x_parent(j), and o_root = x_root.
    """

    names: list[str]
    parents: np.ndarray
    rest_positions: np.ndarray
    labels: list[str] = field(default_factory=list)
    sides: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        code = "invalid_rig"
        self.parents = np.asarray(self.parents, dtype=np.int64).reshape(-1)
        self.rest_positions = np.ascontiguousarray(self.rest_positions, dtype=np.float32)
        J = len(self.parents)
        if J == 0:
            raise InputError(code, "skeleton has no joints")
        if self.rest_positions.shape != (J, 3):
            raise InputError(code, f"rest_positions must be ({J}, 3), got {self.rest_positions.shape}")
        _finite("joint rest positions", self.rest_positions, code)
        self.names = [str(n) for n in self.names]
        if len(self.names) != J:
            raise InputError(code, f"{len(self.names)} joint names for {J} joints")
        if len(set(self.names)) != J:
            raise InputError(code, "joint names are not unique")
        if self.parents[0] != -1:
            raise InputError(code, "joint 0 must be the root (parent -1)")
        for j in range(1, J):
            if not 0 <= self.parents[j] < j:
                raise InputError(
                    code, f"joint {j} ({self.names[j]!r}) has parent {int(self.parents[j])}: "
                    "parents must come before children (topological order) and only joint 0 is a root")
        if not self.labels:
            self.labels = ["root"] + ["other"] * (J - 1)
        if not self.sides:
            self.sides = ["center"] * J
        if len(self.labels) != J or len(self.sides) != J:
            raise InputError(code, "labels and sides need one entry per joint")
        bad = [l for l in self.labels if l not in JOINT_LABELS]
        if bad:
            raise InputError(code, f"unknown joint label {bad[0]!r}; valid: {', '.join(JOINT_LABELS)}")
        bad = [s for s in self.sides if s not in SIDES]
        if bad:
            raise InputError(code, f"unknown joint side {bad[0]!r}; valid: {', '.join(SIDES)}")

    @property
    def num_joints(self) -> int:
        return len(self.parents)

    @property
    def rest_offsets(self) -> np.ndarray:
        """(J, 3) float32: o_j = x_j − x_parent(j); the root's offset is its position."""
        off = self.rest_positions.copy()
        off[1:] -= self.rest_positions[self.parents[1:]]
        return off

    def children(self, j: int) -> list[int]:
        return [int(c) for c in np.nonzero(self.parents == j)[0]]

    def depth(self) -> np.ndarray:
        """(J,) int64 number of bones between each joint and the root."""
        d = np.zeros(self.num_joints, dtype=np.int64)
        for j in range(1, self.num_joints):
            d[j] = d[self.parents[j]] + 1
        return d

    def rom_limits(self) -> np.ndarray:
        """(J,) float32 range-of-motion limit per joint, from its label."""
        return np.array([ROM_LIMITS[l] for l in self.labels], dtype=np.float32)

    def symmetric_pairs(self) -> list[tuple[int, int]]:
        """(left, right) joint pairs: same label and depth, mirrored names or mirrored positions."""
        pairs: list[tuple[int, int]] = []
        depth = self.depth()
        rights = [j for j in range(self.num_joints) if self.sides[j] == "right"]
        used: set[int] = set()
        for l in (j for j in range(self.num_joints) if self.sides[j] == "left"):
            mirror = self.rest_positions[l] * np.array([-1.0, 1.0, 1.0])
            cands = [r for r in rights if r not in used and self.labels[r] == self.labels[l]
                     and depth[r] == depth[l]]
            if not cands:
                continue
            r = min(cands, key=lambda r: float(np.linalg.norm(self.rest_positions[r] - mirror)))
            used.add(r)
            pairs.append((l, r))
        return pairs


def normalise_skin(indices: np.ndarray, weights: np.ndarray, num_joints: int,
                   code: str = "invalid_rig") -> tuple[np.ndarray, np.ndarray]:
    """Validate and renormalise sparse skinning weights.

    indices: (V, N) int, weights: (V, N) float with N ≥ 1. Returns top-4 (V, 4) int64 and
    (V, 4) float32 whose rows sum to 1. Negative or non-finite weights, out-of-range indices
    and all-zero rows raise `InputError`.
    """
    indices = np.asarray(indices, dtype=np.int64)
    weights = np.asarray(weights, dtype=np.float64)
    if indices.shape != weights.shape or indices.ndim != 2:
        raise InputError(code, f"skin indices {indices.shape} and weights {weights.shape} differ")
    if not np.all(np.isfinite(weights)):
        raise InputError(code, "skinning weights contain NaN or infinite values")
    if (weights < -1e-6).any():
        raise InputError(code, "skinning weights must be non-negative")
    weights = np.clip(weights, 0.0, None)
    used = weights > 0
    if (indices[used] < 0).any() or (indices[used] >= num_joints).any():
        raise InputError(code, "skin joint index out of range")
    indices = np.where(used, indices, 0)
    indices, weights = _merge_duplicate_influences(indices, weights)
    if indices.shape[1] > 4:  # keep the four largest influences
        order = np.argsort(-weights, axis=1, kind="stable")[:, :4]
        indices = np.take_along_axis(indices, order, 1)
        weights = np.take_along_axis(weights, order, 1)
    elif indices.shape[1] < 4:
        pad = 4 - indices.shape[1]
        indices = np.pad(indices, ((0, 0), (0, pad)))
        weights = np.pad(weights, ((0, 0), (0, pad)))
    total = weights.sum(1, keepdims=True)
    if (total <= 1e-8).any():
        raise InputError(code, f"{int((total <= 1e-8).sum())} vertices have no skinning weight")
    return np.ascontiguousarray(indices), (weights / total).astype(np.float32)


def _merge_duplicate_influences(indices: np.ndarray, weights: np.ndarray
                                ) -> tuple[np.ndarray, np.ndarray]:
    """Sum the weights of a joint listed twice in one row; the spare slot gets weight 0.

    indices, weights: (V, N). Rows are sorted by joint index first so duplicates are adjacent.
    """
    order = np.argsort(indices, axis=1, kind="stable")
    indices = np.take_along_axis(indices, order, 1).copy()
    weights = np.take_along_axis(weights, order, 1).copy()
    for k in range(1, indices.shape[1]):
        dup = (indices[:, k] == indices[:, k - 1]) & (weights[:, k - 1] > 0) & (weights[:, k] > 0)
        weights[dup, k - 1] += weights[dup, k]
        weights[dup, k] = 0.0
        # carry the merged weight forward so a triple is merged into one slot as well
        swap = dup
        weights[swap, k], weights[swap, k - 1] = weights[swap, k - 1], 0.0
    indices = np.where(weights > 0, indices, 0)
    return indices, weights


@dataclass
class Rig:
    """A skinned character: mesh + skeleton + sparse top-4 weights + inverse bind matrices.

    skin_indices: (V, 4) int64; skin_weights: (V, 4) float32, rows sum to 1;
    inverse_bind: (J, 4, 4) float32, B_j = (G_j^rest)^-1. Defaults to translation by −x_j,
    the bind pose of our FK at zero rotation.
    """

    mesh: Mesh
    skeleton: Skeleton
    skin_indices: np.ndarray
    skin_weights: np.ndarray
    inverse_bind: np.ndarray | None = None
    morphology: str = "biped"
    morphology_confidence: float = 0.0

    def __post_init__(self) -> None:
        code = "invalid_rig"
        V, J = len(self.mesh.vertices), self.skeleton.num_joints
        self.skin_indices, self.skin_weights = normalise_skin(
            self.skin_indices, self.skin_weights, J, code)
        if len(self.skin_indices) != V:
            raise InputError(code, f"{len(self.skin_indices)} skin rows for {V} vertices")
        if self.inverse_bind is None:
            self.inverse_bind = rest_inverse_bind(self.skeleton.rest_positions)
        self.inverse_bind = np.ascontiguousarray(self.inverse_bind, dtype=np.float32)
        if self.inverse_bind.shape != (J, 4, 4):
            raise InputError(code, f"inverse_bind must be ({J}, 4, 4), got {self.inverse_bind.shape}")
        _finite("inverse bind matrices", self.inverse_bind, code)
        if self.morphology not in MORPHOLOGIES:
            raise InputError(code, f"unknown morphology {self.morphology!r}")

    def joint_girth(self) -> np.ndarray:
        """(J,) float64 distance from each rest joint to the nearest mesh vertex: the body's
        local half-thickness, since drawn rigs put their joints on the medial axis. A joint
        inside a blob (a tree's crown) has a large girth, one in a stalk or a tail a small one."""
        return joint_radius_from_mesh(self.skeleton.rest_positions, self.mesh.vertices)

    def dense_weights(self) -> np.ndarray:
        """(V, J) float32 skinning weight matrix."""
        V = len(self.skin_indices)
        W = np.zeros((V, self.skeleton.num_joints), dtype=np.float32)
        np.add.at(W, (np.repeat(np.arange(V), 4), self.skin_indices.reshape(-1)),
                  self.skin_weights.reshape(-1))
        return W


def joint_radius_from_mesh(positions: np.ndarray, vertices: np.ndarray) -> np.ndarray:
    """(J, 3) joints, (V, 3) surface vertices → (J,) float64 distance to the nearest vertex."""
    from scipy.spatial import cKDTree  # noqa: PLC0415

    return cKDTree(np.asarray(vertices, np.float64)).query(np.asarray(positions, np.float64))[0]


def rest_inverse_bind(rest_positions: np.ndarray) -> np.ndarray:
    """(J, 3) joint positions → (J, 4, 4) inverse bind matrices translating by −x_j."""
    J = len(rest_positions)
    B = np.tile(np.eye(4, dtype=np.float32), (J, 1, 1))
    B[:, :3, 3] = -np.asarray(rest_positions, dtype=np.float32)
    return B


@dataclass
class MotionParams:
    """Skeletal motion over T frames.

    rot: (T, J, 3) float32 axis-angle of each joint relative to its parent;
    root: (T, 3) float32 global root translation; offsets: (T, J, 3) float32 local offsets δ.
    """

    rot: np.ndarray
    root: np.ndarray
    offsets: np.ndarray

    def __post_init__(self) -> None:
        self.rot = np.ascontiguousarray(self.rot, dtype=np.float32)
        self.root = np.ascontiguousarray(self.root, dtype=np.float32)
        self.offsets = np.ascontiguousarray(self.offsets, dtype=np.float32)
        T, J = self.rot.shape[:2] if self.rot.ndim == 3 else (0, 0)
        if self.rot.ndim != 3 or self.rot.shape[2] != 3:
            raise InputError("invalid_rig", f"rot must be (T, J, 3), got {self.rot.shape}")
        if self.root.shape != (T, 3) or self.offsets.shape != (T, J, 3):
            raise InputError("invalid_rig", f"root {self.root.shape} / offsets {self.offsets.shape} "
                             f"do not match rot {self.rot.shape}")
        for name in ("rot", "root", "offsets"):
            _finite(name, getattr(self, name), "invalid_rig")

    @property
    def num_frames(self) -> int:
        return self.rot.shape[0]

    @classmethod
    def rest(cls, frames: int, joints: int) -> "MotionParams":
        return cls(np.zeros((frames, joints, 3)), np.zeros((frames, 3)), np.zeros((frames, joints, 3)))

    def save_npz(self, path) -> None:
        np.savez(path, rot=self.rot, root=self.root, offsets=self.offsets)

    @classmethod
    def load_npz(cls, path) -> "MotionParams":
        with np.load(path) as z:
            return cls(z["rot"], z["root"], z["offsets"])


@dataclass
class SecondaryMotion:
    """Secondary (spring–mass) motion on top of skinning.

    vertex_ids: (D,) int64 dynamic vertices; residuals: (T, D, 3) float32 displacement added to
    the skinned position of each dynamic vertex at each frame.
    """

    vertex_ids: np.ndarray
    residuals: np.ndarray

    def __post_init__(self) -> None:
        self.vertex_ids = np.asarray(self.vertex_ids, dtype=np.int64).reshape(-1)
        self.residuals = np.ascontiguousarray(self.residuals, dtype=np.float32)
        if self.residuals.ndim != 3 or self.residuals.shape[1:] != (len(self.vertex_ids), 3):
            raise InputError("invalid_rig", f"residuals {self.residuals.shape} do not match "
                             f"{len(self.vertex_ids)} dynamic vertices")

    @classmethod
    def empty(cls, frames: int) -> "SecondaryMotion":
        return cls(np.zeros(0, np.int64), np.zeros((frames, 0, 3), np.float32))


@dataclass
class Animation:
    """A rig in motion, sampled at ``fps``: what the exporter writes and the previewer draws."""

    rig: Rig
    motion: MotionParams
    fps: float
    secondary: SecondaryMotion | None = None
    name: str = "animation"

    def __post_init__(self) -> None:
        if self.motion.rot.shape[1] != self.rig.skeleton.num_joints:
            raise InputError("invalid_rig", "motion joint count differs from the skeleton's")
        if not (0 < self.fps <= 240):
            raise InputError("invalid_options", f"fps must be in (0, 240], got {self.fps}")

    @property
    def num_frames(self) -> int:
        return self.motion.num_frames

    @property
    def duration(self) -> float:
        """Seconds from the first to the last key."""
        return (self.num_frames - 1) / self.fps
