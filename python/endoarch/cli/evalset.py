"""endoarch-evalset: make an evaluation set of reachable geometry/target combinations.

Draws combinations from a geometry distribution (default: the paper's training distribution,
six arch types, all seeds, width/height scale 0.7-1.3, diameter scale 0.75) with a seeded
generator and keeps those the privileged expert reaches within --max-steps control steps
(143 = 19 s at 7.5 Hz; the paper kept 76.3 % of random combinations). The expert: --expert
lookahead (default; the scripted expert that tries short manoeuvres on the simulation where it
gets stuck, 1-5 s per draw on one core) or scripted (the rules alone, under a second).
Example:

    endoarch-evalset --n 1000 --workers 8 --out evalset.json
    endoarch-evalset --n 200 --arch-types I --seeds 0 1 2 3 --width-scale 1 1 --height-scale 1 1 \\
        --diameter-scale 1 --out typeI.json
"""

from __future__ import annotations

import argparse
import sys
import time


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {v}")
    return v


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="endoarch-evalset", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--n", type=_positive_int, default=1000, help="entries to keep (default 1000)")
    p.add_argument("--out", default="evalset.json", help="output JSON (default evalset.json)")
    p.add_argument("--arch-types", nargs="+", default=None, metavar="TYPE",
                   help="arch types to draw from (default the paper's: I II IV V VI VII)")
    p.add_argument("--seeds", nargs="+", type=int, default=None, metavar="SEED",
                   help="arch seeds to draw from (default: all)")
    p.add_argument("--width-scale", nargs=2, type=float, default=None, metavar=("LO", "HI"))
    p.add_argument("--height-scale", nargs=2, type=float, default=None, metavar=("LO", "HI"))
    p.add_argument("--diameter-scale", type=float, default=None,
                   help="vessel diameter scale (default 0.75, the paper's)")
    p.add_argument("--target-branches", nargs="+", default=None, metavar="BRANCH",
                   help="restrict targets to these branches (e.g. lcca bct)")
    p.add_argument("--seed", type=int, default=0, help="seed of the drawing generator (default 0)")
    p.add_argument("--max-steps", type=_positive_int, default=143,
                   help="control steps the expert may take (default 143 = 19 s)")
    p.add_argument("--max-draws", type=_positive_int, default=None,
                   help="stop after this many draws (default 20 x n)")
    p.add_argument("--max-insertion-force", type=float, default=None, metavar="N",
                   help="the env's push limit (default 0 = kinematic insertion, as the reference; "
                        "2 = a hand's push)")
    p.add_argument("--expert", choices=["lookahead", "scripted"], default="lookahead",
                   help="the selecting expert (default lookahead)")
    p.add_argument("--push-through", action="store_true",
                   help="the scripted expert pushes through jams (jam_steps=1000, stuck_steps=30), as "
                        "the lookahead expert does by default")
    p.add_argument("--workers", type=_positive_int, default=1,
                   help="processes running the episodes (default 1; the set does not depend on it)")
    p.add_argument("--cache-dir", default=None, help="mesh cache directory")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    from endoarch.anatomy import GeometryDistribution
    from endoarch.control.evalset import make_evalset

    d = GeometryDistribution.paper().to_dict()
    for key, value in (("arch_types", args.arch_types), ("seeds", args.seeds),
                       ("width_scale", args.width_scale), ("height_scale", args.height_scale),
                       ("diameter_scale", args.diameter_scale)):
        if value is not None:
            d[key] = value
    try:
        dist = GeometryDistribution.from_dict(d)
    except ValueError as e:
        print(f"endoarch-evalset: {e}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    env_kwargs = {} if args.max_insertion_force is None else {"max_insertion_force": args.max_insertion_force}
    if args.push_through and args.expert != "scripted":
        print("endoarch-evalset: --push-through goes with --expert scripted (the lookahead expert "
              "pushes through jams already)", file=sys.stderr)
        return 2
    expert_kwargs = {"jam_steps": 1000, "stuck_steps": 30} if args.push_through else {}
    try:
        es = make_evalset(dist, args.n, args.seed, max_steps=args.max_steps, progress=not args.quiet,
                          max_draws=args.max_draws, target_branches=args.target_branches,
                          env_kwargs=env_kwargs, expert=args.expert, expert_kwargs=expert_kwargs,
                          workers=args.workers, cache_dir=args.cache_dir)
    except ValueError as e:
        print(f"endoarch-evalset: {e}", file=sys.stderr)
        return 2
    es.save(args.out)
    m = es.metadata
    by_branch: dict[str, int] = {}
    for e in es:
        by_branch[e.target_branch] = by_branch.get(e.target_branch, 0) + 1
    print(f"wrote {args.out}: {m['kept']} entries ({', '.join(f'{k} {v}' for k, v in sorted(by_branch.items()))})")
    print(f"fraction kept: {m['kept']}/{m['drawn']} = {m['fraction_kept']:.3f} "
          f"({args.expert} expert within {args.max_steps} steps; the paper kept 0.763) in {time.perf_counter() - t0:.0f} s")
    if m["kept"] < args.n:
        print(f"endoarch-evalset: only {m['kept']} of {args.n} kept after {m['drawn']} draws "
              f"(raise --max-draws)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
