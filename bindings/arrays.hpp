// numpy conversions shared by the binding files.
#pragma once

#include "endoarch/rod.hpp"

#include <pybind11/numpy.h>

#include <string>
#include <vector>

namespace endoarch_bindings {

using DoubleArray = pybind11::array_t<double, pybind11::array::c_style | pybind11::array::forcecast>;

// A C-ordered float64 array of `obj`'s numbers (a view when it is one already). Only booleans,
// integers and floats are cast: forcecast alone drops the imaginary part of complex input and
// parses numeric strings. TypeError (other dtypes) or ValueError (not an array), naming `name`.
inline DoubleArray as_real_array(const pybind11::handle& obj, const char* name) {
  const pybind11::array raw = pybind11::array::ensure(obj);
  if (!raw) throw pybind11::value_error(std::string(name) + " must be an array of numbers");
  const char kind = raw.dtype().kind();
  if (kind != 'b' && kind != 'i' && kind != 'u' && kind != 'f')
    throw pybind11::type_error(std::string(name) + " must be an array of real numbers, got dtype " +
                               std::string(pybind11::str(raw.dtype())));
  DoubleArray a = DoubleArray::ensure(raw);
  if (!a) throw pybind11::value_error(std::string(name) + " must be an array of numbers");
  return a;
}

// (N, 3) float64 array of the vectors.
inline pybind11::array_t<double> vec3_rows(const std::vector<endoarch::Vec3>& v) {
  pybind11::array_t<double> out({static_cast<pybind11::ssize_t>(v.size()), pybind11::ssize_t(3)});
  auto m = out.mutable_unchecked<2>();
  for (size_t i = 0; i < v.size(); ++i)
    for (int c = 0; c < 3; ++c) m(i, c) = v[i](c);
  return out;
}

}  // namespace endoarch_bindings
