"""Load cases: supports, loads and material in the corpus ``cases.json`` schema.

Input is JSON bytes holding either one case object
(``{"supports": [...], "loads": [...], "material": {...}, "load_cases"?: [...]}``)
or a whole ``cases.json`` (``{"schema": ..., "cases": [...]}``), from which the
case is chosen by ``case_name`` or else by the model's file name (``case`` or
``files.stl``). Lengths mm, forces N, E in MPa.

A region is ``{"box": [xmin, ymin, zmin, xmax, ymax, zmax]}``, optionally
narrowed by ``"cylinder": {"axis_point", "axis_dir", "r_min", "r_max"}`` (keep
points whose distance from the axis lies in [r_min, r_max]) and/or
``"surface": "top (+z facing)"`` (keep surface facing that way). Errors are
:class:`InvalidInput` with code ``invalid_load_case`` (malformed) or
``load_case_not_found`` (a whole file without a matching case).
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass, replace
from pathlib import PurePath
from typing import Any

import numpy as np

from pipeline.errors import InvalidInput
from pipeline.tolerances import LOADCASE_FACING_COS

__all__ = ["CylinderShell", "Region", "Support", "Load", "LoadSet", "Material", "LoadCase",
           "parse_load_case"]

_AXES = {"x": 0, "y": 1, "z": 2}
_WORDS = {"top": "+z", "bottom": "-z"}


@dataclass(frozen=True)
class CylinderShell:
    """The points (mm) between radii ``r_min`` and ``r_max`` of an axis: a load case's
    bore region (not an ideal-geometry primitive, see pipeline.decompose.ideal)."""

    axis_point: tuple[float, float, float]
    axis_dir: tuple[float, float, float]  # unit vector
    r_min: float
    r_max: float


@dataclass(frozen=True)
class Region:
    """Box (mm), optional cylinder shell and optional facing direction (unit vector)."""

    box: tuple[float, float, float, float, float, float]
    cylinder: CylinderShell | None = None
    facing: tuple[float, float, float] | None = None

    def contains(self, points: np.ndarray) -> np.ndarray:
        """(n,) bool: which of the (n, 3) points (mm) lie in the box and cylinder shell."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        lo, hi = np.array(self.box[:3]), np.array(self.box[3:])
        inside = np.all((p >= lo) & (p <= hi), axis=1)
        if self.cylinder is not None:
            c = self.cylinder
            rel = p - np.array(c.axis_point)
            axial = rel @ np.array(c.axis_dir)
            r = np.linalg.norm(rel - np.outer(axial, c.axis_dir), axis=1)
            inside &= (r >= c.r_min) & (r <= c.r_max)
        return inside

    def faces_toward(self, normals: np.ndarray) -> np.ndarray:
        """(m,) bool: which unit normals face ``facing`` (all True without one)."""
        n = np.asarray(normals, dtype=np.float64).reshape(-1, 3)
        if self.facing is None:
            return np.ones(len(n), dtype=bool)
        return n @ np.array(self.facing) >= LOADCASE_FACING_COS


@dataclass(frozen=True)
class Support:
    region: Region
    kind: str = "fixed"


@dataclass(frozen=True)
class Load:
    region: Region
    force_N: tuple[float, float, float]  # noqa: N815 - the schema's name, with its unit


@dataclass(frozen=True)
class LoadSet:
    """Loads acting together (one load case of the optimisation)."""

    name: str
    loads: tuple[Load, ...]


@dataclass(frozen=True)
class Material:
    E_MPa: float  # noqa: N815
    nu: float


@dataclass(frozen=True)
class LoadCase:
    """Supports shared by every load set, the load sets, and the material."""

    name: str
    supports: tuple[Support, ...]
    load_sets: tuple[LoadSet, ...]
    material: Material

    def widened(self, pad_mm: float) -> LoadCase:
        """The same case with every region grown by ``pad_mm``: boxes on every side,
        cylinder shells inwards and outwards (a thickness variant's faces moved)."""
        def grow(r: Region) -> Region:
            x0, y0, z0, x1, y1, z1 = r.box
            box = (x0 - pad_mm, y0 - pad_mm, z0 - pad_mm, x1 + pad_mm, y1 + pad_mm, z1 + pad_mm)
            c = r.cylinder
            if c is not None:
                c = replace(c, r_min=max(c.r_min - pad_mm, 0.0), r_max=c.r_max + pad_mm)
            return replace(r, box=box, cylinder=c)

        return replace(
            self, supports=tuple(replace(s, region=grow(s.region)) for s in self.supports),
            load_sets=tuple(replace(ls, loads=tuple(replace(ld, region=grow(ld.region))
                                                    for ld in ls.loads))
                            for ls in self.load_sets))

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "n_supports": len(self.supports),
                "load_sets": [{"name": s.name, "n_loads": len(s.loads),
                               "total_force_N": np.sum([ld.force_N for ld in s.loads],
                                                       axis=0).tolist()}
                              for s in self.load_sets],
                "material": {"E_MPa": self.material.E_MPa, "nu": self.material.nu}}


def parse_load_case(data: bytes, *, case_name: str | None = None,
                    model_filename: str | None = None) -> LoadCase:
    """Parse and validate load-case JSON bytes (see the module docstring)."""
    try:
        doc = json.loads(bytes(data).decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise _bad(f"the load case is not valid JSON: {exc}") from None
    if not isinstance(doc, dict):
        raise _bad("the load case must be a JSON object")
    if "cases" in doc:
        doc = _pick_case(doc["cases"], case_name, model_filename)
    return _case(doc)


def _pick_case(cases: Any, case_name: str | None, model_filename: str | None) -> dict:
    if not isinstance(cases, list) or not cases or not all(isinstance(c, dict) for c in cases):
        raise _bad("'cases' must be a non-empty list of objects")
    if case_name is None and len(cases) == 1:
        return cases[0]
    stem = PurePath(model_filename).stem if model_filename else None
    for c in cases:
        names = {c.get("case"), PurePath(str(c.get("files", {}).get("stl", ""))).stem}
        if (case_name is not None and case_name in names) or (
                case_name is None and stem is not None and stem in names):
            return c
    wanted = case_name or stem
    known = ", ".join(str(c.get("case")) for c in cases)
    raise InvalidInput(f"The load-case file has no case named {wanted!r} (it has: {known}).",
                       code="load_case_not_found")


def _case(doc: dict) -> LoadCase:
    supports = tuple(_support(s, f"supports[{i}]")
                     for i, s in enumerate(_list(doc, "supports", "the case")))
    if "load_cases" in doc:
        sets = []
        for i, lc in enumerate(_list(doc, "load_cases", "the case")):
            where = f"load_cases[{i}]"
            if not isinstance(lc, dict):
                raise _bad(f"{where} must be an object")
            sets.append(LoadSet(str(lc.get("name", f"LC{i + 1}")), _loads(lc, where)))
        load_sets = tuple(sets)
    else:
        load_sets = (LoadSet("LC1", _loads(doc, "the case")),)
    return LoadCase(str(doc.get("case", "load_case")), supports, load_sets,
                    _material(doc.get("material")))


def _loads(doc: dict, where: str) -> tuple[Load, ...]:
    out = []
    for i, ld in enumerate(_list(doc, "loads", where)):
        w = f"{where}.loads[{i}]"
        if not isinstance(ld, dict):
            raise _bad(f"{w} must be an object")
        force = _vector(ld.get("force_N"), f"{w}.force_N")
        out.append(Load(_region(ld.get("region"), f"{w}.region"), force))
    return tuple(out)


def _support(s: Any, where: str) -> Support:
    if not isinstance(s, dict):
        raise _bad(f"{where} must be an object")
    kind = s.get("type", "fixed")
    if kind != "fixed":
        raise _bad(f"{where}.type must be 'fixed' (got {kind!r})")
    return Support(_region(s.get("region"), f"{where}.region"), kind)


def _region(r: Any, where: str) -> Region:
    if not isinstance(r, dict):
        raise _bad(f"{where} must be an object with a 'box'")
    box = _numbers(r.get("box"), 6, f"{where}.box")
    if any(box[k] > box[k + 3] for k in range(3)):
        raise _bad(f"{where}.box must be [xmin, ymin, zmin, xmax, ymax, zmax] with min <= max")
    cyl = None
    if r.get("cylinder") is not None:
        c = r["cylinder"]
        if not isinstance(c, dict):
            raise _bad(f"{where}.cylinder must be an object")
        point = _vector(c.get("axis_point"), f"{where}.cylinder.axis_point")
        axis = np.array(_vector(c.get("axis_dir"), f"{where}.cylinder.axis_dir"))
        if np.linalg.norm(axis) == 0:
            raise _bad(f"{where}.cylinder.axis_dir must not be zero")
        r_min = _number(c.get("r_min", 0.0), f"{where}.cylinder.r_min")
        r_max = _number(c.get("r_max"), f"{where}.cylinder.r_max")
        if not 0 <= r_min <= r_max:
            raise _bad(f"{where}.cylinder needs 0 <= r_min <= r_max")
        unit = axis / np.linalg.norm(axis)
        cyl = CylinderShell(point, (float(unit[0]), float(unit[1]), float(unit[2])), r_min, r_max)
    facing = _facing(r["surface"], f"{where}.surface") if r.get("surface") is not None else None
    return Region(box, cyl, facing)  # type: ignore[arg-type]


def _facing(text: Any, where: str) -> tuple[float, float, float]:
    """'top (+z facing)' → (0, 0, 1); accepts '+x' … '-z', 'top', 'bottom'."""
    if not isinstance(text, str):
        raise _bad(f"{where} must be a string such as 'top (+z facing)'")
    match = re.search(r"([+-])\s*([xyz])\b", text.lower())
    if match is None:
        word = next((w for w in _WORDS if w in text.lower()), None)
        match = re.search(r"([+-])([xyz])", _WORDS[word]) if word else None
    if match is None:
        raise _bad(f"{where} {text!r}: expected a direction such as 'top (+z facing)' or '-x'")
    v = [0.0, 0.0, 0.0]
    v[_AXES[match.group(2)]] = 1.0 if match.group(1) == "+" else -1.0
    return (v[0], v[1], v[2])


def _material(m: Any) -> Material:
    if not isinstance(m, dict):
        raise _bad("the case needs a 'material' object with E_MPa and nu")
    e = _number(m.get("E_MPa"), "material.E_MPa")
    nu = _number(m.get("nu"), "material.nu")
    if e <= 0:
        raise _bad("material.E_MPa must be positive")
    if not -1.0 < nu < 0.5:
        raise _bad("material.nu must lie in (-1, 0.5)")
    return Material(e, nu)


def _list(doc: dict, key: str, where: str) -> list:
    value = doc.get(key)
    if not isinstance(value, list) or not value:
        raise _bad(f"{where} needs a non-empty '{key}' list")
    return value


def _vector(v: Any, where: str) -> tuple[float, float, float]:
    a, b, c = _numbers(v, 3, where)
    return (a, b, c)


def _numbers(v: Any, n: int, where: str) -> tuple[float, ...]:
    if not isinstance(v, list) or len(v) != n:
        raise _bad(f"{where} must be a list of {n} numbers")
    return tuple(_number(x, where) for x in v)


def _number(x: Any, where: str) -> float:
    if isinstance(x, bool) or not isinstance(x, int | float) or not math.isfinite(x):
        raise _bad(f"{where} must be a finite number (got {x!r})")
    return float(x)


def _bad(message: str) -> InvalidInput:
    return InvalidInput(f"Invalid load case: {message}.", code="invalid_load_case")
