"""gmsh in a child process: results come back, a timeout or a raising progress
callback kills the child (real gmsh, real processes, no fakes)."""

from __future__ import annotations

import os
import signal
import sys
import threading
import time

import numpy as np
import pytest
from fea_shapes import bar, occ_step, thin_tube

from pipeline.core.mesh import Mesh
from pipeline.errors import ExportFailed
from pipeline.export.fea.mesh import FeaMesh, fea_mesh
from pipeline.export.fea.surface import surface_tet_mesh
from pipeline.kernels.gmsh import surface_mesh_ok
from pipeline.kernels.gmsh_child import run_in_child

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")

#: thin_tube at 0.3 mm makes ~50k tets in 2-4 s: long enough to be interrupted.
_SLOW_SIZE_MM = 0.3
#: ... at 0.2 mm ~160k tets (2D alone > 1 s): the progress callback repeats meanwhile.
_SLOWER_SIZE_MM = 0.2


@pytest.fixture(scope="module")
def tube_step() -> bytes:
    return occ_step(thin_tube)


def _gmsh_children() -> set[int]:
    """Live child processes of this process running pipeline.kernels.gmsh_child."""
    out = set()
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as fh:
                ppid = int(fh.read().rsplit(")", 1)[1].split()[1])
            with open(f"/proc/{entry}/cmdline", "rb") as fh:
                cmdline = fh.read()
        except (OSError, IndexError, ValueError):
            continue
        if ppid == os.getpid() and b"pipeline.kernels.gmsh_child" in cmdline:
            out.add(int(entry))
    return out


class _ChildWatcher:
    """Records the gmsh children seen while the ``with`` block runs."""

    def __enter__(self) -> _ChildWatcher:
        self.seen: set[int] = set()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._watch, daemon=True)
        self._thread.start()
        return self

    def _watch(self) -> None:
        while not self._stop.wait(0.02):
            self.seen |= _gmsh_children()

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()


def _gone(pid: int) -> bool:
    return not os.path.exists(f"/proc/{pid}")  # killed and reaped (no zombie left)


def test_a_normal_mesh_comes_back_from_the_child():
    with _ChildWatcher() as watch:
        mesh = fea_mesh(occ_step(bar), element_size_mm=2.0)
    assert isinstance(mesh, FeaMesh) and mesh.tets.shape[1] == 4 and len(mesh.tets) > 0
    assert mesh.nodes.min(axis=0) == pytest.approx([0, 0, 0], abs=1e-6)
    assert mesh.nodes.max(axis=0) == pytest.approx([40, 4, 4], abs=1e-6)
    assert mesh.stats["n_tets"] == len(mesh.tets) and mesh.stats["n_nodes"] == len(mesh.nodes)
    assert np.isin(mesh.skin_nodes, np.arange(len(mesh.nodes))).all()
    assert watch.seen and all(_gone(pid) for pid in watch.seen)


def test_every_step_of_a_quick_mesh_is_reported_in_order():
    calls: list[tuple[str, float]] = []
    fea_mesh(occ_step(bar), element_size_mm=2.0, on_step=lambda s, f: calls.append((s, f)))
    steps = list(dict.fromkeys(s for s, _ in calls))
    assert steps == ["gmsh import", "gmsh 2D", "gmsh 3D", "gmsh optimise", "gmsh read mesh"]


def test_timeout_raises_export_failed_and_kills_the_child(tube_step):
    t0 = time.monotonic()
    with _ChildWatcher() as watch, pytest.raises(ExportFailed, match=(
            r"gmsh did not finish the 3D mesh within 0\.5 s")):
        fea_mesh(tube_step, element_size_mm=_SLOW_SIZE_MM, timeout_s=0.5)
    assert time.monotonic() - t0 < 2.0
    assert watch.seen and all(_gone(pid) for pid in watch.seen)
    assert not _gmsh_children()


def test_an_exception_from_the_progress_callback_kills_the_child(tube_step):
    class Cancelled(Exception):
        pass

    calls: list[tuple[str, float]] = []
    children: list[set[int]] = []

    def on_step(step: str, fraction: float) -> None:
        calls.append((step, fraction))
        if len(calls) >= 2 and calls[-1] == calls[-2]:  # a repeat: the periodic tick
            children.append(_gmsh_children())
            raise Cancelled

    t0 = time.monotonic()
    with pytest.raises(Cancelled):  # unchanged, not converted to ExportFailed
        fea_mesh(tube_step, element_size_mm=_SLOWER_SIZE_MM, on_step=on_step)
    assert time.monotonic() - t0 < 5.0
    assert calls[0] == ("gmsh import", 0.0) and all(s.startswith("gmsh") for s, _ in calls)
    assert [f for _, f in calls] == sorted(f for _, f in calls)
    assert len(children) == 1 and len(children[0]) == 1
    assert all(_gone(pid) for pid in children[0])


def test_an_error_in_the_child_comes_back_with_its_message():
    with pytest.raises(ExportFailed, match="gmsh"):
        fea_mesh(b"ISO-10303-21;\nnot really a STEP file", element_size_mm=1.0)
    with pytest.raises(ExportFailed, match="could not fill the surface"):
        triangle = Mesh(np.eye(3), np.array([[0, 1, 2], [0, 2, 1]]))
        surface_tet_mesh(triangle, element_size_mm=1.0)


def test_a_child_killed_by_a_signal_is_export_failed(tube_step):
    pids: list[int] = []

    def kill(pid: int) -> None:
        pids.append(pid)
        os.kill(pid, signal.SIGKILL)

    with pytest.raises(ExportFailed, match="killed by SIGKILL"):
        run_in_child("pipeline.export.fea.mesh:fea_mesh_in_process",
                     {"step": tube_step, "element_size_mm": 1.0, "order": 1, "named_faces": {}},
                     timeout_s=30.0, label="3D mesh", on_start=kill)
    assert _gone(pids[0])


def test_the_surface_gate_fails_on_timeout(tube_step):
    assert surface_mesh_ok(tube_step, 2.0)[0]
    ok, message = surface_mesh_ok(tube_step, 2.0, timeout_s=0.01)
    assert ok is False and "did not finish the 2D surface mesh within 0.01 s" in message
    assert not _gmsh_children()
