// Backward Euler on a single mode (validation case 10) and dynamic-step sanity.
#include "endoarch/rod_system.hpp"

#include <Eigen/Eigenvalues>
#include <gtest/gtest.h>

#include <cmath>

using namespace endoarch;

namespace {

// Free-DOF stiffness and mass of a clamped cantilever at rest.
void reduced_system(RodSystem& rod, Eigen::MatrixXd& k, Eigen::VectorXd& m) {
  const Eigen::MatrixXd full = rod.dense_hessian(0.0);
  const int n = rod.model().num_nodes;
  const int free = 6 * (n - 1);
  k = full.bottomRightCorner(free, free);
  m.resize(free);
  for (int i = 1; i < n; ++i) {
    m.segment<3>(6 * (i - 1)).setConstant(rod.model().node_mass[i]);
    m.segment<3>(6 * (i - 1) + 3) = rod.model().node_inertia[i];
  }
}

}  // namespace

TEST(RodDynamics, Case10BackwardEulerDecaysAModeByExactly) {
  // A single small-amplitude mode of angular frequency w: per step the energy ratio is exactly
  // 1 / (1 + w^2 h^2) (no damping, no contact).
  RodSystem rod(build_rod_model(WireSpec::straight_sample(0.1), 10));
  rod.clamp(0, Pose{});
  rod.damping_rate = 0.0;
  Eigen::MatrixXd k;
  Eigen::VectorXd m;
  reduced_system(rod, k, m);
  Eigen::GeneralizedSelfAdjointEigenSolver<Eigen::MatrixXd> eig(k, m.asDiagonal().toDenseMatrix());
  ASSERT_EQ(eig.info(), Eigen::Success);
  // First bending mode of a cantilever: (1.875 / L)^2 sqrt(EI / rho A) = 238.6 rad/s.
  const double w1 = std::sqrt(eig.eigenvalues()(0));
  EXPECT_NEAR(w1, 238.6, 0.01 * 238.6);
  for (int mode : {0, 2}) {
    const double w = std::sqrt(eig.eigenvalues()(mode));
    for (double wh : {1.0, 3.0}) {
      const double h = wh / w;
      Eigen::VectorXd phi = eig.eigenvectors().col(mode);
      phi *= 1e-7 / phi.cwiseAbs().maxCoeff();  // 0.1 um amplitude: linear regime
      rod.reset_to_rest();
      RodState s = rod.state();
      for (int i = 1; i < rod.model().num_nodes; ++i) {
        s.position[i] += phi.segment<3>(6 * (i - 1));
        s.orientation[i] = s.orientation[i] * exp_quat(phi.segment<3>(6 * (i - 1) + 3));
      }
      rod.set_state(s);
      const double e0 = rod.elastic_energy() + rod.kinetic_energy();
      double expected = 1.0;
      for (int step = 0; step < 3; ++step) {
        NewtonOptions opt;
        opt.step_tolerance = 1e-13;
        const SolveReport r = rod.step(h, opt);
        ASSERT_TRUE(r.ok()) << r.message();
        expected /= 1.0 + wh * wh;
        const double e = rod.elastic_energy() + rod.kinetic_energy();
        EXPECT_NEAR(e / e0, expected, 1e-4 * expected) << "mode " << mode << " wh " << wh << " step " << step;
      }
    }
  }
}

TEST(RodDynamics, GravitySagSettlesToStaticSolution) {
  // Damped dynamics under gravity converge to the static equilibrium of the same load.
  RodSystem stat(build_rod_model(WireSpec::straight_sample(0.1), 10));
  stat.clamp(0, Pose{});
  stat.set_gravity(Vec3(0, 0, -9.81));
  ASSERT_TRUE(stat.solve_static(1).ok());
  RodSystem dyn(build_rod_model(WireSpec::straight_sample(0.1), 10));
  dyn.clamp(0, Pose{});
  dyn.set_gravity(Vec3(0, 0, -9.81));
  dyn.damping_rate = 200.0;  // near critical for the first mode (239 rad/s)
  for (int i = 0; i < 200; ++i) ASSERT_TRUE(dyn.step(2e-3).ok());
  // w = rho A g: tip sag w L^4 / (8 EI) = 0.266 mm
  EXPECT_NEAR(stat.state().position.back().z(), -4.0126e-3 * 9.81 * 1e-4 / (8 * 1.8479e-3), 0.01 * 0.266e-3);
  EXPECT_NEAR(dyn.state().position.back().z(), stat.state().position.back().z(), 1e-3 * 0.266e-3);
}

TEST(RodDynamics, FailedStepRestoresStateAndReports) {
  RodSystem rod(build_rod_model(WireSpec::straight_sample(0.1), 10));
  rod.clamp(0, Pose{});
  rod.set_node_force(10, Vec3(0, 1e3, 0));  // absurd load with too few iterations
  NewtonOptions opt;
  opt.max_iterations = 1;
  const RodState before = rod.state();
  const SolveReport r = rod.step(0.1, opt);
  EXPECT_FALSE(r.ok());
  EXPECT_EQ(r.status, SolveStatus::MaxIterations);
  for (int i = 0; i < rod.model().num_nodes; ++i)
    EXPECT_EQ(rod.state().position[i], before.position[i]);
  EXPECT_THROW(rod.step(-1.0), std::invalid_argument);
}
