"""Environment steps per second (observation, reward and path length included) against bare
simulation steps with the same actions on the same geometry, in one run. Ends with one JSON line.

Target (issue: environment): the environment adds at most 20% to the bare simulation step.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from endoarch.envs import AorticArchNav
from endoarch.sim import Simulation, SimulationError


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=300)
    args = parser.parse_args()

    env = AorticArchNav(arch_types=["I"], seeds=[0], mode="eval", geometry_change_interval=10**6)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1.0, 1.0, (args.steps, 2)).astype(np.float32)
    actions[:, 0] = 0.6 + 0.4 * actions[:, 0]  # mostly forward, so the wire goes deep

    env_time = 0.0
    for a in actions:
        t0 = time.perf_counter()
        _, _, terminated, truncated, _ = env.step(a)
        env_time += time.perf_counter() - t0
        if terminated or truncated:
            env.reset()

    arch = env.arch
    sim = Simulation(env.wire_spec, env.sim.vessel, arch.insertion_point, arch.insertion_direction,
                     friction=env.friction, max_insertion_force=env.max_insertion_force)
    sim_time = 0.0
    limits = np.array([env.max_translation_speed, env.max_rotation_speed])
    for a in actions:
        v, w = a * limits
        t0 = time.perf_counter()
        try:
            sim.step(float(v), float(w))
        except SimulationError:
            sim.reset()
        sim_time += time.perf_counter() - t0
    figures = {
        "cores": os.cpu_count(),
        "steps": args.steps,
        "env_steps_per_second": round(args.steps / env_time, 1),
        "sim_steps_per_second": round(args.steps / sim_time, 1),
        "env_ms_per_step": round(env_time / args.steps * 1e3, 3),
        "sim_ms_per_step": round(sim_time / args.steps * 1e3, 3),
        "overhead_fraction": round(env_time / sim_time - 1.0, 3),
    }
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
