"""Combinatorial mesh helpers: edges, closedness, components, nesting, orientation.

All functions are free functions over ``(vertices, faces)`` arrays and never
modify their inputs.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from pipeline.core import meshkernels as kernels
from pipeline.core.mesh import Mesh, triangle_normals
from pipeline.core.unique import unique_int_rows

__all__ = [
    "EdgeStats",
    "edge_stats",
    "face_components",
    "boundary_loops",
    "Body",
    "Shells",
    "mesh_shells",
    "split_bodies",
    "point_in_closed_mesh",
    "planar_regions",
]


@dataclass(frozen=True)
class EdgeStats:
    """Edge incidence summary of a triangle mesh.

    ``n_boundary`` edges have one face, ``n_nonmanifold`` more than two;
    ``n_misoriented`` manifold edges are traversed in the same direction by both
    faces (inconsistent winding). Closed and consistently oriented ⇔ all zero.
    """

    n_edges: int
    n_boundary: int
    n_nonmanifold: int
    n_misoriented: int

    @property
    def is_closed(self) -> bool:
        return self.n_boundary == 0 and self.n_nonmanifold == 0

    @property
    def is_closed_oriented(self) -> bool:
        return self.is_closed and self.n_misoriented == 0


def edge_stats(faces: np.ndarray) -> EdgeStats:
    """Count boundary / non-manifold / misoriented edges of (m, 3) int faces."""
    faces = kernels.frozen(faces, np.int64)
    if faces.ndim != 2 or faces.shape[1] != 3:
        raise ValueError(f"need (m, 3) faces, got {faces.shape}")
    if len(faces) == 0:
        return EdgeStats(n_edges=0, n_boundary=0, n_nonmanifold=0, n_misoriented=0)
    if faces.min() < 0:
        raise ValueError("negative vertex index in faces")
    n_edges, n_boundary, n_nonmanifold, n_misoriented = kernels.edge_counts(
        faces, np.empty(3 * len(faces), np.int64), np.empty(int(faces.max()) + 2, np.int64))
    return EdgeStats(n_edges=int(n_edges), n_boundary=int(n_boundary),
                     n_nonmanifold=int(n_nonmanifold), n_misoriented=int(n_misoriented))


def face_components(n_vertices: int, faces: np.ndarray) -> tuple[int, np.ndarray]:
    """Connected components through shared vertices (union-find).

    Returns
    -------
    n_components : int
    face_label : (m,) int64 component index per face, components numbered in the order
        of their first face
    """
    faces = kernels.frozen(faces, np.int64).reshape(-1, 3)
    if len(faces) == 0:
        return 0, np.zeros(0, dtype=np.int64)
    if faces.min() < 0 or faces.max() >= n_vertices:
        raise ValueError(f"faces reference vertices outside 0..{n_vertices - 1}")
    label = np.empty(len(faces), np.int64)
    n = kernels.face_components(faces, label, np.empty(int(n_vertices), np.int64))
    return int(n), label


def boundary_loops(faces: np.ndarray) -> tuple[list[np.ndarray], list[bool]]:
    """Chains of the edges used by exactly one face, as ordered vertex indices.

    Parameters
    ----------
    faces : (m, 3) int

    Returns
    -------
    loops : (k_i,) int64 vertex indices per chain, each in the faces' winding direction
        (a loop is not repeated at its end).
    closed : per chain, True if it comes back to its start (a proper loop), False for
        an open chain (inconsistent winding, or boundaries meeting at a vertex).
    """
    faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if len(faces) == 0:
        return [], []
    edges = np.vstack([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    _, _, inverse, counts = unique_int_rows(np.sort(edges, axis=1))
    directed = edges[counts[inverse] == 1]
    following: dict[int, list[int]] = {}
    for a, b in directed.tolist():
        following.setdefault(a, []).append(b)
    loops, closed = [], []
    while following:
        start = next(iter(following))
        chain, current, is_closed = [start], start, False
        while current in following:
            b = following[current].pop()
            if not following[current]:
                del following[current]
            if b == start:
                is_closed = True
                break
            chain.append(b)
            current = b
        loops.append(np.asarray(chain, np.int64))
        closed.append(is_closed)
    return loops, closed


@dataclass(frozen=True)
class Body:
    """One solid body: an outer shell and the cavity shells inside it.

    ``outer`` and each of ``cavities`` are face-index arrays into the parent
    mesh; ``volume_mm3`` is outer volume minus cavity volumes (positive).
    """

    outer: np.ndarray
    cavities: tuple[np.ndarray, ...]
    volume_mm3: float
    #: True if this body's outer shell crosses another shell (nesting undecidable):
    #: the mesh then has self-intersections the faceted route does not resolve.
    intersects_other: bool = False


@dataclass(frozen=True, eq=False)
class Shells:
    """The connected shells of a mesh and how they nest: what :func:`split_bodies`
    decides the bodies from.

    ``faces[k]`` are shell k's face ids (read-only, ascending; shells in the order of
    their first face), ``volumes_mm3[k]`` its absolute enclosed volume (about the mean
    of its corners, as ``signed_volume``), ``n_faces`` the mesh's face count.
    ``inside[k]`` are the shells that contain all three probes of shell k (the
    centroids of its first, middle and last face; only larger shells whose box holds
    k's are tested), largest first; ``crossing`` the pairs (k, j) where shell j holds
    some of k's probes but not all.
    """

    faces: tuple[np.ndarray, ...]
    volumes_mm3: np.ndarray
    n_faces: int
    inside: tuple[tuple[int, ...], ...]
    crossing: frozenset[tuple[int, int]]

    def bodies(self) -> list[Body]:
        """The bodies, largest outer shell first (see :func:`split_bodies`)."""
        return [Body(outer=self.faces[outer], cavities=tuple(self.faces[c] for c in cavities),
                     volume_mm3=volume, intersects_other=crossing)
                for outer, cavities, volume, crossing in self._nesting()]

    def body_shells(self) -> list[tuple[int, ...]]:
        """Per body of :meth:`bodies`, in the same order: its shells, outer first."""
        return [(outer, *cavities) for outer, cavities, _, _ in self._nesting()]

    def subset(self, shell_ids: Sequence[int]) -> Shells:
        """The shells of the mesh made of only ``shell_ids``' faces (in their order, as
        ``mesh.faces[sorted ids]``): what :func:`mesh_shells` of that mesh gives, without
        casting a ray again."""
        keep = sorted({int(k) for k in shell_ids})
        renumber = np.zeros(self.n_faces, np.int64)
        for k in keep:
            renumber[self.faces[k]] = 1
        renumber = np.cumsum(renumber) - 1
        new = {old: i for i, old in enumerate(keep)}  # first faces keep their order
        faces = tuple(renumber[self.faces[k]] for k in keep)
        volumes = self.volumes_mm3[keep]
        for array in (*faces, volumes):
            array.flags.writeable = False
        return Shells(
            faces=faces,
            volumes_mm3=volumes,
            n_faces=int(sum(len(self.faces[k]) for k in keep)),
            inside=tuple(tuple(new[j] for j in self.inside[k] if j in new) for k in keep),
            crossing=frozenset((new[i], new[j]) for i, j in self.crossing
                               if i in new and j in new))

    def _nesting(self) -> list[tuple[int, tuple[int, ...], float, bool]]:
        """(outer shell, cavity shells, volume, crosses another) per body.

        A shell inside an odd number of others is a cavity of the smallest one holding
        it; shells listed largest first (stable, so equal volumes keep shell order)."""
        volumes = self.volumes_mm3
        order = np.argsort(-volumes, kind="stable")
        depth = np.array([len(c) for c in self.inside], dtype=np.int64)
        parent = np.array([min(c, key=lambda j: volumes[j]) if c else -1
                           for c in self.inside], dtype=np.int64)
        crossing = np.zeros(len(volumes), dtype=bool)
        for i, j in self.crossing:
            crossing[i] = crossing[j] = True
        cavities_of: dict[int, list[int]] = {}
        for c in order:
            if depth[c] % 2:
                cavities_of.setdefault(int(parent[c]), []).append(int(c))
        out = []
        for i in order:
            if depth[i] % 2:
                continue
            cavities = tuple(cavities_of.get(int(i), ()))
            volume = volumes[i] - sum(volumes[c] for c in cavities)
            out.append((int(i), cavities, float(volume), bool(crossing[i])))
        return out


def mesh_shells(mesh: Mesh) -> Shells:
    """The connected shells of ``mesh`` (through shared vertices), their volumes and
    nesting by ray parity (see :class:`Shells`)."""
    vertices = kernels.frozen(mesh.vertices, np.float64)
    faces = kernels.frozen(mesh.faces, np.int64)
    n, label = face_components(mesh.n_vertices, faces)
    order, start = np.empty(len(faces), np.int64), np.empty(n + 1, np.int64)
    kernels.faces_by_label(kernels.frozen(label, np.int64), order, start)
    order.flags.writeable = False
    shells = tuple(order[start[k]:start[k + 1]] for k in range(n))  # read-only views
    signed, boxes = kernels.shell_stats(vertices, faces, kernels.frozen(order, np.int64),
                                        kernels.frozen(start, np.int64))
    volumes = np.abs(signed)
    volumes.flags.writeable = False
    inside, crossing = _nesting_tests(vertices, faces, shells, volumes, boxes)
    return Shells(faces=shells, volumes_mm3=volumes, n_faces=len(faces), inside=inside,
                  crossing=crossing)


def _nesting_tests(vertices: np.ndarray, faces: np.ndarray, shells: tuple[np.ndarray, ...],
                   volumes: np.ndarray, boxes: np.ndarray,
                   ) -> tuple[tuple[tuple[int, ...], ...], frozenset[tuple[int, int]]]:
    """(:attr:`Shells.inside`, :attr:`Shells.crossing`): the three probes of each shell
    against every larger shell whose box holds its box, all the probes cast against a
    shell in one pass over its faces."""
    by_size = np.argsort(-volumes, kind="stable")
    probes = np.empty((len(shells), 3, 3))
    candidates: list[list[int]] = []  # per shell: the shells that may hold it, largest first
    tested: dict[int, list[int]] = {}  # shell j -> the shells whose probes it is cast for
    for i, s in enumerate(shells):
        probes[i] = vertices[faces[s[[0, len(s) // 2, len(s) - 1]]]].mean(axis=1)
        holds = (volumes[by_size] > volumes[i]) \
            & np.all(boxes[by_size, 0] <= boxes[i, 0], axis=1) \
            & np.all(boxes[by_size, 1] >= boxes[i, 1], axis=1)
        candidates.append([int(j) for j in by_size[holds]])
        for j in candidates[i]:
            tested.setdefault(j, []).append(i)
    hits_of: dict[tuple[int, int], np.ndarray] = {}
    for j, of in tested.items():
        hits = kernels.ray_parity(kernels.frozen(probes[of].reshape(-1, 3), np.float64), _RAY,
                                  vertices, faces, shells[j]).reshape(-1, 3)
        hits_of.update(((i, j), h) for i, h in zip(of, hits, strict=True))
    inside = tuple(tuple(j for j in candidates[i] if hits_of[i, j].all())
                   for i in range(len(shells)))
    crossing = frozenset((i, j) for i in range(len(shells)) for j in candidates[i]
                         if hits_of[i, j].any() and not hits_of[i, j].all())
    return inside, crossing


def split_bodies(mesh: Mesh) -> list[Body]:
    """Group the mesh's connected shells into bodies (outer shell + cavities).

    A shell nested inside an odd number of other shells is a cavity of the
    innermost shell containing it (parity of the nesting depth, evaluated by
    ray casting from three points of the shell, which must agree; shells
    whose points disagree cross each other and are kept as separate bodies,
    flagged ``intersects_other``). Shell orientation in the input does not
    matter: volumes are taken as absolute values. Bodies are returned largest first.
    """
    return mesh_shells(mesh).bodies()


def _ray_direction() -> np.ndarray:
    # a fixed irrational direction: avoids hitting edges of axis-aligned voxel meshes
    direction = np.array([0.5773502691896258, 0.5773502691896258, 0.5773502691896258])
    direction = direction + np.array([0.0123, -0.0071, 0.0])
    direction /= np.linalg.norm(direction)
    direction.flags.writeable = False
    return direction


_RAY = _ray_direction()


def point_in_closed_mesh(point: np.ndarray, triangles: np.ndarray) -> bool:
    """Parity ray test: is ``point`` (3,) inside the closed (k, 3, 3) triangle set?

    Casts a ray in a fixed irrational direction (avoids hitting edges of
    axis-aligned voxel meshes) and counts Möller–Trumbore intersections.
    """
    corners = kernels.frozen(triangles, np.float64).reshape(-1, 3)
    ids = np.arange(len(corners), dtype=np.int64)
    hits = kernels.ray_parity(kernels.frozen(np.reshape(point, (1, 3)), np.float64), _RAY,
                              corners, kernels.frozen(ids.reshape(-1, 3), np.int64),
                              kernels.frozen(ids[:len(ids) // 3], np.int64))
    return bool(hits[0])


def planar_regions(mesh: Mesh, *, max_turn_deg: float) -> int:
    """How many planar regions ``mesh`` has: groups of faces joined across edges where
    the normal turns by at most ``max_turn_deg`` (a polyhedron's faces; on a tessellated
    curved surface, every facet)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    n = mesh.n_faces
    if n == 0:
        return 0
    normals = triangle_normals(mesh.triangles)
    edges = np.sort(mesh.faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    owner = np.repeat(np.arange(n), 3)
    order = np.lexsort((edges[:, 1], edges[:, 0]))
    edges, owner = edges[order], owner[order]
    shared = np.all(edges[1:] == edges[:-1], axis=1)
    a, b = owner[:-1][shared], owner[1:][shared]
    flat = np.einsum("ij,ij->i", normals[a], normals[b]) >= np.cos(np.radians(max_turn_deg))
    graph = coo_matrix((np.ones(int(flat.sum())), (a[flat], b[flat])), shape=(n, n))
    return int(connected_components(graph, directed=False)[0])
