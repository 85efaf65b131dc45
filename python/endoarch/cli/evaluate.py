"""endoarch-eval: evaluate a trained controller on a fixed evaluation set.

    endoarch-eval runs/quick-.../best.pt                      # the run's own evaluation episodes
    endoarch-eval best.pt --evalset evalset.json --baselines random expert lookahead
    endoarch-eval best.pt --episodes 200 --eval-max-steps 450 --out results/
    endoarch-eval best.pt --backend ray --workers 8 --ray-address auto   # spread over a Ray cluster
    endoarch-eval best.pt --reachable                         # also on the reachable subset
    endoarch-eval other/best.pt --reachable-from runs/x/reachable.json  # its labels, reused

Prints a results table (overall and per target branch, like the paper's patient result),
writes ``results.json``, ``eval_episodes.csv`` (one row per episode and controller) and
``trajectories.png`` (example tip trajectories in the LAO view, like the paper's Fig. 6) into
``--out`` (default: the checkpoint's directory). ``--reachable`` also runs the look-ahead expert
on the same episodes, cut to 143 control steps (19 s, the paper's limit for its manual
reachability check), and reports every controller again on the episodes it reached; the labels
go to ``reachable.json``, which ``--reachable-from`` reuses for other checkpoints evaluated on the
same episodes (it refuses labels made on others). With ``--backend ray`` the episodes are spread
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
                        "the eval sets' selector, 1-5 s per episode)")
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
    p.add_argument("--reachable", action="store_true",
                   help="also report on the episodes the look-ahead expert reaches within --reachable-steps "
                        "(1-5 s per episode; labels written to reachable.json)")
    p.add_argument("--reachable-steps", type=int, default=143,
                   help="the reachability limit in control steps (default 143 = 19 s, the paper's)")
    p.add_argument("--reachable-from", default=None, metavar="JSON",
                   help="reachability labels of an earlier --reachable run on the same episodes")
    args = p.parse_args(argv)
    if args.reachable and args.reachable_from:
        print("endoarch-eval: error: --reachable and --reachable-from exclude each other", file=sys.stderr)
        return 2
    if args.reachable_steps < 1:
        print(f"endoarch-eval: error: --reachable-steps must be >= 1, got {args.reachable_steps}", file=sys.stderr)
        return 2

    from endoarch.rl import load_policy
    from endoarch.rl.evaluation import (ForwardController, RandomController, check_reachability, evaluate,
                                        format_table, reachability, subset_summary)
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
    labels = None
    if args.reachable_from:
        try:
            labels = json.loads(Path(args.reachable_from).read_text())
            check_reachability(labels, env_kwargs, n, eval_seed=cfg.eval_seed, evalset=args.evalset)
        except (OSError, ValueError) as e:
            print(f"endoarch-eval: error: {args.reachable_from}: {e}", file=sys.stderr)
            return 2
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
    results, examples, rows, by_controller = {}, None, [], {}
    try:
        if args.reachable:
            bar = tqdm(total=n, desc="reachability", unit="ep")
            labels = reachability(env_kwargs, n, eval_seed=cfg.eval_seed, evalset=args.evalset,
                                  max_steps=args.reachable_steps, progress=lambda i, k: bar.update(1),
                                  backend=backend)
            bar.close()
            (out / "reachable.json").write_text(json.dumps(labels))
        for name, factory in controllers.items():
            bar = tqdm(total=n, desc=name, unit="ep")
            # trajectories of the first episodes only: those the PNG shows
            summary, records = evaluate(factory, env_kwargs, n, eval_seed=cfg.eval_seed, evalset=args.evalset,
                                        record=args.trajectories if examples is None else False,
                                        progress=lambda i, k: bar.update(1), backend=backend)
            bar.close()
            results[name] = summary
            by_controller[name] = records
            rows += [{"controller": name, **{k: v for k, v in r.items() if k in EPISODE_COLUMNS}} for r in records]
            if examples is None:
                examples = records
    finally:
        if backend is not None:
            backend.close()
    print(format_table(results))
    report = {"checkpoint": str(ckpt), "evalset": args.evalset, "episodes": n, "results": results}
    if labels is not None:
        subset = {name: subset_summary(records, labels) for name, records in by_controller.items()}
        kept = sum(labels["reached"][:n])
        report["reachable"] = {"episodes": kept, "fraction": kept / n if n else float("nan"),
                               "max_steps": labels["max_steps"], "selector": labels["selector"],
                               "labels": args.reachable_from or str(out / "reachable.json"), "results": subset}
        print(f"\non the {kept} of {n} episodes the look-ahead expert reaches within {labels['max_steps']} steps:")
        print(format_table(subset))
    (out / "results.json").write_text(json.dumps(report, indent=2))
    with open(out / "eval_episodes.csv", "w", newline="") as f:  # floats as repr: they read back exactly
        writer = csv.DictWriter(f, fieldnames=["controller", *EPISODE_COLUMNS])
        writer.writeheader()
        writer.writerows(rows)
    png = plot_trajectories(examples, out / "trajectories.png", max_panels=args.trajectories)
    print(f"[endoarch-eval] wrote {out / 'results.json'}, {out / 'eval_episodes.csv'} (one row per episode) and {png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
