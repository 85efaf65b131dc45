"""Wall time per control step (1/7.5 s of simulated time) of the J-tip wire, single thread, in a
generated aortic arch (default) or in the reference simulator's tube (--scenario tube).

    python bench/step_timing.py [--scenario arch|tube] [--out bench/results/step_timing.json]

Reports ms per control step (median, p90, p95, max, by the core's own step timer; beside it the
wall time of the Python call and the process's CPU time, which leaves out the waits for a core
on a busy machine: median, p90, max), control steps per second, the real-time factor, Newton iterations,
and the time split (assembly = elements + contact terms, factorisation, solve, contact detection
= wall queries and expansions, rest = the line searches' energies, predictor and bookkeeping).

Behaviour fingerprint: a sha256 over the wire's node positions after every step the bench runs
(untimed insertion steps included), each step's (N, 3) positions in mm as float64 bytes, tip
first, fed in step order. Equal hashes mean bit-for-bit equal trajectories; a refactor that
should change nothing must leave it unchanged (it does not depend on --field: the lazy field's
values are the eager ones).

arch: a type I arch (--arch, --seed), 150 mm inserted at 40 mm/s with random rotation, then
--steps timed control steps of random commands biased forward so that the wire stays deep.
The lazy field's first-read brick builds fall in these steps (--field eager builds it up front).

tube: the set-up of the reference simulator's speed measurement (SOFA + BeamAdapter with the
same J-tip wire), restated from the reference's notes: a rigid tube of 10 mm lumen radius,
160 mm straight, then a 90-degree bend of 50 mm centerline radius, then 200 mm straight (about
439 mm of centerline to the open exit); the wire pushed in from the tube's mouth at a steady
25 mm/s without rotation, wall contact and friction on. The reference stepped 22 substeps of
6 ms per control step and took 95-114 ms per control step with 22 + 40 beams and 177-227 ms
with 22 + 218 beams (27-28 and 80-91 ms without a vessel), about half of the 62-beam step in
collision detection. Its timing window, which this bench reproduces, is the insertion from
about 77 mm to about 373 mm inserted: past the entry, through the bend and along most of the
exit, ending before the tip leaves the tube and before the 450 mm wire is all in. At 25 mm/s
and 7.5 Hz a step inserts 3.33 mm; a step is timed when the middle of its insertion lies in the
window: 89 steps, from 76.7 to 373.3 mm.
Each insertion starts fresh (0 mm inserted, rest shape). The first one builds the lazy field's
bricks as the wire reaches them and is reported apart; then --repeats fresh insertions
(``reset`` to 0 mm, the field kept) are timed over the window and pooled; beside the pooled
figures, those of each window step's fastest insertion (preemption only adds time). Every insertion must
give the same positions hash (the reset is exact), or the bench says so.

Ends with one JSON line of the figures, also written to --out (default
bench/results/step_timing.json, or step_timing_tube.json for the tube) with the commit, the
machine and the load average at the start: on a busy machine absolute figures are slow.
Targets: at least 1000 control steps per second on one core with contact and friction on; the
reference simulator needs 95-227 ms per control step.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from endoarch.anatomy import AorticArch, Branch
from endoarch.sim import CONTROL_PERIOD, Simulation, SimulationOptions, WireSpec

sys.path.insert(0, str(Path(__file__).resolve().parent))
from provenance import write_result  # noqa: E402

TUBE_SPEED = 25.0  # mm/s, the reference's insertion speed
_DEFAULTS = SimulationOptions()  # the flags default to the simulation's own options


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


class Recorder:
    """Per-step statistics of the timed steps and the positions hash of every step."""

    def __init__(self):
        self.totals, self.walls, self.cpus, self.iterations, self.factorisations = [], [], [], [], []
        self.split = np.zeros(4)
        self.hash = hashlib.sha256()
        self.hashed_steps = 0

    def step(self, sim: Simulation, v: float, w: float, timed: bool = True) -> tuple[dict, float]:
        """One control step, hashed; its statistics are kept if `timed` (or later by `keep`)."""
        c0, t0 = time.process_time(), time.perf_counter()
        st = sim.step(v, w)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        self.fingerprint(sim)
        if timed:
            self.keep(st, (wall, cpu))
        return st, (wall, cpu)

    def keep(self, st: dict, clocks: tuple[float, float]) -> None:
        self.totals.append(st["seconds_total"])
        self.walls.append(clocks[0])
        self.cpus.append(clocks[1])
        self.iterations.append(st["newton_iterations"])
        self.factorisations.append(st["factorisations"])
        self.split += [st["seconds_assembly"], st["seconds_factor"], st["seconds_solve"],
                       st["seconds_contact_detection"]]

    def fingerprint(self, sim: Simulation) -> None:
        self.hash.update(np.ascontiguousarray(sim.wire_positions(), dtype=np.float64).tobytes())
        self.hashed_steps += 1

    def figures(self) -> dict:
        totals = np.array(self.totals)
        total = totals.sum()
        ms = lambda x: round(float(x) * 1e3, 3)  # noqa: E731
        return {
            "timed_steps": len(totals),
            "median_ms_per_step": ms(np.median(totals)),
            "p90_ms_per_step": ms(np.percentile(totals, 90)),
            "p95_ms_per_step": ms(np.percentile(totals, 95)),
            "max_ms_per_step": ms(totals.max()),
            "wall_median_ms_per_step": ms(np.median(self.walls)),
            # CPU time of the process: leaves out the waits for a core on a busy machine
            "cpu_median_ms_per_step": ms(np.median(self.cpus)),
            "cpu_p90_ms_per_step": ms(np.percentile(self.cpus, 90)),
            "cpu_max_ms_per_step": ms(np.max(self.cpus)),
            "steps_per_second": round(len(totals) / total, 1),
            "real_time_factor": round(len(totals) * CONTROL_PERIOD / total, 1),
            "newton_iterations_per_step": round(float(np.mean(self.iterations)), 2),
            # above the iterations: the retries of Hessians shifted to be positive definite
            "factorisations_per_step": round(float(np.mean(self.factorisations)), 2),
            "split_assembly": round(self.split[0] / total, 3),
            "split_factor": round(self.split[1] / total, 3),
            "split_solve": round(self.split[2] / total, 3),
            "split_contact_detection": round(self.split[3] / total, 3),
            "split_rest": round(1 - self.split.sum() / total, 3),
        }


def run_arch(sim: Simulation, args) -> dict:
    rec = Recorder()
    rng = np.random.default_rng(0)
    while sim.inserted_length < 150.0:  # insert 150 mm first (untimed, hashed)
        rec.step(sim, 40.0, rng.uniform(-3.14, 3.14), timed=False)
    failures = 0
    for k in range(args.steps):
        # random commands biased forward so the wire stays deep in the arch
        v, w = (rng.uniform(-40.0, 40.0) if sim.inserted_length > 150.0 else 40.0), rng.uniform(-3.14, 3.14)
        try:
            rec.step(sim, v, w, timed=True)
        except Exception as exc:  # a failed step is reported, the run goes on from a reset
            failures += 1
            print(f"step {k}: {exc}", file=sys.stderr)
            sim.reset()
            rec.fingerprint(sim)
        if (k + 1) % 100 == 0:
            print(f"{k + 1} steps, median {np.median(rec.totals) * 1e3:.2f} ms, inserted {sim.inserted_length:.0f} mm",
                  file=sys.stderr)
    return {**rec.figures(), "failed_steps": failures, "hashed_steps": rec.hashed_steps,
            "positions_sha256": rec.hash.hexdigest(), "deployed_nodes_at_end": sim._core.num_deployed_nodes}


def tube_insertion(sim: Simulation, rec: Recorder, lo: float, hi: float) -> tuple[float, float]:
    """One fresh insertion at TUBE_SPEED until the window [lo, hi] mm is passed; a step is timed
    when the middle of its insertion lies in the window. Returns the inserted lengths at the
    start of the first and the end of the last timed step."""
    sim.reset(0.0, 0.0)
    advance = TUBE_SPEED * CONTROL_PERIOD
    first = last = None
    for _ in range(int(3 * hi / advance) + 10):  # kinematic insertion needs hi / advance steps
        start = sim.inserted_length
        if start + 0.5 * advance > hi:  # the next step's middle would lie beyond the window
            break
        st, clocks = rec.step(sim, TUBE_SPEED, 0.0, timed=False)
        if lo <= 0.5 * (start + sim.inserted_length) <= hi:
            rec.keep(st, clocks)
            first = start if first is None else first
            last = sim.inserted_length
    if first is None:
        raise SystemExit(f"no step lies within the window [{lo}, {hi}] mm (inserted {sim.inserted_length:.1f} mm)")
    return first, last


def run_tube(sim: Simulation, args) -> dict:
    lo, hi = args.window
    first = Recorder()
    window = tube_insertion(sim, first, lo, hi)
    pooled = Recorder()  # the timed fresh insertions; the hash restarts for each
    hashes, per_repeat, by_step = [first.hash.hexdigest()], [], []
    for _ in range(args.repeats):
        rec = Recorder()
        n0 = len(pooled.totals)
        rec_window = tube_insertion(sim, rec, lo, hi)
        if rec_window != window:
            raise SystemExit(f"a fresh insertion timed the window {rec_window}, the first {window}")
        hashes.append(rec.hash.hexdigest())
        for name in ("totals", "walls", "cpus", "iterations", "factorisations"):
            getattr(pooled, name).extend(getattr(rec, name))
        pooled.split += rec.split
        per_repeat.append(round(float(np.median(pooled.totals[n0:])) * 1e3, 3))
        by_step.append(rec.totals)
    # Each window step's fastest insertion: preemption on a busy machine only adds time.
    fastest = np.min(np.array(by_step), axis=0) * 1e3
    identical = len(set(hashes)) == 1
    if not identical:
        print(f"warning: fresh insertions differ in their positions hash: {hashes}", file=sys.stderr)
    return {**pooled.figures(),
            "insertion_speed_mm_per_s": TUBE_SPEED,
            "window_requested_mm": [lo, hi],
            "window_timed_mm": [round(window[0], 2), round(window[1], 2)],
            "steps_per_insertion": first.hashed_steps,
            "repeats": args.repeats,
            "median_ms_per_step_per_repeat": per_repeat,
            "fastest_of_repeats_ms_per_step": {"median": round(float(np.median(fastest)), 3),
                                               "p90": round(float(np.percentile(fastest, 90)), 3),
                                               "max": round(float(fastest.max()), 3)},
            "first_insertion_with_field_builds": {
                "field": args.field,
                "median_ms_per_step": round(float(np.median(first.totals)) * 1e3, 3),
                "max_ms_per_step": round(float(np.max(first.totals)) * 1e3, 3)},
            "hashed_steps": first.hashed_steps,
            "positions_sha256": hashes[0],
            "insertions_identical": identical,
            "deployed_nodes_at_end": sim._core.num_deployed_nodes}


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0].replace("\n", " "),
        epilog="Every run prints and writes positions_sha256: sha256 over the wire's node positions after every "
               "step the bench runs (untimed insertion steps included), each step's (N, 3) mm positions as "
               "float64 bytes, tip first, in step order; equal hashes = bit-for-bit equal behaviour. "
               "python -m pydoc bench/step_timing.py tells the scenarios and the reference's window.")
    parser.add_argument("--steps", type=int, default=300, help="arch: timed control steps (default 300)")
    parser.add_argument("--substeps", type=int, default=2, help="per control step (the Simulation default)")
    parser.add_argument("--scenario", choices=("arch", "tube"), default="arch",
                        help="generated aortic arch with random actions, or the reference tube at 25 mm/s")
    parser.add_argument("--arch", default="I")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--window", type=float, nargs=2, default=(77.0, 373.0), metavar=("FROM", "TO"),
                        help="tube: the inserted lengths (mm) between which steps are timed (default 77 373, "
                             "the reference's window)")
    parser.add_argument("--repeats", type=int, default=5,
                        help="tube: timed fresh insertions after the first (default 5)")
    parser.add_argument("--step-tolerance", type=float, default=_DEFAULTS.newton.step_tolerance,
                        help="Newton step tolerance: positions relative to the wire length, rotations in rad "
                             "(default: the Simulation's)")
    parser.add_argument("--snap-damping-rate", type=float, default=1e4, help="1/s, 0 = off (Simulation option)")
    parser.add_argument("--max-insertion-force", type=float, default=2.0,
                        help="N (Simulation option, default 2); 0 = kinematic insertion, the environment's default")
    parser.add_argument("--curvature-range", type=float, default=_DEFAULTS.contact.curvature_range,
                        help="mm: second-order wall expansion for points closer than this (default: the "
                             "Simulation's); 0 = tangent planes only")
    parser.add_argument("--field", choices=("lazy", "eager"), default="lazy",
                        help="distance field: bricks built on first read (the default; their builds fall in "
                             "the timed steps of the arch and the tube's first insertion) or all up front")
    parser.add_argument("--out", default=None,
                        help="JSON output (default bench/results/step_timing.json, step_timing_tube.json for the tube)")
    args = parser.parse_args()
    if args.steps < 1 or args.repeats < 1:
        parser.error(f"--steps and --repeats must be >= 1, got {args.steps} and {args.repeats}")
    if not 0 <= args.window[0] < args.window[1]:
        parser.error(f"--window needs 0 <= FROM < TO, got {args.window}")
    load = [round(x, 2) for x in os.getloadavg()]

    arch = reference_tube() if args.scenario == "tube" else AorticArch.generate(args.arch, args.seed)
    t0 = time.perf_counter()
    sim = Simulation(WireSpec.jtip_paper(), arch.lumen_mesh(), arch.insertion_point, arch.insertion_direction,
                     substeps=args.substeps, step_tolerance=args.step_tolerance,
                     snap_damping_rate=args.snap_damping_rate, max_insertion_force=args.max_insertion_force,
                     lazy_field=args.field == "lazy", curvature_range=args.curvature_range)
    setup = time.perf_counter() - t0
    if args.window[1] > sim.total_length:
        parser.error(f"--window TO {args.window[1]} mm is beyond the wire's length {sim.total_length:.1f} mm")
    results = run_tube(sim, args) if args.scenario == "tube" else run_arch(sim, args)
    figures = {
        "scenario": args.scenario,
        **({"arch": args.arch, "seed": args.seed} if args.scenario == "arch" else {}),
        "field": args.field,
        "load_average_at_start": load,
        "cores": os.cpu_count(),
        "substeps": args.substeps,
        "snap_damping_rate": args.snap_damping_rate,
        "max_insertion_force": args.max_insertion_force,
        "curvature_range_mm": args.curvature_range,
        "step_tolerance": args.step_tolerance,
        "setup_seconds": round(setup, 2),
        **results,
    }
    out = write_result("step_timing" + ("_tube" if args.scenario == "tube" else ""), figures, args.out)
    print(json.dumps(figures))
    print(f"wrote {out}", file=sys.stderr)


if __name__ == "__main__":
    main()
