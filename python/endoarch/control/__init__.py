"""Scripted controllers: :class:`ExpertController`, a privileged expert that sees the 3-D
geometry and the simulated wire (used to select reachable evaluation episodes and as a
baseline), and :func:`run_expert_episode`."""

from .expert import ExpertController, run_expert_episode
from .lookahead import LookaheadExpert, Manoeuvre, default_manoeuvres

__all__ = ["ExpertController", "LookaheadExpert", "Manoeuvre", "default_manoeuvres", "run_expert_episode"]
