"""Vessel geometry for the simulator: the lumen wall mesh and its signed distance field.

Units. This module is THE one place where vessel geometry crosses from millimetres (anatomy,
environments, mesh files) into the SI metres of the C++ core: the constructors below take
millimetres and scale by :data:`MM` exactly once; everything reached through ``.core`` or
returned by :meth:`VesselMesh.distance_field` (an ``endoarch._core.VesselSdf``) is in metres.
The ``*_mm`` helpers convert back for callers that live in millimetres.

Sign convention (as in the core): the signed distance is positive inside the lumen; its
gradient points away from the wall into the lumen.

- :class:`VesselMesh`: validated watertight lumen mesh (``ValueError`` naming the defect if it
  is not closed, manifold, consistently oriented and finite); ``.core`` is the
  ``endoarch._core.VesselMesh``.
- ``VesselMesh.distance_field(spacing_mm, band_mm, band_outside_mm, lazy=True)``: the narrow-band
  SDF, made once per option set and kept (shared by every simulation on this vessel). Lazy by
  default: only its brick index is built up front (tens of ms) and the values of each block (an
  eighth of a brick) on the first query that reads it, so a new vessel costs a fraction of the
  eager build (seconds) and holds only the blocks the wire visited. The values are the same
  either way (up to float rounding where two faces tie for the nearest), and the same queries
  give the same bits whatever the order of the reads.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from endoarch import _core
from endoarch.vtp import read_vtp

#: Metres per millimetre: the only vessel unit conversion in the package.
MM = 1e-3

#: File types :meth:`VesselMesh.from_file` reads.
MESH_SUFFIXES = (".stl", ".obj", ".ply", ".vtk", ".vtu", ".vtp")


def _as_vertices_mm(vertices_mm) -> np.ndarray:
    v = np.asarray(vertices_mm)
    if v.dtype.kind not in "fiu":
        raise ValueError(f"vertices must be a numeric array, got dtype {v.dtype}")
    if v.ndim != 2 or v.shape[1] != 3:
        raise ValueError(f"vertices must have shape (V, 3), got {v.shape}")
    return np.ascontiguousarray(v, dtype=np.float64)


def _read_mesh_file(path: Path, suffix: str) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and triangles of a mesh file (the file's own units), by trimesh, meshio or
    :mod:`endoarch.vtp`."""
    if suffix in (".stl", ".obj", ".ply"):
        import trimesh
        tm = trimesh.load(str(path), force="mesh", process=True)
        return np.asarray(tm.vertices), np.asarray(tm.faces)
    if suffix == ".vtp":
        # VTK XML PolyData: meshio does not read it
        data = read_vtp(path)
        return np.asarray(data.points), data.triangles()
    import meshio
    m = meshio.read(str(path))
    tri = [c.data for c in m.cells if c.type == "triangle"]
    if not tri:
        raise ValueError(f"{path}: no triangle cells")
    return np.asarray(m.points)[:, :3], np.concatenate(tri)


class VesselMesh:
    """A validated lumen mesh; build with :meth:`from_mm`, :meth:`from_lumen_mesh` or
    :meth:`from_file` (all in millimetres), or wrap an existing ``_core.VesselMesh``."""

    def __init__(self, core: "_core.VesselMesh"):
        if not isinstance(core, _core.VesselMesh):
            raise TypeError(f"core must be an endoarch._core.VesselMesh, got {type(core).__name__}")
        self._core = core
        self._fields: dict[tuple, "_core.VesselSdf"] = {}

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_mm(cls, vertices_mm, faces) -> "VesselMesh":
        """Vertices ``(V, 3)`` in mm, faces ``(F, 3)`` integer vertex indices (0-based)."""
        v = _as_vertices_mm(vertices_mm)
        return cls(_core.VesselMesh(v * MM, faces))

    @classmethod
    def from_lumen_mesh(cls, lumen_mesh) -> "VesselMesh":
        """Anything with ``.vertices`` (mm) and ``.faces``, e.g.
        ``endoarch.anatomy.AorticArch.lumen_mesh()`` or a ``trimesh.Trimesh`` in mm."""
        try:
            vertices, faces = lumen_mesh.vertices, lumen_mesh.faces
        except AttributeError as e:
            raise TypeError("lumen_mesh must have .vertices (mm) and .faces") from e
        return cls.from_mm(vertices, faces)

    @classmethod
    def from_file(cls, path, scale: float = 1.0) -> "VesselMesh":
        """Read STL, OBJ, PLY (trimesh; duplicate vertices merged, as STL needs), VTK / VTU
        (meshio) or VTP. The file's coordinates times ``scale`` must be millimetres (e.g.
        ``scale=10`` for centimetres)."""
        path = Path(os.fspath(path))
        suffix = path.suffix.lower()
        if suffix not in MESH_SUFFIXES:
            raise ValueError(f"unsupported mesh file type {suffix!r}; use one of {', '.join(MESH_SUFFIXES)}")
        if not path.is_file():
            raise FileNotFoundError(path)
        if not (np.isfinite(scale) and scale > 0):
            raise ValueError(f"scale must be positive and finite, got {scale}")
        try:
            vertices, faces = _read_mesh_file(path, suffix)
        except (Exception, SystemExit) as e:  # noqa: BLE001 -- meshio even calls sys.exit on bad files
            if isinstance(e, ValueError) and str(path) in str(e):
                raise
            detail = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
            raise ValueError(f"{path}: not a readable {suffix} mesh ({type(e).__name__}: {detail[:200]})") from None
        return cls.from_mm(np.asarray(vertices, dtype=np.float64) * float(scale), faces)

    # ------------------------------------------------------------------ properties
    @property
    def core(self) -> "_core.VesselMesh":
        """The C++ mesh (SI metres): ``closest``, ``signed_distance``, ``contains``."""
        return self._core

    @property
    def num_vertices(self) -> int:
        return self._core.num_vertices

    @property
    def num_faces(self) -> int:
        return self._core.num_faces

    @property
    def vertices_mm(self) -> np.ndarray:
        return self._core.vertices / MM

    @property
    def faces(self) -> np.ndarray:
        """Outward-oriented faces (flipped if the input wound inwards)."""
        return self._core.faces

    @property
    def volume_mm3(self) -> float:
        return self._core.volume / MM**3

    @property
    def area_mm2(self) -> float:
        return self._core.area / MM**2

    @property
    def bounds_mm(self) -> tuple[np.ndarray, np.ndarray]:
        lo, hi = self._core.bounds
        return lo / MM, hi / MM

    # ------------------------------------------------------------------ queries in mm
    def signed_distance_mm(self, points_mm) -> tuple[np.ndarray, np.ndarray]:
        """Exact signed distance (mm, > 0 inside) and unit gradient of (N, 3) or (3,) points in mm."""
        value, grad = self._core.signed_distance(np.asarray(points_mm, dtype=np.float64) * MM)
        return np.asarray(value) / MM, grad

    def contains_mm(self, points_mm):
        """Whether (N, 3) or (3,) points in mm are strictly inside the lumen."""
        return self._core.contains(np.asarray(points_mm, dtype=np.float64) * MM)

    # ------------------------------------------------------------------ distance field
    def distance_field(self, spacing_mm: float = 0.25, band_mm: float = 2.0, band_outside_mm: float = 1.0,
                       threads: int = 0, lazy: bool = True) -> "_core.VesselSdf":
        """The narrow-band SDF (SI metres), made on first use and kept per option set.

        ``spacing_mm``: the grid step, at most ``min(band_mm, band_outside_mm)`` (a coarser grid
        cannot resolve the band); ``band_mm``: depth into the
        lumen the field covers; ``band_outside_mm``: distance outside the wall it covers (a wire
        point never gets far out); ``threads``: build threads of an eager build, 0 = all cores;
        ``lazy``: build each block of the field (an eighth of a brick) when a query first reads
        it (the values are those of the eager build; ``sdf.stats`` counts the bricks read and
        the blocks built). Query with ``sdf.sample(points_m)`` -> (values (N,) m, gradients
        (N, 3), in_band (N,)); ``sdf.sample_exact`` is the exact reference path.
        """
        for name, value in (("spacing_mm", spacing_mm), ("band_mm", band_mm), ("band_outside_mm", band_outside_mm)):
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be positive and finite, got {value}")
        if spacing_mm > min(band_mm, band_outside_mm):  # said here in mm; the core says it in m
            raise ValueError(f"spacing_mm must be <= min(band_mm, band_outside_mm) = "
                             f"{min(band_mm, band_outside_mm):g} mm, got {spacing_mm:g} mm")
        if not isinstance(lazy, (bool, np.bool_)):
            raise TypeError(f"lazy must be a bool, got {type(lazy).__name__}")
        key = (float(spacing_mm), float(band_mm), float(band_outside_mm), bool(lazy))
        sdf = self._fields.get(key)
        if sdf is None:
            sdf = _core.VesselSdf(self._core, spacing=key[0] * MM, band=key[1] * MM,
                                  band_outside=key[2] * MM, threads=int(threads), lazy=key[3])
            self._fields[key] = sdf
        return sdf

    def __repr__(self) -> str:
        return f"VesselMesh(vertices={self.num_vertices}, faces={self.num_faces}, volume={self.volume_mm3:.0f} mm^3)"


__all__ = ["MM", "MESH_SUFFIXES", "VesselMesh"]
