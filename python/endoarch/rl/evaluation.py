"""Deterministic evaluation on a fixed set of episodes, with per-branch results.

The fixed set is either an eval-set file (``endoarch-evalset``: preselected reachable
(geometry, target) combinations, one per index) or seeded resets ``eval_seed + i`` of the
evaluation environment (the same geometry and target for the same i, every time).

A controller is anything with ``reset()`` and ``act(obs) -> action``; a factory
``make(env) -> controller`` lets privileged baselines (the expert) see the environment.
"""

from __future__ import annotations

import multiprocessing as mp
import queue
import time
import traceback
from collections import defaultdict
from typing import Callable

import numpy as np

from .collect import make_env

_ENVS: dict = {}  # evaluation envs per configuration (their geometry caches survive between calls)


def eval_env(env_kwargs: dict, evalset: str | None = None, cache_size: int = 8):
    key = (repr(sorted(env_kwargs.items())), evalset)
    if key not in _ENVS:
        kw = dict(env_kwargs)
        if evalset is not None:
            kw["evalset"] = evalset
        _ENVS[key] = make_env(kw, cache_size)
    return _ENVS[key]


class RandomController:
    """Uniform actions over ``action_space`` (the env's: ``lambda env: RandomController(0, env.action_space)``)."""

    def __init__(self, seed: int, action_space):
        self.rng = np.random.default_rng(seed)
        self.space = action_space

    def reset(self):
        pass

    def act(self, obs):
        return self.rng.uniform(self.space.low, self.space.high).astype(self.space.dtype)


class ForwardController:
    """Full insertion speed, no rotation: what pushing straight ahead reaches (a task that this
    baseline nearly solves does not show navigation)."""

    def reset(self):
        pass

    def act(self, obs):
        return np.array([1.0, 0.0], dtype=np.float32)


def eval_episode(env, make_controller: Callable, i: int, *, eval_seed: int = 1_000_000,
                 evalset: str | None = None, record: bool = False) -> dict:
    """Fixed episode ``i`` (eval-set entry ``i``, or the reset seeded ``eval_seed + i``): its
    record. Deterministic given ``i``: the same in any process, after any other episodes."""
    base = env.unwrapped
    if evalset is not None:
        obs, info = env.reset(options={"evalset_index": i})
    else:
        obs, info = env.reset(seed=eval_seed + i)
    ctrl = make_controller(env)
    ctrl.reset()
    tips = [base._frame.project(base.sim.tip_position)] if record else None
    ret = 0.0
    while True:
        obs, r, terminated, truncated, info = env.step(ctrl.act(obs))
        ret += r
        if record:
            tips.append(base._frame.project(base.sim.tip_position))
        if terminated or truncated:
            break
    rec = {"index": i, "success": bool(info["success"]), "return": ret, "steps": info["steps"],
           "average_translation_speed": info["average_translation_speed"],
           "trajectory_length": info["trajectory_length"], "path_ratio": info["path_ratio"],
           "max_contact_force": info["max_contact_force"],
           "mean_contact_force": info["mean_contact_force"], "geometry_id": info["geometry_id"],
           "target_branch": info["target_branch"], "sim_error": info.get("sim_error")}
    if record:
        rec["tip_2d"] = np.asarray(tips)
        rec["target_2d"] = base._target_2d.copy()
        rec["arch"] = base.arch
        rec["frame"] = base._frame
    return rec


def records_episode(record: bool | int, i: int) -> bool:
    """Whether episode ``i`` keeps its trajectory: ``record`` True (all), False / 0 (none) or a
    number k (the first k episodes)."""
    return bool(record) if isinstance(record, bool) else i < int(record)


def evaluate(make_controller: Callable, env_kwargs: dict, n: int, *, eval_seed: int = 1_000_000,
             evalset: str | None = None, record: bool | int = False, cache_size: int = 8,
             progress=None, backend=None) -> tuple[dict, list[dict]]:
    """Run ``n`` fixed episodes; returns (summary, per-episode records in index order).

    ``record``: keep tip trajectories (and the arch) of all episodes (True) or of the first k
    (a number). ``backend``: None runs the episodes here, one after the other; a
    :class:`~endoarch.rl.ray_backend.RayEvaluator` spreads them over its Ray actors
    (``make_controller`` must then pickle); the records are the same either way."""
    if backend is not None:
        records = backend.map(make_controller, env_kwargs, n, eval_seed=eval_seed, evalset=evalset,
                              record=record, cache_size=cache_size, progress=progress)
        return summarize(records), records
    env = eval_env(env_kwargs, evalset, cache_size)
    records = []
    for i in range(n):
        records.append(eval_episode(env, make_controller, i, eval_seed=eval_seed, evalset=evalset,
                                    record=records_episode(record, i)))
        if progress is not None:
            progress(i + 1, n)
    return summarize(records), records


def wilson_interval(successes: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """95% Wilson score interval of a success fraction (sound at 0 and n successes too)."""
    if n == 0:
        return float("nan"), float("nan")
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return float(max(0.0, centre - half)), float(min(1.0, centre + half))


def arch_type_of(geometry_id: str) -> str:
    """The arch type of a generated geometry's id ("VII-s136...-w0.72-..." -> "VII")."""
    head = str(geometry_id).split("-s", 1)[0]
    return head if "-s" in str(geometry_id) else "custom"


def summarize(records: list[dict]) -> dict:
    def mean(key, rows):
        return float(np.mean([r[key] for r in rows])) if rows else float("nan")

    def group(rows):
        lo, hi = wilson_interval(sum(r["success"] for r in rows), len(rows))
        return {"episodes": len(rows), "success": mean("success", rows), "success_ci95": [lo, hi],
                "trajectory_length": mean("trajectory_length", rows),
                "average_translation_speed": mean("average_translation_speed", rows),
                "max_contact_force": mean("max_contact_force", rows),
                "mean_contact_force": mean("mean_contact_force", rows)}
    succ = [r for r in records if r["success"]]
    out = {"episodes": len(records), "success": mean("success", records),
           "success_ci95": list(wilson_interval(len(succ), len(records))), "return": mean("return", records),
           "average_translation_speed": mean("average_translation_speed", records),
           "trajectory_length": mean("trajectory_length", records),
           "trajectory_length_success": mean("trajectory_length", succ),
           "path_ratio": mean("path_ratio", records),
           "max_contact_force": mean("max_contact_force", records),
           "mean_contact_force": mean("mean_contact_force", records),
           "sim_errors": int(sum(r["sim_error"] is not None for r in records))}
    for name, key in (("per_branch", lambda r: r["target_branch"]),
                      ("per_arch_type", lambda r: arch_type_of(r["geometry_id"]))):
        by = defaultdict(list)
        for r in records:
            by[key(r)].append(r)
        out[name] = {k: group(rows) for k, rows in sorted(by.items())}
    return out


def format_table(results: dict[str, dict]) -> str:
    """Rows = controllers, then success tables per target branch and per arch type."""
    lines = [f"{'controller':<14} {'success':>8} {'95% interval':>14} {'speed mm/s':>11} {'traj mm':>9} "
             f"{'path ratio':>11} {'max F N':>8} {'mean F N':>9} {'errors':>7} {'n':>5}"]
    for name, s in results.items():
        lo, hi = s.get("success_ci95", (float("nan"), float("nan")))
        lines.append(f"{name:<14} {100 * s['success']:7.1f}% {f'{100 * lo:.1f}-{100 * hi:.1f}%':>14} "
                     f"{s['average_translation_speed']:11.1f} "
                     f"{s['trajectory_length']:9.1f} {s['path_ratio']:11.3f} {s['max_contact_force']:8.3f} "
                     f"{s['mean_contact_force']:9.3f} {s['sim_errors']:7d} {s['episodes']:5d}")
    for key, title in (("per_branch", "target branch"), ("per_arch_type", "arch type")):
        groups = sorted({g for s in results.values() for g in s.get(key, {})})
        if not groups:
            continue
        lines += ["", f"success per {title} (episodes):",
                  f"{'controller':<14} " + " ".join(f"{g:>12}" for g in groups)]
        for name, s in results.items():
            cells = []
            for g in groups:
                pg = s[key].get(g)
                cells.append(f"{100 * pg['success']:6.1f}% ({pg['episodes']:3d})" if pg else f"{'-':>12}")
            lines.append(f"{name:<14} " + " ".join(f"{c:>12}" for c in cells))
    return "\n".join(lines)


# ---------------------------------------------------------------------- the reachable subset

#: The paper's reachability limit: a combination counts as reachable when it can be navigated
#: within 19 s, 143 control steps at 7.5 Hz.
REACHABLE_STEPS = 143
REACHABILITY_FORMAT = "endoarch-reachability"


def _env_key(env_kwargs: dict) -> dict:
    """The episode-defining part of the eval env's keywords (its length is the label's own)."""
    from endoarch.envs.evalset import _plain
    return _plain({k: v for k, v in sorted(env_kwargs.items()) if k != "max_episode_steps"})


def reachability(env_kwargs: dict, n: int, *, eval_seed: int = 1_000_000, evalset: str | None = None,
                 max_steps: int = REACHABLE_STEPS, progress=None, backend=None) -> dict:
    """Which of the ``n`` fixed episodes the look-ahead expert reaches within ``max_steps``.

    The same episodes as :func:`evaluate` with the same arguments (geometry, target and start
    rotation depend only on the index), each run by :class:`endoarch.control.LookaheadExpert` in
    an env cut to ``max_steps``: the automatic stand-in for the paper's manual check. Returns the
    labels as plain data (``reached``, the expert's ``steps`` per episode) with what they were
    made on, for :func:`check_reachability` and :func:`subset_summary`; JSON-ready."""
    if isinstance(max_steps, bool) or not isinstance(max_steps, (int, np.integer)) or max_steps < 1:
        raise ValueError(f"max_steps must be an integer >= 1, got {max_steps!r}")
    from endoarch.control import LookaheadExpert
    kw = dict(env_kwargs, max_episode_steps=int(max_steps))
    _, records = evaluate(LookaheadExpert, kw, n, eval_seed=eval_seed, evalset=evalset, progress=progress,
                          backend=backend)
    return {"format": REACHABILITY_FORMAT, "selector": "endoarch.control.LookaheadExpert",
            "max_steps": int(max_steps), "eval_seed": int(eval_seed), "evalset": evalset, "episodes": int(n),
            "env_kwargs": _env_key(env_kwargs), "reached": [bool(r["success"]) for r in records],
            "steps": [int(r["steps"]) for r in records],
            "target_branch": [r["target_branch"] for r in records],
            "geometry_id": [r["geometry_id"] for r in records]}


def check_reachability(labels: dict, env_kwargs: dict, n: int, *, eval_seed: int, evalset: str | None) -> None:
    """ValueError naming what differs when ``labels`` were not made on these ``n`` episodes."""
    if not isinstance(labels, dict) or labels.get("format") != REACHABILITY_FORMAT:
        raise ValueError(f"not a reachability file (format {REACHABILITY_FORMAT!r} expected)")
    wrong = []
    if labels.get("eval_seed") != int(eval_seed):
        wrong.append(f"eval_seed {labels.get('eval_seed')} != {eval_seed}")
    if labels.get("evalset") != evalset:
        wrong.append(f"evalset {labels.get('evalset')!r} != {evalset!r}")
    if int(labels.get("episodes", 0)) < n or len(labels.get("reached", ())) < n:
        wrong.append(f"it labels {labels.get('episodes')} episodes, {n} asked for")
    mine = _env_key(env_kwargs)
    theirs = labels.get("env_kwargs", {})
    diff = sorted(k for k in set(mine) | set(theirs) if mine.get(k) != theirs.get(k))
    if diff:
        wrong.append("env keywords differ: " + ", ".join(f"{k} ({theirs.get(k)!r} != {mine.get(k)!r})" for k in diff))
    if wrong:
        raise ValueError("the reachability labels were made on other episodes: " + "; ".join(wrong))


def subset_summary(records: list[dict], labels: dict) -> dict:
    """:func:`summarize` over the episodes the labels mark reached (records in index order)."""
    reached = labels["reached"]
    for r in records:
        if r["target_branch"] != labels["target_branch"][r["index"]] or \
                r["geometry_id"] != labels["geometry_id"][r["index"]]:
            raise ValueError(f"episode {r['index']}: {r['geometry_id']} / {r['target_branch']} is not the "
                             f"labelled {labels['geometry_id'][r['index']]} / {labels['target_branch'][r['index']]}")
    return summarize([r for r in records if reached[r["index"]]])


# ---------------------------------------------------------------------- evaluation beside training

def _evaluator_main(cfg, env_kwargs: dict, n: int, eval_seed: int, evalset, cache_size: int,
                    jobs, results) -> None:
    import torch

    from .sac import ActorModel, Policy, load_actor_weights

    torch.set_num_threads(1)
    parent = mp.parent_process()
    actor = ActorModel.for_env(cfg, eval_env(env_kwargs, evalset, cache_size))
    while True:
        try:
            job = jobs.get(timeout=1.0)
        except queue.Empty:
            if parent is not None and not parent.is_alive():
                return  # the learner was killed: do not linger as an orphan
            continue
        if job is None:
            return
        meta, weights = job
        try:
            load_actor_weights(actor, weights)
            summary, _ = evaluate(lambda env: Policy(actor, deterministic=True), env_kwargs, n,
                                  eval_seed=eval_seed, evalset=evalset, cache_size=cache_size)
            results.put((meta, weights, summary, None))
        except Exception:  # reported to the learner, which raises it
            results.put((meta, weights, None, traceback.format_exc()))


class PolicyFactory:
    """``make_controller`` for actor weights (as ``SAC.actor_weights()`` gives them) that pickles
    small, to evaluation actors: the network (of the run's config ``cfg``, for the env's spaces)
    is built once per process, a deterministic :class:`~endoarch.rl.sac.Policy` on it per episode."""

    def __init__(self, cfg, weights: dict):
        self.cfg, self.weights = cfg, weights
        self._actor = None

    def __getstate__(self):
        return {"cfg": self.cfg, "weights": self.weights, "_actor": None}

    def __call__(self, env):
        from .sac import ActorModel, Policy, load_actor_weights
        if self._actor is None:
            self._actor = ActorModel.for_env(self.cfg, env)  # copies: unpickled arrays may be read-only
            load_actor_weights(self._actor, {k: np.array(v) for k, v in self.weights.items()})
        return Policy(self._actor, deterministic=True)


class BackgroundEvaluator:
    """Evaluates snapshots of the policy in a process of its own while training goes on.

    ``submit(meta, weights)`` starts one evaluation (of actor weights as ``SAC.actor_weights()``
    gives them) unless one is running (returns False then: the learner does not queue them up);
    ``poll(timeout)`` returns ``(meta, weights, summary)`` of a finished one or None. The fixed
    episodes and their results are those of :func:`evaluate` in the learner (deterministic per
    episode), only later. With ``backend`` (a :class:`~endoarch.rl.ray_backend.RayEvaluator`,
    which the caller owns and closes) the episodes are spread over its Ray actors instead of
    one process. ``cfg``: the run's :class:`~endoarch.rl.config.TrainConfig` (the policy's network).
    """

    def __init__(self, cfg, env_kwargs: dict, n: int, *, eval_seed: int = 1_000_000,
                 evalset: str | None = None, cache_size: int = 8, backend=None):
        self.busy = False
        self.backend, self.proc = backend, None
        if backend is not None:
            self.cfg, self.job = cfg, dict(env_kwargs=env_kwargs, n=n, eval_seed=eval_seed,
                                                     evalset=evalset, cache_size=cache_size)
            self.running = None  # (meta, weights, RayEvaluation)
            return
        ctx = mp.get_context("spawn")
        self.jobs, self.results = ctx.Queue(), ctx.Queue()
        self.proc = ctx.Process(target=_evaluator_main, name="endoarch-evaluator", daemon=True,
                                args=(cfg, env_kwargs, n, eval_seed, evalset, cache_size,
                                      self.jobs, self.results))
        self.proc.start()

    def submit(self, meta: dict, weights: dict) -> bool:
        if self.busy:
            return False
        if self.backend is not None:
            j = self.job
            run = self.backend.start(PolicyFactory(self.cfg, weights), j["env_kwargs"], j["n"],
                                     eval_seed=j["eval_seed"], evalset=j["evalset"], cache_size=j["cache_size"])
            self.running = (meta, weights, run)
        else:
            self.jobs.put((meta, weights))
        self.busy = True
        return True

    def _poll_backend(self, timeout: float):
        if self.running is None:
            time.sleep(max(0.0, timeout))
            return None
        meta, weights, run = self.running
        try:
            records = run.poll(timeout)
        except RuntimeError as e:
            self.running, self.busy = None, False
            raise RuntimeError(f"background evaluation failed:\n{e}") from None
        if records is None:
            return None
        self.running, self.busy = None, False
        return meta, weights, summarize(records)

    def poll(self, timeout: float = 0.0):
        if self.backend is not None:
            return self._poll_backend(timeout)
        try:
            meta, weights, summary, error = self.results.get(timeout=timeout) if timeout > 0 else \
                self.results.get_nowait()
        except queue.Empty:
            if self.busy and not self.proc.is_alive():
                raise RuntimeError("the evaluation process has exited") from None
            return None
        self.busy = False
        if error is not None:
            raise RuntimeError(f"background evaluation failed:\n{error}")
        return meta, weights, summary

    def close(self) -> None:
        if self.backend is not None:
            self.running, self.busy = None, False  # the backend (its actors) is the caller's
            return
        self.jobs.put(None)
        self.proc.join(timeout=5)
        # A loaded machine can take longer than that to wind the process down; terminate() only
        # signals it, so wait for it, and kill it if it ignores the signal.
        if self.proc.is_alive():
            self.proc.terminate()
            self.proc.join(timeout=5)
        if self.proc.is_alive():
            self.proc.kill()
            self.proc.join(timeout=5)
        for q in (self.jobs, self.results):
            q.cancel_join_thread()
            q.close()
