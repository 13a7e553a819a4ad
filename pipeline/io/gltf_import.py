"""The GLB / glTF 2.0 reader (with or without a skin), used by `pipeline.io.inputs.load_asset`.

Uploads are hostile until proven otherwise, so this is our own small parser with bounds checks on
every read: a truncated buffer, an index out of range or a NaN coordinate is
`InputError("invalid_mesh")`, an external or non-``data:`` URI is `unsupported_format` (nothing is
ever read from the filesystem or the network on behalf of a file), and element counts are
checked against `InputLimits` *before* arrays are decoded (`mesh_too_large`).

Skinned files are converted to this project's rig convention: joint frames axis-aligned at rest,
B_j = T(−x_j). Any animation in the file is re-expressed exactly in that convention (joint
rotations relative to the rest frame, root translation, and offsets δ for translated joints), so
evaluating it with our FK/LBS reproduces the file's own skinned motion.
"""

from __future__ import annotations

import base64
import io
import json
import logging
import re
import struct
from dataclasses import dataclass

import numpy as np
import torch
from PIL import Image

from pipeline.errors import InputError
from pipeline.io.limits import InputLimits, check_mesh_budget
from pipeline.io.png import remember_decoded_png
from pipeline.kinematics import matrix_to_axis_angle
from pipeline.types import MORPHOLOGIES, Mesh, MotionParams, Rig, SecondaryMotion, Skeleton

_COMPONENTS = {5120: ("i1", 1), 5121: ("u1", 1), 5122: ("<i2", 2), 5123: ("<u2", 2),
               5125: ("<u4", 4), 5126: ("<f4", 4)}
_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
_NORMALIZE = {5120: 127.0, 5121: 255.0, 5122: 32767.0, 5123: 65535.0}
# Numbers a file may make us decode, per vertex the limits allow: positions, UVs, colours, joints
# and weights (≈ 16) and up to 64 morph targets of 3 (192), with room to spare. An accessor
# without a bufferView is zeros of any declared size, so the sum is what bounds the memory a
# hostile file can claim; triangle indices (3 per face) come on top.
_NUMBERS_PER_VERTEX = 256
log = logging.getLogger(__name__)


@dataclass
class LoadedAsset:
    """What an uploaded file contained. ``rig`` is None for static meshes; ``motion`` (and
    ``secondary``, from morph-target animation) only when the file has an animation."""

    mesh: Mesh
    rig: Rig | None = None
    motion: MotionParams | None = None
    fps: float | None = None
    secondary: SecondaryMotion | None = None
    format: str = ""


def read_gltf(data: bytes, fmt: str, limits: InputLimits) -> LoadedAsset:
    """A GLB (``fmt="glb"``) or a glTF JSON document with ``data:`` buffers → `LoadedAsset`.

    The document is the client's: a value of the wrong type anywhere in it is answered as
    ``invalid_mesh`` like every other malformed file, whichever check meets it first.
    """
    try:
        return _GltfReader(data, fmt, limits).read()
    except InputError as exc:
        exc.field = exc.field or "mesh"
        raise
    except (TypeError, ValueError, KeyError, AttributeError, IndexError, OverflowError,
            RecursionError, struct.error, np.linalg.LinAlgError) as exc:
        log.info("malformed glTF upload: %s: %s", type(exc).__name__, exc)
        raise InputError("invalid_mesh", f"the glTF file is malformed ({type(exc).__name__})",
                         field="mesh") from None


# ----------------------------------------------------------------------------- glTF


def _trs_matrix(node: dict) -> np.ndarray:
    """A node's local 4×4 transform (float64) from ``matrix`` or T·R·S."""
    if "matrix" in node:
        m = np.asarray(node["matrix"], dtype=np.float64)
        if m.shape != (16,):
            raise InputError("invalid_mesh", "node matrix must have 16 numbers")
        return m.reshape(4, 4).T                               # stored column-major
    M = np.eye(4)
    t = np.asarray(node.get("translation", [0, 0, 0]), dtype=np.float64)
    q = np.asarray(node.get("rotation", [0, 0, 0, 1]), dtype=np.float64)
    s = np.asarray(node.get("scale", [1, 1, 1]), dtype=np.float64)
    if t.shape != (3,) or q.shape != (4,) or s.shape != (3,):
        raise InputError("invalid_mesh", "malformed node translation/rotation/scale")
    M[:3, :3] = _quat_to_matrix(q) * s[None, :]
    M[:3, 3] = t
    return M


def _quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """(..., 4) quaternions (x, y, z, w) → (..., 3, 3), normalised first."""
    q = q / np.maximum(np.linalg.norm(q, axis=-1, keepdims=True), 1e-12)
    x, y, z, w = np.moveaxis(q, -1, 0)
    return np.stack([
        1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
        2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
        2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y),
    ], -1).reshape(*q.shape[:-1], 3, 3)


def _orthonormal(R: np.ndarray) -> np.ndarray:
    """Nearest rotation to each (..., 3, 3) matrix (removes scale and shear)."""
    U, _, Vt = np.linalg.svd(R)
    D = np.sign(np.linalg.det(U @ Vt))
    U[..., :, -1] *= D[..., None]
    return U @ Vt


class _GltfReader:
    def __init__(self, data: bytes, fmt: str, limits: InputLimits):
        self.limits = limits
        self.bin: bytes | None = None
        try:
            if fmt == "glb":
                self.doc = self._parse_glb(data)
            else:
                self.doc = json.loads(data.decode("utf-8-sig"))
        except InputError:
            raise
        except (UnicodeDecodeError, json.JSONDecodeError, struct.error) as exc:
            raise InputError("invalid_mesh", f"malformed glTF: {exc}") from None
        asset = self.doc.get("asset") if isinstance(self.doc, dict) else None
        if not isinstance(asset, dict):
            raise InputError("invalid_mesh", "the glTF JSON has no `asset` object")
        if str(asset.get("version", "")).split(".")[0] != "2":
            raise InputError("unsupported_format", "only glTF 2.0 is supported")
        self._check_uris()
        self._buffers: dict[int, bytes] = {}
        self._numbers_left = _NUMBERS_PER_VERTEX * limits.max_vertices + 3 * limits.max_faces

    # -- container

    def _parse_glb(self, data: bytes) -> dict:
        if len(data) < 20:
            raise InputError("invalid_mesh", "GLB is truncated")
        magic, version, length = struct.unpack_from("<4sII", data, 0)
        if version != 2:
            raise InputError("unsupported_format", f"GLB version {version} is not supported")
        if length > len(data):
            raise InputError("invalid_mesh", "GLB is truncated (header length beyond the file)")
        pos, doc = 12, None
        while pos + 8 <= length:
            clen, ctype = struct.unpack_from("<I4s", data, pos)
            pos += 8
            if pos + clen > length:
                raise InputError("invalid_mesh", "GLB chunk runs past the end of the file")
            chunk = data[pos:pos + clen]
            if ctype == b"JSON" and doc is None:
                doc = json.loads(chunk.decode("utf-8"))
            elif ctype == b"BIN\x00" and self.bin is None:
                self.bin = chunk
            pos += clen + (-clen % 4)
        if doc is None:
            raise InputError("invalid_mesh", "GLB has no JSON chunk")
        return doc

    def _check_uris(self) -> None:
        for kind in ("buffers", "images"):
            for item in self.doc.get(kind, []) or []:
                uri = item.get("uri") if isinstance(item, dict) else None
                if uri is not None and not str(uri).startswith("data:"):
                    raise InputError("unsupported_format",
                                     f"{kind[:-1]} refers to an external file ({str(uri)[:60]!r}); "
                                     "upload a self-contained GLB or a glTF with data: URIs")

    def _list(self, key: str) -> list:
        v = self.doc.get(key, [])
        if not isinstance(v, list):
            raise InputError("invalid_mesh", f"{key} must be a list")
        return v

    def _get(self, key: str, index) -> dict:
        items = self._list(key)
        if not isinstance(index, int) or not 0 <= index < len(items) or not isinstance(items[index], dict):
            raise InputError("invalid_mesh", f"{key}[{index}] does not exist")
        return items[index]

    def _buffer(self, index: int) -> bytes:
        if index not in self._buffers:
            buf = self._get("buffers", index)
            uri = buf.get("uri")
            if uri is None:
                if index != 0 or self.bin is None:
                    raise InputError("invalid_mesh", f"buffer {index} has no data")
                data = self.bin
            else:
                try:
                    data = base64.b64decode(uri.split(",", 1)[1], validate=False)
                except (IndexError, ValueError):
                    raise InputError("invalid_mesh", f"buffer {index} has a malformed data: URI") from None
            if len(data) < int(buf.get("byteLength", 0)):
                raise InputError("invalid_mesh", f"buffer {index} is truncated")
            self._buffers[index] = data
        return self._buffers[index]

    def _view_bytes(self, index: int) -> tuple[bytes, int, int | None]:
        view = self._get("bufferViews", index)
        data = self._buffer(view.get("buffer", -1))
        off, length = int(view.get("byteOffset", 0)), int(view.get("byteLength", -1))
        if off < 0 or length < 0 or off + length > len(data):
            raise InputError("invalid_mesh", f"bufferView {index} runs past its buffer")
        return data, off, view.get("byteStride")

    def accessor(self, index: int) -> np.ndarray:
        """Decode accessor ``index`` → (count, width) float64 or int64 array."""
        acc = self._get("accessors", index)
        comp, kind, count = acc.get("componentType"), acc.get("type"), acc.get("count", -1)
        if comp not in _COMPONENTS or kind not in _WIDTH or not isinstance(count, int) or count < 0:
            raise InputError("invalid_mesh", f"accessor {index} is malformed")
        dtype, size = _COMPONENTS[comp]
        width = _WIDTH[kind]
        self._claim(count * width, f"accessor {index}")
        if "bufferView" in acc:
            data, off, stride = self._view_bytes(acc["bufferView"])
            off += int(acc.get("byteOffset", 0))
            elem = size * width
            stride = int(stride or elem)
            if count and (stride < elem or off + stride * (count - 1) + elem > len(data)):
                raise InputError("invalid_mesh", f"accessor {index} reads past its buffer")
            raw = np.frombuffer(data, dtype=np.uint8, count=stride * (count - 1) + elem if count else 0,
                                offset=off) if count else np.zeros(0, np.uint8)
            if count:
                rows = np.lib.stride_tricks.as_strided(raw, (count, elem), (stride, 1))
                arr = np.ascontiguousarray(rows).view(dtype).reshape(count, width)
            else:
                arr = np.zeros((0, width), dtype)
        else:
            arr = np.zeros((count, width), dtype)
        arr = arr.astype(np.float64 if comp == 5126 or acc.get("normalized") else np.int64)
        if acc.get("normalized") and comp in _NORMALIZE:
            arr = np.maximum(arr / _NORMALIZE[comp], -1.0)
        if "sparse" in acc:
            arr = self._apply_sparse(acc["sparse"], arr, comp, width)
        if comp == 5126 and not np.all(np.isfinite(arr)):
            raise InputError("invalid_mesh", f"accessor {index} contains NaN or infinite values")
        return arr

    def _claim(self, numbers: int, what: str) -> None:
        """Count ``numbers`` against what the limits let a file decode (``mesh_too_large``)."""
        self._numbers_left -= numbers
        if self._numbers_left < 0:
            raise InputError("mesh_too_large", f"{what} makes the file decode more numbers than a "
                             f"mesh of {self.limits.max_vertices} vertices and "
                             f"{self.limits.max_faces} faces needs", field="mesh")

    def _apply_sparse(self, sparse: dict, arr: np.ndarray, comp: int, width: int) -> np.ndarray:
        n = int(sparse.get("count", 0))
        self._claim(2 * n * width, "a sparse accessor")
        idx_info, val_info = sparse.get("indices", {}), sparse.get("values", {})
        idx_dtype, idx_size = _COMPONENTS.get(idx_info.get("componentType"), (None, 0))
        val_dtype, val_size = _COMPONENTS[comp]
        if idx_dtype is None:
            raise InputError("invalid_mesh", "sparse accessor has bad index type")
        data, off, _ = self._view_bytes(idx_info.get("bufferView", -1))
        off += int(idx_info.get("byteOffset", 0))
        if off + n * idx_size > len(data):
            raise InputError("invalid_mesh", "sparse indices run past their buffer")
        ids = np.frombuffer(data, idx_dtype, n, off).astype(np.int64)
        data, off, _ = self._view_bytes(val_info.get("bufferView", -1))
        off += int(val_info.get("byteOffset", 0))
        if off + n * width * val_size > len(data):
            raise InputError("invalid_mesh", "sparse values run past their buffer")
        vals = np.frombuffer(data, val_dtype, n * width, off).reshape(n, width)
        if n and (ids.min() < 0 or ids.max() >= len(arr)):
            raise InputError("invalid_mesh", "sparse accessor index out of range")
        arr = arr.copy()
        arr[ids] = vals
        return arr

    # -- scene

    def _world_matrices(self) -> tuple[np.ndarray, np.ndarray]:
        """(N, 4, 4) world matrix of every node and (N,) parent node index (-1 at roots)."""
        nodes = self._list("nodes")
        N = len(nodes)
        if N > self.limits.max_nodes:
            raise InputError("mesh_too_large", f"the scene has {N} nodes; the limit is "
                             f"{self.limits.max_nodes}", field="mesh")
        parent = np.full(N, -1, dtype=np.int64)
        for i, node in enumerate(nodes):
            for c in node.get("children", []) if isinstance(node, dict) else []:
                if not isinstance(c, int) or not 0 <= c < N or parent[c] != -1 or c == i:
                    raise InputError("invalid_mesh", f"node {i} has an invalid child {c}")
                parent[c] = i
        local = np.stack([_trs_matrix(self._get("nodes", i)) for i in range(N)]) if N else np.zeros((0, 4, 4))
        world = np.full((N, 4, 4), np.nan)
        for i in range(N):
            chain, k = [], i
            while k != -1 and np.isnan(world[k, 0, 0]):
                chain.append(k)
                k = parent[k]
                if len(chain) > N:
                    raise InputError("invalid_mesh", "node hierarchy has a cycle")
            M = np.eye(4) if k == -1 else world[k]
            for n in reversed(chain):
                M = M @ local[n]
                world[n] = M
        return world, parent

    def _primitives(self) -> list[tuple[int, dict]]:
        out = []
        for i, node in enumerate(self._list("nodes")):
            if isinstance(node, dict) and "mesh" in node:
                for prim in self._get("meshes", node["mesh"]).get("primitives", []):
                    if prim.get("mode", 4) == 4 and "POSITION" in prim.get("attributes", {}):
                        out.append((i, prim))
        if not out:
            raise InputError("invalid_mesh", "the file has no triangle mesh")
        nv = sum(self._get("accessors", p["attributes"]["POSITION"]).get("count", 0) for _, p in out)
        nf = 0
        for _, p in out:
            acc = self._get("accessors", p["indices"]) if "indices" in p else \
                self._get("accessors", p["attributes"]["POSITION"])
            nf += int(acc.get("count", 0)) // 3
        check_mesh_budget(int(nv), int(nf), self.limits)
        return out

    def _texture(self, prim: dict) -> np.ndarray | None:
        mat_index = prim.get("material")
        if mat_index is None:
            return None
        mat = self._get("materials", mat_index)
        tex_info = mat.get("pbrMetallicRoughness", {}).get("baseColorTexture")
        if not tex_info:
            return None
        image = self._get("images", self._get("textures", tex_info.get("index", -1)).get("source", -1))
        if "bufferView" in image:
            data, off, _ = self._view_bytes(image["bufferView"])
            view = self._get("bufferViews", image["bufferView"])
            raw = data[off:off + int(view["byteLength"])]
        else:
            try:
                raw = base64.b64decode(image.get("uri", "").split(",", 1)[1])
            except (IndexError, ValueError):
                raise InputError("invalid_mesh", "image has a malformed data: URI") from None
        try:
            im = Image.open(io.BytesIO(raw))
            if im.width * im.height > self.limits.max_texture_pixels:
                raise InputError("image_too_large", f"the mesh's texture has {im.width}×{im.height} "
                                 f"pixels; at most {self.limits.max_texture_pixels} are allowed",
                                 field="mesh")
            mode = "RGBA" if im.mode in ("RGBA", "LA", "P") else "RGB"
            pixels = np.asarray(im.convert(mode))
            if im.format == "PNG" and im.mode == mode:        # these very pixels: exporting reuses the file
                remember_decoded_png(pixels, bytes(raw))
            return pixels
        except InputError:
            raise
        except Exception:
            raise InputError("invalid_mesh", "the mesh's texture is not a readable image") from None

    def read(self) -> LoadedAsset:
        world, parent = self._world_matrices()
        prims = self._primitives()
        skinned = [p for p in prims if "skin" in self._list("nodes")[p[0]]
                   and "JOINTS_0" in p[1]["attributes"]]
        skin_index = self._list("nodes")[skinned[0][0]]["skin"] if skinned else None
        skin = self._get("skins", skin_index) if skin_index is not None else None
        joints_nodes = list(skin.get("joints", [])) if skin else []
        if skin is not None and (not joints_nodes or len(set(joints_nodes)) != len(joints_nodes) or any(
                not isinstance(j, int) or not 0 <= j < len(world) for j in joints_nodes)):
            raise InputError("invalid_rig", "skin joints are missing, repeated or out of range")
        ibm = None
        if skin is not None:
            if "inverseBindMatrices" in skin:
                ibm = self.accessor(skin["inverseBindMatrices"]).reshape(-1, 4, 4).transpose(0, 2, 1)
                if len(ibm) != len(joints_nodes):
                    raise InputError("invalid_rig", "inverse bind matrix count differs from joint count")
            else:
                ibm = np.stack([np.eye(4)] * len(joints_nodes))
        node_to_joint = {n: k for k, n in enumerate(joints_nodes)}

        verts, faces, uvs, cols, jidx, jw = [], [], [], [], [], []
        texture = None
        offset = 0
        self._prim_offsets: dict[int, int] = {}
        for node_i, prim in prims:
            attrs = prim["attributes"]
            position = self._get("accessors", attrs["POSITION"])
            if "bufferView" not in position and "sparse" not in position:
                raise InputError("invalid_mesh", f"POSITION accessor {attrs['POSITION']} has no "
                                 "bufferView: every vertex would be at the origin")
            P = self.accessor(attrs["POSITION"])
            if P.shape[1] != 3:
                raise InputError("invalid_mesh", "POSITION must be VEC3")
            n = len(P)
            if "indices" in prim:
                F = self.accessor(prim["indices"]).reshape(-1)
            else:
                F = np.arange(n - n % 3)
            if len(F) % 3 or (len(F) and (F.min() < 0 or F.max() >= n)):
                raise InputError("invalid_mesh", "triangle index out of range")
            is_skinned = skin is not None and self._list("nodes")[node_i].get("skin") == skin_index \
                and "JOINTS_0" in attrs and "WEIGHTS_0" in attrs
            if is_skinned:
                J0 = self.accessor(attrs["JOINTS_0"])
                W0 = self.accessor(attrs["WEIGHTS_0"]).astype(np.float64)
                if J0.shape != (n, 4) or W0.shape != (n, 4):
                    raise InputError("invalid_rig", "JOINTS_0/WEIGHTS_0 must be VEC4 per vertex")
                used = W0 > 0
                if (J0[used] < 0).any() or (J0[used] >= len(joints_nodes)).any():
                    raise InputError("invalid_rig", "JOINTS_0 refers to a joint the skin does not have")
                J0 = np.where(used, J0, 0)
                # rest-pose world positions: skin with the nodes' default transforms
                A = world[joints_nodes] @ ibm                    # (J, 4, 4)
                Ph = np.c_[P, np.ones(n)]
                Pw = np.zeros((n, 3))
                for k in range(4):
                    Pw += W0[:, k:k + 1] * np.einsum("vij,vj->vi", A[J0[:, k]], Ph)[:, :3]
                Wsum = W0.sum(1, keepdims=True)
                Pw = np.where(Wsum > 0, Pw / np.maximum(Wsum, 1e-12), (world[node_i] @ Ph.T).T[:, :3])
            else:
                Pw = (world[node_i] @ np.c_[P, np.ones(n)].T).T[:, :3]
                # a static part of a rigged file follows the nearest joint above it
                k, owner = node_i, 0
                while k != -1:
                    if k in node_to_joint:
                        owner = node_to_joint[k]
                        break
                    k = parent[k]
                J0 = np.tile([owner, 0, 0, 0], (n, 1))
                W0 = np.tile([1.0, 0, 0, 0], (n, 1))
            verts.append(Pw); faces.append(F.reshape(-1, 3) + offset); jidx.append(J0); jw.append(W0)
            tex = self._texture(prim)
            if tex is not None and texture is None:
                texture = tex
            uv = self.accessor(attrs["TEXCOORD_0"])[:, :2] if "TEXCOORD_0" in attrs and tex is not None \
                else np.zeros((n, 2))
            uvs.append(uv)
            cols.append(self._base_colour(prim, attrs, n))
            self._prim_offsets[id(prim)] = offset
            offset += n
        V = np.concatenate(verts)
        if not np.all(np.isfinite(V)):
            raise InputError("invalid_mesh", "vertex positions are not finite after transforms")
        colors = np.concatenate(cols)
        mesh = Mesh(V, np.concatenate(faces), uv=np.concatenate(uvs) if texture is not None else None,
                    texture=texture, colors=None if texture is not None or np.allclose(colors, 1) else colors)
        if skin is None:
            return LoadedAsset(mesh)
        rig, order = self._rig(mesh, world, parent, joints_nodes, np.concatenate(jidx), np.concatenate(jw))
        motion, fps, secondary = self._animation(world, parent, joints_nodes, order, rig, prims)
        return LoadedAsset(mesh, rig, motion, fps, secondary)

    def _base_colour(self, prim: dict, attrs: dict, n: int) -> np.ndarray:
        if "COLOR_0" in attrs:
            c = self.accessor(attrs["COLOR_0"])
            if c.shape[0] == n and c.shape[1] in (3, 4):
                return np.clip(c[:, :3], 0, 1)
        factor = [1, 1, 1, 1]
        if prim.get("material") is not None:
            factor = self._get("materials", prim["material"]).get("pbrMetallicRoughness", {}) \
                .get("baseColorFactor", factor)
        return np.tile(np.asarray(factor[:3], dtype=np.float64), (n, 1))

    def _rig(self, mesh: Mesh, world: np.ndarray, parent: np.ndarray, joints_nodes: list[int],
             jidx: np.ndarray, jw: np.ndarray) -> tuple[Rig, list[int]]:
        """Skin joints → a topologically ordered Skeleton (one root) and our Rig."""
        nodes = self._list("nodes")
        jset = set(joints_nodes)

        def joint_parent(n: int) -> int:                     # nearest ancestor that is a joint
            k = parent[n]
            while k != -1 and k not in jset:
                k = parent[k]
            return k

        jpar = {n: joint_parent(n) for n in joints_nodes}
        roots = [n for n in joints_nodes if jpar[n] == -1]
        order: list[int] = []
        stack = list(reversed(roots))
        kids: dict[int, list[int]] = {n: [] for n in joints_nodes}
        for n in joints_nodes:
            if jpar[n] != -1:
                kids[jpar[n]].append(n)
        position = {n: k for k, n in enumerate(joints_nodes)}
        if len(roots) == 1 and all(jpar[n] == -1 or position[jpar[n]] < position[n]
                                   for n in joints_nodes):
            order = list(joints_nodes)                        # already topological: keep it
        else:
            while stack:                                      # depth-first, parents first
                n = stack.pop()
                order.append(n)
                stack.extend(reversed(kids[n]))
        names = [str(nodes[n].get("name") or f"joint_{n}") for n in order]
        pos = [world[n][:3, 3] for n in order]
        rank = {n: k for k, n in enumerate(order)}           # node → its joint index
        par = [rank[jpar[n]] if jpar[n] != -1 else -1 for n in order]
        synthetic_root = len(roots) > 1
        if synthetic_root:                                    # one root: add a common parent
            names = ["root"] + names
            pos = [np.mean([world[n][:3, 3] for n in roots], 0)] + pos
            par = [-1] + [p + 1 if p >= 0 else 0 for p in par]
        seen: dict[str, int] = {}
        for i, nm in enumerate(names):                        # names must be unique
            if nm in seen:
                names[i] = f"{nm}_{i}"
            seen[nm] = i
        shift = 1 if synthetic_root else 0
        remap = np.zeros(len(joints_nodes), dtype=np.int64)
        for k, n in enumerate(joints_nodes):
            remap[k] = rank[n] + shift
        labels, sides = _labels_from_file(nodes, order, names, synthetic_root)
        skel = Skeleton(names, np.array(par), np.array(pos), labels=labels, sides=sides)
        extras = self.doc.get("extras")
        extras = extras if isinstance(extras, dict) else {}
        morphology = extras.get("morphology")
        rig = Rig(mesh, skel, remap[jidx], jw,
                  morphology=morphology if morphology in MORPHOLOGIES else "biped",
                  morphology_confidence=float(extras.get("morphology_confidence", 0.0))
                  if morphology in MORPHOLOGIES else 0.0)
        return rig, order

    def _animation(self, world, parent, joints_nodes, order, rig: Rig, prims
                   ) -> tuple[MotionParams | None, float | None, SecondaryMotion | None]:
        anims = self._list("animations")
        if not anims:
            return None, None, None
        anim = anims[0]
        samplers = anim.get("samplers", [])
        chans = [c for c in anim.get("channels", []) if isinstance(c, dict)]
        times = None
        for c in chans:
            s = samplers[c.get("sampler", -1)] if 0 <= c.get("sampler", -1) < len(samplers) else None
            if s is None:
                raise InputError("invalid_mesh", "animation channel refers to a missing sampler")
            t = self.accessor(s["input"]).reshape(-1)
            if times is None or len(t) > len(times):
                times = t
        if times is None or len(times) < 2:
            return None, None, None
        dt = np.diff(times)
        fps = float(round(1.0 / np.median(dt), 3)) if np.median(dt) > 0 else 24.0
        T = len(times)
        nodes = self._list("nodes")
        if T * len(nodes) > self.limits.max_animation_keys:  # every node is sampled at every key
            raise InputError("mesh_too_large", f"the animation has {T} keyframes for {len(nodes)} "
                             f"nodes; the limit is {self.limits.max_animation_keys} keyframes × "
                             "nodes", field="mesh")
        local = {i: np.repeat(_trs_matrix(nodes[i])[None], T, 0) for i in range(len(nodes))}
        trs = {i: {"translation": np.asarray(nodes[i].get("translation", [0, 0, 0]), float),
                   "rotation": np.asarray(nodes[i].get("rotation", [0, 0, 0, 1]), float),
                   "scale": np.asarray(nodes[i].get("scale", [1, 1, 1]), float)} for i in range(len(nodes))}
        animated: dict[int, dict[str, np.ndarray]] = {}
        morph_weights = None
        for c in chans:
            target = c.get("target", {})
            node, path = target.get("node"), target.get("path")
            s = samplers[c["sampler"]]
            t_in = self.accessor(s["input"]).reshape(-1)
            out = self.accessor(s["output"])
            if s.get("interpolation", "LINEAR") == "CUBICSPLINE":
                out = out.reshape(len(t_in), 3, -1)[:, 1]
            if path == "weights":
                morph_weights = (node, t_in, out.reshape(len(t_in), -1))
                continue
            if not isinstance(node, int) or not 0 <= node < len(nodes) or path not in trs.get(node, {}):
                continue
            width = 4 if path == "rotation" else 3
            out = out.reshape(len(t_in), width)
            vals = np.stack([np.interp(times, t_in, out[:, k]) for k in range(width)], 1)
            animated.setdefault(node, {})[path] = vals
        for node, paths in animated.items():
            if "matrix" in nodes[node]:
                continue
            t = paths.get("translation", np.repeat(trs[node]["translation"][None], T, 0))
            q = paths.get("rotation", np.repeat(trs[node]["rotation"][None], T, 0))
            s_ = paths.get("scale", np.repeat(trs[node]["scale"][None], T, 0))
            M = np.repeat(np.eye(4)[None], T, 0)
            M[:, :3, :3] = _quat_to_matrix(q) * s_[:, None, :]
            M[:, :3, 3] = t
            local[node] = M
        # world matrices per frame for every joint node
        world_t: dict[int, np.ndarray] = {}

        def wm(n: int) -> np.ndarray:
            if n not in world_t:
                world_t[n] = local[n] if parent[n] == -1 else wm(parent[n]) @ local[n]
            return world_t[n]

        skel = rig.skeleton
        shift = skel.num_joints - len(order)
        Rw = np.zeros((T, skel.num_joints, 3, 3))
        X = np.zeros((T, skel.num_joints, 3))
        if shift:
            Rw[:, 0] = np.eye(3)
            X[:, 0] = skel.rest_positions[0]
        for k, n in enumerate(order):
            Wn = wm(n)
            # rotation relative to the rest frame: R(t) · R(rest)^-1
            Rw[:, k + shift] = _orthonormal(Wn[:, :3, :3]) @ _orthonormal(world[n][:3, :3]).T
            X[:, k + shift] = Wn[:, :3, 3]
        par = skel.parents
        R_local = Rw.copy()
        R_local[:, 1:] = np.transpose(Rw[:, par[1:]], (0, 1, 3, 2)) @ Rw[:, 1:]
        rot = matrix_to_axis_angle(torch.from_numpy(R_local)).numpy()
        rest = skel.rest_offsets.astype(np.float64)
        offsets = np.zeros((T, skel.num_joints, 3))
        rel = X[:, 1:] - X[:, par[1:]]                                   # (T, J-1, 3)
        offsets[:, 1:] = np.einsum("tjba,tjb->tja", Rw[:, par[1:]], rel) - rest[1:]
        offsets[np.abs(offsets) < 1e-6] = 0.0
        root = X[:, 0] - rest[0]
        secondary = None
        if morph_weights is not None:
            secondary = self._morph_residuals(morph_weights, times, prims, rig)
        return MotionParams(rot, root, offsets), fps, secondary

    def _morph_residuals(self, morph_weights, times, prims, rig) -> SecondaryMotion | None:
        node, t_in, w = morph_weights
        for node_i, prim in prims:
            if node_i == node and prim.get("targets"):
                targets = np.stack([self.accessor(t["POSITION"]) for t in prim["targets"]])  # (K, n, 3)
                if w.shape[1] != len(targets):
                    raise InputError("invalid_mesh", "morph weight count differs from target count")
                W = np.stack([np.interp(times, t_in, w[:, k]) for k in range(w.shape[1])], 1)
                res = np.einsum("tk,kvc->tvc", W, targets)
                ids = np.nonzero(np.abs(targets).sum((0, 2)) > 0)[0]
                return SecondaryMotion(ids + self._prim_offsets[id(prim)], res[:, ids])
        return None


_SIDE_PATTERNS = (
    ("left", re.compile(r"(^|[^a-z])(l|left)([^a-z]|$)|left", re.I)),
    ("right", re.compile(r"(^|[^a-z])(r|right)([^a-z]|$)|right", re.I)),
)


def _labels_from_file(nodes: list, order: list[int], names: list[str], synthetic_root: bool
                      ) -> tuple[list[str], list[str]]:
    """Joint labels/sides stored in node extras (our own files), else a neutral default with the
    side read from the name; `pipeline.rigging` refines labels from names and geometry."""
    from pipeline.types import JOINT_LABELS, SIDES  # noqa: PLC0415

    labels, sides = [], []
    if synthetic_root:
        labels.append("root"); sides.append("center")
    for n in order:
        extras = nodes[n].get("extras") if isinstance(nodes[n].get("extras"), dict) else {}
        label, side = extras.get("label"), extras.get("side")
        name = str(nodes[n].get("name") or "")
        if side not in SIDES:
            side = next((s for s, pat in _SIDE_PATTERNS if pat.search(name)), "center")
        labels.append(label if label in JOINT_LABELS else "other")
        sides.append(side)
    labels[0] = "root"
    return labels, sides
