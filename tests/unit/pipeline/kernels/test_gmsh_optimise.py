"""gmsh's optimisers until the worst tet's SICN reaches the target (real gmsh): a box
meshed without gmsh's own optimiser has slivers; one Netgen pass lifts them, the time
budget refuses a pass that would end past it, and a mesh already good is left alone."""

from __future__ import annotations

from pipeline.kernels.gmsh import TET4, element_qualities, optimise_tets, session
from pipeline.tolerances import FEA_MIN_SICN


def _raw_box_mesh_then(steps):  # noqa: ANN001, ANN202
    def body(_: str):  # noqa: ANN202
        import gmsh

        gmsh.model.add("box")
        gmsh.model.occ.addBox(0, 0, 0, 30, 10, 10)
        gmsh.model.occ.synchronize()
        gmsh.option.setNumber("Mesh.MeshSizeMax", 2.0)
        gmsh.option.setNumber("Mesh.Optimize", 0)  # keep the Delaunay's slivers
        gmsh.model.mesh.generate(3)
        return [step() for step in steps]

    return session(body)


def test_slivers_are_optimised_within_the_budget_and_a_good_mesh_is_left_alone() -> None:
    raw, unreachable, default = _raw_box_mesh_then([
        lambda: float(element_qualities(TET4).min()),
        lambda: optimise_tets(target_sicn=0.99, budget_s=0.0),
        lambda: optimise_tets()])
    assert raw < FEA_MIN_SICN
    # the first pass always runs; a second one would end past a zero budget
    assert unreachable["min_sicn_before_optimise"] == raw
    passes = unreachable["optimise"]["passes"]
    assert len(passes) == 1 and passes[0]["min_sicn"] > FEA_MIN_SICN > raw
    assert unreachable["optimise"]["reached"] is False
    # now at or above the default target: nothing more to do
    assert default["min_sicn_before_optimise"] == passes[0]["min_sicn"]
    assert default["optimise"]["passes"] == [] and default["optimise"]["reached"] is True
