"""Scripted controllers: :class:`ExpertController`, a privileged expert that sees the 3-D
geometry and the simulated wire (used to select reachable evaluation episodes and as a
baseline), :class:`LookaheadExpert`, the same with a simulated look-ahead where it gets stuck,
and :func:`run_expert_episode`; :func:`make_evalset` selects reachable evaluation episodes with
them (:mod:`endoarch.control.evalset`)."""

from .evalset import make_evalset
from .expert import ExpertController, run_expert_episode
from .lookahead import LookaheadExpert, Manoeuvre, default_manoeuvres

__all__ = ["ExpertController", "LookaheadExpert", "Manoeuvre", "default_manoeuvres", "make_evalset",
           "run_expert_episode"]
