"""Scripted controllers: :class:`ExpertController`, a privileged expert that sees the 3-D
geometry and the simulated wire (used to select reachable evaluation episodes and as a
baseline), and :func:`run_expert_episode`."""

from .expert import ExpertController, run_expert_episode

__all__ = ["ExpertController", "run_expert_episode"]
