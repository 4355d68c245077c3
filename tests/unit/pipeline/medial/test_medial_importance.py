"""The global importance measure of the regularisation (pipeline.medial.importance)."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from pipeline.medial.importance import surface_graph, unimportant_balls
from pipeline.medial.regularise import regularise
from pipeline.medial.shrinking_ball import shrinking_ball

SLOPE, THICKNESS, VOXEL = 0.15, 4.0, 0.5


def _voxel_surface(solid: np.ndarray, voxel: float) -> trimesh.Trimesh:
    """Closed, outward surface of the boundary faces of a boolean voxel grid (a binary TO
    result)."""
    pad = np.pad(solid, 1).astype(np.int8)
    quads = []
    for axis in range(3):
        u, v = (a for a in range(3) if a != axis)
        natural = 1 if axis != 1 else -1  # sign of e_u x e_v along the axis
        diff = np.diff(pad, axis=axis)
        for idx in np.argwhere(diff != 0):
            base = idx.astype(float)
            base[axis] += 1
            quad = np.tile(base, (4, 1))
            for k, (a, b) in enumerate(((0, 0), (1, 0), (1, 1), (0, 1))):
                quad[k, u] += a
                quad[k, v] += b
            # diff +1: solid on the + side, the outward normal is -axis
            quads.append(quad if natural * -diff[tuple(idx)] > 0 else quad[::-1])
    q = np.array(quads)
    tris = np.concatenate([q[:, [0, 1, 2]], q[:, [0, 2, 3]]]) * voxel
    return trimesh.Trimesh(tris.reshape(-1, 3), np.arange(3 * len(tris)).reshape(-1, 3))


@pytest.fixture(scope="module")
def staircase_plate():
    """A 40 x 30 mm plate 4 mm thick, tilted 8.5 degrees, voxelised at 0.5 mm: both faces
    are staircases (mid-plane z = 0.15 x + 2, shifted by the padding voxel)."""
    nx, ny = int(40 / VOXEL), int(30 / VOXEL)
    nz = int(np.ceil((SLOPE * 40 + THICKNESS) / VOXEL)) + 2
    x = (np.arange(nx) + 0.5) * VOXEL
    z = (np.arange(nz) - 0.5) * VOXEL
    xx, _, zz = np.meshgrid(x, np.arange(ny), z, indexing="ij")
    mesh = _voxel_surface(np.abs(zz - SLOPE * xx - THICKNESS / 2) < THICKNESS / 2, VOXEL)
    assert mesh.is_watertight and mesh.volume > 0
    points, normals = np.asarray(mesh.vertices), np.asarray(mesh.vertex_normals)
    return points, normals, np.asarray(mesh.faces), shrinking_ball(points, normals)


def _off_mid_plane_mm(centers: np.ndarray) -> np.ndarray:
    # the padding voxel shifts x by one voxel; z cells start half a voxel lower
    x, z = centers[:, 0] - VOXEL, centers[:, 2] - 2 * VOXEL
    return np.abs(z - (SLOPE * x + THICKNESS / 2)) / np.hypot(1.0, SLOPE)


def test_importance_removes_the_staircase_fringe_and_keeps_the_sheet(staircase_plate):
    points, _, faces, balls = staircase_plate
    edge = VOXEL
    off = _off_mid_plane_mm(balls.centers)
    inner = ((points[:, 0] > 6) & (points[:, 0] < 34) & (points[:, 1] > 6)
             & (points[:, 1] < 24) & balls.valid)
    common = {"min_radius_mm": 0.25 * edge, "contact_mm": 0.3 * edge,
              "importance_cap_mm": 6 * edge}
    local = regularise(points, balls, **common)  # separation angle + radius only
    fringe = local.keep & inner & (off > 0.5)
    sheet = inner & (off < 0.25)
    # the separation angle keeps the balls in the step corners (tread ⟂ riser)
    assert fringe.sum() > 0.3 * sheet.sum()
    both = regularise(points, balls, faces=faces, **common)
    assert both.removed["importance"] > 0
    assert sum(both.removed.values()) + int(both.keep.sum()) == len(points)
    assert (both.keep & fringe).sum() <= 0.02 * fringe.sum()
    assert (both.keep & sheet).sum() >= 0.99 * sheet.sum()
    kept_inner = both.keep & inner
    assert np.percentile(off[kept_inner], 95) <= 0.05 * THICKNESS


def test_importance_keeps_tube_and_sheet_balls():
    """Torus (contacts ring the tube: π r apart) and a thin plate away from its rim."""
    n_u, n_v = 120, 30
    u, v = np.meshgrid(np.arange(n_u) * 2 * np.pi / n_u, np.arange(n_v) * 2 * np.pi / n_v,
                       indexing="ij")
    x = np.stack([(30 + 6 * np.cos(v)) * np.cos(u), (30 + 6 * np.cos(v)) * np.sin(u),
                  6 * np.sin(v)], axis=-1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(n_u), np.arange(n_v), indexing="ij")
    a, b = i * n_v + j, ((i + 1) % n_u) * n_v + j
    c, d = ((i + 1) % n_u) * n_v + (j + 1) % n_v, i * n_v + (j + 1) % n_v
    faces = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3),
                            np.stack([a, c, d], -1).reshape(-1, 3)])
    normals = trimesh.Trimesh(x, faces, process=False).vertex_normals
    balls = shrinking_ball(x, normals)
    drop = unimportant_balls(x, faces, np.arange(len(x)), balls.centers, balls.radii,
                             min_ratio=2.5, cap_mm=10.0, contact_mm=0.3)
    assert not drop.any()


def test_surface_graph_joins_split_vertices():
    """Two triangles sharing an edge through duplicated (normal-split) vertices are one
    connected graph: the weld maps the duplicates to the same node."""
    pts = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0.0]])
    faces = np.array([[0, 1, 2], [3, 5, 4]])
    weld, indptr, indices, lengths, node_pts = surface_graph(pts, faces)
    assert weld[1] == weld[3] and weld[2] == weld[4]
    assert len(indptr) == 5 and len(indices) == 10  # 5 undirected edges
    assert np.isclose(lengths.max(), np.sqrt(2)) and node_pts.shape == (4, 3)


def test_no_faces_means_no_importance_filter(staircase_plate):
    points, _, _, balls = staircase_plate
    reg = regularise(points, balls, importance_cap_mm=3.0)
    assert reg.removed["importance"] == 0
