"""VTK XML PolyData (.vtp): points, polylines, polygons and point arrays.

meshio reads and writes the VTK XML *UnstructuredGrid* format (.vtu) but not PolyData, the
format of centerlines and surfaces from VMTK or the Vascular Model Repository. PolyData
shares its DataArray encodings (ascii, base64 binary, appended, raw, zlib/lzma) with .vtu,
so this module walks the PolyData element tree and hands every DataArray to meshio's .vtu
decoder; only the element layout is handled here. Writing uses plain ascii arrays.

A file format, below the layers: the anatomy (centerline and mesh files) and the simulator
(``VesselMesh.from_file``) both read it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np


@dataclass
class PolyData:
    points: np.ndarray                       # (N, 3)
    lines: list[np.ndarray] = field(default_factory=list)     # point index arrays
    polys: list[np.ndarray] = field(default_factory=list)     # point index arrays
    point_data: dict[str, np.ndarray] = field(default_factory=dict)

    def triangles(self) -> np.ndarray:
        """The polygons as (F, 3) int64 triangles, each polygon fan-triangulated from its first
        point (VTP surfaces are almost always triangles already); lines and polygons of fewer
        than 3 points are left out."""
        polys = [p for p in self.polys if len(p) >= 3]
        tris = [[p[0], p[k], p[k + 1]] for p in polys for k in range(1, len(p) - 1)]
        return np.array(tris, dtype=np.int64).reshape(-1, 3)


def _decoder(root: ET.Element):
    """A meshio VtuReader carrying only the file-global settings its decoders need."""
    from meshio.vtu._vtu import VtuReader

    reader = VtuReader.__new__(VtuReader)  # skip __init__, which insists on a .vtu grid
    reader.compression = root.attrib.get("compressor")
    reader.header_type = root.attrib.get("header_type", "UInt32")
    reader.byte_order = root.attrib.get("byte_order")
    appended = root.find("AppendedData")
    reader.appended_data = None
    if appended is not None and appended.text:
        text = appended.text.strip()
        reader.appended_data = text[1:] if text.startswith("_") else text
    return reader


def _parse(path: Path) -> ET.Element:
    try:
        return ET.parse(str(path)).getroot()
    except ET.ParseError:  # raw (unencoded) appended binary data
        from meshio.vtu._vtu import _parse_raw_binary
        return _parse_raw_binary(str(path))


def _cells(reader, piece: ET.Element, tag: str, offset: int) -> list[np.ndarray]:
    element = piece.find(tag)
    if element is None or int(piece.attrib.get(f"NumberOf{tag}", 0)) == 0:
        return []
    arrays = {da.attrib.get("Name"): reader.read_data(da) for da in element.iter("DataArray")}
    conn = np.asarray(arrays["connectivity"], dtype=np.int64).ravel()
    ends = np.asarray(arrays["offsets"], dtype=np.int64).ravel()
    starts = np.concatenate([[0], ends[:-1]])
    return [conn[s:e] + offset for s, e in zip(starts, ends)]


def read_vtp(path) -> PolyData:
    """Read all pieces of a .vtp file (points, Lines, Polys, PointData)."""
    path = Path(path)
    root = _parse(path)
    if root.tag != "VTKFile" or root.attrib.get("type") != "PolyData":
        raise ValueError(f"{path}: not a VTK XML PolyData file")
    reader = _decoder(root)
    points, lines, polys, pdata = [], [], [], {}
    offset = 0
    for piece in root.iter("Piece"):
        n = int(piece.attrib["NumberOfPoints"])
        pts = reader.read_data(piece.find("Points/DataArray")).reshape(n, 3)
        points.append(np.asarray(pts, dtype=float))
        lines += _cells(reader, piece, "Lines", offset)
        polys += _cells(reader, piece, "Polys", offset)
        pd = piece.find("PointData")
        for da in ([] if pd is None else pd.iter("DataArray")):
            arr = np.asarray(reader.read_data(da)).reshape(n, -1)
            pdata.setdefault(da.attrib["Name"], []).append(
                arr[:, 0] if arr.shape[1] == 1 else arr)
        offset += n
    if not points:
        raise ValueError(f"{path}: no Piece with points")
    return PolyData(np.concatenate(points), lines, polys,
                    {k: np.concatenate(v) for k, v in pdata.items()})


def _array(parent: ET.Element, name: str | None, data: np.ndarray, components: int = 1):
    data = np.asarray(data)
    kind = "Float64" if data.dtype.kind == "f" else "Int64"
    attrs = {"type": kind, "format": "ascii"}
    if name:
        attrs["Name"] = name
    if components > 1:
        attrs["NumberOfComponents"] = str(components)
    el = ET.SubElement(parent, "DataArray", attrs)
    fmt = "%.17g" if kind == "Float64" else "%d"
    el.text = " ".join(fmt % x for x in data.ravel())


def _write_cells(piece: ET.Element, tag: str, cells: list[np.ndarray]):
    if not cells:  # an empty ascii array would not read back
        return
    el = ET.SubElement(piece, tag)
    _array(el, "connectivity", np.concatenate(cells).astype(np.int64))
    _array(el, "offsets", np.cumsum([len(c) for c in cells]).astype(np.int64))


def write_vtp(path, data: PolyData) -> None:
    """Write one ascii PolyData piece."""
    root = ET.Element("VTKFile", {"type": "PolyData", "version": "1.0",
                                  "byte_order": "LittleEndian", "header_type": "UInt64"})
    piece = ET.SubElement(ET.SubElement(root, "PolyData"), "Piece", {
        "NumberOfPoints": str(len(data.points)), "NumberOfVerts": "0",
        "NumberOfLines": str(len(data.lines)), "NumberOfStrips": "0",
        "NumberOfPolys": str(len(data.polys))})
    if data.point_data:
        pd = ET.SubElement(piece, "PointData")
        for name, arr in data.point_data.items():
            arr = np.asarray(arr)
            _array(pd, name, arr, 1 if arr.ndim == 1 else arr.shape[1])
    _array(ET.SubElement(piece, "Points"), None, np.asarray(data.points, float), 3)
    _write_cells(piece, "Lines", data.lines)
    _write_cells(piece, "Polys", data.polys)
    ET.ElementTree(root).write(str(path), xml_declaration=True, encoding="utf-8")
