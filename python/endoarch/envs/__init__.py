"""Gymnasium environments. Importing this package registers:

- ``endoarch/AorticArchNav-v0``: :class:`AorticArchNav`, the paper's navigation task
  (keyword arguments of ``gymnasium.make`` go to its constructor; ``mode="eval"`` gives the
  450-step evaluation episodes).
"""

import gymnasium as gym

from .aortic_arch_nav import (GEOMETRY_CACHE, MODE_STEPS, AorticArchNav, open_vessel_ends,
                              set_geometry_cache_size)
from .observation import TRACKING_OFFSETS_MM, TrackingFrame, tracking_points

ENV_ID = "endoarch/AorticArchNav-v0"

# The env truncates by itself (150 / 450 steps by mode), so no TimeLimit wrapper is
# registered; re-importing (e.g. a reload) must not register twice (gymnasium warns).
if ENV_ID not in gym.registry:
    gym.register(id=ENV_ID, entry_point="endoarch.envs.aortic_arch_nav:AorticArchNav")

__all__ = ["AorticArchNav", "ENV_ID", "GEOMETRY_CACHE", "MODE_STEPS", "TRACKING_OFFSETS_MM",
           "TrackingFrame", "open_vessel_ends", "set_geometry_cache_size", "tracking_points"]
