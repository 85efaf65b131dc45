// Bindings of the guidewire simulation (cpp/include/endoarch/simulation.hpp). SI units here; the
// millimetre-facing wrapper is python/endoarch/sim/simulation.py.
#include "endoarch/simulation.hpp"
#include "endoarch/vessel.hpp"

#include "arrays.hpp"

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <optional>

namespace py = pybind11;
using namespace endoarch;
using endoarch_bindings::vec3_rows;

namespace {

Vec3 vec3(const std::vector<double>& v, const char* name) {
  if (v.size() != 3) throw py::value_error(std::string(name) + " must have 3 components");
  return Vec3(v[0], v[1], v[2]);
}

}  // namespace

void bind_simulation(py::module_& m) {
  py::register_exception<SimulationError>(m, "SimulationError", PyExc_RuntimeError);

  // The option structs as classes: their defaults are the C++ initialisers; the millimetre face
  // (python/endoarch/sim/options.py) reads them from here and converts to these in one function.
  py::class_<ContactParams>(m, "ContactParams", "Wall contact parameters of SimulationOptions.contact (SI units).")
      .def(py::init<>())
      .def_readwrite("friction", &ContactParams::friction, "Coulomb coefficient")
      .def_readwrite("normal_stiffness", &ContactParams::normal_stiffness, "penalty k_n, N/m")
      .def_readwrite("tangential_stiffness", &ContactParams::tangential_stiffness,
                     "k_t, N/m (elastic slip in stick = f_t / k_t)")
      .def_readwrite("alarm_distance", &ContactParams::alarm_distance,
                     "points farther from the wall than this (plus the motion bound) skip the potential, m")
      .def_readwrite("curvature_range", &ContactParams::curvature_range,
                     "second-order wall expansion for points whose gap is below this, m (0 = tangent planes only)")
      .def("validate", &ContactParams::validate, "ValueError naming the first bad field");

  py::class_<NewtonOptions>(m, "NewtonOptions", "Newton solver settings of SimulationOptions.newton.")
      .def(py::init<>())
      .def_readwrite("max_iterations", &NewtonOptions::max_iterations, "Newton iterations per solve")
      .def_readwrite("step_tolerance", &NewtonOptions::step_tolerance,
                     "converged when the Newton step is below this (positions relative to the wire length, "
                     "rotations in rad)")
      .def_readwrite("max_backtracks", &NewtonOptions::max_backtracks, "line search halvings per iteration")
      .def_readwrite("update_followed_contacts", &NewtonOptions::update_followed_contacts,
                     "re-linearised contacts update their terms in place (False: a full re-assembly)");

  py::class_<SimulationOptions>(m, "SimulationOptions",
                                "Options of a Simulation (SI units); the defaults are the core's.")
      .def(py::init<>())
      .def_readwrite("substeps", &SimulationOptions::substeps, "per control step")
      .def_readwrite("max_translation_speed", &SimulationOptions::max_translation_speed, "m/s (clipped to +-)")
      .def_readwrite("max_rotation_speed", &SimulationOptions::max_rotation_speed, "rad/s (clipped to +-)")
      .def_readwrite("tip_element_length", &SimulationOptions::tip_element_length, "m, elements in the tip arc")
      .def_readwrite("shaft_element_length", &SimulationOptions::shaft_element_length, "m, elements on the shaft")
      .def_readwrite("tip_point_spacing", &SimulationOptions::tip_point_spacing,
                     "m, collision points within tip_point_length of the tip")
      .def_readwrite("tip_point_length", &SimulationOptions::tip_point_length, "m")
      .def_readwrite("shaft_point_spacing", &SimulationOptions::shaft_point_spacing, "m, collision points elsewhere")
      .def_readwrite("damping_rate", &SimulationOptions::damping_rate, "1/s, viscous drag")
      .def_readwrite("contact", &SimulationOptions::contact)
      .def_readwrite("newton", &SimulationOptions::newton)
      .def_readwrite("max_bisections", &SimulationOptions::max_bisections,
                     "a failed substep is retried as halves down to 2^-max_bisections of it")
      .def_readwrite("snap_damping_rate", &SimulationOptions::snap_damping_rate,
                     "1/s, drag of the retries of a substep that failed at the smallest bisection (0 = off)")
      .def_readwrite("hold_when_stuck", &SimulationOptions::hold_when_stuck,
                     "a substep that still fails is redone holding the inserted length, then the rotation")
      .def_readwrite("patient_iterations", &SimulationOptions::patient_iterations,
                     "Newton iterations per solve in the last try of a substep that failed everything else (0: off)")
      .def_readwrite("kinematic_twist", &SimulationOptions::kinematic_twist,
                     "the reference's rotation model: every rest frame turned at once")
      .def_readwrite("max_insertion_force", &SimulationOptions::max_insertion_force,
                     "N, the push at the insertion point beyond which the wire slips (0 = no limit)")
      .def("validate", &SimulationOptions::validate, "ValueError naming the first bad field and its value");

  py::class_<StepStats>(m, "StepStats", "Solver statistics of one control step (Simulation.step).")
      .def_readonly("newton_iterations", &StepStats::newton_iterations)
      .def_readonly("bisections", &StepStats::bisections, "substeps retried shorter")
      .def_readonly("backtracks", &StepStats::backtracks)
      .def_readonly("regularisations", &StepStats::regularisations)
      .def_readonly("factorisations", &StepStats::factorisations,
                    "above the iterations: retries of Hessians shifted to be positive definite")
      .def_readonly("stalled_substeps", &StepStats::stalled_substeps, "the insertion force limit stopped the advance")
      .def_readonly("held_substeps", &StepStats::held_substeps, "redone holding the proximal end (hold_when_stuck)")
      .def_readonly("damped_substeps", &StepStats::damped_substeps, "converged only with snap damping")
      .def_readonly("patient_substeps", &StepStats::patient_substeps, "converged only in the patient last try")
      .def_readonly("multiplier_updates", &StepStats::multiplier_updates,
                    "re-solves after raising pressed-in contacts' multipliers")
      .def_readonly("contact_follows", &StepStats::contact_follows,
                    "Newton iterations after which points that slid far were re-linearised")
      .def_readonly("seconds_assembly", &StepStats::seconds_assembly)
      .def_readonly("seconds_factor", &StepStats::seconds_factor)
      .def_readonly("seconds_solve", &StepStats::seconds_solve)
      .def_readonly("seconds_contact_detection", &StepStats::seconds_contact_detection,
                    "wall queries and expansions")
      .def_readonly("seconds_total", &StepStats::seconds_total);

  py::class_<Simulation>(m, "Simulation",
                         "Guidewire inserted and rotated at its proximal end in a rigid vessel (SI units).")
      .def(py::init([](const WireSpec& wire, std::optional<std::shared_ptr<VesselSdf>> sdf, bool exact_contact,
                       const std::vector<double>& insertion_point, const std::vector<double>& insertion_direction,
                       const SimulationOptions& options) {
             std::shared_ptr<const Wall> wall;
             if (sdf && *sdf)  // None: free space
               wall = std::make_shared<VesselWall>(std::const_pointer_cast<const VesselSdf>(*sdf), exact_contact);
             return std::make_unique<Simulation>(wire, wall, vec3(insertion_point, "insertion_point"),
                                                 vec3(insertion_direction, "insertion_direction"), options);
           }),
           py::arg("wire"), py::arg("distance_field"), py::arg("exact_contact"), py::arg("insertion_point"),
           py::arg("insertion_direction"), py::arg_v("options", SimulationOptions(), "SimulationOptions()"),
           py::keep_alive<1, 3>())
      .def("snapshot", &Simulation::snapshot, "The full state; restore() returns to it exactly.")
      .def("restore", &Simulation::restore, py::arg("snapshot"))
      .def("reset", &Simulation::reset, py::arg("inserted_length") = 0.0, py::arg("rotation") = 0.0)
      .def("step",
           [](Simulation& s, double v, double w, double duration) {
             py::gil_scoped_release release;
             return s.step(v, w, duration);
           },
           py::arg("translation_speed"), py::arg("rotation_speed"), py::arg("duration"),
           "Advance by duration s (speeds in m/s and rad/s, clipped); raises SimulationError on failure.")
      .def_property_readonly("options", &Simulation::options, py::return_value_policy::copy,
                             "the validated options it was built with (a copy)")
      .def_property_readonly("inserted_length", &Simulation::inserted_length)
      .def_property_readonly("rotation", &Simulation::rotation)
      .def_property_readonly("total_length", &Simulation::total_length)
      .def_property_readonly("tip_position", [](const Simulation& s) { return vec3_rows({s.tip_position()}).attr("reshape")(3); })
      .def_property_readonly("num_deployed_nodes", &Simulation::num_deployed_nodes)
      .def_property_readonly("insertion_force", &Simulation::insertion_force, "axial compression at the insertion point, N")
      .def("wire_positions", [](const Simulation& s) {
        std::vector<Vec3> x;
        s.wire_positions(x);
        return vec3_rows(x);
      }, "deployed nodes, tip first, ending at the insertion point (N,3) m")
      .def("collision_positions", [](const Simulation& s) {
        std::vector<Vec3> x;
        s.collision_positions(x);
        return vec3_rows(x);
      }, "collision points inside the body, tip first (M,3) m")
      .def("contacts", [](const Simulation& s) {
        std::vector<ContactRecord> c;
        s.contacts(c);
        std::vector<Vec3> p, n, ft;
        std::vector<double> fn, gap;
        for (const auto& r : c) {
          p.push_back(r.position);
          n.push_back(r.normal);
          ft.push_back(r.tangential_force);
          fn.push_back(r.normal_force);
          gap.push_back(r.gap);
        }
        py::dict d;
        d["position"] = vec3_rows(p);
        d["normal"] = vec3_rows(n);
        d["normal_force"] = py::array_t<double>(fn.size(), fn.data());
        d["tangential_force"] = vec3_rows(ft);
        d["gap"] = py::array_t<double>(gap.size(), gap.data());
        return d;
      }, "contacts of the last step (points within the alarm distance): position (m), normal, normal_force (N), "
         "tangential_force (N, on the wire), gap (m, negative = penetration)");
}
