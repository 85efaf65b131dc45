// The beam element: gradient and consistent Hessian against finite differences of the energy,
// objectivity, zero force at rest (validation case 11, element level).
#include "endoarch/element.hpp"

#include <gtest/gtest.h>

#include <random>
#include <vector>

using namespace endoarch;

namespace {

struct Config {
  Vec3 x0, x1;
  Quat q0, q1;
};

ElementParams sample_element(double length, const Config& rest) {
  const SectionStiffness k = section_stiffness(WireSpec::straight_sample(1.0).sections[0]);
  ElementParams p;
  p.rest_length = length;
  p.c_gamma = k.c_gamma;
  p.c_kappa = k.c_kappa;
  set_rest_strains(p, rest.x0, rest.q0, rest.x1, rest.q1);
  return p;
}

double energy_at(const ElementParams& p, const Config& c, const Vec12& z) {
  Vec12 g;
  return element_energy_gradient_hessian(p, c.x0 + z.segment<3>(0), c.q0 * exp_quat(z.segment<3>(3)),
                                         c.x1 + z.segment<3>(6), c.q1 * exp_quat(z.segment<3>(9)), g,
                                         nullptr);
}

Quat random_rotation(std::mt19937& rng, double max_angle) {
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  Vec3 axis(u(rng), u(rng), u(rng));
  return exp_quat(max_angle * std::abs(u(rng)) * axis.normalized());
}

// A curved rest element (5 mm, 0.3 rad) and a strongly deformed configuration of it.
void make_configs(std::mt19937& rng, Config& rest, Config& deformed) {
  const double l = 5e-3, angle = 0.3, rho = l / angle;
  rest.x0 = Vec3::Zero();
  rest.q0 = Quat::Identity();
  rest.x1 = Vec3(rho * std::sin(angle), rho * (1 - std::cos(angle)), 0.0);
  rest.q1 = exp_quat(Vec3(0, 0, angle));
  std::normal_distribution<double> nd(0.0, 1.0);
  deformed = rest;
  deformed.x1 += Vec3(nd(rng), nd(rng), nd(rng)) * 3e-4;  // ~6% stretch/shear
  deformed.q0 = random_rotation(rng, 0.4);
  deformed.q1 = deformed.q1 * random_rotation(rng, 0.6);
}

}  // namespace

TEST(Element, GradientMatchesFiniteDifferences) {
  std::mt19937 rng(1);
  for (int trial = 0; trial < 20; ++trial) {
    Config rest, c;
    make_configs(rng, rest, c);
    const ElementParams p = sample_element(5e-3, rest);
    Vec12 g;
    element_energy_gradient_hessian(p, c.x0, c.q0, c.x1, c.q1, g, nullptr);
    for (int k = 0; k < 12; ++k) {
      const double h = (k % 6 < 3) ? 1e-8 : 1e-6;
      Vec12 z = Vec12::Zero();
      z(k) = h;
      const double up = energy_at(p, c, z);
      z(k) = -h;
      const double dn = energy_at(p, c, z);
      const double fd = (up - dn) / (2 * h);
      // central differences: truncation ~h^2 U''', round-off ~eps U / h; 1e-6 relative to |g|
      EXPECT_NEAR(g(k), fd, 1e-6 * g.norm()) << "component " << k << " trial " << trial;
    }
  }
}

TEST(Element, HessianIsConsistentTangent) {
  std::mt19937 rng(2);
  for (int trial = 0; trial < 20; ++trial) {
    Config rest, c;
    make_configs(rng, rest, c);
    const ElementParams p = sample_element(5e-3, rest);
    Vec12 g;
    Mat12 h;
    element_energy_gradient_hessian(p, c.x0, c.q0, c.x1, c.q1, g, &h);
    EXPECT_LT((h - h.transpose()).norm(), 1e-12 * h.norm());
    // Second differences of the energy along random directions: z^T H z.
    for (int d = 0; d < 10; ++d) {
      Vec12 z;
      for (int k = 0; k < 12; ++k) z(k) = std::normal_distribution<double>(0, 1)(rng) * (k % 6 < 3 ? 1e-3 : 1.0);
      const double eps = 1e-5;
      const double u0 = energy_at(p, c, Vec12::Zero());
      const double fd = (energy_at(p, c, eps * z) - 2 * u0 + energy_at(p, c, -eps * z)) / (eps * eps);
      const double exact = z.dot(h * z);
      EXPECT_NEAR(exact, fd, 1e-4 * std::abs(exact) + 1e-9) << "trial " << trial << " dir " << d;
    }
    // Mixed entries (i, j) by the 4-point stencil, including the geometric terms.
    for (int i = 0; i < 12; ++i)
      for (int j = 0; j < 12; ++j) {
        const double hi = (i % 6 < 3) ? 1e-7 : 1e-4, hj = (j % 6 < 3) ? 1e-7 : 1e-4;
        Vec12 a = Vec12::Zero(), b = Vec12::Zero();
        a(i) = hi;
        b(j) = hj;
        const double fd = (energy_at(p, c, a + b) - energy_at(p, c, a - b) - energy_at(p, c, -a + b) +
                           energy_at(p, c, -a - b)) / (4 * hi * hj);
        const double scale = std::sqrt(std::abs(h(i, i) * h(j, j))) + 1e-12;
        EXPECT_NEAR(h(i, j), fd, 2e-4 * scale) << "entry " << i << "," << j;
      }
  }
}

TEST(Element, RestConfigurationHasZeroForceAndEnergy) {
  std::mt19937 rng(3);
  Config rest, unused;
  make_configs(rng, rest, unused);
  const ElementParams p = sample_element(5e-3, rest);
  Vec12 g;
  const double u = element_energy_gradient_hessian(p, rest.x0, rest.q0, rest.x1, rest.q1, g, nullptr);
  EXPECT_LT(std::abs(u), 1e-25);
  EXPECT_LT(g.norm(), 1e-12);  // N and N m; element forces at 1% strain are ~4e2 N
}

TEST(Element, ObjectiveUnderRigidMotion) {
  std::mt19937 rng(4);
  for (int trial = 0; trial < 20; ++trial) {
    Config rest, c;
    make_configs(rng, rest, c);
    const ElementParams p = sample_element(5e-3, rest);
    const Quat r = random_rotation(rng, 3.0);
    const Vec3 t(0.1, -0.2, 0.3);
    Vec12 g, gr;
    const double u = element_energy_gradient_hessian(p, c.x0, c.q0, c.x1, c.q1, g, nullptr);
    const double ur = element_energy_gradient_hessian(p, r * c.x0 + t, r * c.q0, r * c.x1 + t, r * c.q1, gr, nullptr);
    EXPECT_NEAR(ur, u, 1e-12 * u);
    // World-frame forces rotate with the body; body-frame moments are unchanged.
    EXPECT_LT((gr.segment<3>(0) - r * g.segment<3>(0)).norm(), 1e-10 * g.norm());
    EXPECT_LT((gr.segment<3>(6) - r * g.segment<3>(6)).norm(), 1e-10 * g.norm());
    EXPECT_LT((gr.segment<3>(3) - g.segment<3>(3)).norm(), 1e-10 * g.norm());
    EXPECT_LT((gr.segment<3>(9) - g.segment<3>(9)).norm(), 1e-10 * g.norm());
  }
}

TEST(Element, LogAndExpAreInverse) {
  std::mt19937 rng(5);
  for (int i = 0; i < 100; ++i) {
    const Quat q = random_rotation(rng, 3.1);
    const Quat back = exp_quat(log_quat(q));
    EXPECT_NEAR(std::abs(back.dot(q)), 1.0, 1e-14);
  }
  EXPECT_LT(log_quat(Quat::Identity()).norm(), 1e-300);
}

TEST(Element, ExpMatchesTheAngleAxisRotationOnBothSidesOfItsSeries) {
  // exp_quat takes a series below 0.1 rad and sin / cos above: both agree with Eigen's
  // angle-axis quaternion to round-off, from 1e-9 rad to just above the switch.
  const Vec3 axis = Vec3(0.3, -0.5, 0.81).normalized();
  for (double angle : {1e-9, 1e-5, 1e-3, 0.03, 0.0999, 0.1, 0.1001, 0.5}) {
    const Quat q = exp_quat(angle * axis);
    const Quat ref(Eigen::AngleAxisd(angle, axis));
    EXPECT_LT((q.coeffs() - ref.coeffs()).cwiseAbs().maxCoeff(), 3e-16) << angle;
    EXPECT_NEAR(q.norm(), 1.0, 3e-16) << angle;
  }
  EXPECT_EQ(exp_quat(Vec3::Zero()).coeffs(), Quat::Identity().coeffs());
}

// The SIMD kernel for a batch of B elements (8 with AVX-512, else 4; ctest runs it once more
// with ENDOARCH_NO_AVX512=1 and once with ENDOARCH_NO_AVX=1) assembles exactly (bit for bit) what
// B one-element calls give, into the block rows of a chain; a batch with a relative rotation
// beyond its series (0.56 rad) is refused, leaving the outputs untouched.
TEST(Element, BatchKernelMatchesOneElementBitForBit) {
  for (const int nb : {element_batch_size(), 4}) {
    ASSERT_TRUE(nb == 4 || nb == 8);
    std::mt19937 rng(6);
    std::normal_distribution<double> nd(0.0, 1.0);
    for (int trial = 0; trial < 10; ++trial) {
      const bool large = trial == 9;  // one element twisted by 0.8 rad
      std::vector<Vec3> x(nb + 1);
      std::vector<Quat> q(nb + 1);
      std::vector<ElementParams> params(nb);
      for (int i = 0; i <= nb; ++i) {
        x[i] = Vec3(2e-3 * i, 0.0, 0.0) + 1e-4 * Vec3(nd(rng), nd(rng), nd(rng));
        q[i] = random_rotation(rng, 0.2);
      }
      if (large) q[2] = q[1] * exp_quat(Vec3(0.8, 0.0, 0.0));
      for (int e = 0; e < nb; ++e) {
        Config rest;
        rest.x0 = Vec3::Zero();
        rest.q0 = Quat::Identity();
        rest.x1 = Vec3(2e-3, 1e-4 * e, 0.0);
        rest.q1 = exp_quat(Vec3(0.0, 0.0, 0.05 * e));
        params[e] = sample_element(2e-3 * (1.0 + 0.1 * e), rest);
      }
      // references: one-element calls assembled the way the integrator does (node e+1's rows
      // written by element e, then added to by element e+1)
      std::vector<Vec6> g_ref(nb + 1, Vec6::Constant(0.25));
      std::vector<Mat6> d_ref(nb + 1, Mat6::Constant(0.5)), l_ref(nb, Mat6::Constant(-0.5));
      std::vector<ElementChord> c_ref(nb);
      std::vector<double> u_ref(nb);
      for (int e = 0; e < nb; ++e) {
        Vec12 g;
        Mat12 h;
        u_ref[e] = element_energy_gradient_hessian(params[e], x[e], q[e], x[e + 1], q[e + 1], g, &h, &c_ref[e]);
        g_ref[e] += g.head<6>();
        g_ref[e + 1] = g.tail<6>();
        d_ref[e] += h.topLeftCorner<6, 6>();
        d_ref[e + 1] = h.bottomRightCorner<6, 6>();
        l_ref[e] = h.bottomLeftCorner<6, 6>();
      }
      std::vector<Vec6> g(nb + 1, Vec6::Constant(0.25));
      std::vector<Mat6> d(nb + 1, Mat6::Constant(0.5)), l(nb, Mat6::Constant(-0.5));
      std::vector<ElementChord> c(nb);
      std::vector<const ElementParams*> p(nb);
      for (int e = 0; e < nb; ++e) p[e] = &params[e];
      std::vector<double> u(nb, -1.0), ua(nb, -1.0);
      const bool done =
          element_accumulate_batch(nb, p.data(), x.data(), q.data(), g.data(), d.data(), l.data(), c.data(), ua.data());
      EXPECT_EQ(element_energy_batch(nb, p.data(), x.data(), q.data(), u.data()), done);
      if (large) {
        EXPECT_FALSE(done);
        for (int i = 0; i <= nb; ++i) EXPECT_EQ(g[i], Vec6::Constant(0.25));
        for (int i = 0; i <= nb; ++i) EXPECT_EQ(d[i], Mat6::Constant(0.5));
        continue;
      }
      ASSERT_TRUE(done) << "trial " << trial;
      for (int i = 0; i <= nb; ++i) {
        EXPECT_EQ(g[i], g_ref[i]) << "gradient of node " << i << ", trial " << trial;
        EXPECT_EQ(d[i], d_ref[i]) << "diagonal block " << i << ", trial " << trial;
      }
      for (int e = 0; e < nb; ++e) {
        EXPECT_EQ(l[e], l_ref[e]) << "lower block " << e << ", trial " << trial;
        EXPECT_EQ(c[e].b, c_ref[e].b);
        EXPECT_EQ(c[e].rm, c_ref[e].rm);
        EXPECT_EQ(c[e].db_dtheta, c_ref[e].db_dtheta);
        EXPECT_EQ(u[e], u_ref[e]) << "energy of element " << e;
        EXPECT_EQ(ua[e], u_ref[e]) << "energy of element " << e << " from the assembly batch";
      }
      // without the Hessian: gradients and chords only
      std::vector<Vec6> g2(nb + 1, Vec6::Constant(0.25));
      std::vector<ElementChord> c2(nb);
      ASSERT_TRUE(element_accumulate_batch(nb, p.data(), x.data(), q.data(), g2.data(), nullptr, nullptr, c2.data()));
      for (int i = 0; i <= nb; ++i) EXPECT_EQ(g2[i], g_ref[i]);
      EXPECT_EQ(c2[nb - 1].db_dtheta, c_ref[nb - 1].db_dtheta);
    }
  }
}

TEST(Element, BatchOfAnotherSizeIsRejected) {
  std::vector<Vec3> x(4, Vec3::Zero());
  std::vector<Quat> q(4, Quat::Identity());
  double energy[3];
  EXPECT_THROW(element_energy_batch(3, nullptr, x.data(), q.data(), energy), std::invalid_argument);
}
