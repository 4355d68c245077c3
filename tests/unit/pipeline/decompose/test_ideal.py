"""Ideal geometry: holes found on synthetic parts, cut as exact named cylinders, FEA groups."""

from __future__ import annotations

import numpy as np
import pytest
from ideal_shapes import PLATE_HOLES, drilled_plate_mesh, voxel_drilled_plate
from OCP.BRepAdaptor import BRepAdaptor_Surface
from OCP.GeomAbs import GeomAbs_Cylinder

from pipeline.core.topology import split_bodies
from pipeline.decompose.ideal import Cylinder, IdealGeometry, detect_ideal_geometry
from pipeline.errors import ExportFailed
from pipeline.export.fea.artifacts import fea_artifacts
from pipeline.export.fea.mesh import fea_mesh
from pipeline.kernels.occ import (
    check_shape,
    faceted_solid,
    fix_orientation,
    read_step,
    unify_faces,
    write_step,
)
from pipeline.kernels.step import read_face_names
from pipeline.reconstruct.gates import Judge


def _holes(ideal: IdealGeometry) -> list[Cylinder]:
    return [p for p in ideal.primitives if isinstance(p, Cylinder) and p.kind == "hole"]


def _match(holes: list[Cylinder], true: tuple) -> list[tuple[Cylinder, tuple]]:
    """Pair every true (x, y, r) hole with the detected hole nearest its axis."""
    out = []
    for x, y, r in true:
        best = min(holes, key=lambda c: np.hypot(c.axis_point[0] - x, c.axis_point[1] - y))
        out.append((best, (x, y, r)))
    return out


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.degrees(np.arccos(min(1.0, abs(float(a @ b))))))


@pytest.fixture(scope="module")
def drilled() -> tuple:
    mesh = drilled_plate_mesh()
    before = mesh.vertices.copy()
    ideal = detect_ideal_geometry(mesh)
    assert np.array_equal(mesh.vertices, before)  # the input is not modified
    return mesh, ideal


def test_drilled_plate_holes_diameter_and_axis(drilled):
    mesh, ideal = drilled
    holes = _holes(ideal)
    assert len(holes) == 3
    assert sorted(h.name for h in holes) == ["bolt_hole_1", "bolt_hole_2", "bolt_hole_3"]
    for hole, (x, y, r) in _match(holes, PLATE_HOLES):
        assert abs(2 * hole.radius_mm - 2 * r) <= 0.05
        assert _angle_deg(hole.axis_dir, np.array([0.0, 0.0, 1.0])) <= 0.5
        assert np.hypot(hole.axis_point[0] - x, hole.axis_point[1] - y) <= 0.05
        assert hole.extent_mm[1] - hole.extent_mm[0] == pytest.approx(5.0, abs=0.05)
        assert len(hole.faces) > 0 and hole.coverage_deg > 300
    report = ideal.report["primitives"]
    assert {p["name"] for p in report} >= {"bolt_hole_1", "bolt_hole_2", "bolt_hole_3"}


def test_holes_are_exact_named_cylinders_in_step_and_fea(drilled):
    mesh, ideal = drilled
    judge = Judge(mesh, 1, ideal=ideal)
    judged = judge(unify_faces(fix_orientation(faceted_solid(mesh, split_bodies(mesh)))))
    assert judged.passed, judged.failed_gates
    names = read_face_names(judged.step)
    for hole in _holes(ideal):
        faces = names[hole.name]
        assert faces
        for face in faces:
            surf = BRepAdaptor_Surface(face)
            assert surf.GetType() == GeomAbs_Cylinder
            assert surf.Cylinder().Radius() == pytest.approx(hole.radius_mm, abs=1e-6)
    fea = fea_mesh(judged.step, element_size_mm=4.0)
    for hole in _holes(ideal):
        assert len(fea.face_groups[hole.name]) > 10
    files, counts = fea_artifacts(fea, None)
    for hole in _holes(ideal):
        assert counts[hole.name]["n_triangles"] > 10
        assert hole.name.encode() in files["mesh.msh"] and hole.name.upper().encode() in \
            files["mesh.inp"].upper()
    assert "skin" in counts


def test_voxel_staircase_holes():
    """A binary voxel staircase (0.3 mm voxels): diameters within 0.05 mm, axes within 0.5 deg
    (the hole axes are squared to the plate's detected planes)."""
    holes_true = ((8.0, 8.0, 2.5), (21.0, 7.0, 3.0), (15.0, 14.5, 2.0))
    mesh = voxel_drilled_plate(0.3, holes=holes_true)
    ideal = detect_ideal_geometry(mesh)
    assert ideal.report["staircase"]
    holes = _holes(ideal)
    assert len(holes) == 3
    for hole, (_, _, r) in _match(holes, holes_true):
        assert abs(2 * hole.radius_mm - 2 * r) <= 0.05
        assert _angle_deg(hole.axis_dir, np.array([0.0, 0.0, 1.0])) <= 0.5
    # found within the detection's CPU budget (not wall time: that is the machine's load)
    assert ideal.report["time_budget_exhausted"] is False


def test_no_primitives_is_identity():
    ideal = IdealGeometry()
    from pipeline.decompose.ideal import apply_ideal

    shape = object()
    assert apply_ideal(shape, ideal) == (shape, {}, [])


def test_write_step_schema_product_and_names(drilled):
    mesh, ideal = drilled
    shape = fix_orientation(faceted_solid(mesh, split_bodies(mesh)))
    ap242 = write_step(shape, product_name="plate_part", schema="AP242")
    assert b"AP242" in ap242 and b"plate_part" in ap242 and b".MILLI." in ap242
    assert read_face_names(ap242) == {}
    assert check_shape(read_step(ap242)).valid
    with pytest.raises(ExportFailed):
        write_step(shape, schema="AP203")


def test_large_surface_is_fitted_on_the_given_fit_surface(drilled, monkeypatch):
    """A surface over MAX_FIT_FACES is fitted on ``fit_surface`` (here the plate itself
    under a 4x subdivided copy: the same geometry), faces mapped back onto the surface."""
    import trimesh

    from pipeline.core.mesh import Mesh
    from pipeline.decompose.ideal import constants

    mesh, ideal = drilled
    vertices, faces = trimesh.remesh.subdivide(np.asarray(mesh.vertices), np.asarray(mesh.faces))
    fine = Mesh(vertices, faces)
    monkeypatch.setattr(constants, "MAX_FIT_FACES", mesh.n_faces + 1)
    on_fine = detect_ideal_geometry(fine, fit_surface=mesh)
    assert on_fine.report["n_fit_faces"] == mesh.n_faces
    assert on_fine.report["n_surface_faces"] == fine.n_faces
    expected = {h.name: h for h in _holes(ideal)}
    for hole in _holes(on_fine):
        assert hole.radius_mm == pytest.approx(expected[hole.name].radius_mm, abs=1e-9)
        # faces map back by nearest centroid: about the 4 sub-faces of each, on the wall
        assert len(hole.faces) == pytest.approx(4 * len(expected[hole.name].faces), rel=0.1)
        centroids = fine.triangles[hole.faces].mean(axis=1)
        rho = np.hypot(centroids[:, 0] - hole.axis_point[0], centroids[:, 1] - hole.axis_point[1])
        assert np.mean(np.abs(rho - hole.radius_mm) < 0.1) > 0.9
    assert len(_holes(on_fine)) == 3


def test_detection_budget_is_cpu_time(drilled):
    _, ideal = drilled
    assert ideal.report["time_budget_exhausted"] is False
    assert 0 <= ideal.report["cpu_seconds"] < 30


def test_fit_cylinder_recovers_a_tilted_cylinder():
    from pipeline.decompose.ideal.fit import _basis, fit_circle_on_axis, fit_cylinder

    rng = np.random.default_rng(3)
    axis = np.array([0.2, -0.1, 1.0]) / np.linalg.norm([0.2, -0.1, 1.0])
    e1, e2 = _basis(axis)
    centre = np.array([5.0, -2.0, 1.0])
    theta, t = rng.uniform(0, 2 * np.pi, 400), rng.uniform(-4, 4, 400)
    pts = (centre + 6.0 * (np.cos(theta)[:, None] * e1 + np.sin(theta)[:, None] * e2)
           + t[:, None] * axis + rng.normal(0, 0.005, (400, 3)))
    guess = axis + np.array([0.05, 0.03, 0.0])
    point, found, radius, rms = fit_cylinder(pts, centre + [0.3, 0.2, 0.0],
                                             guess / np.linalg.norm(guess), 5.5, 0.05)
    assert radius == pytest.approx(6.0, abs=2e-3)
    assert _angle_deg(found, axis) < 0.05
    d = point - centre
    assert np.linalg.norm(d - (d @ axis) * axis) < 2e-3
    assert rms < 0.01
    point, radius, _ = fit_circle_on_axis(pts, centre + [0.3, 0.2, 0.0], axis, 5.5, 0.05)
    assert radius == pytest.approx(6.0, abs=2e-3)


def test_a_boolean_that_breaks_the_solid_is_refused():
    """OCC may report a fuse/cut done whose result lost most of the part (seen on the
    michell hub's polygonal solid): such a result is refused and the primitive left out."""
    from OCP.BRepAlgoAPI import BRepAlgoAPI_Cut
    from OCP.BRepPrimAPI import BRepPrimAPI_MakeBox, BRepPrimAPI_MakeCylinder
    from OCP.gp import gp_Ax2, gp_Dir, gp_Pnt

    from pipeline.decompose.ideal.apply import _plausible
    from pipeline.kernels.occ import as_compound

    box = BRepPrimAPI_MakeBox(40.0, 20.0, 5.0).Shape()
    drill = BRepPrimAPI_MakeCylinder(gp_Ax2(gp_Pnt(10, 10, -1), gp_Dir(0, 0, 1)), 3.0, 7.0).Shape()
    drilled = BRepAlgoAPI_Cut(box, drill).Shape()
    assert _plausible(box, drilled, drill, fuse=False)
    sliver = BRepPrimAPI_MakeBox(1.0, 1.0, 0.01).Shape()  # "done", but the part is gone
    assert not _plausible(box, sliver, drill, fuse=False)
    two = as_compound([BRepPrimAPI_MakeBox(gp_Pnt(0, 0, 0), 19.0, 20.0, 5.0).Shape(),
                       BRepPrimAPI_MakeBox(gp_Pnt(21, 0, 0), 19.0, 20.0, 5.0).Shape()])
    assert not _plausible(box, two, drill, fuse=False)  # a hole never splits a part
    assert not _plausible(box, drilled, drill, fuse=True)  # a fuse cannot lose volume


def test_the_volumes_of_one_application_are_measured_once_per_shape(monkeypatch):
    """The batched cut's part is the batched fuse's result: its exact volume is not
    integrated twice (and the answers are shape_volume's own)."""
    from OCP.BRepPrimAPI import BRepPrimAPI_MakeBox

    import pipeline.decompose.ideal.apply as apply_mod
    from pipeline.kernels.occ import shape_volume

    calls: list[object] = []

    def counted(shape, **kw):  # noqa: ANN001, ANN003, ANN202
        calls.append(shape)
        return shape_volume(shape, **kw)

    monkeypatch.setattr(apply_mod, "shape_volume", counted)
    box = BRepPrimAPI_MakeBox(40.0, 20.0, 5.0).Shape()
    other = BRepPrimAPI_MakeBox(4.0, 2.0, 5.0).Shape()
    volume = apply_mod._Volumes()
    assert volume(box) == pytest.approx(4000.0) and volume(box) == volume(box)
    assert volume(other) == pytest.approx(40.0)
    assert len(calls) == 2


def test_a_primitive_left_out_is_a_warning_of_the_judged_candidate():
    """A boss that does not touch the part would fuse on as a second solid: the judge
    leaves it out, the candidate stays one solid and says which primitive it dropped."""
    from OCP.BRepPrimAPI import BRepPrimAPI_MakeBox
    from pipeline_shapes import box_triangles

    from pipeline.core.meshops import weld

    boss = Cylinder(name="boss_9", kind="boss", axis_point=np.array([100.0, 10.0, 0.0]),
                    axis_dir=np.array([0.0, 0.0, 1.0]), radius_mm=4.0, extent_mm=(0.0, 5.0),
                    coverage_deg=360.0, faces=np.arange(3), rms_mm=0.01, area_mm2=125.0)
    judge = Judge(weld(box_triangles((40.0, 20.0, 5.0))), 1, ideal=IdealGeometry((boss,)))
    judged = judge(BRepPrimAPI_MakeBox(40.0, 20.0, 5.0).Shape(), full=False)
    assert judged.check.n_solids == 1 and judged.check.valid
    assert len(judged.warnings) == 1 and "boss_9" in judged.warnings[0]


def test_holes_are_named_by_what_they_are():
    """Bolt holes in the plate, one pin bore through both lugs of a clevis (coaxial
    holes: pin_bore, not bolt_hole), as #18 asked of a bracket whose pin bore was
    named bolt_hole_3."""
    from ideal_shapes import clevis_mesh

    ideal = detect_ideal_geometry(clevis_mesh())
    holes = {h.name: h for h in _holes(ideal)}
    bolts = sorted(n for n in holes if n.startswith("bolt_hole"))
    pins = sorted(n for n in holes if n.startswith("pin_bore"))
    assert bolts == ["bolt_hole_1", "bolt_hole_2"], sorted(holes)
    assert pins and all(abs(holes[n].axis_dir[1]) > 0.99 for n in pins), sorted(holes)
    assert all(abs(holes[n].radius_mm - 4.0) < 0.05 for n in pins)
    assert all(abs(holes[n].radius_mm - 3.0) < 0.05 for n in bolts)


def test_bosses_are_checked_against_the_non_design_region():
    """With a non-design region, a boss is named only if the region has a boss of that
    axis and radius (#18: horizontal r 4 bosses reported where the non-design file had
    vertical r 9 ones)."""
    from OCP.BRepAlgoAPI import BRepAlgoAPI_Fuse
    from OCP.BRepPrimAPI import BRepPrimAPI_MakeBox, BRepPrimAPI_MakeCylinder
    from OCP.gp import gp_Ax2, gp_Dir, gp_Pnt

    from pipeline.core.meshops import weld
    from pipeline.decompose.ideal.detect import _confirmed_bosses
    from pipeline.decompose.ideal.fit import CylinderFit
    from pipeline.kernels.occ import tessellate

    plate = BRepPrimAPI_MakeBox(60.0, 40.0, 5.0).Shape()
    boss = BRepPrimAPI_MakeCylinder(gp_Ax2(gp_Pnt(20.0, 20.0, 5.0), gp_Dir(0, 0, 1)), 9.0, 12.0)
    non_design = weld(tessellate(BRepAlgoAPI_Fuse(plate, boss.Shape()).Shape(), 0.02).triangles)

    def fit(point, axis, radius):
        return CylinderFit(point=np.array(point, float), axis=np.array(axis, float),
                           radius=radius, faces=np.arange(4), rms=0.01, hole=False)

    true = ("boss", fit([20.0, 20.0, 9.0], [0, 0, 1], 9.1), 360.0)
    wrong = ("boss", fit([20.0, 11.0, 9.0], [1, 0, 0], 4.0), 320.0)
    hole = ("hole", fit([50.0, 30.0, 0.0], [0, 0, 1], 3.0), 360.0)
    kept, dropped = _confirmed_bosses([true, wrong, hole], non_design)
    assert [k for k, _, _ in kept] == ["boss", "hole"] and kept[0][1] is true[1]
    assert len(dropped) == 1 and dropped[0]["radius_mm"] == 4.0
    assert "non-design" in dropped[0]["reason"]


def test_a_hole_left_out_is_named_nowhere(monkeypatch):
    """#18: a bracket's bolt_hole_4 was reported left out yet named in the STEP and the
    FEA groups (the base's own hole wall matched its cylinder). A primitive whose
    defining boolean fails is named on no face. The failure is forced here: the real
    booleans of the same path are exercised by the drilled-plate tests above."""
    from OCP.BRepAlgoAPI import BRepAlgoAPI_Cut
    from OCP.BRepPrimAPI import BRepPrimAPI_MakeBox, BRepPrimAPI_MakeCylinder
    from OCP.gp import gp_Ax2, gp_Dir, gp_Pnt

    from pipeline.decompose.ideal import apply as apply_mod

    box = BRepPrimAPI_MakeBox(40.0, 20.0, 5.0).Shape()
    drill = BRepPrimAPI_MakeCylinder(gp_Ax2(gp_Pnt(10, 10, -1), gp_Dir(0, 0, 1)), 3.0, 7.0)
    drilled = BRepAlgoAPI_Cut(box, drill.Shape()).Shape()
    hole = Cylinder(name="bolt_hole_1", kind="hole", axis_point=np.array([10.0, 10.0, 0.0]),
                    axis_dir=np.array([0.0, 0.0, 1.0]), radius_mm=3.0, extent_mm=(0.0, 5.0),
                    coverage_deg=360.0, faces=np.arange(3), rms_mm=0.01, area_mm2=94.0)
    _, names, warnings = apply_mod.apply_primitives(drilled, (hole,))
    assert "bolt_hole_1" in names and warnings == []
    monkeypatch.setattr(apply_mod, "_plausible", lambda before, after, tool, *, fuse, **_: fuse)
    _, names, warnings = apply_mod.apply_primitives(drilled, (hole,))
    assert "bolt_hole_1" not in names
    assert any("bolt_hole_1" in w and "left out" in w for w in warnings)


def test_a_long_round_bar_without_a_non_design_region_is_a_member_not_a_boss():
    """#15: without a non-design region, a 'boss' many radii long is a member of the
    optimised part (the false bosses on marching-cubes bars added 7-19 % of volume);
    a short one stays a boss, renamed in order."""
    from pipeline.decompose.ideal.detect import _without_members

    def boss(name, length):
        return Cylinder(name=name, kind="boss", axis_point=np.zeros(3),
                        axis_dir=np.array([0.0, 0.0, 1.0]), radius_mm=2.0,
                        extent_mm=(0.0, length), coverage_deg=330.0, faces=np.arange(3),
                        rms_mm=0.01, area_mm2=50.0, source="fit")

    kept, members = _without_members([boss("boss_1", 30.0), boss("boss_2", 6.0)])
    assert [(c.name, c.extent_mm[1]) for c in kept] == [("boss_1", 6.0)]
    assert members == [{"radius_mm": 2.0, "length_mm": 30.0}]
