"""What a new arch costs before its first control step, and during its first episode.

    python bench/geometry_timing.py [--arches 12] [--seed 0] [--episode-steps 150] [--cache 8]
        [--compare-eager] [--out bench/results/geometry_timing.json]

Arches are drawn from the paper's distribution (six types, width and height scale 0.7-1.3).
For each: the lumen mesh without the disk cache (its stages: voxel field, marching cubes,
decimation), the validated ``VesselMesh``, its lazy distance field (the brick index), and the
``Simulation``; their sum is the cost before the first step. Then one episode of forward-biased
random commands (kinematic insertion, as the environment) runs on it, and the bricks of the field
that the episode built (count, seconds, MB) are reported: the part of the field's cost that the
lazy build moves into the episode. ``--compare-eager`` also times the eager field build of the
same mesh (every brick's values computed up front, ``distance_field(lazy=False)``), side by side in
the same run.

Resident memory is read after each arch while the last ``--cache`` geometries are kept alive, as
the environment's geometry cache does; its growth over the cached count is the memory per
cached geometry. Ends with one JSON line of the figures, also written to ``--out`` with the
commit and machine. Never fails on timing; rerun on a quiet machine.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from collections import OrderedDict
from pathlib import Path

import numpy as np

from endoarch.anatomy import GeometryDistribution
from endoarch.anatomy.meshing import build_lumen_mesh
from endoarch.sim import Simulation, SimulationError, WireSpec
from endoarch.sim.vessel import VesselMesh

sys.path.insert(0, str(Path(__file__).resolve().parent))
from provenance import write_result  # noqa: E402


def rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * 4096 / 2**20


def quantiles(xs):
    xs = sorted(xs)
    return {"median": round(statistics.median(xs), 4), "max": round(xs[-1], 4), "min": round(xs[0], 4)}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--arches", type=int, default=12)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--episode-steps", type=int, default=150)
    ap.add_argument("--cache", type=int, default=8, help="geometries kept alive (the env's cache size)")
    ap.add_argument("--compare-eager", action="store_true", help="also time the eager field build")
    ap.add_argument("--out", default=None, help="JSON output (default bench/results/geometry_timing.json)")
    args = ap.parse_args()

    dist = GeometryDistribution.paper()
    rng = np.random.default_rng(args.seed)
    wire = WireSpec.jtip_paper()
    clock = time.perf_counter
    cache: OrderedDict = OrderedDict()
    rows = []
    rss0 = rss_mb()
    for i in range(args.arches):
        t0 = clock()
        arch = dist.sample(rng)
        t1 = clock()
        stages: dict = {}
        lumen = build_lumen_mesh(arch.branches.values(), timings=stages)
        t2 = clock()
        vessel = VesselMesh.from_lumen_mesh(lumen)
        t3 = clock()
        sdf = vessel.distance_field()
        t4 = clock()
        sim = Simulation(wire, vessel, arch.insertion_point, arch.insertion_direction, max_insertion_force=0.0)
        t5 = clock()
        row = {"arch": arch.geometry_id, "triangles": vessel.num_faces,
               "generate_s": t1 - t0, "mesh_s": t2 - t1, **{f"mesh_{k}": v for k, v in stages.items()},
               "vessel_mesh_s": t3 - t2, "field_index_s": t4 - t3, "simulation_s": t5 - t4,
               "before_first_step_s": t5 - t0}

        cmd_rng = np.random.default_rng(args.seed * 100_003 + i)
        steps, error = 0, ""
        t6 = clock()
        for _ in range(args.episode_steps):
            try:
                sim.step(40.0 * cmd_rng.uniform(-0.2, 1.0), 3.14 * cmd_rng.uniform(-1.0, 1.0))
            except SimulationError as exc:
                error = str(exc)[:80]
                break
            steps += 1
        episode_s = clock() - t6
        st = sdf.stats
        row.update(episode_steps=steps, episode_s=episode_s, episode_error=error,
                   bricks_built=st["bricks_allocated"], bricks_band=st["bricks_band"],
                   bricks_built_s=st["lazy_build_seconds"], field_mb=st["memory_bytes"] / 2**20)
        if args.compare_eager:
            t7 = clock()
            # a second wrapper of the same mesh: its eager field is dropped with it, not cached
            eager = VesselMesh(vessel.core).distance_field(lazy=False)
            row["eager_field_s"] = clock() - t7
            row["eager_field_mb"] = eager.stats["memory_bytes"] / 2**20
            del eager
        cache[i] = (vessel, sim)
        while len(cache) > args.cache:
            cache.popitem(last=False)
        row["rss_mb"] = rss_mb()
        rows.append(row)
        print(f"{row['arch']:<28} {row['triangles']} tri | before first step {row['before_first_step_s']:.3f} s "
              f"(mesh {row['mesh_s']:.3f} = field {stages['field_s']:.3f} + mc {stages['marching_cubes_s']:.3f} "
              f"+ decimation {stages['decimation_s']:.3f}; VesselMesh {row['vessel_mesh_s']:.3f}, "
              f"field index {row['field_index_s']:.3f}, Simulation {row['simulation_s']:.3f}) | episode "
              f"{steps} steps {episode_s:.3f} s, {row['bricks_built']}/{row['bricks_band']} bricks built in "
              f"{row['bricks_built_s']:.3f} s ({row['field_mb']:.1f} MB)"
              + (f" | eager field {row['eager_field_s']:.3f} s, {row['eager_field_mb']:.1f} MB" if args.compare_eager else "")
              + (f" | {error}" if error else ""), flush=True)

    cached = min(args.cache, len(rows))
    figures = {
        "arches": len(rows), "seed": args.seed, "episode_steps": args.episode_steps, "cache": args.cache,
        "before_first_step_s": quantiles([r["before_first_step_s"] for r in rows]),
        "split_median_s": {k: round(statistics.median(r[k] for r in rows), 4)
                           for k in ("generate_s", "mesh_field_s", "mesh_marching_cubes_s", "mesh_decimation_s",
                                     "vessel_mesh_s", "field_index_s", "simulation_s")},
        "episode_s": quantiles([r["episode_s"] for r in rows]),
        "episode_bricks_built_s": quantiles([r["bricks_built_s"] for r in rows]),
        "episode_bricks_built_fraction": round(statistics.median(r["bricks_built"] / r["bricks_band"] for r in rows), 4),
        "field_mb_after_episode": quantiles([r["field_mb"] for r in rows]),
        "rss_growth_mb_per_cached_geometry": round((rows[-1]["rss_mb"] - rss0) / cached, 1),
        "rss_mb_final": round(rows[-1]["rss_mb"], 1),
        "episode_errors": sum(bool(r["episode_error"]) for r in rows),
    }
    if args.compare_eager:
        figures["eager_field_s"] = quantiles([r["eager_field_s"] for r in rows])
        figures["eager_field_mb"] = quantiles([r["eager_field_mb"] for r in rows])
    out = write_result("geometry_timing", {**figures, "rows": [
        {k: (round(v, 4) if isinstance(v, float) else v) for k, v in r.items()} for r in rows]}, args.out)
    print(json.dumps(figures))
    print(f"written to {out}", file=sys.stderr)


if __name__ == "__main__":
    main()
