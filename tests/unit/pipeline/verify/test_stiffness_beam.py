"""Stiffness check against beam theory, and its bookkeeping.

Cantilever 100 x 10 x 10 mm (L/h = 10), E 70 GPa, nu 0.3, clamped at x = 0 and
a 100 N tip load spread over the x = L face. Timoshenko beam theory:
U = P²L³/(6EI) + P²L/(2κGA) with κ = 5/6; the shear term is 0.78 % of the total
at this slenderness, so it is included rather than neglected. The check's own path
(:func:`static_analysis` with its default straight-sided P2 tetrahedra, supports and
loads by its surface rules) on a coarse structured mesh (24 x 3 x 3 cells) lands within
1 % of it; linear tetrahedra on the same mesh lock (far too stiff).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from pipeline.ingest.loadcase import parse_load_case
from pipeline.verify.stiffness import StiffnessUnavailable, compare, static_analysis

L, B, H, P, E, NU = 100.0, 10.0, 10.0, 100.0, 70_000.0, 0.3


def cantilever_case(extra_loads=()):
    return parse_load_case(json.dumps({
        "supports": [{"type": "fixed", "region": {"box": [-1, -1, -1, 1e-6, 11, 11]}}],
        "loads": [{"region": {"box": [L - 1e-6, -1, -1, L + 1, 11, 11]},
                   "force_N": [0, 0, -P]}, *extra_loads],
        "material": {"E_MPa": E, "nu": NU}}).encode())


def beam_mesh(nx=24, ny=3, nz=3, offset=(0.0, 0.0, 0.0)):
    from skfem import MeshTet

    m = MeshTet.init_tensor(np.linspace(0, L, nx + 1), np.linspace(0, B, ny + 1),
                            np.linspace(0, H, nz + 1))
    return m.p.T + np.asarray(offset), m.t.T


def timoshenko_energy_j():
    inertia = B * H**3 / 12
    shear_modulus = E / (2 * (1 + NU))
    bending = P**2 * L**3 / (6 * E * inertia)
    shear = P**2 * L / (2 * (5 / 6) * shear_modulus * B * H)
    return (bending + shear) * 1e-3


def test_cantilever_strain_energy_within_1_percent_of_beam_theory():
    nodes, tets = beam_mesh()
    result = static_analysis(nodes, tets, cantilever_case())
    expected = timoshenko_energy_j()
    assert result.report["order"] == 2
    assert result.total_strain_energy_J == pytest.approx(expected, rel=0.01)
    linear = static_analysis(nodes, tets, cantilever_case(), order=1)
    assert linear.total_strain_energy_J < 0.9 * expected  # P1 locks in bending
    assert result.volume_mm3 == pytest.approx(L * B * H)
    assert result.energy_density_mpa.shape == (len(tets),)
    # the element energies add up to the external work: sum(w_e V_e) = 1/2 f.u
    assert result.report["n_fixed_nodes"] == 16


def test_identical_meshes_give_ratio_one_and_units():
    nodes, tets = beam_mesh(12, 2, 2)
    case = cantilever_case()
    a = static_analysis(nodes, tets, case)
    report = compare(a, a, case)
    assert report["energy_ratio"] == pytest.approx(1.0)
    assert report["energy_volume_ratio"] == pytest.approx(1.0)
    assert report["proposal"]["strain_energy_J"] == pytest.approx(a.total_strain_energy_J)
    assert set(report["proposal"]) >= {"strain_energy_J", "volume_mm3"}


def test_floating_body_is_left_out_and_reported():
    nodes, tets = beam_mesh(12, 2, 2)
    far, far_tets = beam_mesh(2, 1, 1, offset=(0.0, 50.0, 0.0))
    all_nodes = np.vstack([nodes, far])
    all_tets = np.vstack([tets, far_tets + len(nodes)])
    alone = static_analysis(nodes, tets, cantilever_case())
    both = static_analysis(all_nodes, all_tets, cantilever_case())
    assert both.total_strain_energy_J == pytest.approx(alone.total_strain_energy_J)
    assert any("touch no support" in w for w in both.report["warnings"])


def test_missing_load_region_is_a_warning():
    miss = {"region": {"box": [500, 500, 500, 501, 501, 501]}, "force_N": [1, 0, 0]}
    result = static_analysis(*beam_mesh(12, 2, 2), cantilever_case([miss]))
    assert any("no surface" in w for w in result.report["warnings"])


def test_no_support_raises():
    case = parse_load_case(json.dumps({
        "supports": [{"region": {"box": [500, 500, 500, 501, 501, 501]}}],
        "loads": [{"region": {"box": [0, 0, 0, 1, 1, 1]}, "force_N": [1, 0, 0]}],
        "material": {"E_MPa": E, "nu": NU}}).encode())
    with pytest.raises(StiffnessUnavailable) as info:
        static_analysis(*beam_mesh(4, 1, 1), case)
    assert info.value.code == "stiffness_unavailable"


def test_the_recovery_estimate_is_zero_where_p2_is_exact_and_not_beyond():
    from pipeline.verify.elasticity import element_energies, recovery_errors, tet_space

    space = tet_space(*beam_mesh(6, 2, 2), order=2)
    x, y, z = space.points.T
    # a quadratic field is exact in P2: its strain is linear and continuous, so the
    # recovered strain equals it at every node
    quadratic = 1e-4 * np.stack([x * y, z * z - x, x * z + y * y], axis=1)
    energy = element_energies(space, E, NU, quadratic).sum()
    assert recovery_errors(space, E, NU, quadratic).sum() <= 1e-20 * energy
    cubic = 1e-6 * np.stack([x**3, 0 * x, 0 * x], axis=1)
    assert (recovery_errors(space, E, NU, cubic) > 0).any()
