"""How often the simulation fails when the wire is pushed hard, and what the fallbacks cost.

Episodes of forward-biased random commands (translation uniform in [-0.3, 1] x the speed limit,
rotation uniform in [-1, 1] x the limit, a new command every control step) in generated type I
arches at scale 1, the way RL exploration drives the wire into the arch and its branches. Each
episode runs until a SimulationError or `--steps` control steps. Reports, per configuration, the
episodes that ended in a simulation error, the fallbacks used (snap-damped, held, stalled,
bisected substeps) and control steps per second. Ends with one JSON line of the figures.

    python bench/sim_robustness.py    # defaults, snap damping off, kinematic insertion (no force cap)
    python bench/sim_robustness.py --episodes 10 --steps 60
"""

from __future__ import annotations

import argparse
import json
import time
from collections import Counter

import numpy as np

from endoarch.anatomy import AorticArch
from endoarch.sim import CONTROL_PERIOD, Simulation, SimulationError, WireSpec


def run(arches, configs: dict, episodes: int, steps: int) -> dict:
    results = {}
    for name, options in configs.items():
        sims = [Simulation(WireSpec.jtip_paper(), a.lumen_mesh(), a.insertion_point,
                           a.insertion_direction, **options) for a in arches]
        errors, counts, n_steps, seconds = Counter(), Counter(), 0, 0.0
        failed = 0
        for ep in range(episodes):
            sim = sims[ep % len(sims)]
            sim.reset()
            rng = np.random.default_rng(ep)
            for _ in range(steps):
                v = rng.uniform(-0.3, 1.0) * 40.0
                w = rng.uniform(-1.0, 1.0) * 3.14
                t0 = time.perf_counter()
                try:
                    st = sim.step(v, w, CONTROL_PERIOD)
                except SimulationError as e:
                    seconds += time.perf_counter() - t0
                    failed += 1
                    errors[str(e).split(": ", 1)[-1].split(" (")[0]] += 1
                    break
                seconds += time.perf_counter() - t0
                n_steps += 1
                for key in ("damped_substeps", "held_substeps", "stalled_substeps", "bisections"):
                    counts[key] += st.get(key, 0)
        results[name] = {"episodes": episodes, "failed_episodes": failed, "errors": dict(errors),
                         "control_steps": n_steps, "steps_per_second": n_steps / seconds if seconds else 0.0,
                         **{k: int(v) for k, v in counts.items()}}
        r = results[name]
        print(f"{name:>16}: {failed}/{episodes} episodes ended in a simulation error; "
              f"{n_steps} steps at {r['steps_per_second']:.0f} steps/s; damped {r['damped_substeps']}, "
              f"held {r['held_substeps']}, stalled {r['stalled_substeps']}, bisections {r['bisections']}",
              flush=True)
        for msg, k in errors.items():
            print(f"{'':>18}{k} x {msg}")
    return results


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--episodes", type=int, default=30)
    ap.add_argument("--steps", type=int, default=120)
    ap.add_argument("--arch-seeds", type=int, nargs="+", default=[0, 1])
    ap.add_argument("--substeps", type=int, default=None, help="per control step (default: the Simulation's)")
    args = ap.parse_args()
    arches = [AorticArch.generate("I", seed=s, width_scale=1.0, height_scale=1.0, diameter_scale=0.75) for s in args.arch_seeds]
    configs = {"default": {}, "no snap damping": {"snap_damping_rate": 0.0},
               "kinematic push": {"max_insertion_force": 0.0}}
    if args.substeps is not None:
        configs = {name: {**options, "substeps": args.substeps} for name, options in configs.items()}
    results = run(arches, configs, args.episodes, args.steps)
    print(json.dumps({"benchmark": "sim_robustness", "episodes": args.episodes, "steps": args.steps,
                      "arch_seeds": args.arch_seeds, "substeps": args.substeps, "results": results}))


if __name__ == "__main__":
    main()
