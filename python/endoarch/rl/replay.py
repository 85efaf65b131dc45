"""Replay of whole episodes for recurrent SAC.

An :class:`Episode` keeps ``T + 1`` observations (the last one is the observation after the
final action, so a truncated episode can bootstrap from it), ``T`` actions and rewards, and
whether it ended by termination (target reached: no bootstrap) rather than truncation.

Sampling returns padded, left-aligned sequences (each starts at its own first step, so a
recurrent embedder starts from a zero state at a real step) with a loss mask:

- ``"episodes"``: whole episodes, zero initial state (the paper's scheme);
- ``"windows"``: a window of ``window`` loss steps starting at a uniformly drawn step, preceded
  by up to ``burn_in`` steps that only warm up the recurrent state (mask 0).

Padded steps have mask 0 and contribute nothing to any loss.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np


@dataclass
class Episode:
    obs: np.ndarray          # (T + 1, obs_dim) float32
    actions: np.ndarray      # (T, act_dim) float32
    rewards: np.ndarray      # (T,) float32
    terminated: bool         # True: the last step reached a terminal state (no bootstrap)
    info: dict = field(default_factory=dict)  # the env's final info and worker metadata

    def __post_init__(self):
        self.obs = np.asarray(self.obs, dtype=np.float32)
        self.actions = np.asarray(self.actions, dtype=np.float32)
        self.rewards = np.asarray(self.rewards, dtype=np.float32)
        T = len(self.actions)
        if T < 1 or self.obs.shape[0] != T + 1 or self.rewards.shape != (T,):
            raise ValueError(f"episode needs T >= 1 actions, T rewards and T + 1 observations; got "
                             f"{self.obs.shape[0]} obs, {T} actions, {self.rewards.shape} rewards")

    def __len__(self) -> int:
        return len(self.actions)


class EpisodeReplay:
    """FIFO of whole episodes (capacity in episodes)."""

    def __init__(self, capacity: int, obs_dim: int, act_dim: int):
        if capacity < 1:
            raise ValueError(f"replay capacity must be >= 1 episode, got {capacity}")
        self.capacity, self.obs_dim, self.act_dim = int(capacity), int(obs_dim), int(act_dim)
        self.episodes: deque[Episode] = deque(maxlen=self.capacity)
        self.steps = 0  # transitions currently held

    def __len__(self) -> int:
        return len(self.episodes)

    def add(self, ep: Episode) -> None:
        if ep.obs.shape[1] != self.obs_dim or ep.actions.shape[1] != self.act_dim:
            raise ValueError(f"episode dims {ep.obs.shape[1]}/{ep.actions.shape[1]} != replay "
                             f"{self.obs_dim}/{self.act_dim}")
        if len(self.episodes) == self.capacity:
            self.steps -= len(self.episodes[0])
        self.episodes.append(ep)
        self.steps += len(ep)

    # ------------------------------------------------------------------ sampling
    def sample(self, rng: np.random.Generator, batch_size: int, mode: str = "episodes",
               window: int = 32, burn_in: int = 0) -> dict[str, np.ndarray]:
        """A padded batch: obs (B, L+1, D), actions (B, L, A), rewards (B, L), done (B, L)
        (1 where the step's next state is terminal), mask (B, L) (1 where the step is a loss
        step)."""
        if not self.episodes:
            raise RuntimeError("cannot sample from an empty replay")
        if mode == "episodes":
            idx = rng.integers(len(self.episodes), size=batch_size)
            pieces = [(self.episodes[i], 0, 0, len(self.episodes[i])) for i in idx]
        elif mode == "windows":
            # A uniformly drawn transition is a window's first loss step: episodes are picked in
            # proportion to their length.
            lengths = np.fromiter((len(e) for e in self.episodes), dtype=np.int64, count=len(self.episodes))
            cum = np.cumsum(lengths)
            flat = rng.integers(cum[-1], size=batch_size)
            pieces = []
            for f in flat:
                i = int(np.searchsorted(cum, f, side="right"))
                start = int(f - (cum[i - 1] if i else 0))
                ep = self.episodes[i]
                begin = max(0, start - burn_in)
                end = min(len(ep), start + window)
                pieces.append((ep, begin, start, end))
        else:
            raise ValueError(f"sampling mode must be 'episodes' or 'windows', got {mode!r}")

        L = max(end - begin for _, begin, _, end in pieces)
        B = len(pieces)
        obs = np.zeros((B, L + 1, self.obs_dim), np.float32)
        act = np.zeros((B, L, self.act_dim), np.float32)
        rew = np.zeros((B, L), np.float32)
        done = np.zeros((B, L), np.float32)
        mask = np.zeros((B, L), np.float32)
        for b, (ep, begin, start, end) in enumerate(pieces):
            n = end - begin
            obs[b, :n + 1] = ep.obs[begin:end + 1]
            act[b, :n] = ep.actions[begin:end]
            rew[b, :n] = ep.rewards[begin:end]
            mask[b, start - begin:n] = 1.0
            if ep.terminated and end == len(ep):
                done[b, n - 1] = 1.0
        return {"obs": obs, "actions": act, "rewards": rew, "done": done, "mask": mask}

    # ------------------------------------------------------------------ persistence
    def state(self, last: int | None = None) -> dict[str, np.ndarray]:
        """The newest ``last`` episodes (all when None) as flat arrays (for a checkpoint)."""
        eps = list(self.episodes)[-last:] if last else list(self.episodes)
        if not eps:
            return {"lengths": np.zeros(0, np.int64)}
        return {"lengths": np.array([len(e) for e in eps], np.int64),
                "obs": np.concatenate([e.obs for e in eps]),
                "actions": np.concatenate([e.actions for e in eps]),
                "rewards": np.concatenate([e.rewards for e in eps]),
                "terminated": np.array([e.terminated for e in eps], bool)}

    def load_state(self, state: dict[str, np.ndarray]) -> None:
        self.episodes.clear()
        self.steps = 0
        o = a = 0
        for k, T in enumerate(state["lengths"]):
            T = int(T)
            self.add(Episode(state["obs"][o:o + T + 1], state["actions"][a:a + T],
                             state["rewards"][a:a + T], bool(state["terminated"][k])))
            o += T + 1
            a += T
