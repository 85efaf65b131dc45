"""How many targets the privileged experts reach, and with what push, per insertion model.

The experts (``endoarch.control.ExpertController``, the rules; ``LookaheadExpert``, the rules
plus short manoeuvres tried on the simulation where they get stuck) run one episode per type I
arch seed at scale 1 (env seed = arch seed, so each seed has its own target drawn uniformly
along the supra-aortic branches) under each configuration:

- ``hand 2 N``: ``max_insertion_force=2``: the push at the insertion point is limited to 2 N
  (the wire slips in the hand beyond it), the scripted expert;
- ``kinematic``: the env's default, the insertion driven with whatever force it takes, as the
  reference simulator (SOFA's interventional controller) does; the scripted expert;
- ``kinematic, push through``: the same, with the scripted expert's jam retreat off
  (``jam_steps=1000``) and a longer patience (``stuck_steps=30``);
- ``kinematic, look-ahead``: the same env, the look-ahead expert (the eval sets' selector);
- ``hand 2 N, look-ahead``: the look-ahead expert under the 2 N limit.

Reports per configuration the targets reached (per target branch) within the episode and
within the eval sets' 143-step budget, the steps they took, and the largest push at the
insertion point and total wall force of each episode: the safety figures the paper could not
report. Ends with one JSON line of the figures.

    python bench/expert_reach.py                    # seeds 0-19, 200 steps, 2 processes
    python bench/expert_reach.py --seeds 20 40 --configs "kinematic, look-ahead"
"""

from __future__ import annotations

import argparse
import json
import time
from collections import Counter
from multiprocessing import Pool

HAND = {"max_insertion_force": 2.0}
CONFIGS = {  # name: (env keywords, expert class, expert keywords)
    "hand 2 N": (HAND, "ExpertController", {}),
    "kinematic": ({}, "ExpertController", {}),
    "kinematic, push through": ({}, "ExpertController", {"jam_steps": 1000, "stuck_steps": 30}),
    "kinematic, look-ahead": ({}, "LookaheadExpert", {}),
    "hand 2 N, look-ahead": (HAND, "LookaheadExpert", {}),
}
BUDGET = 143  # the eval sets' step budget (19 s)


def episode(job: tuple) -> dict:
    from endoarch import control
    from endoarch.envs import AorticArchNav

    name, seed, steps, cache_dir, substeps = job
    env_kw, expert, expert_kw = CONFIGS[name]
    sim_options = {"substeps": substeps} if substeps else None
    env = AorticArchNav(arch_types=["I"], seeds=[seed], width_scale=1.0, height_scale=1.0, mode="eval",
                        max_episode_steps=steps, cache_dir=cache_dir, sim_options=sim_options, **env_kw)
    ctrl = getattr(control, expert)(**expert_kw)
    t0 = time.perf_counter()
    info = control.run_expert_episode(env, seed, controller=ctrl)
    push = info["max_push"]
    return dict(config=name, seed=seed, branch=info["target_branch"], success=bool(info["success"]),
                steps=info["steps"], path_length=round(info["path_length"], 1), max_push=round(push, 2),
                max_wall_force=round(info["max_contact_force"], 2), sim_error=info.get("sim_error"),
                searches=getattr(ctrl, "searches", 0), seconds=round(time.perf_counter() - t0, 1))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, nargs=2, default=[0, 20], metavar=("FIRST", "END"))
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--configs", nargs="+", default=list(CONFIGS), choices=list(CONFIGS))
    ap.add_argument("--cache-dir", default=None, help="mesh cache (default: the anatomy package's)")
    ap.add_argument("--substeps", type=int, default=None, help="per control step (default: the Simulation's)")
    args = ap.parse_args()
    seeds = list(range(*args.seeds))
    results = {}
    t0 = time.perf_counter()
    with Pool(args.workers) as pool:
        for name in args.configs:
            rows = pool.map(episode, [(name, s, args.steps, args.cache_dir, args.substeps) for s in seeds])
            reached = [r for r in rows if r["success"]]
            in_budget = sum(r["steps"] <= BUDGET for r in reached)
            per_branch = {b: f"{sum(r['success'] for r in rows if r['branch'] == b)}/{n}"
                          for b, n in sorted(Counter(r["branch"] for r in rows).items())}
            results[name] = dict(
                reached=len(reached), reached_within_143=in_budget, episodes=len(rows), per_branch=per_branch,
                steps_reached=[r["steps"] for r in reached],
                max_push_reached=[r["max_push"] for r in reached],
                max_wall_force_reached=[r["max_wall_force"] for r in reached],
                sim_errors=sum(r["sim_error"] is not None for r in rows), episodes_detail=rows)
            res = results[name]
            print(f"{name:>24}: {res['reached']}/{res['episodes']} reached ({per_branch}), "
                  f"{in_budget} within {BUDGET} steps; "
                  f"push of the reached episodes {min(res['max_push_reached'], default=0):.1f}-"
                  f"{max(res['max_push_reached'], default=0):.1f} N, wall force "
                  f"{min(res['max_wall_force_reached'], default=0):.1f}-"
                  f"{max(res['max_wall_force_reached'], default=0):.1f} N; sim errors {res['sim_errors']}; "
                  f"{sum(r['seconds'] for r in rows) / len(rows):.0f} s per episode; "
                  f"{time.perf_counter() - t0:.0f} s so far", flush=True)
    print(json.dumps({"benchmark": "expert_reach", "arch_type": "I", "seeds": args.seeds, "steps": args.steps,
                      "substeps": args.substeps,
                      "results": results}))


if __name__ == "__main__":
    main()
