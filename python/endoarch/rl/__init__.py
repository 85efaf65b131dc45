"""Recurrent soft actor-critic for guidewire navigation (the paper's controller).

Data flow: exploration workers (``collect``) -> whole-episode replay (``replay``) -> SAC with a
Q1-trained observation embedder (``sac``, ``networks``) -> deterministic evaluation
(``evaluation``) -> checkpoints, CSV / TensorBoard logs and plots (``train``, ``plots``).
Configuration: ``config.TrainConfig`` and the presets in ``config.PRESETS``.
"""

from .config import PRESETS, TrainConfig, apply_overrides, load_config, preset
from .replay import Episode, EpisodeReplay
from .sac import SAC, ActorModel, Policy
from .train import Trainer, load_policy, train

__all__ = ["PRESETS", "SAC", "ActorModel", "Episode", "EpisodeReplay", "Policy", "TrainConfig",
           "Trainer", "apply_overrides", "load_config", "load_policy", "preset", "train"]
