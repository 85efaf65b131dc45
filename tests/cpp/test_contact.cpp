// Wire-wall contact and friction against closed-form answers (the validation cases of
// docs/physics.md: 7, 8, 9).
#include "endoarch/rod_system.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <memory>

using namespace endoarch;

namespace {

constexpr double kPi = 3.14159265358979323846;
const double kEI = 60e9 * 0.25 * kPi * std::pow(0.445e-3, 4);  // sample wire, 1.8479e-3 N m^2

// Inside of a torus about the z axis (centerline radius rc, tube radius rt): exact signed distance.
class TorusWall final : public Wall {
 public:
  TorusWall(double rc, double rt) : rc_(rc), rt_(rt) {}
  WallSample sample(const Vec3& p) const override {
    const double rho = std::hypot(p.x(), p.y());
    const Vec3 radial = rho > 0 ? Vec3(p.x() / rho, p.y() / rho, 0) : Vec3::UnitX();
    const Vec3 centre = rc_ * radial;  // nearest centerline point
    const Vec3 off = p - centre;
    const double r = off.norm();
    return {rt_ - r, r > 0 ? Vec3(-off / r) : Vec3::UnitZ(), true};
  }

 private:
  double rc_, rt_;
};

}  // namespace

TEST(Contact, Case7TipForceOnAFrictionlessPlane) {
  // Tip pushed onto a plane by delta: F = 3 EI delta / L^3 = 5.5437e-3 N (L = 100 mm, delta = 1 mm).
  const double length = 0.1, delta = 1e-3, r = 0.445e-3;
  RodSystem rod(build_rod_model(WireSpec::straight_sample(length), 20));
  rod.clamp(0, Pose{});
  ContactParams params;
  params.friction = 0.0;
  // Lumen side y <= r - delta: the free tip (y = 0) would penetrate by delta.
  auto wall = std::make_shared<PlaneWall>(Vec3(0, r - delta, 0), Vec3(0, -1, 0));
  rod.set_wall(wall, params, {CollisionPoint{19, 1.0, r}});
  const SolveReport rep = rod.solve_static(1);
  ASSERT_TRUE(rep.ok()) << rep.message();
  std::vector<ContactRecord> contacts;
  rod.contacts(contacts);
  ASSERT_EQ(contacts.size(), 1u);
  // Linear theory; the geometrically exact answer differs by O((delta/L)^2) = 1e-4.
  EXPECT_NEAR(contacts[0].normal_force, 3 * kEI * delta / std::pow(length, 3), 0.005 * 5.5437e-3);
  EXPECT_NEAR(contacts[0].normal_force, 5.5437e-3, 0.005 * 5.5437e-3);
  EXPECT_NEAR(rod.state().position.back().y(), -delta, 1e-7);  // penetration < 0.1 um
  EXPECT_LT(std::abs(contacts[0].gap), 1e-7);
}

TEST(Contact, PressedInContactRaisesItsMultiplierWithinTheStep) {
  // A 20 mm cantilever whose tip rests on a plane and is pushed into it by 2 N in one dynamic
  // step. The penalty alone presses it 2 N / k_n = 0.2 mm in, twice the 0.1 mm the step accepts:
  // the step raises the multiplier to the force it found and solves again.
  const double length = 0.02, r = 0.445e-3, push = 2.0;
  RodSystem rod(build_rod_model(WireSpec::straight_sample(length), 10));
  rod.clamp(0, Pose{});
  ContactParams params;
  params.friction = 0.0;
  ASSERT_GT(push / params.normal_stiffness, 1e-4);
  rod.set_wall(std::make_shared<PlaneWall>(Vec3(0, -r, 0), Vec3(0, 1, 0)), params, {CollisionPoint{9, 1.0, r}});
  rod.set_node_force(10, Vec3(0, -push, 0));
  const SolveReport rep = rod.step(1e-2);
  ASSERT_TRUE(rep.ok()) << rep.message();
  EXPECT_EQ(rep.multiplier_updates, 1);
  std::vector<ContactRecord> contacts;
  rod.contacts(contacts);
  ASSERT_EQ(contacts.size(), 1u);
  // The wall carries the push but what the cantilever's bending takes over the remaining press-in
  // (3 EI / L^3 = 693 N/m times tens of micrometres: below 0.5%).
  EXPECT_NEAR(contacts[0].normal_force, push, 0.005 * push);
  EXPECT_GT(contacts[0].gap, -5e-5);
  EXPECT_LT(contacts[0].gap, 0.0);
}

namespace {

// A free 20 mm rod lying along the slope of a plane tilted by alpha, gravity on; returns the
// tip velocity along the slope after `seconds` and the mean acceleration over the last half.
void slide_on_incline(double alpha_deg, double mu, double seconds, double& velocity, double& accel) {
  const double r = 0.445e-3, alpha = alpha_deg * kPi / 180.0, dt = 1e-3;
  RodSystem rod(build_rod_model(WireSpec::straight_sample(0.02), 10));
  RodState s = rod.state();
  for (auto& x : s.position) x.y() = r;  // resting on the plane y = 0
  rod.set_state(s);
  rod.damping_rate = 0.0;
  rod.set_gravity(9.81 * Vec3(std::sin(alpha), -std::cos(alpha), 0));  // slope = +x
  ContactParams params;
  params.friction = mu;
  rod.set_wall(std::make_shared<PlaneWall>(Vec3::Zero(), Vec3::UnitY()), params,
               collision_points(rod.model(), 0.0, 1e-3, 1e-3));
  const int steps = static_cast<int>(seconds / dt + 0.5);
  double v_half = 0.0;
  for (int k = 1; k <= steps; ++k) {
    const SolveReport rep = rod.step(dt);
    ASSERT_TRUE(rep.ok()) << rep.message();
    if (k == steps / 2) v_half = rod.state().velocity.back().x();
  }
  velocity = rod.state().velocity.back().x();
  accel = (velocity - v_half) / (seconds / 2);
}

}  // namespace

TEST(Contact, Case8StickOrSlipOnAnIncline) {
  // mu = 0.3: sticks iff tan(alpha) <= mu (critical 16.70 deg); at 20 deg it slides with
  // a = g (sin alpha - mu cos alpha) = 0.5897 m/s^2.
  double v, a;
  slide_on_incline(15.0, 0.3, 0.2, v, a);
  EXPECT_LT(std::abs(v), 1e-5) << "15 deg must stick";  // the first (friction-free) step alone gives 0.0025 m/s
  slide_on_incline(20.0, 0.3, 0.2, v, a);
  EXPECT_NEAR(a, 0.5897, 0.01 * 0.5897) << "20 deg must slide";
  EXPECT_GT(v, 0.1);
}

TEST(Contact, Case9StraightWireInACurvedTube) {
  // Planar torus, Rc = 50 mm, rt = 1 mm, clearance c = rt - r: a straight-at-rest wire lies on the
  // outer wall with curvature 1 / (Rc + c), bending moment EI / (Rc + c) = 0.036552 N m.
  const double rc = 0.05, rt = 1e-3, r = 0.445e-3;
  // Three quarters of a turn, clamped tangent to the outer wall at phi = 0 (no load from the clamp
  // if the wire conforms); the free distal end cannot carry a moment, so it springs towards the
  // inner side and presses its tip onto the outer wall. Away from that end zone the wire must lie
  // on the outer wall with the curvature of the wall.
  const double ro = rc + rt - r;  // radius of the outer-wall contact line
  const double length = 1.5 * kPi * ro;
  const int ne = 120;
  RodSystem rod(build_rod_model(WireSpec::straight_sample(length), ne));
  RodState s = rod.state();
  for (int i = 0; i <= ne; ++i) {  // start on the centerline circle, tangent to it
    const double phi = rod.model().abscissa[i] / ro;
    s.position[i] = Vec3(rc * std::cos(phi), rc * std::sin(phi), 0);
    s.orientation[i] = Quat(Eigen::AngleAxisd(phi + kPi / 2, Vec3::UnitZ()));
  }
  s.position[0] = Vec3(ro, 0, 0);
  rod.set_state(s);
  rod.clamp(0, Pose{Vec3(ro, 0, 0), s.orientation[0]});
  ContactParams params;
  params.friction = 0.0;
  rod.set_wall(std::make_shared<TorusWall>(rc, rt), params, collision_points(rod.model(), 0.0, 1e-3, 1e-3));
  const SolveReport rep = rod.solve_static(1);
  ASSERT_TRUE(rep.ok()) << rep.message();
  std::vector<ElementStrain> strains;
  rod.element_strains(strains);
  const double expected = kEI / ro;
  EXPECT_NEAR(expected, 0.036552, 1e-5);
  for (int e = 0; e < ne / 2; ++e) {  // first half: far from the free end
    const double m = strains[e].moment.tail<2>().norm();
    EXPECT_NEAR(m, expected, 0.002 * expected) << "element " << e;
  }
  for (int i = 0; i <= ne / 2; ++i) {
    const Vec3& x = rod.state().position[i];
    EXPECT_NEAR(std::hypot(x.x(), x.y()), ro, 1e-6) << "node " << i;  // on the outer wall
  }

  // A wire whose rest shape IS the centerline arc feels no contact force at all.
  std::vector<Vec3> pos;
  std::vector<Quat> quat;
  for (int i = 0; i <= ne; ++i) {
    const double phi = (0.5 * kPi) * i / ne;
    pos.emplace_back(rc * std::cos(phi), rc * std::sin(phi), 0);
    quat.emplace_back(Eigen::AngleAxisd(phi + kPi / 2, Vec3::UnitZ()));
  }
  RodSystem arc(build_rod_model_from_rest_shape(pos, quat, WireSpec::straight_sample(1.0).sections[0]));
  arc.set_wall(std::make_shared<TorusWall>(rc, rt), params, collision_points(arc.model(), 0.0, 1e-3, 1e-3));
  for (int k = 0; k < 20; ++k) ASSERT_TRUE(arc.step(2e-3).ok());
  std::vector<ContactRecord> contacts;
  arc.contacts(contacts);
  for (const auto& c : contacts) EXPECT_EQ(c.normal_force, 0.0);
  EXPECT_LT(arc.kinetic_energy() + arc.elastic_energy(), 1e-20);
}

namespace {

// Clamped wire pushed against a rigid wall normal to its axis (validation case 5): the clamp
// advances by `push` towards the wall in load steps; returns the wall's normal force on the tip.
double buckling_force(double mu, double push) {
  const double length = 0.1, r = 0.445e-3;
  RodSystem rod(build_rod_model(WireSpec::straight_sample(length), 40));
  rod.clamp(0, Pose{});
  rod.set_node_force(40, Vec3(0, 1e-5, 0));  // imperfection that picks the buckling direction
  ContactParams params;
  params.friction = mu;
  params.normal_stiffness = 1e6;
  params.tangential_stiffness = 1e6;
  // wall plane x = L + r (lumen side x < L + r): touching at rest
  rod.set_wall(std::make_shared<PlaneWall>(Vec3(length + r, 0, 0), Vec3(-1, 0, 0)), params,
               {CollisionPoint{39, 1.0, r}});
  rod.clamp(0, Pose{Vec3(push, 0, 0), Quat::Identity()});
  const SolveReport rep = rod.solve_static(40);
  EXPECT_TRUE(rep.ok()) << rep.message();
  std::vector<ContactRecord> contacts;
  rod.contacts(contacts);
  return contacts.empty() ? 0.0 : contacts[0].normal_force;
}

}  // namespace

TEST(Contact, Case5BucklingAgainstAWall) {
  // Frictionless: the tip slides, clamped-free buckling at pi^2 EI / (2L)^2 = 0.45595 N. The
  // post-buckling path is flat to first order (P / P_cr = 1 + (pi delta / 4L)^2 / 8 ~ 1.0003 at
  // a 2 mm push), so the wall force must sit at P_cr.
  const double p_free = kPi * kPi * kEI / (4 * 0.01);
  EXPECT_NEAR(p_free, 0.45595, 1e-4);
  EXPECT_NEAR(buckling_force(0.0, 2e-3), p_free, 0.02 * p_free);
  // With enough friction the tip sticks (pinned): clamped-pinned buckling at 20.19 EI / L^2 = 3.73 N.
  EXPECT_NEAR(buckling_force(1.0, 2e-3), 20.19 * kEI / 0.01, 0.03 * 3.73);
}

namespace {

// Inside of a straight tube along z (radius rt): exact signed distance rt - rho.
class TubeWall : public Wall {
 public:
  explicit TubeWall(double rt) : rt_(rt) {}
  WallSample sample(const Vec3& p) const override {
    const double rho = std::hypot(p.x(), p.y());
    return {rt_ - rho, rho > 0 ? Vec3(-p.x() / rho, -p.y() / rho, 0) : Vec3::UnitX(), true};
  }

 private:
  double rt_;
};

}  // namespace

TEST(Contact, WallCurvatureOfATubeIsItsShapeOperator) {
  // Inside a tube the distance rt - rho has the Hessian -(1/rho) e_theta e_theta^T: concave around
  // the lumen, flat along the axis and across the wall. Central differences of the normals over
  // h = 1 mm at rho = 8 mm: within 1%.
  struct CoarseTube : TubeWall {
    CoarseTube() : TubeWall(10e-3) {}
    double curvature_step() const override { return 1e-3; }
  } const tube;
  const Vec3 p(8e-3 / std::sqrt(2.0), 8e-3 / std::sqrt(2.0), 0.3e-3);
  const WallSample w = tube.sample(p);
  const Mat3 k = tube.curvature(p, w.normal);
  const Vec3 e_theta = Vec3(-1, 1, 0).normalized();
  EXPECT_NEAR(e_theta.dot(k * e_theta), -1.0 / 8e-3, 0.01 / 8e-3);
  EXPECT_LT((k * w.normal).norm(), 1e-9);             // nothing across the wall
  EXPECT_LT((k * Vec3::UnitZ()).norm(), 1e-9);       // nor along the axis
  EXPECT_LT((k - k.transpose()).norm(), 1e-12);
  // A lumen tighter than the bound's radius (0.5 mm) is rounded to it.
  const TubeWall thin(0.3e-3);
  const Vec3 q(0.2e-3, 0, 0);
  const Mat3 kt = thin.curvature(q, thin.sample(q).normal);
  EXPECT_NEAR(kt.norm(), Wall::kMaxWallCurvature, 1e-6 * Wall::kMaxWallCurvature);
  // A plane has none.
  const PlaneWall plane(Vec3::Zero(), Vec3(0, 1, 1));
  EXPECT_EQ(plane.curvature(p, Vec3(0, 1, 1).normalized()).norm(), 0.0);
}

TEST(Contact, CurvedWallContactHessianMatchesTheGradient) {
  // A wire pressed onto the inside of a 2 mm tube, with friction: after a few steps its contacts
  // have multipliers, anchors and second-order wall expansions. The assembled Hessian must be the
  // derivative of the assembled gradient (central differences of the translations), the
  // expansions must carry the tube's curvature, and the curvature term must be in the Hessian.
  const double r = 0.445e-3, rt = 2e-3;
  RodSystem rod(build_rod_model(WireSpec::straight_sample(0.02), 10));
  RodState s = rod.state();
  // straight, leaning across the lumen from its clamp: the far end starts 0.1 mm into the wall
  const Vec3 axis = Vec3(0.655e-3, 0, 0.02).normalized();
  for (int i = 0; i <= 10; ++i) {
    s.position[i] = Vec3(1.0e-3, 0.2e-3, 0) + rod.model().abscissa[i] * axis;
    s.orientation[i] = Quat::FromTwoVectors(Vec3::UnitX(), axis);
  }
  rod.set_state(s);
  rod.clamp(0, Pose{s.position[0], s.orientation[0]});
  rod.set_wall(std::make_shared<TubeWall>(rt), ContactParams{}, collision_points(rod.model(), 0.0, 1e-3, 1e-3));
  for (int k = 0; k < 3; ++k) ASSERT_TRUE(rod.step(1e-3).ok());
  int pressed = 0;
  for (size_t k = 0; k < rod.contact_states().size(); ++k) {
    const ContactState& c = rod.contact_states()[k];
    if (!(c.multiplier > 0.0 && c.lin_valid)) continue;
    ++pressed;
    const double rho = std::hypot(c.lin_point.x(), c.lin_point.y());
    const Vec3 e_theta = Vec3(-c.lin_point.y(), c.lin_point.x(), 0) / rho;
    EXPECT_NEAR(e_theta.dot(c.lin_curvature * e_theta), -1.0 / rho, 0.15 / rho) << "point " << k;
  }
  ASSERT_GE(pressed, 1);
  const Eigen::MatrixXd h = rod.dense_hessian(0.0);
  const RodState base = rod.state();
  double worst = 0.0, scale = 0.0;
  const double eps = 1e-9;
  for (int i = 1; i <= 10; ++i)
    for (int c = 0; c < 3; ++c) {
      RodState plus = base, minus = base;
      plus.position[i](c) += eps;
      minus.position[i](c) -= eps;
      rod.set_state(plus);
      const Eigen::VectorXd gp = rod.dense_gradient(0.0);
      rod.set_state(minus);
      const Eigen::VectorXd gm = rod.dense_gradient(0.0);
      const Eigen::VectorXd col = (gp - gm) / (2 * eps);
      worst = std::max(worst, (h.col(6 * i + c) - col).cwiseAbs().maxCoeff());
      scale = std::max(scale, h.col(6 * i + c).cwiseAbs().maxCoeff());
    }
  EXPECT_LT(worst, 1e-6 * scale);
  // The same state and contacts with tangent planes only.
  std::vector<ContactState> planes = rod.contact_states();
  for (auto& c : planes) c.lin_curvature.setZero();
  rod.restore_state(base, planes);
  const Eigen::MatrixXd h_plane = rod.dense_hessian(0.0);
  EXPECT_GT((h - h_plane).cwiseAbs().maxCoeff(), 100.0 * worst);
}
