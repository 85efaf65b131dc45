"""The Python face of the C++ physics core.

Units: the rod classes are SI (m, kg, s, N, Pa, rad), exactly as in the core. The vessel and the
guidewire simulation take millimetres like the anatomy and the environments, and convert in
:mod:`endoarch.sim.vessel` / :mod:`endoarch.sim.simulation` (one constant, ``MM``).

- :class:`WireSpec` / :class:`Section`: a wire as sections (straight, arc) with their materials;
  ``WireSpec.jtip_paper()`` is the paper's 450 mm J-tip guidewire.
- :class:`Rod`: a discretised wire with clamps, loads, ``solve_static`` and ``step``;
  positions ``(N, 3)``, orientations ``(N, 4)`` as unit quaternions ``(w, x, y, z)``.
- :class:`VesselMesh`: a validated watertight lumen mesh and its distance field.
- :class:`Simulation`: the wire inserted and rotated in a vessel, with wall contact and friction.
- :class:`SimulationOptions` (with :class:`ContactParams`, :class:`NewtonOptions`): its options in
  mm, the core's names and defaults.
- :class:`SolverError`, :class:`SimulationError`: raised when a solve/step fails (state restored).
"""

from endoarch._core import Rod, Section, SimulationError, SolveReport, SolverError, WireSpec
from endoarch.sim.options import ContactParams, NewtonOptions, SimulationOptions
from endoarch.sim.simulation import CONTROL_PERIOD, Simulation
from endoarch.sim.vessel import MM, VesselMesh

__all__ = ["CONTROL_PERIOD", "MM", "ContactParams", "NewtonOptions", "Rod", "Section", "Simulation",
           "SimulationError", "SimulationOptions", "SolveReport", "SolverError", "VesselMesh", "WireSpec"]
