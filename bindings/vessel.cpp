// Bindings of the vessel geometry (cpp/include/endoarch/vessel.hpp): the validated lumen mesh
// with its exact FCL queries, and the narrow-band signed distance field. SI metres; the
// millimetre boundary is python/endoarch/sim/vessel.py.
#include "endoarch/vessel.hpp"

#include "arrays.hpp"

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <cmath>
#include <limits>
#include <memory>
#include <sstream>
#include <stdexcept>
#include <string>

namespace py = pybind11;
using namespace endoarch;

namespace {

using Array = endoarch_bindings::DoubleArray;
using endoarch_bindings::as_real_array;

std::string shape_of(const py::array& a) {
  std::ostringstream os;
  os << "(";
  for (py::ssize_t i = 0; i < a.ndim(); ++i) os << (i ? ", " : "") << a.shape(i);
  os << (a.ndim() == 1 ? ",)" : ")");
  return os.str();
}

// (N, 3) float64 C-ordered array from an array-like of real numbers; ValueError (TypeError for
// complex, string or object input) naming the argument.
Array as_rows3(const py::handle& obj, const char* name, bool require_finite) {
  Array a = as_real_array(obj, name);
  if (a.ndim() != 2 || a.shape(1) != 3)
    throw py::value_error(std::string(name) + " must have shape (N, 3), got " + shape_of(a));
  if (require_finite) {
    const double* d = a.data();
    for (py::ssize_t i = 0; i < a.size(); ++i)
      if (!std::isfinite(d[i]))
        throw py::value_error(std::string(name) + " must be finite (got NaN or Inf in row " + std::to_string(i / 3) + ")");
  }
  return a;
}

// Faces: an integer array (F, 3). Floats are refused rather than truncated silently.
MeshFaces as_faces(const py::handle& obj) {
  py::array raw = py::array::ensure(obj);
  if (!raw) throw py::value_error("faces must be an array of integers");
  const char kind = raw.dtype().kind();
  if (raw.size() > 0 && kind != 'i' && kind != 'u')
    throw py::value_error(std::string("faces must be an integer array, got dtype ") +
                          std::string(py::str(raw.dtype())));
  using IArray = py::array_t<std::int64_t, py::array::c_style | py::array::forcecast>;
  IArray a = IArray::ensure(raw);
  if (!a || a.ndim() != 2 || a.shape(1) != 3)
    throw py::value_error("faces must have shape (F, 3), got " + shape_of(raw));
  MeshFaces f(a.shape(0), 3);
  const std::int64_t* d = a.data();
  for (py::ssize_t i = 0; i < a.size(); ++i) {
    // Out-of-int range indices become -1, which the mesh validation reports as out of range.
    const bool fits = d[i] >= 0 && d[i] <= std::numeric_limits<int>::max();
    f.data()[i] = fits ? static_cast<int>(d[i]) : -1;
  }
  return f;
}

MeshVertices as_vertices(const py::handle& obj) {
  // Finiteness is left to the C++ validation, whose message names the vertex.
  const Array a = as_rows3(obj, "vertices", false);
  MeshVertices v(a.shape(0), 3);
  std::copy(a.data(), a.data() + a.size(), v.data());
  return v;
}

Eigen::Vector3d point3(const Array& a, py::ssize_t i) {
  const double* r = a.data() + 3 * i;
  return Eigen::Vector3d(r[0], r[1], r[2]);
}

// A query argument: a single point (3,) or an (N, 3) array. Returns the (N, 3) view and
// whether the input was a single point (the result is then unwrapped).
std::pair<Array, bool> as_points(const py::handle& obj, const char* name, bool require_finite) {
  Array a = as_real_array(obj, name);
  if (a.ndim() == 1) {
    if (a.shape(0) != 3) throw py::value_error(std::string(name) + " must have shape (3,) or (N, 3), got " + shape_of(a));
    return {as_rows3(a.reshape({py::ssize_t(1), py::ssize_t(3)}), name, require_finite), true};
  }
  if (a.ndim() != 2 || a.shape(1) != 3)
    throw py::value_error(std::string(name) + " must have shape (3,) or (N, 3), got " + shape_of(a));
  return {as_rows3(a, name, require_finite), false};
}

py::array_t<double> vec3(const Eigen::Vector3d& v) {
  py::array_t<double> out(3);
  for (int c = 0; c < 3; ++c) out.mutable_data()[c] = v[c];
  return out;
}

// Vectorised signed-distance style query: (values (N,), gradients (N, 3), in_band (N,) bool).
template <class F>
py::tuple distance_samples(const Array& pts, bool single, bool with_band, F&& query) {
  const py::ssize_t n = pts.shape(0);
  py::array_t<double> values(n);
  py::array_t<double> grads({n, py::ssize_t(3)});
  py::array_t<bool> band(n);
  double* v = values.mutable_data();
  double* g = grads.mutable_data();
  bool* b = band.mutable_data();
  {
    py::gil_scoped_release release;
    for (py::ssize_t i = 0; i < n; ++i) {
      const DistanceSample s = query(point3(pts, i));
      v[i] = s.value;
      for (int c = 0; c < 3; ++c) g[3 * i + c] = s.gradient[c];
      b[i] = s.in_band;
    }
  }
  if (single) {
    py::array_t<double> g1 = vec3(Eigen::Vector3d(g[0], g[1], g[2]));
    if (with_band) return py::make_tuple(v[0], g1, b[0]);
    return py::make_tuple(v[0], g1);
  }
  if (with_band) return py::make_tuple(values, grads, band);
  return py::make_tuple(values, grads);
}

}  // namespace

void bind_vessel(py::module_& m) {
  // const VesselMesh behind the holder: the SDF (and later simulations) share it read-only and
  // keep it alive after Python drops its own reference.
  py::class_<VesselMesh, std::shared_ptr<VesselMesh>>(
      m, "VesselMesh",
      "Watertight, consistently oriented lumen mesh (SI metres) with an FCL BVH; exact closest point and "
      "signed distance (positive inside the lumen). An inward-oriented mesh is flipped (orientation_flipped).")
      .def(py::init([](const py::handle& vertices, const py::handle& faces) {
             MeshVertices v = as_vertices(vertices);
             MeshFaces f = as_faces(faces);
             // std::invalid_argument (with the C++ message) becomes ValueError in pybind11.
             py::gil_scoped_release release;  // validation + BVH: tens of ms for an arch
             return std::make_shared<VesselMesh>(v, f);
           }),
           py::arg("vertices"), py::arg("faces"),
           "vertices (V, 3) float in m, faces (F, 3) int (0-based); ValueError if the mesh is not a valid closed surface.")
      .def_property_readonly("num_vertices", &VesselMesh::num_vertices)
      .def_property_readonly("num_faces", &VesselMesh::num_faces)
      .def_property_readonly("orientation_flipped", &VesselMesh::orientation_flipped)
      .def_property_readonly("volume", &VesselMesh::volume, "enclosed lumen volume, m^3")
      .def_property_readonly("area", &VesselMesh::area, "wall area, m^2")
      .def_property_readonly("bounds", [](const VesselMesh& s) {
        return py::make_tuple(vec3(s.bounds().min()), vec3(s.bounds().max()));
      }, "(min (3,), max (3,)) corners of the vertices' bounding box, m")
      .def_property_readonly("vertices", [](const VesselMesh& s) {
        const MeshVertices& v = s.data().vertices;
        py::array_t<double> out({static_cast<py::ssize_t>(v.rows()), py::ssize_t(3)});
        std::copy(v.data(), v.data() + v.size(), out.mutable_data());
        return out;
      }, "(V, 3) m (a copy)")
      .def_property_readonly("faces", [](const VesselMesh& s) {
        const MeshFaces& f = s.data().faces;
        py::array_t<std::int64_t> out({static_cast<py::ssize_t>(f.rows()), py::ssize_t(3)});
        std::copy(f.data(), f.data() + f.size(), out.mutable_data());
        return out;
      }, "(F, 3) outward-oriented faces (flipped if the input was inward; a copy)")
      .def("closest",
           [](const VesselMesh& s, const py::handle& points) -> py::object {
             const auto [pts, single] = as_points(points, "points", true);
             const py::ssize_t n = pts.shape(0);
             py::array_t<double> dist(n), cp({n, py::ssize_t(3)});
             py::array_t<std::int64_t> face(n);
             double* d = dist.mutable_data();
             double* q = cp.mutable_data();
             std::int64_t* f = face.mutable_data();
             {
               py::gil_scoped_release release;
               for (py::ssize_t i = 0; i < n; ++i) {
                 const MeshClosest c = s.closest(point3(pts, i));
                 d[i] = c.distance;
                 for (int k = 0; k < 3; ++k) q[3 * i + k] = c.point[k];
                 f[i] = c.face;
               }
             }
             if (single) return py::make_tuple(d[0], vec3(Eigen::Vector3d(q[0], q[1], q[2])), f[0]);
             return py::make_tuple(dist, cp, face);
           },
           py::arg("points"),
           "Exact closest wall point: for (3,) -> (distance, point (3,), face); for (N, 3) -> "
           "(distances (N,), points (N, 3), faces (N,)). m, unsigned.")
      .def("signed_distance",
           [](const VesselMesh& s, const py::handle& points) {
             const auto [pts, single] = as_points(points, "points", true);
             return distance_samples(pts, single, false, [&s](const Eigen::Vector3d& p) { return s.signed_distance(p); });
           },
           py::arg("points"),
           "Exact signed distance (> 0 inside) and its unit gradient: for (3,) -> (value, gradient (3,)); "
           "for (N, 3) -> (values (N,), gradients (N, 3)). m.")
      .def("contains",
           [](const VesselMesh& s, const py::handle& points) -> py::object {
             const auto [pts, single] = as_points(points, "points", true);
             const py::ssize_t n = pts.shape(0);
             py::array_t<bool> out(n);
             bool* o = out.mutable_data();
             {
               py::gil_scoped_release release;
               for (py::ssize_t i = 0; i < n; ++i) o[i] = s.contains(point3(pts, i));
             }
             if (single) return py::bool_(o[0]);
             return std::move(out);
           },
           py::arg("points"), "Strictly inside the lumen: bool for (3,), (N,) bool array for (N, 3).")
      .def("__repr__", [](const VesselMesh& s) {
        std::ostringstream os;
        os << "VesselMesh(vertices=" << s.num_vertices() << ", faces=" << s.num_faces() << ", volume=" << s.volume()
           << " m^3)";
        return os.str();
      });

  py::class_<VesselSdf, std::shared_ptr<VesselSdf>>(
      m, "VesselSdf",
      "Narrow-band signed distance field of a VesselMesh (SI metres, positive inside): O(1) trilinear "
      "value and gradient. Keeps its mesh alive.")
      .def(py::init([](std::shared_ptr<VesselMesh> mesh, double spacing, double band, double band_outside, int threads,
                       bool lazy) {
             if (!mesh) throw py::value_error("mesh must be a VesselMesh, got None");
             if (threads < 0) throw py::value_error("threads must be >= 0 (0 = all cores)");
             SdfOptions o;
             o.spacing = spacing;
             o.band = band;
             o.band_outside = band_outside;
             o.threads = threads;
             o.lazy = lazy;
             py::gil_scoped_release release;  // an eager build takes seconds
             return std::make_shared<VesselSdf>(std::shared_ptr<const VesselMesh>(std::move(mesh)), o);
           }),
           py::arg("mesh"), py::kw_only(), py::arg("spacing") = SdfOptions{}.spacing, py::arg("band") = SdfOptions{}.band,
           py::arg("band_outside") = SdfOptions{}.band_outside, py::arg("threads") = 0,
           py::arg("lazy") = SdfOptions{}.lazy,
           "spacing: grid step, m; band: depth into the lumen covered by the field, m; band_outside: distance "
           "outside the wall covered, m; threads: build threads (0 = all cores; an eager build only); lazy: "
           "build each block's values (an eighth of a brick) on its first read (the eager build's values).")
      .def("sample",
           [](const VesselSdf& s, const py::handle& points) {
             // NaN / Inf are allowed here: the field reports them as far outside, as in C++.
             const auto [pts, single] = as_points(points, "points", false);
             return distance_samples(pts, single, true, [&s](const Eigen::Vector3d& p) { return s.sample(p); });
           },
           py::arg("points"),
           "Trilinear field: (values (N,), gradients (N, 3), in_band (N,) bool) for (N, 3) points, or "
           "(value, gradient (3,), in_band) for one point. Outside the band: value = +-FAR_VALUE, gradient 0.")
      .def("sample_exact",
           [](const VesselSdf& s, const py::handle& points) {
             const auto [pts, single] = as_points(points, "points", true);
             return distance_samples(pts, single, true, [&s](const Eigen::Vector3d& p) { return s.sample_exact(p); });
           },
           py::arg("points"), "The exact FCL path through the same interface as sample (in_band always True).")
      .def("sample_tree",
           [](const VesselSdf& s, const py::handle& points) {
             const auto [pts, single] = as_points(points, "points", true);
             return distance_samples(pts, single, true, [&s](const Eigen::Vector3d& p) { return s.exact(p); });
           },
           py::arg("points"),
           "Exact as sample_exact, by the field's own triangle tree (the contact's query beyond the band; "
           "no FCL hierarchy is built for it).")
      .def_property_readonly("mesh", [](const VesselSdf& s) { return std::const_pointer_cast<VesselMesh>(s.mesh()); })
      .def_property_readonly("spacing", &VesselSdf::spacing, "m")
      .def_property_readonly("band", &VesselSdf::band, "inside band, m")
      .def_property_readonly("band_outside", &VesselSdf::band_outside, "outside band, m")
      .def_property_readonly("origin", [](const VesselSdf& s) { return vec3(s.origin()); }, "position of grid node (0, 0, 0), m")
      .def_property_readonly("node_counts", [](const VesselSdf& s) {
        const Eigen::Vector3i n = s.node_counts();
        return py::make_tuple(n.x(), n.y(), n.z());
      })
      .def_property_readonly("stats", [](const VesselSdf& s) {
        const SdfStats st = s.stats();
        py::dict d;
        d["lazy"] = st.lazy;
        d["bricks_allocated"] = st.bricks_allocated;
        d["blocks_built"] = st.blocks_built;
        d["bricks_band"] = st.bricks_band;
        d["bricks_total"] = st.bricks_total;
        d["nodes_exact"] = st.nodes_exact;
        d["memory_bytes"] = st.memory_bytes;
        d["build_seconds"] = st.build_seconds;
        d["lazy_build_seconds"] = st.lazy_build_seconds;
        return d;
      }, "statistics (a lazy field's grow as it is read): lazy, bricks_allocated (holding values; lazy: read), blocks_built (lazy: eighths of bricks built), bricks_band "
         "(that may hold band points), bricks_total, nodes_exact, memory_bytes, build_seconds (construction), "
         "lazy_build_seconds (time building blocks on first read)")
      .def_property_readonly("lazy", &VesselSdf::lazy)
      .def_property_readonly_static("FAR_VALUE", [](const py::object&) { return VesselSdf::kFarValue; },
                                    "value reported outside the band (m), signed")
      .def("__repr__", [](const VesselSdf& s) {
        const SdfStats st = s.stats();
        std::ostringstream os;
        os << "VesselSdf(spacing=" << s.spacing() << ", band=" << s.band() << ", band_outside=" << s.band_outside()
           << ", lazy=" << (s.lazy() ? "True" : "False") << ", bricks=" << st.bricks_allocated
           << ", memory_bytes=" << st.memory_bytes << ")";
        return os.str();
      });
}
