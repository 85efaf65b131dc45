"""Records the soak's hard steps as regression cases: the state before each step, its command
and its arch, in tests/python/data/soak_cases.npz (read by test_sim_simulation.py).

    PYTHONPATH=python python tests/python/record_soak_cases.py

Each case is a control step of bench/soak.py (seed 0) that failed with a SimulationError in a
soak run with the options of its day: the first run bisected a failing substep down to 1/16
(``max_bisections=4``) and had no patient last try, the second bisected down to 1/64 and had
none either (``patient_iterations=0``). It replays that arch's episodes with the soak's own arch
generator and commands, and those options, up to the step, and keeps the snapshot before it. A
case is kept only if the step still fails from the recorded state with those options and passes
with the defaults.

The trajectories depend on the core as well: the cases replay only on the core they were
recorded with, the last one before contacts were held within 0.07 mm of the distance field
(check it out in a git worktree and build it there). With that change most of these steps pass
with the older options too; the test checks that each still fails without any fallback and
passes with the defaults.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "bench"))
from soak import arch_generator, command  # noqa: E402

from endoarch.anatomy import AorticArch, GeometryDistribution  # noqa: E402
from endoarch.sim import Simulation, SimulationError, VesselMesh, WireSpec  # noqa: E402

OUT = Path(__file__).resolve().parent / "data" / "soak_cases.npz"
SEED, EPISODE_STEPS = 0, 150
# The options of the soak runs that found the cases (each before the fix that gets them through).
FOUR_BISECTIONS = {"max_bisections": 4, "patient_iterations": 0}
NO_PATIENT_TRY = {"patient_iterations": 0}
# (arch index, episode, step, the soak's options) of soak steps that failed
CASES = [(41, 1, 128, FOUR_BISECTIONS), (318, 1, 141, FOUR_BISECTIONS), (322, 5, 147, FOUR_BISECTIONS),
         (557, 3, 131, FOUR_BISECTIONS), (716, 1, 110, FOUR_BISECTIONS),
         (44, 5, 135, NO_PATIENT_TRY), (68, 3, 125, NO_PATIENT_TRY), (676, 5, 141, NO_PATIENT_TRY),
         (715, 5, 127, NO_PATIENT_TRY), (742, 3, 133, NO_PATIENT_TRY)]
# Left out: (225, 1, 145), whose step passes without any fallback once contacts are held within
# 0.07 mm of the field.


def simulation(arch: AorticArch, vessel: VesselMesh, **options) -> Simulation:
    return Simulation(WireSpec.jtip_paper(), vessel, arch.insertion_point, arch.insertion_direction,
                      max_insertion_force=0.0, **options)


def replay(index: int, episode: int, step: int, options: dict):
    """(arch parameters, arch, vessel, the snapshot before the step, its command) on the
    trajectory of a soak run with these simulation options."""
    rng = arch_generator(SEED, index)
    params = GeometryDistribution.paper().sample_params(rng)
    arch = AorticArch.generate(**params)
    vessel = VesselMesh.from_lumen_mesh(arch.lumen_mesh())
    sim = simulation(arch, vessel, **options)  # the soak's trajectory
    for ep in range(episode + 1):
        sim.reset()
        for k in range(EPISODE_STEPS):
            v, w = command(rng, ep % 2 == 1)
            if (ep, k) == (episode, step):
                return params, arch, vessel, sim.snapshot(), (v, w)
            sim.step(v, w)
    raise AssertionError("unreachable")


def main() -> None:
    arrays, meta = {}, []
    for index, episode, step, options in CASES:
        params, arch, vessel, snap, (v, w) = replay(index, episode, step, options)
        old = simulation(arch, vessel, **options)
        old.restore(snap)
        try:
            old.step(v, w)
            print(f"arch {index}: the step passes with {options} now; not kept")
            continue
        except SimulationError:
            pass
        new = simulation(arch, vessel)
        new.restore(snap)
        try:
            new.step(v, w)
        except SimulationError as exc:
            print(f"arch {index}: the step fails with the defaults too ({exc}); not kept")
            continue
        name = f"c{len(meta)}"
        for key, value in snap.state().items():
            arrays[f"{name}.{key}"] = value
        meta.append({"name": name, "arch_index": index, "episode": episode, "step": step, "params": params,
                     "command": [v, w], "geometry_id": arch.geometry_id, "fails_with": options})
        print(f"arch {index} ({arch.geometry_id}) episode {episode} step {step}: kept")
    OUT.parent.mkdir(exist_ok=True)
    np.savez_compressed(OUT, meta=np.array(json.dumps(meta)), **arrays)
    print(f"wrote {len(meta)} cases to {OUT} ({OUT.stat().st_size / 1024:.0f} KB)")


if __name__ == "__main__":
    main()
