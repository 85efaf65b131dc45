"""
endoarch C++ core (SI units: m, kg, s, N, Pa, rad)
"""
from __future__ import annotations
import collections.abc
import numpy
import numpy.typing
import typing
__all__: list[str] = ['ContactParams', 'NewtonOptions', 'Rod', 'Section', 'Simulation', 'SimulationError', 'SimulationOptions', 'SimulationSnapshot', 'SolveReport', 'SolverError', 'StepStats', 'VesselMesh', 'VesselSdf', 'WireSpec', 'sphere_union_field']
class SolverError(RuntimeError):
    pass
class Section:
    """
    One wire section, proximal to distal (SI units).
    """
    def __init__(self, *, kind: str = 'straight', length: typing.SupportsFloat | typing.SupportsIndex, radius: typing.SupportsFloat | typing.SupportsIndex, youngs_modulus: typing.SupportsFloat | typing.SupportsIndex, poisson_ratio: typing.SupportsFloat | typing.SupportsIndex = 0.33, density: typing.SupportsFloat | typing.SupportsIndex = 6450.0, arc_radius: typing.SupportsFloat | typing.SupportsIndex = 0.0, plane_angle: typing.SupportsFloat | typing.SupportsIndex = 0.0, num_elements: typing.SupportsInt | typing.SupportsIndex = 0) -> None:
        """
        kind: 'straight' or 'arc'; length, radius, arc_radius in m; youngs_modulus in Pa; density in kg/m^3; plane_angle (rad) turns the arc's bending plane about the tangent; num_elements: elements in this section (0 = decided by the rod).
        """
    def __repr__(self) -> str:
        ...
    @property
    def arc_radius(self) -> float:
        ...
    @property
    def axial_stiffness(self) -> float:
        """
        EA, N
        """
    @property
    def bending_stiffness(self) -> float:
        """
        EI, N m^2
        """
    @property
    def density(self) -> float:
        ...
    @property
    def kind(self) -> str:
        ...
    @property
    def length(self) -> float:
        ...
    @property
    def num_elements(self) -> int:
        ...
    @property
    def plane_angle(self) -> float:
        ...
    @property
    def poisson_ratio(self) -> float:
        ...
    @property
    def radius(self) -> float:
        ...
    @property
    def torsional_stiffness(self) -> float:
        """
        GJ, N m^2
        """
    @property
    def youngs_modulus(self) -> float:
        ...
class WireSpec:
    """
    A wire as sections from the proximal end to the tip (SI units).
    """
    @staticmethod
    def jtip_paper() -> WireSpec:
        """
        The paper's 450 mm 0.035" J-tip guidewire: 434.8 mm shaft (0.89 mm, 80 GPa) and a 72-degree, 12.1 mm-radius tip arc (0.70 mm, 17 GPa); nitinol density and Poisson ratio.
        """
    @staticmethod
    def straight_sample(length: typing.SupportsFloat | typing.SupportsIndex) -> WireSpec:
        """
        The validation cases' sample wire: r = 0.445 mm, E = 60 GPa, nu = 0.33, 6450 kg/m^3.
        """
    def __init__(self, sections: collections.abc.Sequence[Section], name: str = 'custom') -> None:
        ...
    def rest_pose(self, s: typing.SupportsFloat | typing.SupportsIndex) -> tuple[typing.Any, typing.Any]:
        """
        (position (3,), quaternion (4,) w,x,y,z) of the rest shape at abscissa s (m) from the proximal end
        """
    @property
    def name(self) -> str:
        ...
    @property
    def sections(self) -> list[Section]:
        ...
    @property
    def total_length(self) -> float:
        """
        m
        """
class SolveReport:
    """
    Outcome of a static solve or a dynamic step.
    """
    def __repr__(self) -> str:
        ...
    @property
    def converged(self) -> bool:
        ...
    @property
    def iterations(self) -> int:
        ...
    @property
    def last_step_norm(self) -> float:
        ...
    @property
    def load_steps(self) -> int:
        ...
    @property
    def regularisations(self) -> int:
        ...
    @property
    def seconds_assembly(self) -> float:
        ...
    @property
    def seconds_factor(self) -> float:
        ...
    @property
    def seconds_solve(self) -> float:
        ...
    @property
    def seconds_wall(self) -> float:
        ...
    @property
    def status(self) -> str:
        ...
class Rod:
    """
    A discretised rod and its Newton solver. SI units; node 0 is the proximal end; orientations are unit quaternions (w, x, y, z) whose local x axis is the tangent.
    """
    linear_solver: str
    @staticmethod
    def from_rest_shape(positions: typing.Any, orientations: typing.Any, material: Section) -> Rod:
        """
        A rod whose rest shape is given node by node: positions (N,3) m, orientations (N,4).
        """
    def __init__(self, spec: WireSpec, num_elements: typing.SupportsInt | typing.SupportsIndex = 0) -> None:
        """
        Discretise spec; num_elements is distributed over the sections by length unless every section gives its own num_elements.
        """
    def clamp(self, node: typing.SupportsInt | typing.SupportsIndex, position: typing.Any = None, orientation: typing.Any = None) -> None:
        """
        Prescribe the node's pose (default: its current pose); its DOFs are eliminated exactly.
        """
    def clear_loads(self) -> None:
        ...
    def fix_dofs(self, node: typing.SupportsInt | typing.SupportsIndex, mask: typing.SupportsInt | typing.SupportsIndex) -> None:
        """
        Fix DOFs of a node at their current values: bits 0-2 world translation x,y,z, bits 3-5 body rotation x,y,z.
        """
    def internal_forces(self) -> dict:
        """
        Element stress resultants at the element midpoints, (E,3) each: 'force' and 'moment' in the world frame (N, N m); 'force_local' (axial, shear, shear) and 'moment_local' (twist, bending, bending).
        """
    def reset(self) -> None:
        """
        back to the rest shape at rest (loads and clamps are kept)
        """
    def set_force(self, node: typing.SupportsInt | typing.SupportsIndex, force: typing.Any) -> None:
        """
        dead nodal force, world frame, N
        """
    def set_gravity(self, gravity: typing.Any) -> None:
        """
        m/s^2
        """
    def set_moment(self, node: typing.SupportsInt | typing.SupportsIndex, moment: typing.Any) -> None:
        """
        conservative nodal moment, world frame, N m (see rod_system.hpp)
        """
    def set_state(self, positions: typing.Any, orientations: typing.Any, velocities: typing.Any = None, angular_velocities: typing.Any = None) -> None:
        ...
    def solve_static(self, load_steps: typing.SupportsInt | typing.SupportsIndex = 1, max_iterations: typing.SupportsInt | typing.SupportsIndex = 60, tolerance: typing.SupportsFloat | typing.SupportsIndex = 1e-10, check: bool = True) -> SolveReport:
        """
        Static equilibrium by Newton with load stepping (1 to 1000 equal load increments). Raises SolverError on failure unless check=False.
        """
    def step(self, dt: typing.SupportsFloat | typing.SupportsIndex, max_iterations: typing.SupportsInt | typing.SupportsIndex = 60, tolerance: typing.SupportsFloat | typing.SupportsIndex = 1e-10, check: bool = True) -> SolveReport:
        """
        One backward-Euler step of dt seconds. Raises SolverError on failure unless check=False.
        """
    def time_newton_iteration(self, repeats: typing.SupportsInt | typing.SupportsIndex = 100) -> dict:
        """
        Seconds per Newton iteration (assembly, factorisation, solve) at the current state.
        """
    def unclamp(self, node: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def abscissae(self) -> numpy.typing.NDArray[numpy.float64]:
        """
        material abscissa of each node from the proximal end, m
        """
    @property
    def angular_velocities(self) -> numpy.typing.NDArray[numpy.float64]:
        """
        (N,3) rad/s, body frame
        """
    @property
    def damping_rate(self) -> float:
        """
        mass-proportional viscous drag alpha, 1/s (finite, >= 0)
        """
    @damping_rate.setter
    def damping_rate(self, arg1: typing.Any) -> None:
        ...
    @property
    def elastic_energy(self) -> float:
        """
        J
        """
    @property
    def kinetic_energy(self) -> float:
        """
        J
        """
    @property
    def node_masses(self) -> numpy.typing.NDArray[numpy.float64]:
        """
        lumped node masses, kg
        """
    @property
    def num_nodes(self) -> int:
        ...
    @property
    def orientations(self) -> numpy.typing.NDArray[numpy.float64]:
        """
        (N,4) w,x,y,z
        """
    @property
    def positions(self) -> numpy.typing.NDArray[numpy.float64]:
        """
        (N,3) m
        """
    @property
    def rest_positions(self) -> numpy.typing.NDArray[numpy.float64]:
        ...
    @property
    def time(self) -> float:
        ...
    @property
    def total_length(self) -> float:
        ...
    @property
    def velocities(self) -> numpy.typing.NDArray[numpy.float64]:
        """
        (N,3) m/s
        """
class VesselMesh:
    """
    Watertight, consistently oriented lumen mesh (SI metres) with an FCL BVH; exact closest point and signed distance (positive inside the lumen). An inward-oriented mesh is flipped (orientation_flipped).
    """
    def __init__(self, vertices: typing.Any, faces: typing.Any) -> None:
        """
        vertices (V, 3) float in m, faces (F, 3) int (0-based); ValueError if the mesh is not a valid closed surface.
        """
    def __repr__(self) -> str:
        ...
    def closest(self, points: typing.Any) -> typing.Any:
        """
        Exact closest wall point: for (3,) -> (distance, point (3,), face); for (N, 3) -> (distances (N,), points (N, 3), faces (N,)). m, unsigned.
        """
    def contains(self, points: typing.Any) -> typing.Any:
        """
        Strictly inside the lumen: bool for (3,), (N,) bool array for (N, 3).
        """
    def signed_distance(self, points: typing.Any) -> tuple:
        """
        Exact signed distance (> 0 inside) and its unit gradient: for (3,) -> (value, gradient (3,)); for (N, 3) -> (values (N,), gradients (N, 3)). m.
        """
    @property
    def area(self) -> float:
        """
        wall area, m^2
        """
    @property
    def bounds(self) -> tuple[numpy.typing.NDArray[numpy.float64], numpy.typing.NDArray[numpy.float64]]:
        """
        (min (3,), max (3,)) corners of the vertices' bounding box, m
        """
    @property
    def faces(self) -> numpy.typing.NDArray[numpy.int64]:
        """
        (F, 3) outward-oriented faces (flipped if the input was inward; a copy)
        """
    @property
    def num_faces(self) -> int:
        ...
    @property
    def num_vertices(self) -> int:
        ...
    @property
    def orientation_flipped(self) -> bool:
        ...
    @property
    def vertices(self) -> numpy.typing.NDArray[numpy.float64]:
        """
        (V, 3) m (a copy)
        """
    @property
    def volume(self) -> float:
        """
        enclosed lumen volume, m^3
        """
class VesselSdf:
    """
    Narrow-band signed distance field of a VesselMesh (SI metres, positive inside): O(1) trilinear value and gradient. Keeps its mesh alive.
    """
    FAR_VALUE: typing.ClassVar[float] = 1.0
    def __init__(self, mesh: VesselMesh, *, spacing: typing.SupportsFloat | typing.SupportsIndex = 0.00025, band: typing.SupportsFloat | typing.SupportsIndex = 0.002, band_outside: typing.SupportsFloat | typing.SupportsIndex = 0.001, threads: typing.SupportsInt | typing.SupportsIndex = 0, lazy: bool = False) -> None:
        """
        spacing: grid step, m; band: depth into the lumen covered by the field, m; band_outside: distance outside the wall covered, m; threads: build threads (0 = all cores; an eager build only); lazy: build each block's values (an eighth of a brick) on its first read (the eager build's values).
        """
    def __repr__(self) -> str:
        ...
    def sample(self, points: typing.Any) -> tuple:
        """
        Trilinear field: (values (N,), gradients (N, 3), in_band (N,) bool) for (N, 3) points, or (value, gradient (3,), in_band) for one point. Outside the band: value = +-FAR_VALUE, gradient 0.
        """
    def sample_exact(self, points: typing.Any) -> tuple:
        """
        The exact FCL path through the same interface as sample (in_band always True).
        """
    def sample_tree(self, points: typing.Any) -> tuple:
        """
        Exact as sample_exact, by the field's own triangle tree (the contact's query beyond the band; no FCL hierarchy is built for it).
        """
    @property
    def band(self) -> float:
        """
        inside band, m
        """
    @property
    def band_outside(self) -> float:
        """
        outside band, m
        """
    @property
    def lazy(self) -> bool:
        ...
    @property
    def mesh(self) -> VesselMesh:
        ...
    @property
    def node_counts(self) -> tuple[int, int, int]:
        ...
    @property
    def origin(self) -> numpy.typing.NDArray[numpy.float64]:
        """
        position of grid node (0, 0, 0), m
        """
    @property
    def spacing(self) -> float:
        """
        m
        """
    @property
    def stats(self) -> dict:
        """
        statistics (a lazy field's grow as it is read): lazy, bricks_allocated (holding values; lazy: read), blocks_built (lazy: eighths of bricks built), bricks_band (that may hold band points), bricks_total, nodes_exact, memory_bytes, build_seconds (construction), lazy_build_seconds (time building blocks on first read)
        """
class SimulationSnapshot:
    """
    The whole state of a Simulation (Simulation.snapshot / restore): the wire's poses and velocities, the contacts' multipliers, anchors and linearisations, the inserted length and rotation. Copies and pickles; a restored copy steps bit for bit as the original, in any Simulation built from the same wire, vessel and options.
    """
    @staticmethod
    def from_state(state: dict) -> SimulationSnapshot:
        """
        A snapshot from the dict that state() returns; ValueError naming the first bad entry.
        """
    def __copy__(self) -> SimulationSnapshot:
        ...
    def __deepcopy__(self, memo: dict) -> SimulationSnapshot:
        ...
    def __getstate__(self) -> dict:
        ...
    def __setstate__(self, arg0: dict) -> None:
        ...
    def state(self) -> dict:
        """
        The state as a dict of float64 arrays (the pickled form).
        """
    @property
    def inserted_length(self) -> float:
        """
        m
        """
    @property
    def num_nodes(self) -> int:
        ...
    @property
    def rotation(self) -> float:
        """
        rad
        """
class SimulationError(RuntimeError):
    pass
class ContactParams:
    """
    Wall contact parameters of SimulationOptions.contact (SI units).
    """
    def __init__(self) -> None:
        ...
    def validate(self) -> None:
        """
        ValueError naming the first bad field
        """
    @property
    def alarm_distance(self) -> float:
        """
        points farther from the wall than this (plus the motion bound) skip the potential, m
        """
    @alarm_distance.setter
    def alarm_distance(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def curvature_range(self) -> float:
        """
        second-order wall expansion for points whose gap is below this, m (0 = tangent planes only)
        """
    @curvature_range.setter
    def curvature_range(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def friction(self) -> float:
        """
        Coulomb coefficient
        """
    @friction.setter
    def friction(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def normal_stiffness(self) -> float:
        """
        penalty k_n, N/m
        """
    @normal_stiffness.setter
    def normal_stiffness(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def tangential_stiffness(self) -> float:
        """
        k_t, N/m (elastic slip in stick = f_t / k_t)
        """
    @tangential_stiffness.setter
    def tangential_stiffness(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
class NewtonOptions:
    """
    Newton solver settings of SimulationOptions.newton.
    """
    def __init__(self) -> None:
        ...
    @property
    def max_backtracks(self) -> int:
        """
        line search halvings per iteration
        """
    @max_backtracks.setter
    def max_backtracks(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def max_iterations(self) -> int:
        """
        Newton iterations per solve
        """
    @max_iterations.setter
    def max_iterations(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def step_tolerance(self) -> float:
        """
        converged when the Newton step is below this (positions relative to the wire length, rotations in rad)
        """
    @step_tolerance.setter
    def step_tolerance(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def update_followed_contacts(self) -> bool:
        """
        re-linearised contacts update their terms in place (False: a full re-assembly)
        """
    @update_followed_contacts.setter
    def update_followed_contacts(self, arg0: bool) -> None:
        ...
class SimulationOptions:
    """
    Options of a Simulation (SI units); the defaults are the core's.
    """
    contact: ContactParams
    newton: NewtonOptions
    def __init__(self) -> None:
        ...
    def validate(self) -> None:
        """
        ValueError naming the first bad field and its value
        """
    @property
    def damping_rate(self) -> float:
        """
        1/s, viscous drag
        """
    @damping_rate.setter
    def damping_rate(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def hold_when_stuck(self) -> bool:
        """
        a substep that still fails is redone holding the inserted length, then the rotation
        """
    @hold_when_stuck.setter
    def hold_when_stuck(self, arg0: bool) -> None:
        ...
    @property
    def kinematic_twist(self) -> bool:
        """
        the reference's rotation model: every rest frame turned at once
        """
    @kinematic_twist.setter
    def kinematic_twist(self, arg0: bool) -> None:
        ...
    @property
    def max_bisections(self) -> int:
        """
        a failed substep is retried as halves down to 2^-max_bisections of it
        """
    @max_bisections.setter
    def max_bisections(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def max_insertion_force(self) -> float:
        """
        N, the push at the insertion point beyond which the wire slips (0 = no limit)
        """
    @max_insertion_force.setter
    def max_insertion_force(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def max_rotation_speed(self) -> float:
        """
        rad/s (clipped to +-)
        """
    @max_rotation_speed.setter
    def max_rotation_speed(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def max_translation_speed(self) -> float:
        """
        m/s (clipped to +-)
        """
    @max_translation_speed.setter
    def max_translation_speed(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def patient_iterations(self) -> int:
        """
        Newton iterations per solve in the last try of a substep that failed everything else (0: off)
        """
    @patient_iterations.setter
    def patient_iterations(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def shaft_element_length(self) -> float:
        """
        m, elements on the shaft
        """
    @shaft_element_length.setter
    def shaft_element_length(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def shaft_point_spacing(self) -> float:
        """
        m, collision points elsewhere
        """
    @shaft_point_spacing.setter
    def shaft_point_spacing(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def snap_damping_rate(self) -> float:
        """
        1/s, drag of the retries of a substep that failed at the smallest bisection (0 = off)
        """
    @snap_damping_rate.setter
    def snap_damping_rate(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def substeps(self) -> int:
        """
        per control step
        """
    @substeps.setter
    def substeps(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def tip_element_length(self) -> float:
        """
        m, elements in the tip arc
        """
    @tip_element_length.setter
    def tip_element_length(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def tip_point_length(self) -> float:
        """
        m
        """
    @tip_point_length.setter
    def tip_point_length(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def tip_point_spacing(self) -> float:
        """
        m, collision points within tip_point_length of the tip
        """
    @tip_point_spacing.setter
    def tip_point_spacing(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
class StepStats:
    """
    Solver statistics of one control step (Simulation.step).
    """
    @property
    def backtracks(self) -> int:
        ...
    @property
    def bisections(self) -> int:
        """
        substeps retried shorter
        """
    @property
    def contact_follows(self) -> int:
        """
        Newton iterations after which points that slid far were re-linearised
        """
    @property
    def damped_substeps(self) -> int:
        """
        converged only with snap damping
        """
    @property
    def factorisations(self) -> int:
        """
        above the iterations: retries of Hessians shifted to be positive definite
        """
    @property
    def held_substeps(self) -> int:
        """
        redone holding the proximal end (hold_when_stuck)
        """
    @property
    def multiplier_updates(self) -> int:
        """
        re-solves after raising pressed-in contacts' multipliers
        """
    @property
    def newton_iterations(self) -> int:
        ...
    @property
    def patient_substeps(self) -> int:
        """
        converged only in the patient last try
        """
    @property
    def regularisations(self) -> int:
        ...
    @property
    def seconds_assembly(self) -> float:
        ...
    @property
    def seconds_contact_detection(self) -> float:
        """
        wall queries and expansions
        """
    @property
    def seconds_factor(self) -> float:
        ...
    @property
    def seconds_solve(self) -> float:
        ...
    @property
    def seconds_total(self) -> float:
        ...
    @property
    def stalled_substeps(self) -> int:
        """
        the insertion force limit stopped the advance
        """
class Simulation:
    """
    Guidewire inserted and rotated at its proximal end in a rigid vessel (SI units).
    """
    def __init__(self, wire: WireSpec, distance_field: VesselSdf | None, exact_contact: bool, insertion_point: collections.abc.Sequence[typing.SupportsFloat | typing.SupportsIndex], insertion_direction: collections.abc.Sequence[typing.SupportsFloat | typing.SupportsIndex], options: SimulationOptions = ...) -> None:
        ...
    def collision_positions(self) -> numpy.typing.NDArray[numpy.float64]:
        """
        collision points inside the body, tip first (M,3) m
        """
    def contacts(self) -> dict:
        """
        contacts of the last step (points within the alarm distance): position (m), normal, normal_force (N), tangential_force (N, on the wire), gap (m, negative = penetration)
        """
    def reset(self, inserted_length: typing.SupportsFloat | typing.SupportsIndex = 0.0, rotation: typing.SupportsFloat | typing.SupportsIndex = 0.0) -> None:
        ...
    def restore(self, snapshot: SimulationSnapshot) -> None:
        ...
    def snapshot(self) -> SimulationSnapshot:
        """
        The full state; restore() returns to it exactly.
        """
    def step(self, translation_speed: typing.SupportsFloat | typing.SupportsIndex, rotation_speed: typing.SupportsFloat | typing.SupportsIndex, duration: typing.SupportsFloat | typing.SupportsIndex) -> StepStats:
        """
        Advance by duration s (speeds in m/s and rad/s, clipped); raises SimulationError on failure.
        """
    def wire_positions(self) -> numpy.typing.NDArray[numpy.float64]:
        """
        deployed nodes, tip first, ending at the insertion point (N,3) m
        """
    @property
    def inserted_length(self) -> float:
        ...
    @property
    def insertion_force(self) -> float:
        """
        axial compression at the insertion point, N
        """
    @property
    def num_deployed_nodes(self) -> int:
        ...
    @property
    def options(self) -> SimulationOptions:
        """
        the validated options it was built with (a copy)
        """
    @property
    def rotation(self) -> float:
        ...
    @property
    def tip_position(self) -> typing.Any:
        ...
    @property
    def total_length(self) -> float:
        ...
def sphere_union_field(origin: collections.abc.Sequence[typing.SupportsFloat | typing.SupportsIndex], voxel: collections.abc.Sequence[typing.SupportsFloat | typing.SupportsIndex], shape: collections.abc.Sequence[typing.SupportsInt | typing.SupportsIndex], branches: list, blend: typing.SupportsFloat | typing.SupportsIndex, band: typing.SupportsFloat | typing.SupportsIndex) -> numpy.typing.NDArray[numpy.float32]:
    """
    The lumen voxel field (float32, `shape`, positive inside): per branch max_i (r_i - |x - c_i|) over the spheres' node boxes [box_lo, box_hi), smooth-maxed across branches (width `blend`), clipped to [-band, band]. branches: list of (centers (N, 3), radii (N,), box_lo (N, 3), box_hi (N, 3)).
    """
