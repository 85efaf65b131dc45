"""What the environment adds to the simulation step, measured on identical simulation work.

    python bench/env_timing.py [--steps 600] [--repeats 3] [--seed 0] [--out bench/results/env_timing.json]

One type I arch (seed 0), eval-mode episodes (up to 450 steps), kinematic insertion (the env's
defaults), a fixed sequence of random commands biased forward so that the wire goes deep.
Episodes end early, at the target or at an open vessel end, and the next one starts shallow
again: cheap steps. A bare simulation fed only the commands would never reset and would spend
its steps deep in the arch, which is more work per step; comparing the two would credit the
environment with negative cost. So:

1. a recording run of the env (untimed; it also builds the lazy distance field's bricks that
   the sequence needs, so no timed pass pays for them) notes after which steps an episode ended
   and the start rotation of every episode;
2. timed passes, alternating env and bare: the env pass is ``env.step`` / ``env.reset``; the
   bare pass replays the same work on the env's own ``Simulation`` (same vessel, same options):
   ``sim.reset(0, rotation)`` at every recorded episode start and ``sim.step`` with the scaled
   command, a SimulationError ending the step as in the env;
3. every pass hashes the wire's node positions after each step (sha256 of the float64 bytes);
   the bench fails unless all passes give the recording's hash, so both sides provably did
   the same simulation work.

The overhead is then the env's time minus the bare simulation's time for the same steps
(>= 0 up to timing noise). Both clocks are read around every step: the CPU time of the process
(the headline: it leaves out the time spent waiting for a core, which on a busy machine is most
of the wall time; the median pass of each side) and the wall time (each step's fastest pass,
since waiting only adds time, and the median pass as run). Steps and resets are timed apart. An instrumented env pass (not part of the ratio; each part's time excludes the parts
inside it) splits the step into the simulation, the tracking points, the path length along the
centerline (the reward), the contact force sum, the wire and tip positions read, the success
and vessel-end checks, the action's check, the observation vector, the info dict and the rest;
rendering is off in the timed env (render_mode None, as in training) and is timed on its own
per rgb_array frame.

Ends with one JSON line of the figures, also written to ``--out`` with the commit, the machine
and the load average at the start (the machine may be busy; the ratio comes from both sides
in the same run, interleaved). Target: the environment adds at most 20% to the bare step.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

import endoarch.envs.aortic_arch_nav as nav
from endoarch.anatomy import AorticArch
from endoarch.envs import AorticArchNav
from endoarch.sim import Simulation, SimulationError

sys.path.insert(0, str(Path(__file__).resolve().parent))
from provenance import write_result  # noqa: E402


def make_env(render_mode=None) -> AorticArchNav:
    return AorticArchNav(arch_types=["I"], seeds=[0], mode="eval", geometry_change_interval=10**6,
                         render_mode=render_mode)


def commands(steps: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    actions = rng.uniform(-1.0, 1.0, (steps, 2)).astype(np.float32)
    actions[:, 0] = 0.6 + 0.4 * actions[:, 0]  # translation in [0.2, 1]: mostly forward
    return actions


def record(env: AorticArchNav, actions: np.ndarray, seed: int) -> dict:
    """The env's episode boundaries, start rotations, how episodes ended and the positions' hash."""
    env.reset(seed=seed)
    rotations, ends, endings, inserted = [env.sim.rotation], [], {}, []
    digest = hashlib.sha256()
    for k, a in enumerate(actions):
        _, _, terminated, truncated, info = env.step(a)
        digest.update(np.ascontiguousarray(env.sim.wire_positions(), dtype=np.float64).tobytes())
        inserted.append(info["inserted_length"])
        if terminated or truncated:
            why = ("target" if terminated else "sim_error" if "sim_error" in info
                   else "vessel_end" if "vessel_end" in info else "step_limit")
            endings[why] = endings.get(why, 0) + 1
            ends.append(k)
            env.reset()
            rotations.append(env.sim.rotation)
    return {"ends": set(ends), "rotations": rotations, "endings": endings, "hash": digest.hexdigest(),
            "inserted": np.array(inserted)}


def _clocks() -> np.ndarray:
    """(wall, CPU time of this process) in s: the CPU time leaves out the time the process
    waited for a core, which on a busy machine dominates the wall time."""
    return np.array([time.perf_counter(), time.process_time()])


def env_pass(env: AorticArchNav, actions: np.ndarray, seed: int):
    """(steps (n, 2), resets (m, 2)) as (wall, CPU) seconds, and the positions hash."""
    env.reset(seed=seed)  # untimed: the seeded reset rebuilds the Simulation on the cached vessel
    steps, resets = np.empty((len(actions), 2)), []
    digest = hashlib.sha256()
    for k, a in enumerate(actions):
        t0 = _clocks()
        _, _, terminated, truncated, _ = env.step(a)
        steps[k] = _clocks() - t0
        digest.update(np.ascontiguousarray(env.sim.wire_positions(), dtype=np.float64).tobytes())
        if terminated or truncated:
            t0 = _clocks()
            env.reset()
            resets.append(_clocks() - t0)
    return steps, np.array(resets).reshape(-1, 2), digest.hexdigest()


def bare_pass(env: AorticArchNav, actions: np.ndarray, seed: int, rec: dict):
    env.reset(seed=seed)  # a fresh Simulation, built exactly as the env builds it
    sim: Simulation = env.sim
    limits = np.array([env.max_translation_speed, env.max_rotation_speed])
    duration = 1.0 / env.control_frequency
    steps, resets = np.empty((len(actions), 2)), []
    rotations = iter(rec["rotations"])
    sim.reset(0.0, next(rotations))  # what env.reset did already; repeated so every episode is alike
    digest = hashlib.sha256()
    for k, a in enumerate(actions):
        v, w = (a.astype(np.float64) * limits).tolist()  # the env's scaling of the command
        t0 = _clocks()
        try:
            sim.step(v, w, duration=duration)
        except SimulationError:
            pass  # the wire keeps the state of the step's start, as in the env
        steps[k] = _clocks() - t0
        digest.update(np.ascontiguousarray(sim.wire_positions(), dtype=np.float64).tobytes())
        if k in rec["ends"]:
            t0 = _clocks()
            sim.reset(0.0, next(rotations))
            resets.append(_clocks() - t0)
    return steps, np.array(resets).reshape(-1, 2), digest.hexdigest()


class _Timed:
    """Wraps an attribute (a function, method or property) so that calls add their CPU time to
    ``totals[label]``, less the time of wrapped calls inside them (each part counted once)."""

    _inner: list = []  # per active wrapped call, the time of the wrapped calls inside it

    def __init__(self, owner, name: str, totals: dict, label: str):
        self.owner, self.name = owner, name
        self.original = owner.__dict__[name] if isinstance(owner, type) else getattr(owner, name)
        original = self.original.fget if isinstance(self.original, property) else self.original

        inner = self._inner

        def timed(*args, **kwargs):
            inner.append(0.0)
            t0 = time.process_time()
            try:
                return original(*args, **kwargs)
            finally:
                dt = time.process_time() - t0
                totals[label] = totals.get(label, 0.0) + dt - inner.pop()
                if inner:
                    inner[-1] += dt

        setattr(owner, name, property(timed) if isinstance(self.original, property) else timed)

    def undo(self):
        setattr(self.owner, self.name, self.original)


def split_pass(actions: np.ndarray, seed: int) -> tuple[dict, float]:
    """CPU ms per step of each part of env.step (instrumented, so not part of the ratio), and
    of an rgb_array frame rendered after each step (outside the step)."""
    env = make_env(render_mode="rgb_array")
    env.reset(seed=seed)
    totals: dict = {}
    parts = [(Simulation, "step", "simulation"), (nav, "tracking_points", "tracking_points"),
             (AorticArch, "path_length", "path_length (reward)"), (Simulation, "contacts", "contact_force_sum"),
             (Simulation, "wire_positions", "wire_positions"), (Simulation, "tip_position", "tip_position"),
             (AorticArchNav, "reached", "success_check"),
             (AorticArchNav, "_vessel_end", "vessel_end_check"), (nav, "_action_array", "action_check"),
             (AorticArchNav, "_observation", "observation"), (AorticArchNav, "_info", "info")]
    parts = [p for p in parts if (p[1] in p[0].__dict__ if isinstance(p[0], type) else hasattr(p[0], p[1]))]
    patches = [_Timed(owner, name, totals, label) for owner, name, label in parts]
    step_total, render = 0.0, []
    try:
        for a in actions:
            t0 = time.process_time()
            _, _, terminated, truncated, _ = env.step(a)
            step_total += time.process_time() - t0
            t0 = time.process_time()
            env.render()
            render.append(time.process_time() - t0)
            if terminated or truncated:
                kept = dict(totals)  # a reset calls some of the same functions: count steps only
                env.reset()
                totals.clear()
                totals.update(kept)
    finally:
        for p in reversed(patches):
            p.undo()
    n = len(actions)
    out = {label: round(totals.get(label, 0.0) / n * 1e3, 4) for _, _, label in parts}
    out["rest"] = round(step_total / n * 1e3 - sum(out.values()), 4)
    out["env_step_total"] = round(step_total / n * 1e3, 4)
    return out, round(statistics.median(render) * 1e3, 3)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                 epilog="See the module docstring (python -m pydoc bench/env_timing.py) for the method.")
    ap.add_argument("--steps", type=int, default=600, help="control steps per pass (default 600)")
    ap.add_argument("--repeats", type=int, default=3, help="timed passes per side, alternating env and bare (default 3)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the env's first reset and of the commands")
    ap.add_argument("--no-split", action="store_true", help="skip the instrumented pass that splits the env step")
    ap.add_argument("--out", default=None, help="JSON output (default bench/results/env_timing.json)")
    args = ap.parse_args()
    if args.steps < 1 or args.repeats < 1:
        ap.error(f"--steps and --repeats must be >= 1, got {args.steps} and {args.repeats}")
    load = [round(x, 2) for x in os.getloadavg()]
    actions = commands(args.steps, args.seed)
    env = make_env()
    rec = record(env, actions, args.seed)

    env_steps, sim_steps, env_resets, sim_resets = [], [], [], []
    for r in range(args.repeats):
        for side in ("env", "bare"):
            steps, resets, h = (env_pass(env, actions, args.seed) if side == "env"
                                else bare_pass(env, actions, args.seed, rec))
            if h != rec["hash"]:
                sys.exit(f"pass {r} ({side}): the wire positions differ from the recording's "
                         f"({h[:16]} != {rec['hash'][:16]}): the two sides did not do the same work")
            (env_steps if side == "env" else sim_steps).append(steps)
            (env_resets if side == "env" else sim_resets).append(resets)
        print(f"repeat {r}: CPU env {env_steps[-1][:, 1].sum():.3f} s, bare {sim_steps[-1][:, 1].sum():.3f} s; "
              f"wall env {env_steps[-1][:, 0].sum():.3f} s, bare {sim_steps[-1][:, 0].sum():.3f} s", file=sys.stderr)

    n = args.steps
    env_all, sim_all = np.stack(env_steps), np.stack(sim_steps)  # (passes, steps, wall | CPU)

    def side_by_side(env_tot: float, sim_tot: float) -> dict:
        return {"env_ms_per_step": round(env_tot / n * 1e3, 4), "sim_ms_per_step": round(sim_tot / n * 1e3, 4),
                "overhead_ms_per_step": round((env_tot - sim_tot) / n * 1e3, 4),
                "overhead_fraction": round(env_tot / sim_tot - 1.0, 4)}

    cpu = side_by_side(statistics.median(env_all[:, :, 1].sum(axis=1)), statistics.median(sim_all[:, :, 1].sum(axis=1)))
    cpu["overhead_fraction_per_repeat"] = [round(float(e / s - 1.0), 4) for e, s in
                                           zip(env_all[:, :, 1].sum(axis=1), sim_all[:, :, 1].sum(axis=1))]
    # Wall time: preemption on a busy machine only adds time, so each step's fastest pass is the
    # least disturbed figure; the median pass's total is given as run.
    wall_fastest = side_by_side(env_all[:, :, 0].min(axis=0).sum(), sim_all[:, :, 0].min(axis=0).sum())
    wall_run = side_by_side(statistics.median(env_all[:, :, 0].sum(axis=1)),
                            statistics.median(sim_all[:, :, 0].sum(axis=1)))
    wall_run["overhead_fraction_per_repeat"] = [round(float(e / s - 1.0), 4) for e, s in
                                                zip(env_all[:, :, 0].sum(axis=1), sim_all[:, :, 0].sum(axis=1))]
    n_resets = len(rec["ends"])
    figures = {
        "method": "bare simulation replays the env's episode boundaries and start rotations on the env's "
                  "own Simulation; all passes give the same positions hash",
        "load_average_at_start": load,
        "steps": n,
        "repeats": args.repeats,
        "seed": args.seed,
        "episodes": n_resets + 1,
        "episode_endings": rec["endings"],
        "inserted_mm": {"mean": round(float(rec["inserted"].mean()), 1),
                        "max": round(float(rec["inserted"].max()), 1)},
        "positions_sha256": rec["hash"],
        "clock": "CPU time of the process (time.process_time) unless named wall",
        # CPU time per step, the median pass of each side
        "env_steps_per_second": round(1e3 / cpu["env_ms_per_step"], 1),
        "sim_steps_per_second": round(1e3 / cpu["sim_ms_per_step"], 1),
        **cpu,
        "wall_fastest_pass_per_step": wall_fastest,
        "wall_as_run": wall_run,
    }
    if n_resets:
        for key, resets in (("env_ms_per_reset", env_resets), ("sim_ms_per_reset", sim_resets)):
            figures[key] = round(statistics.median(float(np.median(r[:, 1])) for r in resets) * 1e3, 4)
    if not args.no_split:
        split, render_ms = split_pass(actions, args.seed)
        figures["split_ms_per_step"] = split
        figures["render_rgb_array_ms_per_frame"] = render_ms
    out = write_result("env_timing", figures, args.out)
    print(json.dumps(figures))
    print(f"wrote {out}", file=sys.stderr)


if __name__ == "__main__":
    main()
