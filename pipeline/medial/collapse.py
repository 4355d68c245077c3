"""Short-edge collapse for the MAT input: a CAD tessellation's slivers made coarse.

A CAD export tessellates each face with as few triangles as its chord tolerance
allows: fans of long slivers whose short edges (the fine chords of a hole) are far
below the MAT's target edge. Every refinement of such a mesh multiplies the slivers
(measured on the 60 x 40 x 10 box with a 2,500-segment hole: longest-edge bisection
to 4/3 target gave 1.55M faces), so they are collapsed first.

Greedy half-edge collapse, shortest edge first (Hoppe et al. 1993, without the
energy): the removed vertex moves onto the kept one, so kept vertices stay on the
input surface. A collapse is refused unless

* the removed vertex lies in a smooth region (no incident edge sharper than
  ``sharp_deg``), or on a feature line (exactly two sharp edges) and the collapsed
  edge is one of them — feature lines and corners keep their shape;
* the link condition holds (the edge's end points share exactly the two opposite
  vertices; Dey et al. 1999): the topology of a closed manifold is kept;
* no surviving face turns by more than ``max_turn_deg`` or becomes degenerate.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from pipeline.core.mesh import Mesh
from pipeline.core.meshops import compact
from pipeline.core.topology import edge_stats

__all__ = ["collapse_short_edges"]


def collapse_short_edges(mesh: Mesh, min_edge_mm: float, *, sharp_deg: float,
                         max_turn_deg: float, max_sweeps: int = 64) -> tuple[Mesh, int]:
    """(mesh without edges shorter than ``min_edge_mm`` where they may go, number of
    collapses). ``mesh`` must be a closed, consistently oriented manifold (mm); it is
    not modified. Vertices keep their positions; removed ones are dropped. A result
    that is not closed and oriented with the input's Euler characteristic is refused
    (the input comes back, 0 collapses)."""
    if mesh.n_faces < 8 or min_edge_mm <= 0.0:
        return mesh, 0
    faces = np.array(mesh.faces, dtype=np.int64)  # writable copy: the kernel edits it
    alive = np.ones(len(faces), dtype=np.bool_)
    n_collapsed = _collapse(np.ascontiguousarray(mesh.vertices, dtype=np.float64), faces,
                            alive, float(min_edge_mm), math.cos(math.radians(sharp_deg)),
                            math.cos(math.radians(max_turn_deg)), int(max_sweeps))
    if n_collapsed == 0:
        return mesh, 0
    out = compact(np.asarray(mesh.vertices), faces[alive])
    if _euler(out) != _euler(mesh) or not edge_stats(out.faces).is_closed_oriented:
        return mesh, 0  # the checks above should make this unreachable; keep the input
    return out, int(n_collapsed)


def _euler(mesh: Mesh) -> int:
    """V - E + F over the vertices faces use."""
    used = int(np.count_nonzero(np.bincount(mesh.faces.ravel(), minlength=mesh.n_vertices)))
    return used - edge_stats(mesh.faces).n_edges + mesh.n_faces


@nb.njit(cache=True)
def _cross(v, a, b, c):  # noqa: ANN001, ANN202
    """Twice the area vector of triangle (a, b, c), as three floats."""
    e1x, e1y, e1z = v[b, 0] - v[a, 0], v[b, 1] - v[a, 1], v[b, 2] - v[a, 2]
    e2x, e2y, e2z = v[c, 0] - v[a, 0], v[c, 1] - v[a, 1], v[c, 2] - v[a, 2]
    return e1y * e2z - e1z * e2y, e1z * e2x - e1x * e2z, e1x * e2y - e1y * e2x


@nb.njit(cache=True)
def _set_normal(v, faces, f, fn):  # noqa: ANN001, ANN202
    x, y, z = _cross(v, faces[f, 0], faces[f, 1], faces[f, 2])
    length = np.sqrt(x * x + y * y + z * z)
    scale = 1.0 / length if length > 0.0 else 0.0
    fn[f, 0], fn[f, 1], fn[f, 2] = x * scale, y * scale, z * scale


@nb.njit(cache=True)
def _has(faces, f, x):  # noqa: ANN001, ANN202
    return faces[f, 0] == x or faces[f, 1] == x or faces[f, 2] == x


@nb.njit(cache=True)
def _star(u, faces, alive, head, nxt, out):  # noqa: ANN001, ANN202
    """The number of alive faces around u; the first len(out) of them into out."""
    k = 0
    node = head[u]
    while node >= 0:
        f = node // 3
        if alive[f] and _has(faces, f, u):
            if k < len(out):
                out[k] = f
            k += 1
        node = nxt[node]
    return k


@nb.njit(cache=True)
def _is_sharp(fn, faces, star, k, b, cos_sharp):  # noqa: ANN001, ANN202
    """Whether the edge from star[:k]'s centre to b is sharp (a non-manifold one is)."""
    first = -1
    found = 0
    for i in range(k):
        f = star[i]
        if _has(faces, f, b):
            if found == 0:
                first = f
            elif found > 1 or (fn[first, 0] * fn[f, 0] + fn[first, 1] * fn[f, 1]
                               + fn[first, 2] * fn[f, 2]) < cos_sharp:
                return True
            found += 1
    return found != 2


@nb.njit(cache=True)
def _may_move(u, w, fn, faces, star, k, stamp, tick, cos_sharp):  # noqa: ANN001, ANN202
    """Whether u may slide onto w: no sharp edge at u, or two with (u, w) one of them."""
    count = 0
    for i in range(k):
        f = star[i]
        for c in range(3):
            x = faces[f, c]
            if x != u and stamp[x] != tick:
                stamp[x] = tick
                if _is_sharp(fn, faces, star, k, x, cos_sharp):
                    count += 1
                    if count > 2:
                        return False
    return count == 0 or (count == 2 and _is_sharp(fn, faces, star, k, w, cos_sharp))


@nb.njit(cache=True)
def _try_collapse(u, w, v, fn, faces, alive, head, tail, nxt, star_u, star_w, stamp, tick,
                  cos_turn):  # noqa: ANN001, ANN202
    """Collapse u onto w if the link condition and the normal check allow it."""
    ku = _star(u, faces, alive, head, nxt, star_u)
    kw = _star(w, faces, alive, head, nxt, star_w)
    # link condition: u and w share exactly the two vertices opposite their edge
    for i in range(kw):
        f = star_w[i]
        for c in range(3):
            stamp[faces[f, c]] = tick
    common = 0
    tick2 = tick + 1
    for i in range(ku):
        f = star_u[i]
        for c in range(3):
            x = faces[f, c]
            if x != u and x != w and stamp[x] == tick:
                common += 1
                stamp[x] = tick2  # count each vertex once
    if common != 2 or (ku <= 3 and kw <= 3):
        return False
    for i in range(ku):
        f = star_u[i]
        if _has(faces, f, w):
            continue
        a, b, c = faces[f, 0], faces[f, 1], faces[f, 2]
        x, y, z = _cross(v, w if a == u else a, w if b == u else b, w if c == u else c)
        length = np.sqrt(x * x + y * y + z * z)
        dot = fn[f, 0] * x + fn[f, 1] * y + fn[f, 2] * z
        if length <= 0.0 or dot < cos_turn * length:
            return False
    for i in range(ku):
        f = star_u[i]
        if _has(faces, f, w):
            alive[f] = False
        else:
            for c in range(3):
                if faces[f, c] == u:
                    faces[f, c] = w
            _set_normal(v, faces, f, fn)
    # w inherits u's face list
    if head[u] >= 0:
        if head[w] < 0:
            head[w] = head[u]
        else:
            nxt[tail[w]] = head[u]
        tail[w] = tail[u]
    head[u] = -1
    return True


@nb.njit(cache=True)
def _collapse(v, faces, alive, min_len, cos_sharp, cos_turn, max_sweeps):  # noqa: ANN001, ANN202
    n_v = len(v)
    m = len(faces)
    head = np.full(n_v, -1, np.int64)
    tail = np.full(n_v, -1, np.int64)
    nxt = np.full(3 * m, -1, np.int64)
    for node in range(3 * m):
        x = faces[node // 3, node % 3]
        if head[x] < 0:
            head[x] = node
        else:
            nxt[tail[x]] = node
        tail[x] = node
    fn = np.empty((m, 3))
    for f in range(m):
        _set_normal(v, faces, f, fn)
    removed = np.zeros(n_v, np.bool_)
    stamp = np.zeros(n_v, np.int64)
    tick = 1
    cap = 64
    star_u = np.empty(cap, np.int64)
    star_w = np.empty(cap, np.int64)
    total = 0
    for _ in range(max_sweeps):
        # this sweep's short edges, each once (a < b along a face), shortest first
        ea = np.empty(3 * m, np.int64)
        eb = np.empty(3 * m, np.int64)
        el = np.empty(3 * m)
        k = 0
        for f in range(m):
            if not alive[f]:
                continue
            for c in range(3):
                a, b = faces[f, c], faces[f, (c + 1) % 3]
                if a < b:
                    dx, dy, dz = v[a, 0] - v[b, 0], v[a, 1] - v[b, 1], v[a, 2] - v[b, 2]
                    length = np.sqrt(dx * dx + dy * dy + dz * dz)
                    if length < min_len:
                        ea[k], eb[k], el[k] = a, b, length
                        k += 1
        done = 0
        for i in np.argsort(el[:k]):
            a, b = ea[i], eb[i]
            if removed[a] or removed[b]:
                continue
            ka = _star(a, faces, alive, head, nxt, star_u)
            kb = _star(b, faces, alive, head, nxt, star_w)
            if ka >= cap or kb >= cap:  # a very high valence: leave it
                continue
            linked = False
            for j in range(ka):
                if _has(faces, star_u[j], b):
                    linked = True
            if not linked:
                continue
            tick += 2
            u, w = -1, -1
            if _may_move(a, b, fn, faces, star_u, ka, stamp, tick, cos_sharp):
                u, w = a, b
            else:
                tick += 2
                if _may_move(b, a, fn, faces, star_w, kb, stamp, tick, cos_sharp):
                    u, w = b, a
            if u < 0:
                continue
            tick += 2
            if _try_collapse(u, w, v, fn, faces, alive, head, tail, nxt, star_u, star_w,
                             stamp, tick, cos_turn):
                removed[u] = True
                done += 1
        total += done
        if done == 0:
            break
    return total
