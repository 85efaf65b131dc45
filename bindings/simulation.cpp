// Bindings of the guidewire simulation (cpp/include/endoarch/simulation.hpp). SI units here; the
// millimetre-facing wrapper is python/endoarch/sim/simulation.py.
#include "endoarch/simulation.hpp"
#include "endoarch/vessel.hpp"

#include "arrays.hpp"

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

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

  py::class_<SimulationSnapshot>(m, "SimulationSnapshot",
                                 "Opaque full state of a Simulation (Simulation.snapshot / restore).");

  py::class_<Simulation>(m, "Simulation",
                         "Guidewire inserted and rotated at its proximal end in a rigid vessel (SI units).")
      .def(py::init([](const WireSpec& wire, std::shared_ptr<VesselSdf> sdf, bool exact_contact,
                       const std::vector<double>& insertion_point, const std::vector<double>& insertion_direction,
                       double friction, int substeps, double max_translation_speed, double max_rotation_speed,
                       double tip_element_length, double shaft_element_length, double damping_rate,
                       double normal_stiffness, int max_newton_iterations, double newton_tolerance, bool kinematic_twist,
                       double max_insertion_force, bool hold_when_stuck, double snap_damping_rate,
                       double wall_curvature_range) {
             SimulationOptions o;
             o.contact.curvature_range = wall_curvature_range;
             o.hold_when_stuck = hold_when_stuck;
             o.snap_damping_rate = snap_damping_rate;
             o.substeps = substeps;
             o.kinematic_twist = kinematic_twist;
             o.max_insertion_force = max_insertion_force;
             o.max_translation_speed = max_translation_speed;
             o.max_rotation_speed = max_rotation_speed;
             o.tip_element_length = tip_element_length;
             o.shaft_element_length = shaft_element_length;
             o.damping_rate = damping_rate;
             o.contact.friction = friction;
             o.contact.normal_stiffness = normal_stiffness;
             o.contact.tangential_stiffness = normal_stiffness;
             if (max_newton_iterations < 1) throw py::value_error("max_newton_iterations must be >= 1");
             if (!(newton_tolerance > 0.0)) throw py::value_error("newton_tolerance must be > 0");
             o.newton.max_iterations = max_newton_iterations;
             o.newton.step_tolerance = newton_tolerance;
             std::shared_ptr<const Wall> wall;
             if (sdf) wall = std::make_shared<VesselWall>(std::const_pointer_cast<const VesselSdf>(sdf), exact_contact);
             return std::make_unique<Simulation>(wire, wall, vec3(insertion_point, "insertion_point"),
                                                 vec3(insertion_direction, "insertion_direction"), o);
           }),
           py::arg("wire"), py::arg("distance_field"), py::arg("exact_contact") = false, py::arg("insertion_point"),
           py::arg("insertion_direction"), py::kw_only(), py::arg("friction") = 0.1, py::arg("substeps") = 2,
           py::arg("max_translation_speed") = 0.040, py::arg("max_rotation_speed") = 3.14,
           py::arg("tip_element_length") = 1.5e-3, py::arg("shaft_element_length") = 4e-3,
           py::arg("damping_rate") = 5.0, py::arg("normal_stiffness") = 1e4, py::arg("max_newton_iterations") = 40,
           py::arg("newton_tolerance") = 1e-5, py::arg("kinematic_twist") = false,
           py::arg("max_insertion_force") = 2.0, py::arg("hold_when_stuck") = true, py::arg("snap_damping_rate") = 1e4,
           py::arg("wall_curvature_range") = 1e-3, py::keep_alive<1, 3>())
      .def("snapshot", &Simulation::snapshot, "The full state; restore() returns to it exactly.")
      .def("restore", &Simulation::restore, py::arg("snapshot"))
      .def("reset", &Simulation::reset, py::arg("inserted_length") = 0.0, py::arg("rotation") = 0.0)
      .def("step",
           [](Simulation& s, double v, double w, double duration) {
             StepStats st;
             {
               py::gil_scoped_release release;
               st = s.step(v, w, duration);
             }
             py::dict d;
             d["newton_iterations"] = st.newton_iterations;
             d["bisections"] = st.bisections;
             d["backtracks"] = st.backtracks;
             d["regularisations"] = st.regularisations;
             d["factorisations"] = st.factorisations;
             d["stalled_substeps"] = st.stalled_substeps;
             d["held_substeps"] = st.held_substeps;
             d["damped_substeps"] = st.damped_substeps;
             d["multiplier_updates"] = st.multiplier_updates;
             d["contact_follows"] = st.contact_follows;
             d["seconds_assembly"] = st.seconds_assembly;
             d["seconds_factor"] = st.seconds_factor;
             d["seconds_solve"] = st.seconds_solve;
             d["seconds_contact_detection"] = st.seconds_contact_detection;
             d["seconds_total"] = st.seconds_total;
             return d;
           },
           py::arg("translation_speed"), py::arg("rotation_speed"), py::arg("duration"),
           "Advance by duration s (speeds in m/s and rad/s, clipped); raises SimulationError on failure.")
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
