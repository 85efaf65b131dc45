"""Soak: the simulator for a million control steps over a thousand arches of the paper's distribution.

    python bench/soak.py [--steps 1000000] [--arches 1000] [--workers 2] [--seed 0]
        [--episode-steps 150] [--sdf-spacing 0.25] [--set name=value ...] [--only i,j,...]
        [--out bench/results/soak.json]

Each arch (six types, width and height scale 0.7-1.3, drawn by seed) gets --steps / --arches
control steps in episodes of --episode-steps: the J-tip wire from the insertion point, kinematic
insertion (as the environment; the distance field's grid spacing is --sdf-spacing mm), commands
alternating per episode between uniform random (translation and rotation speed in [-1, 1] of
their limits) and forward-biased (translation in [-0.2, 1]). Arches are spread over --workers processes, which live for the whole run, so that a
leak shows as growing resident memory. ``--set name=value`` (repeatable) changes a simulation
option (the names of ``endoarch.sim.SimulationOptions``) for the whole run; the same seed gives
the same arches and commands, so two runs compare the options on the same work. ``--only``
runs just the listed arch indices of the full run (e.g. those of its hard stretches), each with
the steps it has there.

Reported: unhandled exceptions (anything but a SimulationError, which ends its episode and is
counted per 10,000 episodes, each with where it happened and its message), the worst penetration at an accepted step (the most negative
contact gap the simulator reports at the end of each step, checked every 25th step against the
exact distance; counted: steps beyond 0.1 mm by the field, exact checks beyond it), the solver's
fallbacks per 10,000 steps, the time per step (median, p99, p99.9, worst; also without the distance
field's bricks built on first read inside the step; the builds' share of all step time; the
steps beyond 20 ms and how many of them spent more than half of it building), Newton iterations per step
(median, p99, max) and the hard stretches (at least 60 iterations per step for at least 5 steps
in a row: where each starts, so that it can be replayed), the geometry time per arch, and each
worker's resident memory over the run (as it is, and after malloc_trim: the heap keeps freed
pages of earlier arches, so only the second shows a leak).
Progress goes to stderr; ends with one JSON line of the figures, also written to --out with
the commit and machine. Never fails on its figures.
"""

from __future__ import annotations

import argparse
import ctypes
import json
import multiprocessing as mp
import os
import sys
import time
import traceback
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from hard_steps import parse_changes  # noqa: E402
from provenance import write_result  # noqa: E402

PENETRATION_LIMIT_MM = 0.1
EXACT_CHECK_EVERY = 25
HARD_ITERATIONS = 60  # a hard stretch: at least this many Newton iterations per step ...
HARD_STEPS = 5        # ... for at least this many steps in a row
# The solver's fallbacks, counted over the run (the step() statistics of these names).
FALLBACKS = ("bisections", "damped_substeps", "held_substeps", "patient_substeps")
SLOW_STEP_MS = 20.0  # the step-time target (p99.9): steps beyond it are counted with their cause


def trimmed_rss_mb() -> float:
    """Resident memory after handing the allocator's free pages back (glibc's malloc_trim), so
    that a real leak shows apart from the heap's high-water mark; the plain figure elsewhere."""
    try:
        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):
        pass
    return rss_mb()


def rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * 4096 / 2**20


def command(rng: np.random.Generator, forward: bool) -> tuple[float, float]:
    """One control step's (translation mm/s, rotation rad/s): uniform in [-1, 1] of the limits,
    or forward-biased (translation in [-0.2, 1])."""
    v = 40.0 * (rng.uniform(-0.2, 1.0) if forward else rng.uniform(-1.0, 1.0))
    w = 3.14 * rng.uniform(-1.0, 1.0)
    return v, w


def arch_generator(seed: int, index: int) -> np.random.Generator:
    """The generator of arch ``index``: its geometry parameters, then its commands."""
    return np.random.default_rng([seed, index])


def soak_arch(task):
    """One arch: its episodes; returns per-step times and iterations and the arch's figures."""
    index, seed, steps, episode_steps, sdf_spacing, changes = task
    from endoarch.anatomy import GeometryDistribution
    from endoarch.sim import Simulation, SimulationError, WireSpec
    from endoarch.sim.vessel import MM, VesselMesh

    out = {"index": index, "pid": os.getpid(), "step_s": [], "build_s": [], "blocks": [], "forward": [],
           "late": [], "iterations": [], "hard": [],
           "sim_error_cases": [], "episodes": 0, "sim_errors": 0, "errors": [],
           "worst_gap_mm": 0.0, "worst_exact_gap_mm": 0.0, "geometry_s": 0.0, "arch": "",
           "penetrating_steps": 0, "penetrating_checks": 0, "exact_checks": 0,
           "fallbacks": dict.fromkeys(FALLBACKS, 0)}
    rng = arch_generator(seed, index)
    try:
        t0 = time.perf_counter()
        arch = GeometryDistribution.paper().sample(rng)
        out["arch"] = arch.geometry_id
        vessel = VesselMesh.from_lumen_mesh(arch.lumen_mesh(cache_dir=False))
        sim = Simulation(WireSpec.jtip_paper(), vessel, arch.insertion_point, arch.insertion_direction,
                         max_insertion_force=0.0, sdf_spacing=sdf_spacing, **changes)
        field = vessel.distance_field(spacing_mm=sdf_spacing)  # the simulation's own (cached)
        out["geometry_s"] = time.perf_counter() - t0
    except Exception:  # noqa: BLE001 -- the soak counts every failure instead of stopping
        out["errors"].append("geometry: " + traceback.format_exc(limit=3))
        out["rss_mb"] = rss_mb()
        out["trimmed_rss_mb"] = trimmed_rss_mb()
        return out

    done = 0
    while done < steps:
        forward = out["episodes"] % 2 == 1
        out["episodes"] += 1
        sim.reset()
        run = 0  # consecutive steps of this episode at >= HARD_ITERATIONS
        for k in range(min(episode_steps, steps - done)):
            v, w = command(rng, forward)
            before = field.stats
            t = time.perf_counter()
            try:
                stats = sim.step(v, w)
            except SimulationError as exc:
                out["sim_errors"] += 1
                out["sim_error_cases"].append({"arch_index": index, "arch": out["arch"], "episode": out["episodes"] - 1,
                                               "step": k, "forward": forward, "error": str(exc)[:200]})
                done += 1
                break
            except Exception:  # noqa: BLE001
                out["errors"].append(f"step: {traceback.format_exc(limit=3)}")
                done += 1
                break
            out["step_s"].append(time.perf_counter() - t)
            after = field.stats
            out["build_s"].append(after["lazy_build_seconds"] - before["lazy_build_seconds"])
            out["blocks"].append(after["blocks_built"] - before["blocks_built"])
            out["forward"].append(forward)
            out["late"].append(3 * k >= 2 * episode_steps)
            out["iterations"].append(stats["newton_iterations"])
            for name in FALLBACKS:
                out["fallbacks"][name] += stats[name]
            done += 1
            run = run + 1 if stats["newton_iterations"] >= HARD_ITERATIONS else 0
            if run == HARD_STEPS:  # where it starts: (arch index, episode, step) reproduce it
                out["hard"].append({"arch_index": index, "arch": out["arch"], "episode": out["episodes"] - 1,
                                    "start_step": k - HARD_STEPS + 1, "forward": forward})
            c = sim.contacts()
            if len(c["gap"]):
                out["worst_gap_mm"] = min(out["worst_gap_mm"], float(c["gap"].min()))
                out["penetrating_steps"] += int(c["gap"].min() < -PENETRATION_LIMIT_MM)
                if done % EXACT_CHECK_EVERY == 0:
                    # The point's radius is what the field's distance exceeds the gap by; the exact
                    # distance minus it is the gap on the mesh itself.
                    pts = c["position"] * MM
                    phi_field = field.sample(pts)[0] / MM
                    phi_exact = field.sample_tree(pts)[0] / MM  # exact (tested against FCL)
                    exact_gap = phi_exact - (phi_field - c["gap"])
                    out["worst_exact_gap_mm"] = min(out["worst_exact_gap_mm"], float(exact_gap.min()))
                    out["exact_checks"] += 1
                    out["penetrating_checks"] += int(exact_gap.min() < -PENETRATION_LIMIT_MM)
    out["rss_mb"] = rss_mb()
    out["trimmed_rss_mb"] = trimmed_rss_mb()
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=1_000_000)
    ap.add_argument("--arches", type=int, default=1000)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--episode-steps", type=int, default=150)
    ap.add_argument("--sdf-spacing", type=float, default=0.25, help="distance field grid spacing, mm")
    ap.add_argument("--only", default=None, metavar="I,J,...",
                    help="run only these arch indices (each with its share of --steps over --arches, as in the full run)")
    ap.add_argument("--set", dest="changes", action="append", default=[], metavar="NAME=VALUE",
                    help="a simulation option changed for the whole run (repeatable)")
    ap.add_argument("--out", default=None, help="JSON output (default bench/results/soak.json)")
    args = ap.parse_args()
    try:
        changes = parse_changes(args.changes)
        from endoarch.sim.options import SimulationOptions, to_core
        to_core(SimulationOptions().updated(**changes))  # a bad name or value fails here, not in the workers
    except (TypeError, ValueError) as exc:
        ap.error(str(exc))
    for name in ("steps", "arches", "workers", "episode_steps"):
        if getattr(args, name) < 1:
            ap.error(f"--{name.replace('_', '-')} must be >= 1")
    if not (np.isfinite(args.sdf_spacing) and args.sdf_spacing > 0):
        ap.error("--sdf-spacing must be a finite number > 0")

    per_arch = [args.steps // args.arches + (1 if i < args.steps % args.arches else 0) for i in range(args.arches)]
    indices = range(args.arches)
    if args.only:
        try:
            indices = sorted({int(t) for t in args.only.split(",") if t.strip()})
        except ValueError:
            ap.error(f"--only takes comma-separated arch indices, got {args.only!r}")
        if not indices or not all(0 <= i < args.arches for i in indices):
            ap.error(f"--only: indices must be in [0, {args.arches}), got {args.only!r}")
    tasks = [(i, args.seed, per_arch[i], args.episode_steps, args.sdf_spacing, changes) for i in indices]
    step_s, build_s, iterations, errors, geometry_s, rss, hard, sim_cases = [], [], [], [], [], {}, [], []
    blocks, forward, late = [], [], []
    trimmed = {}
    episodes = sim_errors = penetrating_steps = penetrating_checks = exact_checks = 0
    fallbacks = dict.fromkeys(FALLBACKS, 0)
    worst_gap = worst_exact = 0.0
    t0 = time.perf_counter()
    ctx = mp.get_context("spawn")  # workers start clean (no inherited torch or thread state)
    with ctx.Pool(args.workers) as pool:
        for k, r in enumerate(pool.imap_unordered(soak_arch, tasks)):
            step_s += r["step_s"]
            build_s += r["build_s"]
            blocks += r["blocks"]
            forward += r["forward"]
            late += r["late"]
            iterations += r["iterations"]
            episodes += r["episodes"]
            sim_errors += r["sim_errors"]
            errors += r["errors"]
            hard += r["hard"]
            sim_cases += r["sim_error_cases"]
            geometry_s.append(r["geometry_s"])
            worst_gap = min(worst_gap, r["worst_gap_mm"])
            worst_exact = min(worst_exact, r["worst_exact_gap_mm"])
            penetrating_steps += r["penetrating_steps"]
            penetrating_checks += r["penetrating_checks"]
            exact_checks += r["exact_checks"]
            for name in FALLBACKS:
                fallbacks[name] += r["fallbacks"][name]
            rss.setdefault(r["pid"], []).append(r["rss_mb"])
            trimmed.setdefault(r["pid"], []).append(r["trimmed_rss_mb"])
            if (k + 1) % max(1, len(tasks) // 50) == 0 or k + 1 == len(tasks):
                el = time.perf_counter() - t0
                print(f"[soak] {k + 1}/{len(tasks)} arches, {len(step_s)} steps, {episodes} episodes, "
                      f"{sim_errors} simulation errors, {len(errors)} unhandled, worst gap {worst_gap:.3f} mm, "
                      f"{el / 60:.1f} min", file=sys.stderr, flush=True)
    wall = time.perf_counter() - t0

    st = np.asarray(step_s) * 1e3
    bt = np.asarray(build_s) * 1e3
    net = st - bt
    slow = st > SLOW_STEP_MS
    nb, fw, lt = np.asarray(blocks), np.asarray(forward, dtype=bool), np.asarray(late, dtype=bool)

    def tail(x):
        return {q: round(float(np.percentile(x, p)), 3) for q, p in (("median", 50), ("p99", 99), ("p99.9", 99.9))} | {
            "max": round(float(x.max()), 2)}
    it = np.asarray(iterations)

    def memory(series):
        tenth = max(1, len(series) // 10)
        return {"arches": len(series), "first_tenth_mean": round(float(np.mean(series[:tenth])), 1),
                "last_tenth_mean": round(float(np.mean(series[-tenth:])), 1), "max": round(float(np.max(series)), 1)}
    figures = {
        "steps": int(len(st)), "arches": len(tasks), "episodes": episodes, "workers": args.workers,
        "seed": args.seed, "episode_steps": args.episode_steps, "sdf_spacing_mm": args.sdf_spacing,
        "options": changes,
        "only_arches": list(indices) if args.only else None,
        "wall_s": round(wall, 1),
        "unhandled_exceptions": len(errors), "unhandled_examples": errors[:3],
        "sim_error_episodes": sim_errors,
        "sim_errors_per_10k_episodes": round(1e4 * sim_errors / max(1, episodes), 2),
        "sim_error_cases": sorted(sim_cases, key=lambda c: c["arch_index"]),
        "worst_gap_mm": round(worst_gap, 4), "worst_exact_gap_mm": round(worst_exact, 4),
        # steps with a contact beyond the limit by the field, and exact checks beyond it
        "penetrations_beyond_0.1mm": penetrating_steps + penetrating_checks,
        "penetrating_steps_by_field": penetrating_steps,
        "penetrating_exact_checks": penetrating_checks, "exact_checks": exact_checks,
        "fallbacks_per_10k_steps": {name: round(1e4 * n / max(1, len(st)), 2) for name, n in fallbacks.items()},
        "step_ms": tail(st),
        "step_ms_without_field_builds": tail(net),
        "field_build_s_per_arch": round(float(np.sum(build_s)) / len(tasks), 3),
        "field_build_share_of_step_time": round(float(bt.sum() / max(st.sum(), 1e-12)), 3),
        # the steps beyond the step-time target, and how many of them spent most of it on builds
        "slow_steps": {"over_ms": SLOW_STEP_MS, "steps": int(slow.sum()),
                       "per_10k_steps": round(1e4 * float(slow.sum()) / max(1, len(st)), 2),
                       "builds_over_half": int((slow & (bt > 0.5 * st)).sum()),
                       # where they happen: forward-biased episodes, the last third of an episode
                       "in_forward_episodes": int((slow & fw).sum()), "in_last_third": int((slow & lt).sum()),
                       "blocks_built_median": float(np.median(nb[slow])) if slow.any() else 0.0},
        "newton_iterations_per_step": {"mean": round(float(it.mean()), 3), "median": float(np.median(it)),
                                       "p99": float(np.percentile(it, 99)), "p99.9": float(np.percentile(it, 99.9)),
                                       "max": int(it.max())},
        "hard_stretches": len(hard), "hard_stretches_per_10k_episodes": round(1e4 * len(hard) / max(1, episodes), 1),
        "hard_stretch_examples": sorted(hard, key=lambda h: h["arch_index"])[:20],
        "geometry_s_per_arch": {"median": round(float(np.median(geometry_s)), 3),
                                "max": round(float(np.max(geometry_s)), 3)},
        "rss_mb_per_worker": [memory(series) for series in rss.values()],
        "trimmed_rss_mb_per_worker": [memory(series) for series in trimmed.values()],
    }
    out = write_result("soak", figures, args.out)
    print(json.dumps(figures))
    print(f"written to {out}", file=sys.stderr)


if __name__ == "__main__":
    main()
