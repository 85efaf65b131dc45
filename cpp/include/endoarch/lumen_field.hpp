// The voxel field that the lumen surface is extracted from (marching cubes, in
// python/endoarch/anatomy/meshing.py): per branch, the union of its centerline spheres as
//     f_b(x) = max_i (r_i - |x - c_i|)        (positive inside),
// combined across branches, in branch order, by a polynomial smooth maximum of width `blend`,
// and clipped to [-band, band].
//
// Units: the caller's (the anatomy passes millimetres); the kernel only measures distances.
// Arithmetic: float32 in the order of the numpy reference (meshing._distance_field_reference),
// so both give the same field bit for bit and the cached meshes stay valid.
#pragma once

#include <cstdint>
#include <vector>

namespace endoarch {

// A regular grid: node (i, j, k) at origin + voxel * (i, j, k); values stored C-ordered
// (k fastest), as a numpy array of `shape`.
struct FieldGrid {
  double origin[3] = {0.0, 0.0, 0.0};
  double voxel[3] = {1.0, 1.0, 1.0};
  std::int64_t shape[3] = {0, 0, 0};
};

// One branch: `count` spheres (centres xyz, radii) and, per sphere, the half-open node box
// [box_lo, box_hi) it writes (the caller computes them as the reference does: the sphere's
// reach r + band, clipped to the grid).
struct SphereChain {
  const double* centers = nullptr;       // count x 3
  const double* radii = nullptr;         // count
  const std::int64_t* box_lo = nullptr;  // count x 3
  const std::int64_t* box_hi = nullptr;  // count x 3
  std::int64_t count = 0;
};

// Fills `field` (shape[0] * shape[1] * shape[2] floats). std::invalid_argument for an empty
// branch, a non-positive band, or a box outside the grid.
void sphere_union_field(const FieldGrid& grid, const std::vector<SphereChain>& branches, double blend,
                        double band, float* field);

}  // namespace endoarch
