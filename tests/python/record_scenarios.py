"""Re-record the knife-edge scenarios of recorded_scenarios.py after a core change.

    PYTHONPATH=python python tests/python/record_scenarios.py [--max-seed 200]

Checks the recorded constants first; for each that no longer reproduces, tries seeds in order
and prints the first that does, as the line to paste into recorded_scenarios.py.
"""

from __future__ import annotations

import argparse
import json

import recorded_scenarios as rs


def search(name: str, recorded: dict, candidates, check) -> None:
    """check(**case) returns the case's recorded outcome (a dict merged into it) or None; the
    recorded case is tried first, then the candidates in order."""
    outcome = check(**{k: v for k, v in recorded.items() if k in candidates[0]})
    if outcome is not None and {**recorded, **outcome} == recorded:
        print(f"{name} {recorded} still reproduces")
        return
    for case in candidates:
        outcome = check(**case)
        print(f"  {name} {case}: {outcome if outcome is not None else 'no'}", flush=True)
        if outcome is not None:
            print(f"{name} = {json.dumps({**case, **outcome})}")
            return
    print(f"{name}: no candidate reproduces; widen the search")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--max-seed", type=int, default=200)
    args = ap.parse_args()
    seeds = range(args.max_seed)
    search("STARVED_PUSH", rs.STARVED_PUSH,
           [{"seed": s, "max_newton_iterations": n} for n in (2, 4, 3, 5, 6) for s in seeds],
           lambda **case: {} if rs.starved_push_reproduces(**case) else None)

    def twisted(seed):
        step = rs.twisted_push_reproduces(seed)
        return {"fail_step": step} if step else None
    search("TWISTED_PUSH", rs.TWISTED_PUSH, [{"seed": s} for s in seeds], twisted)
    search("PUSH_LIMIT_LCCA", rs.PUSH_LIMIT_LCCA, [{"arch_seed": s} for s in seeds],
           lambda **case: {} if rs.push_limit_reproduces(**case) else None)


if __name__ == "__main__":
    main()
