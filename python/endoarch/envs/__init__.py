"""Gymnasium environments, registered by ``import endoarch`` (the package's one registration):

- ``endoarch/AorticArchNav-v0`` (:data:`ENV_ID`): :class:`AorticArchNav`, the paper's navigation
  task (keyword arguments of ``gymnasium.make`` go to its constructor; ``mode="eval"`` gives the
  450-step evaluation episodes). The env truncates by itself (150 / 450 steps by mode), so no
  TimeLimit wrapper is registered.
"""

from .aortic_arch_nav import (GEOMETRY_CACHE, MODE_STEPS, AorticArchNav, open_vessel_ends,
                              set_geometry_cache_size)
from .observation import TRACKING_OFFSETS_MM, TrackingFrame, tracking_points

ENV_ID = "endoarch/AorticArchNav-v0"

__all__ = ["AorticArchNav", "ENV_ID", "GEOMETRY_CACHE", "MODE_STEPS", "TRACKING_OFFSETS_MM",
           "TrackingFrame", "open_vessel_ends", "set_geometry_cache_size", "tracking_points"]
