"""The guidewire simulation in millimetres: the face the environments use.

Units: this wrapper takes and returns millimetres (positions, lengths, speeds in mm/s) and
radians, like the anatomy and the environments; the C++ core underneath is SI. The conversion
uses the package's one constant, :data:`endoarch.sim.vessel.MM`, here, in
:mod:`endoarch.sim.options` (the options, converted by its ``to_core``) and in
:mod:`endoarch.sim.vessel` only.
"""

from __future__ import annotations

import numpy as np

from endoarch import _core
from endoarch.sim.options import SimulationOptions, to_core
from endoarch.sim.options import real_number as _real
from endoarch.sim.vessel import MM, VesselMesh

SimulationError = _core.SimulationError

#: 7.5 Hz control, as in the paper.
CONTROL_PERIOD = 1.0 / 7.5


def _point_mm(value, name: str) -> np.ndarray:
    try:
        p = np.asarray(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a 3-vector of numbers, got {value!r}") from None
    if p.dtype.kind not in "iuf":
        raise ValueError(f"{name} must be a 3-vector of numbers, got {value!r}")
    p = p.astype(np.float64)
    if p.shape != (3,):
        raise ValueError(f"{name} must have shape (3,), got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ValueError(f"{name} must be finite, got {p}")
    return p


def step_stats(stats: _core.StepStats) -> dict:
    """The fields of a core ``StepStats`` as a dict (its properties, so none is listed here)."""
    return {name: getattr(stats, name) for name in _STATS_FIELDS}


_STATS_FIELDS = tuple(name for name, attr in vars(_core.StepStats).items()
                      if isinstance(attr, property) and not name.startswith("_"))


class Simulation:
    """A guidewire pushed and twisted at its proximal end through ``insertion_point`` along
    ``insertion_direction`` into a rigid vessel (``vessel_mesh``: a :class:`VesselMesh`, an object
    with ``.vertices``/``.faces`` in mm such as ``AorticArch.lumen_mesh()``, or None for free
    space).

    ``options``: a :class:`SimulationOptions` (mm; None = the defaults); keyword arguments change
    single options by their names (``friction=0.2``, ``substeps=4``, ``step_tolerance=1e-6``:
    :meth:`SimulationOptions.updated`), and ``self.options`` is the result.
    ``exact_contact``: the wall is queried on the mesh itself instead of the sampled distance
    field. ``sdf_spacing`` (mm) is the field's grid spacing; ``lazy_field``: the field builds
    each block (an eighth of a brick) on its first read (the values of the eager build that False
    asks for, which costs seconds up front).

    ``step(translation_speed, rotation_speed, duration)`` in mm/s and rad/s (clipped to
    ``max_translation_speed`` / ``max_rotation_speed``); a failed step raises
    :class:`SimulationError` and leaves the state of the start of that control step; ``reset()``
    starts again. The same inputs give bitwise the same outputs.
    """

    def __init__(self, wire_spec, vessel_mesh, insertion_point, insertion_direction,
                 options: SimulationOptions | None = None, *, exact_contact: bool = False,
                 sdf_spacing: float = 0.25, lazy_field: bool = True, **option_changes):
        if not isinstance(wire_spec, _core.WireSpec):
            raise TypeError(f"wire_spec must be an endoarch.sim.WireSpec, got {type(wire_spec).__name__}")
        if options is None:
            options = SimulationOptions()
        elif not isinstance(options, SimulationOptions):
            raise TypeError(f"options must be an endoarch.sim.SimulationOptions, got {type(options).__name__}")
        self.options = options.updated(**option_changes)
        core_options = to_core(self.options)  # ValueError naming a bad option
        sdf_spacing = _real(sdf_spacing, "sdf_spacing")
        if not (np.isfinite(sdf_spacing) and sdf_spacing > 0):
            raise ValueError(f"sdf_spacing must be a finite number > 0, got {sdf_spacing}")
        self.insertion_point = _point_mm(insertion_point, "insertion_point")
        direction = _point_mm(insertion_direction, "insertion_direction")
        biggest = np.max(np.abs(direction))
        if biggest == 0:
            raise ValueError("insertion_direction must be non-zero")
        direction = direction / biggest  # no under/overflow in the norm
        self.insertion_direction = direction / np.linalg.norm(direction)
        if vessel_mesh is None:
            self.vessel = None
            field = None
        else:
            self.vessel = vessel_mesh if isinstance(vessel_mesh, VesselMesh) else VesselMesh.from_lumen_mesh(vessel_mesh)
            try:
                field = self.vessel.distance_field(spacing_mm=sdf_spacing, lazy=lazy_field)
            except ValueError as e:  # the field's own argument names
                raise ValueError(f"sdf_spacing {sdf_spacing:g} mm: {e}") from None
        self.wire_spec = wire_spec
        self._core = _core.Simulation(wire_spec, field, bool(exact_contact), list(self.insertion_point * MM),
                                      list(self.insertion_direction), core_options)

    @property
    def max_insertion_force(self) -> float:
        """N (the option; 0 = no limit)."""
        return self.options.max_insertion_force

    def reset(self, inserted_length: float = 0.0, rotation: float = 0.0) -> None:
        """Back to ``inserted_length`` mm inserted (rest shape) and ``rotation`` rad."""
        self._core.reset(_real(inserted_length, "inserted_length") * MM, _real(rotation, "rotation"))

    def snapshot(self):
        """The whole state (wire poses and velocities, contact multipliers and anchors,
        insertion) as an ``_core.SimulationSnapshot``: :meth:`restore` returns to it exactly, so
        the steps after it repeat bit for bit (for look-ahead controllers that try commands and
        go back), also in another Simulation built from the same wire, vessel and options. It
        copies and pickles (to another process, a file); ``snapshot.state()`` is its dict of
        float64 arrays (SI units)."""
        return self._core.snapshot()

    def restore(self, snapshot) -> None:
        """Return to a :meth:`snapshot` of this simulation (ValueError for another wire's)."""
        self._core.restore(snapshot)

    def step(self, translation_speed: float, rotation_speed: float, duration: float = CONTROL_PERIOD) -> dict:
        """Advance ``duration`` s at ``translation_speed`` mm/s and ``rotation_speed`` rad/s.
        Returns the solver statistics of the core's ``StepStats`` as a dict by its field names
        (:func:`step_stats`): ``newton_iterations``, ``factorisations`` (above the iterations:
        retries of Hessians shifted to be positive definite), ``regularisations``,
        ``backtracks``, ``bisections`` (substeps retried shorter), ``damped_substeps`` (snap
        damping), ``stalled_substeps`` / ``held_substeps`` (insertion force limit, hold when
        stuck), ``patient_substeps`` (the patient last try), ``multiplier_updates`` (re-solves after raising the multipliers of contacts the
        penalty pressed in), ``contact_follows`` (Newton iterations after which points that slid
        far along the wall were re-linearised), and ``seconds_assembly``, ``seconds_factor``,
        ``seconds_solve``, ``seconds_contact_detection`` (wall queries and expansions),
        ``seconds_total``."""
        translation_speed = _real(translation_speed, "translation_speed")
        rotation_speed = _real(rotation_speed, "rotation_speed")
        if not (np.isfinite(translation_speed) and np.isfinite(rotation_speed)):
            raise ValueError(f"speeds must be finite, got ({translation_speed}, {rotation_speed})")
        return step_stats(self._core.step(translation_speed * MM, rotation_speed, _real(duration, "duration")))

    def wire_positions(self) -> np.ndarray:
        """Deployed nodes, tip first, ending at the insertion point, (N, 3) mm."""
        return self._core.wire_positions() / MM

    def collision_positions(self) -> np.ndarray:
        """Collision points inside the body, tip first, (M, 3) mm."""
        return self._core.collision_positions() / MM

    @property
    def tip_position(self) -> np.ndarray:
        return self._core.tip_position / MM

    @property
    def inserted_length(self) -> float:
        """mm, within [0, total_length]."""
        return self._core.inserted_length / MM

    @property
    def total_length(self) -> float:
        return self._core.total_length / MM

    @property
    def insertion_force(self) -> float:
        """Axial compression of the wire at the insertion point, N (> 0 when pushed)."""
        return self._core.insertion_force

    @property
    def rotation(self) -> float:
        """rad"""
        return self._core.rotation

    def contacts(self) -> dict:
        """Contacts of the last step: ``position`` (K, 3) mm, ``normal`` (K, 3), ``normal_force``
        (K,) N, ``tangential_force`` (K, 3) N on the wire, ``gap`` (K,) mm (negative = penetration)."""
        c = self._core.contacts()
        return {"position": c["position"] / MM, "normal": c["normal"], "normal_force": c["normal_force"],
                "tangential_force": c["tangential_force"], "gap": c["gap"] / MM}
