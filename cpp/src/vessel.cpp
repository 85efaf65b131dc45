// Vessel geometry: mesh validation, pseudo-normals, exact FCL queries, narrow-band SDF build.
#include "endoarch/vessel.hpp"

#include <fcl/geometry/bvh/BVH_model.h>
#include <fcl/geometry/shape/sphere.h>
#include <fcl/math/bv/OBBRSS.h>
#include <fcl/narrowphase/collision.h>
#include <fcl/narrowphase/distance.h>

#include <algorithm>
#include <array>
#include <atomic>
#include <chrono>
#include <cmath>
#include <functional>
#include <limits>
#include <mutex>
#include <sstream>
#include <stdexcept>
#include <string>
#include <thread>
#include <utility>

#include "simd.hpp"

#if defined(__SSE2__)
#include <emmintrin.h>
#endif
#if ENDOARCH_AVX_DISPATCH
#include <immintrin.h>
#endif

namespace endoarch {

using Eigen::Vector3d;

// ---------------------------------------------------------------------------------------------
// Closest point on a triangle by Voronoi regions (vertex, edge, face), as in Ericson,
// "Real-Time Collision Detection" 5.1.5. The region is what the pseudo-normal sign test needs.
TriangleClosest closest_point_on_triangle(const Vector3d& p, const Vector3d& a, const Vector3d& b,
                                          const Vector3d& c) {
  const Vector3d ab = b - a, ac = c - a, ap = p - a;
  const double d1 = ab.dot(ap), d2 = ac.dot(ap);
  if (d1 <= 0.0 && d2 <= 0.0) return {a, ap.squaredNorm(), TriangleFeature::kVertex0};

  const Vector3d bp = p - b;
  const double d3 = ab.dot(bp), d4 = ac.dot(bp);
  if (d3 >= 0.0 && d4 <= d3) return {b, bp.squaredNorm(), TriangleFeature::kVertex1};

  const double vc = d1 * d4 - d3 * d2;
  if (vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0) {
    const Vector3d q = a + (d1 / (d1 - d3)) * ab;
    return {q, (p - q).squaredNorm(), TriangleFeature::kEdge01};
  }

  const Vector3d cp = p - c;
  const double d5 = ab.dot(cp), d6 = ac.dot(cp);
  if (d6 >= 0.0 && d5 <= d6) return {c, cp.squaredNorm(), TriangleFeature::kVertex2};

  const double vb = d5 * d2 - d1 * d6;
  if (vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0) {
    const Vector3d q = a + (d2 / (d2 - d6)) * ac;
    return {q, (p - q).squaredNorm(), TriangleFeature::kEdge20};
  }

  const double va = d3 * d6 - d5 * d4;
  if (va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0) {
    const Vector3d q = b + ((d4 - d3) / ((d4 - d3) + (d5 - d6))) * (c - b);
    return {q, (p - q).squaredNorm(), TriangleFeature::kEdge12};
  }

  const double denom = 1.0 / (va + vb + vc);
  const Vector3d q = a + ab * (vb * denom) + ac * (vc * denom);
  return {q, (p - q).squaredNorm(), TriangleFeature::kFace};
}

// ---------------------------------------------------------------------------------------------
struct VesselMesh::Impl {
  VesselMeshData data;
  bool flipped = false;
  double volume = 0.0, area = 0.0;
  double tiny = 0.0;  // distances below this use the feature normal as gradient
  Eigen::AlignedBox3d bounds;
  std::vector<std::array<Vector3d, 3>> tri;  // triangle corners, face order
  // Per face: outward unit pseudo-normals indexed by TriangleFeature (face, 3 edges, 3 vertices).
  std::vector<std::array<Vector3d, 7>> normals;
  // FCL's hierarchy, built on the first exact query: most of a new mesh's construction time,
  // while the distance field (which has its own tree) serves nearly every contact query.
  mutable std::shared_ptr<fcl::BVHModel<fcl::OBBRSSd>> bvh;
  mutable std::once_flag bvh_once;
  double probe_radius = 0.0;  // radius of the collision pre-check sphere (see closest())

  const fcl::BVHModel<fcl::OBBRSSd>& hierarchy() const {
    std::call_once(bvh_once, [this]() {
      std::vector<fcl::Vector3d> ps(static_cast<std::size_t>(data.vertices.rows()));
      for (Eigen::Index i = 0; i < data.vertices.rows(); ++i) ps[static_cast<std::size_t>(i)] = data.vertices.row(i).transpose();
      std::vector<fcl::Triangle> ts(static_cast<std::size_t>(data.faces.rows()));
      for (Eigen::Index f = 0; f < data.faces.rows(); ++f)
        ts[static_cast<std::size_t>(f)] = fcl::Triangle(static_cast<std::size_t>(data.faces(f, 0)),
                                                        static_cast<std::size_t>(data.faces(f, 1)),
                                                        static_cast<std::size_t>(data.faces(f, 2)));
      auto model = std::make_shared<fcl::BVHModel<fcl::OBBRSSd>>();
      model->beginModel(static_cast<int>(ts.size()), static_cast<int>(ps.size()));
      model->addSubModel(ps, ts);
      model->endModel();
      model->computeLocalAABB();
      bvh = std::move(model);
    });
    return *bvh;
  }
};

namespace {

[[noreturn]] void invalid(const std::string& what) { throw std::invalid_argument("vessel mesh " + what); }

// Checks everything a signed distance needs and orients the faces outward.
void validate_and_orient(VesselMesh::Impl& m) {
  const MeshVertices& V = m.data.vertices;
  MeshFaces& F = m.data.faces;
  const Eigen::Index nv = V.rows(), nf = F.rows();
  if (nv < 4 || nf < 4) {
    std::ostringstream s;
    s << "is empty or too small for a closed surface: " << nv << " vertices, " << nf << " faces";
    invalid(s.str());
  }
  for (Eigen::Index i = 0; i < nv; ++i)
    if (!V.row(i).allFinite()) invalid("has a non-finite vertex coordinate (NaN or inf) at vertex " + std::to_string(i));
  for (Eigen::Index f = 0; f < nf; ++f)
    for (int k = 0; k < 3; ++k)
      if (F(f, k) < 0 || F(f, k) >= nv) {
        std::ostringstream s;
        s << "face " << f << " has vertex index " << F(f, k) << " out of range [0, " << nv << ")";
        invalid(s.str());
      }

  // Degenerate faces: repeated index, or an area that is zero relative to the face's size
  // (sin of the largest angle below 1e-12): their normal is undefined.
  Eigen::Index degenerate = 0, first_degenerate = -1;
  for (Eigen::Index f = 0; f < nf; ++f) {
    const Vector3d a = V.row(F(f, 0)), b = V.row(F(f, 1)), c = V.row(F(f, 2));
    const double l2 = std::max({(b - a).squaredNorm(), (c - b).squaredNorm(), (a - c).squaredNorm()});
    const bool repeated = F(f, 0) == F(f, 1) || F(f, 1) == F(f, 2) || F(f, 2) == F(f, 0);
    if (repeated || !((b - a).cross(c - a).norm() > 1e-12 * l2)) {
      if (degenerate++ == 0) first_degenerate = f;
    }
  }
  if (degenerate > 0) {
    std::ostringstream s;
    s << "has " << degenerate << " degenerate (zero-area) faces, first: face " << first_degenerate;
    invalid(s.str());
  }

  // Edge topology: each undirected edge must be used by exactly two faces, once in each direction.
  // Key = (lo << 32 | hi) with the direction in a separate bit, sorted to group equal edges.
  std::vector<std::pair<std::uint64_t, int>> edges;
  edges.reserve(static_cast<std::size_t>(3 * nf));
  for (Eigen::Index f = 0; f < nf; ++f)
    for (int k = 0; k < 3; ++k) {
      const auto i = static_cast<std::uint64_t>(F(f, k)), j = static_cast<std::uint64_t>(F(f, (k + 1) % 3));
      edges.emplace_back(i < j ? (i << 32 | j) : (j << 32 | i), i < j ? 1 : 0);
    }
  std::sort(edges.begin(), edges.end());
  std::int64_t boundary = 0, nonmanifold = 0, misoriented = 0;
  for (std::size_t s = 0; s < edges.size();) {
    std::size_t e = s;
    while (e < edges.size() && edges[e].first == edges[s].first) ++e;
    const std::size_t count = e - s;
    if (count == 1) ++boundary;
    else if (count > 2) ++nonmanifold;
    else if (edges[s].second == edges[s + 1].second) ++misoriented;
    s = e;
  }
  if (boundary > 0) invalid("is not watertight: " + std::to_string(boundary) + " boundary edges (used by one face)");
  if (nonmanifold > 0) invalid("is not manifold: " + std::to_string(nonmanifold) + " edges shared by more than two faces");
  if (misoriented > 0)
    invalid("is not consistently oriented: " + std::to_string(misoriented) +
            " edges traversed twice in the same direction");

  // Orientation from the enclosed signed volume (divergence theorem), relative to a point near
  // the mesh so the sum does not lose digits far from the origin.
  m.bounds = Eigen::AlignedBox3d(V.row(0).transpose());
  for (Eigen::Index i = 1; i < nv; ++i) m.bounds.extend(V.row(i).transpose());
  const Vector3d o = m.bounds.center();
  double vol6 = 0.0;
  for (Eigen::Index f = 0; f < nf; ++f) {
    const Vector3d a = V.row(F(f, 0)).transpose() - o, b = V.row(F(f, 1)).transpose() - o,
                   c = V.row(F(f, 2)).transpose() - o;
    vol6 += a.dot(b.cross(c));
  }
  const double box_volume = m.bounds.sizes().prod();
  if (!(std::abs(vol6) / 6.0 > 1e-12 * box_volume)) invalid("encloses zero volume");
  if (vol6 < 0.0) {  // consistently inward: flip every face (documented in the header)
    F.col(1).swap(F.col(2));
    m.flipped = true;
  }
  m.volume = std::abs(vol6) / 6.0;
}

// Face normals and angle-weighted pseudo-normals of edges and vertices.
void compute_normals(VesselMesh::Impl& m) {
  const MeshVertices& V = m.data.vertices;
  const MeshFaces& F = m.data.faces;
  const Eigen::Index nf = F.rows();
  m.tri.resize(static_cast<std::size_t>(nf));
  m.normals.resize(static_cast<std::size_t>(nf));
  std::vector<Vector3d> vertex_normal(static_cast<std::size_t>(V.rows()), Vector3d::Zero());
  std::vector<Vector3d> face_normal(static_cast<std::size_t>(nf));
  m.area = 0.0;
  for (Eigen::Index f = 0; f < nf; ++f) {
    auto& t = m.tri[static_cast<std::size_t>(f)];
    for (int k = 0; k < 3; ++k) t[k] = V.row(F(f, k)).transpose();
    const Vector3d cr = (t[1] - t[0]).cross(t[2] - t[0]);
    m.area += 0.5 * cr.norm();
    const Vector3d n = cr.normalized();
    face_normal[static_cast<std::size_t>(f)] = n;
    for (int k = 0; k < 3; ++k) {  // incident angle at corner k
      const Vector3d u = (t[(k + 1) % 3] - t[k]).normalized(), w = (t[(k + 2) % 3] - t[k]).normalized();
      const double angle = std::acos(std::clamp(u.dot(w), -1.0, 1.0));
      vertex_normal[static_cast<std::size_t>(F(f, k))] += angle * n;
    }
  }
  // Edge pseudo-normal = sum of the two face normals (both weighted by pi). Find the face across
  // each edge through a sorted directed-edge list (the twin of i->j is j->i).
  std::vector<std::pair<std::uint64_t, int>> directed;
  directed.reserve(static_cast<std::size_t>(3 * nf));
  for (Eigen::Index f = 0; f < nf; ++f)
    for (int k = 0; k < 3; ++k)
      directed.emplace_back(static_cast<std::uint64_t>(F(f, k)) << 32 | static_cast<std::uint64_t>(F(f, (k + 1) % 3)),
                            static_cast<int>(f));
  std::sort(directed.begin(), directed.end());
  for (Eigen::Index f = 0; f < nf; ++f) {
    auto& nn = m.normals[static_cast<std::size_t>(f)];
    const Vector3d& n = face_normal[static_cast<std::size_t>(f)];
    nn[static_cast<int>(TriangleFeature::kFace)] = n;
    for (int k = 0; k < 3; ++k) {
      const std::uint64_t i = static_cast<std::uint64_t>(F(f, k)), j = static_cast<std::uint64_t>(F(f, (k + 1) % 3));
      const auto it = std::lower_bound(directed.begin(), directed.end(), std::make_pair(j << 32 | i, -1));
      const Vector3d& n_twin = face_normal[static_cast<std::size_t>(it->second)];
      // TriangleFeature order: kEdge01, kEdge12, kEdge20 follow corner k = 0, 1, 2.
      nn[1 + k] = (n + n_twin).normalized();
      nn[4 + k] = vertex_normal[static_cast<std::size_t>(F(f, k))].normalized();
    }
  }
}

}  // namespace

VesselMesh::VesselMesh(const VesselMeshData& data) : VesselMesh(data.vertices, data.faces) {}

VesselMesh::VesselMesh(const MeshVertices& vertices, const MeshFaces& faces) : impl_(std::make_unique<Impl>()) {
  Impl& m = *impl_;
  m.data.vertices = vertices;
  m.data.faces = faces;
  validate_and_orient(m);
  compute_normals(m);
  const double diag = m.bounds.diagonal().norm();
  m.tiny = 1e-12 * diag;
  m.probe_radius = 1e-9 * diag;
}

VesselMesh::~VesselMesh() = default;
VesselMesh::VesselMesh(VesselMesh&&) noexcept = default;
VesselMesh& VesselMesh::operator=(VesselMesh&&) noexcept = default;

const VesselMeshData& VesselMesh::data() const { return impl_->data; }
int VesselMesh::num_vertices() const { return static_cast<int>(impl_->data.vertices.rows()); }
int VesselMesh::num_faces() const { return static_cast<int>(impl_->data.faces.rows()); }
bool VesselMesh::orientation_flipped() const { return impl_->flipped; }
double VesselMesh::volume() const { return impl_->volume; }
double VesselMesh::area() const { return impl_->area; }
const Eigen::AlignedBox3d& VesselMesh::bounds() const { return impl_->bounds; }
const std::vector<std::array<Vector3d, 3>>& VesselMesh::triangles() const { return impl_->tri; }
const Vector3d& VesselMesh::face_normal(int f) const {
  return impl_->normals.at(static_cast<std::size_t>(f))[static_cast<int>(TriangleFeature::kFace)];
}
const Vector3d& VesselMesh::pseudo_normal(int face, TriangleFeature feature) const {
  return impl_->normals.at(static_cast<std::size_t>(face))[static_cast<int>(feature)];
}

DistanceSample VesselMesh::signed_from_face(const Vector3d& p, int face) const {
  const Impl& m = *impl_;
  const auto& t = m.tri[static_cast<std::size_t>(face)];
  const TriangleClosest c = closest_point_on_triangle(p, t[0], t[1], t[2]);
  const Vector3d& n = m.normals[static_cast<std::size_t>(face)][static_cast<int>(c.feature)];
  const Vector3d diff = p - c.point;
  const double d = std::sqrt(c.squared_distance);
  // Pseudo-normal theorem: p is outside iff (p - q) . n > 0 for the closest feature's n.
  const bool outside = diff.dot(n) > 0.0;
  DistanceSample s;
  s.value = outside ? -d : d;
  s.gradient = d > m.tiny ? Vector3d((outside ? -1.0 : 1.0) / d * diff) : Vector3d(-n);
  s.in_band = true;
  return s;
}

// ---------------------------------------------------------------------------------------------
// Points far outside. Some 1e14 bounding-box diagonals out, the distances to the faces differ by
// less than their rounding, so FCL (and the pseudo-normal sign of whichever face it picks) fails: a
// point reads as inside, or, once the squared distance overflows, comes back with face -1 and NaN
// (tests/python/test_bad_input.py, test_exact_queries_of_far_points_are_outside_and_finite). Such a
// point is outside the mesh (it is outside its bounding box), and its closest wall point is the
// mesh's support vertex in its direction: the distance from p differs from the true one by at most
// diagonal^2 / |p - box|, which beyond kFarDiagonals diagonals is below the rounding of the
// distance itself. Normal queries never come near the threshold, so their path is unchanged.
namespace {

constexpr double kFarDiagonals = 1e9;

bool is_far(const VesselMesh& mesh, const Vector3d& p) {
  const double reach = kFarDiagonals * mesh.bounds().diagonal().norm();
  return mesh.bounds().squaredExteriorDistance(p) > reach * reach;  // an overflow to inf is far too
}

// Closest point, distance (clamped to the largest double when it overflows) and outward unit
// direction p - q of a far point, computed without squaring its coordinates.
struct FarClosest {
  MeshClosest closest;
  Vector3d direction;
};

FarClosest far_closest(const VesselMesh& mesh, const Vector3d& p) {
  const Vector3d rel = p - mesh.bounds().center();
  const Vector3d u = rel / rel.cwiseAbs().maxCoeff();  // direction of p, unnormalised
  // Over the faces' corners rather than the vertex list: a vertex of no face is not on the wall.
  const auto& tri = mesh.triangles();
  int face = 0;
  Vector3d q = tri[0][0];
  double support = -std::numeric_limits<double>::infinity();
  for (std::size_t f = 0; f < tri.size(); ++f)
    for (const Vector3d& corner : tri[f])
      if (corner.dot(u) > support) {
        support = corner.dot(u);
        face = static_cast<int>(f);
        q = corner;
      }
  const Vector3d diff = p - q;
  const double scale = diff.cwiseAbs().maxCoeff();
  const Vector3d unit = (diff / scale).normalized();
  const double distance = std::min(scale * (diff / scale).norm(), std::numeric_limits<double>::max());
  return {{distance, q, face}, unit};
}

}  // namespace

// FCL point query: a sphere of radius 0 against the mesh BVH. FCL 0.7's mesh-sphere distance
// leaves the leaf distance uninitialised when the sphere touches a triangle (sphereTriangleDistance
// with nearest points returns false without writing it), so a point ON the wall would read garbage.
// Guard: first a collision test with a tiny probe sphere; if it hits, the closest face is among the
// reported triangles. Otherwise no triangle is within the probe radius and the distance is defined.
// FCL chooses the face; the closest point and its feature are recomputed here exactly.
MeshClosest VesselMesh::closest(const Vector3d& p) const {
  if (is_far(*this, p)) return far_closest(*this, p).closest;
  const Impl& m = *impl_;
  fcl::Transform3d tf_mesh = fcl::Transform3d::Identity();
  fcl::Transform3d tf_point = fcl::Transform3d::Identity();
  tf_point.translation() = p;
  int best_face = -1;
  double best_sq = std::numeric_limits<double>::infinity();
  Vector3d best_point = p;
  const auto consider = [&](int f) {
    const auto& t = m.tri[static_cast<std::size_t>(f)];
    const TriangleClosest c = closest_point_on_triangle(p, t[0], t[1], t[2]);
    if (c.squared_distance < best_sq) {
      best_sq = c.squared_distance;
      best_face = f;
      best_point = c.point;
    }
  };

  const fcl::Sphered probe(m.probe_radius);
  fcl::CollisionRequestd creq(64, false);
  fcl::CollisionResultd cres;
  const fcl::BVHModel<fcl::OBBRSSd>& bvh = m.hierarchy();
  if (fcl::collide(&bvh, tf_mesh, &probe, tf_point, creq, cres) > 0) {
    for (std::size_t i = 0; i < cres.numContacts(); ++i) consider(static_cast<int>(cres.getContact(i).b1));
  } else {
    const fcl::Sphered point(0.0);
    fcl::DistanceRequestd dreq(false);
    fcl::DistanceResultd dres;
    fcl::distance(&bvh, tf_mesh, &point, tf_point, dreq, dres);
    consider(static_cast<int>(dres.b1));
  }
  return {std::sqrt(best_sq), best_point, best_face};
}

DistanceSample VesselMesh::signed_distance(const Vector3d& p) const {
  if (is_far(*this, p)) {
    const FarClosest c = far_closest(*this, p);
    return {-c.closest.distance, -c.direction, true};  // outside; grad(phi) points back to the wall
  }
  return signed_from_face(p, closest(p).face);
}

// ---------------------------------------------------------------------------------------------
// SDF build. Exact distances at ~10^7 nodes are too many for FCL's per-query overhead, and even
// a compact tree searched from the root per node costs microseconds. The build therefore works
// per brick: one tree range query gathers the triangles that can be nearest to a brick node
// within the clamp distance, each 4^3 sub-block narrows that list with a Lipschitz bound from its
// centre, and each node scans the short list, seeded with the previous node's triangle (it is
// usually still the nearest, so most candidates fail the box test at once). Signs come from the
// mesh's pseudo-normals, exactly as in the FCL path; the tests check both paths agree at the nodes.
namespace {

class TriangleTree {
 public:
  explicit TriangleTree(const std::vector<std::array<Vector3d, 3>>& tri) : tri_(tri) {
    const int n = static_cast<int>(tri.size());
    order_.resize(static_cast<std::size_t>(n));
    centroid_.resize(static_cast<std::size_t>(n));
    normal_.resize(static_cast<std::size_t>(n));
    edge_normal_.resize(static_cast<std::size_t>(n));
    box_.resize(static_cast<std::size_t>(n));
    for (int i = 0; i < n; ++i) {
      const auto& t = tri[static_cast<std::size_t>(i)];
      order_[static_cast<std::size_t>(i)] = i;
      centroid_[static_cast<std::size_t>(i)] = (t[0] + t[1] + t[2]) / 3.0;
      const Vector3d nf = (t[1] - t[0]).cross(t[2] - t[0]).normalized();
      normal_[static_cast<std::size_t>(i)] = nf;
      // Outward in-plane edge normals, (edge direction) x n for the winding that gave n, in the
      // float the candidate lists hold: computed once here, not for every block that lists the face.
      for (int k = 0; k < 3; ++k) {
        const Vector3d m = (t[(k + 1) % 3] - t[k]).cross(nf).normalized();
        for (int a = 0; a < 3; ++a) edge_normal_[static_cast<std::size_t>(i)][3 * k + a] = static_cast<float>(m[a]);
      }
      Box& b = box_[static_cast<std::size_t>(i)];
      for (int a = 0; a < 3; ++a) {
        b.lo[a] = std::min({t[0][a], t[1][a], t[2][a]});
        b.hi[a] = std::max({t[0][a], t[1][a], t[2][a]});
      }
    }
    nodes_.reserve(static_cast<std::size_t>(2 * n / kLeaf + 2));
    nodes_.emplace_back();
    build(0, 0, n, 0);
  }

  struct Box {
    double lo[3], hi[3];
  };

  // Index of a face closest to p among those closer than sqrt(bound_sq), or -1 if none is.
  // hint: a face expected to be close (or -1); it tightens the search from the start.
  int nearest(const Vector3d& p, int hint,
              double bound_sq = std::numeric_limits<double>::infinity()) const {
    int best_face = -1;
    double best = bound_sq;
    if (hint >= 0) {
      const double d = sq_distance(p, hint);
      if (d < best) { best = d; best_face = hint; }
    }
    struct Entry { int node; double d; };
    Entry stack[kMaxDepth + 2];
    int top = 0;
    stack[top++] = {0, box_sq_distance(p, nodes_[0].box)};
    while (top > 0) {
      const Entry e = stack[--top];
      if (e.d >= best) continue;
      const Node& n = nodes_[static_cast<std::size_t>(e.node)];
      if (n.count > 0) {
        for (int i = n.first; i < n.first + n.count; ++i) {
          const int f = order_[static_cast<std::size_t>(i)];
          // The distance to the plane is a cheap lower bound; on a curved wall it rejects most
          // leaf triangles beside the closest one.
          const double s = normal_[static_cast<std::size_t>(f)].dot(p - tri_[static_cast<std::size_t>(f)][0]);
          if (s * s >= best) continue;
          const double d = sq_distance(p, f);
          if (d < best) { best = d; best_face = f; }
        }
        continue;
      }
      const int l = n.first, r = n.first + 1;
      const double dl = box_sq_distance(p, nodes_[static_cast<std::size_t>(l)].box);
      const double dr = box_sq_distance(p, nodes_[static_cast<std::size_t>(r)].box);
      // Push the farther child first so the nearer one is explored first (tightens `best`).
      if (dl <= dr) {
        if (dr < best) stack[top++] = {r, dr};
        if (dl < best) stack[top++] = {l, dl};
      } else {
        if (dl < best) stack[top++] = {l, dl};
        if (dr < best) stack[top++] = {r, dr};
      }
    }
    return best_face;
  }

  // Appends every face whose bounding box is closer than `bound` to the box q (a superset of the
  // faces closer than `bound` to some point of q).
  void collect(const Box& q, double bound, std::vector<int>& out) const {
    const double bound_sq = bound * bound;
    int stack[kMaxDepth + 2];
    int top = 0;
    stack[top++] = 0;
    while (top > 0) {
      const Node& n = nodes_[static_cast<std::size_t>(stack[--top])];
      if (box_box_sq_distance(q, n.box) >= bound_sq) continue;
      if (n.count > 0) {
        for (int i = n.first; i < n.first + n.count; ++i) {
          const int f = order_[static_cast<std::size_t>(i)];
          if (box_box_sq_distance(q, box_[static_cast<std::size_t>(f)]) < bound_sq) out.push_back(f);
        }
        continue;
      }
      stack[top++] = n.first;
      stack[top++] = n.first + 1;
    }
  }

  const Box& box(int f) const { return box_[static_cast<std::size_t>(f)]; }
  const Vector3d& normal(int f) const { return normal_[static_cast<std::size_t>(f)]; }
  // Edge k's outward in-plane normal of face f: components 3k..3k+2.
  const std::array<float, 9>& edge_normals(int f) const { return edge_normal_[static_cast<std::size_t>(f)]; }
  const std::array<Vector3d, 3>& triangle(int f) const { return tri_[static_cast<std::size_t>(f)]; }
  double sq_distance(const Vector3d& p, int f) const { return closest(p, f).squared_distance; }
  TriangleClosest closest(const Vector3d& p, int f) const {
    const auto& t = tri_[static_cast<std::size_t>(f)];
    return closest_point_on_triangle(p, t[0], t[1], t[2]);
  }

  static double box_sq_distance(const Vector3d& p, const Box& b) {
    double s = 0.0;
    for (int a = 0; a < 3; ++a) {
      const double d = std::max(std::max(b.lo[a] - p[a], p[a] - b.hi[a]), 0.0);
      s += d * d;
    }
    return s;
  }
  static double box_box_sq_distance(const Box& q, const Box& b) {
    double s = 0.0;
    for (int a = 0; a < 3; ++a) {
      const double d = std::max(std::max(b.lo[a] - q.hi[a], q.lo[a] - b.hi[a]), 0.0);
      s += d * d;
    }
    return s;
  }

 private:
  static constexpr int kLeaf = 4;
  static constexpr int kMaxDepth = 60;
  struct Node {
    Box box;
    int first = 0;  // leaf: first index into order_; inner: index of the left child (right = +1)
    int count = 0;  // > 0 for leaves
  };

  void build(int node, int begin, int end, int depth) {
    Eigen::AlignedBox3d box, cbox;
    for (int i = begin; i < end; ++i) {
      const int f = order_[static_cast<std::size_t>(i)];
      for (const Vector3d& v : tri_[static_cast<std::size_t>(f)]) box.extend(v);
      cbox.extend(centroid_[static_cast<std::size_t>(f)]);
    }
    Node& nd = nodes_[static_cast<std::size_t>(node)];
    for (int a = 0; a < 3; ++a) {
      nd.box.lo[a] = box.min()[a];
      nd.box.hi[a] = box.max()[a];
    }
    if (end - begin <= kLeaf || depth >= kMaxDepth) {
      nd.first = begin;
      nd.count = end - begin;
      return;
    }
    int axis;
    cbox.sizes().maxCoeff(&axis);
    const int mid = (begin + end) / 2;
    std::nth_element(order_.begin() + begin, order_.begin() + mid, order_.begin() + end,
                     [&](int a, int b) { return centroid_[a][axis] < centroid_[b][axis]; });
    const int left = static_cast<int>(nodes_.size());
    nodes_.emplace_back();
    nodes_.emplace_back();
    nodes_[static_cast<std::size_t>(node)].first = left;  // no reference kept across emplace_back
    nodes_[static_cast<std::size_t>(node)].count = 0;
    build(left, begin, mid, depth + 1);
    build(left + 1, mid, end, depth + 1);
  }

  const std::vector<std::array<Vector3d, 3>>& tri_;
  std::vector<int> order_;
  std::vector<Vector3d> centroid_, normal_;
  std::vector<std::array<float, 9>> edge_normal_;
  std::vector<Box> box_;
  std::vector<Node> nodes_;
};

namespace {
// Appends base + k for every set bit k of a compare mask to out[m...] (the passing lanes, in order).
inline void append_lanes(int mask, int base, int* out, int& m) {
  while (mask) {
    out[m++] = base + __builtin_ctz(static_cast<unsigned>(mask));
    mask &= mask - 1;
  }
}
}  // namespace

#if ENDOARCH_AVX_DISPATCH
namespace {
// FaceList::lower_bounds 8 faces at a time for i in [0, cap rounded down to 8): the same float
// operations per lane in the same order as the SSE loop (no FMA), so the same bounds and passes.
// Returns where it stopped; the caller's 4-wide loop does the rest.
ENDOARCH_AVX int lower_bounds_avx(const float* const* c, int cap, const float q[3], float thr, float* out, int* pass,
                                  int& m) {
  const __m256 qx = _mm256_set1_ps(q[0]), qy = _mm256_set1_ps(q[1]), qz = _mm256_set1_ps(q[2]),
               zero = _mm256_setzero_ps(), vthr = _mm256_set1_ps(thr);
  // (a macro: a lambda would not carry the function's target)
#define ENDOARCH_PLANE_DIST(k, i)                                                                     \
  _mm256_sub_ps(_mm256_add_ps(_mm256_add_ps(_mm256_mul_ps(qx, _mm256_loadu_ps(c[4 * (k)] + (i))),     \
                                            _mm256_mul_ps(qy, _mm256_loadu_ps(c[4 * (k) + 1] + (i)))), \
                              _mm256_mul_ps(qz, _mm256_loadu_ps(c[4 * (k) + 2] + (i)))),              \
                _mm256_loadu_ps(c[4 * (k) + 3] + (i)))
  int i = 0;
  for (; i + 8 <= cap; i += 8) {
    const __m256 s = ENDOARCH_PLANE_DIST(0, i);
    const __m256 e = _mm256_max_ps(_mm256_max_ps(ENDOARCH_PLANE_DIST(1, i), ENDOARCH_PLANE_DIST(2, i)),
                                   _mm256_max_ps(ENDOARCH_PLANE_DIST(3, i), zero));
    const __m256 v = _mm256_add_ps(_mm256_mul_ps(s, s), _mm256_mul_ps(e, e));
    _mm256_storeu_ps(out + i, v);
    append_lanes(_mm256_movemask_ps(_mm256_cmp_ps(v, vthr, _CMP_LT_OS)), i, pass, m);
  }
#undef ENDOARCH_PLANE_DIST
  return i;
}
}  // namespace
#endif

// Candidate faces of a block for the per-node scans, structure-of-arrays in float and in
// coordinates relative to the brick corner (|x| of a few mm, so float keeps ~1e-9 m). A face is
// the intersection of its plane with three in-plane half-planes (its edges), so
//   dist(p, face)^2 >= s^2 + max(0, e_0, e_1, e_2)^2
// with s the signed distance to the plane and e_k the distance beyond edge k: a bound that is
// exact in the face region, tight beside an edge, and a branch-free loop of four dot products.
// The comparisons against it carry slack (reject_threshold) for float rounding; the exact test
// is in double. Arrays are padded to a multiple of 4 with entries that never pass.
class FaceList {
 public:
  static constexpr int kPlanes = 4;        // face plane, then the three edge planes
  static constexpr int kComp = 4 * kPlanes;  // per plane: normal x, y, z, offset
  int size() const { return n_; }
  int face(int i) const { return face_[static_cast<std::size_t>(i)]; }

  // The faces `fs` of `tree`, coordinates relative to `origin`.
  template <class Tree>
  void assign(const Tree& tree, const std::vector<int>& fs, const Vector3d& origin) {
    reset(static_cast<int>(fs.size()));
    for (int i = 0; i < n_; ++i) {
      const int f = fs[static_cast<std::size_t>(i)];
      const Vector3d& n = tree.normal(f);
      const auto& t = tree.triangle(f);
      set(i, 0, n, n.dot(t[0] - origin));
      const auto& m = tree.edge_normals(f);
      for (int k = 0; k < 3; ++k) {
        // The offset with the float normal the list holds, so the plane is the one tested.
        const Vector3d mk(m[3 * k], m[3 * k + 1], m[3 * k + 2]);
        set(i, 1 + k, mk, mk.dot(t[k] - origin));
      }
      face_[static_cast<std::size_t>(i)] = f;
    }
    pad();
  }
  // The entries idx[0..m) of `o`.
  void select(const FaceList& o, const std::vector<int>& idx) {
    reset(static_cast<int>(idx.size()));
    for (int j = 0; j < kComp; ++j) {
      const float* src = o.comp(j);
      float* dst = comp(j);
      for (int i = 0; i < n_; ++i) dst[i] = src[idx[static_cast<std::size_t>(i)]];
    }
    for (int i = 0; i < n_; ++i) face_[static_cast<std::size_t>(i)] = o.face_[static_cast<std::size_t>(idx[static_cast<std::size_t>(i)])];
    pad();
  }

  // pass = the indices i with lb[i] < thr, in order (lb: as lower_bounds left it for this list).
  // Branch-free per group of 4: a scalar compare-and-append mispredicts on every other face.
  void below(const std::vector<float>& lb, float thr, std::vector<int>& pass) const {
    pass.resize(static_cast<std::size_t>(cap_));
    int m = 0;
#if defined(__SSE2__)
    const __m128 vthr = _mm_set1_ps(thr);
    for (int i = 0; i < cap_; i += 4)  // padding entries never pass
      append_lanes(_mm_movemask_ps(_mm_cmplt_ps(_mm_loadu_ps(lb.data() + i), vthr)), i, pass.data(), m);
#else
    for (int i = 0; i < n_; ++i)
      if (lb[static_cast<std::size_t>(i)] < thr) pass[static_cast<std::size_t>(m++)] = i;
#endif
    pass.resize(static_cast<std::size_t>(m));
  }

  // lb[i] = squared lower bound of the distance from local point q to face i; `pass` gets the
  // indices with lb[i] < thr (the only ones a scan with that threshold must test).
  void lower_bounds(const float q[3], float thr, std::vector<float>& lb, std::vector<int>& pass) const {
    pass.resize(static_cast<std::size_t>(cap_));
    int m = 0;
    lb.resize(static_cast<std::size_t>(cap_));
    float* out = lb.data();
    const float* c[kComp];
    for (int j = 0; j < kComp; ++j) c[j] = comp(j);
#if defined(__SSE2__)
    // Explicit SSE: a scalar loop is not vectorised (std::sqrt-free, but max/min chains and the
    // compaction defeat the auto-vectoriser at -O2).
    const __m128 qx = _mm_set1_ps(q[0]), qy = _mm_set1_ps(q[1]), qz = _mm_set1_ps(q[2]), zero = _mm_setzero_ps(),
                 vthr = _mm_set1_ps(thr);
    const auto dist = [&](int k, int i) {
      return _mm_sub_ps(_mm_add_ps(_mm_add_ps(_mm_mul_ps(qx, _mm_loadu_ps(c[4 * k] + i)), _mm_mul_ps(qy, _mm_loadu_ps(c[4 * k + 1] + i))),
                                   _mm_mul_ps(qz, _mm_loadu_ps(c[4 * k + 2] + i))),
                        _mm_loadu_ps(c[4 * k + 3] + i));
    };
    int start = 0;
#if ENDOARCH_AVX_DISPATCH
    if (cpu_has_avx()) start = lower_bounds_avx(c, cap_, q, thr, out, pass.data(), m);
#endif
    for (int i = start; i < cap_; i += 4) {
      const __m128 s = dist(0, i);
      const __m128 e = _mm_max_ps(_mm_max_ps(dist(1, i), dist(2, i)), _mm_max_ps(dist(3, i), zero));
      const __m128 v = _mm_add_ps(_mm_mul_ps(s, s), _mm_mul_ps(e, e));
      _mm_storeu_ps(out + i, v);
      // Most groups have no face below the threshold: one movemask skips them.
      append_lanes(_mm_movemask_ps(_mm_cmplt_ps(v, vthr)), i, pass.data(), m);
    }
#else
    for (int i = 0; i < cap_; ++i) {
      float d[kPlanes];
      for (int k = 0; k < kPlanes; ++k) d[k] = q[0] * c[4 * k][i] + q[1] * c[4 * k + 1][i] + q[2] * c[4 * k + 2][i] - c[4 * k + 3][i];
      const float e = std::max(std::max(d[1], d[2]), std::max(d[3], 0.0f));
      out[i] = d[0] * d[0] + e * e;
      if (out[i] < thr) pass[static_cast<std::size_t>(m++)] = i;
    }
#endif
    pass.resize(static_cast<std::size_t>(m));
  }

 private:
  float* comp(int j) { return d_.data() + static_cast<std::size_t>(j) * static_cast<std::size_t>(cap_); }
  const float* comp(int j) const { return d_.data() + static_cast<std::size_t>(j) * static_cast<std::size_t>(cap_); }
  void reset(int n) {
    n_ = n;
    cap_ = (n + 3) & ~3;
    d_.resize(static_cast<std::size_t>(kComp) * static_cast<std::size_t>(cap_));
    face_.resize(static_cast<std::size_t>(n));
  }
  void set(int i, int plane, const Vector3d& normal, double offset) {
    for (int a = 0; a < 3; ++a) comp(4 * plane + a)[i] = static_cast<float>(normal[a]);
    comp(4 * plane + 3)[i] = static_cast<float>(offset);
  }
  // Padding: zero normals and a huge negative offset, so every distance is 1e18 (never passes).
  void pad() {
    for (int i = n_; i < cap_; ++i)
      for (int k = 0; k < kPlanes; ++k) {
        for (int a = 0; a < 3; ++a) comp(4 * k + a)[i] = 0.0f;
        comp(4 * k + 3)[i] = -1e18f;
      }
  }

  int n_ = 0, cap_ = 0;
  std::vector<float> d_;  // component j of entry i at d_[j * cap_ + i]
  std::vector<int> face_;
};

// Float squared bound -> a threshold it may be compared against without rejecting a face that
// is really closer than sqrt(best_sq): relative slack for float rounding, and an absolute one
// (0.1 um in distance) for points on the wall.
inline float reject_threshold(double best_sq) { return static_cast<float>(best_sq * (1.0 + 1e-4) + 1e-14); }

// Nearest face of `list` to p (q: p relative to the brick corner, float) closer than
// sqrt(best_sq) (in/out), or -1 if none; the hint is tried first to tighten the bound.
// `best` receives the closest point on the returned face (for the sign, without a second test).
int scan_nearest(const TriangleTree& tree, const Vector3d& p, const float q[3], const FaceList& list, int hint,
                 double& best_sq, std::vector<float>& lb, std::vector<int>& pass, TriangleClosest* best = nullptr) {
  int best_face = -1;
  if (hint >= 0) {
    const TriangleClosest c = tree.closest(p, hint);
    if (c.squared_distance < best_sq) {
      best_sq = c.squared_distance;
      best_face = hint;
      if (best) *best = c;
    }
  }
  float thr = reject_threshold(best_sq);
  list.lower_bounds(q, thr, lb, pass);
  for (int i : pass) {
    if (lb[static_cast<std::size_t>(i)] >= thr) continue;  // thr has dropped since
    const int f = list.face(i);
    if (f == hint) continue;
    const TriangleClosest c = tree.closest(p, f);
    if (c.squared_distance < best_sq) {
      best_sq = c.squared_distance;
      best_face = f;
      if (best) *best = c;
      thr = reject_threshold(best_sq);
    }
  }
  return best_face;
}

// Runs fn(worker) on `threads` threads (or inline for one); fn pulls work from shared counters.
template <class F>
void run_workers(int threads, F&& fn) {
  if (threads <= 1) {
    fn();
    return;
  }
  std::vector<std::thread> pool;
  for (int t = 0; t < threads; ++t) pool.emplace_back(fn);
  for (auto& th : pool) th.join();
}

// The brick layout of VesselSdf (checked against the class after its lazy store is complete).
constexpr int kBrick = 8, kBrickNodes = kBrick + 1, kBrickSize = kBrickNodes * kBrickNodes * kBrickNodes;
// A lazy field's unit of work: a brick splits into 2 x 2 x 2 blocks of 4^3 cells, each holding
// its own 5^3 nodes (the middle node layer is held by both blocks beside it), so the cell of any
// query lies in exactly one block. A wire passing through a brick reads some of its
// blocks (about half, on the paper's arches); it pays for those nodes only.
constexpr int kBlockCells = kBrick / 2, kBlockNodes = kBlockCells + 1, kBlocksPerAxis = kBrick / kBlockCells,
              kBlockSize = kBlockNodes * kBlockNodes * kBlockNodes,
              kBlocksPerBrick = kBlocksPerAxis * kBlocksPerAxis * kBlocksPerAxis;
const float kNoSign = std::numeric_limits<float>::quiet_NaN();

// The node values of one brick (step 3a of the build), hierarchically: the brick's node box, then
// its sub-blocks (node index ranges [0,4), [4,8), [8,9) per axis). For each block with centre c
// and half diagonal r, every node p in it has
// |phi(p) - phi(c)| <= r, so
// - if phi(c) is beyond a clamp distance + r, the whole block is clamped on that side (or, with
//   no face within bound + r, marked kNoSign for resolve_signs): no per-node search;
// - otherwise a face nearest to one of its nodes within `bound` is closer than
//   min(bound, |phi(c)| + r) + r to c, which narrows the parent's candidate list.
// The sub-blocks' nodes scan their short lists, seeded with the previous node's face.
class BrickFiller {
 public:
  BrickFiller(const TriangleTree& tree, const VesselMesh& mesh, double h, float clamp_in, float clamp_out)
      : tree_(tree), mesh_(mesh), h_(h), clamp_in_(clamp_in), clamp_out_(clamp_out),
        bound_(std::max(static_cast<double>(clamp_in), static_cast<double>(clamp_out))) {}

  // Fills out[kBrickSize] for the brick whose node (0, 0, 0) is at `corner`. compute_layer[l]:
  // whether to compute the +x/+y/+z face layer l (bits dx, dy, dz; l = 0 is the brick's own
  // nodes); layers not computed are left for the caller to copy from the neighbour that owns them.
  void fill(float* out, const Vector3d& corner, const bool compute_layer[8]) {
    out_ = out;
    corner_ = corner;
    n_ = kBrickNodes;
    const int blo[3] = {0, 0, 0}, bhi[3] = {kBrickNodes, kBrickNodes, kBrickNodes};
    if (classify(blo, bhi, nullptr, &lists_[0])) return;
    // The hint may lie outside a block's list: it only supplies an upper bound (a face at the
    // true distance ties with the listed nearest one), so it stays valid.
    static constexpr int kLo[3] = {0, 4, 8}, kHi[3] = {4, 8, 9};
    for (int sk = 0; sk < 3; ++sk)
      for (int sj = 0; sj < 3; ++sj)
        for (int si = 0; si < 3; ++si) {
          const int layer = (si == 2 ? 1 : 0) | (sj == 2 ? 2 : 0) | (sk == 2 ? 4 : 0);
          if (!compute_layer[layer]) continue;
          const int lo[3] = {kLo[si], kLo[sj], kLo[sk]}, hi[3] = {kHi[si], kHi[sj], kHi[sk]};
          sub_block(lo, hi);
        }
  }

  // Fills out[kBlockSize] for the lazy block whose node (0, 0, 0) is at `corner`: one candidate
  // list from the tree for the whole block (it is no larger than a brick's sub-block).
  void fill_lazy_block(float* out, const Vector3d& corner) {
    out_ = out;
    corner_ = corner;
    n_ = kBlockNodes;
    const int lo[3] = {0, 0, 0}, hi[3] = {kBlockNodes, kBlockNodes, kBlockNodes};
    if (classify(lo, hi, nullptr, &lists_[0])) return;
    nodes(lo, hi, lists_[0]);
  }

  int hint = -1;  // a face near the last node computed (carried from brick to brick)

 private:
  void fill_block(const int* lo, const int* hi, float value) {
    for (int k = lo[2]; k < hi[2]; ++k)
      for (int j = lo[1]; j < hi[1]; ++j)
        for (int i = lo[0]; i < hi[0]; ++i) out_[(k * n_ + j) * n_ + i] = value;
  }
  void local(const Vector3d& p, float q[3]) const {
    for (int a = 0; a < 3; ++a) q[a] = static_cast<float>(p[a] - corner_[a]);
  }
  // Classifies the block [lo, hi) from its centre and, unless it was filled (returns true),
  // narrows `parent` (nullptr: search the tree) into `child`.
  bool classify(const int* lo, const int* hi, const FaceList* parent, FaceList* child) {
    const Vector3d c = corner_ + 0.5 * h_ * Vector3d(lo[0] + hi[0] - 1, lo[1] + hi[1] - 1, lo[2] + hi[2] - 1);
    const double r = 0.5 * h_ * Vector3d(hi[0] - lo[0] - 1, hi[1] - lo[1] - 1, hi[2] - lo[2] - 1).norm() * (1.0 + 1e-9);
    float q[3];
    local(c, q);
    double best_sq = (bound_ + r) * (bound_ + r);
    const int f = parent ? scan_nearest(tree_, c, q, *parent, hint, best_sq, lb_, pass_) : tree_.nearest(c, hint, best_sq);
    if (f < 0) {  // every node is farther than `bound`: clamped, sign from resolve_signs
      fill_block(lo, hi, kNoSign);
      return true;
    }
    hint = f;
    const double v = mesh_.signed_from_face(c, f).value;
    if (v >= clamp_in_ + r) {
      fill_block(lo, hi, clamp_in_);
      return true;
    }
    if (v <= -(clamp_out_ + r)) {
      fill_block(lo, hi, -clamp_out_);
      return true;
    }
    const double keep = std::min(bound_, std::abs(v) + r) + r;
    if (parent) {
      // lb_ still holds the bounds from c (scan_nearest computed them for this list).
      parent->below(lb_, reject_threshold(keep * keep), pass_);
      child->select(*parent, pass_);
    } else {
      // Brick level: gather from the tree with boxes (conservative), then disks.
      TriangleTree::Box box;
      for (int a = 0; a < 3; ++a) {
        box.lo[a] = c[a] - 0.5 * h_ * (hi[a] - lo[a] - 1);
        box.hi[a] = c[a] + 0.5 * h_ * (hi[a] - lo[a] - 1);
      }
      gathered_.clear();
      tree_.collect(box, keep - r + 1e-12, gathered_);
      child->assign(tree_, gathered_, corner_);
    }
    return false;
  }
  void nodes(const int* lo, const int* hi, const FaceList& list) {
    for (int k = lo[2]; k < hi[2]; ++k)
      for (int j = lo[1]; j < hi[1]; ++j)
        for (int i0 = lo[0]; i0 < hi[0]; ++i0) {
          // Serpentine order keeps consecutive nodes adjacent, so the hint stays good.
          const int i = (j + k) % 2 == 0 ? i0 : lo[0] + hi[0] - 1 - i0;
          const int n = (k * n_ + j) * n_ + i;
          const Vector3d p = corner_ + h_ * Vector3d(i, j, k);
          float q[3];
          local(p, q);
          double best_sq = bound_ * bound_;
          TriangleClosest cp;
          const int f = scan_nearest(tree_, p, q, list, hint, best_sq, lb_, pass_, &cp);
          if (f < 0) {
            out_[n] = kNoSign;
            continue;
          }
          hint = f;
          // Same sign rule as VesselMesh::signed_from_face, on the closest point found above.
          const double d = std::sqrt(cp.squared_distance);
          const double v = (p - cp.point).dot(mesh_.pseudo_normal(f, cp.feature)) > 0.0 ? -d : d;
          if (v >= clamp_in_) out_[n] = clamp_in_;
          else if (v <= -clamp_out_) out_[n] = -clamp_out_;
          else out_[n] = static_cast<float>(v);
        }
  }
  // One sub-block: culled or narrowed from the brick's list, then its nodes. (Narrowing again
  // for halves of it costs more than the shorter lists save: one more scan at each half's
  // centre and a copy of the passing candidates, for 8 nodes or fewer.)
  void sub_block(const int* lo, const int* hi) {
    if (classify(lo, hi, &lists_[0], &lists_[1])) return;
    nodes(lo, hi, lists_[1]);
  }

  const TriangleTree& tree_;
  const VesselMesh& mesh_;
  const double h_;
  const float clamp_in_, clamp_out_;
  const double bound_;
  std::vector<int> gathered_;
  FaceList lists_[2];  // candidates of the whole brick, of the current sub-block
  std::vector<float> lb_;
  std::vector<int> pass_;
  float* out_ = nullptr;
  int n_ = kBrickNodes;  // nodes per edge of out_ (a brick or a lazy block)
  Vector3d corner_ = Vector3d::Zero();
};

// Step 3c for one filled brick (n = kBrickNodes) or lazy block (n = kBlockNodes): kNoSign nodes
// (no face within the bound) get the clamp value of their side, from an exact neighbour node of
// their 6-connected region in the brick (no wall lies between two nodes that are both farther
// than h from it) or, for a region without one, one unbounded query. Returns the number of exact
// (unclamped) nodes; *all_far: none is exact.
std::int64_t resolve_signs(float* out, const Vector3d& corner, double h, const TriangleTree& tree,
                           const VesselMesh& mesh, float clamp_in, float clamp_out, bool* all_far,
                           int n = kBrickNodes) {
  const int size_all = n * n * n, last = n - 1;
  std::array<int, kBrickSize> region;
  std::array<std::uint8_t, kBrickSize> queued;
  queued.fill(0);
  for (int n0 = 0; n0 < size_all; ++n0) {
    if (!std::isnan(out[n0]) || queued[static_cast<std::size_t>(n0)]) continue;
    int size = 0, head = 0;
    float sign = 0.0f;
    region[static_cast<std::size_t>(size++)] = n0;
    queued[static_cast<std::size_t>(n0)] = 1;
    while (head < size) {
      const int c = region[static_cast<std::size_t>(head++)];
      const int x = c % n, y = (c / n) % n, z = c / (n * n);
      const int nbr[6] = {x > 0 ? c - 1 : -1, x < last ? c + 1 : -1, y > 0 ? c - n : -1,
                          y < last ? c + n : -1, z > 0 ? c - n * n : -1, z < last ? c + n * n : -1};
      for (int m : nbr) {
        if (m < 0) continue;
        if (std::isnan(out[m])) {
          if (!queued[static_cast<std::size_t>(m)]) {
            queued[static_cast<std::size_t>(m)] = 1;
            region[static_cast<std::size_t>(size++)] = m;
          }
        } else if (sign == 0.0f) {
          sign = out[m] > 0.0f ? 1.0f : -1.0f;
        }
      }
    }
    if (sign == 0.0f) {
      const Vector3d p = corner + h * Vector3d(n0 % n, (n0 / n) % n, n0 / (n * n));
      sign = mesh.signed_from_face(p, tree.nearest(p, -1)).value > 0.0 ? 1.0f : -1.0f;
    }
    for (int r = 0; r < size; ++r) out[region[static_cast<std::size_t>(r)]] = sign > 0.0f ? clamp_in : -clamp_out;
  }
  std::int64_t exact_count = 0;
  bool far = true;
  for (int i = 0; i < size_all; ++i) {
    const bool exact = out[i] < clamp_in && out[i] > -clamp_out;
    exact_count += exact;
    far = far && !exact;
  }
  *all_far = far;
  return exact_count;
}

}  // namespace

// The tree over the mesh's triangles (exact queries, and the blocks a lazy field builds later)
// and, for a lazy field, a value slot per block of each band brick, filled on first read. Slots
// are one uninitialised allocation, so only the pages of built blocks become resident.
// Builds are serialised by a mutex; a reader sees a slot only after its flag is set (release /
// acquire), so concurrent samplers (simulations stepping without the GIL) are safe. Each block is
// computed whole with a fresh hint, so its values do not depend on the order in which blocks are
// first read.
struct VesselSdf::Store {
  explicit Store(const VesselMesh& m) : tree(m.triangles()), mesh(m) {}

  // The band bricks' grid positions, by id; reserves their blocks' (untouched) value slots.
  void allocate(std::vector<Eigen::Vector3i>&& pos) {
    alloc_pos = std::move(pos);
    const std::size_t blocks = alloc_pos.size() * kBlocksPerBrick;
    values.reset(new float[blocks * static_cast<std::size_t>(kBlockSize)]);
    built.reset(new std::atomic<std::uint8_t>[blocks]);
    for (std::size_t i = 0; i < blocks; ++i) built[i].store(0, std::memory_order_relaxed);
    brick_read.assign(alloc_pos.size(), 0);
  }

  // The values of block `block` (bits x, y, z: the upper half of the brick on that axis) of
  // band brick `id`, built on the first call.
  const float* ensure(std::int32_t id, int block, const Vector3d& origin, double h, float clamp_in, float clamp_out) {
    const std::size_t slot = static_cast<std::size_t>(id) * kBlocksPerBrick + static_cast<std::size_t>(block);
    float* out = values.get() + slot * kBlockSize;
    if (built[slot].load(std::memory_order_acquire)) return out;
    std::lock_guard<std::mutex> lock(mutex);
    if (built[slot].load(std::memory_order_relaxed)) return out;
    const auto t0 = std::chrono::steady_clock::now();
    const Eigen::Vector3i node0 = kBrick * alloc_pos[static_cast<std::size_t>(id)] +
                                  kBlockCells * Eigen::Vector3i(block % kBlocksPerAxis, (block / kBlocksPerAxis) % kBlocksPerAxis,
                                                                block / (kBlocksPerAxis * kBlocksPerAxis));
    const Vector3d corner = origin + h * node0.cast<double>();
    // One filler for all blocks (its scratch lists keep their capacity); a fresh hint for each,
    // so that a block's values do not depend on which block was built before it.
    if (!filler) filler = std::make_unique<BrickFiller>(tree, mesh, h, clamp_in, clamp_out);
    filler->hint = -1;
    filler->fill_lazy_block(out, corner);
    bool far = false;
    nodes_exact += resolve_signs(out, corner, h, tree, mesh, clamp_in, clamp_out, &far, kBlockNodes);
    ++blocks_built;
    if (!brick_read[static_cast<std::size_t>(id)]) {
      brick_read[static_cast<std::size_t>(id)] = 1;
      ++bricks_built;
    }
    seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    built[slot].store(1, std::memory_order_release);
    return out;
  }

  const TriangleTree tree;  // refers to the mesh's triangles (the field keeps its mesh alive)
  const VesselMesh& mesh;
  std::vector<Eigen::Vector3i> alloc_pos;
  std::unique_ptr<float[]> values;
  std::unique_ptr<std::atomic<std::uint8_t>[]> built;
  std::mutex mutex;  // guards brick_read, the filler and the counters below, and serialises builds
  std::unique_ptr<BrickFiller> filler;
  std::vector<std::uint8_t> brick_read;
  std::int64_t bricks_built = 0, blocks_built = 0, nodes_exact = 0;
  double seconds = 0.0;
};

static_assert(VesselSdf::kBrick == kBrick && VesselSdf::kBrickSize == kBrickSize, "brick layout");

DistanceSample VesselSdf::exact(const Vector3d& p) const {
  // A far point takes the mesh's far path (no FCL hierarchy there either): the tree's nearest face
  // is as unreliable as FCL's at such distances.
  if (is_far(*mesh_, p)) return mesh_->signed_distance(p);
  return mesh_->signed_from_face(p, store_->tree.nearest(p, -1));
}

VesselSdf::~VesselSdf() = default;

SdfStats VesselSdf::stats() const {
  SdfStats s = stats_;
  if (lazy_) {
    std::lock_guard<std::mutex> lock(store_->mutex);
    s.bricks_allocated = store_->bricks_built;
    s.blocks_built = store_->blocks_built;
    s.nodes_exact = store_->nodes_exact;
    s.lazy_build_seconds = store_->seconds;
    s.memory_bytes = static_cast<std::size_t>(store_->blocks_built) * kBlockSize * sizeof(float) +
                     brick_index_.capacity() * sizeof(std::int32_t) +
                     store_->alloc_pos.size() * (kBlocksPerBrick + 1 + sizeof(Eigen::Vector3i));
  }
  return s;
}

VesselSdf::VesselSdf(std::shared_ptr<const VesselMesh> mesh, const SdfOptions& options) : mesh_(std::move(mesh)) {
  const auto t0 = std::chrono::steady_clock::now();
  if (!mesh_) throw std::invalid_argument("VesselSdf: mesh is null");
  if (!(options.spacing > 0.0) || !std::isfinite(options.spacing))
    throw std::invalid_argument("VesselSdf: spacing must be positive and finite");
  if (!(options.band > 0.0) || !std::isfinite(options.band))
    throw std::invalid_argument("VesselSdf: band must be positive and finite");
  if (!(options.band_outside > 0.0) || !std::isfinite(options.band_outside))
    throw std::invalid_argument("VesselSdf: band_outside must be positive and finite");
  // A cell wider than the band cannot resolve it: the trilinear value then mixes exact distances
  // with the clamp values beyond, and a grid as coarse as the lumen reads its inside as outside.
  const double thinner = std::min(options.band, options.band_outside);
  if (options.spacing > thinner) {
    std::ostringstream os;
    os << "VesselSdf: spacing must be <= min(band, band_outside) = " << thinner << " m, got " << options.spacing
       << " m";
    throw std::invalid_argument(os.str());
  }
  h_ = options.spacing;
  inv_h_ = 1.0 / h_;
  band_ = options.band;
  band_outside_ = options.band_outside;
  const double band_max = std::max(band_, band_outside_);

  const Eigen::AlignedBox3d& bounds = mesh_->bounds();
  const double brick_len = kBrick * h_;
  const double pad = band_max + 2.0 * h_;
  origin_ = bounds.min() - Vector3d::Constant(pad);
  const Vector3d extent = bounds.sizes() + Vector3d::Constant(2.0 * pad);
  double total = 1.0;
  for (int a = 0; a < 3; ++a) {
    const double n = std::ceil(extent[a] / brick_len);
    total *= n;
    if (n > 1 << 20) throw std::invalid_argument("VesselSdf: grid too large for this spacing");
    nb_[a] = static_cast<int>(n);
  }
  if (total > static_cast<double>(1 << 28)) throw std::invalid_argument("VesselSdf: grid too large for this spacing");
  const std::size_t nbricks = static_cast<std::size_t>(total);
  const auto brick_id = [&](int x, int y, int z) {
    return (static_cast<std::size_t>(z) * nb_.y() + y) * nb_.x() + x;
  };

  // 1. Mark bricks that may hold a point of the band: brick centre within max band + half brick
  //    diagonal of some triangle (exact point-triangle test per candidate; the side is unknown
  //    here, so the wider band is used; bricks that turn out all-clamped are released in 5).
  const std::vector<std::array<Vector3d, 3>>& tri = mesh_->triangles();
  std::vector<std::uint8_t> marked(nbricks, 0);
  const double reach = band_max + 0.5 * std::sqrt(3.0) * brick_len;
  for (const auto& t : tri) {
    Eigen::AlignedBox3d box(t[0]);
    box.extend(t[1]).extend(t[2]);
    Eigen::Vector3i lo, hi;
    for (int a = 0; a < 3; ++a) {
      // Only bricks overlapping the triangle's box grown by the band can hold a band point.
      lo[a] = std::max(0, static_cast<int>(std::floor((box.min()[a] - band_max - origin_[a]) / brick_len)));
      hi[a] = std::min(nb_[a] - 1, static_cast<int>(std::floor((box.max()[a] + band_max - origin_[a]) / brick_len)));
    }
    for (int z = lo.z(); z <= hi.z(); ++z)
      for (int y = lo.y(); y <= hi.y(); ++y)
        for (int x = lo.x(); x <= hi.x(); ++x) {
          std::uint8_t& mk = marked[brick_id(x, y, z)];
          if (mk) continue;
          const Vector3d c = origin_ + brick_len * (Vector3d(x, y, z) + Vector3d::Constant(0.5));
          if (closest_point_on_triangle(c, t[0], t[1], t[2]).squared_distance <= reach * reach) mk = 1;
        }
  }

  // 2. Index grid: allocated bricks get ids; free bricks get the sign of their 6-connected region
  //    (a region of free bricks cannot cross the wall, since a brick holding a wall point is
  //    marked), found by one exact query per region.
  // The store keeps the triangles' tree: for exact queries and the lazy bricks.
  store_ = std::make_unique<Store>(*mesh_);
  lazy_ = options.lazy;
  const TriangleTree& tree = store_->tree;
  brick_index_.assign(nbricks, 0);
  std::int32_t nalloc = 0;
  for (std::size_t b = 0; b < nbricks; ++b) brick_index_[b] = marked[b] ? nalloc++ : kFarOutside;
  {
    std::vector<std::uint8_t> seen(nbricks, 0);
    std::vector<std::size_t> queue;
    for (std::size_t b0 = 0; b0 < nbricks; ++b0) {
      if (marked[b0] || seen[b0]) continue;
      const int bx = static_cast<int>(b0 % nb_.x()), by = static_cast<int>((b0 / nb_.x()) % nb_.y()),
                bz = static_cast<int>(b0 / (static_cast<std::size_t>(nb_.x()) * nb_.y()));
      const Vector3d c = origin_ + brick_len * (Vector3d(bx, by, bz) + Vector3d::Constant(0.5));
      const std::int32_t code = mesh_->signed_from_face(c, tree.nearest(c, -1)).value > 0.0 ? kFarInside : kFarOutside;
      queue.assign(1, b0);
      seen[b0] = 1;
      while (!queue.empty()) {
        const std::size_t b = queue.back();
        queue.pop_back();
        brick_index_[b] = code;
        const int x = static_cast<int>(b % nb_.x()), y = static_cast<int>((b / nb_.x()) % nb_.y()),
                  z = static_cast<int>(b / (static_cast<std::size_t>(nb_.x()) * nb_.y()));
        const int nx[6] = {x - 1, x + 1, x, x, x, x}, ny[6] = {y, y, y - 1, y + 1, y, y},
                  nz[6] = {z, z, z, z, z - 1, z + 1};
        for (int k = 0; k < 6; ++k) {
          if (nx[k] < 0 || ny[k] < 0 || nz[k] < 0 || nx[k] >= nb_.x() || ny[k] >= nb_.y() || nz[k] >= nb_.z()) continue;
          const std::size_t nbk = brick_id(nx[k], ny[k], nz[k]);
          if (marked[nbk] || seen[nbk]) continue;
          seen[nbk] = 1;
          queue.push_back(nbk);
        }
      }
    }
  }

  // 3. Exact signed distances at the nodes of every allocated brick (BrickFiller), bricks shared
  //    by threads -- or, lazily, at a brick's first read (Store::ensure).
  //    Only nodes closer than B = band + cell diagonal (per side) matter: a cell holding a point
  //    of the band has all its corners within B. Farther nodes are clamped to +B_in / -B_out (the
  //    searches are bounded by the larger B, which keeps them cheap near the medial axis of a
  //    tube); a query whose cell has a clamped corner is "far" (every point of that cell is
  //    beyond the band). Eager: a node on the +x/+y/+z face layer of a brick belongs to the
  //    neighbour brick that holds it at index 0; it is computed here only if that brick is free,
  //    and copied from it in 3b otherwise, so no node is computed twice.
  //    Clamped nodes with no face within the bound get their sign in 3c (resolve_signs).
  const double diag = std::sqrt(3.0) * h_;
  clamp_in_ = static_cast<float>((band_ + diag) * (1.0 + 1e-5));
  clamp_out_ = static_cast<float>((band_outside_ + diag) * (1.0 + 1e-5));
  std::vector<Eigen::Vector3i> alloc_pos(static_cast<std::size_t>(nalloc));
  for (int z = 0; z < nb_.z(); ++z)
    for (int y = 0; y < nb_.y(); ++y)
      for (int x = 0; x < nb_.x(); ++x) {
        const std::int32_t id = brick_index_[brick_id(x, y, z)];
        if (id >= 0) alloc_pos[static_cast<std::size_t>(id)] = Eigen::Vector3i(x, y, z);
      }
  stats_.bricks_band = nalloc;
  stats_.bricks_total = static_cast<std::int64_t>(nbricks);
  stats_.lazy = options.lazy;
  if (lazy_) {
    store_->allocate(std::move(alloc_pos));
    stats_.build_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    return;
  }

  // Allocated neighbour brick at offset (dx, dy, dz) in {0, 1}^3, or -1.
  const auto neighbour = [&](const Eigen::Vector3i& b, int dx, int dy, int dz) -> std::int32_t {
    const int x = b.x() + dx, y = b.y() + dy, z = b.z() + dz;
    if (x >= nb_.x() || y >= nb_.y() || z >= nb_.z()) return -1;
    return std::max(brick_index_[brick_id(x, y, z)], -1);
  };
  values_.assign(static_cast<std::size_t>(nalloc) * kBrickSize, 0.0f);
  int threads = options.threads > 0 ? options.threads : static_cast<int>(std::thread::hardware_concurrency());
  threads = std::max(1, std::min(threads, 64));
  if (nalloc < 64) threads = 1;

  // 3a. Node values per brick.
  std::atomic<std::int32_t> next{0};
  run_workers(threads, [&]() {
    BrickFiller filler(tree, *mesh_, h_, clamp_in_, clamp_out_);
    for (;;) {
      const std::int32_t id = next.fetch_add(1);
      if (id >= nalloc) break;
      const Eigen::Vector3i bpos = alloc_pos[static_cast<std::size_t>(id)];
      // Face-layer nodes this brick computes itself (their owner brick is free): bit (dx,dy,dz).
      bool compute_layer[8];
      for (int k = 1; k < 8; ++k) compute_layer[k] = neighbour(bpos, k & 1, (k >> 1) & 1, (k >> 2) & 1) < 0;
      compute_layer[0] = true;
      filler.fill(values_.data() + static_cast<std::size_t>(id) * kBrickSize,
                  origin_ + h_ * (kBrick * bpos).cast<double>(), compute_layer);
    }
  });

  // 3b. Copy face-layer nodes from the allocated neighbour that owns them (read-only there).
  next = 0;
  run_workers(threads, [&]() {
    for (;;) {
      const std::int32_t id = next.fetch_add(1);
      if (id >= nalloc) break;
      const Eigen::Vector3i bpos = alloc_pos[static_cast<std::size_t>(id)];
      float* out = values_.data() + static_cast<std::size_t>(id) * kBrickSize;
      for (int layer = 1; layer < 8; ++layer) {
        const int dx = layer & 1, dy = (layer >> 1) & 1, dz = (layer >> 2) & 1;
        const std::int32_t nid = neighbour(bpos, dx, dy, dz);
        if (nid < 0) continue;
        const float* src = values_.data() + static_cast<std::size_t>(nid) * kBrickSize;
        // Nodes whose index is 8 exactly on the axes of this layer: the owner holds them at 0.
        for (int k = dz ? kBrick : 0; k <= (dz ? kBrick : kBrick - 1); ++k)
          for (int j = dy ? kBrick : 0; j <= (dy ? kBrick : kBrick - 1); ++j)
            for (int i = dx ? kBrick : 0; i <= (dx ? kBrick : kBrick - 1); ++i) {
              const int n = (k * kBrickNodes + j) * kBrickNodes + i;
              const int m = ((dz ? 0 : k) * kBrickNodes + (dy ? 0 : j)) * kBrickNodes + (dx ? 0 : i);
              out[n] = src[m];
            }
      }
    }
  });

  // 3c. Signs of clamped regions without a face in reach.
  next = 0;
  std::atomic<std::int64_t> exact_nodes{0};
  std::vector<std::uint8_t> all_far(static_cast<std::size_t>(nalloc), 0);
  run_workers(threads, [&]() {
    std::int64_t exact_count = 0;
    for (;;) {
      const std::int32_t id = next.fetch_add(1);
      if (id >= nalloc) break;
      const Eigen::Vector3i bpos = alloc_pos[static_cast<std::size_t>(id)];
      bool far = false;
      exact_count += resolve_signs(values_.data() + static_cast<std::size_t>(id) * kBrickSize,
                                   origin_ + h_ * (kBrick * bpos).cast<double>(), h_, tree, *mesh_, clamp_in_,
                                   clamp_out_, &far);
      all_far[static_cast<std::size_t>(id)] = far;
    }
    exact_nodes += exact_count;
  });
  // 4. Release bricks whose nodes are all clamped: every cell of such a brick is "far" and on
  //    one side of the wall (no wall within a cell of a clamped node), so a free-brick sign code
  //    answers the same queries without the 3 kB of values.
  std::int32_t kept = 0;
  for (std::size_t b = 0; b < nbricks; ++b) {
    const std::int32_t id = brick_index_[b];
    if (id < 0) continue;
    const float* src = values_.data() + static_cast<std::size_t>(id) * kBrickSize;
    if (all_far[static_cast<std::size_t>(id)]) {
      brick_index_[b] = src[0] > 0.0f ? kFarInside : kFarOutside;
      continue;
    }
    // Ids were assigned in b order, so kept <= id and the move never overwrites unread bricks.
    if (kept != id) std::copy(src, src + kBrickSize, values_.data() + static_cast<std::size_t>(kept) * kBrickSize);
    brick_index_[b] = kept++;
  }
  values_.resize(static_cast<std::size_t>(kept) * kBrickSize);
  values_.shrink_to_fit();
  data_ = values_.data();

  stats_.bricks_allocated = kept;
  stats_.bricks_total = static_cast<std::int64_t>(nbricks);
  stats_.nodes_exact = exact_nodes.load();
  stats_.memory_bytes = values_.capacity() * sizeof(float) + brick_index_.capacity() * sizeof(std::int32_t);
  stats_.build_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

DistanceSample VesselSdf::sample(const Vector3d& p) const {
  const Vector3d u = (p - origin_) * inv_h_;
  const int ncx = kBrick * nb_.x(), ncy = kBrick * nb_.y(), ncz = kBrick * nb_.z();
  // Written so NaN coordinates fail the test and land in "far outside".
  if (!(u.x() >= 0.0 && u.y() >= 0.0 && u.z() >= 0.0 && u.x() < ncx && u.y() < ncy && u.z() < ncz))
    return {-kFarValue, Vector3d::Zero(), false};
  const int ix = static_cast<int>(u.x()), iy = static_cast<int>(u.y()), iz = static_cast<int>(u.z());
  const std::int32_t code =
      brick_index_[(static_cast<std::size_t>(iz / kBrick) * nb_.y() + iy / kBrick) * nb_.x() + ix / kBrick];
  if (code < 0) return {code == kFarInside ? kFarValue : -kFarValue, Vector3d::Zero(), false};
  int lx = ix % kBrick, ly = iy % kBrick, lz = iz % kBrick;
  const float* c;
  int sy, sz;
  if (lazy_) {
    const int bx = lx / kBlockCells, by = ly / kBlockCells, bz = lz / kBlockCells;
    c = store_->ensure(code, bx + kBlocksPerAxis * (by + kBlocksPerAxis * bz), origin_, h_, clamp_in_, clamp_out_);
    lx -= kBlockCells * bx;
    ly -= kBlockCells * by;
    lz -= kBlockCells * bz;
    sy = kBlockNodes;
    sz = kBlockNodes * kBlockNodes;
  } else {
    c = data_ + static_cast<std::size_t>(code) * kBrickSize;
    sy = kBrickNodes;
    sz = kBrickNodes * kBrickNodes;
  }
  c += (lz * sy + ly) * sy + lx;
  const double fx = u.x() - ix, fy = u.y() - iy, fz = u.z() - iz;
  const float f000 = c[0], f100 = c[1], f010 = c[sy], f110 = c[sy + 1];
  const float f001 = c[sz], f101 = c[sz + 1], f011 = c[sz + sy], f111 = c[sz + sy + 1];
  // A clamped corner means the whole cell lies beyond the band (and on one side of the wall).
  const float fmax = std::max(std::max(std::max(f000, f100), std::max(f010, f110)),
                              std::max(std::max(f001, f101), std::max(f011, f111)));
  const float fmin = std::min(std::min(std::min(f000, f100), std::min(f010, f110)),
                              std::min(std::min(f001, f101), std::min(f011, f111)));
  if (fmax >= clamp_in_ || fmin <= -clamp_out_) return {f000 > 0.0f ? kFarValue : -kFarValue, Vector3d::Zero(), false};
  const double c000 = f000, c100 = f100, c010 = f010, c110 = f110;
  const double c001 = f001, c101 = f101, c011 = f011, c111 = f111;
  // Interpolate along x, then y, then z; the derivative along each axis reuses the partial lerps.
  const double a00 = c000 + fx * (c100 - c000), a10 = c010 + fx * (c110 - c010);
  const double a01 = c001 + fx * (c101 - c001), a11 = c011 + fx * (c111 - c011);
  const double b0 = a00 + fy * (a10 - a00), b1 = a01 + fy * (a11 - a01);
  const double dx0 = (c100 - c000) + fy * ((c110 - c010) - (c100 - c000));
  const double dx1 = (c101 - c001) + fy * ((c111 - c011) - (c101 - c001));
  DistanceSample s;
  s.value = b0 + fz * (b1 - b0);
  s.gradient = inv_h_ * Vector3d(dx0 + fz * (dx1 - dx0), (a10 - a00) + fz * ((a11 - a01) - (a10 - a00)), b1 - b0);
  s.in_band = true;
  return s;
}

}  // namespace endoarch
