"""The tiny training run the RL tests share: one type I arch, 20-step episodes, updates from
40 steps on (one per 4 steps), tiny networks, no worker processes; seconds per run."""

import csv

from endoarch.rl import apply_overrides, preset

TINY = ["arch_types=['I']", "seeds=[0]", "width_scale=[1.0, 1.0]", "height_scale=[1.0, 1.0]",
        "diameter_scale=1.0", "embed_dim=8", "hidden=[16, 16]", "batch_size=4", "window=6", "burn_in=3",
        "max_episode_steps=20", "heatup_steps=40", "steps_per_update=4", "total_steps=120",
        "eval_every=60", "eval_episodes=2", "eval_max_steps=15", "checkpoint_every=60",
        "num_workers=0", "max_minutes=None", "geometry_cache_size=2"]


def tiny_config(tmp_path, *extra):
    """The quick preset with TINY and runs under `tmp_path`, then `extra` overrides."""
    return apply_overrides(preset("quick"), TINY + [f"runs_dir='{tmp_path}'", *extra])


def csv_rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))
