// numpy conversions shared by the binding files.
#pragma once

#include "endoarch/rod.hpp"

#include <pybind11/numpy.h>

#include <vector>

namespace endoarch_bindings {

// (N, 3) float64 array of the vectors.
inline pybind11::array_t<double> vec3_rows(const std::vector<endoarch::Vec3>& v) {
  pybind11::array_t<double> out({static_cast<pybind11::ssize_t>(v.size()), pybind11::ssize_t(3)});
  auto m = out.mutable_unchecked<2>();
  for (size_t i = 0; i < v.size(); ++i)
    for (int c = 0; c < 3; ++c) m(i, c) = v[i](c);
  return out;
}

}  // namespace endoarch_bindings
