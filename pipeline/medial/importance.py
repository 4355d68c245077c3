"""Global importance of medial balls: the geodesic spread of their contacts.

The separation angle is local: a ball in the corner of a voxel step touches
the tread and the riser 90 degrees apart and passes it, so a staircase grows a
fringe of small sheets toward every convex step edge. What tells such a ball
from one of the real mid-sheet is how much of the boundary collapses onto it
(the collapsed-boundary / medial geodesic measure of the seed thesis chapter
§2.3.4; Dey & Sun 2006, "Defining and computing curve-skeletons with medial
geodesic function"): the length of the shortest surface path between its
contacts. A fringe ball's contacts lie a few r apart around the step edge; a
sheet ball's are on opposite faces (path >= thickness + twice the distance to
the rim); a tube ball's contacts ring the tube (path π r between antipodes).

Importance of a ball = the largest geodesic distance from its own sample p to
its contacts (samples within r + ``contact_mm`` of its centre), by Dijkstra
over the mesh edges (coincident vertices — normal splits at sharp edges —
joined). A ball is *unimportant* when every contact is reached within
``min(min_ratio · r, cap_mm)``: the relative bound judges small balls
(λ-medial / erosion-thickness flavour), the cap keeps every ball whose contacts
are farther apart than ``cap_mm`` (large parts keep their bisector sheets) and
bounds the search to a geodesic disc of radius ``cap_mm``.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from pipeline.core.unique import unique_ints
from pipeline.medial.kdtree import box_dist2, build_tree, gather_within

__all__ = ["unimportant_balls", "surface_graph"]

#: Contacts examined per ball (evenly subsampled beyond that); a ball with more
#: than 8x this many contacts near its sample is kept without a search.
_MAX_CONTACTS = 256


def surface_graph(points: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray,
                                                                  np.ndarray, np.ndarray,
                                                                  np.ndarray]:
    """Edge graph of a triangle mesh with coincident vertices welded.

    Returns (weld (n,) int64 vertex → graph node, indptr, indices, lengths mm — the
    graph in CSR form — and node positions (g, 3) mm).
    """
    pts = np.asarray(points, dtype=np.float64)
    n = len(pts)
    # weld exact duplicates: lexsort + run starts (np.unique is slow, see .unique)
    order = np.lexsort((pts[:, 2], pts[:, 1], pts[:, 0]))
    srt = pts[order]
    new_run = np.ones(n, bool)
    new_run[1:] = (srt[1:] != srt[:-1]).any(axis=1)
    weld = np.empty(n, np.int64)
    weld[order] = np.cumsum(new_run) - 1
    n_nodes = int(new_run.sum())
    f = weld[np.asarray(faces, dtype=np.int64)]
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    e = e[e[:, 0] != e[:, 1]]
    key = unique_ints(np.concatenate([e[:, 0] * n_nodes + e[:, 1],
                                      e[:, 1] * n_nodes + e[:, 0]]))[0]
    both = np.stack([key // n_nodes, key % n_nodes], axis=1)  # sorted by (from, to)
    node_pts = np.zeros((n_nodes, 3))
    node_pts[weld] = pts
    lengths = np.linalg.norm(node_pts[both[:, 0]] - node_pts[both[:, 1]], axis=1)
    indptr = np.zeros(n_nodes + 1, np.int64)
    np.cumsum(np.bincount(both[:, 0], minlength=n_nodes), out=indptr[1:])
    return weld, indptr, both[:, 1].copy(), lengths, node_pts


def unimportant_balls(points: np.ndarray, faces: np.ndarray, source: np.ndarray,
                      centers: np.ndarray, radii: np.ndarray, *, min_ratio: float,
                      cap_mm: float, contact_mm: float,
                      tree: tuple | None = None) -> np.ndarray:
    """(k,) bool: balls (source sample index (k,), centres (k,3), radii (k,), mm) whose
    contacts all lie within geodesic distance min(min_ratio r, cap_mm) of their sample.

    points : (n, 3) the samples (mesh vertices); faces : (m, 3) the mesh triangles.
    tree : :func:`.kdtree.build_tree` of ``points`` if the caller has it (built here if not).
    """
    if len(radii) == 0 or min_ratio <= 0 or cap_mm <= 0:
        return np.zeros(len(radii), bool)
    pts = np.ascontiguousarray(points, dtype=np.float64)
    src = np.ascontiguousarray(source, dtype=np.int64)
    ctr = np.ascontiguousarray(centers, dtype=np.float64)
    rad = np.ascontiguousarray(radii, dtype=np.float64)
    cutoff = np.minimum(float(min_ratio) * rad, float(cap_mm))
    if tree is None:
        tree = build_tree(pts)
    # a contact at straight distance >= the cutoff is farther along the surface too:
    # those balls (sheets, tubes: most of them) are important without a search
    near = np.flatnonzero(~_far_contact(tree, pts, src, ctr, (rad + contact_mm) ** 2,
                                        cutoff ** 2))
    out = np.zeros(len(rad), bool)
    if len(near) == 0:
        return out
    weld, indptr, indices, lengths, node_pts = surface_graph(pts, faces)
    out[near] = _unimportant(tree, weld, indptr, indices, lengths, node_pts, src[near],
                             ctr[near], rad[near], cutoff[near], float(contact_mm),
                             nb.get_num_threads())
    return out


@nb.njit(parallel=True, cache=True)
def _far_contact(tree: tuple, points: np.ndarray, source: np.ndarray, centers: np.ndarray,
                 contact2: np.ndarray, cut2: np.ndarray) -> np.ndarray:
    out = np.zeros(len(source), np.bool_)
    for b in nb.prange(len(source)):
        out[b] = _has_far_contact(tree, centers[b], contact2[b], points[source[b]], cut2[b])
    return out


@nb.njit(parallel=True, cache=True)
def _unimportant(tree: tuple, weld: np.ndarray, indptr: np.ndarray, indices: np.ndarray,
                 lengths: np.ndarray, node_pts: np.ndarray, source: np.ndarray,
                 centers: np.ndarray, radii: np.ndarray, cutoff: np.ndarray,
                 contact_mm: float, n_threads: int) -> np.ndarray:
    k = len(radii)
    n_nodes = len(indptr) - 1
    out = np.zeros(k, np.bool_)
    for w in nb.prange(n_threads):
        dist = np.full(n_nodes, np.inf)
        target = np.zeros(n_nodes, np.bool_)
        touched = np.empty(1024, np.int64)
        heap_key = np.empty(1024)
        heap_val = np.empty(1024, np.int64)
        buf = np.empty(8 * _MAX_CONTACTS, np.int64)
        for b in range(w, k, n_threads):
            s0 = source[b]
            rc2 = (radii[b] + contact_mm) ** 2
            ws = weld[s0]
            p0, p1, p2 = node_pts[ws, 0], node_pts[ws, 1], node_pts[ws, 2]
            count = gather_within(tree, centers[b], rc2, buf)
            if count > len(buf):
                continue  # more contacts than the buffer holds: keep the ball
            m = count
            step = max(1, (m + _MAX_CONTACTS - 1) // _MAX_CONTACTS)
            n_targets = 0
            t0 = t1 = t2 = 0.0
            for u in range(0, m, step):
                g = weld[buf[u]]
                if not target[g]:
                    target[g] = True
                    n_targets += 1
                    t0 += node_pts[g, 0]
                    t1 += node_pts[g, 1]
                    t2 += node_pts[g, 2]
            if n_targets == 0:
                continue
            t0, t1, t2 = t0 / n_targets, t1 / n_targets, t2 / n_targets
            t_r, far_d, far_g = 0.0, -1.0, -1
            for u in range(0, m, step):
                g = weld[buf[u]]
                t_r = max(t_r, np.sqrt((node_pts[g, 0] - t0) ** 2 + (node_pts[g, 1] - t1) ** 2
                                       + (node_pts[g, 2] - t2) ** 2))
                e2 = ((node_pts[g, 0] - p0) ** 2 + (node_pts[g, 1] - p1) ** 2
                      + (node_pts[g, 2] - p2) ** 2)
                if e2 > far_d:
                    far_d, far_g = e2, g
            # first the farthest contact alone, with its exact straight-line bound (the
            # search stays in the ellipse p–contact): usually it is out of reach
            ok, touched, heap_key, heap_val = _all_reached(
                weld[s0], cutoff[b], 1, target, far_g, node_pts[far_g, 0], node_pts[far_g, 1],
                node_pts[far_g, 2], 0.0, dist, touched, heap_key, heap_val, indptr, indices,
                lengths, node_pts)
            if ok:
                ok, touched, heap_key, heap_val = _all_reached(
                    weld[s0], cutoff[b], n_targets, target, -1, t0, t1, t2, t_r, dist,
                    touched, heap_key, heap_val, indptr, indices, lengths, node_pts)
            out[b] = ok
            for u in range(0, m, step):
                target[weld[buf[u]]] = False
    return out


@nb.njit(cache=True)
def _has_far_contact(tree: tuple, c: np.ndarray, rc2: float, p: np.ndarray,
                     cut2: float) -> bool:
    """Is there a sample x with |x - c|² <= rc2 and |x - p|² >= cut2? (depth first,
    stops at the first; prunes nodes outside the contact ball or inside B(p, cut))."""
    pts, perm, inode, fnode = tree
    stack = np.empty(128, np.int64)
    stack[0] = 0
    top = 1
    while top > 0:
        top -= 1
        node = stack[top]
        if box_dist2(c[0], c[1], c[2], fnode, node) > rc2:
            continue
        far2 = 0.0  # farthest box corner from p
        for d in range(3):
            far2 += max(abs(fnode[node, d] - p[d]), abs(fnode[node, 3 + d] - p[d])) ** 2
        if far2 < cut2:
            continue
        if inode[node, 2] < 0:
            for i in range(inode[node, 0], inode[node, 1]):
                dc = (pts[i, 0] - c[0]) ** 2 + (pts[i, 1] - c[1]) ** 2 + (pts[i, 2] - c[2]) ** 2
                dp = (pts[i, 0] - p[0]) ** 2 + (pts[i, 1] - p[1]) ** 2 + (pts[i, 2] - p[2]) ** 2
                if dc <= rc2 and dp >= cut2:
                    return True
            continue
        stack[top] = inode[node, 2]
        stack[top + 1] = inode[node, 3]
        top += 2
    return False


@nb.njit(cache=True)
def _all_reached(start: int, cutoff: float, n_targets: int, target: np.ndarray,
                 only: int, t0: float, t1: float, t2: float, t_r: float,
                 dist: np.ndarray, touched: np.ndarray, heap_key: np.ndarray,
                 heap_val: np.ndarray, indptr: np.ndarray, indices: np.ndarray,
                 lengths: np.ndarray, node_pts: np.ndarray) -> tuple:
    """Dijkstra from ``start`` up to ``cutoff``: True if every target node is reached
    (the nodes flagged in ``target``, or node ``only`` alone if it is >= 0).

    A node x is not expanded when d(x) + (its straight distance to the targets'
    bounding sphere (t0, t1, t2; t_r)) >= cutoff: no path through it reaches a
    target in time (A*-style pruning with an admissible bound; the searched region
    shrinks from a geodesic disc to the lens between p and its contacts).
    Resets ``dist`` on the nodes it touched; returns the (possibly grown) work arrays."""
    n_touched = 0
    size = 0
    dist[start] = 0.0
    touched, n_touched = _push_touched(touched, n_touched, start)
    heap_key, heap_val, size = _heap_push(heap_key, heap_val, size, 0.0, start)
    reached = 0
    while size > 0:
        d, v, size = _heap_pop(heap_key, heap_val, size)
        if d > dist[v]:
            continue  # stale entry
        if d >= cutoff:
            break
        if (target[v] and only < 0) or v == only:
            reached += 1
            if reached == n_targets:
                break
        for e in range(indptr[v], indptr[v + 1]):
            u = indices[e]
            nd = d + lengths[e]
            if nd < dist[u] and nd < cutoff:
                h = np.sqrt((node_pts[u, 0] - t0) ** 2 + (node_pts[u, 1] - t1) ** 2
                            + (node_pts[u, 2] - t2) ** 2) - t_r
                if nd + max(h, 0.0) >= cutoff:
                    continue
                if dist[u] == np.inf:
                    touched, n_touched = _push_touched(touched, n_touched, u)
                dist[u] = nd
                heap_key, heap_val, size = _heap_push(heap_key, heap_val, size, nd, u)
    for t in range(n_touched):
        dist[touched[t]] = np.inf
    return reached >= n_targets, touched, heap_key, heap_val


@nb.njit(cache=True)
def _push_touched(touched: np.ndarray, n: int, v: int) -> tuple:
    if n == len(touched):
        grown = np.empty(2 * len(touched), np.int64)
        grown[:n] = touched
        touched = grown
    touched[n] = v
    return touched, n + 1


@nb.njit(cache=True)
def _heap_push(keys: np.ndarray, vals: np.ndarray, size: int, key: float, val: int) -> tuple:
    if size == len(keys):
        gk = np.empty(2 * len(keys))
        gv = np.empty(2 * len(keys), np.int64)
        gk[:size] = keys
        gv[:size] = vals
        keys, vals = gk, gv
    i = size
    keys[i], vals[i] = key, val
    while i > 0:
        parent = (i - 1) // 2
        if keys[parent] <= keys[i]:
            break
        keys[parent], keys[i] = keys[i], keys[parent]
        vals[parent], vals[i] = vals[i], vals[parent]
        i = parent
    return keys, vals, size + 1


@nb.njit(cache=True)
def _heap_pop(keys: np.ndarray, vals: np.ndarray, size: int) -> tuple:
    key, val = keys[0], vals[0]
    size -= 1
    keys[0], vals[0] = keys[size], vals[size]
    i = 0
    while True:
        a, b, low = 2 * i + 1, 2 * i + 2, i
        if a < size and keys[a] < keys[low]:
            low = a
        if b < size and keys[b] < keys[low]:
            low = b
        if low == i:
            break
        keys[low], keys[i] = keys[i], keys[low]
        vals[low], vals[i] = vals[i], vals[low]
        i = low
    return key, val, size
