// Vessel geometry for the contact pipeline: a rigid, static, watertight triangle mesh of the
// lumen wall, exact distance queries through FCL, and a narrow-band signed distance field (SDF)
// for the per-substep fast path.
//
// Units: SI metres throughout (the Python boundary converts the anatomy's millimetres).
// Sign convention: the signed distance phi is POSITIVE INSIDE the lumen (phi = distance from an
// interior point to the wall), negative outside the mesh; grad(phi) therefore points away from
// the wall into the lumen, i.e. it is the direction a contact force pushes a wire point.
//
// Model/state split: VesselMesh and VesselSdf are immutable once built and are shared by many
// simulations through std::shared_ptr<const ...>; every query is const. VesselSdf::sample only
// reads plain arrays (thread-safe); concurrent FCL queries on one BVH are read-only too, but that
// is assumed from FCL's const interface, not yet tested.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>

#include <array>
#include <cstdint>
#include <memory>
#include <vector>

namespace endoarch {

// Row-major so a C-ordered (n, 3) numpy array maps onto it without a copy.
using MeshVertices = Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor>;
using MeshFaces = Eigen::Matrix<int, Eigen::Dynamic, 3, Eigen::RowMajor>;

// Plain input data: vertex positions [m] and triangles (vertex indices, 0-based).
struct VesselMeshData {
  MeshVertices vertices;
  MeshFaces faces;
};

// Which feature of a triangle holds the closest point (the sign test needs it).
enum class TriangleFeature : std::uint8_t { kFace, kEdge01, kEdge12, kEdge20, kVertex0, kVertex1, kVertex2 };

struct TriangleClosest {
  Eigen::Vector3d point;   // closest point on the triangle
  double squared_distance;
  TriangleFeature feature;
};

// Exact closest point of p on triangle (a, b, c), with the Voronoi region it lies in.
TriangleClosest closest_point_on_triangle(const Eigen::Vector3d& p, const Eigen::Vector3d& a,
                                          const Eigen::Vector3d& b, const Eigen::Vector3d& c);

// Unsigned closest-point query.
struct MeshClosest {
  double distance;        // unsigned, >= 0 [m]
  Eigen::Vector3d point;  // closest point on the wall
  int face;               // index of a face that holds it (into the oriented faces)
};

// Signed query (exact path and SDF path share this type, so the contact code can switch paths).
struct DistanceSample {
  double value;              // phi [m], > 0 inside the lumen
  Eigen::Vector3d gradient;  // grad(phi): unit for the exact path; trilinear-interpolant gradient
                             // (|g| ~ 1, not renormalised) for the SDF path; zero when far
  bool in_band;              // false: value is only a far sentinel (see VesselSdf)
};

// The validated, outward-oriented lumen mesh with its FCL bounding-volume hierarchy (built on
// the first exact query: most vessels only ever answer through their distance field).
//
// Validation (std::invalid_argument, message says what is wrong, for the bindings' ValueError):
// empty input, non-finite vertices, face indices out of range, degenerate (zero-area or
// repeated-index) faces, boundary edges (not watertight), edges shared by more than two faces
// (not manifold), edges traversed twice in the same direction (inconsistent orientation), zero
// enclosed volume. Vertex-manifoldness (two fans touching at one vertex) is not checked.
// Orientation: the mesh must enclose the lumen with outward normals (signed volume > 0). A
// consistently INWARD mesh is accepted and flipped (each face's last two indices swapped);
// orientation_flipped() reports it and data() returns the flipped faces.
//
// Inside test: the angle-weighted pseudo-normal of the closest feature (face, edge or vertex;
// Baerentzen & Aanaes 2005) -- exact for a watertight, consistently oriented mesh, O(1) on top
// of the closest-point query, unlike a winding number that needs a sum over the whole mesh.
class VesselMesh {
 public:
  VesselMesh(const MeshVertices& vertices, const MeshFaces& faces);
  explicit VesselMesh(const VesselMeshData& data);
  ~VesselMesh();
  VesselMesh(VesselMesh&&) noexcept;
  VesselMesh& operator=(VesselMesh&&) noexcept;
  VesselMesh(const VesselMesh&) = delete;
  VesselMesh& operator=(const VesselMesh&) = delete;

  const VesselMeshData& data() const;  // faces as oriented (possibly flipped)
  int num_vertices() const;
  int num_faces() const;
  bool orientation_flipped() const;
  double volume() const;  // enclosed lumen volume [m^3], > 0
  double area() const;    // wall area [m^2]
  const Eigen::AlignedBox3d& bounds() const;
  const Eigen::Vector3d& face_normal(int f) const;  // outward unit normal
  // Corners of every (oriented) face, in face order: what the distance field's own tree indexes.
  const std::vector<std::array<Eigen::Vector3d, 3>>& triangles() const;

  // Outward angle-weighted pseudo-normal of a triangle feature (unit).
  const Eigen::Vector3d& pseudo_normal(int face, TriangleFeature feature) const;

  // Exact queries, FCL as the geometric engine (OBBRSS BVH, exact point-triangle distance);
  // tens of microseconds each: the reference path and the refinement of points in contact.
  // A point more than 1e9 bounding-box diagonals from the box, where FCL's face choice drowns
  // in rounding, is answered as outside, its closest point the mesh's support vertex in its
  // direction (exact to the rounding of the distance there; a distance that overflows a double
  // reads as the largest double).
  MeshClosest closest(const Eigen::Vector3d& p) const;
  DistanceSample signed_distance(const Eigen::Vector3d& p) const;  // in_band is always true
  bool contains(const Eigen::Vector3d& p) const { return signed_distance(p).value > 0.0; }

  // Signed distance (value and outward sign) of p given its closest point on `face`;
  // used by signed_distance() and by the SDF build, which finds the closest face itself.
  DistanceSample signed_from_face(const Eigen::Vector3d& p, int face) const;

  struct Impl;

 private:
  std::unique_ptr<Impl> impl_;
};

struct SdfOptions {
  double spacing = 2.5e-4;  // grid spacing h [m] (0.25 mm); at most min(band, band_outside)
  double band = 2.0e-3;     // every point inside the lumen within `band` of the wall is covered [m]
  // Every point OUTSIDE the mesh within `band_outside` of the wall is covered [m]. Thinner than
  // the inside band by default: a wire point never gets more than ~0.5 mm past the wall, and the
  // outer shell is a third of the build time and memory.
  double band_outside = 1.0e-3;
  int threads = 0;  // build threads; 0 = std::thread::hardware_concurrency()
  // Lazy: only the brick index (which bricks hold band points, and the side of the others) is
  // built up front; node values are computed a block (an eighth of a brick) at a time, on the
  // first query that reads it. A wire visits a small part of the lumen, so a new vessel costs a
  // fraction of the eager build, and resident memory grows only with the blocks read. Values are
  // those of the eager build (up to float rounding where two faces tie for the nearest).
  bool lazy = false;
};

struct SdfStats {
  std::int64_t bricks_allocated = 0;  // bricks holding node values (lazy: those read so far)
  std::int64_t blocks_built = 0;      // lazy: blocks (8 per brick, 5^3 nodes each) built so far
  std::int64_t bricks_band = 0;       // bricks that may hold band points (all of them built when eager)
  std::int64_t bricks_total = 0;      // size of the dense brick index grid
  std::int64_t nodes_exact = 0;       // nodes holding an exact value (the rest are clamped; lazy:
                                      // per block, so nodes two blocks share count twice)
  std::size_t memory_bytes = 0;       // brick values (lazy: those built) + index grid
  double build_seconds = 0.0;         // construction
  double lazy_build_seconds = 0.0;    // lazy: time spent building bricks on first read so far
  bool lazy = false;
};

// Narrow-band signed distance field of a VesselMesh, built once per mesh.
//
// "In the band" means -band_outside < phi < band (inside band, outside band of SdfOptions).
//
// Layout: a regular grid of spacing h over the mesh bounds padded by max(band, band_outside) + 2h,
// grouped in bricks of 8^3 cells. A dense int32 index grid of bricks points to the allocated
// bricks; each allocated brick stores its own 9^3 node values (float, shared faces duplicated) so
// a query reads one brick only. A brick is allocated when it may hold a point of the band; its
// nodes within the band grown by a cell diagonal hold EXACT signed distances to the mesh (own
// AABB tree + the mesh's pseudo-normal sign), farther nodes a signed clamp value (their cells are
// all "far"). Bricks that are not allocated (or whose nodes all came out clamped) carry only a
// sign (flood fill of the free bricks, one exact sign query per connected region).
//
// Build: per brick, the triangles that can be nearest to one of its nodes within the clamp
// distance are gathered once from the tree, then narrowed per sub-block of 4^3 nodes with a
// Lipschitz bound from the sub-block centre; each node scans its sub-block's short list, seeded
// with the previous node's triangle. Each node is computed once (a brick copies its +x/+y/+z face
// layer from the allocated neighbours). Exact: the same values as a full nearest search.
// Lazy (SdfOptions::lazy): steps up to the brick index run at construction; values are stored
// per block instead: a brick's 2 x 2 x 2 blocks of 4^3 cells hold 5^3 nodes each (the middle
// node layer twice), so every cell lies in one block, and a block's nodes are computed (one
// candidate list from the tree, then the per-node scans) when sample() first reads it, under a
// lock, and published to other readers only when complete. A wire reads about half of the
// blocks of the bricks it passes. Each block's values are a function of the mesh and the block
// alone (a fresh search per block), so they do not depend on the order of the reads: the same
// queries give the same bits. They equal the eager build's up to float rounding where two faces
// tie for the nearest (the eager build carries its search hint from brick to brick).
//
// sample(p): O(1), no heap allocation once its brick is built; trilinear value and gradient of the interpolant. Outside
// the band's bricks it returns in_band = false, gradient 0 and value = +kFarValue (far inside
// the lumen) or -kFarValue (outside the mesh or outside the grid); the true phi is then >= band()
// or <= -band_outside(). Accuracy inside the band: see tests/cpp/test_vessel.cpp (error
// O(h * (h*curvature + facet angle)); near the medial axis of thin tubes the field has a kink and
// the error is O(h)).
class VesselSdf {
 public:
  static constexpr double kFarValue = 1.0;  // [m]: larger than any anatomy
  static constexpr int kBrick = 8;                 // cells per brick edge
  static constexpr int kBrickNodes = kBrick + 1;   // nodes per brick edge
  static constexpr int kBrickSize = kBrickNodes * kBrickNodes * kBrickNodes;

  explicit VesselSdf(std::shared_ptr<const VesselMesh> mesh, const SdfOptions& options = {});
  ~VesselSdf();
  VesselSdf(const VesselSdf&) = delete;
  VesselSdf& operator=(const VesselSdf&) = delete;

  DistanceSample sample(const Eigen::Vector3d& p) const;
  // The exact FCL path through the same interface (keeps the reference selectable).
  DistanceSample sample_exact(const Eigen::Vector3d& p) const { return mesh_->signed_distance(p); }
  // Exact as well, by the field's own triangle tree (the closest face, then the FCL path's sign
  // rule): for the few queries beyond the band, without building FCL's hierarchy for them.
  DistanceSample exact(const Eigen::Vector3d& p) const;

  const std::shared_ptr<const VesselMesh>& mesh() const { return mesh_; }
  double spacing() const { return h_; }
  double band() const { return band_; }                  // inside band [m]
  double band_outside() const { return band_outside_; }  // outside band [m]
  const Eigen::Vector3d& origin() const { return origin_; }  // position of grid node (0, 0, 0)
  Eigen::Vector3i node_counts() const { return 8 * nb_ + Eigen::Vector3i::Ones(); }
  SdfStats stats() const;  // a snapshot (a lazy field's figures grow with its use)
  bool lazy() const { return lazy_; }

  struct Store;

 private:
  static constexpr std::int32_t kFarOutside = -1;  // index-grid codes of free bricks
  static constexpr std::int32_t kFarInside = -2;

  std::shared_ptr<const VesselMesh> mesh_;
  double h_ = 0.0, inv_h_ = 0.0, band_ = 0.0, band_outside_ = 0.0;
  // A stored value >= clamp_in_ or <= -clamp_out_ marks a node beyond the band + cell diagonal.
  float clamp_in_ = 0.0f, clamp_out_ = 0.0f;
  Eigen::Vector3d origin_ = Eigen::Vector3d::Zero();
  Eigen::Vector3i nb_ = Eigen::Vector3i::Zero();  // bricks per axis
  std::vector<std::int32_t> brick_index_;        // nb_x * nb_y * nb_z, x fastest
  std::vector<float> values_;                     // eager: kBrickSize per allocated brick, x fastest
  const float* data_ = nullptr;                   // eager: values_.data()
  std::unique_ptr<Store> store_;                  // triangles, their tree, the lazy blocks
  bool lazy_ = false;
  SdfStats stats_;
};

}  // namespace endoarch
