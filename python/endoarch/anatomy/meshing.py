"""Lumen surface of an arch: a watertight, outward-oriented triangle mesh (mm), disk-cached.

Method. The reference voxelises the union of spheres along the centerlines, blurs the
binary volume and takes an iso-surface, which shrinks and shifts the wall by an amount
that depends on the radius. Here the voxels hold a distance-like field instead,

    f_b(x) = max_i (r_i - |x - c_i|)        (mm, positive inside)

over the centerline points c_i (radius r_i) of each branch b, combined across branches with
a polynomial smooth maximum of width ``blend_mm``. Its zero set is the union of spheres, so
the wall sits at the nominal radius (away from junctions the error is the marching-cubes
interpolation, a few hundredths of a mm), the branches merge into one lumen without inner
walls, and the junction creases are rounded into fillets that push the wall out by at most
blend / 4 (0.25 mm by default), which smooths contact normals there. The field needs no blur
(an optional Gaussian is kept as ``smoothing_sigma``) and marching cubes (scikit-image)
visits only the cubes near the wall. Quadric decimation (fast_simplification, optional)
brings the mesh to a triangle budget; a decimated mesh that is not closed, edge-manifold
and consistently wound is rejected for a lighter reduction, and finally for none.
Decimation is the costliest stage at the default 0.7 mm voxels; ``bench/geometry_timing.py``
times each stage (current figures in docs/benchmarks.md).
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from pathlib import Path

import numpy as np

from .surface import LumenMesh, is_closed_and_oriented, signed_volume

#: Bump when the meshing changes so that stale cache entries are not reused.
MESH_VERSION = 1
DEFAULT_TRIANGLE_BUDGET = 60_000
DEFAULT_VOXEL_SIZE = (0.7, 0.7, 0.7)
DEFAULT_SMOOTHING_SIGMA = 0.0  # in voxels; the distance field needs no blur
DEFAULT_BLEND_MM = 1.0  # fillet: the wall moves out by at most blend/4 near junctions
_PAD_VOXELS = 5
_BAND_MM = 3.0  # the field is only needed near the wall; clipping at +-band saves work


def default_cache_dir() -> Path:
    env = os.environ.get("ENDOARCH_CACHE_DIR")
    return Path(env) / "meshes" if env else Path.home() / ".cache" / "endoarch" / "meshes"


def _smooth_max(a: np.ndarray, b: np.ndarray, k: float) -> np.ndarray:
    """Polynomial smooth maximum: max(a, b) except within |a - b| < k, where it adds at most
    k / 4; used between branches it rounds the junction creases into fillets."""
    if k <= 0:
        return np.maximum(a, b)
    h = np.maximum(k - np.abs(a - b), 0.0) / k
    return np.maximum(a, b) + (0.25 * k) * h * h


def _sphere_boxes(b, voxel: np.ndarray, origin: np.ndarray, shape) -> tuple[np.ndarray, np.ndarray]:
    """Per centerline sphere of branch ``b``, the node box [lo, hi) its reach r + band covers."""
    reach = b.radii[:, None] + _BAND_MM
    box_lo = np.maximum(np.floor((b.centerline - reach - origin) / voxel).astype(int), 0)
    box_hi = np.minimum(np.ceil((b.centerline + reach - origin) / voxel).astype(int) + 1, shape)
    return box_lo, box_hi


def _distance_field(branches, voxel: np.ndarray, origin: np.ndarray,
                    shape: tuple[int, int, int], blend: float) -> np.ndarray:
    """Per branch max_i (r_i - |x - c_i|), smooth-maxed across branches, clipped to
    [-band, band] (float32, mm, positive inside); the C++ kernel ``_core.sphere_union_field``,
    in the float32 operations of :func:`_distance_field_reference`."""
    from endoarch import _core

    chains = []
    for b in branches:
        lo, hi = _sphere_boxes(b, voxel, origin, shape)
        chains.append((np.asarray(b.centerline, dtype=np.float64), np.asarray(b.radii, dtype=np.float64),
                       lo.astype(np.int64), hi.astype(np.int64)))
    return _core.sphere_union_field([float(x) for x in origin], [float(x) for x in voxel],
                                    [int(n) for n in shape], chains, float(blend), _BAND_MM)


def _distance_field_reference(branches, voxel: np.ndarray, origin: np.ndarray,
                    shape: tuple[int, int, int], blend: float) -> np.ndarray:
    """Per branch max_i (r_i - |x - c_i|), smooth-maxed across branches, clipped to
    [-band, band] (float32, mm, positive inside). The numpy reference of :func:`_distance_field`
    (the tests check that the two agree bit for bit)."""
    field = np.full(shape, -_BAND_MM, dtype=np.float32)
    axes = [origin[k] + voxel[k] * np.arange(shape[k]) for k in range(3)]
    for n, b in enumerate(branches):
        box_lo, box_hi = _sphere_boxes(b, voxel, origin, shape)
        b_lo, b_hi = box_lo.min(axis=0), box_hi.max(axis=0)
        box = tuple(slice(l, h) for l, h in zip(b_lo, b_hi))
        local = np.full(tuple(b_hi - b_lo), -_BAND_MM, dtype=np.float32)
        for c, r, lo, hi in zip(b.centerline, b.radii, box_lo, box_hi):
            dx, dy, dz = ((axes[k][lo[k]:hi[k]] - c[k]).astype(np.float32) ** 2
                          for k in range(3))
            sphere = np.float32(r) - np.sqrt(dx[:, None, None] + dy[None, :, None]
                                             + dz[None, None, :])
            sub = local[tuple(slice(l, h) for l, h in zip(lo - b_lo, hi - b_lo))]
            np.maximum(sub, sphere, out=sub)
        field[box] = np.maximum(field[box], local) if n == 0 else \
            _smooth_max(field[box], local, blend)
    np.clip(field, -_BAND_MM, _BAND_MM, out=field)
    return field


def _is_good(vertices: np.ndarray, faces: np.ndarray) -> bool:
    return is_closed_and_oriented(faces) and signed_volume(vertices, faces) > 0


def _decimate(vertices: np.ndarray, faces: np.ndarray, budget: int):
    """Quadric decimation to about ``budget`` faces, keeping the mesh closed and oriented;
    tries gentler reductions, then gives up and returns the input."""
    if len(faces) <= budget:
        return vertices, faces
    try:
        import fast_simplification
    except ImportError:  # optional: without it the mesh is just not decimated
        return vertices, faces
    for target in (budget, int(budget * 1.5), int(budget * 2.5)):
        if target >= len(faces):
            break
        v, f = fast_simplification.simplify(vertices, faces, target_count=target)
        v, f = _drop_unused_vertices(v, f)
        if _is_good(v, f):
            return v, f
    return vertices, faces


def _drop_unused_vertices(vertices: np.ndarray, faces: np.ndarray):
    used = np.unique(faces)
    if len(used) == len(vertices):
        return vertices, faces
    remap = np.full(len(vertices), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    return vertices[used], remap[faces]


def build_lumen_mesh(branches, *, voxel_size=DEFAULT_VOXEL_SIZE,
                     blend_mm: float = DEFAULT_BLEND_MM,
                     smoothing_sigma: float = DEFAULT_SMOOTHING_SIGMA,
                     triangle_budget: int | None = DEFAULT_TRIANGLE_BUDGET,
                     timings: dict | None = None) -> LumenMesh:
    """Mesh the union of the branches' centerline spheres (see the module docstring).

    ``branches``: iterable of :class:`~endoarch.anatomy.Branch`. ``voxel_size`` in mm (3
    values or one); ``blend_mm``: fillet size at the junctions (0: sharp creases);
    ``smoothing_sigma``: optional Gaussian blur of the field in voxels (0: none);
    ``triangle_budget``: target face count after decimation (``None``: no decimation);
    ``timings``: a dict that receives the seconds of each stage (``field_s``,
    ``marching_cubes_s``, ``decimation_s``; for benchmarks).
    """
    from skimage.measure import marching_cubes

    clock = time.perf_counter
    t0 = clock()
    branches = list(branches)
    centers = np.concatenate([b.centerline for b in branches])
    radii = np.concatenate([b.radii for b in branches])
    voxel = np.broadcast_to(np.asarray(voxel_size, dtype=float), (3,)).copy()
    if np.any(voxel <= 0):
        raise ValueError(f"voxel_size must be > 0, got {voxel_size}")
    lo = (centers - radii[:, None]).min(axis=0) - _PAD_VOXELS * voxel
    hi = (centers + radii[:, None]).max(axis=0) + _PAD_VOXELS * voxel
    shape = tuple(int(n) for n in np.ceil((hi - lo) / voxel).astype(int) + 1)

    field = _distance_field(branches, voxel, lo, shape, float(blend_mm))
    if smoothing_sigma > 0:
        from scipy.ndimage import gaussian_filter
        field = gaussian_filter(field, smoothing_sigma, mode="nearest", truncate=3.0)
    t1 = clock()
    # The field changes by at most one mm per mm, so every cube that the wall crosses has
    # its first corner within a voxel diagonal of the wall: skip all others.
    mask = np.abs(field) < 1.01 * np.linalg.norm(voxel)
    verts, faces, _, _ = marching_cubes(field, level=0.0, spacing=tuple(voxel),
                                        allow_degenerate=False, mask=mask)
    v, f = verts.astype(np.float64) + lo, faces.astype(np.int64)
    # With the field positive inside, scikit-image winds the faces inwards: check the sign
    # of the enclosed volume rather than rely on that.
    if signed_volume(v, f) < 0:
        f = f[:, ::-1].copy()
    t2 = clock()
    if triangle_budget is not None:
        v, f = _decimate(v, f, int(triangle_budget))
    if timings is not None:
        timings.update(field_s=t1 - t0, marching_cubes_s=t2 - t1, decimation_s=clock() - t2)
    return LumenMesh(v, f)


def _cache_key(arch, options: dict) -> str:
    blob = json.dumps({"v": MESH_VERSION, "geometry": arch.content_hash(), **options},
                      sort_keys=True, default=list)
    return hashlib.sha1(blob.encode()).hexdigest()


def mesh_arch(arch, *, triangle_budget: int | None = None, cache_dir=None,
              voxel_size=DEFAULT_VOXEL_SIZE, blend_mm: float = DEFAULT_BLEND_MM,
              smoothing_sigma: float = DEFAULT_SMOOTHING_SIGMA) -> LumenMesh:
    """Lumen mesh of an arch, read from / written to the disk cache.

    The cache key hashes the centerlines, radii and tree (so any geometry, generated or
    loaded, caches correctly) together with the meshing options and :data:`MESH_VERSION`.
    ``cache_dir=False`` disables the disk cache.
    """
    budget = DEFAULT_TRIANGLE_BUDGET if triangle_budget is None else int(triangle_budget)
    if budget < 4:
        raise ValueError(f"triangle_budget must be >= 4, got {budget}")
    options = {"budget": budget, "voxel": list(np.broadcast_to(voxel_size, (3,)).astype(float)),
               "blend": float(blend_mm), "sigma": float(smoothing_sigma)}
    path = None
    if cache_dir is not False:
        folder = Path(cache_dir) if cache_dir is not None else default_cache_dir()
        path = folder / f"{_cache_key(arch, options)}.npz"
        if path.exists():
            try:
                with np.load(path) as data:
                    return LumenMesh(data["vertices"], data["faces"])
            except (OSError, ValueError, KeyError):  # a torn write: rebuild it
                pass
    mesh = build_lumen_mesh(arch.branches.values(), voxel_size=voxel_size, blend_mm=blend_mm,
                            smoothing_sigma=smoothing_sigma, triangle_budget=budget)
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        # Write then rename, so a concurrent reader never sees half a file.
        tmp = path.with_suffix(f".{os.getpid()}.tmp.npz")
        np.savez(tmp, vertices=mesh.vertices, faces=mesh.faces)
        os.replace(tmp, path)
    return mesh
