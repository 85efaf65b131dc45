"""A privileged scripted expert for the navigation task.

The expert sees what a policy does not: the arch's centerlines (``env.unwrapped.arch``), the
3-D target (``env.unwrapped.target``) and the simulated wire in 3-D (``env.unwrapped.sim``:
node positions tip first, inserted length, rotation, insertion force). Each control step it

1. locates the tip: inside the aorta's lumen on the aorta's own centerline (``aorta_ref``; the
   plain nearest-centerline projection falls onto a branch whose ostium the tip passes, and the
   path then runs up that branch and back down, leaving the tip dithering at the lsa ostium on
   the way to the lcca / bct), elsewhere by the plain projection (``arch.graph.project``);
2. takes the centerline path from there to the target (``arch.graph.path``) and an *aim point*
   on it: ``lookahead`` mm ahead, but never more than ``into`` mm past the next ostium where the
   path turns into a branch (``into_ostium``: measured from where the branch's centerline leaves
   its parent's lumen, not from the junction on the parent's centerline, which lies 10-20 mm
   inside the aorta), so the J-tip turns towards that branch as the tip nears its ostium and
   points along the vessel before that;
3. measures the J-tip's bend direction: the vector from the wire point ``bend_back`` mm behind
   the tip to the tip, projected onto the plane normal to the shaft tangent (the wire between
   ``shaft_back`` and ``bend_back`` mm behind the tip);
4. twists (rotation command) by the signed angle between the bend and the aim direction (the
   vector from the bend base to the aim point, projected onto the same plane) about the shaft
   tangent. Measured: a positive rotation command turns the bend right-handedly about the shaft
   tangent (pointing towards the tip), about 0.8-1x the commanded angle with a lag of ~25 deg
   of wind-up in the arch, 1:1 in the straight descending aorta. Twisting in place is given up
   after ``max_turn_steps`` steps (it advances anyway: in-place twist in the arch winds up
   without turning the bend, and could alternate +-rotation for the rest of the episode);
5. advances when the bend is aligned (full speed in the descending aorta, slower near the
   junctions and in branches); ``f_soft`` (N, default off) holds the push above that insertion
   force (the simulator itself holds the push above its ``max_insertion_force``, 2 N);
6. recovers by retracting a few steps when the tip jams (the proximal end advances but the tip
   moves less than ``jam_ratio`` of it for ``jam_steps`` consecutive steps: one slow step, as
   when the tip brushes the lsa ostium rim, is not a jam), when the path length has not
   decreased for ``stuck_steps`` steps, or when the tip has left the aorta into a branch off the
   path; each recovery offsets the aimed bend by the next of ``biases`` (deg), so that repeated
   tries come in at different angles.

How many targets it reaches per insertion model, with what push, and what limits it (the push:
the stiff shaft must itself bend into a branch) is in docs/experts.md, measured by
``bench/expert_reach.py``. :class:`endoarch.control.LookaheadExpert` (``lookahead.py``) keeps
these rules and, where they get stuck, tries short manoeuvres on the simulation itself: the eval
sets' reachability oracle.
"""

from __future__ import annotations

import numpy as np


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v)
    return v / n if n > 1e-12 else np.zeros_like(v)


def _cumlen(poly: np.ndarray) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(poly, axis=0), axis=1))])


def _at_arc(poly: np.ndarray, s: float, cum: np.ndarray | None = None) -> np.ndarray:
    """The point at arc length ``s`` (clamped) along a polyline (N, 3)."""
    cum = _cumlen(poly) if cum is None else cum
    s = float(np.clip(s, 0.0, cum[-1]))
    return np.array([np.interp(s, cum, poly[:, k]) for k in range(3)])


def env_of(controller, env_or_obs):
    """The env a privileged controller acts on: ``act(env)``'s argument, or for ``act(obs)`` the
    env it was constructed (or last called) with."""
    env = env_or_obs if hasattr(env_or_obs, "unwrapped") else controller.env
    if env is None:
        name = type(controller).__name__
        raise ValueError(f"{name}.act needs the env (act(env)), or construct it with {name}(env) "
                         "to act on observations")
    return env


class ExpertController:
    """Scripted J-tip steering with the 3-D geometry (see the module docstring).

    Use ``ctrl.reset(env)`` at each episode start and ``ctrl.act(env) -> action`` in [-1, 1]^2
    each step. Constructed with an env (``ExpertController(env)``), ``act(obs)`` also works (the
    observation is ignored; the env is read), as evaluation loops that pass observations need.
    The controller also notices a new episode by itself (a new arch or target).
    """

    def __init__(self, env=None, *, lookahead: float = 40.0, into: float = 3.0,
                 bend_back: float = 10.0, shaft_back: float = 20.0, gain: float = 0.8,
                 align_deg: float = 30.0, speed: float = 1.0, arch_speed: float = 0.6,
                 branch_speed: float = 0.4, arch_rot: float = 0.6, f_soft: float = np.inf,
                 f_twist: float = np.inf, twist_while_pushing: bool = True, turn_speed: float = 0.0,
                 stuck_steps: int = 10, retract_steps: int = 3, retract_speed: float = 0.5,
                 jam_ratio: float = 0.3, jam_steps: int = 3, max_turn_steps: int = 8,
                 aorta_ref: bool = True, into_ostium: bool = True, branch_look: float | None = None,
                 perp_min: float = 0.2, arch_mm: float = 45.0,
                 biases=(0, 50, -50, 100, -100, 150), debug: bool = False):
        self.env = env
        self.lookahead, self.into = float(lookahead), float(into)
        self.bend_back, self.shaft_back = float(bend_back), float(shaft_back)
        self.gain, self.align = float(gain), np.radians(align_deg)
        self.speed, self.arch_speed, self.branch_speed = float(speed), float(arch_speed), float(branch_speed)
        self.arch_rot, self.f_soft, self.f_twist = float(arch_rot), float(f_soft), float(f_twist)
        self.twist_while_pushing, self.turn_speed = bool(twist_while_pushing), float(turn_speed)
        self.stuck_steps, self.retract_steps = int(stuck_steps), int(retract_steps)
        self.retract_speed, self.jam_ratio = float(retract_speed), float(jam_ratio)
        self.perp_min, self.arch_mm = float(perp_min), float(arch_mm)
        self.jam_steps, self.max_turn_steps = int(jam_steps), int(max_turn_steps)
        self.aorta_ref, self.into_ostium = bool(aorta_ref), bool(into_ostium)
        self.branch_look = self.lookahead if branch_look is None else float(branch_look)
        self.biases = tuple(float(b) for b in biases) or (0.0,)
        self.debug = bool(debug)
        self.reset(env)

    # ------------------------------------------------------------------ episode state
    def reset(self, env=None) -> None:
        if env is not None:
            self.env = env
        self._mode = "go"
        self._count = 0
        self._best = np.inf
        self._since_best = 0
        self._last_rot = 0.0
        self._last_trans = 0.0
        self._prev_tip = None
        self._prev_ins = None
        self._recoveries = 0
        self._turning = False
        self._turn_count = 0
        self._slow = 0
        self._arch = None
        self._target = None
        self.log: list[dict] = []

    def resume(self) -> None:
        """Steer on from the current state as after a recovery: forward, with fresh patience and
        jam detection (for a controller that took over for a while, as LookaheadExpert does)."""
        self._mode, self._count, self._slow, self._turn_count = "go", 0, 0, 0
        self._best, self._since_best = np.inf, 0
        self._prev_tip = self._prev_ins = None

    def _setup(self, e) -> None:
        """Per-episode geometry: branch of each centerline segment, the path's branches and
        junctions, every junction (for slowing down near them)."""
        arch = e.arch
        self._arch = arch
        self._target = np.array(e.target, dtype=float)
        g = arch.graph
        owner = np.empty(len(g.points), dtype=object)
        for name, ids in g.node_of.items():  # a branch's first node is its parent's
            owner[ids if arch.branches[name].parent is None else ids[1:]] = name
        self._seg_branch = owner[g.seg_b]
        s, _ = g.project(self._target)
        name, chain = self._seg_branch[s], []
        while name is not None:
            chain.append(name)
            name = arch.branches[name].parent
        self._path_branches = set(chain)
        self._path_junctions = [arch.branches[n].centerline[0] for n in chain
                                if arch.branches[n].parent is not None]
        # per junction: arc length along the branch from the junction (on the parent's
        # centerline) to where the branch's centerline leaves the parent's lumen (its ostium)
        self._ostium = []
        for n in chain:
            b = arch.branches[n]
            if b.parent is None:
                continue
            out = ~arch.inside_lumen(b.centerline, b.parent)
            k = int(np.argmax(out)) if out.any() else len(b.centerline) - 1
            self._ostium.append(float(_cumlen(b.centerline)[k]))
        self._aorta_cl = np.asarray(arch.branches[arch.root].centerline, dtype=float)
        self._all_junctions = np.array([b.centerline[0] for b in arch.branches.values()
                                        if b.parent is not None] or [[np.inf] * 3])

    def _aorta_point(self, p: np.ndarray) -> np.ndarray:
        """The closest point to ``p`` on the aorta's centerline polyline."""
        a, b = self._aorta_cl[:-1], self._aorta_cl[1:]
        ab = b - a
        ab2 = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-12)
        t = np.clip(np.einsum("ij,ij->i", p - a, ab) / ab2, 0.0, 1.0)
        q = a + t[:, None] * ab
        return q[int(np.argmin(np.linalg.norm(q - p, axis=1)))]

    def _aim_point(self, path: np.ndarray, cum: np.ndarray,
                   look: float | None = None) -> tuple[np.ndarray, float]:
        s_aim = self.lookahead if look is None else look
        for j, s_ost in zip(self._path_junctions, self._ostium):
            d = np.linalg.norm(path - j, axis=1)
            k = int(np.argmin(d))
            if d[k] < 1e-6 and k > 0:  # the path passes through this junction ahead of the tip
                s_aim = min(s_aim, cum[k] + self.into + (s_ost if self.into_ostium else 0.0))
        return _at_arc(path, s_aim, cum), s_aim

    # ------------------------------------------------------------------ control
    def act(self, env_or_obs=None) -> np.ndarray:
        """The action (translation, rotation) in [-1, 1] for the env's current state."""
        env = self.env = env_of(self, env_or_obs)
        e = env.unwrapped
        if e.sim is None or e.arch is None:
            raise RuntimeError("reset the env before asking the expert for an action")
        if self._arch is not e.arch or self._target is None or not np.array_equal(self._target, e.target):
            self.reset(env)
            self._setup(e)
        arch = e.arch
        w = e.sim.wire_positions()
        tip = w[0].copy()
        cw = _cumlen(w)
        ins = e.sim.inserted_length
        moved = np.linalg.norm(tip - self._prev_tip) if self._prev_tip is not None else 0.0
        pushed = (ins - self._prev_ins) if self._prev_ins is not None else 0.0
        self._prev_tip, self._prev_ins = tip, ins
        if cw[-1] < self.shaft_back + 1.0:  # not enough wire deployed to see the bend yet
            self._last_trans, self._last_rot = 1.0, 0.0
            return np.array([1.0, 0.0])

        # the J-tip's bend and the aim direction, both normal to the shaft tangent
        pb = _at_arc(w, self.bend_back, cw)
        t = _unit(pb - _at_arc(w, self.shaft_back, cw))
        b = tip - pb
        b = b - np.dot(b, t) * t
        in_aorta = bool(arch.inside_lumen(tip[None], arch.root)[0])
        # inside the aorta's lumen the tip is located on the aorta's centerline (the plain
        # projection can fall onto a branch whose ostium the tip passes, and the path then
        # runs up that branch and back)
        ref = self._aorta_point(tip) if (in_aorta and self.aorta_ref) else tip
        path = arch.graph.path(ref, e.target)
        cum = _cumlen(path)
        q, s_aim = self._aim_point(path, cum, None if in_aorta else self.branch_look)
        d = q - pb
        dpar = float(np.dot(d, t))
        dp = d - dpar * t
        phi = float(np.arctan2(np.dot(t, np.cross(b, dp)), np.dot(b, dp)))
        bias = np.radians(self.biases[self._recoveries % len(self.biases)])
        phi = float(np.angle(np.exp(1j * (phi - bias))))

        # where the tip is
        L = arch.path_length(ref, e.target)
        seg, _ = arch.graph.project(ref)
        branch = self._seg_branch[seg]
        in_branch = branch != arch.root and not in_aorta
        wrong = branch not in self._path_branches and not in_aorta
        F = float(e.sim.insertion_force)
        near = bool(np.min(np.linalg.norm(self._all_junctions - tip, axis=1)) < self.arch_mm)

        if L < self._best - 1.0:
            self._best, self._since_best = L, 0
        elif not self._turning:
            self._since_best += 1  # turning the tip in place towards the aim is not being stuck
        slow = self._last_trans > 0.05 and pushed > 0.8 and moved < self.jam_ratio * pushed
        self._slow = self._slow + 1 if slow else 0
        jam = self._slow >= self.jam_steps

        # twist towards the aim (P control; keeps its sense near +-180 deg)
        max_rot = self.arch_rot if (near or in_branch) else 1.0
        if np.linalg.norm(dp) < self.perp_min * np.linalg.norm(d):
            rot = 0.0  # the aim is (nearly) straight ahead: any bend will do
        elif abs(phi) > np.radians(150) and self._last_rot != 0.0:
            rot = float(np.sign(self._last_rot)) * max_rot
        else:
            rot = float(np.clip(self.gain * phi / 0.42, -max_rot, max_rot))  # 0.42 rad per full step
        aligned = abs(phi) < self.align or rot == 0.0
        self._turn_count = 0 if aligned else self._turn_count + 1
        if self._turn_count > self.max_turn_steps:
            aligned = True  # twisting in place has not brought the bend round: go on anyway

        if self._mode == "retract":
            self._count -= 1
            trans = -self.retract_speed
            if self._count <= 0 and not wrong:
                self._mode = "go"
                self._best, self._since_best = L, 0
        elif wrong or jam or self._since_best > self.stuck_steps:
            self._mode = "retract"
            self._slow = 0
            self._recoveries += 1
            self._count = self.retract_steps + 2 * (self._recoveries % 3)
            trans = -self.retract_speed
        elif dpar < -3.0 and in_aorta and s_aim < self.lookahead:
            trans = -0.3  # just past the ostium: pull back with the tip turned towards it
        elif not aligned:
            trans = self.turn_speed if (near or in_branch) else 0.3
        else:
            trans = self.branch_speed if in_branch else (self.arch_speed if near else self.speed)
            if (near or in_branch) and not self.twist_while_pushing:
                rot = 0.0
            if F > self.f_soft:
                trans = 0.0
        if (near or in_branch) and abs(F) > self.f_twist:
            rot = 0.0
        if self.debug:
            self.log.append(dict(L=round(L, 1), br=branch, phi=round(np.degrees(phi)), mode=self._mode,
                                 s_aim=round(s_aim), dpar=round(dpar, 1), jam=jam, F=round(F, 2),
                                 rec=self._recoveries))
        self._last_rot, self._last_trans = rot, trans
        self._turning = self._mode == "go" and not aligned
        return np.clip(np.array([trans, rot]), -1.0, 1.0)


def run_expert_episode(env, seed: int | None = None, options: dict | None = None,
                       max_steps: int | None = None, controller: ExpertController | None = None) -> dict:
    """Reset ``env`` (``seed``, ``options``) and let the expert act until the episode ends or
    ``max_steps`` steps were taken; returns the last step's info dict, with ``max_push`` added
    (N: the largest ``insertion_force`` of the episode's steps)."""
    _, info = env.reset(seed=seed, options=options)
    ctrl = controller if controller is not None else ExpertController()
    ctrl.reset(env)
    limit = env.unwrapped.max_episode_steps if max_steps is None else int(max_steps)
    push = 0.0
    for _ in range(limit):
        _, _, terminated, truncated, info = env.step(ctrl.act(env))
        push = max(push, info["insertion_force"])
        if terminated or truncated:
            break
    return dict(info, max_push=push)
