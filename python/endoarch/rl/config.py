"""Training configuration: one typed dataclass, named presets, files and command-line overrides.

Every field is documented where it is declared. A run directory stores the resolved config as
``config.json``; ``endoarch-train --config FILE|PRESET key=value ...`` builds one.
"""

from __future__ import annotations

import ast
import dataclasses
import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from endoarch.sim import SimulationOptions
from endoarch.sim.options import to_core


@dataclass
class TrainConfig:
    # ---------------------------------------------------------------- the task (environment)
    arch_types: list[str] = field(default_factory=lambda: ["I", "II", "IV", "V", "VI", "VII"])
    """Arch types of the training distribution (the paper: all six; V = Va/Vb)."""
    seeds: list[int] | None = None
    """Arch seeds to draw from; None = every seed of seed_range (the paper's full variation)."""
    seed_range: list[int] | None = None
    """[lo, hi) of the training arch seeds when seeds is None (None: all of [0, 2**31))."""
    eval_seed_range: list[int] | None = None
    """[lo, hi) of the evaluation episodes' arch seeds (None: those of training): a range disjoint
    from seed_range (and seeds) evaluates on arches never trained on."""
    geometry_change_interval: int = 1
    """Training episodes per geometry (1: a new arch every episode, the paper's). Evaluation
    always draws a new one per episode."""
    width_scale: list[float] = field(default_factory=lambda: [0.7, 1.3])
    """Width scale interval [lo, hi] (a single number as [x, x])."""
    height_scale: list[float] = field(default_factory=lambda: [0.7, 1.3])
    """Height scale interval [lo, hi]."""
    diameter_scale: float = 0.75
    """Vessel diameter scale (the paper's training set uses 0.75)."""
    target_branches: list[str] | None = None
    """Restrict targets to these branches (None: every supra-aortic branch)."""
    friction: float = SimulationOptions().contact.friction
    """Coulomb wall friction coefficient (the environment's ``friction``; default: the
    simulation's)."""
    max_insertion_force: float = 0.0
    """Push limit at the insertion point (N); 0 (default) = kinematic insertion, as the paper's
    simulator; 2 = a hand's push (deep branch targets need 5-30 N: see ``AorticArchNav``)."""
    sim_options: dict[str, Any] = field(default_factory=dict)
    """Further simulation options by their ``endoarch.sim.SimulationOptions`` names (mm), e.g.
    ``{"substeps": 4}``: the environment's ``sim_options`` (friction and max_insertion_force are
    the fields above)."""
    max_episode_steps: int = 150
    """Training episode length in control steps (paper: 150 = 20 s at 7.5 Hz)."""
    geometry_cache_size: int = 8
    """Geometries (mesh + distance field, about 60 MB each) each process keeps in memory."""

    # ---------------------------------------------------------------- networks
    embedder: str = "lstm"
    """Observation embedder: "lstm" (the paper's), "ff" (feedforward) or "none"."""
    embed_dim: int = 500
    """LSTM units / feedforward embedder width."""
    hidden: list[int] = field(default_factory=lambda: [900, 900, 900, 900])
    """Hidden layers of the policy and of each Q network."""

    # ---------------------------------------------------------------- SAC
    gamma: float = 0.99
    """Discount factor."""
    tau: float = 0.005
    """Polyak factor of the target networks (target embedder included)."""
    lr: float = 3.2e-4
    """Adam learning rate of the policy, the critics and the temperature."""
    lr_end_factor: float = 0.15
    """The learning rates decay linearly to lr * lr_end_factor at total_steps."""
    embedder_lr: float | None = None
    """Separate learning rate of the embedder (it belongs to the Q1 optimiser); None = lr."""
    reward_scale: float = 1.0
    """Factor on the env's rewards inside the learner (the paper's rewards are ~0.005 per step,
    small next to the entropy bonus; SAC's usual remedy). Logs and evaluations report the env's
    own rewards."""
    init_temperature: float = 1.0
    """Initial entropy temperature alpha (learned)."""
    target_entropy: float = -2.0
    """Target entropy of the temperature loss (-|A|)."""
    grad_clip: float = 10.0
    """Gradient-norm clip per optimiser step (0 = off)."""
    q_target_range: list[float] | None = None
    """[lo, hi]: bounds on the critics' TD targets, in the learner's units (rewards times
    reward_scale); None = unbounded, the paper's. A critic that runs away bootstraps its own
    growth; bounds a little beyond the soft return's range (about -40 to +30 with rewards x 20)
    stop that without touching a healthy critic."""
    batch_size: int = 32
    """Sequences per gradient update."""
    sampling: str = "episodes"
    """Replay sampling: "episodes" (whole padded episodes from a zero state, the paper's) or
    "windows" (random windows of `window` steps with a `burn_in` prefix that gets no loss)."""
    window: int = 32
    """Loss steps per sequence in "windows" sampling."""
    burn_in: int = 16
    """Steps before each window that only warm up the recurrent state (no loss)."""
    replay_episodes: int = 10_000
    """Replay capacity in episodes (oldest dropped first)."""
    steps_per_update: float = 20.0
    """Exploration steps per gradient update (paper: 20)."""
    max_update_lag: int | None = None
    """Updates the learner may fall behind the steps_per_update schedule before exploration
    waits for it (None: exploration never waits, and a learner slower than the schedule makes
    fewer updates, more so beside a fast worker). Set it where runs must get the same updates
    for the same steps (the experiment grids); then worker processes pause with at most two
    finished episodes each waiting, and Ray actors are asked for no new episodes."""
    heatup_steps: int = 500_000
    """Exploration steps with uniformly random actions before the policy acts (paper: 5e5)."""
    exploration_noise: float = 0.0
    """Std of extra Gaussian noise added to the policy's sampled actions while exploring."""
    total_steps: int = 20_000_000
    """Exploration steps of the whole run."""
    max_minutes: float | None = None
    """Wall-clock limit of the run (minutes); the run ends cleanly (final eval + checkpoint)."""

    # ---------------------------------------------------------------- evaluation
    eval_every: int = 250_000
    """Exploration steps between evaluations."""
    eval_episodes: int = 1000
    """Episodes per evaluation (a fixed set: env seeds eval_seed, eval_seed + 1, ...)."""
    eval_seed: int = 1_000_000
    """First env seed of the fixed evaluation episodes."""
    eval_max_steps: int = 450
    """Evaluation episode length (paper: 450 = 60 s)."""
    evalset: str | None = None
    """An eval-set JSON (endoarch-evalset) used instead of seeded episodes."""
    eval_in_background: bool = False
    """Periodic evaluations in a process of their own while training goes on (one at a time; an
    evaluation due while one runs is skipped), instead of in the learner, which pauses for them.
    The final evaluation runs in the learner after exploration has ended, either way."""

    # ---------------------------------------------------------------- system
    num_workers: int = 1
    """Exploration worker processes (0: explore inline in the learner process), or Ray actors
    with backend="ray"."""
    backend: str = "process"
    """Where exploration runs: "process" (num_workers processes on this machine; 0 workers =
    inline), "inline" (one environment in the learner process; num_workers is not used) or "ray"
    (num_workers Ray actors on this machine or a cluster, see ray_address; the evaluations
    during training are spread over Ray actors too; needs ``pip install 'endoarch[ray]'``, see
    docs/distributed.md)."""
    ray_address: str | None = None
    """The Ray cluster of backend="ray" (unused otherwise): None starts a local Ray on this
    machine with num_workers CPUs; "auto" joins the cluster that `ray start` joined on this
    machine; "ray://HOST:PORT" (Ray Client) or "HOST:PORT" (the head node's GCS) a remote one."""
    torch_threads: int = 1
    """Torch intra-op threads per process (1 suits small machines: one process per core)."""
    weight_sync_every: int = 50
    """Gradient updates between weight broadcasts to the workers."""
    device: str = "cpu"
    """Learner device ("cpu", "cuda")."""
    seed: int = 0
    """Seed of everything random (networks, replay sampling, worker environments)."""
    checkpoint_every: int = 100_000
    """Exploration steps between checkpoints (last.pt + replay)."""
    checkpoint_replay_episodes: int | None = None
    """Episodes of the replay saved with a checkpoint (None: all of it; the newest are kept)."""
    log_every_episodes: int = 20
    """Episodes between log lines / TensorBoard points."""
    runs_dir: str = "runs"
    """Parent directory of run directories."""
    name: str | None = None
    """Run directory name (default: preset/embedder + timestamp)."""
    preset: str | None = None
    """The preset this config started from (informational)."""

    # ------------------------------------------------------------------ helpers
    def validate(self) -> "TrainConfig":
        # Types first, from the annotations: a file or a key=value override can hold anything.
        def conforms(v, kind: str) -> bool:
            if kind == "int":
                return isinstance(v, int) and not isinstance(v, bool)
            if kind == "float":
                return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
            if kind == "str":
                return isinstance(v, str)
            if kind == "bool":
                return isinstance(v, bool)
            if kind.startswith("list["):
                return isinstance(v, (list, tuple)) and all(conforms(x, kind[5:-1]) for x in v)
            return True

        for f in dataclasses.fields(self):
            v, kind = getattr(self, f.name), str(f.type)
            optional = kind.endswith(" | None")
            kind = kind.removesuffix(" | None")
            if v is None and optional:
                continue
            if kind == "list[str]" and isinstance(v, str):
                v = [v]  # arch_types=I
            if f.name in ("width_scale", "height_scale") and (conforms(v, "float") or isinstance(v, (list, tuple))):
                # a number, [lo, hi] or a union of intervals: GeometryDistribution checks below
                v = [v, v] if conforms(v, "float") else v
            elif not conforms(v, kind):
                what = {"int": "an integer", "float": "a finite number", "str": "a string", "bool": "True or False",
                        "list[int]": "a list of integers", "list[str]": "a list of strings"}.get(kind, kind)
                raise ValueError(f"{f.name} must be {what}{' or None' if optional else ''}, got {v!r:.200}")
            setattr(self, f.name, list(v) if isinstance(v, tuple) else v)
        for name in ("seed", "eval_seed"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        for name, v in (("geometry_cache_size", self.geometry_cache_size - 1), ("friction", self.friction),
                        ("lr_end_factor", self.lr_end_factor),
                        ("checkpoint_replay_episodes", self.checkpoint_replay_episodes or 0)):
            if v < 0:
                raise ValueError(f"{name} must be >= {1 if name == 'geometry_cache_size' else 0}, "
                                 f"got {getattr(self, name)!r}")
        for name in ("embedder_lr", "max_minutes"):
            if getattr(self, name) is not None and not getattr(self, name) > 0:
                raise ValueError(f"{name} must be None or > 0, got {getattr(self, name)!r}")
        if self.target_branches is not None and not self.target_branches:
            raise ValueError("target_branches must be None or name at least one branch")
        from endoarch.anatomy import GeometryDistribution
        GeometryDistribution(arch_types=tuple(self.arch_types), seeds=self.seeds,  # ValueError naming the field
                             width_scale=self.width_scale, height_scale=self.height_scale,
                             diameter_scale=self.diameter_scale)
        try:
            import torch
        except ImportError:
            torch = None
        if torch is not None:
            try:
                torch.device(self.device)
            except (RuntimeError, ValueError) as e:
                raise ValueError(f"device must be a torch device such as 'cpu' or 'cuda', got {self.device!r} "
                                 f"({e})") from None
        if self.embedder not in ("lstm", "ff", "none"):
            raise ValueError(f"embedder must be 'lstm', 'ff' or 'none', got {self.embedder!r}")
        if self.sampling not in ("episodes", "windows"):
            raise ValueError(f"sampling must be 'episodes' or 'windows', got {self.sampling!r}")
        for name in ("embed_dim", "batch_size", "window", "replay_episodes", "total_steps",
                     "eval_every", "eval_episodes", "eval_max_steps", "max_episode_steps",
                     "checkpoint_every", "log_every_episodes", "torch_threads", "weight_sync_every",
                     "geometry_change_interval"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {v!r}")
        if self.max_update_lag is not None and (not isinstance(self.max_update_lag, int)
                                                or isinstance(self.max_update_lag, bool) or self.max_update_lag < 0):
            raise ValueError(f"max_update_lag must be None or an integer >= 0, got {self.max_update_lag!r}")
        for name in ("burn_in", "heatup_steps", "num_workers"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 0:
                raise ValueError(f"{name} must be an integer >= 0, got {v!r}")
        for name in ("lr", "steps_per_update", "init_temperature", "reward_scale"):
            if not float(getattr(self, name)) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")
        if not 0 < self.gamma <= 1 or not 0 < self.tau <= 1:
            raise ValueError(f"gamma and tau must be in (0, 1], got {self.gamma}, {self.tau}")
        if not self.hidden or any(int(h) < 1 for h in self.hidden):
            raise ValueError(f"hidden must be a non-empty list of layer widths, got {self.hidden!r}")
        if self.exploration_noise < 0 or self.grad_clip < 0:
            raise ValueError("exploration_noise and grad_clip must be >= 0")
        r = self.q_target_range
        if r is not None and not (len(r) == 2 and r[0] < r[1]):
            raise ValueError(f"q_target_range must be None or [lo, hi] with lo < hi, got {r!r}")
        for name in ("seed_range", "eval_seed_range"):
            r = getattr(self, name)
            if r is not None and not (isinstance(r, (list, tuple)) and len(r) == 2
                                      and all(isinstance(x, int) and not isinstance(x, bool) for x in r)
                                      and 0 <= r[0] < r[1] <= 2**31):
                raise ValueError(f"{name} must be None or [lo, hi) with 0 <= lo < hi <= 2**31, got {r!r}")
        if self.eval_seed_range is not None:
            lo, hi = self.eval_seed_range
            train_lo, train_hi = self.seed_range or [0, 2**31]
            if self.seeds is not None:
                clash = sorted(s for s in self.seeds if lo <= s < hi)
                if clash:
                    raise ValueError(f"training seeds {clash[:5]} lie in eval_seed_range {self.eval_seed_range}")
            elif lo < train_hi and train_lo < hi:
                raise ValueError(f"eval_seed_range {self.eval_seed_range} overlaps the training seed range "
                                 f"[{train_lo}, {train_hi})")
        if self.backend not in ("process", "inline", "ray"):
            raise ValueError(f"backend must be 'process', 'inline' or 'ray', got {self.backend!r}")
        if self.backend == "ray" and self.num_workers < 1:
            raise ValueError("backend='ray' explores in num_workers Ray actors: num_workers must be >= 1, "
                             f"got {self.num_workers}")
        from .ray_backend import parse_address  # checks the form only: Ray itself is not imported
        parse_address(self.ray_address)
        if not isinstance(self.sim_options, dict):
            raise ValueError(f"sim_options must be a dict of simulation options, got {self.sim_options!r:.200}")
        taken = {"friction", "max_insertion_force"} & set(self.sim_options)
        if taken:
            raise ValueError(f"sim_options must not set {sorted(taken)}: they are config fields of their own")
        try:
            to_core(SimulationOptions().updated(**self.sim_options))
        except (TypeError, ValueError) as e:
            raise ValueError(f"sim_options: {e}") from None
        if not float(self.max_insertion_force) >= 0:
            raise ValueError(f"max_insertion_force must be >= 0 (0 = kinematic), got {self.max_insertion_force!r}")
        return self

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "TrainConfig":
        if not isinstance(d, dict):
            raise TypeError(f"a config must be a dict of fields, got {type(d).__name__}")
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ValueError(f"unknown config keys {sorted(unknown, key=repr)}; known: {sorted(names)}")
        return cls(**d).validate()

    def env_kwargs(self) -> dict[str, Any]:
        """Keyword arguments of AorticArchNav for training episodes."""
        return {"arch_types": list(self.arch_types),
                "seeds": None if self.seeds is None else list(self.seeds),
                "width_scale": tuple(self.width_scale), "height_scale": tuple(self.height_scale),
                "diameter_scale": float(self.diameter_scale),
                "seed_range": None if self.seed_range is None else [int(x) for x in self.seed_range],
                "geometry_change_interval": int(self.geometry_change_interval),
                "target_branches": self.target_branches, "friction": self.friction,
                "max_insertion_force": float(self.max_insertion_force), "sim_options": dict(self.sim_options),
                "mode": "train", "max_episode_steps": self.max_episode_steps}

    def eval_env_kwargs(self) -> dict[str, Any]:
        kw = self.env_kwargs()
        kw.update(mode="eval", max_episode_steps=self.eval_max_steps, geometry_change_interval=1)
        if self.eval_seed_range is not None:
            # held-out arches: a seed range of their own instead of the training seeds
            kw.update(seeds=None, seed_range=[int(x) for x in self.eval_seed_range])
        return kw


# ---------------------------------------------------------------------- presets

_PAPER = dict(embed_dim=500, hidden=[900, 900, 900, 900], lr=3.2e-4, heatup_steps=500_000,
              total_steps=20_000_000, eval_every=250_000, eval_episodes=1000, num_workers=29,
              device="cuda", checkpoint_every=250_000)
# CPU-sized: the same experiment (full variation) with networks a 2-core machine can update at
# the paper's 1:20 ratio (see bench/train_throughput.py).
_CPU = dict(embed_dim=128, hidden=[256, 256], lr=3e-4, sampling="windows", window=16, burn_in=8,
            heatup_steps=50_000, total_steps=2_000_000, eval_every=50_000, eval_episodes=100,
            num_workers=1, checkpoint_every=50_000)
# The quick demonstration: type I arches at scale 1 from eight training seeds (0-7), targets in
# the left subclavian or the left common carotid (pushing straight ahead reaches the first in
# about 6 of 10 arches, the second in none: the carotid needs steering), evaluated on 20 arches
# from seeds never trained on ([2^30, 2^31)); small networks, a learner that updates as often as
# it can afford (1 per 2 steps), short evaluations; training stops after 12 minutes, so that the
# run with its final evaluation ends within 15. (With all five target branches, 15 minutes on 2
# cores do not get beyond what pushing straight ahead reaches.)
_QUICK = dict(arch_types=["I"], seeds=[0, 1, 2, 3, 4, 5, 6, 7], eval_seed_range=[2**30, 2**31],
              width_scale=[1.0, 1.0], height_scale=[1.0, 1.0], diameter_scale=1.0,
              target_branches=["lsa", "lcca"], embedder="lstm", embed_dim=64, hidden=[128, 128], lr=1e-3,
              lr_end_factor=1.0, reward_scale=20.0, sampling="windows", window=16, burn_in=8, batch_size=32,
              replay_episodes=2000, steps_per_update=2.0, heatup_steps=3000, total_steps=400_000,
              max_minutes=12.0, eval_every=20_000, eval_episodes=20, eval_max_steps=150,
              eval_seed=1_000_000, num_workers=1, checkpoint_every=15_000, log_every_episodes=20,
              geometry_cache_size=28)

# The paper's experiment, full variation, sized for a 2-core machine: all six arch types, width
# and height scale 0.7-1.3, diameter scale 0.75, targets in every supra-aortic branch, kinematic
# insertion, 150-step training and 450-step evaluation episodes, the paper's reward. Training
# arches come from seeds [0, 2**30), evaluation arches from [2**30, 2**31): the fixed evaluation
# set (200 seeded episodes, not filtered by reachability) holds no arch trained on. Where it
# departs from the paper, and why: networks a CPU learner updates at the paper's 1:20 ratio
# (LSTM 128 and 2 x 256 instead of 500 and 4 x 900), window sampling, a 50k-step heat-up (5e5),
# rewards scaled by 20 inside the learner (as the quick preset: the paper's ~0.005 per step is
# small next to the entropy bonus), and each training arch kept for 4 episodes (a new arch costs
# several episodes' worth of CPU in meshing and distance-field bricks); evaluations run in a
# process of their own so that the learner does not pause for them; 3.5e6 steps, as the paper's
# result, within 2.5 hours of wall time.
_FULL = dict(arch_types=["I", "II", "IV", "V", "VI", "VII"], seeds=None, seed_range=[0, 2**30],
             eval_seed_range=[2**30, 2**31], width_scale=[0.7, 1.3], height_scale=[0.7, 1.3],
             diameter_scale=0.75, target_branches=None, max_insertion_force=0.0, max_episode_steps=150,
             eval_max_steps=450, embed_dim=128, hidden=[256, 256], lr=3e-4, reward_scale=20.0,
             sampling="windows", window=16, burn_in=8, batch_size=32, steps_per_update=20.0,
             heatup_steps=50_000, total_steps=3_500_000, max_minutes=140.0, eval_every=250_000,
             eval_episodes=200, eval_seed=1_000_000, eval_in_background=True, num_workers=1,
             checkpoint_every=100_000, geometry_change_interval=4, geometry_cache_size=8)

# The full variation with the learner of the generalisation grids (rl/experiments.py): the
# quick preset's networks (LSTM 64, 2 x 128, lr 1e-3 held constant) and one update per 4
# exploration steps, exploration waiting for a learner 100 updates behind. The task, reward,
# evaluation and budget are _FULL's. An ablation of the update ratio and network size: at the
# paper's 1:20 the full-* runs explored only as fast as their learner updated (5-6 updates/s),
# while these networks update about 20 times as fast on this machine.
_FULL_FAST_LEARNER = dict(embed_dim=64, hidden=[128, 128], lr=1e-3, lr_end_factor=1.0, steps_per_update=4.0,
                          max_update_lag=100)
_FULL_FAST = dict(_FULL, **_FULL_FAST_LEARNER)

PRESETS: dict[str, dict[str, Any]] = {
    "quick": _QUICK,
    "paper-lstm": dict(_PAPER, embedder="lstm"),
    "paper-ff": dict(_PAPER, embedder="ff"),
    "paper-none": dict(_PAPER, embedder="none"),
    "cpu-lstm": dict(_CPU, embedder="lstm"),
    "cpu-ff": dict(_CPU, embedder="ff"),
    "cpu-none": dict(_CPU, embedder="none"),
    "full-lstm": dict(_FULL, embedder="lstm"),
    "full-ff": dict(_FULL, embedder="ff"),
    "full-none": dict(_FULL, embedder="none"),
    "full-fast-lstm": dict(_FULL_FAST, embedder="lstm"),
    "full-fast-ff": dict(_FULL_FAST, embedder="ff"),
    "full-fast-none": dict(_FULL_FAST, embedder="none"),
}


def preset(name: str) -> TrainConfig:
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; presets: {sorted(PRESETS)}")
    return TrainConfig(**PRESETS[name], preset=name).validate()


def load_config(spec: str | Path | None) -> TrainConfig:
    """A preset name, a .json / .toml file (a full config or a partial one with an optional
    "preset" key it starts from), or None (the quick preset)."""
    if spec is None:
        return preset("quick")
    if str(spec) in PRESETS:
        return preset(str(spec))
    path = Path(spec)
    if not path.is_file():
        raise ValueError(f"--config {spec!r} is neither a preset ({', '.join(sorted(PRESETS))}) nor a file")
    text = path.read_text()
    data = tomllib.loads(text) if path.suffix == ".toml" else json.loads(text)
    base = preset(data["preset"]).to_dict() if data.get("preset") else TrainConfig().to_dict()
    base.update(data)
    return TrainConfig.from_dict(base)


def _parse_value(text: str) -> Any:
    text = text.strip()
    low = text.lower()
    if low in ("none", "null"):
        return None
    if low in ("true", "false"):
        return low == "true"
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError, TypeError, RecursionError, MemoryError):  # a bare word: a string
        return text


def apply_overrides(cfg: TrainConfig, overrides: list[str]) -> TrainConfig:
    """``key=value`` strings (values as Python literals: 3e-4, [256, 256], None, lstm)."""
    if isinstance(overrides, str) or not isinstance(overrides, (list, tuple)):
        raise TypeError(f"overrides must be a list of 'key=value' strings, got {overrides!r}")
    d = cfg.to_dict()
    for item in overrides:
        if not isinstance(item, str) or "=" not in item:
            raise ValueError(f"override {item!r} must look like key=value")
        key, value = item.split("=", 1)
        key = key.strip().replace("-", "_")
        if key not in d:
            raise ValueError(f"unknown config key {key!r} in override {item!r}")
        d[key] = _parse_value(value)
    return TrainConfig.from_dict(d)
