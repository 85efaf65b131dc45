"""Exploration: episodes from environments, inline or in worker processes.

The learner talks to an :class:`EpisodeSource` only: ``broadcast(weights, version,
random_actions)`` and ``collect(timeout) -> list[Episode]``. :class:`InlineSource` steps one
environment in the learner's process (bitwise reproducible: used by tests and
``num_workers=0``); :class:`ProcessSource` runs ``num_workers`` processes, each with its own
environment, which pick up the newest weights at every episode start and send back whole
episodes. :class:`~endoarch.rl.ray_backend.RaySource` (``backend="ray"``) is another, with Ray
actors instead of processes, on this machine or a cluster. Each source takes the run's
:class:`~endoarch.rl.config.TrainConfig` and builds its actors for its environment's spaces.

Seeding: worker ``k`` seeds its environment (first reset), its action sampling and torch with
``seed * 1000 + 7919 * generation + k + 1`` (``generation`` counts resumes). Episode arrival
order across processes depends on timing, so multi-worker runs are not bitwise reproducible.
"""

from __future__ import annotations

import multiprocessing as mp
import queue
import traceback
from typing import Protocol

import numpy as np
import torch

from .replay import Episode
from .sac import ActorModel, load_actor_weights

#: final-info keys an episode carries back to the learner (for logs)
INFO_KEYS = ("success", "path_ratio", "steps", "trajectory_length", "average_translation_speed",
             "max_contact_force", "mean_contact_force", "geometry_id", "target_branch")


def make_env(env_kwargs: dict, geometry_cache_size: int = 8):
    from endoarch.envs import AorticArchNav, set_geometry_cache_size
    set_geometry_cache_size(geometry_cache_size)
    return AorticArchNav(**env_kwargs)


def env_spaces(env_kwargs: dict):
    """(observation_space, action_space) of the environment ``env_kwargs`` makes, for a process
    that sizes networks or a replay without stepping one. Cheap: an environment builds its
    geometry at its first reset, and no geometry cache setting changes."""
    from endoarch.envs import AorticArchNav
    env = AorticArchNav(**env_kwargs)
    try:
        return env.observation_space, env.action_space
    finally:
        env.close()


def run_episode(env, actor: ActorModel | None, rng: np.random.Generator, *, random_actions: bool,
                deterministic: bool = False, noise: float = 0.0, seed: int | None = None,
                options: dict | None = None) -> Episode:
    """One episode. ``random_actions``: uniform actions (heat-up); otherwise the actor acts
    (sampled, plus optional Gaussian ``noise``, or tanh(mean) when ``deterministic``)."""
    obs, _ = env.reset(seed=seed, options=options)
    obs_list, acts, rews = [obs], [], []
    state = None
    while True:
        if random_actions or actor is None:
            a = rng.uniform(-1.0, 1.0, size=env.action_space.shape).astype(np.float32)
        else:
            a, state = actor.act(obs, state, deterministic)
            if noise > 0:
                a = np.clip(a + noise * rng.standard_normal(a.shape), -1.0, 1.0).astype(np.float32)
        obs, r, terminated, truncated, info = env.step(a)
        obs_list.append(obs)
        acts.append(a)
        rews.append(r)
        if terminated or truncated:
            break
    meta = {k: info[k] for k in INFO_KEYS if k in info}
    meta["return"] = float(np.sum(rews))
    meta["sim_error"] = info.get("sim_error")
    return Episode(np.stack(obs_list), np.stack(acts), np.asarray(rews), bool(terminated), meta)


def worker_seed(seed: int, worker: int, generation: int = 0) -> int:
    return int(seed) * 1000 + 7919 * int(generation) + int(worker) + 1


class EpisodeSource(Protocol):
    def broadcast(self, weights: dict, version: int, random_actions: bool) -> None: ...
    def collect(self, timeout: float) -> list[Episode]: ...
    def close(self) -> None: ...


class InlineSource:
    """Explores in the calling process: ``collect`` runs one whole episode."""

    def __init__(self, env_kwargs: dict, cfg, seed: int, noise: float = 0.0,
                 geometry_cache_size: int = 8, generation: int = 0):
        self.env = make_env(env_kwargs, geometry_cache_size)
        self.actor = ActorModel.for_env(cfg, self.env)
        s = worker_seed(seed, 0, generation)
        self.rng = np.random.default_rng(s)
        self.torch_gen_seed = s
        self._first_seed: int | None = s
        self.noise = noise
        self.random_actions = True
        self.version = -1

    def broadcast(self, weights, version, random_actions):
        load_actor_weights(self.actor, weights)
        self.version, self.random_actions = version, random_actions

    def collect(self, timeout: float = 0.0) -> list[Episode]:
        ep = run_episode(self.env, self.actor, self.rng, random_actions=self.random_actions,
                         noise=self.noise, seed=self._first_seed)
        self._first_seed = None
        ep.info.update(worker=0, version=self.version)
        return [ep]

    def close(self):
        self.env.close()


def _worker_main(worker: int, env_kwargs: dict, cfg, seed: int, noise: float,
                 cache_size: int, torch_threads: int, weights_q, episodes_q, stop) -> None:
    try:
        torch.set_num_threads(torch_threads)
        torch.manual_seed(seed)
        env = make_env(env_kwargs, cache_size)
        actor = ActorModel.for_env(cfg, env)
        rng = np.random.default_rng(seed)
        version, random_actions, first_seed = -1, True, seed
        parent = mp.parent_process()
        while not stop.is_set():
            if parent is not None and not parent.is_alive():
                return  # the learner was killed: do not linger as an orphan
            msg = None
            try:  # the newest weights win; block only until the first ones arrive
                msg = weights_q.get(timeout=1.0) if version < 0 else weights_q.get_nowait()
                while True:
                    msg = weights_q.get_nowait()
            except queue.Empty:
                pass
            if msg is not None:
                version, weights, random_actions = msg
                load_actor_weights(actor, weights)
            if version < 0:
                continue
            ep = run_episode(env, actor, rng, random_actions=random_actions, noise=noise, seed=first_seed)
            first_seed = None
            ep.info.update(worker=worker, version=version)
            if not _put(episodes_q, ep, stop, parent):
                return
    except Exception:  # reported to the learner, which raises it with the worker's traceback
        _put(episodes_q, ("error", worker, traceback.format_exc()), stop, mp.parent_process())


def _put(q, item, stop, parent) -> bool:
    """Puts into a queue that may be bounded (the learner throttles exploration by not taking
    episodes); False if the run stopped or the learner died meanwhile."""
    while True:
        try:
            q.put(item, timeout=1.0)
            return True
        except queue.Full:
            if stop.is_set() or (parent is not None and not parent.is_alive()):
                return False


class WorkerError(RuntimeError):
    pass


class ProcessSource:
    """``num_workers`` exploration processes (spawned: safe with torch threads)."""

    def __init__(self, env_kwargs: dict, cfg, seed: int, num_workers: int,
                 noise: float = 0.0, geometry_cache_size: int = 8, torch_threads: int = 1,
                 generation: int = 0, bounded: bool = False):
        ctx = mp.get_context("spawn")
        # bounded: a worker blocks on its next finished episode while the learner takes none
        self.episodes_q = ctx.Queue(maxsize=2 * num_workers if bounded else 0)
        self.stop = ctx.Event()
        self.weights_qs = [ctx.Queue() for _ in range(num_workers)]
        self.procs = []
        for k in range(num_workers):
            p = ctx.Process(target=_worker_main, name=f"endoarch-worker-{k}",
                            args=(k, env_kwargs, cfg, worker_seed(seed, k, generation), noise,
                                  geometry_cache_size, torch_threads, self.weights_qs[k],
                                  self.episodes_q, self.stop), daemon=True)
            p.start()
            self.procs.append(p)

    def broadcast(self, weights, version, random_actions):
        for q in self.weights_qs:
            q.put((version, weights, random_actions))

    def collect(self, timeout: float = 0.0) -> list[Episode]:
        out = []
        try:
            item = self.episodes_q.get(timeout=timeout) if timeout > 0 else self.episodes_q.get_nowait()
            while True:
                if isinstance(item, tuple) and item and item[0] == "error":
                    raise WorkerError(f"exploration worker {item[1]} failed:\n{item[2]}")
                out.append(item)
                item = self.episodes_q.get_nowait()
        except queue.Empty:
            pass
        if not out and not any(p.is_alive() for p in self.procs):
            raise WorkerError("all exploration workers have exited")
        return out

    def close(self):
        self.stop.set()
        for p in self.procs:
            p.join(timeout=5)
            if p.is_alive():
                p.terminate()
        for q in [self.episodes_q, *self.weights_qs]:
            q.cancel_join_thread()
            q.close()
