// Lumen voxel field: see lumen_field.hpp. Every operation below mirrors one numpy operation of
// the reference, in float32 where it is float32 there (the squares, sums, square root and the
// smooth maximum), so the two agree bit for bit (no FMA contraction: see CMakeLists.txt).
#include "endoarch/lumen_field.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

namespace endoarch {

namespace {

// numpy: h = maximum(k - |a - b|, 0) / k;  maximum(a, b) + (0.25 k) h h   (all float32)
inline float smooth_max(float a, float b, float k, float quarter_k) {
  const float h = std::max(k - std::abs(a - b), 0.0f) / k;
  return std::max(a, b) + quarter_k * h * h;
}

}  // namespace

void sphere_union_field(const FieldGrid& grid, const std::vector<SphereChain>& branches, double blend,
                        double band, float* field) {
  if (!(band > 0.0)) throw std::invalid_argument("sphere_union_field: band must be > 0");
  const std::int64_t nx = grid.shape[0], ny = grid.shape[1], nz = grid.shape[2];
  if (nx <= 0 || ny <= 0 || nz <= 0) throw std::invalid_argument("sphere_union_field: empty grid");
  const float far = static_cast<float>(-band);
  std::fill(field, field + nx * ny * nz, far);

  std::vector<double> axis[3];
  for (int a = 0; a < 3; ++a) {
    axis[a].resize(static_cast<std::size_t>(grid.shape[a]));
    for (std::int64_t i = 0; i < grid.shape[a]; ++i)
      axis[a][static_cast<std::size_t>(i)] = grid.origin[a] + grid.voxel[a] * static_cast<double>(i);
  }

  const bool smooth = blend > 0.0;
  const float k = static_cast<float>(blend), quarter_k = static_cast<float>(0.25 * blend);
  std::vector<float> local, dx, dy, dz;
  for (std::size_t b = 0; b < branches.size(); ++b) {
    const SphereChain& ch = branches[b];
    if (ch.count <= 0) throw std::invalid_argument("sphere_union_field: branch " + std::to_string(b) + " has no spheres");
    std::int64_t lo[3], hi[3];
    for (int a = 0; a < 3; ++a) {
      lo[a] = ch.box_lo[a];
      hi[a] = ch.box_hi[a];
    }
    for (std::int64_t s = 0; s < ch.count; ++s)
      for (int a = 0; a < 3; ++a) {
        const std::int64_t l = ch.box_lo[3 * s + a], h = ch.box_hi[3 * s + a];
        if (l < 0 || h > grid.shape[a]) throw std::invalid_argument("sphere_union_field: a sphere's box leaves the grid");
        lo[a] = std::min(lo[a], l);
        hi[a] = std::max(hi[a], h);
      }
    const std::int64_t lx = std::max<std::int64_t>(hi[0] - lo[0], 0), ly = std::max<std::int64_t>(hi[1] - lo[1], 0),
                       lz = std::max<std::int64_t>(hi[2] - lo[2], 0);
    local.assign(static_cast<std::size_t>(lx * ly * lz), far);

    for (std::int64_t s = 0; s < ch.count; ++s) {
      const std::int64_t* sl = ch.box_lo + 3 * s;
      const std::int64_t* sh = ch.box_hi + 3 * s;
      const double* c = ch.centers + 3 * s;
      std::vector<float>* d[3] = {&dx, &dy, &dz};
      for (int a = 0; a < 3; ++a) {
        d[a]->resize(static_cast<std::size_t>(std::max<std::int64_t>(sh[a] - sl[a], 0)));
        for (std::int64_t i = sl[a]; i < sh[a]; ++i) {
          const float t = static_cast<float>(axis[a][static_cast<std::size_t>(i)] - c[a]);
          (*d[a])[static_cast<std::size_t>(i - sl[a])] = t * t;
        }
      }
      const float r = static_cast<float>(ch.radii[s]);
      for (std::int64_t i = sl[0]; i < sh[0]; ++i)
        for (std::int64_t j = sl[1]; j < sh[1]; ++j) {
          const float dxy = dx[static_cast<std::size_t>(i - sl[0])] + dy[static_cast<std::size_t>(j - sl[1])];
          float* row = local.data() + ((i - lo[0]) * ly + (j - lo[1])) * lz - lo[2];
          const float* dzs = dz.data() - sl[2];
          for (std::int64_t m = sl[2]; m < sh[2]; ++m) row[m] = std::max(row[m], r - std::sqrt(dxy + dzs[m]));
        }
    }

    for (std::int64_t i = 0; i < lx; ++i)
      for (std::int64_t j = 0; j < ly; ++j) {
        float* out = field + ((i + lo[0]) * ny + (j + lo[1])) * nz + lo[2];
        const float* in = local.data() + (i * ly + j) * lz;
        if (b == 0 || !smooth) {
          for (std::int64_t m = 0; m < lz; ++m) out[m] = std::max(out[m], in[m]);
        } else {
          for (std::int64_t m = 0; m < lz; ++m) out[m] = smooth_max(out[m], in[m], k, quarter_k);
        }
      }
  }
  const float cap = static_cast<float>(band);
  for (std::int64_t n = 0; n < nx * ny * nz; ++n) field[n] = std::min(std::max(field[n], far), cap);
}

}  // namespace endoarch
