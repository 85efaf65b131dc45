"""Re-record the knife-edge scenarios of recorded_scenarios.py after a core change.

    PYTHONPATH=python python tests/python/record_scenarios.py [--max-seed 60]

Checks the recorded constants first; for each that no longer reproduces, tries seeds in order
and prints the first that does, as the line to paste into recorded_scenarios.py.
"""

from __future__ import annotations

import argparse

import recorded_scenarios as rs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--max-seed", type=int, default=60)
    args = ap.parse_args()

    if rs.starved_push_reproduces(**rs.STARVED_PUSH):
        print(f"STARVED_PUSH {rs.STARVED_PUSH} still reproduces")
    else:
        found = False
        for iterations in (4, 3, 5, 6):
            for seed in range(args.max_seed):
                found = rs.starved_push_reproduces(seed, iterations)
                print(f"  starved push seed {seed}, {iterations} iterations: {'yes' if found else 'no'}", flush=True)
                if found:
                    print(f'STARVED_PUSH = {{"seed": {seed}, "max_newton_iterations": {iterations}}}')
                    break
            if found:
                break

    step = rs.twisted_push_reproduces(rs.TWISTED_PUSH["seed"])
    if step == rs.TWISTED_PUSH["fail_step"]:
        print(f"TWISTED_PUSH {rs.TWISTED_PUSH} still reproduces")
    else:
        for seed in range(args.max_seed):
            step = rs.twisted_push_reproduces(seed)
            print(f"  twisted push seed {seed}: {'fails at step ' + str(step) if step else 'no'}", flush=True)
            if step:
                print(f'TWISTED_PUSH = {{"seed": {seed}, "fail_step": {step}}}')
                break

    if rs.push_limit_reproduces(rs.PUSH_LIMIT_LCCA["arch_seed"]):
        print(f"PUSH_LIMIT_LCCA {rs.PUSH_LIMIT_LCCA} still reproduces")
    else:
        for seed in range(args.max_seed):
            ok = rs.push_limit_reproduces(seed)
            print(f"  push limit arch seed {seed}: {'yes' if ok else 'no'}", flush=True)
            if ok:
                print(f'PUSH_LIMIT_LCCA = {{"arch_seed": {seed}}}')
                break


if __name__ == "__main__":
    main()
