"""Import and export of arch geometry: lumen meshes (STL / OBJ / VTP) and centerlines with
radii (JSON / NPZ / VTP polylines). Everything is written in mm; ``scale`` converts files
in other units on import (e.g. ``scale=10`` for the Vascular Model Repository's cm).

The file I/O of the anatomy in one place: the mesh files are :mod:`.surface`'s, the
centerline files :mod:`.centerlines`'s, and :func:`load_arch` is :meth:`AorticArch.from_files`.
"""

from __future__ import annotations

from typing import Sequence

from .arch import AorticArch
from .centerlines import (CENTERLINE_FORMAT, CENTERLINE_SUFFIXES, CENTERLINE_VERSION, load_centerlines,
                          save_centerlines, tree_from_polylines)
from .surface import MESH_SUFFIXES, load_mesh, save_mesh

__all__ = ["CENTERLINE_FORMAT", "CENTERLINE_SUFFIXES", "CENTERLINE_VERSION", "MESH_SUFFIXES", "load_arch",
           "load_centerlines", "load_mesh", "save_centerlines", "save_mesh", "tree_from_polylines"]


def load_arch(mesh_path, centerlines_path, *, scale: float = 1.0,
              names: Sequence[str] | None = None, merge_tol: float = 0.5) -> AorticArch:
    """An :class:`AorticArch` from a lumen mesh and its centerlines: :meth:`AorticArch.from_files`."""
    return AorticArch.from_files(mesh_path, centerlines_path, scale=scale, names=names, merge_tol=merge_tol)
