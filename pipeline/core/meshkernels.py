"""Compiled kernels behind core's mesh functions (numba, ``cache=True``).

One implementation each of what ingest, prepare, medial and export do on millions of
corners, edges and faces: a stable LSD radix argsort of integer rows (unique values,
rows and sorted cells), weld cells grouped with an open-addressing hash table (linear
probing, load <= 1/2), counting sorts into per-vertex buckets (duplicate faces, edge
incidence, faces per shell), union-find components (path halving; Tarjan 1975),
per-shell volumes and boxes, and ray parity (Möller & Trumbore 1997).

Why: numpy 2.4's ``argsort`` (behind ``np.unique``) measured 0.16 s on 655k int64 and
6.4 s on 12M on the 2-core box, where these are linear. Arrays as large as the input
are allocated by the callers with numpy and passed in: numpy asks for huge pages, a
numba allocation faults in 4 KiB pages (first touch ~1.1 ms/MB on the box, numpy's
~0.25 ms/MB).

The wrappers in ``mesh``, ``unique``, ``meshops`` and ``topology`` validate their input
and pass it as C-contiguous int64 / float64 arrays made read-only with :func:`frozen`
(a Mesh's arrays are read-only, and numba compiles a kernel once per such flag), so
each kernel has one signature; index arrays must be in range (a kernel does not check).
"""

from __future__ import annotations

import numba as nb
import numpy as np

__all__ = ["frozen", "radix_argsort_rows", "sorted_groups", "weld_work", "weld_cells",
           "gather_rows", "compact_faces", "bad_faces", "face_components", "faces_by_label",
           "shell_stats", "triangles_volume", "ray_parity", "edge_counts"]

_M1 = np.uint64(0xFF51AFD7ED558CCD)
_M2 = np.uint64(0xC4CEB9FE1A85EC53)
_P0 = np.uint64(0x9E3779B97F4A7C15)
_P1 = np.uint64(0xC2B2AE3D27D4EB4F)
_P2 = np.uint64(0x165667B19E3779F9)
#: corners hashed before their probes (see weld_cells)
_BATCH = 64
_LOW63 = np.int64(0x7FFFFFFFFFFFFFFF)
_INT64_MIN = np.int64(-0x8000000000000000)
#: terms summed in plain float64 before they join the compensated total
_BLOCK = 256
#: buckets up to this size are searched pairwise, larger ones sorted
_SMALL_BUCKET = 48


def frozen(array: np.ndarray, dtype: type) -> np.ndarray:
    """``array`` as a read-only C-contiguous ``dtype`` array (a view where it already is
    one): the one form kernel inputs take."""
    out: np.ndarray = np.ascontiguousarray(array, dtype=dtype).view()
    out.flags.writeable = False
    return out


# --- sorting -------------------------------------------------------------------------

@nb.njit(cache=True)
def _scatter(key, perm, key_to, perm_to, shift, digit, start):  # noqa: ANN001, ANN202
    for i in range(len(key)):
        b = np.int64((key[i] >> shift) & digit)
        at = start[b]
        start[b] = at + 1
        key_to[at] = key[i]
        perm_to[at] = perm[i]


@nb.njit(cache=True)
def _radix(key, perm, key_tmp, perm_tmp, bits):  # noqa: ANN001, ANN202
    """Stable sort of the pairs (key, perm), in place, by the low ``bits`` bits of the
    uint64 ``key``, in digits of at most 8 bits (``*_tmp``: work arrays as long; 8-bit
    digits sorted 655k weld cells in 0.036 s where 16-bit ones took 0.062 s, and 6M
    40-bit keys in 0.17 s against 0.22 s: the counts stay in L1)."""
    n = len(key)
    n_pass = (bits + 7) // 8
    if n_pass == 0:
        return
    width = (bits + n_pass - 1) // n_pass
    digit = np.uint64((1 << width) - 1)
    start = np.zeros((1 << width) + 1, np.int64)
    moved = 0
    for p in range(n_pass):
        shift = np.uint64(p * width)
        start[:] = 0
        src = key if moved % 2 == 0 else key_tmp
        for i in range(n):
            start[np.int64((src[i] >> shift) & digit) + 1] += 1
        if start.max() == n:  # one digit value throughout: nothing moves
            continue
        for b in range(1 << width):
            start[b + 1] += start[b]
        if moved % 2 == 0:
            _scatter(key, perm, key_tmp, perm_tmp, shift, digit, start)
        else:
            _scatter(key_tmp, perm_tmp, key, perm, shift, digit, start)
        moved += 1
    if moved % 2:
        key[:] = key_tmp
        perm[:] = perm_tmp


@nb.njit(cache=True)
def _column_key(rows, col, perm, key):  # noqa: ANN001, ANN202
    """key[i] = rows[perm[i], col] - min (as uint64); returns the bits it spans."""
    lo = hi = rows[0, col]
    for i in range(len(rows)):
        lo = min(lo, rows[i, col])
        hi = max(hi, rows[i, col])
    for i in range(len(rows)):
        key[i] = np.uint64(rows[perm[i], col]) - np.uint64(lo)
    span = np.uint64(hi) - np.uint64(lo)
    bits = 0
    while bits < 64 and (span >> np.uint64(bits)) != 0:
        bits += 1
    return bits


@nb.njit(cache=True)
def radix_argsort_rows(rows, work):  # noqa: ANN001, ANN201
    """Stable argsort of (n, d) int64 ``rows`` in lexicographic order (column 0 first,
    signed), LSD radix, in the (4, >= n) int64 ``work``: returns ``work[0, :n]``;
    ``work[2, :n]`` then holds column 0's sorted values minus their minimum (uint64)."""
    n, d = rows.shape
    perm, perm_tmp = work[0, :n], work[1, :n]
    key, key_tmp = work[2, :n].view(np.uint64), work[3, :n].view(np.uint64)
    for i in range(n):
        perm[i] = i
    if n == 0:
        return perm
    for col in range(d - 1, -1, -1):
        _radix(key, perm, key_tmp, perm_tmp, _column_key(rows, col, perm, key))
    return perm


@nb.njit(cache=True)
def _argsort_rows(rows, work):  # noqa: ANN001, ANN202
    """:func:`radix_argsort_rows` in ``work`` if it is long enough, else in its own."""
    if work.shape[1] < len(rows):
        work = np.empty((4, len(rows)), np.int64)
    return radix_argsort_rows(rows, work)


@nb.njit(cache=True)
def sorted_groups(rows, inverse, first, counts, work):  # noqa: ANN001, ANN201
    """``np.unique(rows, axis=0, return_index, return_inverse, return_counts)`` of (n, d)
    int64 ``rows`` into the (n,) int64 ``inverse``, ``first``, ``counts``; ``work`` is
    (4, n) int64. Returns the number of unique rows k (``first[:k]``, ``counts[:k]``)."""
    n, d = rows.shape
    perm = radix_argsort_rows(rows, work)
    key = work[2, :n].view(np.uint64)
    k = 0
    for r in range(n):
        i = perm[r]
        new = r == 0
        if not new:
            if d == 1:
                new = key[r] != key[r - 1]
            else:
                j = perm[r - 1]
                for c in range(d):
                    if rows[i, c] != rows[j, c]:
                        new = True
                        break
        if new:
            first[k] = i
            counts[k] = 0
            k += 1
        counts[k - 1] += 1
        inverse[i] = k - 1
    return k


# --- weld, compaction, face clean-up -------------------------------------------------

@nb.njit(cache=True, inline="always")
def _hash3(c0, c1, c2):  # noqa: ANN001, ANN202
    """Hash of a cell: a multiplicative combination, then MurmurHash3's 64-bit finaliser."""
    h = np.uint64(c0) * _P0 + np.uint64(c1) * _P1 + np.uint64(c2) * _P2
    h ^= h >> np.uint64(33)
    h *= _M1
    h ^= h >> np.uint64(33)
    h *= _M2
    h ^= h >> np.uint64(33)
    return h


@nb.njit(cache=True, inline="always")
def _slot3(table, keys, c0, c1, c2, s):  # noqa: ANN001, ANN202
    """Slot of cell (c0, c1, c2) in ``table`` (group ids into ``keys``, -1 = empty),
    probing from slot ``s``: the one holding it, else the empty one where it goes."""
    mask = len(table) - 1
    while True:
        g = table[s]
        if g < 0 or (keys[g, 0] == c0 and keys[g, 1] == c1 and keys[g, 2] == c2):
            return s
        s = (s + 1) & mask


@nb.njit(cache=True)
def _rehash(keys, k, cap):  # noqa: ANN001, ANN202
    table = np.full(cap, -1, np.int32)
    mask = np.uint64(cap - 1)
    for g in range(k):
        c0, c1, c2 = keys[g, 0], keys[g, 1], keys[g, 2]
        table[_slot3(table, keys, c0, c1, c2, np.int64(_hash3(c0, c1, c2) & mask))] = g
    return table


@nb.njit(cache=True, inline="always")
def _cell(points, bits, i, j, tolerance):  # noqa: ANN001, ANN202
    if tolerance > 0.0:
        return np.int64(np.rint(points[i, j] / tolerance))
    b = bits[i, j]  # the float's bits, mapped so that signed integer order is float order
    if b == _INT64_MIN:  # -0.0 is 0.0
        b = 0
    return b ^ _LOW63 if b < 0 else b


def weld_work(n: int, n_cells: int) -> tuple[np.ndarray, ...]:
    """Arrays of :func:`weld_cells` for n points: (group (n,) int32, then its work: keys,
    first, table, sort) sized for ``n_cells`` cells (more grow them in the kernel)."""
    if n >= 2**31:
        raise ValueError(f"{n} points: more than the int32 cell numbers can count")
    hint = max(n_cells, 0) + 2 * _BATCH
    cap = 1 << max(4, int(2 * hint - 1).bit_length())
    return (np.empty(n, np.int32), np.empty((hint, 3), np.int64), np.empty(hint, np.int64),
            np.full(cap, -1, np.int32), np.empty((4, hint), np.int64))


@nb.njit(cache=True)
def weld_cells(points, tolerance, group, keys, first, table, work):  # noqa: ANN001, ANN201
    """Cells of (n, 3) float64 ``points`` (``rint(x / tolerance)``, or the value itself
    when ``tolerance`` is 0, -0.0 = 0.0), numbered in lexicographic order of the cells
    into the int32 ``group`` (arrays from :func:`weld_work`). Returns each cell's first
    point, (k,) int64 (a view of ``first`` or of its grown copy)."""
    n = len(points)
    lo = k = 0
    while True:
        lo, k = _hash_cells(points, tolerance, group, keys, first, table, lo, k)
        if lo >= n:
            break
        if k + _BATCH > len(keys):  # rare (open meshes, soups): grown out of the hot loop
            more = np.empty((2 * len(keys), 3), np.int64)
            more[:k] = keys[:k]
            keys = more
            more_first = np.empty(2 * len(first), np.int64)
            more_first[:k] = first[:k]
            first = more_first
        if 2 * (k + _BATCH) > len(table):
            table = _rehash(keys, k, 2 * len(table))
    perm = _argsort_rows(keys[:k], work)
    rank = keys[:k, 0]  # the cells are sorted: their columns are free
    for r in range(k):
        rank[perm[r]] = r
    for i in range(n):
        group[i] = rank[group[i]]
    sorted_first = keys[:k, 1]
    for r in range(k):
        sorted_first[r] = first[perm[r]]
    first[:k] = sorted_first
    return first[:k]


@nb.njit(cache=True)
def gather_rows(points, ids, out):  # noqa: ANN001, ANN201
    """out[r] = points[ids[r]] for (n, 3) float64 ``points`` (``points[ids]`` took 5-6x as
    long for 655k random rows)."""
    for r in range(len(ids)):
        out[r, 0], out[r, 1], out[r, 2] = points[ids[r], 0], points[ids[r], 1], points[ids[r], 2]
    return out


@nb.njit(cache=True)
def _hash_cells(points, tolerance, group, keys, first, table, lo, k):  # noqa: ANN001, ANN202
    """Group the points from ``lo`` on into ``table`` / ``keys`` / ``first`` (k groups so
    far), a batch at a time, until done or a batch might not fit; returns (where it
    stopped, k). No array is replaced in here: the loop stays free of reference counts."""
    n = len(points)
    bits = points.view(np.int64)
    cells = np.empty((_BATCH, 3), np.int64)
    slots = np.empty(_BATCH, np.int64)
    mask = np.uint64(len(table) - 1)
    while lo < n:
        if k + _BATCH > len(keys) or 2 * (k + _BATCH) > len(table):
            return lo, k
        hi = min(lo + _BATCH, n)
        # cells and hashes of a batch first: the table probes below then overlap in
        # the memory system instead of each waiting for its hash
        for i in range(lo, hi):
            c0 = cells[i - lo, 0] = _cell(points, bits, i, 0, tolerance)
            c1 = cells[i - lo, 1] = _cell(points, bits, i, 1, tolerance)
            c2 = cells[i - lo, 2] = _cell(points, bits, i, 2, tolerance)
            slots[i - lo] = np.int64(_hash3(c0, c1, c2) & mask)
        for i in range(lo, hi):
            c0, c1, c2 = cells[i - lo, 0], cells[i - lo, 1], cells[i - lo, 2]
            s = _slot3(table, keys, c0, c1, c2, slots[i - lo])
            g = table[s]
            if g < 0:
                keys[k, 0], keys[k, 1], keys[k, 2] = c0, c1, c2
                first[k] = i
                table[s] = g = k
                k += 1
            group[i] = g
        lo = hi
    return lo, k


@nb.njit(cache=True)
def compact_faces(faces, keep, out, used):  # noqa: ANN001, ANN201
    """Renumber the (m, 3) ``faces`` with ``keep`` (m,) into the int32 ``out`` (as many
    rows as kept faces) over the vertices they use, in ascending order; ``used`` is
    (n_vertices,) int64 work. Returns u: ``used[:u]`` are those vertex ids."""
    new = used  # marks first, then the new numbers; the ids go to its front as found
    new[:] = -1
    for i in range(len(faces)):
        if keep[i]:
            for j in range(3):
                new[faces[i, j]] = 0
    u = 0
    for v in range(len(new)):
        if new[v] == 0:
            new[v] = u
            u += 1
    r = 0
    for i in range(len(faces)):
        if keep[i]:
            for j in range(3):
                out[r, j] = new[faces[i, j]]
            r += 1
    u = 0
    for v in range(len(new)):  # new[v] >= u for every v, so the front is free
        if new[v] >= 0:
            new[u] = v
            u += 1
    return u


@nb.njit(cache=True)
def faces_by_label(label, order, start):  # noqa: ANN001, ANN201
    """Counting sort of the ids i with ``label[i] >= 0`` by label into ``order``,
    ascending within a label; the (n + 1,) int64 ``start`` (n labels) becomes the
    bounds: label l is ``order[start[l]:start[l + 1]]``."""
    n = len(start) - 1
    start[:] = 0
    for x in label:
        if x >= 0:
            start[x + 1] += 1
    for x in range(n):
        start[x + 1] += start[x]
    for i in range(len(label)):  # start[l] walks to the end of l = the start of l + 1
        if label[i] >= 0:
            order[start[label[i]]] = i
            start[label[i]] += 1
    for x in range(n, 0, -1):
        start[x] = start[x - 1]
    start[0] = 0


@nb.njit(cache=True, inline="always")
def _area(v, a, b, c):  # noqa: ANN001, ANN202
    """As ``core.mesh.triangle_areas``: half the norm of (v_b - v_a) x (v_c - v_a)."""
    ux, uy, uz = v[b, 0] - v[a, 0], v[b, 1] - v[a, 1], v[b, 2] - v[a, 2]
    wx, wy, wz = v[c, 0] - v[a, 0], v[c, 1] - v[a, 1], v[c, 2] - v[a, 2]
    cx, cy, cz = uy * wz - uz * wy, uz * wx - ux * wz, ux * wy - uy * wx
    return 0.5 * np.sqrt(cx * cx + cy * cy + cz * cz)


@nb.njit(cache=True)
def bad_faces(vertices, faces, area_tolerance, keep, low, order, start, rest):  # noqa: ANN001, ANN201
    """Faces to keep, into the (m,) bool ``keep``: not degenerate (a repeated index or
    area <= ``area_tolerance``) and not over the vertex set of an earlier kept face.
    Work: ``low``, ``order`` (m,), ``start`` (n_vertices + 1,), ``rest`` (m, 2) int64.
    Returns (n_degenerate, n_duplicate, n_unused), n_unused: the vertices no
    non-degenerate face uses (what no kept face uses when nothing is dropped).

    Faces go to the bucket of their smallest vertex (counting sort) with their other
    two vertices, sorted, beside them in ``rest``: a bucket is searched without going
    back to ``faces``."""
    m = len(faces)
    used = np.zeros(len(vertices), np.bool_)
    n_degenerate = 0
    for i in range(m):
        a, b, c = faces[i, 0], faces[i, 1], faces[i, 2]
        keep[i] = False
        if a == b or b == c or a == c or _area(vertices, a, b, c) <= area_tolerance:
            n_degenerate += 1
            low[i] = -1
        else:
            low[i] = min(a, b, c)
            used[a] = used[b] = used[c] = True
    faces_by_label(low[:m], order, start)
    for r in range(m - n_degenerate):
        rest[r, 0], rest[r, 1] = _rest(faces, order[r])
    n_duplicate = 0
    for v in range(len(start) - 1):
        if start[v + 1] - start[v] > 1:
            n_duplicate += _first_of_each(order, rest, start[v], start[v + 1], keep)
        elif start[v + 1] > start[v]:
            keep[order[start[v]]] = True
    n_unused = 0
    for v in range(len(vertices)):
        n_unused += not used[v]
    return n_degenerate, n_duplicate, n_unused


@nb.njit(cache=True, inline="always")
def _rest(faces, i):  # noqa: ANN001, ANN202
    """The middle and largest vertex of face i."""
    a, b, c = faces[i, 0], faces[i, 1], faces[i, 2]
    return max(min(a, b), min(max(a, b), c)), max(a, b, c)


@nb.njit(cache=True)
def _first_of_each(order, rest, lo, hi, keep):  # noqa: ANN001, ANN202
    """Mark the first of the faces ``order[lo:hi]`` (ascending ids sharing their smallest
    vertex; their other two in ``rest[lo:hi]``) over each vertex set; returns how many
    are repeats."""
    n_repeat = 0
    if hi - lo <= _SMALL_BUCKET:
        for x in range(lo, hi):
            keep[order[x]] = True
            for y in range(lo, x):
                if keep[order[y]] and rest[y, 0] == rest[x, 0] and rest[y, 1] == rest[x, 1]:
                    keep[order[x]] = False
                    n_repeat += 1
                    break
        return n_repeat
    pair = rest[lo:hi]
    perm = _argsort_rows(pair, np.empty((4, hi - lo), np.int64))
    for r in range(hi - lo):
        x = perm[r]
        repeat = r > 0 and pair[x, 0] == pair[perm[r - 1], 0] and \
            pair[x, 1] == pair[perm[r - 1], 1]
        keep[order[lo + x]] = not repeat
        n_repeat += repeat
    return n_repeat


# --- components and shells -------------------------------------------------------------

@nb.njit(cache=True, inline="always")
def _root(parent, v):  # noqa: ANN001, ANN202
    while parent[v] != v:
        parent[v] = parent[parent[v]]
        v = parent[v]
    return v


@nb.njit(cache=True)
def face_components(faces, label, parent):  # noqa: ANN001, ANN201
    """Components of (m, 3) ``faces`` joined through shared vertices, numbered by
    first face into the (m,) int64 ``label``; ``parent`` is (n_vertices,) int64 work.
    Returns their number."""
    for v in range(len(parent)):
        parent[v] = v
    for i in range(len(faces)):
        r0 = _root(parent, faces[i, 0])
        for j in (1, 2):
            r = _root(parent, faces[i, j])
            if r != r0:
                if r < r0:
                    r, r0 = r0, r
                parent[r] = r0
    for i in range(len(faces)):
        label[i] = _root(parent, faces[i, 0])
    number = parent  # no longer needed as a forest: the root -> component map
    number[:] = -1
    n = 0
    for i in range(len(faces)):
        r = label[i]
        if number[r] < 0:
            number[r] = n
            n += 1
        label[i] = number[r]
    return n


@nb.njit(cache=True, inline="always")
def _tet6(ax, ay, az, bx, by, bz, cx, cy, cz):  # noqa: ANN001, ANN202
    """a . (b x c): six times the signed volume of the tetrahedron (origin, a, b, c)."""
    return ax * (by * cz - bz * cy) + ay * (bz * cx - bx * cz) + az * (bx * cy - by * cx)


@nb.njit(cache=True, inline="always")
def _add(total, comp, x):  # noqa: ANN001, ANN202
    """Neumaier's compensated sum: (total + x, the running rounding error)."""
    t = total + x
    if abs(total) >= abs(x):
        comp += (total - t) + x
    else:
        comp += (x - t) + total
    return t, comp


@nb.njit(cache=True)
def shell_stats(vertices, faces, order, start):  # noqa: ANN001, ANN201
    """Per shell (faces ``order[start[s]:start[s + 1]]``): signed enclosed volume about
    the mean of its corners (what ``core.mesh.signed_volume`` of its triangles gives,
    also for an open shell) and bounding box. Returns (volume (n,), box (n, 2, 3)).

    One pass: summed about the shell's first corner p, then moved to the mean m with
    6 V(m) = 6 V(p) - (m - p) . sum(a'xb' + b'xc' + c'xa') (primes: about p), as the
    triple product is linear in each corner."""
    n = len(start) - 1
    volume = np.zeros(n)
    box = np.zeros((n, 2, 3))
    for s in range(n):
        if start[s + 1] == start[s]:
            continue
        f0 = faces[order[start[s]], 0]
        px, py, pz = vertices[f0, 0], vertices[f0, 1], vertices[f0, 2]
        x0 = x1 = px
        y0 = y1 = py
        z0 = z1 = pz
        sx = sy = sz = nx = ny = nz = 0.0
        total = comp = block = 0.0
        for r in range(start[s], start[s + 1]):
            f = order[r]
            a, b, c = faces[f, 0], faces[f, 1], faces[f, 2]
            ux, uy, uz = vertices[a, 0], vertices[a, 1], vertices[a, 2]
            vx, vy, vz = vertices[b, 0], vertices[b, 1], vertices[b, 2]
            wx, wy, wz = vertices[c, 0], vertices[c, 1], vertices[c, 2]
            x0, x1 = min(x0, ux, vx, wx), max(x1, ux, vx, wx)
            y0, y1 = min(y0, uy, vy, wy), max(y1, uy, vy, wy)
            z0, z1 = min(z0, uz, vz, wz), max(z1, uz, vz, wz)
            ax, ay, az = ux - px, uy - py, uz - pz
            bx, by, bz = vx - px, vy - py, vz - pz
            cx, cy, cz = wx - px, wy - py, wz - pz
            sx += ax + bx + cx
            sy += ay + by + cy
            sz += az + bz + cz
            block += _tet6(ax, ay, az, bx, by, bz, cx, cy, cz)
            nx += (ay * bz - az * by) + (by * cz - bz * cy) + (cy * az - cz * ay)
            ny += (az * bx - ax * bz) + (bz * cx - bx * cz) + (cz * ax - cx * az)
            nz += (ax * by - ay * bx) + (bx * cy - by * cx) + (cx * ay - cy * ax)
            if (r - start[s] + 1) % _BLOCK == 0:
                total, comp = _add(total, comp, block)
                block = 0.0
        total, comp = _add(total, comp, block)
        k = 3 * (start[s + 1] - start[s])
        volume[s] = (total + comp - (sx / k * nx + sy / k * ny + sz / k * nz)) / 6.0
        box[s, 0, 0], box[s, 0, 1], box[s, 0, 2] = x0, y0, z0
        box[s, 1, 0], box[s, 1, 1], box[s, 1, 2] = x1, y1, z1
    return volume, box


@nb.njit(cache=True)
def triangles_volume(triangles):  # noqa: ANN001, ANN201
    """Signed volume enclosed by (m, 3, 3) triangles (m > 0), about the mean corner."""
    m = len(triangles)
    ox = oy = oz = 0.0
    for i in range(m):
        for c in range(3):
            ox += triangles[i, c, 0]
            oy += triangles[i, c, 1]
            oz += triangles[i, c, 2]
    ox, oy, oz = ox / (3 * m), oy / (3 * m), oz / (3 * m)
    total = comp = 0.0
    for lo in range(0, m, _BLOCK):
        block = 0.0
        for i in range(lo, min(lo + _BLOCK, m)):
            t = triangles[i]
            block += _tet6(t[0, 0] - ox, t[0, 1] - oy, t[0, 2] - oz,
                           t[1, 0] - ox, t[1, 1] - oy, t[1, 2] - oz,
                           t[2, 0] - ox, t[2, 1] - oy, t[2, 2] - oz)
        total, comp = _add(total, comp, block)
    return (total + comp) / 6.0


@nb.njit(cache=True)
def ray_parity(points, direction, vertices, faces, face_ids):  # noqa: ANN001, ANN201
    """Per point of (p, 3) ``points``: does the ray along ``direction`` cross the faces
    ``face_ids`` an odd number of times? The arithmetic of
    ``topology.point_in_closed_mesh``."""
    dx, dy, dz = direction[0], direction[1], direction[2]
    inside = np.zeros(len(points), np.bool_)
    for f in face_ids:
        a, b, c = faces[f, 0], faces[f, 1], faces[f, 2]
        ax, ay, az = vertices[a, 0], vertices[a, 1], vertices[a, 2]
        e1x, e1y, e1z = vertices[b, 0] - ax, vertices[b, 1] - ay, vertices[b, 2] - az
        e2x, e2y, e2z = vertices[c, 0] - ax, vertices[c, 1] - ay, vertices[c, 2] - az
        px, py, pz = dy * e2z - dz * e2y, dz * e2x - dx * e2z, dx * e2y - dy * e2x
        det = e1x * px + e1y * py + e1z * pz
        if not abs(det) > 1e-18:
            continue
        inv = 1.0 / det
        for k in range(len(points)):
            sx, sy, sz = points[k, 0] - ax, points[k, 1] - ay, points[k, 2] - az
            u = (sx * px + sy * py + sz * pz) * inv
            if not u >= 0 or u > 1:  # most faces: the rest of the test is not needed
                continue
            qx, qy, qz = sy * e1z - sz * e1y, sz * e1x - sx * e1z, sx * e1y - sy * e1x
            v = (qx * dx + qy * dy + qz * dz) * inv
            t = (e2x * qx + e2y * qy + e2z * qz) * inv
            if u >= 0 and v >= 0 and u + v <= 1 and t > 0:
                inside[k] = not inside[k]
    return inside


# --- edges -----------------------------------------------------------------------------

@nb.njit(cache=True)
def edge_counts(faces, other, start):  # noqa: ANN001, ANN201
    """(n_edges, n_boundary, n_nonmanifold, n_misoriented) of (m, 3) int64 faces: edges
    used by one face, by more than two, and manifold edges both faces traverse in the
    same direction. ``other`` (3m,) and ``start`` (n_vertices + 1,) are int64 work.

    Each directed edge goes to the bucket of its smaller vertex as 2 * larger + (it
    runs from smaller to larger); sorting a bucket puts each edge's uses together."""
    n = len(start) - 1
    start[:] = 0
    for i in range(len(faces)):
        for j in range(3):
            start[min(faces[i, j], faces[i, (j + 1) % 3]) + 1] += 1
    for v in range(n):
        start[v + 1] += start[v]
    for i in range(len(faces)):
        for j in range(3):
            a, b = faces[i, j], faces[i, (j + 1) % 3]
            lo = min(a, b)
            other[start[lo]] = 2 * max(a, b) + (a < b)
            start[lo] += 1
    for v in range(n, 0, -1):
        start[v] = start[v - 1]
    start[0] = 0
    n_edges = n_boundary = n_nonmanifold = n_misoriented = 0
    for v in range(n):
        lo, hi = start[v], start[v + 1]
        _sort_span(other, lo, hi)
        r = lo
        while r < hi:
            e = r
            n_forward = 0
            while e < hi and other[e] >> 1 == other[r] >> 1:
                n_forward += other[e] & 1
                e += 1
            n_edges += 1
            if e - r == 1:
                n_boundary += 1
            elif e - r > 2:
                n_nonmanifold += 1
            elif n_forward != 1:
                n_misoriented += 1
            r = e
    return n_edges, n_boundary, n_nonmanifold, n_misoriented


@nb.njit(cache=True)
def _sort_span(key, lo, hi):  # noqa: ANN001, ANN202
    """Sort key[lo:hi] in place (insertion sort when short)."""
    if hi - lo > _SMALL_BUCKET:
        key[lo:hi] = np.sort(key[lo:hi])
        return
    for x in range(lo + 1, hi):
        k = key[x]
        y = x - 1
        while y >= lo and key[y] > k:
            key[y + 1] = key[y]
            y -= 1
        key[y + 1] = k
