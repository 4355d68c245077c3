"""The rules of pipeline/'s layout (docs/architecture.md, "The pipeline's rooms"): a room
per stage, at most 16 top-level entries, no import cycle between any two modules (at
module level or inside functions), no module importing another module's private names."""

from __future__ import annotations

import ast
import re
import subprocess
import sys
from pathlib import Path

import pytest

PIPELINE = Path(__file__).resolve().parents[3] / "pipeline"
MAX_TOP_LEVEL_ENTRIES = 16


def _modules() -> dict[str, Path]:
    out = {}
    for path in sorted(PIPELINE.rglob("*.py")):
        parts = list(path.relative_to(PIPELINE.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


MODULES = _modules()


def _imports(name: str, path: Path) -> list[tuple[str, list[str], int]]:
    """(imported module, imported names, line) of every import of a pipeline module in
    ``path``, wherever it sits (module level, functions, TYPE_CHECKING blocks)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(a.name, [], node.lineno) for a in node.names
                      if a.name.split(".")[0] == "pipeline"]
        elif isinstance(node, ast.ImportFrom):
            assert node.level == 0, f"{path}:{node.lineno}: relative import"
            if node.module and node.module.split(".")[0] == "pipeline":
                found.append((node.module, [a.name for a in node.names], node.lineno))
    return found


def _edges() -> dict[str, set[str]]:
    edges: dict[str, set[str]] = {name: set() for name in MODULES}
    for name, path in MODULES.items():
        for module, names, _ in _imports(name, path):
            targets = [f"{module}.{n}" for n in names if f"{module}.{n}" in MODULES]
            if len(targets) < len(names) or not names:
                targets.append(module)  # names defined in ``module`` itself
            edges[name] |= {t for t in targets if t in MODULES and t != name}
    return edges


def test_every_stage_has_its_room_and_the_top_level_is_small() -> None:
    from pipeline.run import STAGES

    entries = sorted(p.name for p in PIPELINE.iterdir() if p.name != "__pycache__")
    assert len(entries) <= MAX_TOP_LEVEL_ENTRIES, entries
    for stage in STAGES:
        assert (PIPELINE / stage / "__init__.py").exists() or \
            (PIPELINE / f"{stage}.py").exists(), f"stage {stage} has no room"
    for room in ("reconstruct", "export", "verify"):
        assert (PIPELINE / room / "__init__.py").exists(), f"{room} is not a package"


def test_no_import_cycle_between_any_two_modules() -> None:
    edges = _edges()
    # Tarjan's strongly connected components: every component must be one module.
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    cycles: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in edges[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                cycles.append(sorted(component))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    assert cycles == []


def test_no_module_imports_another_modules_private_names() -> None:
    offenders = []
    for name, path in MODULES.items():
        for module, names, line in _imports(name, path):
            offenders += [f"{path.relative_to(PIPELINE.parent)}:{line} {module}.{n}"
                          for n in names if n.startswith("_") and module != name]
        # the gmsh child runs functions named by strings: public ones only
        for match in re.finditer(r"[\"'](pipeline\.[\w.]+):(\w+)[\"']", path.read_text()):
            if match.group(2).startswith("_"):
                offenders.append(f"{path.relative_to(PIPELINE.parent)}: {match.group(0)}")
    assert offenders == []


@pytest.mark.parametrize("module", ["pipeline.ingest.stl", "pipeline.ingest.screen",
                                    "pipeline.errors"])
def test_the_modules_the_api_imports_stay_light(module: str) -> None:
    """The API imports these at the door; they must not pull in a stage or a kernel."""
    edges = _edges()
    seen, todo = set(), [module]
    while todo:
        m = todo.pop()
        if m not in seen:
            seen.add(m)
            todo += edges[m]
    allowed = {"pipeline", "pipeline.ingest", "pipeline.ingest.stl", "pipeline.ingest.screen",
               "pipeline.errors",
               "pipeline.tolerances"}
    assert seen <= allowed, seen - allowed


@pytest.mark.parametrize("target", sorted({
    m.group(1) for path in PIPELINE.rglob("*.py")
    for m in re.finditer(r"[\"'](pipeline\.[\w.]+):\w+_in_process[\"']", path.read_text())}))
def test_the_gmsh_child_starts_without_numba(target: str) -> None:
    """Every gmsh call starts a fresh interpreter (kernels.gmsh_child) that imports its
    target's module: numba there cost each start 0.5-0.8 s and is never used (an OCC
    child, the edit check's booleans, loads OCP and nothing else of the three)."""
    code = (f"import sys, importlib; importlib.import_module({target!r}); "
            "print(sorted(m for m in ('numba', 'OCP', 'pymeshlab') if m in sys.modules))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=True, cwd=PIPELINE.parent)
    expected = "['OCP']" if target in OCC_CHILDREN else "[]"
    assert done.stdout.strip() == expected, (target, done.stdout)


#: child targets whose work is OpenCASCADE's
OCC_CHILDREN = {"pipeline.kernels.edits"}


#: The rooms in the order the method runs them; a room may import the rooms before it.
ROOM_ORDER = ("ingest", "prepare", "medial", "decompose", "reconstruct", "export", "verify")
SHARED = {"pipeline", "pipeline.errors", "pipeline.params", "pipeline.progress",
          "pipeline.tolerances"}
TOP = {"pipeline.run", "pipeline.analysis"}


def _room(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def test_rooms_import_only_the_layers_below_them() -> None:
    """core: the shared layer only; kernels: core too; a stage: core, kernels and the
    stages before it; run and analysis: anything."""
    bad = []
    for name, targets in _edges().items():
        if name in TOP or name in SHARED:
            if name in SHARED:
                bad += [f"{name} -> {t}" for t in targets if t not in SHARED]
            continue
        room = _room(name)
        for t in targets:
            other = _room(t)
            if t in SHARED or other == room:
                continue
            if room == "core":
                ok = False
            elif room == "kernels":
                ok = other == "core"
            else:
                ok = other in ("core", "kernels") or (
                    other in ROOM_ORDER and ROOM_ORDER.index(other) < ROOM_ORDER.index(room))
            if not ok:
                bad.append(f"{name} -> {t}")
    assert sorted(bad) == []


def test_opencascade_is_called_from_the_kernels_room_only() -> None:
    """Every OCC call goes through pipeline/kernels/ (status checked, failures raised);
    verify/report.py only reads OCP's version for report.json."""
    offenders = []
    for name, path in MODULES.items():
        if _room(name) == "kernels" or name == "pipeline.verify.report":
            continue
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            modules = ([a.name for a in node.names] if isinstance(node, ast.Import)
                       else [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            offenders += [f"{name}:{node.lineno} {m}" for m in modules
                          if m.split(".")[0] == "OCP"]
    assert offenders == []


def test_pymeshlab_filters_with_parameters_go_through_run_filter() -> None:
    """pymeshlab keeps a passed parameter as the filter's default for the rest of the
    process (core/meshlab.py): a filter that takes parameters is called through
    ``run_filter``, which passes all of them, never directly."""
    from pipeline.core.meshlab import FILTER_DEFAULTS

    offenders = []
    for name, path in MODULES.items():
        if name == "pipeline.core.meshlab":
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                    and node.func.attr in FILTER_DEFAULTS):
                offenders.append(f"{name}:{node.lineno} {node.func.attr}")
    assert offenders == []
