"""The aortic arch: generation from the reference tables, geometry queries (all in mm)."""

from __future__ import annotations

import hashlib
import numbers
from dataclasses import dataclass
from functools import cached_property
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from . import arch_types as T
from .centerlines import load_centerlines, save_centerlines
from .meshing import mesh_arch
from .paths import CenterlineGraph
from .spline import HermiteCurve
from .surface import LumenMesh, is_closed_and_oriented, load_mesh, signed_volume
from .tree import Branch, check_tree


# --------------------------------------------------------------------------- validation

def _check_positive(name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name} must be a number > 0, got {value!r}")
    value = float(value)
    if not np.isfinite(value) or value <= 0:
        raise ValueError(f"{name} must be > 0, got {value:g}")
    return value


#: Accepted range of ``width_scale``, ``height_scale`` and ``diameter_scale`` (the paper varies
#: 0.7-1.3). Below 0.25 the thinnest drawn arteries (radius ~3.9 mm) come within two voxels of
#: the mesher's 0.7 mm grid; above 4 an arch is about a metre tall and its meshing grid needs
#: several GB (the grid grows as width^2 * height).
SCALE_RANGE = (0.25, 4.0)


def _check_scale(name: str, value) -> float:
    value = _check_positive(name, value)
    lo, hi = SCALE_RANGE
    if not lo <= value <= hi:
        raise ValueError(f"{name} must lie in [{lo:g}, {hi:g}], got {value:g}")
    return value


def _check_seed(seed) -> int:
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral):
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    if seed < 0:
        raise ValueError(f"seed must be >= 0, got {seed}")
    return int(seed)


def _check_arch_type(arch_type) -> str:
    if arch_type not in T.VALID_ARCH_TYPES:
        raise ValueError(f"arch_type must be one of {', '.join(T.VALID_ARCH_TYPES)}, "
                         f"got {arch_type!r}")
    return str(arch_type)


def _rotation_matrix(rotation) -> np.ndarray | None:
    """``None``, a (3, 3) rotation matrix, or 3 angles in radians (extrinsic x, y, z)."""
    if rotation is None:
        return None
    try:
        r = np.asarray(rotation, dtype=float)
    except (TypeError, ValueError):  # strings, ragged lists, objects
        raise ValueError(f"rotation must be None, 3 Euler angles (rad) or a 3x3 matrix of numbers, "
                         f"got {rotation!r}") from None
    if not np.all(np.isfinite(r)):
        raise ValueError(f"rotation must be finite, got {rotation!r}")
    if r.shape == (3,):
        from scipy.spatial.transform import Rotation
        return Rotation.from_euler("xyz", r).as_matrix()
    if r.shape == (3, 3):
        if not np.allclose(r @ r.T, np.eye(3), atol=1e-6) or np.linalg.det(r) <= 0:
            raise ValueError("rotation must be a proper rotation matrix (orthonormal, det +1)")
        return r
    raise ValueError(f"rotation must be None, 3 Euler angles (rad) or a 3x3 matrix, "
                     f"got shape {r.shape}")


# --------------------------------------------------------------------------- generation

def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v)
    return v / n if n > 0 else np.array([0.0, 0.0, 1.0])


@dataclass
class _ParentEnd:
    """What a child may copy from the end of its parent's spline."""

    tangent: np.ndarray  # unit
    diameter: float
    d_diameter: float


def _draw_point(rng: np.random.Generator, spec: T.PointSpec, start: np.ndarray,
                prev_diameter: float | None, parent_end: _ParentEnd | None):
    """One control point: ``(value (4,), derivative (4,))``.

    Every point consumes exactly 9 standard normals (3 position, 3 direction, magnitude,
    diameter, d-diameter), whether or not a sigma is 0, so the draw order is fixed.
    """
    z = rng.standard_normal(9)
    pos = np.asarray(spec.pos_mean, float) + np.asarray(spec.pos_sd, float) * z[0:3]
    pos = np.where(spec.pos_abs, spec.pos_mean, start + pos)

    dir_mean = parent_end.tangent if spec.dir_mean is None else np.asarray(spec.dir_mean,
                                                                          float)
    direction = _unit(dir_mean + np.asarray(spec.dir_sd, float) * z[3:6])
    magnitude = spec.magnitude[0] + spec.magnitude[1] * z[6]

    ref = {"abs": 0.0, "prev": prev_diameter,
           "parent_end": parent_end.diameter if parent_end else None}[spec.diameter_ref]
    diameter = ref + spec.diameter[0] + spec.diameter[1] * z[7]
    if spec.d_diameter == "parent_end":
        d_diameter = parent_end.d_diameter
    else:
        d_diameter = spec.d_diameter[0] + spec.d_diameter[1] * z[8]
    return (np.append(pos, diameter), np.append(direction * magnitude, d_diameter))


def _draw_curve(rng, specs: Sequence[T.PointSpec], start: np.ndarray,
                parent_end: _ParentEnd | None) -> HermiteCurve:
    values, derivs, prev = [], [], None
    for spec in specs:
        v, d = _draw_point(rng, spec, start, prev, parent_end)
        values.append(v)
        derivs.append(d)
        prev = v[3]
    return HermiteCurve(np.array(values), np.array(derivs))


def _end_of(curve: HermiteCurve) -> _ParentEnd:
    u = curve.end_parameter
    d = curve.derivative_at(u)
    return _ParentEnd(_unit(d[:3]), float(curve(u)[3]), float(d[3]))


def _index_at_arc(points: np.ndarray, s: float) -> int:
    """Index of the centerline point whose arc length from the start is closest to s."""
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
    return int(np.argmin(np.abs(arc - np.clip(s, 0.0, arc[-1]))))


def _generate_branches(resolved_type: str, rng: np.random.Generator) -> list[Branch]:
    """Draw one arch of a concrete type in the unscaled frame (diameters as drawn)."""
    curves: dict[str, HermiteCurve] = {}
    branches: dict[str, Branch] = {}

    def add(name, curve, spacing, parent=None, origin=None):
        pts, diam = curve.resample(spacing)
        if parent is not None:  # start exactly on the parent's centerline point
            pts[0] = branches[parent].centerline[origin]
        curves[name] = curve
        branches[name] = Branch(name, pts, diam / 2.0, parent, origin)

    add("aorta", _draw_curve(rng, T.AORTA, np.zeros(3), None), T.AORTA_SPACING_MM)
    from_root = 0.0  # accumulated distance from the aorta's end (the root)
    for spec in T.ARCH_TYPES[resolved_type]:
        parent = branches[spec.parent]
        kind, normal = spec.origin
        if kind == "root":
            from_root += normal[0] + normal[1] * rng.standard_normal()
            origin = _index_at_arc(parent.centerline, parent.length - from_root)
        elif kind == "fraction":
            length = parent.length
            s = abs(normal[0] * length + normal[1] * length * rng.standard_normal())
            origin = _index_at_arc(parent.centerline, min(s, length))
        else:  # "end"
            origin = len(parent.centerline) - 1
        specs = T.ARTERY_VARIANTS[spec.variant]
        curve = _draw_curve(rng, specs, parent.centerline[origin], _end_of(curves[spec.parent]))
        add(spec.name, curve, T.BRANCH_SPACING_MM, spec.parent, origin)
    return list(branches.values())


# --------------------------------------------------------------------------- the arch

class AorticArch:
    """A tree of arteries (centerlines and radii in mm) rooted at the aorta.

    Build one with :meth:`generate` (the parametric generator) or :meth:`from_files`
    (patient / phantom geometry). The insertion point is the root's first centerline point;
    frame: +z cranial, +x patient's left, the arch bulges towards -y.
    """

    def __init__(self, branches: Iterable[Branch], *, params: Mapping[str, Any] | None = None,
                 geometry_id: str | None = None, mesh: "LumenMesh | None" = None):
        self.branches, self.root = check_tree(branches)
        self.params: dict[str, Any] = dict(params or {})
        self.geometry_id = geometry_id or f"custom-{self.content_hash()[:16]}"
        self._mesh = mesh
        self._graph: CenterlineGraph | None = None

    # ----------------------------------------------------------------- construction
    @classmethod
    def generate(cls, arch_type: str, seed: int, width_scale: float = 1.0,
                 height_scale: float = 1.0, diameter_scale: float = 1.0,
                 rotation=None) -> "AorticArch":
        """Draw an arch from the generator's tables (arch_types.py; sources in docs/paper.md).

        ``arch_type``: I, II, IV, Va, Vb, VI, VII, or V (the seed's generator picks Va or Vb
        with probability 1/2 as its very first draw, so "V" with seed s is not "Va" with
        seed s). ``seed`` >= 0 seeds one ``numpy.random.default_rng`` that draws the aorta,
        then each artery of the type in table order (its origin, then its control points).
        ``rotation`` (None, 3 extrinsic x-y-z angles in radians, or a 3x3 matrix) turns the
        arch about the insertion point; then ``width_scale`` multiplies x and y and
        ``height_scale`` multiplies z. Radii are multiplied by ``diameter_scale`` only. Each
        scale must lie in :data:`SCALE_RANGE` ([0.25, 4]).
        """
        arch_type = _check_arch_type(arch_type)
        seed = _check_seed(seed)
        w = _check_scale("width_scale", width_scale)
        h = _check_scale("height_scale", height_scale)
        d = _check_scale("diameter_scale", diameter_scale)
        rot = _rotation_matrix(rotation)

        rng = np.random.default_rng(seed)
        resolved = arch_type
        if arch_type in T.COMPOUND_TYPES:
            options = T.COMPOUND_TYPES[arch_type]
            resolved = options[int(rng.integers(len(options)))]
        branches = _generate_branches(resolved, rng)

        scale = np.array([w, w, h])
        for b in branches:
            pts = b.centerline if rot is None else b.centerline @ rot.T
            b.centerline = np.ascontiguousarray(pts * scale)
            b.radii = b.radii * d

        params = {"arch_type": arch_type, "seed": seed, "width_scale": w,
                  "height_scale": h, "diameter_scale": d,
                  "rotation": None if rot is None else rot.tolist()}
        gid = f"{arch_type}-s{seed}-w{w:.4g}-h{h:.4g}-d{d:.4g}"
        if rot is not None:
            gid += "-r" + hashlib.sha1(np.round(rot, 12).tobytes()).hexdigest()[:8]
        arch = cls(branches, params=params, geometry_id=gid)
        arch.params["resolved_type"] = resolved
        return arch

    @classmethod
    def from_files(cls, mesh_path, centerlines_path, *, scale: float = 1.0,
                   names: Sequence[str] | None = None, merge_tol: float = 0.5) -> "AorticArch":
        """A patient or phantom geometry from a lumen mesh and its centerlines (formats and
        ``scale``: :mod:`endoarch.anatomy.io`; ``names`` and ``merge_tol``:
        :func:`~endoarch.anatomy.io.load_centerlines`).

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
        return cls(branches, params=params, mesh=mesh)

    # ----------------------------------------------------------------- simple queries
    @property
    def arch_type(self) -> str | None:
        """The requested type (``"V"`` stays ``"V"``); see :attr:`resolved_type`."""
        return self.params.get("arch_type")

    @property
    def resolved_type(self) -> str | None:
        """The concrete table used (``"Va"`` or ``"Vb"`` for ``"V"``)."""
        return self.params.get("resolved_type", self.arch_type)

    @property
    def seed(self) -> int | None:
        return self.params.get("seed")

    @property
    def names(self) -> list[str]:
        return list(self.branches)

    def __getitem__(self, name: str) -> Branch:
        return self.branches[name]

    def __contains__(self, name: str) -> bool:
        return name in self.branches

    def __repr__(self) -> str:
        return f"AorticArch({self.geometry_id!r}, branches={self.names})"

    @property
    def insertion_point(self) -> np.ndarray:
        """First centerline point of the aorta (mm)."""
        return self.branches[self.root].centerline[0].copy()

    @property
    def insertion_direction(self) -> np.ndarray:
        """Unit vector from aorta point 0 towards point 1."""
        c = self.branches[self.root].centerline
        return _unit(c[1] - c[0])

    def bounding_box(self) -> tuple[np.ndarray, np.ndarray]:
        """(min, max) corners in mm of all centerline points grown by their radii."""
        pts = np.concatenate([b.centerline for b in self.branches.values()])
        r = np.concatenate([b.radii for b in self.branches.values()])[:, None]
        return (pts - r).min(axis=0), (pts + r).max(axis=0)

    def content_hash(self) -> str:
        """SHA-1 of the tree, centerlines and radii (the disk cache key of the mesh)."""
        h = hashlib.sha1()
        for b in self.branches.values():
            h.update(f"{b.name}|{b.parent}|{b.origin}|".encode())
            h.update(np.round(b.centerline, 9).tobytes())
            h.update(np.round(b.radii, 9).tobytes())
        return h.hexdigest()

    # ----------------------------------------------------------------- lumen
    def inside_lumen(self, points: np.ndarray, branch: str | None = None) -> np.ndarray:
        """Whether each point lies in the union of centerline spheres (of one branch)."""
        points = np.atleast_2d(np.asarray(points, dtype=float))
        from scipy.spatial import cKDTree
        names = [branch] if branch else self.names
        inside = np.zeros(len(points), dtype=bool)
        for name in names:
            b = self.branches[name]
            tree = cKDTree(b.centerline)
            for i, nbrs in enumerate(tree.query_ball_point(points, b.radii.max())):
                if not inside[i] and nbrs:
                    d = np.linalg.norm(b.centerline[nbrs] - points[i], axis=1)
                    inside[i] = bool(np.any(d < b.radii[nbrs]))
        return inside

    def lumen_mesh(self, triangle_budget: int | None = None, cache_dir=None,
                   **options) -> "LumenMesh":
        """Watertight, outward-oriented lumen surface (mm); see :func:`.meshing.mesh_arch`.

        Loaded geometries return their file's mesh. Generated ones are meshed once and cached
        in memory and on disk (``cache_dir``, default ``$ENDOARCH_CACHE_DIR`` or
        ``~/.cache/endoarch/meshes``).
        """
        if self._mesh is not None and triangle_budget is None and not options:
            return self._mesh
        mesh = mesh_arch(self, triangle_budget=triangle_budget, cache_dir=cache_dir, **options)
        if triangle_budget is None and not options:
            self._mesh = mesh
        return mesh

    # ----------------------------------------------------------------- paths and targets
    @property
    def graph(self) -> "CenterlineGraph":
        if self._graph is None:
            self._graph = CenterlineGraph(self.branches)
        return self._graph

    def path_length(self, point, target) -> float:
        """Shortest distance in mm along the centerlines between the projections of
        ``point`` and ``target`` onto the centerline polylines (through branch points)."""
        return self.graph.path_length(point, target)

    @cached_property
    def target_candidates(self) -> dict[str, np.ndarray]:
        """Per supra-aortic branch, its centerline points outside the aorta's lumen."""
        out = {}
        for name in T.SUPRA_AORTIC:
            if name in self.branches:
                pts = self.branches[name].centerline
                keep = ~self.inside_lumen(pts, self.root)
                if keep.any():
                    out[name] = pts[keep]
        return out

    def sample_target(self, rng: np.random.Generator) -> tuple[str, np.ndarray]:
        """A (branch name, point mm) drawn uniformly over :attr:`target_candidates`."""
        cands = self.target_candidates
        if not cands:
            raise ValueError(f"{self.geometry_id}: no supra-aortic target points")
        sizes = np.array([len(p) for p in cands.values()])
        k = int(rng.integers(sizes.sum()))
        i = int(np.searchsorted(np.cumsum(sizes), k, side="right"))
        name = list(cands)[i]
        return name, cands[name][k - (sizes[:i].sum())].copy()

    # ----------------------------------------------------------------- export
    def save_mesh(self, path, **mesh_options) -> None:
        """Write the lumen mesh (STL, OBJ or VTP by extension)."""
        self.lumen_mesh(**mesh_options).save(path)

    def save_centerlines(self, path) -> None:
        """Write the branch tree, centerlines and radii (JSON, NPZ or VTP by extension)."""
        save_centerlines(self, path)
