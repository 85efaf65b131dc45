"""Guidewire navigation to a supra-aortic target in a generated aortic arch (Gymnasium env).

Reproduces the task of Karstensen et al. 2023: push and twist the 0.035" J-tip wire at its
proximal end so that its tip reaches a target in one of the arch's branches, observing the
wire only through three tracking points in an LAO fluoroscopy projection.

Units: mm, mm/s, rad, rad/s and N everywhere (the simulation wrapper's units).
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Mapping
from typing import Any, Sequence

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from endoarch.anatomy import AorticArch, GeometryDistribution
from endoarch.sim import Simulation, SimulationError, SimulationOptions, VesselMesh, WireSpec
from endoarch.sim.options import to_core

from .evalset import EvalSet, as_evalset
from .observation import TrackingFrame, observation_vector, tracking_points

#: Episode lengths of the paper at 7.5 Hz: 20 s in training, 60 s in evaluation.
MODE_STEPS = {"train": 150, "eval": 450}
#: Reward terms (paper): a per-step cost, a path-length shaping factor (per mm), the success bonus.
STEP_COST = -0.005
PATH_FACTOR = -0.001
SUCCESS_BONUS = 1.0
# The tip "sits at an open vessel end" when it is within the end's lumen radius plus this margin
# (mm) of an open end (open_vessel_ends), with more than VESSEL_END_MIN_INSERTED mm inserted
# (the reference's rule); the episode is then truncated. The lumen mesh closes its ends, so a
# wire pushed on would only press against an artificial cap.
VESSEL_END_MARGIN = 1.0
VESSEL_END_MIN_INSERTED = 10.0
# The simulation options the env sets from its own keywords (their defaults are the Simulation's,
# but max_insertion_force's, which is the paper's kinematic insertion).
_ENV_OPTIONS = ("friction", "max_translation_speed", "max_rotation_speed", "max_insertion_force")
_SIM_DEFAULTS = SimulationOptions()


def open_vessel_ends(arch) -> dict[str, tuple[np.ndarray, float]]:
    """The open ends of an arch's vessels: branch name -> (last centerline point in mm, its
    lumen radius). A branch whose last point is where other branches start (the bct ends in the
    rsa / rcca bifurcation) does not end there: the lumen goes on."""
    starts = np.array([b.centerline[0] for b in arch.branches.values() if b.parent is not None]
                      or np.empty((0, 3)))
    ends = {}
    for name, b in arch.branches.items():
        end = np.asarray(b.centerline[-1], dtype=float)
        if len(starts) and np.min(np.linalg.norm(starts - end, axis=1)) < 0.1:  # mm
            continue
        ends[name] = (end, float(b.radii[-1]))
    return ends


# --------------------------------------------------------------------------- geometry cache

class _GeometryCache:
    """Process-wide LRU of (arch, VesselMesh) per exact geometry key.

    Shared by every env in a process (e.g. the members of a SyncVectorEnv), because a new
    geometry costs more than an episode on it (meshing, then the distance field's bricks as the
    wire first reaches them), while a cached one is ready with the bricks it has built. The key is exact (generate parameters or the arch's content hash), not the
    rounded ``geometry_id``, so two scale draws that agree to 4 digits never share a mesh.
    """

    def __init__(self, maxsize: int = 8):
        self.maxsize = int(maxsize)
        self._items: OrderedDict = OrderedDict()
        self._lock = threading.Lock()

    def get(self, key, build):
        with self._lock:
            hit = self._items.get(key)
            if hit is not None:
                self._items.move_to_end(key)
                return hit
        value = build()  # outside the lock: meshing takes a fraction of a second
        with self._lock:
            self._items[key] = value
            self._items.move_to_end(key)
            while len(self._items) > self.maxsize:
                self._items.popitem(last=False)
        return value

    def clear(self) -> None:
        with self._lock:
            self._items.clear()

    def __len__(self) -> int:
        return len(self._items)


#: 8 geometries: each holds its mesh, triangle tree and the field bricks its episodes read (tens of
#: MB; ``bench/geometry_timing.py`` measures the resident memory per cached geometry).
GEOMETRY_CACHE = _GeometryCache(maxsize=8)


def set_geometry_cache_size(n: int) -> None:
    """How many geometries (each a mesh and its distance field, tens of MB) a process keeps."""
    if int(n) < 1:
        raise ValueError(f"geometry cache size must be >= 1, got {n}")
    GEOMETRY_CACHE.maxsize = int(n)


# --------------------------------------------------------------------------- validation

def _positive(name: str, value, allow_zero: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if not np.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        raise ValueError(f"{name} must be a finite number {'>= 0' if allow_zero else '> 0'}, got {value!r}")
    return v


def _positive_int(name: str, value) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
    return int(value)


_GENERATE_KEYS = {"arch_type", "seed", "width_scale", "height_scale", "diameter_scale", "rotation"}


def _fixed_geometry(item, i: int) -> AorticArch:
    """An AorticArch, or a dict of AorticArch.generate arguments -> the AorticArch."""
    if isinstance(item, AorticArch):
        return item
    if isinstance(item, dict):
        unknown = set(item) - _GENERATE_KEYS
        if unknown or not {"arch_type", "seed"} <= set(item):
            raise ValueError(f"geometry[{i}]: a dict needs arch_type and seed and may have only "
                             f"{sorted(_GENERATE_KEYS)}; got keys {sorted(item)}")
        arch = AorticArch.generate(**item)  # raises ValueError naming a bad field
        # generate takes non-finite Euler angles; they would surface only in meshing
        if not all(np.isfinite(b.centerline).all() for b in arch.branches.values()):
            raise ValueError(f"geometry[{i}]: non-finite arch coordinates from rotation={item.get('rotation')!r}")
        return arch
    raise ValueError(f"geometry[{i}] must be an AorticArch or a dict of AorticArch.generate "
                     f"arguments, got {type(item).__name__}")


def _action_array(action) -> np.ndarray:
    """``action`` as a (2,) float array clipped to [-1, 1]; ValueError / TypeError naming the
    defect (non-finite values are refused, not clipped: they mean a broken policy)."""
    try:
        a = np.asarray(action)
    except (TypeError, ValueError) as e:
        raise ValueError(f"action must be an array of shape (2,), got {action!r} ({e})") from None
    if a.dtype.kind not in "biuf":
        raise TypeError(f"action must be a real numeric array of shape (2,), got dtype {a.dtype}: {action!r}")
    if a.shape != (2,):
        raise ValueError(f"action must have shape (2,), got shape {a.shape}: {action!r}")
    a = a.astype(np.float64)
    if not np.all(np.isfinite(a)):
        raise ValueError(f"action must be finite, got {action!r}")
    return np.clip(a, -1.0, 1.0)


def _target_option(target):
    """The reset option ``target`` checked: None, a branch name, a finite 3-D point (mm) or
    (branch name, point)."""
    if target is None or isinstance(target, str):
        return target
    branch, point = None, target
    if isinstance(target, (tuple, list)) and len(target) == 2 and isinstance(target[0], str):
        branch, point = target
    try:
        point = np.asarray(point, dtype=np.float64)
    except (TypeError, ValueError):
        point = None
    if point is None or point.shape != (3,):
        raise ValueError("reset option target must be a branch name, a 3-D point in mm or "
                         f"(branch, point), got {target!r}")
    if not np.all(np.isfinite(point)):
        raise ValueError(f"reset option target must be finite, got {target!r}")
    return point.copy() if branch is None else (branch, point.copy())


def _wire_to_dict(spec) -> dict:
    """A WireSpec as plain data (the compiled class does not pickle)."""
    fields = ("kind", "length", "radius", "youngs_modulus", "poisson_ratio", "density",
              "arc_radius", "num_elements")
    return {"name": spec.name,
            "sections": [{f: getattr(sec, f) for f in fields} for sec in spec.sections]}


def _wire_from_dict(d: dict):
    from endoarch.sim import Section
    return WireSpec([Section(**sec) for sec in d["sections"]], d["name"])


# --------------------------------------------------------------------------- the env

class AorticArchNav(gym.Env):
    """Navigate the J-tip guidewire from the insertion point to a supra-aortic target.

    **Vector envs**: works with ``gymnasium.vector.SyncVectorEnv`` and ``AsyncVectorEnv`` in their
    default autoreset mode ``NEXT_STEP`` (the step after an episode ends returns the first
    observation of the next episode); both are tested. Each worker process keeps its own geometry
    cache (``set_geometry_cache_size``; one geometry holds tens of MB).

    **Action** ``Box(-1, 1, (2,), float32)``: (translation, rotation) speed commands, scaled by
    ``max_translation_speed`` (mm/s, default 40) and ``max_rotation_speed`` (rad/s, default
    3.14), held for one control period ``1 / control_frequency`` s (default 7.5 Hz). Out of
    range actions are clipped; NaN / inf, another shape or a non-numeric dtype raise
    ValueError / TypeError (the episode is unchanged).

    **Observation** ``Box(-1, 1, (16,), float32)``, all positions in the LAO tracking frame
    (patient frame rotated -25 deg about z then 5 deg about x; depth dropped; (x', z') relative
    to the insertion point), mapped to [-1, 1] by the projected bounding box of the episode's
    arch, then clipped:

    ======  =====================================================================
    index   content
    ======  =====================================================================
    0-1     tip (x', z'), current step
    2-3     tracking point 2 mm back from the tip along the projected wire, current
    4-5     tracking point 4 mm back, current
    6-11    the same three points at the previous step (at reset: = current)
    12-13   target (x', z')
    14-15   last action (translation, rotation) in [-1, 1] (zeros at reset)
    ======  =====================================================================

    **Reward** per step: ``-0.005 - 0.001 * (L_t - L_{t-1}) + 1 [success]`` with ``L`` the
    distance (mm) from the tip to the target along the centerlines
    (``arch.path_length``). **terminated** when the tip is within ``target_threshold`` mm
    (3-D) of the target; **truncated** after ``max_episode_steps`` (150 in ``mode="train"``,
    450 in ``"eval"``), when the tip sits at an open vessel end (within the end's radius + 1 mm
    of a branch's last centerline point with more than 10 mm inserted, as the reference; not
    where other branches start, as at the bct's end, see :func:`open_vessel_ends`):
    ``info["vessel_end"]`` names the branch; the mesh caps the ends, so forward motion would
    only press on an artificial cap), or when the simulation fails (``info["sim_error"]`` holds
    the message; the wire keeps the state of the start of the failed step, and the next reset
    works).

    **info**: ``success``, ``path_length`` (mm), ``path_ratio`` (now / at reset), ``steps``,
    ``trajectory_length`` (mm, sum of tip displacements), ``average_translation_speed`` (mm/s,
    mean |commanded translation speed|, the paper's metric), ``tip_speed`` (mm/s, trajectory
    length / elapsed time), ``max_contact_force`` and ``mean_contact_force`` (N: the total wall
    normal force on the wire per step, maximum and mean over the episode's steps so far),
    ``inserted_length`` (mm), ``insertion_force`` (N, the push at the insertion point; negative
    = pulling), ``geometry_id``, ``target_branch``, ``target_point`` (3-D, mm);
    with ``state3d=True`` also ``info["state3d"]``: the unnormalised 3-D state, a dict of
    ``tracking`` (3, 3) mm and ``tracking_previous`` (3, 3) mm (patient frame; the 3-D points
    of the tracking points), ``target`` (3,) mm, ``last_action`` (2,) in [-1, 1],
    ``inserted_length`` mm and ``rotation`` rad.

    **Push** (``max_insertion_force``, N, default 0): ``0`` drives the insertion kinematically,
    with whatever force it takes, as the reference simulator (SOFA's interventional controller)
    does: the paper's task. A positive value is the force a hand can push with: a substep whose
    advance would compress the wire at the insertion point beyond it is redone without
    advancing (the wire slips). The choice decides how deep the paper's wire gets: past a
    branch's ostium its stiff shaft (0.89 mm, 80 GPa) must bend into the branch, and the push
    that takes is 5-30 N (measured with the privileged experts, ``bench/expert_reach.py``),
    while at 2 N the wire prolapses into the aorta and the tip falls back out, so targets
    deeper than ~20 mm past an ostium stay out of reach. ``info["insertion_force"]`` and the
    wall forces report what the kinematic insertion takes.

    **Simulation** (``sim_options``): a :class:`~endoarch.sim.SimulationOptions` or a dict of
    its fields by name (mm, ``SimulationOptions.updated``) for everything else the simulation
    takes; ``friction``, the speed limits and ``max_insertion_force`` are the env's own keywords
    (``env.sim_options`` holds the result).

    **Geometry** (``geometry``): ``None`` (the paper's training distribution:
    ``GeometryDistribution.paper()``, six types, all seeds, width/height scale 0.7-1.3,
    diameter scale 0.75), a :class:`GeometryDistribution` or its ``to_dict()``, an
    :class:`AorticArch`, or a list of AorticArch / dicts of ``AorticArch.generate`` arguments
    (one picked uniformly per geometry change). Alternatively the shortcuts ``arch_types``,
    ``seeds``, ``width_scale``, ``height_scale``, ``diameter_scale``, ``seed_range`` build a
    GeometryDistribution (unset ones take the paper's values; ``seed_range`` = [lo, hi) of the arch
    seeds when no seed list is given, so that training and evaluation envs can share no arch). ``geometry_change_interval``:
    episodes per geometry (1 = a new one every episode). ``target_branches``: restrict targets
    to these branches. ``reset(options=...)`` accepts ``"geometry"`` (an AorticArch or a
    generate dict) and ``"target"`` (a branch name, a 3-D point in mm, or ``(branch, point)``)
    to fix an episode.

    **Evaluation sets** (``evalset``: an :class:`~endoarch.envs.evalset.EvalSet` or the path of
    its JSON file, see ``endoarch-evalset``): every ``reset()`` takes the set's next entry in
    order (geometry and target; cycling after the last), deterministically: nothing is drawn
    from ``np_random`` for them. ``reset(options={"evalset_index": i})`` picks entry
    ``i % len(evalset)`` (later resets go on from ``i + 1``); ``info["evalset_index"]`` says
    which entry the episode runs. The geometry keywords are then not used for choosing episodes
    (explicit ``"geometry"`` / ``"target"`` reset options still override an entry).

    Meshes are cached on disk under ``cache_dir`` (default: the anatomy package's cache) and
    the simulator's vessel (distance field) per geometry in a process-wide LRU, so episodes
    on a geometry already seen start in milliseconds; a new one costs its meshing and field
    index before its first step and its field's bricks as the wire reaches them (both measured
    by ``bench/geometry_timing.py``).

    Everything random is drawn from ``self.np_random``: the same ``reset(seed=...)`` and
    actions give the same trajectory. The env pickles (before or after reset; the compiled
    simulation is rebuilt lazily, so an unpickled env must be reset before stepping).
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 7.5}

    def __init__(self, geometry=None, *, arch_types: Sequence[str] | None = None,
                 seeds: Sequence[int] | None = None, width_scale=None, height_scale=None,
                 diameter_scale=None, seed_range=None, geometry_change_interval: int = 1,
                 target_branches: Sequence[str] | None = None,
                 friction: float = _SIM_DEFAULTS.contact.friction, max_insertion_force: float = 0.0,
                 control_frequency: float = 7.5, max_translation_speed: float = _SIM_DEFAULTS.max_translation_speed,
                 max_rotation_speed: float = _SIM_DEFAULTS.max_rotation_speed, mode: str = "train",
                 max_episode_steps: int | None = None, target_threshold: float = 5.0,
                 cache_dir=None, state3d: bool = False, random_start_rotation: bool = False,
                 render_mode: str | None = None, render_size: tuple[int, int] = (256, 256),
                 sim_options: SimulationOptions | dict | None = None, wire_spec=None, evalset=None):
        super().__init__()
        # ---- validation: every bad value raises a ValueError that names its keyword
        self.friction = _positive("friction", friction, allow_zero=True)
        self.max_insertion_force = _positive("max_insertion_force", max_insertion_force, allow_zero=True)
        self.control_frequency = _positive("control_frequency", control_frequency)
        self.max_translation_speed = _positive("max_translation_speed", max_translation_speed)
        self.max_rotation_speed = _positive("max_rotation_speed", max_rotation_speed)
        self.target_threshold = _positive("target_threshold", target_threshold)
        if mode not in MODE_STEPS:
            raise ValueError(f"mode must be one of {sorted(MODE_STEPS)}, got {mode!r}")
        self.mode = mode
        self.max_episode_steps = (MODE_STEPS[mode] if max_episode_steps is None
                                  else _positive_int("max_episode_steps", max_episode_steps))
        self.geometry_change_interval = _positive_int("geometry_change_interval", geometry_change_interval)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, "
                             f"got {render_mode!r}")
        self.render_mode = render_mode
        try:
            size = tuple(int(s) for s in render_size)
        except (TypeError, ValueError):
            size = ()
        if len(size) != 2 or min(size) < 16:
            raise ValueError(f"render_size must be (height, width) with both >= 16, got {render_size!r}")
        self.render_size = size
        if sim_options is None or isinstance(sim_options, (dict, SimulationOptions)):
            given = sim_options if isinstance(sim_options, SimulationOptions) else None
            bad = ({n for n in _ENV_OPTIONS if given.option(n) != _SIM_DEFAULTS.option(n)} if given
                   else set(_ENV_OPTIONS) & set(sim_options or {}))
        else:
            raise ValueError(f"sim_options must be a SimulationOptions or a dict of its fields, got {sim_options!r}")
        if bad:
            raise ValueError(f"sim_options must not set {sorted(bad)}: use the env's own keywords")
        try:
            self.sim_options = (given or _SIM_DEFAULTS.updated(**(sim_options or {}))).updated(
                **{n: getattr(self, n) for n in _ENV_OPTIONS})
            to_core(self.sim_options)  # a bad option fails here, naming it, not at the first reset
        except (TypeError, ValueError) as e:
            raise ValueError(f"sim_options: {e}") from None
        if target_branches is not None:
            target_branches = (target_branches,) if isinstance(target_branches, str) else tuple(target_branches)
            if not target_branches:
                raise ValueError("target_branches must be None or name at least one branch")
        self.target_branches = target_branches
        self.cache_dir = cache_dir
        self.state3d = bool(state3d)
        self.random_start_rotation = bool(random_start_rotation)
        self.wire_spec = wire_spec  # None -> WireSpec.jtip_paper(), built lazily (picklable)
        self.evalset: EvalSet | None = None if evalset is None else as_evalset(evalset)
        self._evalset_next = 0
        self._evalset_index: int | None = None

        shortcuts = {k: v for k, v in (("arch_types", arch_types), ("seeds", seeds),
                                       ("width_scale", width_scale), ("height_scale", height_scale),
                                       ("diameter_scale", diameter_scale), ("seed_range", seed_range))
                     if v is not None}
        self._distribution: GeometryDistribution | None = None
        self._fixed: list | None = None
        if shortcuts:
            if geometry is not None:
                raise ValueError(f"geometry and the shortcut keywords {sorted(shortcuts)} are exclusive")
            base = GeometryDistribution.paper().to_dict()
            base.update(shortcuts)
            self._distribution = GeometryDistribution.from_dict(base)
        elif geometry is None:
            self._distribution = GeometryDistribution.paper()
        elif isinstance(geometry, GeometryDistribution):
            self._distribution = geometry
        elif isinstance(geometry, dict):
            self._distribution = GeometryDistribution.from_dict(geometry)
        elif isinstance(geometry, AorticArch):
            self._fixed = [_fixed_geometry(geometry, 0)]
        elif isinstance(geometry, (list, tuple)) and geometry:
            self._fixed = [_fixed_geometry(g, i) for i, g in enumerate(geometry)]
        else:
            raise ValueError("geometry must be None, a GeometryDistribution (or its dict), an "
                             f"AorticArch or a non-empty list of them, got {geometry!r}")

        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.observation_space = spaces.Box(-1.0, 1.0, shape=(16,), dtype=np.float32)
        self._action_scale = np.array([self.max_translation_speed, self.max_rotation_speed])
        self._dt = 1.0 / self.control_frequency
        self._clear_runtime()

    # ------------------------------------------------------------------ state handling
    def _clear_runtime(self) -> None:
        """Forget everything that is per-episode or holds compiled objects."""
        self.arch: AorticArch | None = None
        self.sim: Simulation | None = None
        self._vessel: VesselMesh | None = None
        self._key = None
        self._frame: TrackingFrame | None = None
        self._renderer = None
        self._human_state: dict = {}
        self._episodes_on_geometry = 0
        self._needs_reset = True

    def __getstate__(self):
        # The simulation and the vessel wrap C++ objects that do not pickle; they are rebuilt
        # from the (picklable) configuration at the next reset. np_random pickles.
        state = self.__dict__.copy()
        if state.get("wire_spec") is not None:
            state["wire_spec"] = _wire_to_dict(state["wire_spec"])
        for k in ("arch", "sim", "_vessel", "_key", "_frame", "_renderer", "_human_state"):
            state.pop(k, None)
        return state

    def __setstate__(self, state):
        self.__dict__.update(state)
        if isinstance(self.wire_spec, dict):
            self.wire_spec = _wire_from_dict(self.wire_spec)
        episodes = self.__dict__.get("_episodes_on_geometry", 0)
        self._clear_runtime()
        self._episodes_on_geometry = episodes

    @property
    def distribution(self) -> GeometryDistribution | None:
        return self._distribution

    # ------------------------------------------------------------------ geometry
    def _load(self, arch: AorticArch) -> tuple:
        """(key, arch, vessel): the cached copy of ``arch`` if this process has seen the same
        tree (by content hash: generated and loaded arches alike, with their exact scales)."""
        key = (arch.content_hash(), repr(self.cache_dir))

        def make():
            vessel = VesselMesh.from_lumen_mesh(arch.lumen_mesh(cache_dir=self.cache_dir))
            return arch, vessel
        cached_arch, vessel = GEOMETRY_CACHE.get(key, make)
        return key, cached_arch, vessel

    def _pick_geometry(self, options: dict) -> tuple:
        """(key, arch, vessel) for this episode, drawing from np_random only when needed."""
        if options.get("geometry") is not None:
            arch = _fixed_geometry(options["geometry"], 0)
        elif self._key is not None and self._episodes_on_geometry < self.geometry_change_interval:
            return self._key, self.arch, self._vessel
        elif self._fixed is not None:
            arch = self._fixed[int(self.np_random.integers(len(self._fixed)))]
        else:
            # Generating is a few ms; the expensive mesh and field come from the cache.
            arch = self._distribution.sample(self.np_random)
        self._episodes_on_geometry = 0
        return self._load(arch)

    def _pick_target(self, arch: AorticArch, target) -> tuple[str, np.ndarray]:
        target = _target_option(target)
        if isinstance(target, str):
            return self._sample_target(arch, (target,))
        if isinstance(target, tuple):
            return target
        if target is not None:
            return "custom", target
        return self._sample_target(arch, self.target_branches)

    def _sample_target(self, arch: AorticArch, branches) -> tuple[str, np.ndarray]:
        if branches is None:
            return arch.sample_target(self.np_random)
        cands = {k: v for k, v in arch.target_candidates.items() if k in branches}
        if not cands:
            raise ValueError(f"{arch.geometry_id}: no target candidates in branches {list(branches)}; "
                             f"available: {sorted(arch.target_candidates)}")
        # Uniform over the candidate points of the allowed branches (as arch.sample_target).
        sizes = np.array([len(p) for p in cands.values()])
        k = int(self.np_random.integers(sizes.sum()))
        i = int(np.searchsorted(np.cumsum(sizes), k, side="right"))
        name = list(cands)[i]
        return name, cands[name][k - int(sizes[:i].sum())].copy()

    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._needs_reset = True  # until this reset succeeds
        if options is not None and not isinstance(options, Mapping):
            raise TypeError(f"reset options must be a dict or None, got {type(options).__name__}: {options!r}")
        options = dict(options or {})
        unknown = set(options) - {"geometry", "target", "evalset_index"}
        if unknown:
            raise ValueError(f"unknown reset options {sorted(unknown, key=repr)}; "
                             "known: geometry, target, evalset_index")
        _target_option(options.get("target"))  # before anything changes
        self._evalset_index = None
        if self.evalset is not None:
            self._evalset_entry(options)
        elif options.get("evalset_index") is not None:
            raise ValueError("reset option evalset_index needs an env made with evalset=...")
        if seed is not None:
            self._key = None  # a seeded reset draws its geometry afresh: reproducible
        key, arch, vessel = self._pick_geometry(options)
        if key != self._key or self.sim is None:
            if self.wire_spec is None:
                self.wire_spec = WireSpec.jtip_paper()
            # Building a Simulation on a cached vessel is sub-millisecond (its field is kept).
            self.sim = Simulation(self.wire_spec, vessel, arch.insertion_point, arch.insertion_direction,
                                  self.sim_options)
            self._frame = TrackingFrame(arch)
            self._renderer = None
        self._key, self.arch, self._vessel = key, arch, vessel
        ends = open_vessel_ends(arch)
        names = list(ends)
        self._vessel_ends = (np.array([ends[n][0] for n in names]),
                             np.array([ends[n][1] + VESSEL_END_MARGIN for n in names]), names)
        self._episodes_on_geometry += 1

        self.target_branch, self.target = self._pick_target(arch, options.get("target"))
        self._target_2d = self._frame.project(self.target)
        rotation = float(self.np_random.uniform(0, 2 * np.pi)) if self.random_start_rotation else 0.0
        self.sim.reset(0.0, rotation)

        self._tracking_2d, self._tracking_3d = tracking_points(self.sim.wire_positions(), self._frame)
        self._prev_2d, self._prev_3d = self._tracking_2d, self._tracking_3d
        self._last_action = np.zeros(2)
        self._tip = self.sim.tip_position.copy()
        self._path_start = self._path = self.arch.path_length(self._tip, self.target)
        self._steps = 0
        self._trajectory = 0.0
        self._speed_sum = 0.0
        self._force_max = 0.0
        self._force_sum = 0.0
        self._success = False
        self._needs_reset = False
        if self.render_mode == "human":
            self.render()
        return self._observation(), self._info()

    def _evalset_entry(self, options: dict) -> None:
        """Fill the episode's geometry and target from the eval set's next (or chosen) entry."""
        i = options.pop("evalset_index", None)
        if i is None:
            i = self._evalset_next
        elif isinstance(i, bool) or not isinstance(i, (int, np.integer)) or i < 0:
            raise ValueError(f"evalset_index must be an integer >= 0, got {i!r}")
        i = int(i) % len(self.evalset)
        entry = self.evalset[i]
        self._evalset_next = (i + 1) % len(self.evalset)
        self._evalset_index = i
        if options.get("geometry") is None:
            options["geometry"] = entry.geometry
        if options.get("target") is None:
            options["target"] = (entry.target_branch, entry.target_point)

    def step(self, action):
        if self._needs_reset or self.sim is None:
            raise RuntimeError("call reset() before step() (also after unpickling or episode end)")
        a = _action_array(action)
        error = None
        try:
            self.simulate_command(a)
        except SimulationError as e:  # the wire keeps the state of the start of this step
            error = str(e) or type(e).__name__
        self._steps += 1
        self._last_action = a
        self._speed_sum += float(abs(a[0] * self._action_scale[0]))
        self._prev_2d, self._prev_3d = self._tracking_2d, self._tracking_3d
        reward = STEP_COST
        if error is None:
            self._tracking_2d, self._tracking_3d = tracking_points(self.sim.wire_positions(), self._frame)
            tip = self.sim.tip_position.copy()
            self._trajectory += float(np.linalg.norm(tip - self._tip))
            self._tip = tip
            path = self.arch.path_length(tip, self.target)
            reward += PATH_FACTOR * (path - self._path)
            self._path = path
            force = float(np.sum(self.sim.contacts()["normal_force"]))
            self._force_max = max(self._force_max, force)
            self._force_sum += force
            self._success = self.reached(tip)
        if self._success:
            reward += SUCCESS_BONUS
        terminated = self._success
        at_end = None if (terminated or error is not None) else self._vessel_end()
        truncated = (not terminated) and (error is not None or at_end is not None
                                          or self._steps >= self.max_episode_steps)
        self._needs_reset = terminated or truncated
        info = self._info()
        if error is not None:
            info["sim_error"] = error
        if at_end is not None:
            info["vessel_end"] = at_end
        if self.render_mode == "human":
            self.render()
        return self._observation(), float(reward), terminated, truncated, info

    def simulate_command(self, action) -> None:
        """Advance the simulation one control step under ``action`` (in [-1, 1]^2, scaled to the
        speed limits) exactly as :meth:`step` does, without the episode's bookkeeping: for
        look-ahead controllers that try commands between ``sim.snapshot()`` and
        ``sim.restore()``. Raises SimulationError when the step fails."""
        speed = _action_array(action) * self._action_scale
        self.sim.step(float(speed[0]), float(speed[1]), duration=self._dt)

    def reached(self, tip) -> bool:
        """The success test: ``tip`` (mm) within ``target_threshold`` of the target."""
        return bool(np.linalg.norm(np.asarray(tip) - self.target) <= self.target_threshold)

    def _vessel_end(self) -> str | None:
        """The branch whose open end the tip sits at, or None (see the class docstring)."""
        if self.sim.inserted_length <= VESSEL_END_MIN_INSERTED:
            return None
        ends, reach, names = self._vessel_ends
        d = np.linalg.norm(ends - self.sim.tip_position, axis=1)
        k = int(np.argmin(d - reach))
        return names[k] if d[k] <= reach[k] else None

    # ------------------------------------------------------------------ observation / info
    def _observation(self) -> np.ndarray:
        return observation_vector(self._tracking_2d, self._prev_2d, self._target_2d,
                                  self._last_action, self._frame)

    def _info(self) -> dict[str, Any]:
        elapsed = self._steps * self._dt
        info = {
            "success": self._success,
            "path_length": float(self._path),
            "path_ratio": float(self._path / self._path_start) if self._path_start > 0 else 0.0,
            "steps": self._steps,
            "trajectory_length": self._trajectory,
            "average_translation_speed": self._speed_sum / self._steps if self._steps else 0.0,
            "tip_speed": self._trajectory / elapsed if elapsed > 0 else 0.0,
            "max_contact_force": self._force_max,
            "mean_contact_force": self._force_sum / self._steps if self._steps else 0.0,
            "inserted_length": float(self.sim.inserted_length),
            "insertion_force": float(self.sim.insertion_force),
            "geometry_id": self.arch.geometry_id,
            "target_branch": self.target_branch,
            "target_point": self.target.copy(),
        }
        if self._evalset_index is not None:
            info["evalset_index"] = self._evalset_index
        if self.state3d:
            info["state3d"] = {"tracking": self._tracking_3d.copy(),
                               "tracking_previous": self._prev_3d.copy(),
                               "target": self.target.copy(),
                               "last_action": self._last_action.copy(),
                               "inserted_length": float(self.sim.inserted_length),
                               "rotation": float(self.sim.rotation)}
        return info

    # ------------------------------------------------------------------ rendering
    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array'")
            return None
        if self.sim is None:
            raise RuntimeError("call reset() before render()")
        if self._renderer is None:
            from .rendering import FluoroRenderer
            self._renderer = FluoroRenderer(self.arch, self._frame, size=self.render_size)
        img = self._renderer.frame_image(self.sim.wire_positions(), self._tracking_2d, self._target_2d)
        if self.render_mode == "human":
            from .rendering import show_human
            show_human(img, self._human_state, self.metadata["render_fps"])
            return None
        return img

    def close(self):
        fig = self._human_state.get("fig") if self._human_state else None
        if fig is not None:
            import matplotlib.pyplot as plt
            plt.close(fig)
        self._human_state = {}
        super().close()
