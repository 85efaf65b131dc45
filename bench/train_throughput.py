"""Training throughput per embedder: exploration steps/s (worker processes, the policy acting)
and gradient updates/s (the learner alone, then both at once), with the cpu-<embedder> presets.

    python bench/train_throughput.py [--seconds 15] [--workers 2] [--embedders lstm ff none]
    python bench/train_throughput.py --embedders lstm --backend process ray --workers 1 2

Targets on a 2-core machine with cpu-lstm: >= 500 exploration steps/s in total and >= 25
updates/s (batch 32 sequences) so that the paper's 1 update per 20 steps keeps pace.

Exploration runs the untrained policy (stochastic SAC actions) in a type I arch (seed 0, scale
1; the geometry is built before timing starts), so the wire's motion is that of near-random
commands. The learner is timed on a replay of synthetic 150-step episodes (update cost does not
depend on the data). ``--backend process ray`` times exploration with worker processes and with
Ray actors (a local Ray started once for the whole bench), side by side at each ``--workers``
count (the issue's target: Ray within 10% of the processes); with ``--rounds N`` each count is
timed N times, the backends' order reversed every other round (this machine's speed drifts), and
the median is reported. Ends with one JSON line of the figures, also written to --out (default
bench/results/train_throughput.json).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch

from endoarch.rl import SAC, Episode, EpisodeReplay, apply_overrides, preset
from endoarch.rl.collect import ProcessSource, env_spaces

sys.path.insert(0, str(Path(__file__).resolve().parent))
from provenance import write_result  # noqa: E402

ENV = ["arch_types=['I']", "seeds=[0]", "width_scale=[1.0, 1.0]", "height_scale=[1.0, 1.0]",
       "diameter_scale=1.0"]


def synthetic_replay(n=200, T=150, seed=0) -> EpisodeReplay:
    rng = np.random.default_rng(seed)
    rep = EpisodeReplay(n, 16, 2)
    for i in range(n):
        rep.add(Episode(rng.uniform(-1, 1, (T + 1, 16)), rng.uniform(-1, 1, (T, 2)),
                        rng.normal(size=T) * 0.01, terminated=i % 4 == 0))
    return rep


def time_updates(sac: SAC, cfg, rep, seconds: float, rng) -> float:
    for _ in range(3):  # warm-up
        sac.update(rep.sample(rng, cfg.batch_size, cfg.sampling, cfg.window, cfg.burn_in))
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        sac.update(rep.sample(rng, cfg.batch_size, cfg.sampling, cfg.window, cfg.burn_in))
        n += 1
    return n / (time.perf_counter() - t0)


def time_exploration(cfg, sac: SAC, workers: int, seconds: float, learner=None,
                     backend: str = "process") -> tuple[float, float]:
    """(exploration steps/s, learner updates/s while exploring or 0)."""
    if backend == "ray":
        from endoarch.rl.ray_backend import RaySource
        src = RaySource(cfg.env_kwargs(), cfg, seed=1, num_workers=workers)
    else:
        src = ProcessSource(cfg.env_kwargs(), cfg, seed=1, num_workers=workers)
    try:
        src.broadcast(sac.actor_weights(), 1, False)
        warm = set()
        while len(warm) < workers:  # each worker built its geometry and finished an episode
            for ep in src.collect(timeout=1.0):
                warm.add(ep.info["worker"])
        src.collect(timeout=0.0)
        steps, updates, t0 = 0, 0, time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            if learner is None:
                steps += sum(len(e) for e in src.collect(timeout=0.2))
            else:
                steps += sum(len(e) for e in src.collect(timeout=0.0))
                learner()
                updates += 1
        dt = time.perf_counter() - t0
        steps += sum(len(e) for e in src.collect(timeout=0.0))  # episodes finished in the window
        return steps / dt, updates / dt
    finally:
        src.close()


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seconds", type=float, default=15.0)
    p.add_argument("--workers", type=int, nargs="+", default=[os.cpu_count() or 2],
                   help="worker counts to time exploration at (the last one also beside the learner)")
    p.add_argument("--embedders", nargs="+", default=["lstm", "ff", "none"])
    p.add_argument("--backend", nargs="+", choices=["process", "ray"], default=["process"],
                   help="exploration backends, timed side by side at each worker count")
    p.add_argument("--rounds", type=int, default=1,
                   help="timings per backend and worker count (median reported; order alternates)")
    p.add_argument("--out", default=None, help="JSON file (default bench/results/train_throughput.json)")
    args = p.parse_args()
    torch.set_num_threads(1)
    rng = np.random.default_rng(0)
    rep = synthetic_replay()
    workers = args.workers[-1]
    results = {"cpus": os.cpu_count(), "workers": workers, "backends": args.backend}
    if "ray" in args.backend:  # one local Ray for all the measurements (its start is not timed)
        from endoarch.rl.ray_backend import connect
        connect(None, max(args.workers))
    for emb in args.embedders:
        cfg = apply_overrides(preset(f"cpu-{emb}"), ENV)
        torch.manual_seed(0)
        sac = SAC(cfg, *env_spaces(cfg.env_kwargs()), device="cpu")
        ups = time_updates(sac, cfg, rep, args.seconds, rng)
        explore, rounds = {}, {}
        for w in args.workers:
            for k in range(args.rounds):
                order = args.backend if k % 2 == 0 else args.backend[::-1]
                for backend in order:
                    sps_k = time_exploration(cfg, sac, w, args.seconds, backend=backend)[0]
                    rounds.setdefault(f"{backend}-{w}", []).append(round(sps_k, 1))
                    print(f"cpu-{emb:<5} {backend:<7} {w} workers {sps_k:6.0f} steps/s (round {k + 1})", flush=True)
            for backend in args.backend:
                explore[f"{backend}-{w}"] = round(statistics.median(rounds[f"{backend}-{w}"]), 1)
        sps = explore[f"{args.backend[0]}-{workers}"]
        concurrent = {}  # (steps/s, updates/s) of workers - 1 workers beside the learner, per backend
        for backend in args.backend:
            concurrent[backend] = [round(x, 1) for x in time_exploration(
                cfg, sac, max(1, workers - 1), args.seconds, backend=backend,
                learner=lambda: sac.update(rep.sample(rng, cfg.batch_size, cfg.sampling, cfg.window, cfg.burn_in)))]
        both_sps, both_ups = concurrent[args.backend[0]]
        r = {"preset": f"cpu-{emb}", "updates_per_s": round(ups, 1), "explore_steps_per_s": sps,
             "explore_steps_per_s_by_backend_workers": explore,
             "explore_steps_per_s_rounds": rounds,
             "concurrent_explore_steps_per_s": both_sps, "concurrent_updates_per_s": both_ups,
             "concurrent_by_backend": concurrent,
             "batch": cfg.batch_size, "window": cfg.window, "burn_in": cfg.burn_in,
             "embed_dim": cfg.embed_dim, "hidden": cfg.hidden}
        results[emb] = r
        print(f"cpu-{emb:<5} learner alone {ups:6.1f} updates/s | {workers} workers {sps:6.0f} steps/s | "
              f"{max(1, workers - 1)} worker + learner: " +
              ", ".join(f"{b} {c[0]:6.0f} steps/s {c[1]:5.1f} updates/s" for b, c in concurrent.items()),
              flush=True)
        for w in args.workers:
            if {"process", "ray"} <= set(args.backend):
                ratio = explore[f"ray-{w}"] / max(explore[f"process-{w}"], 1e-9)
                print(f"cpu-{emb:<5} {w} workers: ray / process = {ratio:.3f} "
                      f"(target >= 0.9: {'met' if ratio >= 0.9 else 'NOT met'})", flush=True)
    lstm = results.get("lstm")
    if lstm:
        print(f"targets (cpu-lstm): >= 500 steps/s: {'met' if lstm['explore_steps_per_s'] >= 500 else 'NOT met'}; "
              f">= 25 updates/s: {'met' if lstm['updates_per_s'] >= 25 else 'NOT met'}")
    results["seconds"], results["rounds"] = args.seconds, args.rounds
    write_result("train_throughput", results, args.out)
    print(json.dumps(results))


if __name__ == "__main__":
    main()
