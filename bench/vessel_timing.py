"""Vessel geometry timing: SDF build time and memory on a generated arch, and the per-point cost
of the field (``sample``) against the exact FCL path (``sample_exact``).

    PYTHONPATH=python python bench/vessel_timing.py [--arch-type I] [--seed 0] [--threads 0]
        [--spacing-mm 0.25] [--band-mm 2.0] [--band-outside-mm 1.0] [--points 200] [--repeats 1000]

Query costs are per point of one vectorised call of ``--points`` points, repeated ``--repeats``
times (Python call overhead included, amortised over the points). The mesh is cached under
``$ENDOARCH_CACHE_DIR`` (or a temporary folder when unset). Ends with one JSON line of the
figures; never fails on timing. Timings depend on the machine's load: rerun on a quiet machine.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import tempfile
import time

import numpy as np

from endoarch.anatomy import AorticArch
from endoarch.sim.vessel import MM, VesselMesh


def near_wall_points(vertices_mm, faces, n, rng, lo_mm=-0.9, hi_mm=1.9):
    """Random wall points moved along the inward face normal by U(lo, hi) mm (metres out)."""
    f = rng.integers(len(faces), size=n)
    tri = vertices_mm[faces[f]]
    p = np.einsum("ij,ijk->ik", rng.dirichlet([1.0, 1.0, 1.0], size=n), tri)
    nrm = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    nrm /= np.linalg.norm(nrm, axis=1)[:, None]
    return (p - rng.uniform(lo_mm, hi_mm, size=n)[:, None] * nrm) * MM


def per_point(fn, pts, repeats):
    fn(pts)  # warm
    t = time.perf_counter()
    for _ in range(repeats):
        fn(pts)
    return (time.perf_counter() - t) / (repeats * len(pts))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--arch-type", default="I")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=0, help="SDF build threads (0 = all cores)")
    ap.add_argument("--spacing-mm", type=float, default=0.25)
    ap.add_argument("--band-mm", type=float, default=2.0)
    ap.add_argument("--band-outside-mm", type=float, default=1.0)
    ap.add_argument("--points", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=1000)
    args = ap.parse_args()

    cache = os.environ.get("ENDOARCH_CACHE_DIR")
    tmp = None if cache else tempfile.TemporaryDirectory()
    cache_dir = None if cache else tmp.name
    arch = AorticArch.generate(args.arch_type, args.seed)
    t = time.perf_counter()
    lumen = arch.lumen_mesh(cache_dir=cache_dir)
    mesh_s = time.perf_counter() - t

    t = time.perf_counter()
    vessel = VesselMesh.from_lumen_mesh(lumen)
    mesh_build_s = time.perf_counter() - t

    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t = time.perf_counter()
    sdf = vessel.distance_field(spacing_mm=args.spacing_mm, band_mm=args.band_mm,
                                band_outside_mm=args.band_outside_mm, threads=args.threads)
    build_wall = time.perf_counter() - t
    rss1 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    st = sdf.stats

    rng = np.random.default_rng(0)
    pts = near_wall_points(lumen.vertices, lumen.faces, args.points, rng)
    fast = per_point(sdf.sample, pts, args.repeats)
    exact = per_point(sdf.sample_exact, pts, max(1, args.repeats // 10))  # ~100x slower
    one = per_point(sdf.sample, pts[:1], args.repeats)  # a single-point call: Python overhead

    v_fast, _, in_band = sdf.sample(pts)
    v_exact, _, _ = sdf.sample_exact(pts)
    err_mm = float(np.max(np.abs(v_fast - v_exact)[in_band]) / MM) if in_band.any() else float("nan")

    figures = {
        "arch": f"{args.arch_type}-s{args.seed}",
        "triangles": vessel.num_faces,
        "spacing_mm": args.spacing_mm, "band_mm": args.band_mm, "band_outside_mm": args.band_outside_mm,
        "threads": args.threads or os.cpu_count(),
        "lumen_mesh_s": round(mesh_s, 3), "vessel_mesh_build_s": round(mesh_build_s, 4),
        "sdf_build_s": round(st["build_seconds"], 3), "sdf_build_wall_s": round(build_wall, 3),
        "sdf_memory_mb": round(st["memory_bytes"] / 1e6, 2),
        "rss_growth_mb": round((rss1 - rss0) / 1024.0, 1),
        "bricks_allocated": st["bricks_allocated"], "bricks_total": st["bricks_total"],
        "nodes_exact": st["nodes_exact"],
        "sample_us_per_point": round(fast * 1e6, 4),
        "sample_exact_us_per_point": round(exact * 1e6, 3),
        "sample_single_call_us": round(one * 1e6, 3),
        "exact_over_sample": round(exact / fast, 1),
        "points": args.points, "repeats": args.repeats,
        "max_abs_error_mm_in_band": round(err_mm, 5), "in_band_fraction": round(float(in_band.mean()), 3),
    }
    print(f"arch {figures['arch']}: {vessel.num_faces} triangles, lumen mesh {mesh_s:.2f} s, "
          f"VesselMesh {mesh_build_s * 1e3:.0f} ms")
    print(f"SDF {args.spacing_mm} mm, band {args.band_mm} mm in / {args.band_outside_mm} mm out: "
          f"build {st['build_seconds']:.2f} s on {figures['threads']} threads, "
          f"{st['memory_bytes'] / 1e6:.1f} MB ({st['bricks_allocated']} of {st['bricks_total']} bricks)")
    print(f"sample {fast * 1e9:.0f} ns/point, sample_exact {exact * 1e6:.1f} us/point "
          f"({exact / fast:.0f}x), one-point call {one * 1e6:.2f} us; max |error| in band {err_mm:.4f} mm")
    print(json.dumps(figures))
    if tmp is not None:
        tmp.cleanup()


if __name__ == "__main__":
    main()
