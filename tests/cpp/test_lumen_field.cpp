// The lumen voxel field (lumen_field.hpp) against its definition evaluated independently in
// double precision: the union of spheres per branch, the smooth maximum's bounds across
// branches, the clip, and the input checks.
#include "endoarch/lumen_field.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <vector>

using namespace endoarch;

namespace {

struct Branch {
  std::vector<double> centers, radii;
  std::vector<std::int64_t> lo, hi;
  SphereChain chain() const { return {centers.data(), radii.data(), lo.data(), hi.data(), static_cast<std::int64_t>(radii.size())}; }
};

// A straight chain of spheres from a to b (radius r), each box covering its reach r + band.
Branch chain(const FieldGrid& g, const double a[3], const double b[3], double r, int n, double band) {
  Branch br;
  for (int i = 0; i < n; ++i) {
    const double t = n > 1 ? static_cast<double>(i) / (n - 1) : 0.0;
    for (int k = 0; k < 3; ++k) {
      const double c = a[k] + t * (b[k] - a[k]);
      br.centers.push_back(c);
      br.lo.push_back(std::max<std::int64_t>(static_cast<std::int64_t>(std::floor((c - r - band - g.origin[k]) / g.voxel[k])), 0));
      br.hi.push_back(std::min<std::int64_t>(static_cast<std::int64_t>(std::ceil((c + r + band - g.origin[k]) / g.voxel[k])) + 1, g.shape[k]));
    }
    br.radii.push_back(r);
  }
  return br;
}

// max_i (r_i - |x - c_i|) of one branch, in double.
double union_value(const Branch& br, const double x[3]) {
  double best = -1e300;
  for (std::size_t i = 0; i < br.radii.size(); ++i) {
    const double d = std::sqrt(std::pow(x[0] - br.centers[3 * i], 2) + std::pow(x[1] - br.centers[3 * i + 1], 2) +
                               std::pow(x[2] - br.centers[3 * i + 2], 2));
    best = std::max(best, br.radii[i] - d);
  }
  return best;
}

FieldGrid grid(double voxel, std::int64_t n) {
  FieldGrid g;
  for (int k = 0; k < 3; ++k) {
    g.origin[k] = -0.5 * voxel * static_cast<double>(n - 1);
    g.voxel[k] = voxel;
    g.shape[k] = n;
  }
  return g;
}

}  // namespace

TEST(LumenField, OneBranchIsTheClippedUnionOfSpheres) {
  const FieldGrid g = grid(0.5, 41);  // [-10, 10] mm
  const double band = 3.0, a[3] = {-6.0, 0.0, 0.0}, b[3] = {6.0, 2.0, 0.0};
  const Branch br = chain(g, a, b, 3.0, 25, band);
  std::vector<float> f(41 * 41 * 41);
  sphere_union_field(g, {br.chain()}, 1.0, band, f.data());
  int inside = 0;
  for (std::int64_t i = 0; i < 41; ++i)
    for (std::int64_t j = 0; j < 41; ++j)
      for (std::int64_t k = 0; k < 41; ++k) {
        const double x[3] = {g.origin[0] + 0.5 * i, g.origin[1] + 0.5 * j, g.origin[2] + 0.5 * k};
        const double ref = std::clamp(union_value(br, x), -band, band);
        ASSERT_NEAR(f[static_cast<std::size_t>((i * 41 + j) * 41 + k)], ref, 2e-6) << i << " " << j << " " << k;
        inside += ref > 0.0;
      }
  EXPECT_GT(inside, 1000);
}

// Across branches, the smooth maximum m of a and b satisfies max(a, b) <= m <= max(a, b) + k/4,
// with m = max(a, b) wherever |a - b| >= k.
TEST(LumenField, BranchesJoinBySmoothMaximum) {
  const FieldGrid g = grid(0.5, 41);
  const double band = 3.0, k = 1.0;
  const double a0[3] = {-8.0, 0.0, 0.0}, a1[3] = {8.0, 0.0, 0.0}, b0[3] = {0.0, 0.0, 0.0}, b1[3] = {0.0, 8.0, 0.0};
  const Branch ba = chain(g, a0, a1, 3.0, 33, band), bb = chain(g, b0, b1, 2.0, 17, band);
  std::vector<float> f(41 * 41 * 41);
  sphere_union_field(g, {ba.chain(), bb.chain()}, k, band, f.data());
  int blended = 0;
  for (std::int64_t i = 0; i < 41; ++i)
    for (std::int64_t j = 0; j < 41; ++j)
      for (std::int64_t m = 0; m < 41; ++m) {
        const double x[3] = {g.origin[0] + 0.5 * i, g.origin[1] + 0.5 * j, g.origin[2] + 0.5 * m};
        // Outside a sphere's box the reference holds -band: clip the per-branch values the same way.
        const double va = std::max(union_value(ba, x), -band), vb = std::max(union_value(bb, x), -band);
        const double v = f[static_cast<std::size_t>((i * 41 + j) * 41 + m)];
        const double hi = std::max(va, vb);
        ASSERT_GE(v, std::min(hi, band) - 2e-6);
        ASSERT_LE(v, std::min(hi + 0.25 * k, band) + 2e-6);
        if (std::abs(va - vb) >= k + 1e-5) ASSERT_NEAR(v, std::clamp(hi, -band, band), 2e-6);
        else blended += v > std::min(hi, band) + 1e-3;
      }
  EXPECT_GT(blended, 20);  // the fillet exists
}

TEST(LumenField, RejectsBadInput) {
  const FieldGrid g = grid(0.5, 9);
  const double a[3] = {0.0, 0.0, 0.0};
  Branch br = chain(g, a, a, 1.0, 1, 3.0);
  std::vector<float> f(9 * 9 * 9);
  EXPECT_THROW(sphere_union_field(g, {br.chain()}, 1.0, 0.0, f.data()), std::invalid_argument);
  Branch empty;
  EXPECT_THROW(sphere_union_field(g, {empty.chain()}, 1.0, 3.0, f.data()), std::invalid_argument);
  br.hi[0] = 10;  // beyond the grid
  EXPECT_THROW(sphere_union_field(g, {br.chain()}, 1.0, 3.0, f.data()), std::invalid_argument);
}
