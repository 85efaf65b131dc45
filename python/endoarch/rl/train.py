"""The training loop: exploration workers -> episode replay -> SAC updates -> evaluation.

A run directory holds ``config.json`` (the resolved config), ``episodes.csv`` (one row per
exploration episode), ``eval.csv`` (one row per evaluation), ``tb/`` (TensorBoard),
``last.pt`` + ``replay.npz`` (the resume point), ``best.pt`` (the best evaluation's policy),
``curves.png`` and ``summary.json``.

Resume (``train(resume=run_dir)``) restores networks, optimisers, temperature, counters, the
learner's random states and the replay (all of it, or the newest ``checkpoint_replay_episodes``
episodes). Workers restart with fresh environment seeds (a new generation), so a resumed run
continues the same experiment but not bit for bit the same trajectory.

A run killed at any moment (SIGKILL included) resumes from its last checkpoint: only the
episodes and updates since then are lost. Every file is written to ``NAME.tmp``, fsynced and
renamed over ``NAME``, so a kill mid-write leaves the previous file whole. ``replay.npz`` and
``last.pt`` carry the same token; the replay is renamed first, so a kill between the two renames
leaves a complete ``last.pt.tmp`` that resume rolls forward. On resume, ``episodes.csv`` and
``eval.csv`` are cut back to the rows the checkpoint counts (the lost episodes' and evaluations'
rows go) and TensorBoard hides the lost steps, so the logs continue without duplicates.
"""

from __future__ import annotations

import csv
import json
import math
import os
import random
import secrets
import time
from collections import deque
from datetime import datetime
from io import StringIO
from pathlib import Path

import numpy as np
import torch

from ..provenance import provenance
from .collect import InlineSource, ProcessSource, env_spaces
from .config import TrainConfig
from .evaluation import BackgroundEvaluator, evaluate
from .networks import space_size
from .replay import EpisodeReplay
from .sac import SAC, ActorModel, Policy

EPISODE_FIELDS = ["episode", "env_steps", "updates", "wall_s", "return", "steps", "success",
                  "path_ratio", "trajectory_length", "average_translation_speed",
                  "max_contact_force", "geometry_id", "target_branch", "sim_error", "worker", "version"]
EVAL_FIELDS = ["env_steps", "episodes", "updates", "wall_s", "eval_episodes", "success", "return",
               "average_translation_speed", "trajectory_length", "trajectory_length_success",
               "path_ratio", "max_contact_force", "mean_contact_force", "sim_errors"]


def _next_multiple(count: int, interval: int) -> int:
    """The smallest multiple of ``interval`` above ``count``."""
    return (count // interval + 1) * interval


class CheckpointError(ValueError):
    """A run directory's checkpoint cannot be resumed from (missing, truncated, corrupt or
    mismatched files). A ValueError, so the command line reports it as a one-line error."""


def _write_durably(path: Path, write) -> Path:
    """``write(file)`` into ``PATH.tmp``, flushed and fsynced; returns the temporary path."""
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        write(f)
        f.flush()
        os.fsync(f.fileno())
    return tmp


def _commit(tmp: Path, path: Path) -> None:
    os.replace(tmp, path)  # atomic: readers see the whole old file or the whole new one
    fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(fd)  # the rename itself survives a power cut
    finally:
        os.close(fd)


def _atomic_write(path: Path, write) -> None:
    _commit(_write_durably(path, write), path)


def _atomic_text(path: Path, text: str) -> None:
    _atomic_write(path, lambda f: f.write(text.encode()))


#: the files of a run directory that are written through NAME.tmp
_ATOMIC_FILES = ("last.pt", "replay.npz", "best.pt", "summary.json", "config.json", "episodes.csv",
                 "eval.csv")


class _CsvLog:
    """An append-only CSV log. Opening it keeps the header and the first ``keep`` rows, the ones
    the (resumed) checkpoint counts: rows written after it belong to work a kill lost."""

    def __init__(self, path: Path, fields: list[str], keep: int = 0):
        rows = []
        if path.exists():
            with open(path, newline="") as f:
                rows = list(csv.reader(f))
        if len(rows) > keep + 1:
            buf = StringIO(newline="")
            csv.writer(buf).writerows(rows[:keep + 1])
            _atomic_text(path, buf.getvalue())
        self.f = open(path, "a", newline="")
        self.w = csv.DictWriter(self.f, fieldnames=fields, extrasaction="ignore")
        if not rows:
            self.w.writeheader()

    def row(self, d: dict) -> None:
        self.w.writerow(d)
        self.f.flush()

    def sync(self) -> None:
        self.f.flush()
        os.fsync(self.f.fileno())

    def close(self):
        self.f.close()


def _tensorboard(path: Path, purge_step: int | None = None):
    try:
        from torch.utils.tensorboard import SummaryWriter
    except Exception:  # tensorboard is a dependency; a broken install only loses the TB logs
        return None
    # purge_step: TensorBoard hides the earlier session's events from this step on (lost work)
    return SummaryWriter(str(path), purge_step=purge_step)


class Trainer:
    def __init__(self, cfg: TrainConfig, run_dir: Path, progress: bool = True):
        self.cfg, self.run_dir, self.show_progress = cfg.validate(), Path(run_dir), progress
        if cfg.device.startswith("cuda") and not torch.cuda.is_available():
            raise ValueError(f"device={cfg.device!r} but torch sees no CUDA GPU here; pass device=cpu "
                             "(and a cpu-* preset: the paper-* networks are GPU-sized)")
        torch.set_num_threads(cfg.torch_threads)
        torch.manual_seed(cfg.seed)
        random.seed(cfg.seed)
        self.rng = np.random.default_rng(cfg.seed)
        # The networks' and the replay's sizes: those of the environment's spaces.
        self.observation_space, self.action_space = env_spaces(cfg.env_kwargs())
        self.sac = SAC(cfg, self.observation_space, self.action_space)
        self.replay = EpisodeReplay(cfg.replay_episodes, space_size(self.observation_space, "observation_space"),
                                    space_size(self.action_space, "action_space"))
        self.env_steps = self.episodes = self.version = self.generation = 0
        self.wall_before = 0.0  # wall seconds of earlier sessions of this run (resume)
        self.next_eval, self.next_ckpt = cfg.eval_every, cfg.checkpoint_every
        self.best_success = -1.0
        self.evals: list[dict] = []
        self.sim_errors = 0
        self.eval_backend = None  # Ray actors that evaluations are spread over (backend="ray")

    # ------------------------------------------------------------------ checkpoints
    def save(self) -> None:
        cfg = self.cfg
        for log in (getattr(self, "ep_log", None), getattr(self, "eval_log", None)):
            if log is not None:
                log.sync()  # the rows this checkpoint counts are on disk before it is
        replay = self.replay.state(cfg.checkpoint_replay_episodes)
        token = secrets.token_hex(8)
        ckpt = {"config": cfg.to_dict(), "sac": self.sac.state_dict(),
                "counters": {"env_steps": self.env_steps, "episodes": self.episodes,
                             "version": self.version, "generation": self.generation,
                             "wall_s": self.wall(), "next_eval": self.next_eval,
                             "next_ckpt": self.next_ckpt, "best_success": self.best_success,
                             "sim_errors": self.sim_errors},
                "evals": self.evals,
                "replay": {"token": token, "episodes": len(replay["lengths"]),
                           "steps": int(replay["lengths"].sum())},
                "rng": {"numpy": self.rng.bit_generator.state, "torch": torch.get_rng_state(),
                        "python": random.getstate()}}
        # Both files complete on disk first, then the replay's rename, then last.pt's: a kill
        # between the renames leaves a whole last.pt.tmp matching replay.npz (load rolls it forward).
        replay_tmp = _write_durably(self.run_dir / "replay.npz", lambda f: np.savez(f, token=token, **replay))
        ckpt_tmp = _write_durably(self.run_dir / "last.pt", lambda f: torch.save(ckpt, f))
        _commit(replay_tmp, self.run_dir / "replay.npz")
        _commit(ckpt_tmp, self.run_dir / "last.pt")

    def _read_checkpoint(self, path: Path) -> dict:
        try:
            ckpt = torch.load(path, weights_only=False)
            missing = {"sac", "counters", "evals", "rng"} - set(ckpt)
        except Exception as e:  # torch/zip/pickle internals: say what is wrong, not where
            raise CheckpointError(f"{path} is unreadable (truncated or corrupt?): {type(e).__name__}: "
                                  f"{str(e).splitlines()[0] if str(e) else ''}; this run cannot resume "
                                  "from it") from None
        if missing:
            raise CheckpointError(f"{path} is not a training checkpoint (no {', '.join(sorted(missing))})")
        return ckpt

    def _read_replay(self, path: Path) -> dict[str, np.ndarray]:
        if not path.exists():
            raise CheckpointError(f"{path} is missing: last.pt cannot resume without its replay")
        try:
            with np.load(path) as z:
                return {k: z[k] for k in z.files}
        except Exception as e:
            raise CheckpointError(f"{path} is unreadable (truncated or corrupt?): {type(e).__name__}: "
                                  f"{e}; this run cannot resume from it") from None

    def load(self) -> None:
        last = self.run_dir / "last.pt"
        ckpt = self._read_checkpoint(last)
        replay = self._read_replay(self.run_dir / "replay.npz")
        saved = ckpt.get("replay")  # absent in checkpoints from before the token
        token = str(replay.pop("token")) if "token" in replay else None
        if saved is not None and saved["token"] != token:
            # A kill between a save's two renames: its last.pt.tmp is whole and matches the replay.
            pending = last.with_name("last.pt.tmp")
            try:
                newer = self._read_checkpoint(pending)
            except CheckpointError:
                newer = {}
            if newer.get("replay", {}).get("token") != token:
                raise CheckpointError(f"{self.run_dir}: replay.npz does not belong to last.pt (and no "
                                      "matching last.pt.tmp): this run cannot resume")
            _commit(pending, last)
            ckpt, saved = newer, newer["replay"]
        if saved is not None and (len(replay["lengths"]), int(replay["lengths"].sum())) != \
                (saved["episodes"], saved["steps"]):
            raise CheckpointError(f"{self.run_dir}: replay.npz holds {len(replay['lengths'])} episodes, "
                                  f"last.pt saved {saved['episodes']}: this run cannot resume")
        self.sac.load_state_dict(ckpt["sac"])
        c = ckpt["counters"]
        self.env_steps, self.episodes, self.version = c["env_steps"], c["episodes"], c["version"]
        self.generation = c["generation"] + 1
        self.wall_before = c["wall_s"]
        self.next_eval, self.next_ckpt, self.best_success = c["next_eval"], c["next_ckpt"], c["best_success"]
        self.sim_errors = c["sim_errors"]
        self.evals = ckpt["evals"]
        self.rng.bit_generator.state = ckpt["rng"]["numpy"]
        torch.set_rng_state(ckpt["rng"]["torch"])
        random.setstate(ckpt["rng"]["python"])
        self.replay.load_state(replay)
        for name in _ATOMIC_FILES:  # leftovers of writes a kill interrupted
            self.run_dir.joinpath(name + ".tmp").unlink(missing_ok=True)

    def save_policy(self, path: Path, weights: dict | None = None, env_steps: int | None = None) -> None:
        """The policy (the current one, or actor `weights` taken at `env_steps`) as a loadable file."""
        actor = self.sac.actor.state_dict() if weights is None else {k: torch.as_tensor(v) for k, v in weights.items()}
        policy = {"config": self.cfg.to_dict(), "actor": actor,
                  "env_steps": self.env_steps if env_steps is None else env_steps, "evals": self.evals}
        _atomic_write(Path(path), lambda f: torch.save(policy, f))

    def wall(self) -> float:
        return self.wall_before + (time.time() - self.t0)

    # ------------------------------------------------------------------ evaluation
    def evaluate(self) -> dict:
        """Evaluates the current policy here, in the learner (which pauses meanwhile)."""
        cfg = self.cfg
        actor = ActorModel(cfg, self.observation_space, self.action_space)
        actor.load_state_dict(self.sac.actor.state_dict())
        summary, _ = evaluate(lambda env: Policy(actor, deterministic=True), cfg.eval_env_kwargs(),
                              cfg.eval_episodes, eval_seed=cfg.eval_seed, evalset=cfg.evalset,
                              cache_size=cfg.geometry_cache_size, backend=self.eval_backend)
        return self._record_eval(summary, self._eval_meta(), self.sac.actor_weights())

    def _eval_meta(self) -> dict:
        """The training counters an evaluation of the current policy is logged with."""
        return {"env_steps": self.env_steps, "episodes": self.episodes, "updates": self.sac.updates,
                "wall_s": round(self.wall(), 1)}

    def _record_eval(self, summary: dict, meta: dict, weights: dict) -> dict:
        """Logs an evaluation of the policy `weights` taken at `meta`; keeps it as best.pt if best."""
        row = {**summary, "eval_episodes": summary["episodes"], **meta}
        self.evals.append(row)
        self.eval_log.row(row)
        if self.tb is not None:
            for k in ("success", "average_translation_speed", "trajectory_length", "max_contact_force", "return"):
                self.tb.add_scalar(f"eval/{k}", row[k], meta["env_steps"])
        if summary["success"] > self.best_success:
            self.best_success = summary["success"]
            self.save_policy(self.run_dir / "best.pt", weights, meta["env_steps"])
        try:
            from .plots import plot_runs
            plot_runs([self.run_dir], self.run_dir / "curves.png")
        except Exception as e:  # a plotting problem must not end a training run
            print(f"[endoarch-train] plotting failed: {e}")
        return row

    # ------------------------------------------------------------------ the loop
    def run(self) -> dict:
        """Explores, updates, evaluates and checkpoints until total_steps (or max_minutes), then
        evaluates the final policy, saves the run and returns its summary."""
        cfg = self.cfg
        self.t0 = time.time()
        deadline = None if cfg.max_minutes is None else self.t0 + 60.0 * cfg.max_minutes
        self._open_logs()
        source = self._episode_source()
        self.evaluator = self._background_evaluator()
        progress = _Progress(self)
        stop_reason = "total_steps"
        finished = False  # the loop ended normally (not by an exception)
        try:
            self._broadcast(source)
            while self.env_steps < cfg.total_steps:
                if deadline is not None and time.time() >= deadline:
                    stop_reason = "max_minutes"
                    break
                progress.advance(self._collect(source))
                self._update()
                self._sync_weights(source)
                self._evaluate_when_due()
                self._checkpoint_when_due()
                progress.report()
            if stop_reason == "total_steps":
                # A run of N steps makes exactly the updates N steps are due, however far the
                # learner lagged behind its workers (or a checkpoint it resumed from) at the end.
                while self.sac.updates < self._due_updates():
                    self._update()
            finished = True
        finally:
            source.close()
            progress.close()
            if self.evaluator is not None and not finished:
                self.evaluator.close()
        self._final_evaluation()
        self.save()
        summary = self._summary(stop_reason)
        _atomic_text(self.run_dir / "summary.json", json.dumps(summary, indent=2, default=str))
        self._close_logs()
        return summary

    # ------------------------------------------------------------------ the loop's steps
    def _open_logs(self) -> None:
        # Logs continue from the checkpoint's counters (a fresh run: from nothing).
        self.ep_log = _CsvLog(self.run_dir / "episodes.csv", EPISODE_FIELDS, keep=self.episodes)
        self.eval_log = _CsvLog(self.run_dir / "eval.csv", EVAL_FIELDS, keep=len(self.evals))
        self.tb = _tensorboard(self.run_dir / "tb",
                               purge_step=self.env_steps + 1 if self.generation else None)
        self.recent: deque = deque(maxlen=100)
        self.recent_ratio: deque = deque(maxlen=100)
        self.last_losses: dict = {}
        # Share of clipped TD targets over all updates since the last log row: the losses are
        # logged from the last update only, and a bound that acts now and then would not show.
        self.clipped_sum, self.clipped_updates = 0.0, 0

    def _close_logs(self) -> None:
        self.ep_log.close()
        self.eval_log.close()
        if self.tb is not None:
            self.tb.close()

    def _episode_source(self):
        """Where exploration runs (cfg.backend); with Ray, also the actors evaluations use."""
        cfg = self.cfg
        env_kwargs = cfg.env_kwargs()
        if cfg.backend == "ray":
            from .ray_backend import RayEvaluator, RaySource
            source = RaySource(env_kwargs, cfg, cfg.seed, cfg.num_workers, cfg.exploration_noise,
                               cfg.geometry_cache_size, cfg.torch_threads, self.generation,
                               address=cfg.ray_address)
            # 0 CPUs: the exploration actors hold the cluster's; evaluations are short bursts beside them
            self.eval_backend = RayEvaluator(cfg.num_workers, address=cfg.ray_address, num_cpus=0,
                                             torch_threads=cfg.torch_threads)
            return source
        if cfg.num_workers == 0 or cfg.backend == "inline":
            return InlineSource(env_kwargs, cfg, cfg.seed, cfg.exploration_noise, cfg.geometry_cache_size,
                                self.generation)
        return ProcessSource(env_kwargs, cfg, cfg.seed, cfg.num_workers, cfg.exploration_noise,
                             cfg.geometry_cache_size, cfg.torch_threads, self.generation,
                             bounded=cfg.max_update_lag is not None)

    def _background_evaluator(self) -> BackgroundEvaluator | None:
        cfg = self.cfg
        if not cfg.eval_in_background:
            return None
        return BackgroundEvaluator(cfg, cfg.eval_env_kwargs(), cfg.eval_episodes, eval_seed=cfg.eval_seed,
                                   evalset=cfg.evalset, cache_size=cfg.geometry_cache_size,
                                   backend=self.eval_backend)

    def _collect(self, source) -> int:
        """Takes in the episodes that exploration has finished; returns their steps. Waits (up to
        0.5 s) for one only when no update is due, and takes none while the learner is more than
        max_update_lag updates behind (the workers then wait, their episode queue full)."""
        behind = self._due_updates() - self.sac.updates
        if self.cfg.max_update_lag is not None and behind > self.cfg.max_update_lag:
            return 0
        before = self.env_steps
        for ep in source.collect(timeout=0.0 if behind > 0 else 0.5):
            self._on_episode(ep)
        return self.env_steps - before

    def _on_episode(self, ep) -> None:
        self.replay.add(ep)
        self.env_steps += len(ep)
        self.episodes += 1
        if ep.info.get("sim_error"):
            self.sim_errors += 1
        self._log_episode(ep)

    def _log_episode(self, ep) -> None:
        i = ep.info
        self.recent.append(float(i.get("success", False)))
        self.recent_ratio.append(float(i.get("path_ratio", 1.0)))
        self.ep_log.row({"episode": self.episodes, "env_steps": self.env_steps, "updates": self.sac.updates,
                         "wall_s": round(self.wall(), 2), "steps": len(ep), **i})
        if self.tb is not None and self.episodes % self.cfg.log_every_episodes == 0:
            self.tb.add_scalar("explore/success_rate", float(np.mean(self.recent)), self.env_steps)
            self.tb.add_scalar("explore/path_ratio", float(np.mean(self.recent_ratio)), self.env_steps)
            self.tb.add_scalar("explore/return", i.get("return", 0.0), self.env_steps)
            self.tb.add_scalar("train/alpha", self.sac.alpha, self.env_steps)
            if self.last_losses:
                for k, v in self.last_losses.items():
                    if k == "q_target_clipped" and self.clipped_updates:
                        v = self.clipped_sum / self.clipped_updates
                    self.tb.add_scalar(f"train/{k}", v, self.env_steps)
                self.clipped_sum, self.clipped_updates = 0.0, 0

    def _due_updates(self) -> int:
        """Updates the run should have made by now: one per steps_per_update after heat-up."""
        cfg = self.cfg
        if self.env_steps < cfg.heatup_steps or len(self.replay) == 0:
            return 0
        return int((self.env_steps - cfg.heatup_steps) / cfg.steps_per_update) + 1

    def _update(self) -> None:
        """The gradient updates due, at most 25 per call, so that episodes keep flowing in."""
        cfg = self.cfg
        for _ in range(min(self._due_updates() - self.sac.updates, 25)):
            self.sac.set_lr_factor(lr_factor(self.env_steps, cfg.total_steps, cfg.lr_end_factor))
            batch = self.replay.sample(self.rng, cfg.batch_size, cfg.sampling, cfg.window, cfg.burn_in)
            self.last_losses = self.sac.update(batch)
            self.updates_since_sync += 1
            if "q_target_clipped" in self.last_losses:
                self.clipped_sum += self.last_losses["q_target_clipped"]
                self.clipped_updates += 1
            if not all(math.isfinite(v) for v in self.last_losses.values()):
                raise FloatingPointError(f"non-finite SAC losses {self.last_losses} at update "
                                         f"{self.sac.updates}: lower lr or raise grad_clip")

    def _sync_weights(self, source) -> None:
        """New weights to exploration every weight_sync_every updates, and when heat-up ends."""
        if self.updates_since_sync >= self.cfg.weight_sync_every or \
                (self.heating and self.env_steps >= self.cfg.heatup_steps):
            self._broadcast(source)

    def _broadcast(self, source) -> None:
        """The current policy's weights, as a new version, to exploration."""
        self.version += 1
        self.heating = self.env_steps < self.cfg.heatup_steps  # heat-up: uniformly random actions
        self.updates_since_sync = 0
        source.broadcast(self.sac.actor_weights(), self.version, self.heating)

    def _evaluate_when_due(self) -> None:
        """An evaluation every eval_every steps (in the learner, or submitted to the background
        evaluator unless its previous one still runs), and logs the background one that ended."""
        if self.env_steps >= self.next_eval:
            if self.evaluator is None:
                self.evaluate()
            else:  # skipped while the previous one still runs
                self.evaluator.submit(self._eval_meta(), self.sac.actor_weights())
            # The next multiple of the interval beyond the current count: when exploration ran
            # past several (an evaluation stalled the learner), one evaluation covers them all.
            self.next_eval = _next_multiple(self.env_steps, self.cfg.eval_every)
        if self.evaluator is not None and (done := self.evaluator.poll()) is not None:
            self._record_eval(done[2], done[0], done[1])

    def _checkpoint_when_due(self) -> None:
        if self.env_steps >= self.next_ckpt:
            self.next_ckpt = _next_multiple(self.env_steps, self.cfg.checkpoint_every)  # before save:
            self.save()                                                               # a resume must not redo it

    def _final_evaluation(self) -> None:
        """Logs the background evaluation still running, then evaluates the final policy (unless
        the last evaluation was of it)."""
        if self.evaluator is not None:
            try:  # the running evaluation is logged before the final one (rows stay in order)
                while self.evaluator.busy:
                    done = self.evaluator.poll(timeout=1.0)
                    if done is not None:
                        self._record_eval(done[2], done[0], done[1])
            finally:
                self.evaluator.close()
        if not self.evals or self.evals[-1]["env_steps"] != self.env_steps:
            self.evaluate()
        if self.eval_backend is not None:
            self.eval_backend.close()

    def _summary(self, stop_reason: str) -> dict:
        prov = provenance()
        return {"run_dir": str(self.run_dir), "commit": prov["commit"], "provenance": prov,
                "stop_reason": stop_reason, "env_steps": self.env_steps, "episodes": self.episodes,
                "updates": self.sac.updates, "wall_s": round(self.wall(), 1), "sim_error_episodes": self.sim_errors,
                "best_eval_success": self.best_success, "eval_episodes": self.evals[-1]["eval_episodes"],
                "final_eval": {k: v for k, v in self.evals[-1].items()}}


def lr_factor(env_steps: int, total_steps: int, end_factor: float) -> float:
    """The learning rates' factor: linear from 1 at step 0 to ``end_factor`` at total_steps."""
    return 1.0 - (1.0 - end_factor) * min(1.0, env_steps / total_steps)


class _Progress:
    """A run's progress: a tqdm bar (``Trainer.show_progress``) or else a log line every 30 s;
    the rates are over windows of at least 5 s."""

    def __init__(self, trainer: Trainer):
        t = self.trainer = trainer
        self.bar = None
        if t.show_progress:
            from tqdm import tqdm
            self.bar = tqdm(total=t.cfg.total_steps, initial=t.env_steps, unit="step", dynamic_ncols=True,
                            desc=f"train {t.cfg.embedder}", mininterval=1.0)
        self.rate_t, self.rate_steps, self.rate_updates = time.time(), t.env_steps, t.sac.updates
        self.sps = self.ups = 0.0
        self.last_line = time.time()

    def advance(self, steps: int) -> None:
        if self.bar is not None and steps > 0:
            self.bar.update(steps)

    def report(self) -> None:
        t, now = self.trainer, time.time()
        if now - self.rate_t >= 5.0:
            self.sps = (t.env_steps - self.rate_steps) / (now - self.rate_t)
            self.ups = (t.sac.updates - self.rate_updates) / (now - self.rate_t)
            self.rate_t, self.rate_steps, self.rate_updates = now, t.env_steps, t.sac.updates
        ev = t.evals[-1]["success"] if t.evals else float("nan")
        succ = np.mean(t.recent) if t.recent else 0
        if self.bar is not None:
            self.bar.set_postfix_str(f"succ {succ:.2f} eval {ev:.2f} {self.sps:.0f} st/s {self.ups:.0f} upd/s",
                                     refresh=False)
        elif now - self.last_line >= 30.0:
            self.last_line = now
            print(f"[endoarch-train] {t.env_steps} steps {t.episodes} episodes {t.sac.updates} updates | "
                  f"explore succ {succ:.2f} path ratio {np.mean(t.recent_ratio) if t.recent_ratio else 1:.2f} | "
                  f"eval {ev:.2f} | {self.sps:.0f} steps/s {self.ups:.1f} upd/s | alpha {t.sac.alpha:.3f}",
                  flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def new_run_dir(cfg: TrainConfig) -> Path:
    name = cfg.name or f"{cfg.preset or cfg.embedder}-{datetime.now().strftime('%Y%m%d-%H%M%S')}"
    path = Path(cfg.runs_dir) / name
    if (path / "last.pt").exists():
        raise FileExistsError(f"{path} already holds a run; use --resume {path} or another name")
    path.mkdir(parents=True, exist_ok=True)
    return path


def train(cfg: TrainConfig | None = None, *, resume: str | Path | None = None, progress: bool = True) -> dict:
    """Run (or resume) a training run; returns its summary (also in RUN_DIR/summary.json)."""
    if resume is not None:
        run_dir = Path(resume)
        if not (run_dir / "last.pt").exists():
            raise FileNotFoundError(f"--resume {run_dir}: no last.pt checkpoint there")
        # cfg: the saved config with overrides (e.g. more total_steps), or None for the saved one
        if cfg is None:
            cfg = TrainConfig.from_dict(json.loads((run_dir / "config.json").read_text()))
        trainer = Trainer(cfg, run_dir, progress)
        trainer.load()
    else:
        cfg = cfg or TrainConfig()
        run_dir = new_run_dir(cfg)
        trainer = Trainer(cfg, run_dir, progress)
    _atomic_text(run_dir / "config.json", json.dumps(trainer.cfg.to_dict(), indent=2))
    return trainer.run()


def load_policy(path: str | Path, deterministic: bool = True) -> Policy:
    """A controller (``reset()``, ``act(obs)``) from best.pt / last.pt or a run directory."""
    path = Path(path)
    if path.is_dir():
        path = path / "best.pt" if (path / "best.pt").exists() else path / "last.pt"
    ckpt = torch.load(path, weights_only=False)
    cfg = TrainConfig.from_dict(ckpt["config"])
    actor = ActorModel(cfg, *env_spaces(cfg.env_kwargs()))
    actor.load_state_dict(ckpt["actor"] if "actor" in ckpt else ckpt["sac"]["actor"])
    policy = Policy(actor, deterministic)
    policy.config = cfg
    return policy
