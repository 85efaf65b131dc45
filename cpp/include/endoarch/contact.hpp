// Wire-wall contact data: the rigid wall as a signed distance (positive inside the lumen) and its
// implementations, the contact parameters, the collision points along the wire and the per-point
// contact state. The mechanics over them (the wall's expansion per point, the normal and friction
// potential the Newton solver adds to the rod's, the state update after a solve) are in
// wall_contact.hpp. SI units.
#pragma once

#include "endoarch/rod.hpp"

#include <limits>
#include <memory>
#include <vector>

namespace endoarch {

class VesselSdf;

struct WallSample {
  double distance;  // signed, positive inside the lumen, m
  Vec3 normal;      // unit, pointing into the lumen
  bool valid;       // false: the point is far from any wall (distance is a bound)
};

// The rigid wall as seen by the contact solver.
class Wall {
 public:
  virtual ~Wall() = default;
  virtual WallSample sample(const Vec3& p) const = 0;
  // How far outside the lumen the wall still resolves points (a point beyond is "far outside",
  // tunnelled through the wall); infinite for walls without such a limit.
  virtual double outside_reach() const { return std::numeric_limits<double>::infinity(); }
  // Cheaply: p lies outside the lumen beyond outside_reach() (sample() may take an expensive
  // exact query there).
  virtual bool far_outside(const Vec3& p) const { return false; }
  // A lower bound of the true signed distance at the point sample w was taken at (for culling
  // motion tests by the distance's 1-Lipschitz bound): the sample's distance less its largest
  // error; +inf for walls without an outside reach (nothing to cull).
  virtual double distance_lower_bound(const WallSample& w) const { return std::numeric_limits<double>::infinity(); }
  // The wall's curvature at p, whose sample has the unit normal n: the symmetric Hessian of the
  // signed distance restricted to the tangent plane (negative along a concave wall, as inside a
  // tube). By default central differences of the sampled normals at p +- curvature_step() along
  // two tangents; zero where a neighbouring sample is not valid. Bounded to |K| <= kMaxWallCurvature.
  virtual Mat3 curvature(const Vec3& p, const Vec3& n) const;
  // Small against the lumen (0.1 mm by default, for smooth analytic walls); a mesh wall takes
  // about its facet size, which averages the flat facets into the curved wall they tessellate.
  virtual double curvature_step() const { return 1e-4; }
  // 1 / (0.5 mm): sharper edges (a sampled carina) are rounded to this radius.
  static constexpr double kMaxWallCurvature = 2.0e3;
};

// Half-space n . (p - origin) >= 0 (the lumen side); for the validation cases.
class PlaneWall final : public Wall {
 public:
  PlaneWall(const Vec3& origin, const Vec3& normal);
  WallSample sample(const Vec3& p) const override;
  Mat3 curvature(const Vec3&, const Vec3&) const override { return Mat3::Zero(); }

 private:
  Vec3 origin_, normal_;
};

// A vessel mesh through its narrow-band distance field (fast path) or the exact FCL path; points
// outside the mesh beyond the field's band fall back to the exact path.
class VesselWall final : public Wall {
 public:
  VesselWall(std::shared_ptr<const VesselSdf> sdf, bool exact);
  WallSample sample(const Vec3& p) const override;
  double outside_reach() const override;
  bool far_outside(const Vec3& p) const override;
  double distance_lower_bound(const WallSample& w) const override;
  // The mesh's median edge length, within [1, 4] grid spacings (the differences stay in the band).
  double curvature_step() const override { return curvature_step_; }
  const std::shared_ptr<const VesselSdf>& sdf() const { return sdf_; }

 private:
  std::shared_ptr<const VesselSdf> sdf_;
  bool exact_;
  double curvature_step_;
};

struct ContactParams {
  double friction = 0.1;              // Coulomb mu
  // k_n, k_t: moderate on purpose. Accuracy comes from the multiplier update (the penetration
  // after a substep is set by the force change within it, ~1 um per 0.01 N), while a stiffer
  // penalty only makes the Newton line search cut its steps (measured: 1e6 N/m costs 9x the
  // backtracks of 1e4 N/m with the same worst penetration).
  double normal_stiffness = 1e4;      // N/m
  double tangential_stiffness = 1e4;  // N/m (elastic slip in stick = f_t / k_t)
  double alarm_distance = 0.5e-3;     // points farther than this (plus the motion bound) skip the potential, m
  // Second-order wall expansion (wall_contact.hpp) for points whose gap is below this when the wall is
  // sampled for them; 0 = tangent planes only (the simpler formulation, for comparison), m.
  double curvature_range = 1.0e-3;
  void validate() const;
};

// A material point on element `element` at parameter t in [0, 1] with the local wire radius.
struct CollisionPoint {
  int element = 0;
  double t = 0.0;
  double radius = 0.0;
};

// Points along the whole wire: at every node and in between, spaced at most tip_spacing within
// tip_length of the tip and at most shaft_spacing elsewhere (so a chord cannot cut into the wall).
std::vector<CollisionPoint> collision_points(const RodModel& model, double tip_length,
                                             double tip_spacing, double shaft_spacing);

// Per-point contact state and the last step's result.
struct ContactState {
  double multiplier = 0.0;       // lambda, N
  double normal_force = 0.0;     // f_n at the end of the last step, N
  Vec3 anchor = Vec3::Zero();    // stick point on the wall
  bool has_anchor = false;
  // linearisation of the wall for the current substep
  Vec3 lin_point = Vec3::Zero();
  Vec3 lin_normal = Vec3::Zero();
  Mat3 lin_curvature = Mat3::Zero();
  double lin_distance = 0.0;
  bool lin_valid = false;
  // how far the point may move from lin_point before it could be beyond the wall's outside reach
  double lin_reach = 0.0;
  // results of the last step
  Vec3 position = Vec3::Zero();
  Vec3 normal = Vec3::Zero();
  Vec3 tangential_force = Vec3::Zero();
  double gap = 0.0;
  bool active = false;
};

// Contact record for output.
struct ContactRecord {
  int point;               // index into the collision points
  Vec3 position;           // m
  Vec3 normal;             // into the lumen
  double normal_force;     // N, >= 0
  Vec3 tangential_force;   // N, on the wire
  double gap;              // m, negative = penetration
};

}  // namespace endoarch
