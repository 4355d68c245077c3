"""Isotropic linear elasticity on straight-sided tetrahedra: P1 and P2 stiffness matrices.

The quadratic space is built on the corner mesh: one extra node at the midpoint of every
edge, the element geometry stays affine (straight sides), so no element can invert
however the linear mesh was made. Quadratic tetrahedra do not lock in bending the way
linear ones do (a thin plate meshed with two or three linear tets through its thickness is
10 % too stiff; see docs/benchmarks.md, stiffness).

Shape functions in barycentric coordinates λ (Zienkiewicz & Taylor, *The Finite Element
Method*, vol. 1, §8.8): corner i ``λi (2 λi − 1)``, edge (i, j) ``4 λi λj``. Their gradients
are linear in λ, ``∇Na = Σm λm g[a, m]``, so the element stiffness integrals are exact
with ``∫ λm λn dV = V (1 + δmn) / 20``; no quadrature rule is needed. With
``M[a k, b l] = ∫ ∂k Na ∂l Nb dV`` the 3 × 3 block of nodes a, b is
``μ δij Σk M[a k, b k] + μ M[a j, b i] + λ M[a i, b j]`` (λ, μ the Lamé parameters).

The global matrix is assembled block by block (one 3 × 3 block per node pair) into a
scipy BSR matrix, which is what pyamg's smoothed aggregation coarsens node by node.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np

from pipeline.core.unique import unique_ints

__all__ = ["TetSpace", "tet_space", "stiffness_matrix", "element_energies", "recovery_errors",
           "lame", "TET_EDGES"]

#: local corner pairs of the six edges of a tet (the P2 node order 4..9)
TET_EDGES = np.array([[0, 1], [1, 2], [0, 2], [0, 3], [1, 3], [2, 3]])


@dataclass(frozen=True)
class TetSpace:
    """Lagrange space of order 1 or 2 on an affine tet mesh.

    points : (p, 3) node positions (mm): the corners, then for P2 the edge midpoints.
    elements : (k, 4) or (k, 10) node indices per tet (corners, then TET_EDGES' midpoints).
    corners : (k, 4) the corner tets; n_corner_nodes : corners come first in ``points``.
    """

    order: int
    points: np.ndarray
    elements: np.ndarray
    corners: np.ndarray
    n_corner_nodes: int

    #: (m,) sorted keys ``i n + j`` (i < j, n corner nodes) of the edges of a P2 space
    edge_keys: np.ndarray | None = None

    @property
    def n_nodes(self) -> int:
        return int(len(self.points))

    @property
    def edge_ends(self) -> np.ndarray:
        """(m, 2) corner nodes of the edge of each midpoint node (P2; empty for P1)."""
        if self.edge_keys is None:
            return np.zeros((0, 2), np.int64)
        n = self.n_corner_nodes
        return np.stack([self.edge_keys // n, self.edge_keys % n], axis=1)

    def midpoint_nodes(self, pairs: np.ndarray) -> np.ndarray:
        """Node index of the midpoint of each corner pair (..., 2) that is an edge (P2)."""
        if self.edge_keys is None:
            raise ValueError("a P1 space has no midpoint nodes")
        n = self.n_corner_nodes
        keys = np.minimum(pairs[..., 0], pairs[..., 1]) * n + np.maximum(pairs[..., 0],
                                                                          pairs[..., 1])
        return n + np.searchsorted(self.edge_keys, keys)


def tet_space(nodes: np.ndarray, tets: np.ndarray, order: int) -> TetSpace:
    """The order-``order`` space on corner ``nodes`` (n, 3) and positively oriented (k, 4)
    ``tets``; for order 2 the midpoint of every edge becomes a node (numbered n + edge)."""
    if order not in (1, 2):
        raise ValueError(f"element order must be 1 or 2, not {order}")
    n = len(nodes)
    if order == 1:
        return TetSpace(1, nodes, tets, tets, n)
    pairs = np.sort(tets[:, TET_EDGES], axis=2).reshape(-1, 2)  # (6k, 2)
    unique, first, inverse, _ = unique_ints(pairs[:, 0] * n + pairs[:, 1])
    edges = pairs[first]
    mid = 0.5 * (nodes[edges[:, 0]] + nodes[edges[:, 1]])
    elements = np.hstack([tets, n + inverse.reshape(-1, 6)])
    return TetSpace(2, np.vstack([nodes, mid]), elements, tets, n, unique)


def lame(e_mpa: float, nu: float) -> tuple[float, float]:
    """(λ, μ) in MPa of Young's modulus ``e_mpa`` and Poisson's ratio ``nu``."""
    return e_mpa * nu / ((1 + nu) * (1 - 2 * nu)), e_mpa / (2 * (1 + nu))


@nb.njit(cache=True)
def _element_gradients(points: np.ndarray, corners: np.ndarray, e: int, order: int,
                       g: np.ndarray) -> float:
    """g[a, m, :] of element e (``∇Na = Σm λm g[a, m]``); returns its volume (mm³)."""
    a0, a1, a2 = corners[e, 0], corners[e, 1], corners[e, 2]
    a3 = corners[e, 3]
    # columns of the Jacobian: edges from corner 0
    j00, j10, j20 = (points[a1, 0] - points[a0, 0], points[a1, 1] - points[a0, 1],
                     points[a1, 2] - points[a0, 2])
    j01, j11, j21 = (points[a2, 0] - points[a0, 0], points[a2, 1] - points[a0, 1],
                     points[a2, 2] - points[a0, 2])
    j02, j12, j22 = (points[a3, 0] - points[a0, 0], points[a3, 1] - points[a0, 1],
                     points[a3, 2] - points[a0, 2])
    c00, c01, c02 = j11 * j22 - j12 * j21, j12 * j20 - j10 * j22, j10 * j21 - j11 * j20
    det = j00 * c00 + j01 * c01 + j02 * c02
    volume = det / 6.0
    grad = np.empty((4, 3))  # rows 1..3: ∇λ1..3, the rows of J⁻¹ = cofactorsᵀ / det
    grad[1, 0] = c00 / det
    grad[1, 1] = (j02 * j21 - j01 * j22) / det
    grad[1, 2] = (j01 * j12 - j02 * j11) / det
    grad[2, 0] = c01 / det
    grad[2, 1] = (j00 * j22 - j02 * j20) / det
    grad[2, 2] = (j02 * j10 - j00 * j12) / det
    grad[3, 0] = c02 / det
    grad[3, 1] = (j01 * j20 - j00 * j21) / det
    grad[3, 2] = (j00 * j11 - j01 * j10) / det
    for d in range(3):
        grad[0, d] = -(grad[1, d] + grad[2, d] + grad[3, d])
    g[:] = 0.0
    if order == 1:
        for a in range(4):
            for m in range(4):
                g[a, m] = grad[a]
        return volume
    for i in range(4):  # ∇(λi(2λi − 1)) = (4λi − 1)∇λi = Σm (4δim − 1) λm ∇λi
        for m in range(4):
            g[i, m] = (4.0 if m == i else 0.0) * grad[i] - grad[i]
    for k in range(6):  # ∇(4λiλj) = 4λi∇λj + 4λj∇λi
        i, j = TET_EDGES[k, 0], TET_EDGES[k, 1]
        g[4 + k, i] = 4.0 * grad[j]
        g[4 + k, j] = 4.0 * grad[i]
    return volume


@nb.njit(cache=True)
def _element_stiffness(g: np.ndarray, volume: float, q: int, lam: float, mu: float,
                       out: np.ndarray) -> None:
    """out[a, b, i, j]: the (q, q, 3, 3) stiffness blocks of one element."""
    s = np.empty((q, 3))  # Σm g[a, m]
    for a in range(q):
        for d in range(3):
            s[a, d] = g[a, 0, d] + g[a, 1, d] + g[a, 2, d] + g[a, 3, d]
    m = np.empty((3, 3))
    w = volume / 20.0  # ∫ λm λn dV = V (1 + δmn) / 20
    for a in range(q):
        for b in range(a, q):
            for k in range(3):
                for c in range(3):
                    acc = s[a, k] * s[b, c]
                    for n in range(4):
                        acc += g[a, n, k] * g[b, n, c]
                    m[k, c] = w * acc
            trace = m[0, 0] + m[1, 1] + m[2, 2]
            for i in range(3):
                for j in range(3):
                    out[a, b, i, j] = mu * m[j, i] + lam * m[i, j]
                out[a, b, i, i] += mu * trace
            if b > a:  # K is symmetric: block (b, a) is block (a, b) transposed
                for i in range(3):
                    for j in range(3):
                        out[b, a, j, i] = out[a, b, i, j]


@nb.njit(cache=True)
def _scatter_stiffness(points: np.ndarray, corners: np.ndarray, order: int, q: int,
                       lam: float, mu: float, pair: np.ndarray, data: np.ndarray) -> None:
    """data[pair[e, a q + b]] += element e's block (a, b); pair < 0: left out."""
    g = np.empty((q, 4, 3))
    blocks = np.empty((q, q, 3, 3))
    for e in range(len(corners)):
        volume = _element_gradients(points, corners, e, order, g)
        _element_stiffness(g, volume, q, lam, mu, blocks)
        for a in range(q):
            for b in range(q):
                t = pair[e, a * q + b]
                if t >= 0:
                    for i in range(3):
                        for j in range(3):
                            data[t, i, j] += blocks[a, b, i, j]


@nb.njit(cache=True)
def _element_energies(points: np.ndarray, corners: np.ndarray, elements: np.ndarray,
                      order: int, lam: float, mu: float, u: np.ndarray) -> np.ndarray:
    """(k,) strain energy ½ ueᵀ Ke ue of every element (N·mm) for nodal displacements u."""
    q = elements.shape[1]
    g = np.empty((q, 4, 3))
    blocks = np.empty((q, q, 3, 3))
    out = np.zeros(len(corners))
    for e in range(len(corners)):
        volume = _element_gradients(points, corners, e, order, g)
        _element_stiffness(g, volume, q, lam, mu, blocks)
        acc = 0.0
        for a in range(q):
            ua = u[elements[e, a]]
            for b in range(q):
                ub = u[elements[e, b]]
                for i in range(3):
                    for j in range(3):
                        acc += ua[i] * blocks[a, b, i, j] * ub[j]
        out[e] = 0.5 * acc
    return out


def element_energies(space: TetSpace, e_mpa: float, nu: float, u: np.ndarray) -> np.ndarray:
    """(k,) strain energy (N·mm) of each element for (p, 3) nodal displacements ``u`` (mm)."""
    lam, mu = lame(e_mpa, nu)
    return _element_energies(space.points, space.corners, space.elements, space.order,
                             lam, mu, np.ascontiguousarray(u, dtype=np.float64))


@nb.njit(cache=True)
def _pattern(local: np.ndarray, n: int, upper: bool
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Block sparsity of the matrix of elements ``local`` (k, q) over ``n`` nodes (−1:
    left out): (indptr, sorted column indices, slot (k, q q) of each element block (a, b)
    in the blocks, −1 when not stored). ``upper``: only the blocks with row ≤ column.

    Row by row from the node → element lists, a stamp per node marking the columns seen:
    linear in the element blocks, where sorting the (k q²) block keys took 2.2 s of a
    4.6 s assembly on 90,575 P2 tets."""
    k, q = local.shape
    start = np.zeros(n + 1, np.int64)
    for e in range(k):
        for a in range(q):
            if local[e, a] >= 0:
                start[local[e, a] + 1] += 1
    for i in range(n):
        start[i + 1] += start[i]
    fill = start[:-1].copy()
    member = np.empty(start[n], np.int64)  # e q + a of every node's elements
    for e in range(k):
        for a in range(q):
            i = local[e, a]
            if i >= 0:
                member[fill[i]] = e * q + a
                fill[i] += 1
    stamp = np.full(n, -1, np.int64)
    indptr = np.zeros(n + 1, np.int64)
    for i in range(n):
        c = 0
        for t in range(start[i], start[i + 1]):
            e = member[t] // q
            for b in range(q):
                j = local[e, b]
                if j >= 0 and (j >= i or not upper) and stamp[j] != i:
                    stamp[j] = i
                    c += 1
        indptr[i + 1] = indptr[i] + c
    indices = np.empty(indptr[n], np.int32)
    slot = np.full((k, q * q), -1, np.int64)
    where = np.empty(n, np.int64)
    stamp[:] = -1
    for i in range(n):
        m = indptr[i]
        for t in range(start[i], start[i + 1]):
            e = member[t] // q
            for b in range(q):
                j = local[e, b]
                if j >= 0 and (j >= i or not upper) and stamp[j] != i:
                    stamp[j] = i
                    indices[m] = j
                    m += 1
        indices[indptr[i]:indptr[i + 1]].sort()
        for m in range(indptr[i], indptr[i + 1]):
            where[indices[m]] = m
        for t in range(start[i], start[i + 1]):
            e, a = member[t] // q, member[t] % q
            for b in range(q):
                j = local[e, b]
                if j >= 0 and (j >= i or not upper):
                    slot[e, a * q + b] = where[j]
    return indptr, indices, slot


def stiffness_matrix(space: TetSpace, e_mpa: float, nu: float, *,
                     keep: np.ndarray | None = None,
                     upper: bool = False):  # type: ignore[no-untyped-def]
    """(3p × 3p) BSR stiffness matrix (N/mm) of ``space``, node-major (x, y, z per node).

    keep : optional (p,) bool; the rows and columns of the other nodes (held fixed) are
    left out and the nodes renumbered in order (the matrix is then 3·keep.sum() square).
    upper : only the 3 × 3 blocks on and above the block diagonal (K is symmetric: half
    the memory, and what :class:`pipeline.verify.solver.SymmetricBlocks` multiplies with).
    """
    from scipy.sparse import bsr_matrix

    lam, mu = lame(e_mpa, nu)
    if keep is None:
        new = np.arange(space.n_nodes, dtype=np.int64)
    else:
        new = np.full(space.n_nodes, -1, np.int64)
        new[keep] = np.arange(int(keep.sum()))
    n_free = int(new.max()) + 1
    q = space.elements.shape[1]
    indptr, indices, slot = _pattern(new[space.elements], n_free, upper)
    data = np.zeros((len(indices), 3, 3))
    _scatter_stiffness(space.points, space.corners, space.order, q, lam, mu, slot, data)
    return bsr_matrix((data, indices, indptr), shape=(3 * n_free, 3 * n_free))


def _barycentric_mass(order: int) -> np.ndarray:
    """(q, q) ``∫ Na Nb dV / V`` of the order-``order`` Lagrange functions on a tet, exact:
    each product is a polynomial in λ and ``∫ λ^α dV / V = 3! α! / (|α| + 3)!``."""
    from math import factorial

    def product(p: dict, r: dict) -> dict:
        out: dict = {}
        for ea, ca in p.items():
            for eb, cb in r.items():
                e = tuple(x + y for x, y in zip(ea, eb, strict=True))
                out[e] = out.get(e, 0.0) + ca * cb
        return out

    def unit(*at: int) -> tuple[int, ...]:
        return tuple(sum(1 for a in at if a == m) for m in range(4))

    if order == 1:
        shapes = [{unit(i): 1.0} for i in range(4)]
    else:
        shapes = [{unit(i, i): 2.0, unit(i): -1.0} for i in range(4)]
        shapes += [{unit(int(i), int(j)): 4.0} for i, j in TET_EDGES]
    mass = np.zeros((len(shapes), len(shapes)))
    for a, pa in enumerate(shapes):
        for b, pb in enumerate(shapes):
            mass[a, b] = sum(c * 6.0 * np.prod([factorial(x) for x in e]) / factorial(sum(e) + 3)
                             for e, c in product(pa, pb).items())
    return mass


def _node_barycentric(order: int) -> np.ndarray:
    """(q, 4) barycentric coordinates of an element's nodes (corners, edge midpoints)."""
    lam = np.eye(4)
    if order == 1:
        return lam
    return np.vstack([lam, 0.5 * (lam[TET_EDGES[:, 0]] + lam[TET_EDGES[:, 1]])])


@nb.njit(cache=True)
def _node_strains(points: np.ndarray, corners: np.ndarray, elements: np.ndarray, e: int,
                  order: int, u: np.ndarray, at: np.ndarray, g: np.ndarray,
                  out: np.ndarray) -> float:
    """out[a] (3 × 3): element e's strain at its node a; returns its volume."""
    q = elements.shape[1]
    volume = _element_gradients(points, corners, e, order, g)
    grad = np.zeros((4, 3, 3))  # ∇u = Σm λm grad[m], grad[m][i, k] = Σa u_a,i g[a, m, k]
    for a in range(q):
        ua = u[elements[e, a]]
        for m in range(4):
            for i in range(3):
                for k in range(3):
                    grad[m, i, k] += ua[i] * g[a, m, k]
    for a in range(q):
        for i in range(3):
            for k in range(3):
                acc = 0.0
                for m in range(4):
                    acc += at[a, m] * 0.5 * (grad[m, i, k] + grad[m, k, i])
                out[a, i, k] = acc
    return volume


@nb.njit(cache=True)
def _recovery_errors(points: np.ndarray, corners: np.ndarray, elements: np.ndarray,
                     order: int, lam: float, mu: float, u: np.ndarray, at: np.ndarray,
                     mass: np.ndarray) -> np.ndarray:
    q = elements.shape[1]
    g = np.empty((q, 4, 3))
    strain = np.empty((q, 3, 3))
    recovered = np.zeros((len(points), 3, 3))
    weight = np.zeros(len(points))
    for e in range(len(corners)):  # the volume-weighted mean strain at every node
        volume = _node_strains(points, corners, elements, e, order, u, at, g, strain)
        for a in range(q):
            recovered[elements[e, a]] += volume * strain[a]
            weight[elements[e, a]] += volume
    for p in range(len(points)):
        if weight[p] > 0:
            recovered[p] /= weight[p]
    out = np.zeros(len(corners))
    d = np.empty((q, 3, 3))
    for e in range(len(corners)):
        volume = _node_strains(points, corners, elements, e, order, u, at, g, strain)
        for a in range(q):
            d[a] = recovered[elements[e, a]] - strain[a]
        acc = 0.0
        for a in range(q):
            tr_a = d[a, 0, 0] + d[a, 1, 1] + d[a, 2, 2]
            for b in range(q):
                tr_b = d[b, 0, 0] + d[b, 1, 1] + d[b, 2, 2]
                inner = 0.0
                for i in range(3):
                    for k in range(3):
                        inner += d[a, i, k] * d[b, i, k]
                acc += mass[a, b] * (lam * tr_a * tr_b + 2.0 * mu * inner)
        out[e] = volume * acc
    return out


def recovery_errors(space: TetSpace, e_mpa: float, nu: float, u: np.ndarray) -> np.ndarray:
    """(k,) ``η²`` of every element (N·mm): ``∫ (ε* − ε):C:(ε* − ε) dV`` with ε the FE
    strain of the (p, 3) nodal displacements ``u`` (mm) and ε* the recovered one, the
    volume-weighted mean of the elements' strains at every node, interpolated in the
    element's own space (Zienkiewicz & Zhu's estimate of the energy norm of the error,
    ``Σ η² ≈ a(u − u_h, u − u_h)``). Exact: ε* − ε lies in the element's space, so the
    integral is its mass matrix."""
    lam, mu = lame(e_mpa, nu)
    return _recovery_errors(space.points, space.corners, space.elements, space.order, lam, mu,
                            np.ascontiguousarray(u, dtype=np.float64),
                            _node_barycentric(space.order), _barycentric_mass(space.order))
