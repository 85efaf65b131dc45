// Binding of the lumen voxel field (cpp/include/endoarch/lumen_field.hpp), the kernel of the
// anatomy's mesher (python/endoarch/anatomy/meshing.py). Units are the caller's (millimetres).
#include "endoarch/lumen_field.hpp"

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <cmath>
#include <stdexcept>
#include <string>
#include <vector>

namespace py = pybind11;
using namespace endoarch;

namespace {

using DArray = py::array_t<double, py::array::c_style | py::array::forcecast>;
using IArray = py::array_t<std::int64_t, py::array::c_style | py::array::forcecast>;

template <class A>
A rows(const py::handle& obj, py::ssize_t cols, const std::string& name) {
  A a = A::ensure(obj);
  if (!a) throw py::value_error(name + " must be a numeric array");
  const bool ok = cols == 0 ? a.ndim() == 1 : (a.ndim() == 2 && a.shape(1) == cols);
  if (!ok) throw py::value_error(name + (cols == 0 ? " must be 1-D" : " must have shape (N, 3)"));
  return a;
}

}  // namespace

void bind_lumen_field(py::module_& m) {
  m.def(
      "sphere_union_field",
      [](const std::vector<double>& origin, const std::vector<double>& voxel, const std::vector<std::int64_t>& shape,
         const py::list& branches, double blend, double band) {
        if (origin.size() != 3 || voxel.size() != 3 || shape.size() != 3)
          throw py::value_error("origin, voxel and shape must have 3 entries each");
        FieldGrid g;
        for (int a = 0; a < 3; ++a) {
          if (!std::isfinite(origin[a])) throw py::value_error("origin must be finite");
          if (!(voxel[a] > 0.0) || !std::isfinite(voxel[a])) throw py::value_error("voxel must be positive and finite");
          if (shape[a] <= 0) throw py::value_error("shape must be positive");
          g.origin[a] = origin[a];
          g.voxel[a] = voxel[a];
          g.shape[a] = shape[a];
        }
        if (!std::isfinite(blend) || !std::isfinite(band)) throw py::value_error("blend and band must be finite");
        // Keep the converted arrays alive while the kernel reads them.
        std::vector<DArray> keep_d;
        std::vector<IArray> keep_i;
        std::vector<SphereChain> chains;
        for (std::size_t b = 0; b < branches.size(); ++b) {
          const py::tuple t = py::cast<py::tuple>(branches[b]);
          if (t.size() != 4) throw py::value_error("each branch must be (centers, radii, box_lo, box_hi)");
          const std::string at = "branch " + std::to_string(b) + ": ";
          DArray c = rows<DArray>(t[0], 3, at + "centers"), r = rows<DArray>(t[1], 0, at + "radii");
          IArray lo = rows<IArray>(t[2], 3, at + "box_lo"), hi = rows<IArray>(t[3], 3, at + "box_hi");
          const py::ssize_t n = c.shape(0);
          if (r.shape(0) != n || lo.shape(0) != n || hi.shape(0) != n)
            throw py::value_error(at + "centers, radii, box_lo and box_hi must have the same length");
          for (py::ssize_t i = 0; i < 3 * n; ++i)
            if (!std::isfinite(c.data()[i])) throw py::value_error(at + "centers must be finite");
          for (py::ssize_t i = 0; i < n; ++i)
            if (!std::isfinite(r.data()[i])) throw py::value_error(at + "radii must be finite");
          chains.push_back({c.data(), r.data(), lo.data(), hi.data(), static_cast<std::int64_t>(n)});
          keep_d.push_back(std::move(c));
          keep_d.push_back(std::move(r));
          keep_i.push_back(std::move(lo));
          keep_i.push_back(std::move(hi));
        }
        py::array_t<float> field({g.shape[0], g.shape[1], g.shape[2]});
        float* out = field.mutable_data();
        try {
          py::gil_scoped_release release;
          sphere_union_field(g, chains, blend, band, out);
        } catch (const std::invalid_argument& e) {
          throw py::value_error(e.what());
        }
        return field;
      },
      py::arg("origin"), py::arg("voxel"), py::arg("shape"), py::arg("branches"), py::arg("blend"), py::arg("band"),
      "The lumen voxel field (float32, `shape`, positive inside): per branch max_i (r_i - |x - c_i|) over the "
      "spheres' node boxes [box_lo, box_hi), smooth-maxed across branches (width `blend`), clipped to "
      "[-band, band]. branches: list of (centers (N, 3), radii (N,), box_lo (N, 3), box_hi (N, 3)).");
}
