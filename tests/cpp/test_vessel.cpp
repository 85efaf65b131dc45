// Vessel geometry: mesh validation, exact FCL distances against analytic shapes and brute force,
// the narrow-band SDF against the exact path. Units: metres. No timing here (see bench/).
#include "endoarch/vessel.hpp"

#include "endoarch/contact.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <memory>
#include <random>
#include <stdexcept>
#include <string>
#include <thread>
#include <utility>
#include <vector>

namespace endoarch {
namespace {

using Eigen::Vector3d;

constexpr double kPi = 3.14159265358979323846;

VesselMeshData from_lists(const std::vector<Vector3d>& v, const std::vector<Eigen::Vector3i>& f) {
  VesselMeshData d;
  d.vertices.resize(static_cast<Eigen::Index>(v.size()), 3);
  d.faces.resize(static_cast<Eigen::Index>(f.size()), 3);
  for (std::size_t i = 0; i < v.size(); ++i) d.vertices.row(static_cast<Eigen::Index>(i)) = v[i].transpose();
  for (std::size_t i = 0; i < f.size(); ++i) d.faces.row(static_cast<Eigen::Index>(i)) = f[i].transpose();
  return d;
}

// Orient every face of a CONVEX mesh outward (normal away from an interior point).
void orient_convex(VesselMeshData& d, const Vector3d& interior) {
  for (Eigen::Index f = 0; f < d.faces.rows(); ++f) {
    const Vector3d a = d.vertices.row(d.faces(f, 0)), b = d.vertices.row(d.faces(f, 1)),
                   c = d.vertices.row(d.faces(f, 2));
    if ((b - a).cross(c - a).dot((a + b + c) / 3.0 - interior) < 0.0) std::swap(d.faces(f, 1), d.faces(f, 2));
  }
}

// Icosphere: icosahedron, `levels` midpoint subdivisions, vertices projected onto radius R.
VesselMeshData icosphere(double R, int levels) {
  const double t = (1.0 + std::sqrt(5.0)) / 2.0;
  std::vector<Vector3d> v = {{-1, t, 0}, {1, t, 0}, {-1, -t, 0}, {1, -t, 0}, {0, -1, t}, {0, 1, t},
                             {0, -1, -t}, {0, 1, -t}, {t, 0, -1}, {t, 0, 1}, {-t, 0, -1}, {-t, 0, 1}};
  std::vector<Eigen::Vector3i> f = {{0, 11, 5}, {0, 5, 1},  {0, 1, 7},   {0, 7, 10}, {0, 10, 11},
                                    {1, 5, 9},  {5, 11, 4}, {11, 10, 2}, {10, 7, 6}, {7, 1, 8},
                                    {3, 9, 4},  {3, 4, 2},  {3, 2, 6},   {3, 6, 8},  {3, 8, 9},
                                    {4, 9, 5},  {2, 4, 11}, {6, 2, 10},  {8, 6, 7},  {9, 8, 1}};
  for (auto& p : v) p.normalize();
  for (int l = 0; l < levels; ++l) {
    std::map<std::pair<int, int>, int> mid;
    const auto midpoint = [&](int a, int b) {
      const auto key = std::minmax(a, b);
      const auto it = mid.find(key);
      if (it != mid.end()) return it->second;
      v.push_back((v[a] + v[b]).normalized());
      return mid[key] = static_cast<int>(v.size()) - 1;
    };
    std::vector<Eigen::Vector3i> g;
    for (const auto& tri : f) {
      const int a = midpoint(tri[0], tri[1]), b = midpoint(tri[1], tri[2]), c = midpoint(tri[2], tri[0]);
      g.push_back({tri[0], a, c});
      g.push_back({tri[1], b, a});
      g.push_back({tri[2], c, b});
      g.push_back({a, b, c});
    }
    f = std::move(g);
  }
  for (auto& p : v) p *= R;
  VesselMeshData d = from_lists(v, f);
  orient_convex(d, Vector3d::Zero());
  return d;
}

// Closed tube along z from 0 to L: n-gon of circumradius a, m segments along z, fan caps.
VesselMeshData capped_tube(double a, double L, int n, int m) {
  std::vector<Vector3d> v;
  std::vector<Eigen::Vector3i> f;
  for (int j = 0; j <= m; ++j)
    for (int i = 0; i < n; ++i)
      v.emplace_back(a * std::cos(2 * kPi * i / n), a * std::sin(2 * kPi * i / n), L * j / m);
  const int c0 = static_cast<int>(v.size());
  v.emplace_back(0, 0, 0);
  v.emplace_back(0, 0, L);
  const auto id = [n](int i, int j) { return j * n + (i % n); };
  for (int j = 0; j < m; ++j)
    for (int i = 0; i < n; ++i) {
      f.push_back({id(i, j), id(i + 1, j), id(i + 1, j + 1)});
      f.push_back({id(i, j), id(i + 1, j + 1), id(i, j + 1)});
    }
  for (int i = 0; i < n; ++i) {
    f.push_back({c0, id(i, 0), id(i + 1, 0)});
    f.push_back({c0 + 1, id(i, m), id(i + 1, m)});
  }
  VesselMeshData d = from_lists(v, f);
  orient_convex(d, Vector3d(0, 0, L / 2));
  return d;
}

// Axis-aligned box [-e, e], 12 triangles.
VesselMeshData box_mesh(const Vector3d& e) {
  std::vector<Vector3d> v;
  for (int k = 0; k < 8; ++k) v.emplace_back(k & 1 ? e.x() : -e.x(), k & 2 ? e.y() : -e.y(), k & 4 ? e.z() : -e.z());
  std::vector<Eigen::Vector3i> f = {{0, 1, 3}, {0, 3, 2}, {4, 5, 7}, {4, 7, 6}, {0, 1, 5}, {0, 5, 4},
                                    {2, 3, 7}, {2, 7, 6}, {0, 2, 6}, {0, 6, 4}, {1, 3, 7}, {1, 7, 5}};
  VesselMeshData d = from_lists(v, f);
  orient_convex(d, Vector3d::Zero());
  return d;
}

// Hausdorff gap between the icosphere and its sphere: R minus the smallest face-plane distance.
double sphere_facet_error(const VesselMeshData& d, double R) {
  double dmin = R;
  for (Eigen::Index f = 0; f < d.faces.rows(); ++f) {
    const Vector3d a = d.vertices.row(d.faces(f, 0)), b = d.vertices.row(d.faces(f, 1)),
                   c = d.vertices.row(d.faces(f, 2));
    dmin = std::min(dmin, std::abs((b - a).cross(c - a).normalized().dot(a)));
  }
  return R - dmin;
}

// Largest angle between the normals of two faces sharing a vertex (facet term of SDF bounds).
double max_vertex_normal_spread(const VesselMesh& mesh) {
  const auto& F = mesh.data().faces;
  std::vector<std::vector<int>> around(static_cast<std::size_t>(mesh.num_vertices()));
  for (Eigen::Index f = 0; f < F.rows(); ++f)
    for (int k = 0; k < 3; ++k) around[static_cast<std::size_t>(F(f, k))].push_back(static_cast<int>(f));
  double spread = 0.0;
  for (const auto& fs : around)
    for (int a : fs)
      for (int b : fs)
        spread = std::max(spread, std::acos(std::clamp(mesh.face_normal(a).dot(mesh.face_normal(b)), -1.0, 1.0)));
  return spread;
}

double analytic_box_sdf(const Vector3d& p, const Vector3d& e) {  // > 0 inside
  const Vector3d q = p.cwiseAbs() - e;
  const double outside = q.cwiseMax(0.0).norm();
  return outside > 0.0 ? -outside : -q.maxCoeff();
}

double analytic_cylinder_sdf(const Vector3d& p, double a, double L) {  // > 0 inside
  const double rho = std::hypot(p.x(), p.y());
  const double dr = rho - a, dz = std::max(-p.z(), p.z() - L);
  if (dr <= 0.0 && dz <= 0.0) return std::min(-dr, -dz);
  return -std::hypot(std::max(dr, 0.0), std::max(dz, 0.0));
}

void expect_throws_with(const VesselMeshData& d, const std::string& needle) {
  try {
    VesselMesh mesh(d);
    FAIL() << "expected std::invalid_argument mentioning '" << needle << "'";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
  }
}

Vector3d uniform_in_box(std::mt19937& rng, const Vector3d& lo, const Vector3d& hi) {
  std::uniform_real_distribution<double> u(0.0, 1.0);
  return lo + Vector3d(u(rng), u(rng), u(rng)).cwiseProduct(hi - lo);
}

// ---------------------------------------------------------------------------------------------
TEST(VesselMesh, AcceptsClosedMeshesAndReportsVolume) {
  const double R = 5e-3;
  VesselMesh sphere(icosphere(R, 3));
  EXPECT_FALSE(sphere.orientation_flipped());
  EXPECT_EQ(sphere.num_faces(), 20 * 64);
  EXPECT_NEAR(sphere.volume(), 4.0 / 3.0 * kPi * R * R * R, 0.02 * 4.0 / 3.0 * kPi * R * R * R);  // polygonal: 0.9% less
  EXPECT_LT(sphere.volume(), 4.0 / 3.0 * kPi * R * R * R);
  VesselMesh box(box_mesh(Vector3d(1e-3, 2e-3, 3e-3)));
  EXPECT_NEAR(box.volume(), 48e-9, 1e-20);
  EXPECT_NEAR(box.area(), 2 * (8e-6 + 12e-6 + 24e-6), 1e-18);
}

TEST(VesselMesh, RejectsOpenMesh) {
  VesselMeshData d = icosphere(5e-3, 2);
  VesselMeshData open;
  open.vertices = d.vertices;
  open.faces = d.faces.topRows(d.faces.rows() - 1);  // remove the last face: 3 boundary edges
  expect_throws_with(open, "not watertight: 3 boundary edges");
}

TEST(VesselMesh, RejectsNonFiniteVertex) {
  VesselMeshData d = icosphere(5e-3, 1);
  d.vertices(3, 1) = std::numeric_limits<double>::quiet_NaN();
  expect_throws_with(d, "non-finite");
  d.vertices(3, 1) = std::numeric_limits<double>::infinity();
  expect_throws_with(d, "non-finite");
}

TEST(VesselMesh, RejectsIndexOutOfRange) {
  VesselMeshData d = icosphere(5e-3, 1);
  d.faces(2, 1) = static_cast<int>(d.vertices.rows());
  expect_throws_with(d, "out of range");
  d.faces(2, 1) = -1;
  expect_throws_with(d, "out of range");
}

TEST(VesselMesh, RejectsDegenerateFaces) {
  VesselMeshData d = icosphere(5e-3, 1);
  d.faces(0, 2) = d.faces(0, 1);  // repeated index
  expect_throws_with(d, "degenerate");
  VesselMeshData e = icosphere(5e-3, 1);  // collinear corners: move vertex 2 of face 0 onto its edge
  const Vector3d a = e.vertices.row(e.faces(0, 0)), b = e.vertices.row(e.faces(0, 1));
  e.vertices.row(e.faces(0, 2)) = (0.5 * (a + b)).transpose();
  expect_throws_with(e, "degenerate");
}

TEST(VesselMesh, RejectsNonManifoldAndInconsistentOrientation) {
  VesselMeshData e = icosphere(5e-3, 1);
  std::swap(e.faces(0, 1), e.faces(0, 2));  // one face flipped against its neighbours
  expect_throws_with(e, "not consistently oriented: 3 edges");
  // Simplest non-manifold case: one face duplicated (its edges are then used by three faces).
  VesselMeshData g = icosphere(5e-3, 1);
  g.faces.conservativeResize(g.faces.rows() + 1, 3);
  g.faces.row(g.faces.rows() - 1) = g.faces.row(0);
  expect_throws_with(g, "not manifold");
}

TEST(VesselMesh, InwardOrientationIsFlipped) {
  const double R = 5e-3;
  VesselMeshData d = icosphere(R, 2);
  VesselMeshData inward = d;
  inward.faces.col(1).swap(inward.faces.col(2));
  VesselMesh flipped(inward), reference(d);
  EXPECT_TRUE(flipped.orientation_flipped());
  EXPECT_NEAR(flipped.volume(), reference.volume(), 1e-20);
  std::mt19937 rng(7);
  for (int i = 0; i < 200; ++i) {
    const Vector3d p = uniform_in_box(rng, Vector3d::Constant(-1.5 * R), Vector3d::Constant(1.5 * R));
    EXPECT_NEAR(flipped.signed_distance(p).value, reference.signed_distance(p).value, 1e-15);
  }
  EXPECT_GT(flipped.signed_distance(Vector3d::Zero()).value, 0.0);
}

TEST(VesselMesh, ClosestPointOnTriangleRegions) {
  const Vector3d a(0, 0, 0), b(1, 0, 0), c(0, 1, 0);
  EXPECT_EQ(closest_point_on_triangle({0.2, 0.2, 1}, a, b, c).feature, TriangleFeature::kFace);
  EXPECT_EQ(closest_point_on_triangle({-1, -1, 0}, a, b, c).feature, TriangleFeature::kVertex0);
  EXPECT_EQ(closest_point_on_triangle({2, -0.5, 0}, a, b, c).feature, TriangleFeature::kVertex1);
  EXPECT_EQ(closest_point_on_triangle({-0.2, 3, 0}, a, b, c).feature, TriangleFeature::kVertex2);
  EXPECT_EQ(closest_point_on_triangle({0.5, -1, 0}, a, b, c).feature, TriangleFeature::kEdge01);
  EXPECT_EQ(closest_point_on_triangle({1, 1, 0.3}, a, b, c).feature, TriangleFeature::kEdge12);
  EXPECT_EQ(closest_point_on_triangle({-1, 0.5, 0}, a, b, c).feature, TriangleFeature::kEdge20);
  const TriangleClosest e = closest_point_on_triangle({1, 1, 0}, a, b, c);
  EXPECT_NEAR((e.point - Vector3d(0.5, 0.5, 0)).norm(), 0.0, 1e-15);
  EXPECT_NEAR(e.squared_distance, 0.5, 1e-15);
}

// FCL picks the face; its distance must equal brute force over all faces, also for points on the
// wall (vertex, edge midpoint, face centroid), which take the collision pre-check branch.
TEST(VesselMesh, FclClosestMatchesBruteForce) {
  const double R = 5e-3;
  VesselMesh mesh(icosphere(R, 3));
  const auto& d = mesh.data();
  const auto brute = [&](const Vector3d& p) {
    double best = std::numeric_limits<double>::infinity();
    for (Eigen::Index f = 0; f < d.faces.rows(); ++f)
      best = std::min(best, closest_point_on_triangle(p, d.vertices.row(d.faces(f, 0)), d.vertices.row(d.faces(f, 1)),
                                                      d.vertices.row(d.faces(f, 2)))
                                .squared_distance);
    return std::sqrt(best);
  };
  std::mt19937 rng(1);
  for (int i = 0; i < 500; ++i) {
    const Vector3d p = uniform_in_box(rng, Vector3d::Constant(-2 * R), Vector3d::Constant(2 * R));
    const MeshClosest c = mesh.closest(p);
    ASSERT_GE(c.face, 0);
    EXPECT_NEAR(c.distance, brute(p), 1e-15) << "point " << p.transpose();
    EXPECT_NEAR((c.point - p).norm(), c.distance, 1e-15);
  }
  for (int f = 0; f < 50; ++f) {
    const Vector3d a = d.vertices.row(d.faces(f, 0)), b = d.vertices.row(d.faces(f, 1)), c = d.vertices.row(d.faces(f, 2));
    for (const Vector3d& p : {a, Vector3d(0.5 * (a + b)), Vector3d((a + b + c) / 3.0)}) {
      const MeshClosest q = mesh.closest(p);
      EXPECT_LT(q.distance, 1e-18);
      EXPECT_NEAR(mesh.signed_distance(p).value, 0.0, 1e-18);
      EXPECT_NEAR(mesh.signed_distance(p).gradient.norm(), 1.0, 1e-12);
    }
  }
}

// Signed distance of the icosphere vs the sphere: |phi_mesh - (R - |p|)| <= eps, eps = the
// Hausdorff gap between both surfaces (computed); signs agree wherever |R - |p|| > eps.
TEST(VesselMesh, SphereSignedDistanceMatchesAnalytic) {
  const double R = 5e-3;
  const VesselMeshData d = icosphere(R, 4);
  const double eps = sphere_facet_error(d, R);  // ~3.8 um for 5120 faces
  VesselMesh mesh(d);
  std::mt19937 rng(2);
  int inside = 0, checked = 0;
  for (int i = 0; i < 3000; ++i) {
    const Vector3d p = uniform_in_box(rng, Vector3d::Constant(-1.6 * R), Vector3d::Constant(1.6 * R));
    const double exact = R - p.norm();
    const DistanceSample s = mesh.signed_distance(p);
    EXPECT_NEAR(s.value, exact, eps + 1e-15);
    EXPECT_NEAR(s.gradient.norm(), 1.0, 1e-12);
    if (std::abs(exact) > eps) {
      ++checked;
      EXPECT_EQ(s.value > 0.0, exact > 0.0) << p.transpose();
      EXPECT_EQ(mesh.contains(p), exact > 0.0);
      inside += exact > 0.0;
      // The gradient points radially (inward) up to the facet tilt.
      EXPECT_GT(s.gradient.dot(-p.normalized()), 0.98);
    }
  }
  EXPECT_GT(inside, 300);  // sphere / box volume = 12.8%
  EXPECT_GT(checked, 2900);
}

// A 12-triangle box: sharp edges and corners exercise the edge/vertex pseudo-normals; the mesh is
// the box itself, so the distance is exact to rounding.
TEST(VesselMesh, BoxSignedDistanceIsExactIncludingEdgesAndCorners) {
  const Vector3d e(2e-3, 3e-3, 4e-3);
  VesselMesh mesh(box_mesh(e));
  std::mt19937 rng(3);
  for (int i = 0; i < 3000; ++i) {
    const Vector3d p = uniform_in_box(rng, -2.0 * e, 2.0 * e);
    const double exact = analytic_box_sdf(p, e);
    const DistanceSample s = mesh.signed_distance(p);
    EXPECT_NEAR(s.value, exact, 1e-15) << p.transpose();
    if (std::abs(exact) > 1e-12) {
      EXPECT_EQ(s.value > 0.0, exact > 0.0);
    }
  }
  // Points diagonally off each corner and edge (closest feature = vertex / edge) are outside.
  for (int k = 0; k < 8; ++k) {
    const Vector3d s(k & 1 ? 1 : -1, k & 2 ? 1 : -1, k & 4 ? 1 : -1);
    EXPECT_NEAR(mesh.signed_distance(e.cwiseProduct(s) + 1e-4 * s).value, -1e-4 * std::sqrt(3.0), 1e-15);
    EXPECT_NEAR(mesh.signed_distance(e.cwiseProduct(s) - 1e-4 * s).value, 1e-4, 1e-15);
    const Vector3d edge_point(0.0, s.y() * (e.y() + 1e-4), s.z() * (e.z() + 1e-4));
    EXPECT_NEAR(mesh.signed_distance(edge_point).value, -1e-4 * std::sqrt(2.0), 1e-15);
  }
}

// Far outside, in random directions from 10 cm to 1e150 m: the exact queries stay outside and match the
// analytic distance (a corner's, off every axis) on both sides of the far path's threshold (1e9
// diagonals, ~1e7 m here) and through the distances where FCL's own face choice fails (~1e12 m and up).
TEST(VesselMesh, FarPointsAreOutsideAtTheAnalyticDistance) {
  const Vector3d e(2e-3, 3e-3, 4e-3);
  auto mesh = std::make_shared<const VesselMesh>(box_mesh(e));
  SdfOptions o;
  o.lazy = true;
  const VesselSdf sdf(mesh, o);
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> u(-1.0, 1.0), exponent(-1.0, 150.0);
  for (int i = 0; i < 2000; ++i) {
    const Vector3d p = std::pow(10.0, exponent(rng)) * Vector3d(u(rng), u(rng), u(rng)).normalized();
    const double exact = analytic_box_sdf(p, e);
    ASSERT_LT(exact, 0.0);
    for (const DistanceSample& s : {mesh->signed_distance(p), sdf.exact(p)}) {
      ASSERT_NEAR(s.value / exact, 1.0, 1e-14) << p.transpose();
      ASSERT_NEAR(s.gradient.norm(), 1.0, 1e-12) << p.transpose();
      ASSERT_LT(s.gradient.dot(p), 0.0) << p.transpose();  // back towards the box
    }
    const MeshClosest c = mesh->closest(p);
    ASSERT_NEAR(c.distance / -exact, 1.0, 1e-14) << p.transpose();
    ASSERT_GE(c.face, 0);
    ASSERT_LT(c.face, mesh->num_faces());
    ASSERT_FALSE(mesh->contains(p));
  }
  // Beyond the range of a squared distance, and of the distance itself (clamped to the largest double).
  const double big = std::numeric_limits<double>::max();
  EXPECT_NEAR(mesh->signed_distance(Vector3d(1e300, 0.0, 0.0)).value / -1e300, 1.0, 1e-15);
  EXPECT_EQ(mesh->signed_distance(Vector3d(big, -big, big)).value, -big);
  EXPECT_TRUE(mesh->signed_distance(Vector3d(big, -big, big)).gradient.allFinite());
}

// Capped tube (radius 1-5 mm): analytic cylinder within the polygon's sagitta a(1 - cos(pi/n)).
TEST(VesselMesh, TubeSignedDistanceMatchesAnalytic) {
  for (double a : {1e-3, 5e-3}) {
    const double L = 20e-3;
    const int n = 48;
    VesselMesh mesh(capped_tube(a, L, n, 20));
    const double sagitta = a * (1.0 - std::cos(kPi / n));
    std::mt19937 rng(4);
    for (int i = 0; i < 2000; ++i) {
      const Vector3d p = uniform_in_box(rng, Vector3d(-2 * a, -2 * a, -0.2 * L), Vector3d(2 * a, 2 * a, 1.2 * L));
      const double exact = analytic_cylinder_sdf(p, a, L);
      const double phi = mesh.signed_distance(p).value;
      EXPECT_NEAR(phi, exact, sagitta + 1e-15) << "a=" << a << " p=" << p.transpose();
      if (std::abs(exact) > sagitta) {
        EXPECT_EQ(phi > 0.0, exact > 0.0);
      }
    }
  }
}

// ---------------------------------------------------------------------------------------------
// SDF vs exact path. Error bounds (trilinear interpolation of phi on a cell of edge h):
// writing phi(c) = phi(p) + grad(p).(c - p) + r(c) with |r(c)| <= D |c - p|, where D bounds the
// variation of grad(phi) over the cell, and using that trilinear weights reproduce linear
// functions: |value error| <= D * sum_c w_c |c - p| <= D * sqrt(3) h / 2. Each derivative of the
// interpolant is an average of edge difference quotients, i.e. of grad(phi) at points of the cell:
// |gradient error| <= sqrt(3) D. For the polygonal sphere D <= sqrt(3) h * kappa + spread, kappa
// = 1 / (R - band - sqrt(3) h) the largest level-set curvature met in a band cell, spread = the
// largest angle between normals of faces around one vertex (facet term).
struct SdfBounds {
  double value, gradient;
};
SdfBounds sphere_sdf_bounds(const VesselMesh& mesh, double R, const SdfOptions& o) {
  const double h = o.spacing, diag = std::sqrt(3.0) * h;
  const double D = diag / (R - o.band - diag) + max_vertex_normal_spread(mesh);
  return {D * diag / 2.0 + 1e-9 /* float storage */, std::sqrt(3.0) * D + 1e-4};
}

TEST(VesselSdf, SphereFieldMatchesExactPathInBand) {
  const double R = 5e-3;
  auto mesh = std::make_shared<const VesselMesh>(icosphere(R, 5));  // 20480 faces
  SdfOptions o;  // h = 0.25 mm, band = 2 mm
  const VesselSdf sdf(mesh, o);
  const SdfBounds bound = sphere_sdf_bounds(*mesh, R, o);
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  double max_value_err = 0.0, max_grad_err = 0.0, max_norm_dev = 0.0;
  for (int i = 0; i < 4000; ++i) {
    const Vector3d dir = Vector3d(u(rng), u(rng), u(rng)).normalized();
    // Through the band, both sides (1% margin > facet gap); the outside band is the thinner one.
    const double w = u(rng);
    const double phi_target = 0.99 * (w >= 0.0 ? o.band : o.band_outside) * w;
    const Vector3d p = (R - phi_target) * dir;
    const DistanceSample exact = mesh->signed_distance(p);
    const DistanceSample fast = sdf.sample(p);
    ASSERT_TRUE(fast.in_band) << p.transpose();
    max_value_err = std::max(max_value_err, std::abs(fast.value - exact.value));
    max_grad_err = std::max(max_grad_err, (fast.gradient - exact.gradient).norm());
    max_norm_dev = std::max(max_norm_dev, std::abs(fast.gradient.norm() - 1.0));
  }
  // Bounds are ~50 um and ~0.4 for this mesh; observed errors are far smaller (~4 um, ~0.06),
  // so also hold the observed behaviour to tighter, stated limits: value error below 10 um
  // (4% of h), gradient within 0.1 of the exact unit normal, |gradient| within 0.05 of 1.
  EXPECT_LT(max_value_err, bound.value);
  EXPECT_LT(max_grad_err, bound.gradient);
  EXPECT_LT(max_value_err, 10e-6);
  EXPECT_LT(max_grad_err, 0.1);
  EXPECT_LT(max_norm_dev, 0.05);
  RecordProperty("max_value_error_m", std::to_string(max_value_err));
  RecordProperty("max_gradient_error", std::to_string(max_grad_err));
}

// At grid nodes the field stores exact values: the build's own AABB tree and the FCL path agree.
TEST(VesselSdf, NodesHoldExactSignedDistance) {
  auto mesh = std::make_shared<const VesselMesh>(capped_tube(3e-3, 15e-3, 40, 15));
  const VesselSdf sdf(mesh);
  std::mt19937 rng(6);
  const Eigen::Vector3i n = sdf.node_counts();
  int checked = 0;
  for (int i = 0; i < 4000 && checked < 1000; ++i) {
    const Eigen::Vector3i k(std::uniform_int_distribution<int>(0, n.x() - 2)(rng),
                            std::uniform_int_distribution<int>(0, n.y() - 2)(rng),
                            std::uniform_int_distribution<int>(0, n.z() - 2)(rng));
    const Vector3d p = sdf.origin() + sdf.spacing() * k.cast<double>();
    const DistanceSample fast = sdf.sample(p);
    if (!fast.in_band) continue;
    ++checked;
    const double exact = mesh->signed_distance(p).value;
    EXPECT_NEAR(fast.value, exact, 1e-9 + 1e-6 * std::abs(exact)) << p.transpose();  // float storage
  }
  EXPECT_GT(checked, 500);
}

// Every point within the band is covered; far points carry the right sign; outside the grid and
// NaN are "far outside".
TEST(VesselSdf, FarRegionsAndCoverage) {
  const double R = 5e-3;
  auto mesh = std::make_shared<const VesselMesh>(icosphere(R, 4));
  const VesselSdf sdf(mesh);
  const DistanceSample centre = sdf.sample(Vector3d::Zero());  // depth 5 mm > band 2 mm
  EXPECT_FALSE(centre.in_band);
  EXPECT_EQ(centre.value, VesselSdf::kFarValue);
  EXPECT_EQ(centre.gradient, Vector3d::Zero());
  // A brick is allocated only if its centre is within band + half a brick diagonal of the wall,
  // so a point farther than band + a brick diagonal (5.5 mm) is "far"; this one is inside the grid.
  const Vector3d corner = Vector3d::Constant(6.8e-3);
  EXPECT_FALSE(sdf.sample(corner).in_band);
  EXPECT_EQ(sdf.sample(corner).value, -VesselSdf::kFarValue);
  EXPECT_EQ(sdf.sample(Vector3d(0, 0, 1.0)).value, -VesselSdf::kFarValue);  // outside the grid
  EXPECT_EQ(sdf.sample(Vector3d(std::nan(""), 0, 0)).value, -VesselSdf::kFarValue);
  std::mt19937 rng(8);
  for (int i = 0; i < 3000; ++i) {
    const Vector3d p = uniform_in_box(rng, Vector3d::Constant(-2 * R), Vector3d::Constant(2 * R));
    const double exact = mesh->signed_distance(p).value;
    const DistanceSample s = sdf.sample(p);
    if (exact < sdf.band() && exact > -sdf.band_outside()) {
      EXPECT_TRUE(s.in_band) << p.transpose();
    }
    if (!s.in_band) {
      EXPECT_EQ(s.value > 0.0, exact > 0.0);
      EXPECT_TRUE(exact >= sdf.band() || exact <= -sdf.band_outside()) << exact;
    }
    if (s.in_band && std::abs(exact) > 1e-5) {
      EXPECT_EQ(s.value > 0.0, exact > 0.0);
    }
  }
  EXPECT_GT(sdf.stats().bricks_allocated, 0);
  EXPECT_LT(sdf.stats().bricks_allocated, sdf.stats().bricks_total);
  EXPECT_GT(sdf.stats().memory_bytes, 0u);
}

// Thin tube (radius 1 mm < band): the whole lumen is in band. Away from the centre line, where
// the field has a kink, the sphere-type bound applies with kappa = 1/(a - diag) for the wall.
TEST(VesselSdf, ThinTubeAndBoxSigns) {
  const double a = 1e-3;
  auto tube = std::make_shared<const VesselMesh>(capped_tube(a, 10e-3, 64, 10));
  SdfOptions o;
  o.spacing = 1e-4;  // keep h <= r_wire / 2 in 1 mm vessels
  o.band_outside = o.band;  // the sampled box reaches 1.8 mm outside the wall
  const VesselSdf sdf(tube, o);
  std::mt19937 rng(9);
  double max_err = 0.0;
  for (int i = 0; i < 3000; ++i) {
    const Vector3d p = uniform_in_box(rng, Vector3d(-2 * a, -2 * a, -1e-3), Vector3d(2 * a, 2 * a, 11e-3));
    const DistanceSample exact = tube->signed_distance(p);
    const DistanceSample s = sdf.sample(p);
    ASSERT_TRUE(s.in_band);
    if (std::abs(exact.value) > 2e-5) {
      EXPECT_EQ(s.value > 0.0, exact.value > 0.0) << p.transpose();
    }
    const double rho = std::hypot(p.x(), p.y());
    if (rho > 0.5 * a && p.z() > 0.6 * a && p.z() < 10e-3 - 0.6 * a) max_err = std::max(max_err, std::abs(s.value - exact.value));
  }
  EXPECT_LT(max_err, 5e-6);  // h = 0.1 mm, wall curvature 1/mm: bound ~ (sqrt3 h / (a/2 - sqrt3 h) + facet) * sqrt3 h / 2

  const Vector3d e(2e-3, 3e-3, 4e-3);
  auto box = std::make_shared<const VesselMesh>(box_mesh(e));
  const VesselSdf box_sdf(box);
  for (int i = 0; i < 3000; ++i) {
    const Vector3d p = uniform_in_box(rng, -1.5 * e, 1.5 * e);
    const double exact = analytic_box_sdf(p, e);
    const DistanceSample s = box_sdf.sample(p);
    if (exact < box_sdf.band() && exact > -box_sdf.band_outside()) {
      EXPECT_TRUE(s.in_band);
    }
    // Creases of the box field (bisector planes inside, rounded edges outside) give O(h) errors
    // within a cell of them; sign errors can only occur within one cell diagonal of the wall.
    if (std::abs(exact) > std::sqrt(3.0) * box_sdf.spacing()) {
      EXPECT_EQ(s.value > 0.0, exact > 0.0) << p.transpose();
    }
  }
}

// The hierarchical build (block culling, candidate lists, copied face layers, released bricks)
// must give the exact signed distance at every node it keeps, on both sides of an asymmetric
// band, and mark everything beyond it as far with the right sign. Random nodes of a bent,
// faceted tube (edges and vertices closest, both wall sides within the band) against FCL.
TEST(VesselSdf, AsymmetricBandNodesAreExactAndFarIsFar) {
  VesselMeshData d = capped_tube(2e-3, 12e-3, 24, 12);
  for (Eigen::Index i = 0; i < d.vertices.rows(); ++i) {  // bend it so no grid axis is special
    const double z = d.vertices(i, 2);
    d.vertices(i, 0) += 0.02 * z + 30.0 * z * z;
  }
  auto mesh = std::make_shared<const VesselMesh>(d);
  SdfOptions o;
  o.spacing = 2e-4;
  o.band = 1.5e-3;
  o.band_outside = 0.5e-3;
  const VesselSdf sdf(mesh, o);
  EXPECT_EQ(sdf.band(), o.band);
  EXPECT_EQ(sdf.band_outside(), o.band_outside);
  std::mt19937 rng(11);
  const Eigen::Vector3i n = sdf.node_counts();
  int exact_nodes = 0, far_nodes = 0;
  for (int it = 0; it < 20000; ++it) {
    const Eigen::Vector3i k(std::uniform_int_distribution<int>(0, n.x() - 2)(rng),
                            std::uniform_int_distribution<int>(0, n.y() - 2)(rng),
                            std::uniform_int_distribution<int>(0, n.z() - 2)(rng));
    const Vector3d p = sdf.origin() + sdf.spacing() * k.cast<double>();
    const double exact = mesh->signed_distance(p).value;
    const DistanceSample s = sdf.sample(p);  // at a node the interpolant is the node value
    if (s.in_band) {
      ++exact_nodes;
      EXPECT_NEAR(s.value, exact, 1e-9 + 1e-6 * std::abs(exact)) << p.transpose();
    } else {
      ++far_nodes;
      EXPECT_EQ(s.value > 0.0, exact > 0.0) << p.transpose();
      EXPECT_TRUE(exact >= o.band || exact <= -o.band_outside) << exact;
    }
    // A node in the band: its cell's corners are within a cell diagonal of it, so all exact.
    if (exact < o.band && exact > -o.band_outside) {
      EXPECT_TRUE(s.in_band) << exact;
    }
  }
  EXPECT_GT(exact_nodes, 2000);
  EXPECT_GT(far_nodes, 2000);
}

// The result does not depend on the number of build threads.
TEST(VesselSdf, ThreadCountDoesNotChangeTheField) {
  auto mesh = std::make_shared<const VesselMesh>(icosphere(4e-3, 4));
  SdfOptions o1, o3;
  o1.threads = 1;
  o3.threads = 3;
  const VesselSdf a(mesh, o1), b(mesh, o3);
  EXPECT_EQ(a.stats().bricks_allocated, b.stats().bricks_allocated);
  EXPECT_EQ(a.stats().nodes_exact, b.stats().nodes_exact);
  std::mt19937 rng(12);
  for (int i = 0; i < 5000; ++i) {
    const Vector3d p = uniform_in_box(rng, Vector3d::Constant(-7e-3), Vector3d::Constant(7e-3));
    const DistanceSample sa = a.sample(p), sb = b.sample(p);
    ASSERT_EQ(sa.in_band, sb.in_band);
    EXPECT_NEAR(sa.value, sb.value, 1e-12);
  }
}

// A lazy field builds a block (an eighth of a brick) on its first read and holds only the blocks
// read; its values are the eager build's up to float rounding where faces tie for the nearest
// (nearly always the same bits), and they do not depend on the order of the reads, bit for bit.
TEST(VesselSdf, LazyFieldEqualsEagerAndIgnoresReadOrder) {
  auto mesh = std::make_shared<const VesselMesh>(icosphere(4e-3, 4));
  SdfOptions lazy_o;
  lazy_o.lazy = true;
  const VesselSdf eager(mesh), lazy(mesh, lazy_o), reversed(mesh, lazy_o);
  EXPECT_TRUE(lazy.lazy());
  EXPECT_FALSE(eager.lazy());
  EXPECT_EQ(lazy.stats().bricks_allocated, 0);
  EXPECT_EQ(lazy.stats().blocks_built, 0);
  EXPECT_EQ(lazy.stats().bricks_band, eager.stats().bricks_band);
  // A few points first: only their blocks are built.
  std::mt19937 rng(5);
  for (int i = 0; i < 3; ++i) {
    const Vector3d p = 4e-3 * Vector3d(1.0, 0.1 * i, 0.0).normalized();
    lazy.sample(p);
  }
  EXPECT_GE(lazy.stats().blocks_built, 1);
  EXPECT_LE(lazy.stats().blocks_built, 3);
  EXPECT_LE(lazy.stats().bricks_allocated, lazy.stats().blocks_built);
  EXPECT_LT(lazy.stats().memory_bytes, eager.stats().memory_bytes);
  std::vector<Vector3d> pts;
  for (int i = 0; i < 20000; ++i) pts.push_back(uniform_in_box(rng, Vector3d::Constant(-7e-3), Vector3d::Constant(7e-3)));
  // Points on either side of the blocks' shared node layers, where a cell changes block.
  for (int i = 0; i < 2000; ++i) {
    const Vector3d p = (4e-3 + 1e-3 * (i % 7 - 3) / 3.0) * Vector3d(std::cos(0.01 * i), std::sin(0.01 * i), 0.3).normalized();
    const double h = lazy.spacing();
    for (double dx : {-0.01, 0.01}) {
      Vector3d q = p;
      q.x() = lazy.origin().x() + h * (4.0 * std::round((p.x() - lazy.origin().x()) / (4.0 * h)) + dx);
      pts.push_back(q);
    }
  }
  int same_bits = 0;
  for (std::size_t i = 0; i < pts.size(); ++i) {
    const DistanceSample se = eager.sample(pts[i]), sl = lazy.sample(pts[i]);
    ASSERT_EQ(se.in_band, sl.in_band) << "point " << i;
    ASSERT_NEAR(se.value, sl.value, 1e-9) << "point " << i;  // a few float ulps of a 1 mm distance
    ASSERT_NEAR((se.gradient - sl.gradient).norm(), 0.0, 1e-5) << "point " << i;
    same_bits += se.value == sl.value && se.gradient == sl.gradient;
  }
  EXPECT_GE(same_bits, static_cast<int>(0.999 * static_cast<double>(pts.size())));
  for (std::size_t k = pts.size(); k-- > 0;) {
    const DistanceSample a = lazy.sample(pts[k]), b = reversed.sample(pts[k]);
    ASSERT_EQ(a.in_band, b.in_band) << "point " << k;
    ASSERT_EQ(a.value, b.value) << "point " << k;
    ASSERT_EQ(a.gradient, b.gradient) << "point " << k;
  }
  // Every band brick read (allocated ones hold values; all-clamped ones are kept by a lazy field).
  const SdfStats st = lazy.stats();
  EXPECT_GE(st.bricks_allocated, eager.stats().bricks_allocated);
  EXPECT_LE(st.bricks_allocated, st.bricks_band);
  EXPECT_GT(st.blocks_built, st.bricks_allocated);
  EXPECT_LE(st.blocks_built, 8 * st.bricks_allocated);
  EXPECT_EQ(st.blocks_built, reversed.stats().blocks_built);
  EXPECT_GT(st.lazy_build_seconds, 0.0);
}

// Concurrent first reads (simulations stepping in threads share one field) build each block
// once and see only finished blocks: the values of a field read by one thread, bit for bit.
TEST(VesselSdf, LazyFieldConcurrentReaders) {
  auto mesh = std::make_shared<const VesselMesh>(icosphere(4e-3, 4));
  SdfOptions lazy_o;
  lazy_o.lazy = true;
  const VesselSdf single(mesh, lazy_o), lazy(mesh, lazy_o);
  std::vector<Vector3d> pts;
  std::mt19937 rng(9);
  for (int i = 0; i < 20000; ++i) pts.push_back(uniform_in_box(rng, Vector3d::Constant(-6e-3), Vector3d::Constant(6e-3)));
  std::vector<DistanceSample> want;
  for (const Vector3d& p : pts) want.push_back(single.sample(p));
  std::vector<int> mismatches(4, 0);
  std::vector<std::thread> threads;
  for (int t = 0; t < 4; ++t)
    threads.emplace_back([&, t]() {
      // Each thread walks the points in its own order.
      for (std::size_t k = 0; k < pts.size(); ++k) {
        const std::size_t i = (k * (2 * t + 1) + 97 * t) % pts.size();
        const DistanceSample s = lazy.sample(pts[i]);
        if (s.in_band != want[i].in_band || s.value != want[i].value || s.gradient != want[i].gradient)
          ++mismatches[static_cast<std::size_t>(t)];
      }
    });
  for (auto& th : threads) th.join();
  for (int t = 0; t < 4; ++t) EXPECT_EQ(mismatches[static_cast<std::size_t>(t)], 0) << "thread " << t;
  EXPECT_EQ(lazy.stats().blocks_built, single.stats().blocks_built);
  EXPECT_LE(lazy.stats().bricks_allocated, lazy.stats().bricks_band);
}

// The tree-based exact query (the contact's fallback beyond the band) agrees with the FCL path.
TEST(VesselSdf, TreeExactQueryMatchesFcl) {
  auto mesh = std::make_shared<const VesselMesh>(capped_tube(2e-3, 12e-3, 24, 12));
  for (bool lazy : {false, true}) {
    SdfOptions o;
    o.lazy = lazy;
    const VesselSdf sdf(mesh, o);
    std::mt19937 rng(21);
    for (int i = 0; i < 3000; ++i) {
      const Vector3d p = uniform_in_box(rng, Vector3d(-6e-3, -6e-3, -4e-3), Vector3d(6e-3, 6e-3, 16e-3));
      const DistanceSample a = sdf.exact(p), b = sdf.sample_exact(p);
      ASSERT_NEAR(a.value, b.value, 1e-12) << i;
      ASSERT_NEAR((a.gradient - b.gradient).norm(), 0.0, 1e-9) << i;
      ASSERT_TRUE(a.in_band);
    }
  }
}

TEST(VesselSdf, RejectsBadOptions) {
  auto mesh = std::make_shared<const VesselMesh>(box_mesh(Vector3d::Constant(1e-3)));
  SdfOptions o;
  o.spacing = 0.0;
  EXPECT_THROW(VesselSdf(mesh, o), std::invalid_argument);
  o = SdfOptions{};
  o.band = -1.0;
  EXPECT_THROW(VesselSdf(mesh, o), std::invalid_argument);
  o = SdfOptions{};
  o.band_outside = 0.0;
  EXPECT_THROW(VesselSdf(mesh, o), std::invalid_argument);
  EXPECT_THROW(VesselSdf(nullptr), std::invalid_argument);
  o = SdfOptions{};
  o.spacing = 1e-9;  // 2 mm box at 1 nm: far too many bricks
  EXPECT_THROW(VesselSdf(mesh, o), std::invalid_argument);
  o = SdfOptions{};
  o.spacing = 1.5e-3;  // coarser than the 1 mm outside band
  EXPECT_THROW(VesselSdf(mesh, o), std::invalid_argument);
  o.band_outside = 2e-3;  // both bands 2 mm: 1.5 mm is fine
  EXPECT_NO_THROW(VesselSdf(mesh, o));
}


// The wall's cheap tunnelling test (the Newton line search rejects trials with such points):
// true beyond the outside band of the field (analytic sphere distance), false within it and inside.
TEST(VesselWall, FarOutsideIsBeyondTheOutsideBand) {
  const double R = 5e-3;
  auto mesh = std::make_shared<const VesselMesh>(icosphere(R, 4));
  const auto sdf = std::make_shared<const VesselSdf>(mesh, SdfOptions{});
  const VesselWall wall(sdf, false);
  const double reach = wall.outside_reach();
  EXPECT_DOUBLE_EQ(reach, sdf->band_outside());
  EXPECT_TRUE(std::isinf(PlaneWall(Vector3d::Zero(), Vector3d::UnitZ()).outside_reach()));
  std::mt19937 rng(9);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (int i = 0; i < 500; ++i) {
    const Vector3d dir = Vector3d(u(rng), u(rng), u(rng)).normalized();
    EXPECT_FALSE(wall.far_outside((R - 1e-3) * dir));            // inside
    EXPECT_FALSE(wall.far_outside((R + 0.5 * reach) * dir));     // outside, within the band
    EXPECT_TRUE(wall.far_outside((R + 2.0 * reach + 0.5e-3) * dir));  // beyond band and cell diagonal
    EXPECT_TRUE(wall.far_outside((R + 0.1) * dir));              // off the grid
  }
}

}  // namespace
}  // namespace endoarch
