// The wire as a chain of 6-DOF nodes: sections, rest shape, discretisation (model) and state.
//
// UNITS: the whole C++ core is SI -- metres, kilograms, seconds, newtons, pascals, radians.
// Anatomy and environments work in millimetres; they convert at the one boundary
// (endoarch.sim.Simulation in Python).
//
// Conventions:
// - Material abscissa s runs from the proximal end (s = 0, node 0) to the distal tip (s = L).
// - Each node carries a position x and an orientation R (unit quaternion). The first column of R
//   (local x) is the wire's tangent, local y and z span the cross-section.
// - Rotation increments are in the BODY frame: R <- R exp([theta]x). Position increments are in
//   the world frame. Generalised vectors per node are (force/displacement 3, moment/rotation 3).
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>

#include <string>
#include <vector>

namespace endoarch {

using Vec3 = Eigen::Vector3d;
using Vec6 = Eigen::Matrix<double, 6, 1>;
using Mat3 = Eigen::Matrix3d;
using Mat6 = Eigen::Matrix<double, 6, 6>;
using Quat = Eigen::Quaterniond;

// One section of the wire, proximal to distal. A straight section keeps the frame; an arc section
// bends the rest shape about the local axis Rx(plane_angle) e_z, so with plane_angle = 0 the arc
// curves towards local +y.
struct Section {
  enum class Kind { Straight, Arc };
  Kind kind = Kind::Straight;
  double length = 0.0;           // m, > 0
  double radius = 0.0;           // m, outer radius of the solid circular cross-section, > 0
  double youngs_modulus = 0.0;   // Pa, > 0
  double poisson_ratio = 0.33;   // in (-1, 0.5)
  double density = 6450.0;       // kg/m^3, > 0
  double arc_radius = 0.0;       // m, radius of curvature of an Arc section, > 0
  double plane_angle = 0.0;      // rad, rotation of the arc's bending plane about the tangent
  int num_elements = 0;          // elements in this section when discretised; 0 = decided by the rod
                                 // (at most kMaxElements)
};

// Cross-section stiffnesses of a solid circular section (Timoshenko with shear factor 0.9).
struct SectionStiffness {
  Vec3 c_gamma;  // (EA, G A_s, G A_s): stretch and shear
  Vec3 c_kappa;  // (GJ, EI, EI): twist and bending
  double mass_per_length;  // rho A, kg/m
  Vec3 inertia_per_length; // rho (J, I, I), kg m
};
SectionStiffness section_stiffness(const Section& section);

// A wire: its sections from the proximal end to the tip.
struct WireSpec {
  std::string name;
  std::vector<Section> sections;

  double total_length() const;
  // Throws std::invalid_argument naming the offending section and field.
  void validate() const;

  // The paper's 0.035" J-tip guidewire (docs/paper.md): 450 mm, straight shaft (0.89 mm
  // diameter, 80 GPa) and a 15.2 mm tip arc of radius 12.1 mm bending 72 degrees (0.70 mm
  // diameter, 17 GPa). Nitinol density 6450 kg/m^3 and Poisson ratio 0.33 instead of the
  // reference scene's inconsistent values.
  static WireSpec jtip_paper();
  // The validation cases' sample wire: one straight section, r = 0.445 mm, E = 60 GPa.
  static WireSpec straight_sample(double length);
};

// Rest pose at abscissa s of a wire whose proximal end sits at the origin with identity frame.
struct Pose {
  Vec3 position = Vec3::Zero();
  Quat orientation = Quat::Identity();
};
Pose rest_pose(const WireSpec& spec, double s);

// Per-element constants (immutable once the rod is built).
struct ElementParams {
  double rest_length = 0.0;     // l_e, m
  Vec3 c_gamma = Vec3::Zero();  // (EA, GA_s, GA_s)
  Vec3 c_kappa = Vec3::Zero();  // (GJ, EI, EI)
  Vec3 rest_gamma = Vec3::Zero();  // rest stretch/shear strain of the discrete element
  Vec3 rest_kappa = Vec3::Zero();  // rest twist/curvature strain
  int section = 0;
};

// The immutable model of a discretised rod (MuJoCo-style model/state split).
struct RodModel {
  int num_nodes = 0;
  std::vector<double> abscissa;          // s_i, m
  std::vector<ElementParams> elements;   // num_nodes - 1
  std::vector<double> node_mass;         // lumped, kg
  std::vector<Vec3> node_inertia;        // lumped rotary inertia in the body frame, kg m^2
  std::vector<Vec3> rest_position;       // rest shape, proximal end at the origin
  std::vector<Quat> rest_orientation;
  std::vector<double> node_radius;       // outer radius at the node (for contact later), m
  double total_length = 0.0;

  int num_elements() const { return num_nodes - 1; }
};

// Most elements a rod may have (std::invalid_argument beyond): the solver holds about 5 KB per node,
// so this is about 0.5 GB, and elements far shorter than the wire's radius mean nothing to a beam
// model anyway (a 450 mm wire at this count has 4.5 um elements).
constexpr int kMaxElements = 100000;

// Discretise a spec. If every section has num_elements > 0 those counts are used; otherwise
// num_elements (> 0) is distributed over the sections in proportion to their length (at least one
// per section). Nodes sit on the section borders, so arcs are represented exactly. At most
// kMaxElements in all.
RodModel build_rod_model(const WireSpec& spec, int num_elements);

// A model from an explicit rest shape: node positions and orientations (local x = tangent) with a
// uniform section (the section's kind/length/arc fields are ignored).
RodModel build_rod_model_from_rest_shape(const std::vector<Vec3>& positions,
                                         const std::vector<Quat>& orientations,
                                         const Section& material);

// Per-element rest strains computed from the element's end frames (used by both builders).
void set_rest_strains(ElementParams& element, const Vec3& x0, const Quat& q0, const Vec3& x1,
                      const Quat& q1);

// The state: small and copyable.
struct RodState {
  std::vector<Vec3> position;
  std::vector<Quat> orientation;
  std::vector<Vec3> velocity;          // world frame, m/s
  std::vector<Vec3> angular_velocity;  // body frame, rad/s
  double time = 0.0;

  static RodState at_rest(const RodModel& model);
};

}  // namespace endoarch
