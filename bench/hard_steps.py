"""The solver's slowest steps: the recorded hard steps of the soak, replayed and timed.

    python bench/hard_steps.py [--reps 3] [--set name=value ...] [--out bench/results/hard_steps.json]

The cases are tests/python/data/soak_cases.npz (recorded by tests/python/record_soak_cases.py):
control steps of bench/soak.py in which a wound-up wire needed the solver's fallbacks. Each
arch is meshed once; each case is restored and stepped once on a fresh distance field (cold:
the step builds the field's blocks it reads, as in the soak) and then --reps times on the built
field (warm: the solver and its wall queries alone). Reported per case and in total: the step
time cold and warm (median of the reps), Newton iterations, line-search backtracks, Hessian
regularisations, contact follows and bisections, and the blocks the cold step built. These
steps are the tail that the soak's p99.9 without field builds measures, so they are the bench
for work on it.

``--set name=value`` (repeatable) runs every case a second time with these simulation options
changed (the names of ``endoarch.sim.SimulationOptions``), side by side with the defaults, case
by case in alternating order. Ends with one JSON line of the totals. Never fails on its figures.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from provenance import write_result  # noqa: E402

CASES = Path(__file__).resolve().parents[1] / "tests" / "python" / "data" / "soak_cases.npz"
COUNTS = ("newton_iterations", "backtracks", "regularisations", "contact_follows", "bisections")


def load_cases(path: Path = CASES) -> list[tuple[dict, dict]]:
    """(case metadata, snapshot state arrays) of every recorded case."""
    data = np.load(path)
    cases = []
    for case in json.loads(str(data["meta"])):
        prefix = case["name"] + "."
        cases.append((case, {k[len(prefix):]: data[k] for k in data.files if k.startswith(prefix)}))
    return cases


def parse_value(text: str):
    """`true`/`false`, an int, a float, in that order."""
    if text.lower() in ("true", "false"):
        return text.lower() == "true"
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    raise ValueError(f"not a number or boolean: {text!r}")


def parse_changes(pairs: list[str]) -> dict:
    changes = {}
    for pair in pairs:
        name, sep, value = pair.partition("=")
        if not sep or not name:
            raise ValueError(f"--set takes name=value, got {pair!r}")
        changes[name.strip()] = parse_value(value.strip())
    return changes


def time_case(case: dict, state: dict, reps: int, changes: dict) -> dict:
    """One case on a fresh vessel (cold step), then `reps` warm steps from the same state."""
    from endoarch import _core
    from endoarch.anatomy import AorticArch
    from endoarch.sim import Simulation, SimulationError, VesselMesh, WireSpec

    arch = AorticArch.generate(**case["params"])
    vessel = VesselMesh.from_lumen_mesh(arch.lumen_mesh())
    snapshot = _core.SimulationSnapshot.from_state(state)
    v, w = case["command"]
    row = {"arch_index": case["arch_index"], "geometry_id": case["geometry_id"]}
    warm = []
    for rep in range(reps + 1):
        sim = Simulation(WireSpec.jtip_paper(), vessel, arch.insertion_point, arch.insertion_direction,
                         max_insertion_force=0.0, **changes)
        sim.restore(snapshot)
        field = vessel.distance_field()  # the simulation's own (cached per vessel)
        blocks = field.stats["blocks_built"]
        t = time.perf_counter()
        try:
            stats = sim.step(v, w)
        except SimulationError as exc:
            row["error"] = str(exc)[:200]
            return row
        seconds = time.perf_counter() - t
        if rep == 0:
            row["cold_ms"] = round(1e3 * seconds, 2)
            row["cold_blocks_built"] = field.stats["blocks_built"] - blocks
            row.update({name: int(stats[name]) for name in COUNTS})
        else:
            warm.append(seconds)
            if int(stats["newton_iterations"]) != row["newton_iterations"]:
                row["warm_differs"] = True  # the field's values do not depend on the order of reads
    row["warm_ms"] = round(1e3 * float(np.median(warm)), 2)
    return row


def totals(rows: list[dict]) -> dict:
    ok = [r for r in rows if "error" not in r]
    out = {"cases": len(rows), "errors": len(rows) - len(ok)}
    for key in ("cold_ms", "warm_ms", "cold_blocks_built") + COUNTS:
        out[key] = round(float(sum(r[key] for r in ok)), 2)
    iterations = max(1.0, out["newton_iterations"])
    out["warm_ms_per_iteration"] = round(out["warm_ms"] / iterations, 4)
    out["backtracks_per_iteration"] = round(out["backtracks"] / iterations, 2)
    out["regularisations_per_iteration"] = round(out["regularisations"] / iterations, 2)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=3, help="warm steps per case (the median is reported)")
    ap.add_argument("--set", dest="changes", action="append", default=[], metavar="NAME=VALUE",
                    help="also run every case with this simulation option changed (repeatable)")
    ap.add_argument("--out", default=None, help="JSON output (default bench/results/hard_steps.json)")
    args = ap.parse_args(argv)
    if args.reps < 1:
        ap.error("--reps must be >= 1")
    try:
        changes = parse_changes(args.changes)
        if changes:
            from endoarch.sim import SimulationOptions
            SimulationOptions().updated(**changes)  # a bad name or value fails here, before the cases
    except (TypeError, ValueError) as exc:
        ap.error(str(exc))

    variants = {"defaults": {}} | ({"changed": changes} if changes else {})
    rows = {name: [] for name in variants}
    cases = load_cases()
    for k, (case, state) in enumerate(cases):
        order = list(variants) if k % 2 == 0 else list(variants)[::-1]
        for name in order:
            rows[name].append(time_case(case, state, args.reps, variants[name]))
        line = " | ".join(f"{name}: {rows[name][-1].get('warm_ms', 'error')} ms warm" for name in variants)
        print(f"[hard_steps] {k + 1}/{len(cases)} arch {case['arch_index']}: {line}", file=sys.stderr, flush=True)
    figures = {"reps": args.reps, "cases_file": str(CASES.relative_to(CASES.parents[3]))}
    for name, change in variants.items():
        figures[name] = {"options": change, "totals": totals(rows[name]), "rows": rows[name]}
    out = write_result("hard_steps", figures, args.out)
    print(json.dumps({name: figures[name]["totals"] for name in variants}))
    print(f"written to {out}", file=sys.stderr)


if __name__ == "__main__":
    main()
