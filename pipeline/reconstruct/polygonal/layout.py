"""Patch layout: regular regions of a closed quad mesh merged into rectangular patches.

A patch is an a × b block of quads whose interior vertices are all regular
(valence 4) and whose boundary loop is simple — so the Catmull-Clark limit
points of its quads form one (a·k + 1) × (b·k + 1) grid through which a single
B-spline surface is interpolated. Patches may meet in T-junctions (a side of
one patch spans several sides of its neighbours), as in the motorcycle-graph
layouts of Eppstein et al. (*Motorcycle graphs: canonical quad mesh
partitioning*, SGP 2008); sewing splits the longer edge there.

Construction: rectangles grow greedily (one row or column at a time, the four
directions in turn) from seeds taken farthest from the irregular vertices
first; then neighbouring rectangles that share a whole side are merged until
none do.

Directions: 0 = −y, 1 = +x, 2 = +y, 3 = −x. A quad placed with rotation ``r``
faces global direction ``d`` with its local side ``(d + r) % 4`` (local side s
runs from corner s to corner s + 1).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

__all__ = ["Patch", "quad_adjacency", "rectangular_patches", "patch_grid", "side_breaks",
           "layout_corners"]

_STEP = {0: (0, -1), 1: (1, 0), 2: (0, 1), 3: (-1, 0)}


@dataclass
class Patch:
    """cells : (W, H, 2) int — (quad, rotation) at column x, row y."""

    cells: np.ndarray

    @property
    def shape(self) -> tuple[int, int]:
        return int(self.cells.shape[0]), int(self.cells.shape[1])


def quad_adjacency(quads: np.ndarray) -> np.ndarray:
    """(q, 4, 2) int: across local side s of quad f, the quad g and g's side t."""
    q = len(quads)
    a = quads.ravel()
    b = np.roll(quads, -1, axis=1).ravel()
    n = int(quads.max()) + 1
    key = a * n + b
    rev = b * n + a
    order = np.argsort(key)
    pos = np.searchsorted(key[order], rev)
    pos = np.minimum(pos, len(order) - 1)
    match = order[pos]
    if not np.all(key[match] == rev):
        raise ValueError("the quad mesh is not closed and consistently oriented")
    adj = np.stack([match // 4, match % 4], axis=-1).reshape(q, 4, 2)
    return adj


def rectangular_patches(quads: np.ndarray, *, max_side: int) -> list[Patch]:
    """Partition every quad of a closed quad mesh into rectangular patches."""
    adj = quad_adjacency(quads)
    owner = np.full(len(quads), -1, dtype=np.int64)
    patches: list[Patch] = []
    for seed in _seed_order(quads):
        if owner[seed] >= 0:
            continue
        patch = _grow(int(seed), quads, adj, owner, max_side)
        for f in patch.cells[..., 0].ravel():
            owner[f] = len(patches)
        patches.append(patch)
    return _merge_neighbours(patches, quads, adj, max_side)


def patch_grid(patch: Patch, grids: np.ndarray) -> np.ndarray:
    """(W·k + 1, H·k + 1) point indices of a patch from per-quad limit grids (q, k+1, k+1)."""
    width, height = patch.shape
    k = grids.shape[1] - 1
    out = np.full((width * k + 1, height * k + 1), -1, dtype=np.int64)
    for x in range(width):
        for y in range(height):
            f, r = patch.cells[x, y]
            block = _rotate(grids[f], int(r))
            view = out[x * k:(x + 1) * k + 1, y * k:(y + 1) * k + 1]
            seen = view >= 0
            if np.any(view[seen] != block[seen]):
                raise ValueError("inconsistent patch: neighbouring quad grids do not match")
            view[...] = block
    return out


def side_breaks(grid: np.ndarray, corners: set[int], k: int) -> list[list[int]]:
    """Per side of a patch grid (see :func:`pipeline.kernels.bspline.bspline_face`),
    the interior sample indices where another patch's corner (in ``corners``) lies."""
    nu, nv = grid.shape
    sides = [
        [(i, 0) for i in range(k, nu - 1, k)],
        [(nu - 1, j) for j in range(k, nv - 1, k)],
        [(i, nv - 1) for i in range(nu - 1 - k, 0, -k)],
        [(0, j) for j in range(nv - 1 - k, 0, -k)],
    ]
    out = []
    for n, side in enumerate(sides):
        pos = [ij[0] if n in (0, 2) else ij[1] for ij in side if int(grid[ij]) in corners]
        out.append(pos)
    return out


def layout_corners(grids: list[np.ndarray], quads: np.ndarray) -> set[int]:
    """Where patch boundaries must be split into separate edges: every patch corner,
    and every irregular vertex (at a valence-3 vertex three patches can each pass
    straight through, so it is nobody's corner, yet the neighbour changes there)."""
    valence = np.bincount(quads.ravel())
    irregular = {int(v) for v in np.flatnonzero((valence > 0) & (valence != 4))}
    return irregular | {int(g[c]) for g in grids for c in ((0, 0), (-1, 0), (-1, -1), (0, -1))}


def _rotate(grid: np.ndarray, r: int) -> np.ndarray:
    """A local quad grid seen in the patch frame (see the module docstring)."""
    if r == 0:
        return grid
    if r == 1:
        return grid[::-1, :].T
    if r == 2:
        return grid[::-1, ::-1]
    return grid[:, ::-1].T


def _seed_order(quads: np.ndarray) -> np.ndarray:
    """Quads by decreasing graph distance from the nearest irregular vertex."""
    n_v = int(quads.max()) + 1
    valence = np.bincount(quads.ravel(), minlength=n_v)
    dist = np.full(n_v, np.iinfo(np.int64).max, dtype=np.int64)
    queue: deque[int] = deque()
    for seed in np.flatnonzero(valence != 4):
        dist[seed] = 0
        queue.append(int(seed))
    neighbours: list[list[int]] = [[] for _ in range(n_v)]
    for a, b in np.concatenate([quads[:, [i, (i + 1) % 4]] for i in range(4)]).tolist():
        neighbours[a].append(b)
    while queue:
        v = queue.popleft()
        for w in neighbours[v]:
            if dist[w] > dist[v] + 1:
                dist[w] = dist[v] + 1
                queue.append(w)
    dist[dist == np.iinfo(np.int64).max] = n_v
    return np.argsort(-dist[quads].min(axis=1), kind="stable")


def _across(f: int, r: int, d: int, adj: np.ndarray) -> tuple[int, int]:
    g, t = adj[f, (d + r) % 4]
    return int(g), int((t + 2 - d) % 4)


def _side_vertices(f: int, r: int, d: int, quads: np.ndarray) -> tuple[int, int]:
    s = (d + r) % 4
    return int(quads[f, s]), int(quads[f, (s + 1) % 4])


def _grow(seed: int, quads: np.ndarray, adj: np.ndarray, owner: np.ndarray,
          max_side: int) -> Patch:
    cells = np.array([[[seed, 0]]], dtype=np.int64)
    members = {seed}
    verts = set(quads[seed].tolist())
    blocked = [False] * 4
    while not all(blocked):
        for d in range(4):
            if blocked[d]:
                continue
            grown = _extend(cells, d, quads, adj, owner, members, verts, max_side)
            if grown is None:
                blocked[d] = True
            else:
                cells = grown
    return Patch(cells)


def _extend(cells: np.ndarray, d: int, quads: np.ndarray, adj: np.ndarray, owner: np.ndarray,
            members: set[int], verts: set[int], max_side: int) -> np.ndarray | None:
    """``cells`` with one more row/column in direction d, or None if that is not a rectangle."""
    width, height = cells.shape[:2]
    along_x = d in (1, 3)
    if (width if along_x else height) >= max_side:
        return None
    edge = cells[-1 if d == 1 else 0] if along_x else cells[:, -1 if d == 2 else 0]
    new = [_across(int(f), int(r), d, adj) for f, r in edge]
    ids = [g for g, _ in new]
    if len(set(ids)) != len(ids) or any(owner[g] >= 0 or g in members for g in ids):
        return None
    perp = 2 if along_x else 1  # the direction the edge row runs in
    for (g, rg), (h, rh) in zip(new[:-1], new[1:], strict=True):
        if _across(g, rg, perp, adj) != (h, rh):
            return None
    outer: set[int] = set()
    for g, rg in new:
        outer.update(_side_vertices(g, rg, d, quads))
    if outer & verts:
        return None
    row = np.array(new, dtype=np.int64)[None] if along_x else np.array(new, dtype=np.int64)[:, None]
    members.update(ids)
    verts.update(outer)
    if along_x:
        return np.concatenate([cells, row] if d == 1 else [row, cells], axis=0)
    return np.concatenate([cells, row] if d == 2 else [row, cells], axis=1)


def _merge_neighbours(patches: list[Patch], quads: np.ndarray, adj: np.ndarray,
                      max_side: int) -> list[Patch]:
    """Merge pairs of patches that share one whole side, until none do."""
    changed = True
    while changed:
        changed = False
        owner = np.empty(len(quads), dtype=np.int64)
        for i, p in enumerate(patches):
            owner[p.cells[..., 0].ravel()] = i
        alive = [True] * len(patches)
        for i in range(len(patches)):
            if not alive[i]:
                continue
            for d in range(4):
                merged = _try_merge(i, d, patches, owner, alive, quads, adj, max_side)
                if merged is not None:
                    j, patch = merged
                    alive[j] = False
                    patches[i] = patch
                    owner[patch.cells[..., 0].ravel()] = i
                    changed = True
        patches = [p for p, a in zip(patches, alive, strict=True) if a]
    return patches


def _try_merge(i: int, d: int, patches: list[Patch], owner: np.ndarray, alive: list[bool],
               quads: np.ndarray, adj: np.ndarray, max_side: int) -> tuple[int, Patch] | None:
    cells = patches[i].cells
    along_x = d in (1, 3)
    edge = cells[-1 if d == 1 else 0] if along_x else cells[:, -1 if d == 2 else 0]
    first = _across(int(edge[0, 0]), int(edge[0, 1]), d, adj)
    j = int(owner[first[0]])
    if j == i or not alive[j]:
        return None
    other = patches[j].cells
    # Re-express the other patch in this patch's frame: rotate until `first` sits on the
    # side facing back towards us with the same rotation.
    for turn in range(4):
        rot = _turn(other, turn)
        w2, h2 = rot.shape[:2]
        near = rot[0] if d == 1 else rot[-1] if d == 3 else rot[:, 0] if d == 2 else rot[:, -1]
        if len(near) != len(edge):
            continue
        if not (near[0, 0] == first[0] and near[0, 1] == first[1]):
            continue
        for (f, r), (g, rg) in zip(edge, near, strict=True):
            if _across(int(f), int(r), d, adj) != (int(g), int(rg)):
                break
        else:
            size = (cells.shape[0] + w2) if along_x else (cells.shape[1] + h2)
            if size > max_side or not _simple_boundary(cells, rot, d, quads):
                return None
            if along_x:
                merged = np.concatenate([cells, rot] if d == 1 else [rot, cells], axis=0)
            else:
                merged = np.concatenate([cells, rot] if d == 2 else [rot, cells], axis=1)
            if not _consistent(merged, quads):
                continue
            return j, Patch(merged)
    return None


def _consistent(cells: np.ndarray, quads: np.ndarray) -> bool:
    """Do the quads' corners form one (W+1) × (H+1) vertex grid?"""
    corners = np.empty((len(quads), 2, 2), dtype=np.int64)
    corners[:, 0, 0], corners[:, 1, 0], corners[:, 1, 1], corners[:, 0, 1] = quads.T
    try:
        patch_grid(Patch(cells), corners)
    except ValueError:
        return False
    return True


def _turn(cells: np.ndarray, turn: int) -> np.ndarray:
    """The patch rotated by ``turn`` quarter turns (positions and each quad's rotation)."""
    out = cells
    for _ in range(turn):
        # A quarter turn counter-clockwise of the frame: (x, y) -> (H-1-y, x); a quad that
        # faced global d with side (d + r) now faces d + 1 with it: r' = r - 1.
        out = np.stack([out[..., 0], (out[..., 1] - 1) % 4], axis=-1)
        out = np.transpose(out[:, ::-1], (1, 0, 2))
    return out


def _simple_boundary(a: np.ndarray, b: np.ndarray, d: int, quads: np.ndarray) -> bool:
    """The two patches share only the vertices of their common side."""
    va = {int(v) for f in a[..., 0].ravel() for v in quads[f]}
    vb = {int(v) for f in b[..., 0].ravel() for v in quads[f]}
    n_side = (a.shape[1] if d in (1, 3) else a.shape[0]) + 1
    return len(va & vb) == n_side
