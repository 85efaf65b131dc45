"""Centerline files of an arch's branch tree (mm): JSON (human-readable), NPZ (compact) or VTP
polylines with a radius point array; :func:`tree_from_polylines` builds the tree from polylines
such as VMTK's."""

from __future__ import annotations

import json
import numbers
from pathlib import Path
from typing import Sequence

import numpy as np

from endoarch.vtp import PolyData, read_vtp, write_vtp

from ._files import check_points, check_scale, check_suffix, input_file, reading
from .tree import Branch, check_tree

CENTERLINE_FORMAT = "endoarch-centerlines"
CENTERLINE_VERSION = 1
CENTERLINE_SUFFIXES = (".json", ".npz", ".vtp")
# A polyline that runs along the tree for at least this long overlaps it (VMTK-style)
# rather than merely starting at it next to a sibling.
_MIN_OVERLAP_MM = 5.0


def save_centerlines(arch, path) -> None:
    """Write the branch tree of ``arch`` (an :class:`~endoarch.anatomy.AorticArch`: its branches,
    geometry_id and params): JSON (human-readable), NPZ (compact) or VTP (one polyline per
    branch with point arrays ``Radius``, and ``BranchParent`` / ``BranchOrigin`` holding the
    tree; VTP keeps no names: pass them to :func:`load_centerlines`)."""
    suffix = check_suffix(path, CENTERLINE_SUFFIXES, "centerline")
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
    scale = check_scale(scale)
    if isinstance(merge_tol, bool) or not isinstance(merge_tol, numbers.Real) or not merge_tol >= 0 \
            or not np.isfinite(merge_tol):
        raise ValueError(f"merge_tol must be a finite number >= 0 (mm), got {merge_tol!r}")
    path, suffix = input_file(path, CENTERLINE_SUFFIXES, "centerline")
    with reading(path, "centerline"):
        branches, meta = _read_centerlines(path, suffix, scale, names, merge_tol)
        check_tree(branches)  # one root, known parents, origins in range, no cycle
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
    check_points(path, data.points * scale, "points")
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
