"""The guidewire simulation in millimetres: the face the environments use.

Units: this wrapper takes and returns millimetres (positions, lengths, speeds in mm/s) and
radians, like the anatomy and the environments; the C++ core underneath is SI. The conversion
uses the package's one constant, :data:`endoarch.sim.vessel.MM`, here and in
:mod:`endoarch.sim.vessel` only.
"""

from __future__ import annotations

import numpy as np

from endoarch import _core
from endoarch.sim.vessel import MM, VesselMesh

SimulationError = _core.SimulationError

#: 7.5 Hz control, as in the paper.
CONTROL_PERIOD = 1.0 / 7.5


def _real(value, name: str) -> float:
    """A real scalar (int or float, numpy ones included; not bool, str or an array)."""
    a = None if isinstance(value, (str, bytes)) else np.asarray(value)
    if a is None or a.ndim != 0 or a.dtype.kind not in "iuf":
        raise TypeError(f"{name} must be a real number, got {value!r}")
    return float(a)


def _int(value, name: str, minimum: int) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    if value > 2**31 - 1:  # a C int in the core
        raise ValueError(f"{name} must be at most {2**31 - 1}, got {value!r}")
    return int(value)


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


class Simulation:
    """A guidewire pushed and twisted at its proximal end through ``insertion_point`` along
    ``insertion_direction`` into a rigid vessel (``vessel_mesh``: a :class:`VesselMesh`, an object
    with ``.vertices``/``.faces`` in mm such as ``AorticArch.lumen_mesh()``, or None for free
    space).

    ``step(translation_speed, rotation_speed, duration)`` in mm/s and rad/s (clipped to
    ``max_translation_speed`` / ``max_rotation_speed``); a failed step raises
    :class:`SimulationError` and leaves the state of the start of that control step; ``reset()``
    starts again. The same inputs give bitwise the same outputs.

    Rotation reaches the deployed wire through its torsional stiffness; ``kinematic_twist=True``
    reproduces the reference simulator's rotation model (all rest frames turned at once).
    ``max_insertion_force`` (N): a substep whose advance would compress the wire at the insertion
    point beyond it is redone without advancing (the wire slips in the operator's hand; 0 = off).
    ``hold_when_stuck``: a substep that fails even at the smallest bisection (a tip jammed against
    the wall that the push would drive through it) is redone holding the inserted length, then
    the rotation too, and the step goes on (``step()["held_substeps"]`` counts them); False: the
    step fails at once.
    ``snap_damping_rate`` (1/s): a substep whose Newton solve fails even at the smallest
    bisection (a buckled or twisted wire that snaps, with no equilibrium near its start) is
    retried with the drag raised to this rate, then 10x and 100x it, so the snap proceeds over
    several substeps instead of failing (``step()["damped_substeps"]`` counts them); 0 turns it
    off. The hold fallback (``hold_when_stuck``) comes after it.
    ``lazy_field``: the vessel's distance field builds each brick on its first read (the same
    values as the eager build that False asks for, which costs seconds up front).
    ``contact_stiffness`` (N/m) is the penalty of the augmented Lagrangian; the multiplier update
    carries the accuracy, so a softer value mostly makes Newton cheaper.
    ``wall_curvature``: each substep expands the wall to second order (with its curvature) for
    collision points within 1 mm of it; False keeps tangent planes only, for comparison (it takes
    about twice the Newton iterations in an arch: ``bench/step_timing.py --no-wall-curvature``).
    """

    def __init__(self, wire_spec, vessel_mesh, insertion_point, insertion_direction, *,
                 friction: float = 0.1, substeps: int = 2, max_translation_speed: float = 40.0,
                 max_rotation_speed: float = 3.14, exact_contact: bool = False,
                 tip_element_length: float = 1.5, shaft_element_length: float = 4.0,
                 damping_rate: float = 5.0, sdf_spacing: float = 0.25, lazy_field: bool = True,
                 max_newton_iterations: int = 40,
                 newton_tolerance: float = 1e-5, contact_stiffness: float = 1e4,
                 kinematic_twist: bool = False, max_insertion_force: float = 2.0,
                 hold_when_stuck: bool = True, snap_damping_rate: float = 1e4, wall_curvature: bool = True):
        if not isinstance(wire_spec, _core.WireSpec):
            raise TypeError(f"wire_spec must be an endoarch.sim.WireSpec, got {type(wire_spec).__name__}")
        for name, value in (("friction", friction), ("max_translation_speed", max_translation_speed),
                            ("max_rotation_speed", max_rotation_speed), ("sdf_spacing", sdf_spacing)):
            value = _real(value, name)
            if not np.isfinite(value) or value < 0 or (value == 0 and name != "friction"):
                raise ValueError(f"{name} must be a finite number {'>= 0' if name == 'friction' else '> 0'}, got {value}")
        # The core checks the values of these; here only that they are numbers.
        (tip_element_length, shaft_element_length, damping_rate, newton_tolerance, contact_stiffness,
         max_insertion_force, snap_damping_rate) = (_real(v, n) for n, v in (
            ("tip_element_length", tip_element_length), ("shaft_element_length", shaft_element_length),
            ("damping_rate", damping_rate), ("newton_tolerance", newton_tolerance),
            ("contact_stiffness", contact_stiffness), ("max_insertion_force", max_insertion_force),
            ("snap_damping_rate", snap_damping_rate)))
        substeps = _int(substeps, "substeps", 1)
        max_newton_iterations = _int(max_newton_iterations, "max_newton_iterations", 1)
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
            field = self.vessel.distance_field(spacing_mm=sdf_spacing, lazy=lazy_field)
        self.wire_spec = wire_spec
        self.max_insertion_force = float(max_insertion_force)
        self._core = _core.Simulation(
            wire_spec, field, exact_contact, list(self.insertion_point * MM), list(self.insertion_direction),
            friction=float(friction), substeps=int(substeps), max_translation_speed=max_translation_speed * MM,
            max_rotation_speed=float(max_rotation_speed), tip_element_length=tip_element_length * MM,
            shaft_element_length=shaft_element_length * MM, damping_rate=float(damping_rate),
            max_newton_iterations=int(max_newton_iterations), newton_tolerance=float(newton_tolerance),
            normal_stiffness=float(contact_stiffness), kinematic_twist=bool(kinematic_twist),
            max_insertion_force=float(max_insertion_force), hold_when_stuck=bool(hold_when_stuck),
            snap_damping_rate=float(snap_damping_rate), wall_curvature_range=1e-3 if wall_curvature else 0.0)

    def reset(self, inserted_length: float = 0.0, rotation: float = 0.0) -> None:
        """Back to ``inserted_length`` mm inserted (rest shape) and ``rotation`` rad."""
        self._core.reset(_real(inserted_length, "inserted_length") * MM, _real(rotation, "rotation"))

    def snapshot(self):
        """The full state (wire, contact multipliers and anchors, insertion) as an opaque object;
        :meth:`restore` returns to it exactly, so the steps after it repeat bit for bit (for
        look-ahead controllers that try commands and go back)."""
        return self._core.snapshot()

    def restore(self, snapshot) -> None:
        """Return to a :meth:`snapshot` of this simulation (ValueError for another wire's)."""
        self._core.restore(snapshot)

    def step(self, translation_speed: float, rotation_speed: float, duration: float = CONTROL_PERIOD) -> dict:
        """Advance ``duration`` s at ``translation_speed`` mm/s and ``rotation_speed`` rad/s.
        Returns solver statistics: ``newton_iterations``, ``factorisations`` (above the
        iterations: retries of Hessians shifted to be positive definite), ``regularisations``,
        ``backtracks``, ``bisections`` (substeps retried shorter), ``damped_substeps`` (snap
        damping), ``stalled_substeps`` / ``held_substeps`` (insertion force limit), ``multiplier_updates``
        (re-solves after raising the multipliers of contacts the penalty pressed in),
        ``contact_follows`` (Newton iterations after which points that slid far along the wall were
        re-linearised), and
        ``seconds_assembly``, ``seconds_factor``, ``seconds_solve``, ``seconds_contact_detection``
        (wall queries and expansions), ``seconds_total``."""
        translation_speed = _real(translation_speed, "translation_speed")
        rotation_speed = _real(rotation_speed, "rotation_speed")
        if not (np.isfinite(translation_speed) and np.isfinite(rotation_speed)):
            raise ValueError(f"speeds must be finite, got ({translation_speed}, {rotation_speed})")
        return self._core.step(translation_speed * MM, rotation_speed, _real(duration, "duration"))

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
