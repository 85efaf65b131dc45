// Bindings of the rod model and its solver (cpp/include/endoarch/{rod,rod_system}.hpp).
#include "endoarch/rod_system.hpp"

#include "arrays.hpp"

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <cmath>
#include <sstream>
#include <stdexcept>

namespace py = pybind11;
using namespace endoarch;
using endoarch_bindings::vec3_rows;

namespace {

// A failed Newton solve, raised by Rod.solve_static / Rod.step unless check=False.
struct SolverError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

using Array = endoarch_bindings::DoubleArray;

// Static solves split the load into at most this many equal increments: each is a full Newton
// solve, and large deflections need tens of them, not thousands.
constexpr int kMaxLoadSteps = 1000;

// Rows of a matrix argument: any number of them, or (kVector) a 1-d array of `cols` numbers.
constexpr py::ssize_t kAnyRows = -1;
constexpr py::ssize_t kVector = -2;

// (rows, cols) float64 array from an array-like of real numbers (rows == kVector: shape (cols,));
// raises ValueError (TypeError for a non-real dtype) naming the argument.
Array as_matrix(const py::handle& obj, py::ssize_t rows, py::ssize_t cols, const char* name) {
  Array a = endoarch_bindings::as_real_array(obj, name);
  const bool vector = rows == kVector;
  const bool ok = vector ? (a.ndim() == 1 && a.shape(0) == cols)
                         : (a.ndim() == 2 && (rows == kAnyRows || a.shape(0) == rows) && a.shape(1) == cols);
  if (!ok) {
    std::ostringstream os;
    os << name << " must have shape ";
    if (vector) os << "(" << cols << ",)";
    else os << "(" << (rows == kAnyRows ? std::string("N") : std::to_string(rows)) << ", " << cols << ")";
    os << ", got (";
    for (py::ssize_t i = 0; i < a.ndim(); ++i) os << (i ? ", " : "") << a.shape(i);
    os << (a.ndim() == 1 ? ",)" : ")");
    throw py::value_error(os.str());
  }
  const double* d = a.data();
  for (py::ssize_t i = 0; i < a.size(); ++i)
    if (!std::isfinite(d[i])) throw py::value_error(std::string(name) + " must be finite (got NaN or Inf)");
  return a;
}

Vec3 as_vec3(const py::handle& obj, const char* name) {
  const Array a = as_matrix(obj, kVector, 3, name);
  return Vec3(a.data()[0], a.data()[1], a.data()[2]);
}

Quat as_quat(const py::handle& obj, const char* name) {
  const Array a = as_matrix(obj, kVector, 4, name);
  const Quat q(a.data()[0], a.data()[1], a.data()[2], a.data()[3]);
  if (std::abs(q.norm() - 1.0) > 1e-6)
    throw py::value_error(std::string(name) + " must be a unit quaternion (w, x, y, z)");
  return q.normalized();
}

py::array_t<double> quat_rows(const std::vector<Quat>& v) {
  py::array_t<double> out({static_cast<py::ssize_t>(v.size()), py::ssize_t(4)});
  auto m = out.mutable_unchecked<2>();
  for (size_t i = 0; i < v.size(); ++i) {
    m(i, 0) = v[i].w();
    m(i, 1) = v[i].x();
    m(i, 2) = v[i].y();
    m(i, 3) = v[i].z();
  }
  return out;
}

std::vector<Vec3> rows_vec3(const py::handle& obj, py::ssize_t n, const char* name) {
  const Array a = as_matrix(obj, n, 3, name);
  std::vector<Vec3> v(a.shape(0));
  for (py::ssize_t i = 0; i < a.shape(0); ++i) v[i] = Vec3(a.at(i, 0), a.at(i, 1), a.at(i, 2));
  return v;
}

std::vector<Quat> rows_quat(const py::handle& obj, py::ssize_t n, const char* name) {
  const Array a = as_matrix(obj, n, 4, name);
  std::vector<Quat> v(a.shape(0));
  for (py::ssize_t i = 0; i < a.shape(0); ++i) {
    v[i] = Quat(a.at(i, 0), a.at(i, 1), a.at(i, 2), a.at(i, 3));
    if (std::abs(v[i].norm() - 1.0) > 1e-6)
      throw py::value_error(std::string(name) + ": row " + std::to_string(i) + " is not a unit quaternion (w, x, y, z)");
  }
  return v;
}

Section::Kind parse_kind(const std::string& kind) {
  if (kind == "straight") return Section::Kind::Straight;
  if (kind == "arc") return Section::Kind::Arc;
  throw py::value_error("kind must be 'straight' or 'arc', got '" + kind + "'");
}

NewtonOptions newton_options(int max_iterations, double tolerance) {
  if (max_iterations < 1) throw py::value_error("max_iterations must be >= 1");
  if (!(tolerance > 0.0)) throw py::value_error("tolerance must be > 0");
  NewtonOptions o;
  o.max_iterations = max_iterations;
  o.step_tolerance = tolerance;
  return o;
}

SolveReport checked(const SolveReport& r, bool check, const char* what) {
  if (check && !r.ok()) throw SolverError(std::string(what) + " failed: " + r.message() + "; the state was restored");
  return r;
}

}  // namespace

void bind_rod(py::module_& m) {
  py::register_exception<SolverError>(m, "SolverError", PyExc_RuntimeError);

  py::class_<Section>(m, "Section", "One wire section, proximal to distal (SI units).")
      .def(py::init([](const std::string& kind, double length, double radius, double youngs_modulus,
                       double poisson_ratio, double density, double arc_radius, double plane_angle,
                       int num_elements) {
             Section s;
             s.kind = parse_kind(kind);
             s.length = length;
             s.radius = radius;
             s.youngs_modulus = youngs_modulus;
             s.poisson_ratio = poisson_ratio;
             s.density = density;
             s.arc_radius = arc_radius;
             s.plane_angle = plane_angle;
             s.num_elements = num_elements;
             WireSpec probe;
             probe.sections = {s};
             probe.validate();
             return s;
           }),
           py::kw_only(), py::arg("kind") = "straight", py::arg("length"), py::arg("radius"),
           py::arg("youngs_modulus"), py::arg("poisson_ratio") = 0.33, py::arg("density") = 6450.0,
           py::arg("arc_radius") = 0.0, py::arg("plane_angle") = 0.0, py::arg("num_elements") = 0,
           "kind: 'straight' or 'arc'; length, radius, arc_radius in m; youngs_modulus in Pa; "
           "density in kg/m^3; plane_angle (rad) turns the arc's bending plane about the tangent; "
           "num_elements: elements in this section (0 = decided by the rod).")
      .def_property_readonly("kind", [](const Section& s) { return s.kind == Section::Kind::Arc ? "arc" : "straight"; })
      .def_readonly("length", &Section::length)
      .def_readonly("radius", &Section::radius)
      .def_readonly("youngs_modulus", &Section::youngs_modulus)
      .def_readonly("poisson_ratio", &Section::poisson_ratio)
      .def_readonly("density", &Section::density)
      .def_readonly("arc_radius", &Section::arc_radius)
      .def_readonly("plane_angle", &Section::plane_angle)
      .def_readonly("num_elements", &Section::num_elements)
      .def_property_readonly("bending_stiffness", [](const Section& s) { return section_stiffness(s).c_kappa(1); }, "EI, N m^2")
      .def_property_readonly("torsional_stiffness", [](const Section& s) { return section_stiffness(s).c_kappa(0); }, "GJ, N m^2")
      .def_property_readonly("axial_stiffness", [](const Section& s) { return section_stiffness(s).c_gamma(0); }, "EA, N")
      .def("__repr__", [](const Section& s) {
        std::ostringstream os;
        os << "Section(kind='" << (s.kind == Section::Kind::Arc ? "arc" : "straight") << "', length=" << s.length
           << ", radius=" << s.radius << ", youngs_modulus=" << s.youngs_modulus << ")";
        return os.str();
      });

  py::class_<WireSpec>(m, "WireSpec", "A wire as sections from the proximal end to the tip (SI units).")
      .def(py::init([](std::vector<Section> sections, std::string name) {
             WireSpec w;
             w.sections = std::move(sections);
             w.name = std::move(name);
             w.validate();
             return w;
           }),
           py::arg("sections"), py::arg("name") = "custom")
      .def_readonly("name", &WireSpec::name)
      .def_readonly("sections", &WireSpec::sections)
      .def_property_readonly("total_length", &WireSpec::total_length, "m")
      .def("rest_pose", [](const WireSpec& w, double s) {
             const Pose p = rest_pose(w, s);
             return py::make_tuple(vec3_rows({p.position}).attr("reshape")(3), quat_rows({p.orientation}).attr("reshape")(4));
           }, py::arg("s"), "(position (3,), quaternion (4,) w,x,y,z) of the rest shape at abscissa s (m) from the proximal end")
      .def_static("jtip_paper", &WireSpec::jtip_paper,
                  "The paper's 450 mm 0.035\" J-tip guidewire: 434.8 mm shaft (0.89 mm, 80 GPa) and a "
                  "72-degree, 12.1 mm-radius tip arc (0.70 mm, 17 GPa); nitinol density and Poisson ratio.")
      .def_static("straight_sample", &WireSpec::straight_sample, py::arg("length"),
                  "The validation cases' sample wire: r = 0.445 mm, E = 60 GPa, nu = 0.33, 6450 kg/m^3.");

  py::class_<SolveReport>(m, "SolveReport", "Outcome of a static solve or a dynamic step.")
      .def_property_readonly("converged", &SolveReport::ok)
      .def_property_readonly("status", [](const SolveReport& r) { return std::string(to_string(r.status)); })
      .def_readonly("iterations", &SolveReport::iterations)
      .def_readonly("load_steps", &SolveReport::load_steps)
      .def_readonly("regularisations", &SolveReport::regularisations)
      .def_readonly("last_step_norm", &SolveReport::last_step_norm)
      .def_readonly("seconds_assembly", &SolveReport::seconds_assembly)
      .def_readonly("seconds_factor", &SolveReport::seconds_factor)
      .def_readonly("seconds_solve", &SolveReport::seconds_solve)
      .def_readonly("seconds_wall", &SolveReport::seconds_wall)
      .def("__repr__", [](const SolveReport& r) { return "SolveReport(" + r.message() + ")"; });

  py::class_<RodSystem>(m, "Rod",
                        "A discretised rod and its Newton solver. SI units; node 0 is the proximal end; "
                        "orientations are unit quaternions (w, x, y, z) whose local x axis is the tangent.")
      .def(py::init([](const WireSpec& spec, int num_elements) { return RodSystem(build_rod_model(spec, num_elements)); }),
           py::arg("spec"), py::arg("num_elements") = 0,
           "Discretise spec; num_elements is distributed over the sections by length unless every "
           "section gives its own num_elements.")
      .def_static("from_rest_shape",
                  [](const py::handle& positions, const py::handle& orientations, const Section& material) {
                    const std::vector<Vec3> x = rows_vec3(positions, kAnyRows, "positions");
                    const std::vector<Quat> q = rows_quat(orientations, static_cast<py::ssize_t>(x.size()), "orientations");
                    return RodSystem(build_rod_model_from_rest_shape(x, q, material));
                  },
                  py::arg("positions"), py::arg("orientations"), py::arg("material"),
                  "A rod whose rest shape is given node by node: positions (N,3) m, orientations (N,4).")
      .def_property_readonly("num_nodes", [](const RodSystem& r) { return r.model().num_nodes; })
      .def_property_readonly("abscissae", [](const RodSystem& r) {
        return py::array_t<double>(r.model().abscissa.size(), r.model().abscissa.data());
      }, "material abscissa of each node from the proximal end, m")
      .def_property_readonly("total_length", [](const RodSystem& r) { return r.model().total_length; })
      .def_property_readonly("node_masses", [](const RodSystem& r) {
        return py::array_t<double>(r.model().node_mass.size(), r.model().node_mass.data());
      }, "lumped node masses, kg")
      .def_property_readonly("rest_positions", [](const RodSystem& r) { return vec3_rows(r.model().rest_position); })
      .def_property_readonly("positions", [](const RodSystem& r) { return vec3_rows(r.state().position); }, "(N,3) m")
      .def_property_readonly("orientations", [](const RodSystem& r) { return quat_rows(r.state().orientation); }, "(N,4) w,x,y,z")
      .def_property_readonly("velocities", [](const RodSystem& r) { return vec3_rows(r.state().velocity); }, "(N,3) m/s")
      .def_property_readonly("angular_velocities", [](const RodSystem& r) { return vec3_rows(r.state().angular_velocity); }, "(N,3) rad/s, body frame")
      .def_property_readonly("time", [](const RodSystem& r) { return r.state().time; })
      .def("set_state",
           [](RodSystem& r, const py::handle& positions, const py::handle& orientations, const py::object& velocities,
              const py::object& angular_velocities) {
             const py::ssize_t n = r.model().num_nodes;
             RodState s = r.state();
             s.position = rows_vec3(positions, n, "positions");
             s.orientation = rows_quat(orientations, n, "orientations");
             s.velocity = velocities.is_none() ? std::vector<Vec3>(n, Vec3::Zero()) : rows_vec3(velocities, n, "velocities");
             s.angular_velocity = angular_velocities.is_none() ? std::vector<Vec3>(n, Vec3::Zero())
                                                               : rows_vec3(angular_velocities, n, "angular_velocities");
             r.set_state(s);
           },
           py::arg("positions"), py::arg("orientations"), py::arg("velocities") = py::none(),
           py::arg("angular_velocities") = py::none())
      .def("reset", &RodSystem::reset_to_rest, "back to the rest shape at rest (loads and clamps are kept)")
      .def("clamp",
           [](RodSystem& r, int node, const py::object& position, const py::object& orientation) {
             const int n = r.model().num_nodes;
             if (node < 0 || node >= n) throw py::index_error("node index " + std::to_string(node) + " out of range [0, " + std::to_string(n) + ")");
             Pose p{r.state().position[node], r.state().orientation[node]};
             if (!position.is_none()) p.position = as_vec3(position, "position");
             if (!orientation.is_none()) p.orientation = as_quat(orientation, "orientation");
             r.clamp(node, p);
           },
           py::arg("node"), py::arg("position") = py::none(), py::arg("orientation") = py::none(),
           "Prescribe the node's pose (default: its current pose); its DOFs are eliminated exactly.")
      .def("unclamp", &RodSystem::unclamp, py::arg("node"))
      .def("fix_dofs", &RodSystem::fix_dofs, py::arg("node"), py::arg("mask"),
           "Fix DOFs of a node at their current values: bits 0-2 world translation x,y,z, bits 3-5 body rotation x,y,z.")
      .def("set_force", [](RodSystem& r, int node, const py::handle& f) { r.set_node_force(node, as_vec3(f, "force")); },
           py::arg("node"), py::arg("force"), "dead nodal force, world frame, N")
      .def("set_moment", [](RodSystem& r, int node, const py::handle& mo) { r.set_node_moment(node, as_vec3(mo, "moment")); },
           py::arg("node"), py::arg("moment"), "conservative nodal moment, world frame, N m (see rod_system.hpp)")
      .def("set_gravity", [](RodSystem& r, const py::handle& g) { r.set_gravity(as_vec3(g, "gravity")); }, py::arg("gravity"), "m/s^2")
      .def("clear_loads", &RodSystem::clear_loads)
      .def_property("damping_rate", [](const RodSystem& r) { return r.damping_rate; },
                    [](RodSystem& r, const py::handle& value) {
                      double alpha = 0.0;
                      try {
                        alpha = value.cast<double>();
                      } catch (const py::cast_error&) {
                        throw py::type_error("damping_rate must be a number, got " + std::string(py::repr(value)));
                      }
                      // A negative drag feeds energy in; NaN would fail every later step.
                      if (!(std::isfinite(alpha) && alpha >= 0.0)) {
                        std::ostringstream os;
                        os << "damping_rate must be a finite number >= 0 (1/s), got " << alpha;
                        throw py::value_error(os.str());
                      }
                      r.damping_rate = alpha;
                    },
                    "mass-proportional viscous drag alpha, 1/s (finite, >= 0)")
      .def_property("linear_solver",
                    [](const RodSystem& r) { return r.linear_solver == LinearSolverKind::Cholmod ? "cholmod" : "block_tridiagonal"; },
                    [](RodSystem& r, const std::string& k) {
                      if (k == "cholmod") r.linear_solver = LinearSolverKind::Cholmod;
                      else if (k == "block_tridiagonal") r.linear_solver = LinearSolverKind::BlockTridiagonal;
                      else throw py::value_error("linear_solver must be 'block_tridiagonal' or 'cholmod', got '" + k + "'");
                    })
      .def("solve_static",
           [](RodSystem& r, int load_steps, int max_iterations, double tolerance, bool check) {
             if (load_steps > kMaxLoadSteps)
               throw py::value_error("load_steps must be <= " + std::to_string(kMaxLoadSteps) + ", got " +
                                     std::to_string(load_steps));
             const NewtonOptions o = newton_options(max_iterations, tolerance);
             SolveReport rep;
             {
               py::gil_scoped_release release;
               rep = r.solve_static(load_steps, o);
             }
             return checked(rep, check, "static solve");
           },
           py::arg("load_steps") = 1, py::arg("max_iterations") = 60, py::arg("tolerance") = 1e-10, py::arg("check") = true,
           "Static equilibrium by Newton with load stepping (1 to 1000 equal load increments). Raises SolverError "
           "on failure unless check=False.")
      .def("step",
           [](RodSystem& r, double dt, int max_iterations, double tolerance, bool check) {
             const NewtonOptions o = newton_options(max_iterations, tolerance);
             SolveReport rep;
             {
               py::gil_scoped_release release;
               rep = r.step(dt, o);
             }
             return checked(rep, check, "dynamic step");
           },
           py::arg("dt"), py::arg("max_iterations") = 60, py::arg("tolerance") = 1e-10, py::arg("check") = true,
           "One backward-Euler step of dt seconds. Raises SolverError on failure unless check=False.")
      .def_property_readonly("elastic_energy", &RodSystem::elastic_energy, "J")
      .def_property_readonly("kinetic_energy", &RodSystem::kinetic_energy, "J")
      .def("internal_forces",
           [](const RodSystem& r) {
             std::vector<ElementStrain> st;
             r.element_strains(st);
             std::vector<Vec3> f(st.size()), mo(st.size()), fl(st.size()), ml(st.size());
             for (size_t e = 0; e < st.size(); ++e) {
               fl[e] = st[e].force;
               ml[e] = st[e].moment;
               f[e] = st[e].mid_frame * st[e].force;
               mo[e] = st[e].mid_frame * st[e].moment;
             }
             py::dict d;
             d["force"] = vec3_rows(f);
             d["moment"] = vec3_rows(mo);
             d["force_local"] = vec3_rows(fl);
             d["moment_local"] = vec3_rows(ml);
             return d;
           },
           "Element stress resultants at the element midpoints, (E,3) each: 'force' and 'moment' in the world "
           "frame (N, N m); 'force_local' (axial, shear, shear) and 'moment_local' (twist, bending, bending).")
      .def("time_newton_iteration",
           [](RodSystem& r, int repeats) {
             IterationTiming t;
             {
               py::gil_scoped_release release;
               t = r.time_newton_iteration(repeats);
             }
             py::dict d;
             d["assembly"] = t.assembly;
             d["factor"] = t.factor;
             d["solve"] = t.solve;
             d["total"] = t.assembly + t.factor + t.solve;
             return d;
           },
           py::arg("repeats") = 100, "Seconds per Newton iteration (assembly, factorisation, solve) at the current state.");
}
