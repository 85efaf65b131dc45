"""What a new arch costs before its first control step, and during its first episode.

    python bench/geometry_timing.py [--arches 12] [--seed 0] [--episode-steps 150] [--cache 8]
        [--candidate] [--compare-eager] [--out bench/results/geometry_timing.json]

Arches are drawn from the paper's distribution (six types, width and height scale 0.7-1.3).
For each: the lumen mesh without the disk cache (its stages: voxel field, marching cubes,
decimation), the validated ``VesselMesh``, its lazy distance field (the brick index), and the
``Simulation``; their sum is the cost before the first step, as wall time and as the process's
CPU time (on a loaded machine the wall time also holds the waits for a core). Then one episode
of forward-biased random commands (kinematic insertion, as the environment) runs on it, and the
bricks of the field that the episode built (count, seconds, MB) are reported: the part of the
field's cost that the lazy build moves into the episode. ``--compare-eager`` also times the eager
field build of the same mesh (every brick's values computed up front,
``distance_field(lazy=False)``), side by side in the same run.

``--candidate`` also meshes every arch with the meshing options of :data:`CANDIDATE` (1 mm
voxels without decimation, measured against the defaults), side by side: each option set runs in
its own worker process, both in lockstep arch by arch (alternating which goes first), so the
machine's drift and load fall on both alike and each process's resident memory holds only its own
geometries. The main figures are those of the
current defaults; the candidate's sit under ``"candidate"``.

The first geometries of a process cost more than the later ones (their fresh arrays fault their
pages in; later ones reuse the heap): a training worker pays that once. So ``--warmup`` geometries (default 1, the
largest the distribution draws: type II at width and height scale 1.3, and one episode in it) run
first and are reported apart (``warmup``), not in the figures of the measured arches, which are
the same arches as without it.

Resident memory is read after each arch while the last ``--cache`` geometries are kept alive, as
the environment's geometry cache does; its growth over the cached count is the memory per
cached geometry. Ends with one JSON line of the figures, also written to ``--out`` with the
commit and machine. Never fails on timing; rerun on a quiet machine.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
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

#: A candidate meshing, against the defaults (0.7 mm voxels, quadric decimation to 60k faces):
#: 1 mm voxels, no decimation below 150k faces (docs/results.md says what it measured).
CANDIDATE = {"voxel_size": (1.0, 1.0, 1.0), "triangle_budget": 150_000}


def rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * 4096 / 2**20


def quantiles(xs):
    xs = sorted(xs)
    return {"median": round(statistics.median(xs), 4), "max": round(xs[-1], 4), "min": round(xs[0], 4)}


class Runner:
    """Meshes and runs the arches of one option set in order, keeping the last ``cache`` alive."""

    def __init__(self, args, mesh_options: dict):
        self.args, self.mesh_options = args, dict(mesh_options)
        self.dist = GeometryDistribution.paper()
        self.rng = np.random.default_rng(args.seed)
        self.wire = WireSpec.jtip_paper()
        self.cache: OrderedDict = OrderedDict()
        # The mesher's lazy imports, so that the memory per geometry does not count them.
        import skimage.measure  # noqa: F401
        try:
            import fast_simplification  # noqa: F401
        except ImportError:
            pass
        self.rss0 = rss_mb()

    def warmup(self) -> dict:
        """One geometry and episode as the measured ones, the largest the distribution draws,
        from its own generator (the measured arches stay the same); not cached."""
        big = GeometryDistribution(arch_types=("II",), width_scale=(1.3, 1.3), height_scale=(1.3, 1.3),
                                   diameter_scale=self.dist.diameter_scale)
        row = self.arch(-1, big.sample(np.random.default_rng([self.args.seed, 1])))
        self.cache.pop(-1)
        return row

    def arch(self, i: int, arch=None) -> dict:
        args, wall, cpu = self.args, time.perf_counter, time.process_time
        c0, t0 = cpu(), wall()
        arch = self.dist.sample(self.rng) if arch is None else arch
        t1 = wall()
        stages: dict = {}
        lumen = build_lumen_mesh(arch.branches.values(), timings=stages, **self.mesh_options)
        t2 = wall()
        vessel = VesselMesh.from_lumen_mesh(lumen)
        t3 = wall()
        sdf = vessel.distance_field()
        t4 = wall()
        sim = Simulation(self.wire, vessel, arch.insertion_point, arch.insertion_direction, max_insertion_force=0.0)
        t5, c5 = wall(), cpu()
        row = {"arch": arch.geometry_id, "triangles": vessel.num_faces,
               "generate_s": t1 - t0, "mesh_s": t2 - t1, **{f"mesh_{k}": v for k, v in stages.items()},
               "vessel_mesh_s": t3 - t2, "field_index_s": t4 - t3, "simulation_s": t5 - t4,
               "before_first_step_s": t5 - t0, "before_first_step_cpu_s": c5 - c0}

        cmd_rng = np.random.default_rng(args.seed * 100_003 + i if i >= 0 else [args.seed, 2])
        steps, error = 0, ""
        t6, c6 = wall(), cpu()
        for _ in range(args.episode_steps):
            try:
                sim.step(40.0 * cmd_rng.uniform(-0.2, 1.0), 3.14 * cmd_rng.uniform(-1.0, 1.0))
            except SimulationError as exc:
                error = str(exc)[:80]
                break
            steps += 1
        episode_s, episode_cpu_s = wall() - t6, cpu() - c6
        st = sdf.stats
        row.update(episode_steps=steps, episode_s=episode_s, episode_cpu_s=episode_cpu_s, episode_error=error,
                   bricks_built=st["bricks_allocated"], bricks_band=st["bricks_band"],
                   bricks_built_s=st["lazy_build_seconds"], field_mb=st["memory_bytes"] / 2**20)
        if args.compare_eager:
            t7 = wall()
            # a second wrapper of the same mesh: its eager field is dropped with it, not cached
            eager = VesselMesh(vessel.core).distance_field(lazy=False)
            row["eager_field_s"] = wall() - t7
            row["eager_field_mb"] = eager.stats["memory_bytes"] / 2**20
            del eager
        self.cache[i] = (vessel, sim)
        while len(self.cache) > args.cache:
            self.cache.popitem(last=False)
        row["rss_mb"] = rss_mb()
        row["rss_growth_mb"] = row["rss_mb"] - self.rss0
        return row


def _worker(conn, args, mesh_options):
    runner = Runner(args, mesh_options)
    warm = [runner.warmup() for _ in range(args.warmup)]
    conn.send(("ready", warm))
    while (i := conn.recv()) is not None:
        conn.send(runner.arch(i))
    conn.close()


def describe(name: str, row: dict, args) -> str:
    return (f"{name:<8} {row['arch']:<36} {row['triangles']} tri | before first step {row['before_first_step_s']:.3f} s"
            f" ({row['before_first_step_cpu_s']:.3f} s CPU; mesh {row['mesh_s']:.3f} = field {row['mesh_field_s']:.3f}"
            f" + mc {row['mesh_marching_cubes_s']:.3f} + decimation {row['mesh_decimation_s']:.3f}; VesselMesh "
            f"{row['vessel_mesh_s']:.3f}, field index {row['field_index_s']:.3f}, Simulation {row['simulation_s']:.3f})"
            f" | episode {row['episode_steps']} steps {row['episode_s']:.3f} s, {row['bricks_built']}/"
            f"{row['bricks_band']} bricks built in {row['bricks_built_s']:.3f} s ({row['field_mb']:.1f} MB)"
            + (f" | eager field {row['eager_field_s']:.3f} s, {row['eager_field_mb']:.1f} MB" if args.compare_eager else "")
            + (f" | {row['episode_error']}" if row["episode_error"] else ""))


def summarise(rows: list[dict], args, mesh_options: dict, warm: list[dict]) -> dict:
    cached = min(args.cache, len(rows))
    figures = {
        "arches": len(rows), "seed": args.seed, "episode_steps": args.episode_steps, "cache": args.cache,
        "mesh_options": mesh_options or "defaults",
        "before_first_step_s": quantiles([r["before_first_step_s"] for r in rows]),
        "before_first_step_cpu_s": quantiles([r["before_first_step_cpu_s"] for r in rows]),
        "split_median_s": {k: round(statistics.median(r[k] for r in rows), 4)
                           for k in ("generate_s", "mesh_field_s", "mesh_marching_cubes_s", "mesh_decimation_s",
                                     "vessel_mesh_s", "field_index_s", "simulation_s")},
        "triangles": quantiles([r["triangles"] for r in rows]),
        "episode_s": quantiles([r["episode_s"] for r in rows]),
        "episode_cpu_s": quantiles([r["episode_cpu_s"] for r in rows]),
        "episode_bricks_built_s": quantiles([r["bricks_built_s"] for r in rows]),
        "episode_bricks_built_fraction": round(statistics.median(r["bricks_built"] / r["bricks_band"] for r in rows), 4),
        "field_mb_after_episode": quantiles([r["field_mb"] for r in rows]),
        "rss_growth_mb_per_cached_geometry": round(rows[-1]["rss_growth_mb"] / cached, 1),
        "rss_mb_final": round(rows[-1]["rss_mb"], 1),
        "episode_errors": sum(bool(r["episode_error"]) for r in rows),
        "warmup": [{"arch": r["arch"], "before_first_step_s": round(r["before_first_step_s"], 4),
                    "episode_s": round(r["episode_s"], 4)} for r in warm],
    }
    if args.compare_eager:
        figures["eager_field_s"] = quantiles([r["eager_field_s"] for r in rows])
        figures["eager_field_mb"] = quantiles([r["eager_field_mb"] for r in rows])
    figures["rows"] = [{k: (round(v, 4) if isinstance(v, float) else v) for k, v in r.items()} for r in rows]
    return figures


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--arches", type=int, default=12)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--episode-steps", type=int, default=150)
    ap.add_argument("--cache", type=int, default=8, help="geometries kept alive (the env's cache size)")
    ap.add_argument("--warmup", type=int, default=1, help="geometries made first and not counted (reported apart)")
    ap.add_argument("--candidate", action="store_true", help=f"also run the meshing options {CANDIDATE}, side by side")
    ap.add_argument("--compare-eager", action="store_true", help="also time the eager field build")
    ap.add_argument("--out", default=None, help="JSON output (default bench/results/geometry_timing.json)")
    args = ap.parse_args()

    variants = {"current": {}}
    if args.candidate:
        variants["candidate"] = dict(CANDIDATE)
    rows: dict[str, list] = {name: [] for name in variants}
    warm: dict[str, list] = {}
    if args.warmup < 0:
        ap.error("--warmup must be >= 0")
    if len(variants) == 1:
        runner = Runner(args, {})
        warm["current"] = [runner.warmup() for _ in range(args.warmup)]
        for r in warm["current"]:
            print(describe("warmup", r, args), flush=True)
        for i in range(args.arches):
            rows["current"].append(runner.arch(i))
            print(describe("current", rows["current"][-1], args), flush=True)
    else:
        ctx = mp.get_context("spawn")
        conns, procs = {}, []
        for name, options in variants.items():
            here, there = ctx.Pipe()
            p = ctx.Process(target=_worker, args=(there, args, options), daemon=True)
            p.start()
            conns[name] = here
            procs.append(p)
        for name, c in conns.items():
            ready, warm[name] = c.recv()
            assert ready == "ready"
        names = list(variants)
        for i in range(args.arches):
            for name in (names if i % 2 == 0 else names[::-1]):
                conns[name].send(i)
                rows[name].append(conns[name].recv())
                print(describe(name, rows[name][-1], args), flush=True)
        for c in conns.values():
            c.send(None)
        for p in procs:
            p.join()

    figures = summarise(rows["current"], args, variants["current"], warm["current"])
    if args.candidate:
        figures["candidate"] = summarise(rows["candidate"], args, variants["candidate"], warm["candidate"])
    out = write_result("geometry_timing", figures, args.out)
    print(json.dumps({k: v for k, v in figures.items() if k != "rows"}
                     | ({"candidate": {k: v for k, v in figures["candidate"].items() if k != "rows"}}
                        if args.candidate else {})))
    print(f"written to {out}", file=sys.stderr)


if __name__ == "__main__":
    main()
