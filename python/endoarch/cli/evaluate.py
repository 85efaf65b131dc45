"""endoarch-eval: evaluate a trained controller on a fixed evaluation set.

    endoarch-eval runs/quick-.../best.pt                      # the run's own evaluation episodes
    endoarch-eval best.pt --evalset evalset.json --baselines random expert lookahead
    endoarch-eval best.pt --episodes 200 --eval-max-steps 450 --out results/
    endoarch-eval best.pt --backend ray --workers 8 --ray-address auto   # spread over a Ray cluster

Prints a results table (overall and per target branch, like the paper's patient result),
writes ``results.json``, ``eval_episodes.csv`` (one row per episode and controller) and
``trajectories.png`` (example tip trajectories in the LAO view, like the paper's Fig. 6) into
``--out`` (default: the checkpoint's directory). With ``--backend ray`` the episodes are spread
over Ray actors (``pip install 'endoarch[ray]'``); every episode is deterministic, so the
results are those of the serial run.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import sys
from pathlib import Path

#: the per-episode record fields written to eval_episodes.csv (those of evaluation.eval_episode)
EPISODE_COLUMNS = ("index", "success", "return", "steps", "target_branch", "geometry_id", "average_translation_speed",
                   "trajectory_length", "path_ratio", "max_contact_force", "mean_contact_force", "sim_error")


def _expert_factory(name: str = "ExpertController"):
    try:
        from endoarch import control
        cls = getattr(control, name)
    except (ImportError, AttributeError) as e:
        raise SystemExit(f"endoarch-eval: the expert controller is not available ({e})")
    # Built with its env, the expert has the controller interface: reset(), act(obs).
    return lambda env: cls(env)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="endoarch-eval", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("checkpoint", help="best.pt / last.pt or a run directory")
    p.add_argument("--evalset", default=None, help="an eval-set JSON (endoarch-evalset); default: the "
                                                   "run's seeded evaluation episodes")
    p.add_argument("--episodes", type=int, default=None, help="episodes (default: the run's eval_episodes "
                                                              "or the whole eval set)")
    p.add_argument("--eval-max-steps", type=int, default=None, help="episode length (default: the run's)")
    p.add_argument("--baselines", nargs="*", default=[], choices=["random", "forward", "expert", "lookahead"],
                   help="also evaluate these controllers on the same episodes (forward: full insertion "
                        "speed without rotation; expert: the scripted "
                        "privileged expert; lookahead: it with manoeuvres tried on the simulation, "
                        "the eval sets' selector, ~30 s per episode)")
    p.add_argument("--out", default=None, help="output directory (default: next to the checkpoint)")
    p.add_argument("--trajectories", type=int, default=6, help="example trajectories in the PNG")
    p.add_argument("--backend", choices=["serial", "ray"], default="serial",
                   help="serial: the episodes one after the other in this process; ray: spread over "
                        "--workers Ray actors")
    p.add_argument("--workers", type=int, default=None,
                   help="Ray actors with --backend ray (default: this machine's cores)")
    p.add_argument("--ray-address", default=None,
                   help="the Ray cluster with --backend ray: unset starts a local Ray; 'auto' joins the "
                        "cluster `ray start` joined here; ray://HOST:PORT or HOST:PORT a remote one")
    args = p.parse_args(argv)

    from endoarch.rl import load_policy
    from endoarch.rl.evaluation import ForwardController, RandomController, evaluate, format_table
    from endoarch.rl.plots import plot_trajectories

    ckpt = Path(args.checkpoint)
    if not ckpt.exists():
        print(f"endoarch-eval: error: {ckpt} does not exist", file=sys.stderr)
        return 2
    policy = load_policy(ckpt)
    cfg = policy.config
    env_kwargs = cfg.eval_env_kwargs()
    if args.eval_max_steps:
        env_kwargs["max_episode_steps"] = args.eval_max_steps
    n = args.episodes
    if n is None:
        if args.evalset:
            from endoarch.envs.evalset import EvalSet
            n = len(EvalSet.load(args.evalset))
        else:
            n = cfg.eval_episodes
    out = Path(args.out) if args.out else (ckpt if ckpt.is_dir() else ckpt.parent)
    out.mkdir(parents=True, exist_ok=True)
    backend = None
    if args.backend == "ray":
        from endoarch.rl.ray_backend import RayEvaluator, parse_address
        workers = args.workers if args.workers is not None else (os.cpu_count() or 1)
        try:
            if workers < 1:
                raise ValueError(f"--workers must be >= 1, got {workers}")
            parse_address(args.ray_address)
            backend = RayEvaluator(workers, address=args.ray_address)
            backend.connect()  # a missing Ray or an unreachable cluster is reported here
        except ValueError as e:
            print(f"endoarch-eval: error: {e}", file=sys.stderr)
            return 2

    from tqdm import tqdm
    controllers = {"sac-" + cfg.embedder: lambda env: policy}
    if "random" in args.baselines:
        controllers["random"] = lambda env: RandomController(0, env.action_space)
    if "forward" in args.baselines:
        controllers["forward"] = lambda env: ForwardController()
    if "expert" in args.baselines:
        controllers["expert"] = _expert_factory()
    if "lookahead" in args.baselines:
        controllers["lookahead"] = _expert_factory("LookaheadExpert")
    results, examples, rows = {}, None, []
    try:
        for name, factory in controllers.items():
            bar = tqdm(total=n, desc=name, unit="ep")
            # trajectories of the first episodes only: those the PNG shows
            summary, records = evaluate(factory, env_kwargs, n, eval_seed=cfg.eval_seed, evalset=args.evalset,
                                        record=args.trajectories if examples is None else False,
                                        progress=lambda i, k: bar.update(1), backend=backend)
            bar.close()
            results[name] = summary
            rows += [{"controller": name, **{k: v for k, v in r.items() if k in EPISODE_COLUMNS}} for r in records]
            if examples is None:
                examples = records
    finally:
        if backend is not None:
            backend.close()
    print(format_table(results))
    (out / "results.json").write_text(json.dumps({"checkpoint": str(ckpt), "evalset": args.evalset,
                                                  "episodes": n, "results": results}, indent=2))
    with open(out / "eval_episodes.csv", "w", newline="") as f:  # floats as repr: they read back exactly
        writer = csv.DictWriter(f, fieldnames=["controller", *EPISODE_COLUMNS])
        writer.writeheader()
        writer.writerows(rows)
    png = plot_trajectories(examples, out / "trajectories.png", max_panels=args.trajectories)
    print(f"[endoarch-eval] wrote {out / 'results.json'}, {out / 'eval_episodes.csv'} (one row per episode) and {png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
