"""Named face groups in STEP files (XCAF), written and read back.

A name such as ``bolt_hole_1`` is put on a face as a ``TDataStd_Name`` on the
face's sub-shape label of an XCAF document; ``STEPCAFControl_Writer`` with
``write.stepcaf.subshapes.name = 1`` writes it as the face entity's name
(``ADVANCED_FACE('bolt_hole_1', …)``). gmsh's STEP import does not read
sub-shape names, so :func:`read_face_names` reads them back with
``STEPCAFControl_Reader`` (``read.stepcaf.subshapes.name = 1``) and callers map
the faces to gmsh surfaces by geometry (see :mod:`pipeline.export.fea.mesh`).
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Mapping, Sequence
from typing import Any

from OCP.IFSelect import IFSelect_RetDone
from OCP.Interface import Interface_Static
from OCP.OCP.collections import Sequence_TDF_Label as TDF_LabelSequence
from OCP.STEPCAFControl import STEPCAFControl_Reader, STEPCAFControl_Writer
from OCP.TCollection import TCollection_ExtendedString
from OCP.TDataStd import TDataStd_Name
from OCP.TDF import TDF_ChildIterator, TDF_Label
from OCP.TDocStd import TDocStd_Document
from OCP.TopAbs import TopAbs_FACE
from OCP.TopoDS import TopoDS, TopoDS_Shape
from OCP.XCAFApp import XCAFApp_Application
from OCP.XCAFDoc import XCAFDoc_DocumentTool

from pipeline.errors import ExportFailed

__all__ = ["named_document_writer", "read_face_names"]


def _new_document() -> TDocStd_Document:
    doc = TDocStd_Document(TCollection_ExtendedString("MDTV-XCAF"))
    XCAFApp_Application.GetApplication_s().InitDocument(doc)
    return doc


def named_document_writer(shape: TopoDS_Shape, product_name: str,
                          face_names: Mapping[str, Sequence[Any]] | None,
                          ) -> tuple[STEPCAFControl_Writer, TDocStd_Document]:
    """An XCAF document holding ``shape`` (named ``product_name``, faces named per
    ``face_names``) and a STEPCAF writer with name and sub-shape-name modes on.

    The caller sets the Interface_Static options (after the writer exists) and
    transfers the document.
    """
    doc = _new_document()
    tool = XCAFDoc_DocumentTool.ShapeTool_s(doc.Main())
    label = tool.AddShape(shape, False)
    TDataStd_Name.Set_s(label, TCollection_ExtendedString(product_name))
    for name, faces in (face_names or {}).items():
        for face in faces:
            sub = tool.AddSubShape(label, face)
            if sub.IsNull():
                raise ExportFailed(f"The face named {name!r} is not a face of the shape.")
            TDataStd_Name.Set_s(sub, TCollection_ExtendedString(name))
    writer = STEPCAFControl_Writer()
    writer.SetNameMode(True)
    if not Interface_Static.SetIVal_s("write.stepcaf.subshapes.name", 1):
        raise ExportFailed("The STEP writer rejected write.stepcaf.subshapes.name.")
    return writer, doc


def read_face_names(data: bytes) -> dict[str, list[TopoDS_Shape]]:
    """{name: [faces]} of the named faces in STEP bytes ({} when there are none)."""
    doc = _new_document()
    reader = STEPCAFControl_Reader()
    reader.SetNameMode(True)
    Interface_Static.SetIVal_s("read.stepcaf.subshapes.name", 1)
    with tempfile.TemporaryDirectory(prefix="to2cad_step_") as tmp:
        path = os.path.join(tmp, "model.step")
        with open(path, "wb") as fh:
            fh.write(data)
        if reader.ReadFile(path) != IFSelect_RetDone or not reader.Transfer(doc):
            raise ExportFailed("The STEP file could not be read back with its names.")
    tool = XCAFDoc_DocumentTool.ShapeTool_s(doc.Main())
    roots = TDF_LabelSequence()
    tool.GetFreeShapes(roots)
    out: dict[str, list[TopoDS_Shape]] = {}
    for i in range(1, roots.Length() + 1):
        _collect(roots.Value(i), tool, out)
    return out


def _collect(label: TDF_Label, tool: Any, out: dict[str, list[TopoDS_Shape]]) -> None:
    it = TDF_ChildIterator(label, True)
    while it.More():
        child = it.Value()
        shape = tool.GetShape_s(child)
        name = TDataStd_Name()
        if (not shape.IsNull() and shape.ShapeType() == TopAbs_FACE
                and child.FindAttribute(TDataStd_Name.GetID_s(), name)):
            text = name.Get().ToExtString()
            if text:
                out.setdefault(text, []).append(TopoDS.Face(shape))
        it.Next()
