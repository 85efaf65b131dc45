"""Recorded knife-edge scenarios of the simulation tests, and the search that re-records them.

Some tests need a step that fails without a fallback (hold_when_stuck, snap damping) or a target
that only a hard push reaches. No closed form gives such a case: it is found by running seeded
commands, and any change to the core that makes the physics more robust can get the recorded
step through. The tests then fail with a message that says so; refresh the constants below with

    PYTHONPATH=python python tests/python/record_scenarios.py

which runs the same scenario functions as the tests over candidate seeds and prints the first
that reproduces each case.
"""

from __future__ import annotations

import numpy as np

from endoarch.control import ExpertController, run_expert_episode
from endoarch.envs import AorticArchNav

# Recorded by tests/python/record_scenarios.py on an AMD EPYC (AVX2); a change that moves the
# physics by even an ulp can make a knife-edge case pass, and record_scenarios.py then finds new
# constants.
STARVED_PUSH = {"seed": 0, "max_newton_iterations": 2}  # run_starved_push
TWISTED_PUSH = {"seed": 15, "fail_step": 81}      # run_twisted_push
PUSH_LIMIT_LCCA = {"arch_seed": 9}                # run_push_limit


class StatSum:
    """Sums one entry of the statistics the env's simulation steps return (wraps sim.step)."""

    def __init__(self, env, key):
        self.total = 0
        step = env.unwrapped.sim.step

        def counting(*args, **kwargs):
            stats = step(*args, **kwargs)
            self.total += stats[key]
            return stats
        env.unwrapped.sim.step = counting


def run_starved_push(seed: int, hold: bool, max_newton_iterations: int, steps: int = 30):
    """The J-tip pushed (40 mm/s x U(0.3, 1)) and twisted (3.14 rad/s x U(-1, 1), default_rng(seed))
    into a type I arch (seed 1) with the Newton solve starved to a few iterations, and snap damping
    and the patient last try off; returns (control steps completed, held substeps, error message or "")."""
    from endoarch.anatomy import AorticArch
    from endoarch.sim import Simulation, SimulationError, WireSpec

    arch = AorticArch.generate("I", 1)
    sim = Simulation(WireSpec.jtip_paper(), arch.lumen_mesh(), arch.insertion_point, arch.insertion_direction,
                     max_iterations=max_newton_iterations, hold_when_stuck=hold, snap_damping_rate=0.0,
                     patient_iterations=0)
    rng = np.random.default_rng(seed)
    held = 0
    for k in range(steps):
        try:
            held += sim.step(40.0 * rng.uniform(0.3, 1.0), 3.14 * rng.uniform(-1, 1))["held_substeps"]
        except SimulationError as exc:
            return k, held, str(exc)
    return steps, held, ""


def twist_and_push_commands(seed: int, n: int):
    """Random command runs (1-7 repeats each) of a push at full, 60% or no speed with a twist:
    a wire twisted while pushed into the arch, the load under which a J-tip whips round."""
    rng = np.random.default_rng(seed)
    commands = []
    while len(commands) < n:
        repeats = int(rng.integers(1, 8))
        commands += [np.array([rng.choice([1.0, 0.6, 0.0]), rng.uniform(-1, 1)])] * repeats
    return commands[:n]


def run_twisted_push(seed: int, n: int, snap_damping_rate: float):
    """Type I arch seed 4 at scale 1, env seed 4, the 2 N hand limit, twist_and_push_commands(seed,
    n), the patient last try off; returns (final info, damped substeps)."""
    env = AorticArchNav(arch_types=["I"], seeds=[4], width_scale=1.0, height_scale=1.0, mode="eval",
                        max_insertion_force=2.0, max_episode_steps=n,
                        sim_options={"snap_damping_rate": snap_damping_rate, "patient_iterations": 0})
    env.reset(seed=4)
    damped = StatSum(env, "damped_substeps")
    info = {}
    for a in twist_and_push_commands(seed, n):
        _, _, term, trunc, info = env.step(a)
        if term or trunc:
            break
    return info, damped.total


def run_push_limit(arch_seed: int, max_insertion_force: float, cache_dir=None):
    """The scripted expert pushing through (no jam or stuck fallbacks) towards the target of a
    type I arch at scale 1 (episode seed = arch seed); returns the episode's info."""
    env = AorticArchNav(arch_types=["I"], seeds=[arch_seed], width_scale=1.0, height_scale=1.0, mode="eval",
                        cache_dir=cache_dir, max_insertion_force=max_insertion_force)
    info = run_expert_episode(env, arch_seed, max_steps=200,
                              controller=ExpertController(jam_steps=1000, stuck_steps=30))
    assert env.unwrapped.sim.max_insertion_force == max_insertion_force
    return info


def starved_push_reproduces(seed: int, max_newton_iterations: int) -> bool:
    """The case holds: without the hold a step fails within the first 10, with it all 30 steps
    complete with held substeps."""
    steps, _, _ = run_starved_push(seed, False, max_newton_iterations)
    if steps >= 10:
        return False
    steps, held, _ = run_starved_push(seed, True, max_newton_iterations)
    return steps == 30 and held > 0


def twisted_push_reproduces(seed: int, n: int = 100):
    """The fail step if the case holds (a point through the wall without snap damping; with it,
    the same commands pass that step with damped substeps)."""
    info, _ = run_twisted_push(seed, n, 0.0)
    if "through the vessel wall" not in info.get("sim_error", ""):
        return None
    step = info["steps"]
    info, damped = run_twisted_push(seed, step, 1e4)
    return step if "sim_error" not in info and info["steps"] == step and damped > 0 else None


def push_limit_reproduces(arch_seed: int) -> bool:
    """The case holds: the target is in the lcca, the 2 N hand limit stops short (push < 3 N),
    and the kinematic insertion reaches it with a push above 5 N."""
    hand = run_push_limit(arch_seed, 2.0)
    if hand["success"] or hand["max_push"] >= 3.0:
        return False
    kin = run_push_limit(arch_seed, 0.0)
    return bool(kin["success"] and kin["target_branch"] == "lcca" and kin["max_push"] > 5.0)
