"""Wall time per control step (1/7.5 s of simulated time) of the J-tip wire moving with random
actions inside a generated aortic arch, after at least 150 mm are inserted. Single thread.
Reports the median and 95th percentile per step, control steps per second, the real-time
factor, and the time split (assembly = elements + contact terms, factorisation, solve, contact
detection = wall queries and expansions, rest = the line searches' energies, predictor and
bookkeeping). Ends with one JSON line of the figures.

Target (issue: contact): at least 1000 control steps per second on one core with contact and
friction on. The reference simulator (SOFA + BeamAdapter) needs 95-227 ms per control step.

--scenario tube reproduces the reference's measurement set-up for a direct comparison
(shared/reference/task_and_training.md): a rigid tube of 10 mm lumen radius, 160 mm straight,
a 90-degree bend of 50 mm centerline radius, 200 mm straight exit; the wire inserted at
25 mm/s without rotation. There SOFA took 95-114 ms (22 + 40 beams) and 177-227 ms
(22 + 218 beams) per control step with wall contact and friction on.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from endoarch.anatomy import AorticArch, Branch
from endoarch.sim import CONTROL_PERIOD, Simulation, WireSpec


def reference_tube() -> AorticArch:
    """160 mm straight along +z, a 90-degree bend of 50 mm radius towards +x, 200 mm straight;
    lumen radius 10 mm; centerline sampled every 2 mm."""
    straight = np.stack([np.zeros(81), np.zeros(81), np.linspace(0.0, 160.0, 81)], axis=1)
    phi = np.linspace(0.0, np.pi / 2, 40)[1:]
    bend = np.stack([50.0 * (1 - np.cos(phi)), np.zeros_like(phi), 160.0 + 50.0 * np.sin(phi)], axis=1)
    s = np.linspace(0.0, 200.0, 101)[1:]
    exit_ = np.stack([50.0 + s, np.zeros_like(s), np.full_like(s, 210.0)], axis=1)
    line = np.concatenate([straight, bend, exit_])
    return AorticArch([Branch("aorta", line, np.full(len(line), 10.0))], geometry_id="reference-tube")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=300, help="timed control steps")
    parser.add_argument("--substeps", type=int, default=2, help="per control step (the Simulation default)")
    parser.add_argument("--scenario", choices=("arch", "tube"), default="arch",
                        help="generated aortic arch with random actions, or the reference tube")
    parser.add_argument("--arch", default="I")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--newton-tolerance", type=float, default=1e-5,
                        help="Newton step tolerance: positions relative to the wire length, rotations in rad (the Simulation default)")
    parser.add_argument("--snap-damping-rate", type=float, default=1e4, help="1/s, 0 = off (Simulation option)")
    parser.add_argument("--max-insertion-force", type=float, default=2.0,
                        help="N (Simulation option, default 2); 0 = kinematic insertion, the environment's default")
    parser.add_argument("--no-wall-curvature", action="store_true",
                        help="tangent planes only (the wall expansion before the curvature term)")
    parser.add_argument("--field", choices=("lazy", "eager"), default="lazy",
                        help="distance field: bricks built on first read (the default; their builds fall in "
                             "the timed steps) or all up front")
    args = parser.parse_args()

    arch = reference_tube() if args.scenario == "tube" else AorticArch.generate(args.arch, args.seed)
    t0 = time.perf_counter()
    sim = Simulation(WireSpec.jtip_paper(), arch.lumen_mesh(), arch.insertion_point, arch.insertion_direction,
                     substeps=args.substeps, newton_tolerance=args.newton_tolerance,
                     snap_damping_rate=args.snap_damping_rate, max_insertion_force=args.max_insertion_force,
                     wall_curvature=not args.no_wall_curvature, lazy_field=args.field == "lazy")
    setup = time.perf_counter() - t0
    rng = np.random.default_rng(0)
    while sim.inserted_length < 150.0:  # insert 150 mm first
        sim.step(40.0, 0.0 if args.scenario == "tube" else rng.uniform(-3.14, 3.14))
    totals, split, failures = [], np.zeros(4), 0
    iterations, factorisations = [], []
    for k in range(args.steps):
        if args.scenario == "tube":
            v, w = 25.0, 0.0  # the reference's steady insertion
        else:  # random actions biased forward so the wire stays deep in the arch
            v, w = (rng.uniform(-40.0, 40.0) if sim.inserted_length > 150.0 else 40.0), rng.uniform(-3.14, 3.14)
        try:
            st = sim.step(v, w)
        except Exception as exc:  # a failed step is reported, the run goes on from a reset
            failures += 1
            print(f"step {k}: {exc}")
            sim.reset()
            continue
        totals.append(st["seconds_total"])
        iterations.append(st["newton_iterations"])
        factorisations.append(st["factorisations"])
        split += [st["seconds_assembly"], st["seconds_factor"], st["seconds_solve"], st["seconds_contact_detection"]]
        if (k + 1) % 100 == 0:
            print(f"{k + 1} steps, median {np.median(totals) * 1e3:.2f} ms, inserted {sim.inserted_length:.0f} mm")
    totals = np.array(totals)
    total = totals.sum()
    figures = {
        "scenario": args.scenario,
        "field": args.field,
        "cores": os.cpu_count(),
        "substeps": args.substeps,
        "snap_damping_rate": args.snap_damping_rate,
        "max_insertion_force": args.max_insertion_force,
        "wall_curvature": not args.no_wall_curvature,
        "newton_tolerance": args.newton_tolerance,
        "setup_seconds": round(setup, 2),
        "median_ms_per_step": round(float(np.median(totals)) * 1e3, 3),
        "p95_ms_per_step": round(float(np.percentile(totals, 95)) * 1e3, 3),
        "steps_per_second": round(len(totals) / total, 1),
        "real_time_factor": round(len(totals) * CONTROL_PERIOD / total, 1),
        "newton_iterations_per_step": round(float(np.mean(iterations)), 2),
        # above the iterations: the retries of Hessians shifted to be positive definite
        "factorisations_per_step": round(float(np.mean(factorisations)), 2),
        "split_assembly": round(split[0] / total, 3),
        "split_factor": round(split[1] / total, 3),
        "split_solve": round(split[2] / total, 3),
        "split_contact_detection": round(split[3] / total, 3),
        "split_rest": round(1 - split.sum() / total, 3),
        "failed_steps": failures,
        "deployed_nodes_at_end": sim._core.num_deployed_nodes,
    }
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
