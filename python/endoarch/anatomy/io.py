"""Import and export of arch geometry: lumen meshes (STL / OBJ / VTP) and centerlines with
radii (JSON / NPZ / VTP polylines). Everything is written in mm; ``scale`` converts files
in other units on import (e.g. ``scale=10`` for the Vascular Model Repository's cm)."""

from __future__ import annotations

import json
import numbers
import os
from contextlib import contextmanager
from pathlib import Path
from typing import Sequence

import numpy as np

from endoarch.vtp import PolyData, read_vtp, write_vtp

from .arch import AorticArch, Branch
from .meshing import LumenMesh, is_closed_and_oriented, signed_volume

CENTERLINE_FORMAT = "endoarch-centerlines"
CENTERLINE_VERSION = 1
MESH_SUFFIXES = (".stl", ".obj", ".vtp")
CENTERLINE_SUFFIXES = (".json", ".npz", ".vtp")
# A polyline that runs along the tree for at least this long overlaps it (VMTK-style)
# rather than merely starting at it next to a sibling.
_MIN_OVERLAP_MM = 5.0


def _suffix(path, allowed: Sequence[str], what: str) -> str:
    suffix = Path(path).suffix.lower()
    if suffix not in allowed:
        raise ValueError(f"{what} file must end in one of {', '.join(allowed)}, got {path}")
    return suffix


def _input_file(path, allowed: Sequence[str], what: str) -> tuple[Path, str]:
    suffix = _suffix(path, allowed, what)
    path = Path(os.fspath(path))
    if not path.is_file():
        raise FileNotFoundError(f"{what} file not found (or not a file): {path}")
    return path, suffix


def _check_scale(scale) -> float:
    if isinstance(scale, bool) or not isinstance(scale, numbers.Real) or not (np.isfinite(scale) and scale > 0):
        raise ValueError(f"scale must be a positive finite number, got {scale!r}")
    return float(scale)


@contextmanager
def _reading(path: Path, what: str):
    """Any failure of a third-party reader (or of the file's content) becomes a ValueError
    that names the file."""
    try:
        yield
    except MemoryError:
        raise
    except Exception as e:
        if isinstance(e, ValueError) and str(path) in str(e):
            raise
        raise ValueError(f"{path}: cannot read this {what} file ({type(e).__name__}: {e})") from e


def _check_points(path: Path, points: np.ndarray, what: str) -> None:
    bad = np.flatnonzero(~np.isfinite(points).all(axis=1))
    if len(bad):
        raise ValueError(f"{path}: {len(bad)} {what} with non-finite coordinates (NaN or inf), first: {bad[0]}")


# --------------------------------------------------------------------------- meshes

def save_mesh(mesh: LumenMesh, path) -> None:
    """STL / OBJ through trimesh, VTP through :mod:`endoarch.vtp`."""
    if _suffix(path, MESH_SUFFIXES, "mesh") == ".vtp":
        write_vtp(path, PolyData(mesh.vertices, polys=list(mesh.faces)))
    else:
        mesh.to_trimesh().export(str(path))


def load_mesh(path, scale: float = 1.0) -> LumenMesh:
    """Read a triangle surface; duplicate vertices are merged and the winding made outward
    where the surface is closed (an open one is returned as it is; :func:`load_arch` refuses
    it). ValueError naming the file if it cannot be read, has no triangles, non-finite
    coordinates or face indices out of range; FileNotFoundError if it is missing."""
    import trimesh
    scale = _check_scale(scale)
    path, suffix = _input_file(path, MESH_SUFFIXES, "mesh")
    with _reading(path, "mesh"):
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
    _check_points(path, vertices, "vertices")
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise ValueError(f"{path}: face vertex indices out of range [0, {len(vertices)})")
    tm = trimesh.Trimesh(vertices, faces, process=True)
    if tm.is_watertight:
        trimesh.repair.fix_normals(tm)
    return LumenMesh(np.asarray(tm.vertices), np.asarray(tm.faces))


# --------------------------------------------------------------------------- centerlines

def save_centerlines(arch: AorticArch, path) -> None:
    """Write the branch tree: JSON (human-readable), NPZ (compact) or VTP (one polyline per
    branch with point arrays ``Radius``, and ``BranchParent`` / ``BranchOrigin`` holding the
    tree; VTP keeps no names: pass them to :func:`load_centerlines`)."""
    suffix = _suffix(path, CENTERLINE_SUFFIXES, "centerline")
    branches = list(arch.branches.values())
    meta = {"format": CENTERLINE_FORMAT, "version": CENTERLINE_VERSION, "units": "mm",
            "geometry_id": arch.geometry_id, "params": arch.params,
            "tree": [{"name": b.name, "parent": b.parent, "origin": b.origin}
                     for b in branches]}
    if suffix == ".json":
        meta["branches"] = [{"name": b.name, "parent": b.parent, "origin": b.origin,
                             "centerline": b.centerline.tolist(), "radii": b.radii.tolist()}
                            for b in branches]
        del meta["tree"]
        Path(path).write_text(json.dumps(meta))
    elif suffix == ".npz":
        arrays = {f"centerline_{i}": b.centerline for i, b in enumerate(branches)}
        arrays.update({f"radii_{i}": b.radii for i, b in enumerate(branches)})
        np.savez_compressed(path, meta=np.array(json.dumps(meta)), **arrays)
    else:
        points = np.concatenate([b.centerline for b in branches])
        sizes = np.cumsum([0] + [len(b.centerline) for b in branches])
        write_vtp(path, PolyData(
            points, lines=[np.arange(sizes[i], sizes[i + 1]) for i in range(len(branches))],
            point_data={"Radius": np.concatenate([b.radii for b in branches]),
                        **_tree_arrays(branches, np.diff(sizes))}))


def _tree_arrays(branches: Sequence[Branch], counts: np.ndarray) -> dict[str, np.ndarray]:
    """Per-point copies of each branch's parent index (-1: root) and origin index."""
    index = {b.name: i for i, b in enumerate(branches)}
    parent = [-1 if b.parent is None else index[b.parent] for b in branches]
    origin = [-1 if b.origin is None else b.origin for b in branches]
    return {"BranchParent": np.repeat(parent, counts).astype(np.int64),
            "BranchOrigin": np.repeat(origin, counts).astype(np.int64)}


def _branches_from_records(records, scale: float) -> list[Branch]:
    branches = []
    for r in records:
        name, parent, origin = r["name"], r["parent"], r["origin"]
        if not isinstance(name, str) or not (parent is None or isinstance(parent, str)):
            raise ValueError(f"branch names and parents must be strings, got {name!r} / {parent!r}")
        if origin is not None and (isinstance(origin, bool) or not isinstance(origin, numbers.Integral)):
            raise ValueError(f"branch {name!r}: origin must be an integer index, got {origin!r}")
        b = Branch(name, np.asarray(r["centerline"], float) * scale,
                   np.asarray(r["radii"], float) * scale, parent, None if origin is None else int(origin))
        if not np.isfinite(b.centerline).all():
            raise ValueError(f"branch {name!r}: centerline has non-finite coordinates (NaN or inf)")
        branches.append(b)
    return branches


def _radius_array(point_data: dict, path) -> np.ndarray:
    for key in ("Radius", "radius", "MaximumInscribedSphereRadius", "radii"):
        if key in point_data:
            return np.asarray(point_data[key], float)
    for key, arr in point_data.items():
        if "radius" in key.lower():
            return np.asarray(arr, float)
    raise ValueError(f"{path}: no radius point array (looked for 'Radius', "
                     f"'MaximumInscribedSphereRadius', ...); found {sorted(point_data)}")


def _names(names: Sequence[str] | None, n: int) -> list[str]:
    """The given names, or "aorta", "branch_1", ... (VTP files carry no names)."""
    names = list(names) if names is not None else \
        ["aorta"] + [f"branch_{i}" for i in range(1, n)]
    if len(names) != n:
        raise ValueError(f"{len(names)} names given for {n} polylines")
    return names


def tree_from_polylines(lines: Sequence[tuple[np.ndarray, np.ndarray]],
                        names: Sequence[str] | None = None,
                        merge_tol: float = 0.5) -> list[Branch]:
    """Build a branch tree from polylines ``(points (n, 3), radii (n,))`` in mm.

    The first polyline is the root (its first point is the insertion point). Each further
    polyline is attached where it leaves the tree built so far. If its leading points lie
    within ``merge_tol`` mm of the tree for at least 5 mm (VMTK-style centerlines all
    overlap from the inlet), they are dropped up to the last of them; a polyline that only
    starts on the tree (already split centerlines) is attached at its first point; one
    that starts off the tree gets a segment from the nearest tree point prepended. Its
    first point is then exactly that tree point, whose branch becomes its parent.
    """
    from scipy.spatial import cKDTree
    if not lines:
        raise ValueError("no polylines to build a tree from")
    names = _names(names, len(lines))
    branches = [Branch(names[0], lines[0][0], lines[0][1])]
    for name, (pts, radii) in zip(names[1:], lines[1:]):
        # Candidate attachment points: every tree point but the branches' first points,
        # which only repeat their parents' points.
        owner = np.concatenate([np.full(len(b.centerline) - (b.parent is not None), i)
                                for i, b in enumerate(branches)])
        index = np.concatenate([np.arange(b.parent is not None, len(b.centerline))
                                for b in branches])
        tree = cKDTree(np.concatenate([b.centerline[b.parent is not None:] for b in branches]))
        dist, nearest = tree.query(pts)
        off = dist > merge_tol
        run = int(np.argmax(off)) if off.any() else len(pts)  # leading points on the tree
        if run == len(pts):
            raise ValueError(f"polyline {name!r} lies entirely on earlier ones")
        if run >= 2 and np.linalg.norm(np.diff(pts[:run], axis=0), axis=1).sum() >= \
                _MIN_OVERLAP_MM:
            # an overlapping (VMTK-style) centerline: it branches off at the run's end
            pts, radii = pts[run - 1:].copy(), radii[run - 1:]
            k = int(nearest[run - 1])
        elif run >= 1:  # starts on (or within merge_tol of) the tree
            pts, k = pts.copy(), int(nearest[0])
        else:  # starts off the tree (split centerlines with a gap): bridge the gap
            pts, radii = np.vstack([pts[:1], pts]), np.concatenate([radii[:1], radii])
            k = int(nearest[0])
        parent = branches[owner[k]]
        origin = int(index[k])
        pts[0] = parent.centerline[origin]  # start exactly on the parent's centerline
        branches.append(Branch(name, pts, radii, parent.name, origin))
    return branches


def load_centerlines(path, scale: float = 1.0, names: Sequence[str] | None = None,
                     merge_tol: float = 0.5) -> tuple[list[Branch], dict]:
    """Branches and metadata from JSON / NPZ (as written by :func:`save_centerlines`) or VTP
    polylines with a radius point array (tree built by :func:`tree_from_polylines`).
    ValueError naming the file if it cannot be read or holds no valid branch tree;
    FileNotFoundError if it is missing."""
    scale = _check_scale(scale)
    if isinstance(merge_tol, bool) or not isinstance(merge_tol, numbers.Real) or not merge_tol >= 0 \
            or not np.isfinite(merge_tol):
        raise ValueError(f"merge_tol must be a finite number >= 0 (mm), got {merge_tol!r}")
    path, suffix = _input_file(path, CENTERLINE_SUFFIXES, "centerline")
    with _reading(path, "centerline"):
        branches, meta = _read_centerlines(path, suffix, scale, names, merge_tol)
        AorticArch(branches)  # the tree is consistent (one root, known parents, origins in range)
    return branches, meta


def _read_centerlines(path: Path, suffix: str, scale: float, names, merge_tol: float):
    if suffix == ".json":
        meta = json.loads(Path(path).read_text())
        if not isinstance(meta, dict) or not isinstance(meta.get("branches"), list):
            raise ValueError(f"{path}: not an endoarch centerline file (no 'branches' list)")
        return _branches_from_records(meta.pop("branches"), scale), meta
    if suffix == ".npz":
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
            records = [dict(t, centerline=data[f"centerline_{i}"], radii=data[f"radii_{i}"])
                       for i, t in enumerate(meta.pop("tree"))]
        return _branches_from_records(records, scale), meta
    data = read_vtp(path)
    if not data.lines:
        raise ValueError(f"{path}: no polylines (Lines) in the file")
    radius = _radius_array(data.point_data, path)
    _check_points(path, data.points * scale, "points")
    lines = [(data.points[ids] * scale, radius[ids] * scale) for ids in data.lines]
    pd = data.point_data
    if "BranchParent" in pd and "BranchOrigin" in pd:  # written by save_centerlines
        names = _names(names, len(lines))
        records = []
        for name, ids, (pts, radii) in zip(names, data.lines, lines):
            parent, origin = int(pd["BranchParent"][ids[0]]), int(pd["BranchOrigin"][ids[0]])
            records.append({"name": name, "centerline": pts, "radii": radii,
                            "parent": None if parent < 0 else names[parent],
                            "origin": None if parent < 0 else origin})
        return _branches_from_records(records, 1.0), {}
    return tree_from_polylines(lines, names, merge_tol), {}


def load_arch(mesh_path, centerlines_path, *, scale: float = 1.0,
              names: Sequence[str] | None = None, merge_tol: float = 0.5) -> AorticArch:
    """An :class:`AorticArch` from a lumen mesh and its centerlines (see module docstring).

    ``mesh_path`` may be ``None`` to mesh the centerlines' spheres instead.
    """
    branches, meta = load_centerlines(centerlines_path, scale, names, merge_tol)
    mesh = load_mesh(mesh_path, scale) if mesh_path is not None else None
    if mesh is not None and not (is_closed_and_oriented(mesh.faces) and signed_volume(mesh.vertices, mesh.faces) > 0):
        # the simulator needs a closed, outward lumen (every edge in two faces, wound oppositely):
        # say so here, naming the file
        raise ValueError(f"{mesh_path}: the lumen mesh is not a closed, consistently oriented surface "
                         "(open, non-manifold or duplicated faces); cap its open ends, or pass "
                         "mesh_path=None to mesh the centerlines")
    params = dict(meta.get("params") or {})
    params.update({"source": "files", "mesh_path": None if mesh_path is None else
                   str(mesh_path), "centerlines_path": str(centerlines_path),
                   "file_scale": float(scale)})
    arch = AorticArch(branches, params=params, mesh=mesh)
    return arch
