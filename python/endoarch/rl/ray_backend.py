"""Exploration and evaluation on Ray actors, on this machine or on a cluster (``backend="ray"``).

:class:`RaySource` is an :class:`~endoarch.rl.collect.EpisodeSource` whose ``num_workers``
workers are Ray actors, each with its own environment and geometry cache. ``broadcast`` puts the
actor weights into Ray's object store once per version and hands every actor a reference; an
actor loads the newest version it has seen at each episode start (as a worker process does) and
returns whole episodes. Each actor keeps ``pipeline`` episode calls queued, so that it goes on
exploring while the learner is busy with updates and does not call ``collect``. Seeding is that
of :class:`~endoarch.rl.collect.ProcessSource`: worker ``k`` uses ``worker_seed(seed, k,
generation)`` for its first reset, its action sampling and torch.

:class:`RayEvaluator` spreads the fixed episodes of :func:`~endoarch.rl.evaluation.evaluate`
over actors. Every episode is deterministic given its index (its seed or eval-set entry), so the
per-episode records are those of the serial run whatever actor ran them and in whatever order
(bit for bit where every machine runs the same build on the same kind of CPU).

Faults: an actor that dies (killed, out of memory, a crash in the simulation) is replaced by a
fresh one. An exploration actor loses only the episode it was running (logged, counted in
``RaySource.lost_episodes``); its replacement number ``r`` of worker ``k`` seeds itself as a
worker ``k + r * num_workers`` would, so that it does not repeat its predecessor's episodes. An
evaluation actor's unfinished episodes are run again on its replacement (same results). A
Python exception inside an actor is a bug, not a fault: it is raised in the learner with the
actor's traceback, as the process backend does. Actors belong to the learner's process: its
``close()`` kills them, and Ray ends them when that process exits or is killed.

Ray is imported only here and only when used: endoarch works without it. Where it is missing,
the error names the extra to install (``pip install 'endoarch[ray]'``).
"""

from __future__ import annotations

import logging
import os
import socket
import threading
import time
from typing import Callable

import numpy as np

from .collect import WorkerError, make_env, run_episode, worker_seed
from .replay import Episode

log = logging.getLogger(__name__)

INSTALL_HINT = "pip install 'endoarch[ray]'"

#: the episode calls each actor keeps queued (one running, the next one ready)
PIPELINE = 2
#: deaths in a row of actors that had not finished anything before the backend gives up
MAX_FAILED_STARTS = 3
#: seconds without an episode from an actor before it is asked whether it lives (a call of its
#: own): a death is then found even where the errors of its queued episodes do not come back
PROBE_AFTER = 60.0


class RayBackendError(ValueError):
    """Ray is missing, or the cluster cannot be reached. A ValueError, so that the command-line
    tools report it as a one-line error."""


def import_ray():
    try:
        import ray
    except ImportError as e:
        raise RayBackendError(f"backend='ray' needs Ray, which is not installed in this environment "
                              f"({e}); install endoarch's ray extra: {INSTALL_HINT}") from None
    return ray


def parse_address(address: str | None) -> tuple[str, str | None, int | None]:
    """``(kind, host, port)`` of a ``ray_address``: ("local", None, None) for None, ("auto", ...)
    for "auto", ("client", host, port) for "ray://HOST:PORT", ("gcs", host, port) for
    "HOST:PORT". Anything else is a ValueError naming the value."""
    if address is None:
        return "local", None, None
    if not isinstance(address, str):
        raise ValueError(f"ray_address must be None or a string, got {address!r}")
    if address == "auto":
        return "auto", None, None
    kind, rest = ("client", address[len("ray://"):]) if address.startswith("ray://") else ("gcs", address)
    host, sep, port = rest.rpartition(":")
    if not sep or not host or "/" in rest or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"ray_address must be None (start a local Ray), 'auto' (the cluster `ray start` "
                         f"joined on this machine), 'ray://HOST:PORT' (Ray Client) or 'HOST:PORT' (the "
                         f"head node's GCS), got {address!r}")
    return kind, host.strip("[]"), int(port)


def _check_reachable(address: str, host: str, port: int, timeout: float = 5.0) -> None:
    """Ray waits for minutes on an address where nothing listens: a plain TCP connection first."""
    try:
        with socket.create_connection((host, port), timeout=timeout):
            pass
    except OSError as e:
        raise RayBackendError(f"cannot reach the Ray cluster at ray_address={address!r}: nothing answers "
                              f"on {host}:{port} ({e}); start it with `ray start --head` there, or leave "
                              "ray_address unset for a local Ray") from None


class _Session:
    """The Ray connection of this process, shared by the sources and evaluators that use it.
    A local Ray started here is shut down when the last of them closes; a session that the
    caller opened (``ray.init`` in a test or a notebook) is left as it is."""

    users = 0
    started_here = False
    lock = threading.Lock()

    @classmethod
    def acquire(cls, address: str | None, num_cpus: int | None):
        ray = import_ray()
        with cls.lock:
            if not ray.is_initialized():
                kind, host, port = parse_address(address)
                if kind == "local":
                    cls._start_local(ray, num_cpus or os.cpu_count() or 1)
                else:
                    if host is not None:
                        _check_reachable(address, host, port)
                    try:
                        ray.init(address=address, logging_level=logging.WARNING)
                    except Exception as e:  # ConnectionError, RuntimeError, version mismatches, ...
                        raise RayBackendError(f"cannot join the Ray cluster at ray_address={address!r}: "
                                              f"{type(e).__name__}: {e}") from None
                cls.started_here = True
            cls.users += 1
        return ray

    @staticmethod
    def _start_local(ray, num_cpus: int, attempts: int = 3) -> None:
        # Ray gives its raylet a fixed 30 s to register; on a machine loaded by other work that
        # can pass, and a second try usually succeeds.
        os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")  # no reports to Ray's servers unasked
        # Ray starts its workers at niceness 15: beside the learner (niceness 0) the actors then
        # get almost no CPU. Worker processes of the process backend run at the learner's.
        os.environ.setdefault("RAY_worker_niceness", "0")
        for attempt in range(1, attempts + 1):
            try:  # address="local": a new Ray on this machine even where RAY_ADDRESS is set
                ray.init(address="local", num_cpus=num_cpus, include_dashboard=False,
                         logging_level=logging.WARNING)
                return
            except Exception as e:
                ray.shutdown()
                if attempt == attempts:
                    raise RayBackendError(f"could not start a local Ray ({attempts} tries): "
                                          f"{type(e).__name__}: {e}") from None
                log.warning("starting a local Ray failed (%s); trying again", e)

    @classmethod
    def release(cls) -> None:
        ray = import_ray()
        with cls.lock:
            cls.users = max(0, cls.users - 1)
            if cls.users == 0 and cls.started_here:
                cls.started_here = False
                if ray.is_initialized():
                    ray.shutdown()


def connect(address: str | None = None, num_cpus: int | None = None):
    """Joins Ray for this process (``address`` as ``ray_address``; None starts a local Ray with
    ``num_cpus``, by default the machine's cores) and returns the ``ray`` module. Sources and
    evaluators made while connected share the session; :func:`disconnect` releases it."""
    return _Session.acquire(address, num_cpus)


def disconnect() -> None:
    _Session.release()


def _kill(ray, actor) -> None:
    try:
        ray.kill(actor, no_restart=True)
    except Exception:  # already gone
        pass


# ---------------------------------------------------------------------- exploration

class _Explorer:
    """One exploration worker (a Ray actor): the body of ``collect._worker_main`` in a class."""

    def __init__(self, worker: int, env_kwargs: dict, settings, seed: int, noise: float,
                 cache_size: int, torch_threads: int):
        import torch

        from .sac import ActorModel
        torch.set_num_threads(torch_threads)
        torch.manual_seed(seed)
        self.worker, self.noise = worker, noise
        self.env = make_env(env_kwargs, cache_size)
        self.actor = ActorModel.for_env(settings, self.env)
        self.rng = np.random.default_rng(seed)
        self.first_seed: int | None = seed
        self.version, self.random_actions = -1, True
        self.latest = None  # (version, [weights ref], random_actions): the newest one published
        self.lock = threading.Lock()

    def publish(self, version: int, box: list, random_actions: bool) -> None:
        """Runs beside a running episode (its own concurrency group): noted for the next one."""
        with self.lock:
            if self.latest is None or version > self.latest[0]:
                self.latest = (version, box, random_actions)

    def episode(self, version: int, box: list, random_actions: bool) -> Episode:
        """One episode with the newest weights: those this call carries or a newer published
        version. ``box`` holds the object reference (a reference inside a list is passed as it
        is: the actor fetches the weights only when the version changes)."""
        import ray

        from .sac import load_actor_weights
        self.publish(version, box, random_actions)
        with self.lock:
            version, box, random_actions = self.latest
        if version != self.version:  # Ray's arrays are read-only views of its store: copies
            load_actor_weights(self.actor, {k: np.array(v) for k, v in ray.get(box[0]).items()})
            self.version = version
        self.random_actions = random_actions
        ep = run_episode(self.env, self.actor, self.rng, random_actions=random_actions, noise=self.noise,
                         seed=self.first_seed)
        self.first_seed = None
        ep.info.update(worker=self.worker, version=self.version)
        return ep

    def pid(self) -> int:
        return os.getpid()


class RaySource:
    """``num_workers`` exploration actors (see the module's documentation). ``address``: the
    ``ray_address`` (None: a local Ray with ``num_workers`` CPUs, unless this process already
    has a Ray session, which is then used)."""

    def __init__(self, env_kwargs: dict, settings, seed: int, num_workers: int, noise: float = 0.0,
                 geometry_cache_size: int = 8, torch_threads: int = 1, generation: int = 0, *,
                 address: str | None = None, pipeline: int = PIPELINE):
        if num_workers < 1:
            raise ValueError(f"RaySource needs num_workers >= 1, got {num_workers}")
        self.ray = ray = _Session.acquire(address, num_workers)
        self.closed = False
        self.args = (env_kwargs, settings, noise, geometry_cache_size, torch_threads)
        self.seed, self.generation, self.num_workers, self.pipeline = seed, generation, num_workers, pipeline
        self.actor_class = ray.remote(num_cpus=1, max_restarts=0, concurrency_groups={"control": 1})(_Explorer)
        self.weights = None  # (version, [ref], random_actions) of the last broadcast
        self.pending: dict = {}  # episode ref -> (slot, incarnation)
        self.incarnation = [0] * num_workers
        self.delivered = [False] * num_workers  # the slot's current actor finished an episode
        self.failed_starts = 0
        self.lost_episodes = self.replaced = 0
        self.probe_after = PROBE_AFTER
        self.probes: dict = {}  # liveness call ref -> (slot, incarnation)
        self.last_heard = [time.monotonic()] * num_workers  # the slot's last episode or (re)start
        self.actors = [self._start(k) for k in range(num_workers)]

    def _start(self, slot: int):
        self.last_heard[slot] = time.monotonic()
        env_kwargs, settings, noise, cache_size, threads = self.args
        s = worker_seed(self.seed, slot + self.incarnation[slot] * self.num_workers, self.generation)
        return self.actor_class.remote(slot, env_kwargs, settings, s, noise, cache_size, threads)

    def _submit(self, slot: int) -> None:
        ref = self.actors[slot].episode.remote(*self.weights)
        self.pending[ref] = (slot, self.incarnation[slot])

    def broadcast(self, weights, version, random_actions):
        ref = self.ray.put(weights)  # once per version, whatever the number of actors
        first = self.weights is None
        self.weights = (version, [ref], random_actions)
        for slot, actor in enumerate(self.actors):
            if first:
                for _ in range(self.pipeline):
                    self._submit(slot)
            else:
                actor.publish.options(concurrency_group="control").remote(*self.weights)

    def _replace(self, slot: int, error: Exception) -> None:
        if self.delivered[slot]:
            self.failed_starts = 0
        else:
            self.failed_starts += 1
            if self.failed_starts > MAX_FAILED_STARTS:
                raise WorkerError(f"exploration actors died {self.failed_starts} times in a row before "
                                  f"finishing an episode (is the same endoarch build installed on every "
                                  f"machine? see docs/distributed.md); the last one (worker {slot}):\n{error}")
        self.lost_episodes += 1
        self.replaced += 1
        first = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
        log.warning("exploration actor %d died (%s: %s); its episode in flight is lost; starting a "
                    "replacement", slot, type(error).__name__, first)
        for ref in [r for r, (s, _) in self.pending.items() if s == slot]:
            del self.pending[ref]  # the dead actor's queued calls never run
        for ref in [r for r, (s, _) in self.probes.items() if s == slot]:
            del self.probes[ref]
        _kill(self.ray, self.actors[slot])
        self.incarnation[slot] += 1
        self.delivered[slot] = False
        self.actors[slot] = self._start(slot)
        for _ in range(self.pipeline):
            self._submit(slot)

    def collect(self, timeout: float = 0.0) -> list[Episode]:
        if self.closed:
            raise WorkerError("collect() on a closed RaySource")
        if not self.pending:
            if self.weights is None:  # as worker processes: nothing until the first weights
                time.sleep(max(0.0, timeout))
            return []
        ray = self.ray
        refs = list(self.pending)
        ready, _ = ray.wait(refs, num_returns=1, timeout=max(0.0, timeout))
        if ready:
            ready, _ = ray.wait(refs, num_returns=len(refs), timeout=0)
        out = []
        for ref in ready:
            if ref not in self.pending:  # dropped with an actor replaced in this loop
                continue
            slot, inc = self.pending.pop(ref)
            try:
                ep = ray.get(ref)
            except ray.exceptions.RayTaskError as e:  # an exception inside the actor: a bug
                raise WorkerError(f"exploration worker {slot} failed:\n{e}") from None
            except ray.exceptions.RayError as e:  # the actor is gone (killed, OOM, crashed)
                if inc == self.incarnation[slot]:
                    self._replace(slot, e)
                continue
            self.delivered[slot] = True
            self.failed_starts = 0
            self.last_heard[slot] = time.monotonic()
            out.append(ep)
            self._submit(slot)
        self._check_liveness()
        return out

    def _check_liveness(self) -> None:
        """Asks the actors silent for ``probe_after`` seconds whether they live; replaces those
        whose answer is that they died. A live actor's answer (its episode is only slow) restarts
        its clock."""
        ray, now = self.ray, time.monotonic()
        asked = {s for s, _ in self.probes.values()}
        for slot, actor in enumerate(self.actors):
            if slot not in asked and now - self.last_heard[slot] > self.probe_after:
                ref = actor.pid.options(concurrency_group="control").remote()
                self.probes[ref] = (slot, self.incarnation[slot])
        if not self.probes:
            return
        ready, _ = ray.wait(list(self.probes), num_returns=len(self.probes), timeout=0)
        for ref in ready:
            if ref not in self.probes:  # dropped with an actor replaced in this loop
                continue
            slot, inc = self.probes.pop(ref)
            try:
                ray.get(ref)
            except ray.exceptions.RayError as e:
                if inc == self.incarnation[slot]:
                    self._replace(slot, e)
                continue
            if inc == self.incarnation[slot]:
                self.last_heard[slot] = time.monotonic()

    def close(self):
        if self.closed:
            return
        self.closed = True
        self.pending.clear()
        self.probes.clear()
        for actor in self.actors:
            _kill(self.ray, actor)
        self.weights = None
        _Session.release()


# ---------------------------------------------------------------------- evaluation

class _Evaluator:
    """One evaluation worker (a Ray actor): runs single fixed episodes of an evaluation job."""

    def __init__(self, torch_threads: int):
        import torch
        torch.set_num_threads(torch_threads)
        self.job_id, self.job = None, None

    def episode(self, box: list, index: int) -> dict:
        import ray

        from .evaluation import eval_env, eval_episode, records_episode
        if box[0].hex() != self.job_id:  # a new job: its controller factory is unpickled once
            self.job, self.job_id = ray.get(box[0]), box[0].hex()
        j = self.job
        env = eval_env(j["env_kwargs"], j["evalset"], j["cache_size"])
        return eval_episode(env, j["make_controller"], index, eval_seed=j["eval_seed"],
                            evalset=j["evalset"], record=records_episode(j["record"], index))

    def pid(self) -> int:
        return os.getpid()


class RayEvaluation:
    """One evaluation in progress on a :class:`RayEvaluator`: ``poll(timeout)`` -> the records
    in index order once every episode is done, else None."""

    def __init__(self, pool: "RayEvaluator", job: dict, n: int, progress: Callable | None):
        self.pool, self.n, self.progress = pool, n, progress
        self.box = [pool.ray.put(job)]  # once per evaluation, whatever the number of actors
        self.records: list = [None] * n
        self.done = 0
        self.todo = list(range(n - 1, -1, -1))  # popped from the end: index order
        self.pending: dict = {}  # ref -> (slot, incarnation, index)
        self._top_up()

    def _top_up(self) -> None:
        """Keeps ``pipeline`` episodes queued on every actor while episodes remain."""
        queued = [0] * len(self.pool.actors)
        for slot, _, _ in self.pending.values():
            queued[slot] += 1
        for slot in range(len(queued)):
            for _ in range(self.pool.pipeline - queued[slot]):
                if not self.todo:
                    return
                i = self.todo.pop()
                ref = self.pool.actors[slot].episode.remote(self.box, i)
                self.pending[ref] = (slot, self.pool.incarnation[slot], i)

    def poll(self, timeout: float = 0.0) -> list[dict] | None:
        ray, pool = self.pool.ray, self.pool
        deadline = time.monotonic() + max(0.0, timeout)
        while self.pending:
            refs = list(self.pending)
            ready, _ = ray.wait(refs, num_returns=1, timeout=max(0.0, deadline - time.monotonic()))
            if not ready:
                return None
            ready, _ = ray.wait(refs, num_returns=len(refs), timeout=0)
            for ref in ready:
                if ref not in self.pending:  # dropped with an actor replaced in this loop
                    continue
                slot, inc, i = self.pending.pop(ref)
                try:
                    rec = ray.get(ref)
                except ray.exceptions.RayTaskError as e:  # an exception inside the actor: a bug
                    raise RuntimeError(f"evaluation of episode {i} failed:\n{e}") from None
                except ray.exceptions.RayError as e:  # the actor is gone: its episodes run again
                    lost = [i]
                    if inc == pool.incarnation[slot]:
                        gone = [r for r, (s, _, _) in self.pending.items() if s == slot]
                        lost += [self.pending.pop(r)[2] for r in gone]
                        pool._replace(slot, e, sorted(lost))
                    self.todo.extend(sorted(lost, reverse=True))  # the lowest indices first
                    continue
                pool.failed_starts = 0
                self.records[i] = rec
                self.done += 1
                if self.progress is not None:
                    self.progress(self.done, self.n)
            self._top_up()
        return self.records


class RayEvaluator:
    """``workers`` evaluation actors. It joins Ray when made (the cluster of ``address``, or the
    session this process has); the actors start on first use and are kept between evaluations,
    so that their environments and geometry caches are reused. ``num_cpus``: Ray CPUs per actor
    (0 beside a training run's exploration actors, which hold the CPUs; 1 on its own)."""

    def __init__(self, workers: int, *, address: str | None = None, num_cpus: float = 1.0,
                 torch_threads: int = 1, pipeline: int = PIPELINE):
        if workers < 1:
            raise ValueError(f"RayEvaluator needs workers >= 1, got {workers}")
        self.workers, self.num_cpus = workers, num_cpus
        self.torch_threads, self.pipeline = torch_threads, pipeline
        self.actors: list = []
        self.incarnation = [0] * workers
        self.failed_starts = 0
        self.replaced = 0
        self.ray = _Session.acquire(address, workers)
        self.actor_class = self.ray.remote(num_cpus=num_cpus, max_restarts=0,
                                           scheduling_strategy="SPREAD")(_Evaluator)

    def connect(self) -> None:
        """Starts the actors (done by the first evaluation otherwise)."""
        if self.ray is None:
            raise RuntimeError("this RayEvaluator is closed")
        if not self.actors:
            self.actors = [self.actor_class.remote(self.torch_threads) for _ in range(self.workers)]

    def _replace(self, slot: int, error: Exception, lost: list[int]) -> None:
        self.failed_starts += 1
        if self.failed_starts > MAX_FAILED_STARTS * self.workers:
            raise RuntimeError(f"evaluation actors died {self.failed_starts} times in a row without "
                               f"finishing an episode; the last one (worker {slot}):\n{error}")
        self.replaced += 1
        first = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
        log.warning("evaluation actor %d died (%s: %s); episodes %s run again on a replacement",
                    slot, type(error).__name__, first, lost)
        _kill(self.ray, self.actors[slot])
        self.incarnation[slot] += 1
        self.actors[slot] = self.actor_class.remote(self.torch_threads)

    def start(self, make_controller: Callable, env_kwargs: dict, n: int, *, eval_seed: int = 1_000_000,
              evalset: str | None = None, record: bool | int = False, cache_size: int = 8,
              progress: Callable | None = None) -> RayEvaluation:
        """Starts the evaluation of :func:`~endoarch.rl.evaluation.evaluate` with these arguments
        (``make_controller`` must pickle: a lambda or a picklable class); returns at once."""
        self.connect()
        job = {"make_controller": make_controller, "env_kwargs": dict(env_kwargs), "eval_seed": int(eval_seed),
               "evalset": evalset, "record": record, "cache_size": int(cache_size)}
        return RayEvaluation(self, job, n, progress)

    def map(self, make_controller: Callable, env_kwargs: dict, n: int, **kw) -> list[dict]:
        """The per-episode records of the evaluation (blocks until all are done)."""
        run = self.start(make_controller, env_kwargs, n, **kw)
        while True:
            records = run.poll(timeout=1.0)
            if records is not None:
                return records

    def close(self) -> None:
        if self.ray is None:
            return
        for actor in self.actors:
            _kill(self.ray, actor)
        self.actors = []
        self.ray = None
        _Session.release()
