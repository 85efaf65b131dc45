"""The scripted expert with a simulated look-ahead where it gets stuck.

:class:`ExpertController` steers by rules; where the rules fail (the tip no longer gets closer
to the target, or it jams), it only retracts and retries at another angle. The privileged
:class:`LookaheadExpert` uses one more privilege there: the simulator itself. When its base
expert decides to recover, it snapshots the simulation (``Simulation.snapshot``), tries a fixed
set of short command sequences ("manoeuvres": retract, twist the J-tip, advance), each on the
env's simulation from the same state, and restores it. It then plays the manoeuvre that brought
the tip closest to the target along the centerlines (the env's own path length), up to the step
where it was closest, through ``env.step``. Because the simulation repeats bit for bit from a
snapshot, what it plays is what it tried. Only when no manoeuvre gets the tip closer than the
base expert's best does it fall back on the base's retract-and-retry.

The trials do not count as episode steps. That is the oracle's privilege, as the centerlines are:
the question an eval set asks of it is whether a command sequence within the step budget reaches
the target. It makes no claim on what a policy that sees only the observation can do.

How many targets it reaches, against the scripted expert alone, is measured by
``bench/expert_reach.py`` (configuration "kinematic, look-ahead": type I arches at scale 1, one
episode per arch seed, the env's kinematic insertion). The trials make an episode cost tens of
seconds to minutes on one core, the most where the kinematic pushes make every simulated step
expensive.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np

from ..sim import SimulationError
from .expert import ExpertController, env_of


@dataclass(frozen=True)
class Manoeuvre:
    """A short command sequence: ``retract`` steps at full reverse speed, ``twist`` steps at
    full rotation speed (signed: the sense), ``advance`` steps at ``push`` speed with ``spin``
    rotation (both in [-1, 1]), all open loop; then ``follow`` steps of the base expert's own
    closed-loop steering, which comes in from the state the open-loop part left."""

    retract: int
    twist: int
    advance: int
    push: float
    spin: float = 0.0
    follow: int = 0

    def actions(self) -> list[np.ndarray]:
        sense = float(np.sign(self.twist))
        return ([np.array([-1.0, 0.0])] * self.retract + [np.array([0.0, sense])] * abs(self.twist)
                + [np.array([self.push, self.spin])] * self.advance)


def default_manoeuvres(advance: int = 12, follow: int = 12) -> tuple[Manoeuvre, ...]:
    """36 open-loop manoeuvres: retract 0, 2 or 5 steps (0, 11 or 27 mm at 40 mm/s), twist 0,
    +-2, +-4 or 7 steps (+-48, +-96 or 168 deg at 180 deg/s), then advance ``advance`` steps at
    half or full speed; and 12 that hand over to the base expert for ``follow`` steps after
    retracting 2 or 5 steps and twisting (the base then comes in at another angle)."""
    open_loop = tuple(Manoeuvre(r, t, advance, p) for r in (0, 2, 5) for t in (0, 2, -2, 4, -4, 7)
                      for p in (0.5, 1.0))
    handed = tuple(Manoeuvre(r, t, 0, 0.0, follow=follow) for r in (2, 5) for t in (0, 2, -2, 4, -4, 7))
    return open_loop + handed


class LookaheadExpert:
    """:class:`ExpertController` plus a simulated look-ahead at its recoveries (see the module
    docstring). Same interface: ``reset(env)``, ``act(env) -> action``; constructed with an env,
    ``act(obs)`` works too.

    ``manoeuvres``: the command sequences tried (default :func:`default_manoeuvres`: 48, about
    850 simulation steps per look-ahead); ``min_gain`` (mm): how much closer than the base
    expert's best path length a manoeuvre must get the tip to be played; ``max_searches``:
    look-aheads per episode; ``chain``: after a played manoeuvre, look ahead again from where it
    ended before handing back to the base expert (which tends to steer back to where it was
    stuck); ``guard``: try each base command on the simulation first, and look ahead (or back
    off) instead of a command that would end the episode in a simulation failure. Other keywords
    go to the base :class:`ExpertController`; by default it pushes through jams
    (``jam_steps=1000``) and gives up on a line after ``stuck_steps=8`` steps without progress,
    so that the look-ahead comes early. ``searches``: the look-aheads of the current episode.
    """

    def __init__(self, env=None, *, manoeuvres: tuple[Manoeuvre, ...] | None = None,
                 min_gain: float = 2.0, max_searches: int = 12, guard: bool = True, chain: bool = True,
                 debug: bool = False,
                 **base_kwargs):
        base_kwargs.setdefault("jam_steps", 1000)
        base_kwargs.setdefault("stuck_steps", 8)
        self.base = ExpertController(**base_kwargs)
        self.manoeuvres = tuple(default_manoeuvres() if manoeuvres is None else manoeuvres)
        if not self.manoeuvres:
            raise ValueError("LookaheadExpert needs at least one manoeuvre")
        if not (np.isfinite(min_gain) and min_gain >= 0):
            raise ValueError(f"min_gain must be a finite number >= 0 (mm), got {min_gain!r}")
        if isinstance(max_searches, bool) or not isinstance(max_searches, (int, np.integer)) or max_searches < 0:
            raise ValueError(f"max_searches must be an integer >= 0, got {max_searches!r}")
        self.min_gain, self.max_searches = float(min_gain), int(max_searches)
        self.guard, self.chain = bool(guard), bool(chain)
        self.debug = bool(debug)
        self.env = env
        self.reset(env)

    def reset(self, env=None) -> None:
        if env is not None:
            self.env = env
        self.base.reset(env)
        self._plan: list[np.ndarray] = []
        self._playing = False
        self._searches = 0
        self._guarded = 0
        self._episode = None
        self.log: list[dict] = []

    @property
    def searches(self) -> int:
        """Look-aheads run this episode."""
        return self._searches

    def act(self, env_or_obs=None) -> np.ndarray:
        env = self.env = env_of(self, env_or_obs)
        e = env.unwrapped
        episode = (id(e.arch), None if e.target is None else tuple(np.asarray(e.target, float)))
        if episode != self._episode:  # a new episode: forget the plan
            self.reset(env)
            self._episode = episode
        if self._plan:
            return self._plan.pop(0)
        if self._playing:  # the manoeuvre's last step was taken: chain another, if one gains
            self._playing = False
            plan = self._search(e) if (self.chain and self._searches < self.max_searches) else []
            if plan:
                self._plan, self._playing = plan, True
                return self._plan.pop(0)
            self._resume(e)
        mode = self.base._mode
        a = self.base.act(env)
        failing = self.guard and not self._steps_cleanly(e, a)
        if failing:
            self._guarded += 1
        if ((failing or (mode != "retract" and self.base._mode == "retract"))
                and self._searches < self.max_searches):
            plan = self._search(e)
            if plan:
                self._plan, self._playing = plan, True
                a = self._plan.pop(0)
                failing = False
        if failing:  # no manoeuvre found: back off rather than break the simulation
            a = np.array([-self.base.retract_speed, 0.0])
        return a

    def _steps_cleanly(self, e, a) -> bool:
        """Whether the env's simulation takes action ``a`` without a SimulationError (tried on
        a snapshot, then restored)."""
        start = e.sim.snapshot()
        try:
            e.simulate_command(a)
            return True
        except SimulationError:
            return False
        finally:
            e.sim.restore(start)

    def _resume(self, e) -> None:
        """Hand back to the base expert after a played manoeuvre, as after its own recovery."""
        if self.debug:
            self.log.append(dict(resumed=True, off=float(np.linalg.norm(e.sim.tip_position - self._predicted))))
        self.base.resume()
        self.base._recoveries -= 1  # the base's retract was replaced: keep its bias sequence

    def _search(self, e) -> list[np.ndarray]:
        """Try every manoeuvre from the current state; the best one's actions up to its closest
        approach, or [] if none beats the base's best by ``min_gain``."""
        self._searches += 1
        sim = e.sim
        start = sim.snapshot()
        reference = min(self.base._best, e.arch.path_length(sim.tip_position, e.target))
        best, best_plan, tried, winner = reference - self.min_gain, [], 0, None
        for m in self.manoeuvres:
            acts = m.actions()
            follower = None
            for k in range(len(acts) + m.follow):
                if k >= len(acts):  # the base expert steers from here (a copy: the real one waits)
                    if follower is None:
                        follower = copy.copy(self.base)
                        follower.log = []
                        follower.resume()
                    acts.append(np.asarray(follower.act(self.env), dtype=float))
                try:
                    e.simulate_command(acts[k])
                except SimulationError:
                    break
                tried += 1
                tip = sim.tip_position
                if e.reached(tip):
                    L = -np.inf  # reached: this manoeuvre is played, the search ends
                else:
                    L = e.arch.path_length(tip, e.target)
                if L < best:
                    best, best_plan = L, [x.copy() for x in acts[:k + 1]]
                    self._predicted, winner = tip.copy(), m
                if L == -np.inf or e._vessel_end() is not None:
                    break  # reached, or at an open end (where the env would stop)
            sim.restore(start)
            if best == -np.inf:
                break  # a manoeuvre reaches the target: play it
        if self.debug:
            self.log.append(dict(search=self._searches, reference=round(float(reference), 1),
                                 best=round(float(best), 1), plan=len(best_plan), steps_tried=tried,
                                 winner=None if winner is None else (winner.retract, winner.twist, winner.push, winner.follow)))
        return best_plan
