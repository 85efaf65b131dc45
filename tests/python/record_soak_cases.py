"""Records the soak's hard steps as regression cases: the state before each step, its command
and its arch, in tests/python/data/soak_cases.npz (read by test_sim_simulation.py).

    PYTHONPATH=python python tests/python/record_soak_cases.py

Each case is a control step of bench/soak.py (seed 0) that failed with a SimulationError when
the solver bisected a failing substep down to 1/16 (``max_bisections=4``): it replays that
arch's episodes with the soak's own arch generator and commands, and that setting, up to the
step, and keeps the snapshot before it. A case is kept only if the step fails from the recorded
state with that setting, so that the test shows the default getting through a step that four
levels cannot.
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
# (arch index, episode, step) of soak steps that fail at four bisection levels
CASES = [(41, 1, 128), (318, 1, 141), (322, 5, 147), (557, 3, 131), (716, 1, 110)]
OLD_MAX_BISECTIONS = 4


def simulation(arch: AorticArch, vessel: VesselMesh, **options) -> Simulation:
    return Simulation(WireSpec.jtip_paper(), vessel, arch.insertion_point, arch.insertion_direction,
                      max_insertion_force=0.0, **options)


def replay(index: int, episode: int, step: int):
    """(arch parameters, arch, vessel, the snapshot before the step, its command)."""
    rng = arch_generator(SEED, index)
    params = GeometryDistribution.paper().sample_params(rng)
    arch = AorticArch.generate(**params)
    vessel = VesselMesh.from_lumen_mesh(arch.lumen_mesh())
    sim = simulation(arch, vessel, max_bisections=OLD_MAX_BISECTIONS)  # the soak's trajectory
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
    for index, episode, step in CASES:
        params, arch, vessel, snap, (v, w) = replay(index, episode, step)
        old = simulation(arch, vessel, max_bisections=OLD_MAX_BISECTIONS)
        old.restore(snap)
        try:
            old.step(v, w)
            print(f"arch {index}: the step passes with max_bisections={OLD_MAX_BISECTIONS} now; not kept")
            continue
        except SimulationError:
            pass
        name = f"c{len(meta)}"
        for key, value in snap.state().items():
            arrays[f"{name}.{key}"] = value
        meta.append({"name": name, "arch_index": index, "episode": episode, "step": step, "params": params,
                     "command": [v, w], "geometry_id": arch.geometry_id})
        print(f"arch {index} ({arch.geometry_id}) episode {episode} step {step}: kept")
    OUT.parent.mkdir(exist_ok=True)
    np.savez_compressed(OUT, meta=np.array(json.dumps(meta)), **arrays)
    print(f"wrote {len(meta)} cases to {OUT} ({OUT.stat().st_size / 1024:.0f} KB)")


if __name__ == "__main__":
    main()
