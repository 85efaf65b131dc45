// Bindings of SimulationSnapshot (cpp/include/endoarch/simulation.hpp): the whole state of a
// Simulation as a value that copies and pickles. Its pickled form is a dict of float64 arrays (and
// a format number), so that a state restores exactly in another process: the doubles travel as
// they are, nothing is rounded through text.
#include "endoarch/simulation.hpp"

#include "arrays.hpp"

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <cmath>
#include <string>

namespace py = pybind11;
using namespace endoarch;
using endoarch_bindings::as_real_array;
using endoarch_bindings::DoubleArray;

namespace {

constexpr int kFormat = 1;

// A field added to these structs must be added to the pickled form below (and kFormat raised):
// these sizes fail the build until it is.
static_assert(sizeof(RodState) == 4 * sizeof(std::vector<Vec3>) + sizeof(double),
              "RodState changed: update bindings/snapshot.cpp");
static_assert(sizeof(ContactState) == 32 * sizeof(double) + 3 * sizeof(double),
              "ContactState changed: update bindings/snapshot.cpp");
static_assert(sizeof(SimulationSnapshot) == sizeof(RodState) + sizeof(std::vector<ContactState>) + 2 * sizeof(double),
              "SimulationSnapshot changed: update bindings/snapshot.cpp");

// The doubles of a ContactState in their pickled order, and its flags.
constexpr int kContactDoubles = 32;
constexpr int kContactFlags = 3;

template <class F>
void contact_doubles(ContactState& c, F&& f) {
  f(c.multiplier);
  f(c.normal_force);
  for (int i = 0; i < 3; ++i) f(c.anchor(i));
  for (int i = 0; i < 3; ++i) f(c.lin_point(i));
  for (int i = 0; i < 3; ++i) f(c.lin_normal(i));
  for (int i = 0; i < 9; ++i) f(c.lin_curvature.data()[i]);
  f(c.lin_distance);
  f(c.lin_reach);
  for (int i = 0; i < 3; ++i) f(c.position(i));
  for (int i = 0; i < 3; ++i) f(c.normal(i));
  for (int i = 0; i < 3; ++i) f(c.tangential_force(i));
  f(c.gap);
}

template <class T>
py::array_t<double> rows(const std::vector<T>& v, int width) {
  py::array_t<double> out({static_cast<py::ssize_t>(v.size()), static_cast<py::ssize_t>(width)});
  auto m = out.mutable_unchecked<2>();
  for (size_t i = 0; i < v.size(); ++i)
    for (int c = 0; c < width; ++c) m(i, c) = v[i].coeffs()(c);
  return out;
}

py::array_t<double> vec_rows(const std::vector<Vec3>& v) {
  py::array_t<double> out({static_cast<py::ssize_t>(v.size()), py::ssize_t(3)});
  auto m = out.mutable_unchecked<2>();
  for (size_t i = 0; i < v.size(); ++i)
    for (int c = 0; c < 3; ++c) m(i, c) = v[i](c);
  return out;
}

py::dict to_state(const SimulationSnapshot& s) {
  py::dict d;
  d["format"] = kFormat;
  d["rod_position"] = vec_rows(s.rod.position);
  d["rod_orientation"] = rows(s.rod.orientation, 4);  // quaternion coefficients x, y, z, w
  d["rod_velocity"] = vec_rows(s.rod.velocity);
  d["rod_angular_velocity"] = vec_rows(s.rod.angular_velocity);
  d["rod_time"] = s.rod.time;
  const auto k = static_cast<py::ssize_t>(s.contacts.size());
  py::array_t<double> values({k, py::ssize_t(kContactDoubles)});
  py::array_t<double> flags({k, py::ssize_t(kContactFlags)});
  auto mv = values.mutable_unchecked<2>();
  auto mf = flags.mutable_unchecked<2>();
  for (py::ssize_t i = 0; i < k; ++i) {
    ContactState c = s.contacts[static_cast<size_t>(i)];
    int j = 0;
    contact_doubles(c, [&](double& x) { mv(i, j++) = x; });
    mf(i, 0) = c.has_anchor;
    mf(i, 1) = c.lin_valid;
    mf(i, 2) = c.active;
  }
  d["contact_values"] = values;
  d["contact_flags"] = flags;
  d["inserted_length"] = s.inserted_length;
  d["rotation"] = s.rotation;
  return d;
}

py::object item(const py::dict& d, const char* key) {
  if (!d.contains(key)) throw py::value_error(std::string("snapshot state: missing '") + key + "'");
  return d[key];
}

// The (rows, width) array under `key`, all finite.
DoubleArray table(const py::dict& d, const char* key, py::ssize_t rows, py::ssize_t width) {
  const std::string name = std::string("snapshot state '") + key + "'";
  DoubleArray a = as_real_array(item(d, key), name.c_str());
  if (a.ndim() != 2 || (rows >= 0 && a.shape(0) != rows) || a.shape(1) != width)
    throw py::value_error(name + " must have shape (" + (rows >= 0 ? std::to_string(rows) : std::string("n")) + ", " +
                          std::to_string(width) + ")");
  const double* p = a.data();
  for (py::ssize_t i = 0; i < a.size(); ++i)
    if (!std::isfinite(p[i])) throw py::value_error(name + " must be finite");
  return a;
}

template <class T>
T number(const py::dict& d, const char* key) {
  try {
    return py::cast<T>(item(d, key));
  } catch (const py::cast_error&) {
    throw py::type_error(std::string("snapshot state '") + key + "' must be a number");
  }
}

double scalar(const py::dict& d, const char* key) {
  const double x = number<double>(d, key);
  if (!std::isfinite(x)) throw py::value_error(std::string("snapshot state '") + key + "' must be finite");
  return x;
}

SimulationSnapshot from_state(const py::dict& d) {
  const int format = number<int>(d, "format");
  if (format != kFormat)
    throw py::value_error("snapshot state of format " + std::to_string(format) + ", this build reads format " +
                          std::to_string(kFormat));
  const DoubleArray pos = table(d, "rod_position", -1, 3);
  const py::ssize_t n = pos.shape(0);
  if (n < 2) throw py::value_error("snapshot state 'rod_position' must have at least 2 nodes");
  const DoubleArray quat = table(d, "rod_orientation", n, 4);
  const DoubleArray vel = table(d, "rod_velocity", n, 3);
  const DoubleArray omega = table(d, "rod_angular_velocity", n, 3);
  const DoubleArray values = table(d, "contact_values", -1, kContactDoubles);
  const py::ssize_t k = values.shape(0);
  const DoubleArray flags = table(d, "contact_flags", k, kContactFlags);

  SimulationSnapshot s;
  s.rod.time = scalar(d, "rod_time");
  s.inserted_length = scalar(d, "inserted_length");
  s.rotation = scalar(d, "rotation");
  auto p = pos.unchecked<2>(), q = quat.unchecked<2>(), v = vel.unchecked<2>(), w = omega.unchecked<2>();
  for (py::ssize_t i = 0; i < n; ++i) {
    s.rod.position.emplace_back(p(i, 0), p(i, 1), p(i, 2));
    Quat r;
    for (int c = 0; c < 4; ++c) r.coeffs()(c) = q(i, c);
    if (std::abs(r.norm() - 1.0) > 1e-9)
      throw py::value_error("snapshot state 'rod_orientation' row " + std::to_string(i) + " is not a unit quaternion");
    s.rod.orientation.push_back(r);
    s.rod.velocity.emplace_back(v(i, 0), v(i, 1), v(i, 2));
    s.rod.angular_velocity.emplace_back(w(i, 0), w(i, 1), w(i, 2));
  }
  auto cv = values.unchecked<2>(), cf = flags.unchecked<2>();
  s.contacts.resize(static_cast<size_t>(k));
  for (py::ssize_t i = 0; i < k; ++i) {
    ContactState& c = s.contacts[static_cast<size_t>(i)];
    int j = 0;
    contact_doubles(c, [&](double& x) { x = cv(i, j++); });
    for (int f = 0; f < kContactFlags; ++f)
      if (cf(i, f) != 0.0 && cf(i, f) != 1.0)
        throw py::value_error("snapshot state 'contact_flags' must be 0 or 1");
    c.has_anchor = cf(i, 0) != 0.0;
    c.lin_valid = cf(i, 1) != 0.0;
    c.active = cf(i, 2) != 0.0;
  }
  return s;
}

}  // namespace

void bind_snapshot(py::module_& m) {
  py::class_<SimulationSnapshot>(m, "SimulationSnapshot",
                                 "The whole state of a Simulation (Simulation.snapshot / restore): the wire's poses and "
                                 "velocities, the contacts' multipliers, anchors and linearisations, the inserted "
                                 "length and rotation. Copies and pickles; a restored copy steps bit for bit as the "
                                 "original, in any Simulation built from the same wire, vessel and options.")
      .def_property_readonly("inserted_length", [](const SimulationSnapshot& s) { return s.inserted_length; }, "m")
      .def_property_readonly("rotation", [](const SimulationSnapshot& s) { return s.rotation; }, "rad")
      .def_property_readonly("num_nodes", [](const SimulationSnapshot& s) { return s.rod.position.size(); })
      .def("state", &to_state, "The state as a dict of float64 arrays (the pickled form).")
      .def_static("from_state", &from_state, py::arg("state"),
                  "A snapshot from the dict that state() returns; ValueError naming the first bad entry.")
      .def("__copy__", [](const SimulationSnapshot& s) { return SimulationSnapshot(s); })
      .def("__deepcopy__", [](const SimulationSnapshot& s, const py::dict&) { return SimulationSnapshot(s); },
           py::arg("memo"))
      .def(py::pickle([](const SimulationSnapshot& s) { return to_state(s); },
                      [](const py::dict& d) { return from_state(d); }));
}
