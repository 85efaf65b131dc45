"""The lumen surface: :class:`LumenMesh` (a triangle mesh in mm), its closedness and volume
checks, and its files (STL / OBJ through trimesh, VTP through :mod:`endoarch.vtp`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from endoarch.vtp import PolyData, read_vtp, write_vtp

from ._files import check_points, check_scale, check_suffix, input_file, reading

if TYPE_CHECKING:
    import trimesh

MESH_SUFFIXES = (".stl", ".obj", ".vtp")


@dataclass
class LumenMesh:
    """Triangle mesh of the vessel lumen: ``vertices`` (V, 3) float64 mm, ``faces`` (F, 3)
    int64 with counter-clockwise winding seen from outside (outward normals)."""

    vertices: np.ndarray
    faces: np.ndarray

    def __post_init__(self):
        self.vertices = np.ascontiguousarray(self.vertices, dtype=np.float64)
        self.faces = np.ascontiguousarray(self.faces, dtype=np.int64)

    def to_trimesh(self) -> "trimesh.Trimesh":
        import trimesh
        return trimesh.Trimesh(self.vertices, self.faces, process=False)

    def save(self, path) -> None:
        """Write STL, OBJ or VTP (by extension)."""
        save_mesh(self, path)

    @property
    def n_faces(self) -> int:
        return len(self.faces)


def signed_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Enclosed volume in mm^3, positive when the faces wind outwards."""
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    return float(np.einsum("ij,ij->", a, np.cross(b, c)) / 6.0)


def is_closed_and_oriented(faces: np.ndarray) -> bool:
    """True when every directed edge occurs exactly once and so does its reverse: the
    surface is then watertight, edge-manifold and consistently wound."""
    f = np.asarray(faces, dtype=np.int64)
    if len(f) == 0:
        return False
    n = int(f.max()) + 1
    a = f.ravel()
    b = np.roll(f, -1, axis=1).ravel()
    fwd = np.sort(a * n + b)
    if np.any(fwd[1:] == fwd[:-1]):
        return False
    return bool(np.array_equal(fwd, np.sort(b * n + a)))


def save_mesh(mesh: LumenMesh, path) -> None:
    """STL / OBJ through trimesh, VTP through :mod:`endoarch.vtp`."""
    if check_suffix(path, MESH_SUFFIXES, "mesh") == ".vtp":
        write_vtp(path, PolyData(mesh.vertices, polys=list(mesh.faces)))
    else:
        mesh.to_trimesh().export(str(path))


def load_mesh(path, scale: float = 1.0) -> LumenMesh:
    """Read a triangle surface; duplicate vertices are merged and the winding made outward
    where the surface is closed (an open one is returned as it is;
    :meth:`~endoarch.anatomy.AorticArch.from_files` refuses it). ValueError naming the file if
    it cannot be read, has no triangles, non-finite coordinates or face indices out of range;
    FileNotFoundError if it is missing."""
    import trimesh
    scale = check_scale(scale)
    path, suffix = input_file(path, MESH_SUFFIXES, "mesh")
    with reading(path, "mesh"):
        if suffix == ".vtp":
            data = read_vtp(path)
            vertices, faces = data.points, data.triangles()
        else:
            # Unprocessed first: processing would drop non-finite vertices silently.
            raw = trimesh.load(str(path), force="mesh", process=False)
            vertices, faces = raw.vertices, raw.faces
        vertices = np.asarray(vertices, dtype=np.float64).reshape(-1, 3) * scale
        faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if len(faces) == 0:
        raise ValueError(f"{path}: no triangles in the mesh file")
    check_points(path, vertices, "vertices")
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise ValueError(f"{path}: face vertex indices out of range [0, {len(vertices)})")
    tm = trimesh.Trimesh(vertices, faces, process=True)
    if tm.is_watertight:
        trimesh.repair.fix_normals(tm)
    return LumenMesh(np.asarray(tm.vertices), np.asarray(tm.faces))
