"""Rooting a non-living body at its ground contact, and a biped at its hips.

A tree, a lamp or a post bends about where it stands, so its root joint belongs at the base of the
trunk or stand, not at the thickest junction up in the crown (which would swing the base across the
floor while the crown stays still). The base's own spread (the flare of a trunk, a lamp's disc) is
not a pair of toes: those joints are dropped, and the base's vertices follow the root rigidly.
"""

from __future__ import annotations

import numpy as np


def _low_components(low: np.ndarray, parents: np.ndarray) -> np.ndarray:
    """(J,) bool, (J,) parents → (J,) component id of the forest of low joints (−1 elsewhere)."""
    comp = -np.ones(len(parents), np.int64)
    n = 0
    for j in range(len(parents)):  # topological: a parent comes first
        if not low[j]:
            continue
        p = parents[j]
        if p >= 0 and low[p]:
            comp[j] = comp[p]
        else:
            comp[j] = n
            n += 1
    return comp


def reroot(parents: np.ndarray, new_root: int) -> tuple[np.ndarray, np.ndarray]:
    """(J,) topological parents → (order (J,) old indices in the new topological order,
    new parents (J,) in new indices), the tree hanging from ``new_root``."""
    J = len(parents)
    adj: list[list[int]] = [[] for _ in range(J)]
    for j, p in enumerate(parents):
        if p >= 0:
            adj[p].append(j)
            adj[j].append(p)
    order, parent_old, seen = [new_root], {new_root: -1}, {new_root}
    i = 0
    while i < len(order):  # breadth first, neighbours in their old order
        u = order[i]
        i += 1
        for v in sorted(adj[u]):
            if v not in seen:
                seen.add(v)
                parent_old[v] = u
                order.append(v)
    new_index = {old: k for k, old in enumerate(order)}
    new_parents = np.array([new_index[parent_old[o]] if parent_old[o] >= 0 else -1 for o in order], np.int64)
    return np.array(order, np.int64), new_parents


def root_at_ground_contact(positions: np.ndarray, parents: np.ndarray,
                           ground_fraction: float = 0.12) -> tuple[np.ndarray, np.ndarray] | None:
    """(J, 3) joints (Y up), (J,) topological parents → (keep (K,) old indices in the new
    topological order, new parents (K,)), or None when the body does not stand on one base.

    Joints within ``ground_fraction`` of the height above the lowest joint are "low". A body whose
    low joints form one connected group stands on one base (a trunk, a lamp's stand); several
    groups are several legs (a chair), which keep their rig. The new root is the group's joint
    nearest the rest of the body; the group's other joints (the base's spread) are dropped.
    """
    P = np.asarray(positions, np.float64)
    parents = np.asarray(parents, np.int64)
    if len(P) < 3:
        return None
    y = P[:, 1]
    low = y - y.min() <= ground_fraction * max(float(np.ptp(y)), 1e-9)
    comp = _low_components(low, parents)
    if comp.max() != 0 or low.all():
        return None
    group = np.nonzero(comp == 0)[0]
    # The group's top in the old rooting is where it meets the body (the old root when inside it).
    base = int(group[0])
    order, new_parents = reroot(parents, base)
    # Drop the base's spread: group joints other than the root whose whole subtree is low.
    new_low = low[order]
    all_low = new_low.copy()
    for k in range(len(order) - 1, 0, -1):  # children after parents: fold subtrees upwards
        if not all_low[k]:
            all_low[new_parents[k]] = False
    drop = all_low & new_low
    drop[0] = False
    keep = np.nonzero(~drop)[0]
    remap = -np.ones(len(order), np.int64)
    remap[keep] = np.arange(len(keep))
    kept_parents = np.array([remap[new_parents[k]] if k else -1 for k in keep], np.int64)
    return order[keep], kept_parents


def root_at_hips(labels: list[str], parents: np.ndarray, positions: np.ndarray,
                 min_hip_height: float = 0.2) -> tuple[np.ndarray, np.ndarray] | None:
    """(J,) joint labels, (J,) topological parents, (J, 3) joints (Y up) → (order (J,) old
    indices in the new topological order, new parents (J,)), or None when the legs already hang
    from the root or the "hips" are too low to be hips.

    The skeleton of a round-bodied biped is rooted at its thickest junction, which can be up in
    the belly where the arms meet, with the legs hanging from a joint further down. The body
    then bends about the belly: the walk's pelvis sway shears it along the arms' line. Rooting
    at the joint both upper legs hang from puts the pelvis where the legs are. A junction below
    ``min_hip_height`` of the height (legs drawn as one block that splits only at the feet) is
    where the toes part, not a pelvis: the body keeps its root.
    """
    hips = {int(parents[j]) for j, label in enumerate(labels) if label == "leg_upper"}
    if len(hips) != 1:
        return None
    hip = hips.pop()
    if hip <= 0:
        return None
    y = np.asarray(positions, np.float64)[:, 1]
    if y[hip] - y.min() < min_hip_height * max(float(np.ptp(y)), 1e-9):
        return None
    return reroot(np.asarray(parents, np.int64), hip)
