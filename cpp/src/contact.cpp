#include "endoarch/contact.hpp"

#include "endoarch/vessel.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

namespace endoarch {

PlaneWall::PlaneWall(const Vec3& origin, const Vec3& normal) : origin_(origin), normal_(normal) {
  if (!origin.allFinite() || !normal.allFinite() || normal.norm() < 1e-12)
    throw std::invalid_argument("plane wall: origin and normal must be finite, normal non-zero");
  normal_.normalize();
}

WallSample PlaneWall::sample(const Vec3& p) const { return {normal_.dot(p - origin_), normal_, true}; }

VesselWall::VesselWall(std::shared_ptr<const VesselSdf> sdf, bool exact) : sdf_(std::move(sdf)), exact_(exact) {
  if (!sdf_) throw std::invalid_argument("vessel wall: distance field is null");
  const VesselMeshData& mesh = sdf_->mesh()->data();
  std::vector<double> edges;
  edges.reserve(3 * mesh.faces.rows());
  for (Eigen::Index f = 0; f < mesh.faces.rows(); ++f)
    for (int j = 0; j < 3; ++j)
      edges.push_back((mesh.vertices.row(mesh.faces(f, j)) - mesh.vertices.row(mesh.faces(f, (j + 1) % 3))).norm());
  std::nth_element(edges.begin(), edges.begin() + edges.size() / 2, edges.end());
  curvature_step_ = std::clamp(edges[edges.size() / 2], sdf_->spacing(), 4.0 * sdf_->spacing());
}

WallSample VesselWall::sample(const Vec3& p) const {
  DistanceSample s = exact_ ? sdf_->sample_exact(p) : sdf_->sample(p);
  // Outside the mesh beyond the field's band (a point that was driven through the wall): an
  // exact query still knows the distance and the way back.
  if (!s.in_band && s.value < 0.0) s = exact_ ? sdf_->sample_exact(p) : sdf_->exact(p);
  WallSample w{s.value, Vec3::Zero(), s.in_band};
  const double g = s.gradient.norm();
  if (s.in_band && g > 1e-12) w.normal = s.gradient / g;
  else w.valid = false;
  return w;
}

double VesselWall::outside_reach() const { return sdf_->band_outside(); }

Mat3 Wall::curvature(const Vec3& p, const Vec3& n) const {
  // dn/dp by central differences (n = grad d / |grad d| and |grad d| = 1 for a distance, so this
  // is the Hessian of d up to the sampling), symmetrised and projected on the tangent plane.
  // Only its tangential columns survive the projection, P sym(K) P = P sym(K P) P, so the
  // differences run along two tangents t1, t2 (four samples, not six): K P = sum_j (K t_j) t_j^T.
  const double h = curvature_step();
  int least;  // the axis least aligned with n
  n.cwiseAbs().minCoeff(&least);
  const Vec3 t1 = n.cross(Vec3::Unit(least)).normalized();
  const Vec3 t2 = n.cross(t1);
  Mat3 k = Mat3::Zero();
  for (const Vec3& t : {t1, t2}) {
    const WallSample a = sample(p + h * t), b = sample(p - h * t);
    if (!a.valid || !b.valid) return Mat3::Zero();
    k += ((a.normal - b.normal) / (2.0 * h)) * t.transpose();
  }
  const Mat3 pt = Mat3::Identity() - n * n.transpose();
  k = pt * (0.5 * (k + k.transpose())) * pt;
  const double size = k.norm();  // Frobenius: bounds every eigenvalue
  if (size > kMaxWallCurvature) k *= kMaxWallCurvature / size;
  return k;
}

double VesselWall::distance_lower_bound(const WallSample& w) const {
  // A trilinear interpolant of exact distances at the grid nodes is a convex combination of
  // values within a cell diagonal of the point: off by at most that diagonal. Inside beyond the
  // band (not valid) the distance is at least the band.
  const double error = exact_ ? 0.0 : std::sqrt(3.0) * sdf_->spacing();
  return (w.distance > 0.0 ? std::min(w.distance, sdf_->band()) : w.distance) - error;
}

bool VesselWall::far_outside(const Vec3& p) const {
  const DistanceSample s = sdf_->sample(p);
  return !s.in_band && s.value < 0.0;
}

void ContactParams::validate() const {
  auto positive = [](double v, const char* name) {
    if (!(std::isfinite(v) && v > 0.0))
      throw std::invalid_argument(std::string(name) + " must be a finite number > 0, got " + std::to_string(v));
  };
  if (!(std::isfinite(friction) && friction >= 0.0))
    throw std::invalid_argument("friction must be a finite number >= 0, got " + std::to_string(friction));
  positive(normal_stiffness, "normal_stiffness");
  positive(tangential_stiffness, "tangential_stiffness");
  positive(alarm_distance, "alarm_distance");
  if (!(std::isfinite(curvature_range) && curvature_range >= 0.0))
    throw std::invalid_argument("curvature_range must be a finite number >= 0, got " + std::to_string(curvature_range));
}

std::vector<CollisionPoint> collision_points(const RodModel& model, double tip_length,
                                             double tip_spacing, double shaft_spacing) {
  if (!(tip_spacing > 0.0) || !(shaft_spacing > 0.0) || !(tip_length >= 0.0))
    throw std::invalid_argument("collision point spacings must be > 0 and tip_length >= 0");
  std::vector<CollisionPoint> points;
  const double tip_start = model.abscissa.back() - tip_length;
  for (int e = 0; e < model.num_elements(); ++e) {
    const double s0 = model.abscissa[e], s1 = model.abscissa[e + 1];
    const double spacing = s1 > tip_start ? tip_spacing : shaft_spacing;
    const int pieces = std::max(1, static_cast<int>(std::ceil((s1 - s0) / spacing - 1e-9)));
    const double r0 = model.node_radius[e], r1 = model.node_radius[e + 1];
    for (int k = 0; k < pieces; ++k) {
      const double t = static_cast<double>(k) / pieces;
      points.push_back({e, t, std::min(r0, r1)});
    }
  }
  points.push_back({model.num_elements() - 1, 1.0, model.node_radius.back()});
  return points;
}

}  // namespace endoarch
