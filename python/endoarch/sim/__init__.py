"""The Python face of the C++ physics core.

Units: SI throughout this module (m, kg, s, N, Pa, rad), exactly as in the core. Anatomy and
environments work in millimetres and convert where they call into this module.

- :class:`WireSpec` / :class:`Section`: a wire as sections (straight, arc) with their materials;
  ``WireSpec.jtip_paper()`` is the paper's 450 mm J-tip guidewire.
- :class:`Rod`: a discretised wire with clamps, loads, ``solve_static`` and ``step``;
  positions ``(N, 3)``, orientations ``(N, 4)`` as unit quaternions ``(w, x, y, z)``.
- :class:`SolverError`: raised when a Newton solve fails (the rod's state is restored).
"""

from endoarch._core import Rod, Section, SolveReport, SolverError, WireSpec

__all__ = ["Rod", "Section", "SolveReport", "SolverError", "WireSpec"]
