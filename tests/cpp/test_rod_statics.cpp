// Static validation of the rod against closed-form answers (the validation cases of
// docs/physics.md: 1, 2, 3, 4, 6 and 11) and the block-tridiagonal vs CHOLMOD cross-check.
#include "endoarch/rod_system.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

using namespace endoarch;

namespace {

constexpr double kPi = 3.14159265358979323846;
// Sample wire (docs/physics.md, Validation): r = 0.445 mm, E = 60 GPa, nu = 0.33.
const double kEI = 60e9 * 0.25 * kPi * std::pow(0.445e-3, 4);  // 1.8479e-3 N m^2
const double kGJ = 60e9 / (2 * 1.33) * 0.5 * kPi * std::pow(0.445e-3, 4);

RodSystem cantilever(double length, int elements) {
  RodSystem rod(build_rod_model(WireSpec::straight_sample(length), elements));
  rod.clamp(0, Pose{});
  return rod;
}

double tip_angle_z(const RodSystem& rod) {
  return log_quat(rod.state().orientation.back()).z();
}

}  // namespace

TEST(RodStatics, SampleWireStiffnessMatchesReferenceFigures) {
  // docs/physics.md, Validation: EI = 1.8479e-3, GJ = 1.3894e-3, EA = 3.733e4 N, rho A = 4.0126e-3 kg/m
  const SectionStiffness k = section_stiffness(WireSpec::straight_sample(1.0).sections[0]);
  EXPECT_NEAR(k.c_kappa(1), 1.8479e-3, 1e-7);
  EXPECT_NEAR(k.c_kappa(0), 1.3894e-3, 1e-7);
  EXPECT_NEAR(k.c_gamma(0), 3.733e4, 5e-4 * 3.733e4);  // the reference rounds to 4 digits
  EXPECT_NEAR(k.mass_per_length, 4.0126e-3, 1e-7);
}

TEST(RodStatics, Case1SmallDeflectionCantilever) {
  // delta = P L^3 / (3 EI) = 1.8038 mm, rotation P L^2 / (2 EI) = 0.02706 rad for L = 100 mm,
  // P = 0.01 N. alpha = 0.054: the geometrically exact answer is 0.03% below linear theory.
  RodSystem rod = cantilever(0.1, 20);
  rod.set_node_force(20, Vec3(0, 0.01, 0));
  const SolveReport r = rod.solve_static(1);
  ASSERT_TRUE(r.ok()) << r.message();
  EXPECT_NEAR(rod.state().position.back().y(), 1.8038e-3, 0.002 * 1.8038e-3);
  EXPECT_NEAR(tip_angle_z(rod), 0.02706, 0.002 * 0.02706);
  EXPECT_LE(r.iterations, 6);  // consistent tangent: quadratic convergence
}

struct ElasticaRow {
  double alpha, x, y, rotation;
};

TEST(RodStatics, Case2LargeDeflectionElasticaAllRows) {
  // Dead tip load perpendicular to the clamped axis; 20 elements; 0.5% on every figure.
  const ElasticaRow rows[] = {{0.25, 0.99588, 0.08275, 0.12429}, {0.5, 0.98408, 0.16214, 0.24453},
                              {1, 0.9435668, 0.3017208, 0.4613519}, {2, 0.83936, 0.49346, 0.78175},
                              {5, 0.61237, 0.71379, 1.21537},       {10, 0.4450044, 0.8106090, 1.4302855}};
  const double length = 0.1;
  for (const auto& row : rows) {
    RodSystem rod = cantilever(length, 20);
    rod.set_node_force(20, Vec3(0, row.alpha * kEI / (length * length), 0));
    const SolveReport r = rod.solve_static(static_cast<int>(std::ceil(row.alpha)));
    ASSERT_TRUE(r.ok()) << "alpha " << row.alpha << ": " << r.message();
    const Vec3 tip = rod.state().position.back() / length;
    EXPECT_NEAR(tip.x(), row.x, 0.005 * row.x) << "alpha " << row.alpha;
    EXPECT_NEAR(tip.y(), row.y, 0.005 * row.y) << "alpha " << row.alpha;
    EXPECT_NEAR(tip_angle_z(rod), row.rotation, 0.005 * row.rotation) << "alpha " << row.alpha;
    EXPECT_NEAR(tip.z(), 0.0, 1e-12);
  }
}

// Elastica of a cantilever with a dead tip load perpendicular to the clamped axis, computed
// independently by quadrature: with u = sqrt(sin t0 - sin t),
//   sqrt(2 alpha) = int_0^sqrt(sin t0) 2 / cos t(u) du,  y/L = int 2 sin t(u) / cos t(u) du / sqrt(2 alpha)
// (t0 = tip rotation < pi/2), solved for t0 by bisection. Composite Simpson, 4000 panels.
double elastica_integral(double t0, bool y) {
  const int n = 4000;
  const double top = std::sqrt(std::sin(t0)), h = top / n;
  double acc = 0.0;
  for (int i = 0; i <= n; ++i) {
    const double u = i * h;
    const double t = std::asin(std::sin(t0) - u * u);
    const double f = 2.0 * (y ? std::sin(t) : 1.0) / std::cos(t);
    acc += f * ((i == 0 || i == n) ? 1.0 : (i % 2 ? 4.0 : 2.0));
  }
  return acc * h / 3.0;
}

double elastica_tip_y(double alpha) {
  double lo = 1e-6, hi = 1.5;
  for (int it = 0; it < 80; ++it) {
    const double mid = 0.5 * (lo + hi);
    (elastica_integral(mid, false) < std::sqrt(2.0 * alpha) ? lo : hi) = mid;
  }
  return elastica_integral(0.5 * (lo + hi), true) / std::sqrt(2.0 * alpha);
}

TEST(RodStatics, Case3ConvergenceOrderIsTwo) {
  // y/L at alpha = 1 with 8, 16, 32, 64 elements. The discrete rod is extensible and shearable
  // (N/EA ~ 5e-6, V/GA ~ 1.5e-5) while the elastica is not: a mesh-independent offset of the same
  // size as the 64-element discretisation error. The observed order therefore comes from
  // successive differences, log2(|y_N - y_2N| / |y_2N - y_4N|), in which the offset cancels, and
  // the extrapolated limit must agree with the elastica (independent quadrature, itself checked
  // against the table) to within that offset.
  const double length = 0.1, exact = elastica_tip_y(1.0);
  ASSERT_NEAR(exact, 0.3017208, 6e-8);
  std::vector<double> y;
  for (int n : {8, 16, 32, 64}) {
    RodSystem rod = cantilever(length, n);
    rod.set_node_force(n, Vec3(0, kEI / (length * length), 0));
    ASSERT_TRUE(rod.solve_static(1).ok());
    y.push_back(rod.state().position.back().y() / length);
  }
  for (size_t i = 2; i < y.size(); ++i) {
    const double order = std::log2(std::abs(y[i - 2] - y[i - 1]) / std::abs(y[i - 1] - y[i]));
    EXPECT_NEAR(order, 2.0, 0.05) << "meshes ending at " << (8 << i) << " elements";
  }
  const double extrapolated = y[3] + (y[3] - y[2]) / 3.0;  // Richardson, order 2
  EXPECT_NEAR(extrapolated, exact, 3e-5);
  EXPECT_LT(std::abs(y[0] - exact), 3e-3);  // 8 elements already within 1%
}

TEST(RodStatics, Case4PureBendingQuarterAndFullCircle) {
  const double length = 0.1;
  {
    RodSystem rod = cantilever(length, 20);
    rod.set_node_moment(20, Vec3(0, 0, 0.029027));  // curvature M/EI = pi/2 per 100 mm
    ASSERT_TRUE(rod.solve_static(2).ok());
    const Vec3 tip = rod.state().position.back();
    // (63.662, 63.662) mm; the 20-gon inscribed in the arc differs by phi^2/24 = 2.6e-4.
    EXPECT_NEAR(tip.x(), 63.662e-3, 1e-3 * 63.662e-3);
    EXPECT_NEAR(tip.y(), 63.662e-3, 1e-3 * 63.662e-3);
    EXPECT_NEAR(tip_angle_z(rod), kPi / 2, 1e-4);
  }
  {
    // Full circle. Solved as the planar problem it is: with a circular section the 3-D roll-up
    // under a conservative end moment turns unstable out of plane beyond about 0.8 pi (the symmetric
    // tangent loses definiteness there), so out-of-plane DOFs are fixed by symmetry conditions.
    RodSystem rod = cantilever(length, 20);
    for (int i = 1; i <= 20; ++i) rod.fix_dofs(i, 0b011100u);  // z translation, body x/y rotation
    rod.set_node_moment(20, Vec3(0, 0, 0.11611));
    const SolveReport r = rod.solve_static(8);
    ASSERT_TRUE(r.ok()) << r.message();
    // Tip back at the clamp, tip frame = clamp frame. The 5-digit moment is 2e-5 above
    // 2 pi EI / L, which alone moves the tip by ~2 um.
    EXPECT_LT(rod.state().position.back().norm(), 1e-5);
    const double frame_error = log_quat(rod.state().orientation.back()).norm();
    EXPECT_LT(frame_error, 1e-3);
    // No drift: every node lies on the circle of the regular 20-gon.
    // (the node tangents are the circle's tangents, so the centre sits at (0, R)).
    const double radius = (length / 20) / (2 * std::sin(kPi / 20));
    const Vec3 centre(0, radius, 0);
    for (const Vec3& x : rod.state().position) EXPECT_NEAR((x - centre).norm(), radius, 1e-6);
  }
}

TEST(RodStatics, Case6Torsion) {
  // Tip twist minus base twist = T L / GJ = 0.720 rad for T = 1e-3 N m, L = 1 m.
  RodSystem rod = cantilever(1.0, 20);
  rod.set_node_moment(20, Vec3(1e-3, 0, 0));
  ASSERT_TRUE(rod.solve_static(1).ok());
  const double twist = log_quat(rod.state().orientation.back()).x();
  EXPECT_NEAR(twist, 1e-3 * 1.0 / kGJ, 1e-6);
  EXPECT_NEAR(twist, 0.720, 0.001);
  // A free straight wire follows a base rotation 1:1 at rest (any axis).
  RodSystem free_rod = cantilever(0.2, 20);
  const Quat base = exp_quat(Vec3(1.0, 0.3, -0.2));
  free_rod.clamp(0, Pose{Vec3::Zero(), base});
  ASSERT_TRUE(free_rod.solve_static(4).ok());
  for (int i = 0; i <= 20; ++i) {
    EXPECT_NEAR(std::abs(free_rod.state().orientation[i].dot(base)), 1.0, 1e-12) << i;
    EXPECT_LT((free_rod.state().position[i] - base * free_rod.model().rest_position[i]).norm(), 1e-12);
  }
  EXPECT_LT(free_rod.elastic_energy(), 1e-20);
}

TEST(RodStatics, Case11ObjectivityAndZeroForceAtRest) {
  // The J-tip at rest has zero internal force to round-off.
  RodSystem jtip(build_rod_model(WireSpec::jtip_paper(), 60));
  const Eigen::VectorXd g = jtip.dense_gradient();
  EXPECT_LT(g.cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_LT(jtip.elastic_energy(), 1e-24);

  // A deformed J-tip: a random rigid motion leaves the energy unchanged and rotates the forces.
  std::mt19937 rng(7);
  std::normal_distribution<double> nd(0.0, 1.0);
  RodState s = jtip.state();
  for (size_t i = 0; i < s.position.size(); ++i) {
    s.position[i] += 1e-4 * Vec3(nd(rng), nd(rng), nd(rng));
    s.orientation[i] = s.orientation[i] * exp_quat(0.05 * Vec3(nd(rng), nd(rng), nd(rng)));
  }
  jtip.set_state(s);
  const double u = jtip.elastic_energy();
  const Eigen::VectorXd g0 = jtip.dense_gradient();
  const Quat r = exp_quat(Vec3(0.7, -2.0, 1.1));
  const Vec3 t(0.3, 0.1, -0.4);
  RodState moved = s;
  for (size_t i = 0; i < s.position.size(); ++i) {
    moved.position[i] = r * s.position[i] + t;
    moved.orientation[i] = r * s.orientation[i];
  }
  jtip.set_state(moved);
  EXPECT_NEAR(jtip.elastic_energy(), u, 1e-10 * u);
  const Eigen::VectorXd g1 = jtip.dense_gradient();
  for (int i = 0; i < jtip.model().num_nodes; ++i) {
    EXPECT_LT((g1.segment<3>(6 * i) - r * g0.segment<3>(6 * i)).norm(), 1e-8 * g0.norm());
    EXPECT_LT((g1.segment<3>(6 * i + 3) - g0.segment<3>(6 * i + 3)).norm(), 1e-8 * g0.norm());
  }

  // Many small rigid rotations of the rest shape do not accumulate strain.
  RodSystem rest(build_rod_model(WireSpec::jtip_paper(), 60));
  RodState st = rest.state();
  for (int k = 0; k < 2000; ++k) {
    const Quat dr = exp_quat(1e-3 * Vec3(nd(rng), nd(rng), nd(rng)));
    for (size_t i = 0; i < st.position.size(); ++i) {
      st.position[i] = dr * st.position[i];
      st.orientation[i] = (dr * st.orientation[i]).normalized();
    }
  }
  rest.set_state(st);
  EXPECT_LT(rest.elastic_energy(), 1e-20);
}

TEST(RodStatics, BlockTridiagonalAndCholmodAgreeToRoundOff) {
  const double length = 0.1;
  std::vector<Vec3> tips;
  for (LinearSolverKind kind : {LinearSolverKind::BlockTridiagonal, LinearSolverKind::Cholmod}) {
    RodSystem rod = cantilever(length, 40);
    rod.linear_solver = kind;
    rod.set_node_force(40, Vec3(0, 2 * kEI / (length * length), 0.3 * kEI / (length * length)));
    rod.set_node_moment(40, Vec3(1e-3, 0, 0));
    const SolveReport r = rod.solve_static(2);
    ASSERT_TRUE(r.ok()) << r.message();
    tips.push_back(rod.state().position.back());
  }
  EXPECT_LT((tips[0] - tips[1]).norm(), 1e-13);

  // One linear solve of the same assembled Hessian (a deformed J-tip, dynamic system) by both.
  RodSystem jtip(build_rod_model(WireSpec::jtip_paper(), 80));
  jtip.clamp(0, Pose{});
  RodState s = jtip.state();
  std::mt19937 rng(11);
  std::normal_distribution<double> nd(0.0, 1.0);
  for (size_t i = 1; i < s.position.size(); ++i) {
    s.position[i] += 1e-9 * Vec3(nd(rng), nd(rng), nd(rng));
    s.orientation[i] = s.orientation[i] * exp_quat(1e-5 * Vec3(nd(rng), nd(rng), nd(rng)));
  }
  jtip.set_state(s);
  const Eigen::MatrixXd h = jtip.dense_hessian(1e-3);
  const Eigen::VectorXd b = Eigen::VectorXd::Random(h.rows());
  BlockTridiagonal a;
  a.resize(jtip.model().num_nodes);
  for (int i = 0; i < a.size(); ++i) {
    a.diag[i] = h.block<6, 6>(6 * i, 6 * i);
    if (i > 0) a.lower[i] = h.block<6, 6>(6 * i, 6 * (i - 1));
  }
  std::vector<Vec6> rhs(a.size()), x_btd(a.size()), x_chol(a.size());
  for (int i = 0; i < a.size(); ++i) rhs[i] = b.segment<6>(6 * i);
  CholmodSolver chol;
  ASSERT_TRUE(chol.factor(a));
  chol.solve(rhs, x_chol);
  Eigen::VectorXd xc(h.rows());
  for (int i = 0; i < a.size(); ++i) xc.segment<6>(6 * i) = x_chol[i];
  const Eigen::VectorXd x_ref = h.ldlt().solve(b);
  BlockTridiagonalLDLT btd;
  ASSERT_TRUE(btd.factor(a));
  // Relative agreement at the level of cond(H) * eps: 1e-9 with one step of refinement, 1e-8
  // without (explicit 6x6 inverses; the Newton solves use this one).
  for (const bool refine : {true, false}) {
    const double tol = refine ? 1e-9 : 1e-8;
    btd.solve(rhs, x_btd, refine);
    Eigen::VectorXd xb(h.rows());
    for (int i = 0; i < a.size(); ++i) xb.segment<6>(6 * i) = x_btd[i];
    EXPECT_LT((xb - xc).norm(), tol * xc.norm()) << "refine " << refine;
    EXPECT_LT((h * xb - b).norm(), tol * b.norm()) << "refine " << refine;
    EXPECT_LT((xb - x_ref).norm(), tol * x_ref.norm()) << "refine " << refine;
  }
}

TEST(RodStatics, BadInputIsRejected) {
  WireSpec spec = WireSpec::straight_sample(0.1);
  spec.sections[0].length = -1.0;
  EXPECT_THROW(build_rod_model(spec, 10), std::invalid_argument);
  spec = WireSpec::straight_sample(0.1);
  spec.sections[0].radius = std::nan("");
  EXPECT_THROW(build_rod_model(spec, 10), std::invalid_argument);
  RodSystem rod = cantilever(0.1, 10);
  EXPECT_THROW(rod.set_node_force(11, Vec3::Zero()), std::out_of_range);
  EXPECT_THROW(rod.set_node_force(3, Vec3(std::nan(""), 0, 0)), std::invalid_argument);
  EXPECT_THROW(rod.solve_static(0), std::invalid_argument);
}
