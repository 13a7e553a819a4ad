"""Rigs read once per process, and what is computed from a rig alone computed once per rig.

A worker runs a job's stages one after another, and often a remix right after its source: every
motion stage reads the same rig.glb, and parsing it (the GLB, its texture decoded, the mesh
checked) costs about 20 ms each time. `load_rig_file` keeps the last few rigs read, by the file's
content (SHA-256) and the limits it was read under. The rigs it returns are shared: their arrays
are made read-only, so code that would change one fails loudly instead of changing the next
stage's rig.

`per_rig` keeps values that depend on a rig alone (the ground vertices the optimiser checks, the
dynamic regions of secondary motion) with the few rigs last used, so a remix on a warm worker does
not compute them again. Only read-only rigs (those `load_rig_file` returns, and rigs made from
their arrays) are kept: their values cannot go stale. Keys are the rig object itself.
"""

from __future__ import annotations

import functools
import hashlib
import threading
from collections import OrderedDict
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

import numpy as np

from pipeline.io.limits import InputLimits

if TYPE_CHECKING:
    from pipeline.types import Rig

# Two rigs: a remix's and its source's (the same bytes), or the rig of the job before.
RIGS_KEPT = 2
# Derived values of this many rigs (each rig object, relabelled copies included).
DERIVED_RIGS_KEPT = 4

_lock = threading.Lock()
_rigs: OrderedDict[tuple[bytes, InputLimits], Any] = OrderedDict()
_derived: OrderedDict[int, tuple[Any, dict]] = OrderedDict()

T = TypeVar("T")


def load_rig_file(path: str | Path, limits: InputLimits) -> "Rig | None":
    """The rig in the GLB at ``path`` (None for a mesh without a skin), read within ``limits``;
    parsed once per process for the same bytes and limits. The arrays are read-only."""
    from pipeline.io.inputs import load_asset_bytes  # noqa: PLC0415

    data = Path(path).read_bytes()
    key = (hashlib.sha256(data).digest(), limits)
    with _lock:
        if key in _rigs:
            _rigs.move_to_end(key)
            return _rigs[key]
    rig = load_asset_bytes(data, limits).rig
    if rig is not None:
        freeze_rig(rig)
    with _lock:
        _rigs[key] = rig
        while len(_rigs) > RIGS_KEPT:
            _rigs.popitem(last=False)
    return rig


def freeze_rig(rig: "Rig") -> "Rig":
    """Make every array of ``rig`` read-only (in place); returns it."""
    mesh, skel = rig.mesh, rig.skeleton
    for a in (mesh.vertices, mesh.faces, mesh.uv, mesh.texture, mesh.colors, rig.skin_indices,
              rig.skin_weights, rig.inverse_bind, skel.rest_positions):
        if isinstance(a, np.ndarray):
            a.flags.writeable = False
    return rig


def per_rig(fn: Callable[..., T]) -> Callable[..., T]:
    """``fn(rig, *args, **kwargs)`` computed once per rig object and arguments (hashable), for the last
    `DERIVED_RIGS_KEPT` rigs used. The value is shared: callers must not change it."""

    @functools.wraps(fn)
    def memoised(rig, *args, **kwargs):
        if rig.mesh.vertices.flags.writeable:           # a rig that may still change: not kept
            return fn(rig, *args, **kwargs)
        key = (fn.__qualname__, args, tuple(sorted(kwargs.items())))
        with _lock:
            entry = _derived.get(id(rig))
            if entry is not None and entry[0] is rig and key in entry[1]:
                _derived.move_to_end(id(rig))
                return entry[1][key]
        value = fn(rig, *args, **kwargs)
        with _lock:
            entry = _derived.get(id(rig))
            if entry is None or entry[0] is not rig:       # the entry keeps the rig: its id stays its own
                entry = (rig, {})
                _derived[id(rig)] = entry
            entry[1][key] = value
            _derived.move_to_end(id(rig))
            while len(_derived) > DERIVED_RIGS_KEPT:
                _derived.popitem(last=False)
        return value

    return memoised


def forget_all() -> None:
    """Drop every kept rig and derived value (tests; a worker never needs to)."""
    with _lock:
        _rigs.clear()
        _derived.clear()
