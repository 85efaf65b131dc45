// endoarch._core: the pybind11 module. One binding file per core topic; this file only
// assembles them. numpy arrays in and out, float64, SI units.
#include <pybind11/pybind11.h>

namespace py = pybind11;

void bind_rod(py::module_& m);
void bind_vessel(py::module_& m);
void bind_snapshot(py::module_& m);
void bind_simulation(py::module_& m);
void bind_lumen_field(py::module_& m);

PYBIND11_MODULE(_core, m) {
  m.doc() = "endoarch C++ core (SI units: m, kg, s, N, Pa, rad)";
  bind_rod(m);
  bind_vessel(m);
  bind_snapshot(m);  // before Simulation, whose snapshot() returns one
  bind_simulation(m);
  bind_lumen_field(m);
}
