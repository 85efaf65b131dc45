// Insertion and rotation at the proximal end (validation cases 12 and 13).
#include "endoarch/simulation.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <memory>
#include <string>

using namespace endoarch;

namespace {

constexpr double kPi = 3.14159265358979323846;
const double kControl = 1.0 / 7.5;

Simulation free_jtip(int substeps) {
  SimulationOptions o;
  o.substeps = substeps;
  return Simulation(WireSpec::jtip_paper(), nullptr, Vec3(0.01, -0.02, 0.03), Vec3(0, 0, 1), o);
}

// Tip of the J-tip's rest shape, inserted by L_in along +z from the insertion point: the arc
// (radius 12.1 mm, 72 deg) adds 11.508 mm axially and 8.361 mm laterally after the straight part.
double expected_axial(double inserted) { return inserted - 15.205e-3 + 11.508e-3; }

// Torus lumen about z (centerline radius rc, tube radius rt), exact signed distance.
class TorusWall final : public Wall {
 public:
  TorusWall(double rc, double rt) : rc_(rc), rt_(rt) {}
  WallSample sample(const Vec3& p) const override {
    const double rho = std::hypot(p.x(), p.y());
    const Vec3 off = p - rc_ * Vec3(p.x() / rho, p.y() / rho, 0);
    const double r = off.norm();
    return {rt_ - r, -off / r, true};
  }

 private:
  double rc_, rt_;
};

}  // namespace

TEST(Simulation, Case12InsertionIntoFreeSpaceGivesTheRestShape) {
  Simulation sim = free_jtip(8);
  for (int k = 0; k < 6; ++k) sim.step(0.04, 0.0, kControl);  // 6 x 5.33 mm = 32 mm
  for (int k = 0; k < 4; ++k) sim.step(0.0, 0.0, kControl);   // settle
  const double inserted = 6 * 0.04 * kControl;
  EXPECT_NEAR(sim.inserted_length(), inserted, 1e-12);
  const Vec3 tip = sim.tip_position() - Vec3(0.01, -0.02, 0.03);
  EXPECT_NEAR(tip.z(), expected_axial(inserted), 1e-5);  // 0.01 mm
  EXPECT_NEAR(std::hypot(tip.x(), tip.y()), 8.361e-3, 1e-5);
  // deployed length = inserted length (polyline of the deployed nodes, tip first, to the insertion point)
  std::vector<Vec3> wire;
  sim.wire_positions(wire);
  double arc = 0.0;
  for (size_t i = 1; i < wire.size(); ++i) arc += (wire[i] - wire[i - 1]).norm();
  EXPECT_NEAR(arc, inserted, 2e-5);  // chords of 1.5 mm elements on a 12.1 mm arc: -1.2e-5 m
}

TEST(Simulation, Case12IndependentOfSubstepsAndHistory) {
  Simulation a = free_jtip(4), b = free_jtip(22), c = free_jtip(8);
  for (int k = 0; k < 6; ++k) {
    a.step(0.04, 0.0, kControl);
    b.step(0.04, 0.0, kControl);
  }
  // c: a different history, insert further, pause, retract to the same inserted length
  for (int k = 0; k < 9; ++k) c.step(0.04, 0.0, kControl);
  c.step(0.0, 0.0, kControl);
  for (int k = 0; k < 3; ++k) c.step(-0.04, 0.0, kControl);
  for (Simulation* s : {&a, &b, &c})
    for (int k = 0; k < 4; ++k) s->step(0.0, 0.0, kControl);
  EXPECT_NEAR(a.inserted_length(), c.inserted_length(), 1e-12);
  EXPECT_LT((a.tip_position() - b.tip_position()).norm(), 1e-6);
  EXPECT_LT((a.tip_position() - c.tip_position()).norm(), 1e-6);
  // back to zero: everything outside again, tip on the insertion axis at the insertion point
  for (int k = 0; k < 12; ++k) c.step(-0.04, 0.0, kControl);
  EXPECT_EQ(c.inserted_length(), 0.0);
  EXPECT_LT((c.tip_position() - Vec3(0.01, -0.02, 0.03)).norm(), 2e-3);  // within one element
}

TEST(Simulation, AConstantInsertionIntoFreeSpaceIsPredicted) {
  // At a constant insertion speed in free space the deployed wire translates rigidly: the
  // constant-velocity predictor is the solution, also for the shaft nodes the insertion releases
  // (they go on with their neighbour's velocity), so each substep converges at its first
  // iteration. (Released nodes kept at rest took 10-18 iterations per control step here.)
  Simulation sim = free_jtip(2);
  for (int k = 0; k < 4; ++k) sim.step(0.04, 0.0, kControl);  // from rest, and the J-tip (15 mm) deployed
  const int nodes = sim.num_deployed_nodes();
  for (int k = 0; k < 16; ++k) EXPECT_EQ(sim.step(0.04, 0.0, kControl).newton_iterations, 2) << "control step " << k;
  EXPECT_GE(sim.num_deployed_nodes() - nodes, 20);  // 85 mm more inserted: the shaft's 4 mm nodes released
}

TEST(Simulation, RotationIsTransmittedThroughTheWire) {
  Simulation sim = free_jtip(8);
  for (int k = 0; k < 6; ++k) sim.step(0.04, 0.0, kControl);
  const Vec3 before = sim.tip_position() - Vec3(0.01, -0.02, 0.03);
  for (int k = 0; k < 10; ++k) sim.step(0.0, kPi / (10 * kControl), kControl);  // half a turn at 2.36 rad/s
  for (int k = 0; k < 6; ++k) sim.step(0.0, 0.0, kControl);
  const Vec3 after = sim.tip_position() - Vec3(0.01, -0.02, 0.03);
  EXPECT_NEAR(sim.rotation(), kPi, 1e-12);
  EXPECT_NEAR(after.x(), -before.x(), 1e-5);  // the J points the other way
  EXPECT_NEAR(after.y(), -before.y(), 1e-5);
  EXPECT_NEAR(after.z(), before.z(), 1e-5);
}

TEST(Simulation, KinematicTwistTurnsTheWholeWireAtOnce) {
  // The reference's rotation model: the rest frames of the whole wire turn with the applied
  // angle, so the J-tip points the other way after half a turn without any torsional lag, and
  // ends where the physical (torsion-transmitted) model settles.
  SimulationOptions o;
  o.kinematic_twist = true;
  Simulation kin(WireSpec::jtip_paper(), nullptr, Vec3::Zero(), Vec3(0, 0, 1), o);
  Simulation phys = free_jtip(8);
  for (int k = 0; k < 6; ++k) {
    kin.step(0.04, 0.0, kControl);
    phys.step(0.04, 0.0, kControl);
  }
  const Vec3 before = kin.tip_position();
  for (int k = 0; k < 10; ++k) {
    kin.step(0.0, kPi / (10 * kControl), kControl);
    phys.step(0.0, kPi / (10 * kControl), kControl);
  }
  for (int k = 0; k < 6; ++k) {
    kin.step(0.0, 0.0, kControl);
    phys.step(0.0, 0.0, kControl);
  }
  const Vec3 after = kin.tip_position();
  EXPECT_NEAR(after.x(), -before.x(), 1e-5);
  EXPECT_NEAR(after.y(), -before.y(), 1e-5);
  EXPECT_NEAR(after.z(), before.z(), 1e-5);
  EXPECT_LT((after - (phys.tip_position() - Vec3(0.01, -0.02, 0.03))).norm(), 1e-5);
  // no torsional strain energy: the deployed wire is at rest in its (turned) rest shape
  EXPECT_LT(kin.rod().elastic_energy(), 1e-12);
}

TEST(Simulation, Case13SubstepInvarianceInACurvedTube) {
  // A slow push of a straight wire along a curved tube (torus, Rc = 50 mm, tube radius 2 mm): the
  // configurations with 4 and 22 substeps per control step differ by < 0.1 wire radius
  // frictionless and < 0.2 radius with mu = 0.1; so do 2 (the default) and 22.
  const double rc = 0.05, rt = 2e-3, r = 0.445e-3;
  for (double mu : {0.0, 0.1}) {
    std::vector<std::vector<Vec3>> shapes;
    for (int substeps : {22, 4, 2}) {
      SimulationOptions o;
      o.substeps = substeps;
      o.contact.friction = mu;
      WireSpec spec = WireSpec::straight_sample(0.3);
      Simulation sim(spec, std::make_shared<TorusWall>(rc, rt), Vec3(rc, 0, 0), Vec3(0, 1, 0), o);
      for (int k = 0; k < 12; ++k) sim.step(0.02, 0.0, kControl);  // 32 mm at 20 mm/s
      for (int k = 0; k < 3; ++k) sim.step(0.0, 0.0, kControl);
      std::vector<Vec3> x;
      sim.wire_positions(x);
      shapes.push_back(x);
    }
    for (size_t s : {1, 2}) {
      ASSERT_EQ(shapes[0].size(), shapes[s].size());
      double worst = 0.0;
      for (size_t i = 0; i < shapes[0].size(); ++i) worst = std::max(worst, (shapes[0][i] - shapes[s][i]).norm());
      EXPECT_LT(worst, (mu == 0.0 ? 0.1 : 0.2) * r) << "mu " << mu << ", " << (s == 1 ? 4 : 2) << " substeps";
    }
  }
}

TEST(Simulation, FollowedContactsUpdateTheAssemblyAsAReassemblyWould) {
  // A J-tip pushed at full speed (2.67 mm per substep) and twisted along a curved tube with
  // friction: contact points slide past the follow distance within substeps. Replacing only their
  // terms in the assembly (the default) gives the solves a full re-assembly gives, to round-off:
  // the same Newton iterations and wire shapes within 1e-8 wire radii (measured 2e-14; with the
  // new terms at half weight the shapes differ by 2e-5 and the solves take two more iterations).
  const double rc = 0.05, rt = 3e-3, r = 0.445e-3;
  std::vector<std::vector<Vec3>> shapes;
  std::vector<int> iterations, follows;
  for (bool update : {true, false}) {
    SimulationOptions o;
    o.newton.update_followed_contacts = update;
    Simulation sim(WireSpec::jtip_paper(), std::make_shared<TorusWall>(rc, rt), Vec3(rc, 0, 0), Vec3(0, 1, 0), o);
    int its = 0, fol = 0;
    for (int k = 0; k < 12; ++k) {
      const StepStats st = sim.step(0.04, k % 3 ? 2.0 : -2.0, kControl);
      its += st.newton_iterations;
      fol += st.contact_follows;
    }
    shapes.emplace_back();
    sim.wire_positions(shapes.back());
    iterations.push_back(its);
    follows.push_back(fol);
  }
  EXPECT_GT(follows[0], 5);  // the scenario exercises the update
  EXPECT_EQ(follows[0], follows[1]);
  EXPECT_EQ(iterations[0], iterations[1]);
  ASSERT_EQ(shapes[0].size(), shapes[1].size());
  double worst = 0.0;
  for (size_t i = 0; i < shapes[0].size(); ++i) worst = std::max(worst, (shapes[0][i] - shapes[1][i]).norm());
  EXPECT_LT(worst, 1e-8 * r);
}

TEST(Simulation, SnapshotRestoresTheStateExactly) {
  // Push and twist a J-tip along a curved tube with friction, take a snapshot, run on, go back:
  // the steps after the snapshot repeat bit for bit (contact multipliers and anchors included).
  SimulationOptions o;
  o.substeps = 4;
  const double rc = 0.05, rt = 3e-3;
  Simulation sim(WireSpec::jtip_paper(), std::make_shared<TorusWall>(rc, rt), Vec3(rc, 0, 0), Vec3(0, 1, 0), o);
  for (int k = 0; k < 6; ++k) sim.step(0.03, 1.0, kControl);
  const SimulationSnapshot snap = sim.snapshot();
  auto run = [&]() {
    std::vector<std::vector<Vec3>> shapes;
    for (int k = 0; k < 4; ++k) {
      sim.step(0.03, k % 2 ? -2.0 : 2.0, kControl);
      shapes.emplace_back();
      sim.wire_positions(shapes.back());
    }
    return shapes;
  };
  const auto first = run();
  std::vector<ContactRecord> contacts;
  sim.contacts(contacts);
  ASSERT_FALSE(contacts.empty());  // the scenario exercises contact and friction state
  sim.restore(snap);
  EXPECT_EQ(sim.inserted_length(), snap.inserted_length);
  const auto second = run();
  for (size_t k = 0; k < first.size(); ++k) {
    ASSERT_EQ(first[k].size(), second[k].size());
    for (size_t i = 0; i < first[k].size(); ++i) EXPECT_EQ(first[k][i], second[k][i]) << "step " << k << " node " << i;
  }
  // A snapshot of another wire is rejected.
  Simulation other(WireSpec::straight_sample(0.3), nullptr, Vec3::Zero(), Vec3::UnitZ(), o);
  EXPECT_THROW(other.restore(snap), std::invalid_argument);
}

TEST(Simulation, BadInputIsRejected) {
  EXPECT_THROW(Simulation(WireSpec::jtip_paper(), nullptr, Vec3::Zero(), Vec3::Zero()), std::invalid_argument);
  EXPECT_THROW(Simulation(WireSpec::jtip_paper(), std::make_shared<TorusWall>(0.05, 2e-3), Vec3::Zero(), Vec3::UnitY()),
               std::invalid_argument);  // insertion point outside the lumen
  Simulation sim = free_jtip(4);
  EXPECT_THROW(sim.step(std::nan(""), 0.0, kControl), std::invalid_argument);
  EXPECT_THROW(sim.step(0.0, 0.0, -1.0), std::invalid_argument);
  SimulationOptions o;
  o.substeps = 0;
  EXPECT_THROW(Simulation(WireSpec::jtip_paper(), nullptr, Vec3::Zero(), Vec3::UnitZ(), o), std::invalid_argument);
  SimulationOptions d;
  d.snap_damping_rate = -1.0;
  EXPECT_THROW(Simulation(WireSpec::jtip_paper(), nullptr, Vec3::Zero(), Vec3::UnitZ(), d), std::invalid_argument);
}

// Every option is validated, and the message names the field and its value.
TEST(Simulation, EachBadOptionIsNamed) {
  const auto message = [](auto set) {
    SimulationOptions o;
    set(o);
    try {
      o.validate();
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("accepted");
  };
  const auto names = [](const std::string& msg, const char* field, const char* value) {
    return msg.rfind(field, 0) == 0 && msg.find(value) != std::string::npos;
  };
  EXPECT_PRED3(names, message([](auto& o) { o.substeps = 0; }), "substeps", "got 0");
  EXPECT_PRED3(names, message([](auto& o) { o.max_translation_speed = -0.01; }), "max_translation_speed", "-0.01 m/s");
  EXPECT_PRED3(names, message([](auto& o) { o.max_rotation_speed = 0.0; }), "max_rotation_speed", "0 rad/s");
  EXPECT_PRED3(names, message([](auto& o) { o.tip_element_length = std::nan(""); }), "tip_element_length", "nan m");
  EXPECT_PRED3(names, message([](auto& o) { o.shaft_element_length = 0.0; }), "shaft_element_length", "0 m");
  EXPECT_PRED3(names, message([](auto& o) { o.tip_point_spacing = -1e-3; }), "tip_point_spacing", "-0.001 m");
  EXPECT_PRED3(names, message([](auto& o) { o.tip_point_length = -1.0; }), "tip_point_length", "-1 m");
  EXPECT_PRED3(names, message([](auto& o) { o.shaft_point_spacing = INFINITY; }), "shaft_point_spacing", "inf m");
  EXPECT_PRED3(names, message([](auto& o) { o.damping_rate = -5.0; }), "damping_rate", "-5 1/s");
  EXPECT_PRED3(names, message([](auto& o) { o.max_bisections = -1; }), "max_bisections", "got -1");
  EXPECT_PRED3(names, message([](auto& o) { o.max_bisections = 31; }), "max_bisections", "got 31");
  EXPECT_PRED3(names, message([](auto& o) { o.snap_damping_rate = INFINITY; }), "snap_damping_rate", "inf 1/s");
  EXPECT_PRED3(names, message([](auto& o) { o.max_insertion_force = -2.0; }), "max_insertion_force", "-2 N");
  EXPECT_PRED3(names, message([](auto& o) { o.patient_iterations = -1; }), "patient_iterations", "got -1");
  EXPECT_PRED3(names, message([](auto& o) { o.contact.friction = -0.1; }), "friction", "-0.1");
  EXPECT_PRED3(names, message([](auto& o) { o.contact.normal_stiffness = 0.0; }), "normal_stiffness", "0");
  EXPECT_PRED3(names, message([](auto& o) { o.newton.max_iterations = 0; }), "newton.max_iterations", "got 0");
  EXPECT_PRED3(names, message([](auto& o) { o.newton.step_tolerance = 0.0; }), "newton.step_tolerance", "got 0");
  EXPECT_PRED3(names, message([](auto& o) { o.newton.max_backtracks = -1; }), "newton.max_backtracks", "got -1");
  EXPECT_EQ(message([](auto& o) { o.tip_point_length = 0.0; }), "accepted");  // no fine tip points
  EXPECT_EQ(message([](auto&) {}), "accepted");
}

// A duration so short that the smallest bisected substep's 1/dt^2 overflows is a bad argument,
// not a failed step; one just above that steps.
TEST(Simulation, VanishingDurationIsRejected) {
  Simulation sim = free_jtip(2);
  sim.reset(0.05);
  try {
    sim.step(0.04, 0.0, 1e-300);
    FAIL() << "accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_EQ(std::string(e.what()).rfind("duration must be at least", 0), 0u) << e.what();
  }
  sim.step(0.04, 0.0, 1e-150);
  EXPECT_TRUE(sim.tip_position().allFinite());
}
