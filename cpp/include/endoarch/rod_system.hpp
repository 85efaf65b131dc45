// Statics and dynamics of one rod: Newton's method with a backtracking line search on the
// (incremental) potential, assembled into the block-tridiagonal system.
//
// Dynamic step (backward Euler on the Lie group), unknown increments z = (a_i, theta_i):
//   x+ = x_n + a,  R+ = R_n exp(theta),  v+ = a / h,  omega+ = theta / h  (body frame)
//   Phi(z) = sum_i [ m_i/(2h^2) |a_i - h v_i|^2 + (1/(2h^2)) (theta_i - h w_i)^T J_i (theta_i - h w_i)
//                    + alpha/(2h) (m_i |a_i|^2 + theta_i^T J_i theta_i) ]
//            + U(x+, R+) - f . x+ - (work of the nodal moments)
// alpha (damping_rate, 1/s) is an explicit mass-proportional viscous drag, a stand-in for blood;
// it is small (default 1/s), unlike the reference simulator's heavy Rayleigh damping.
// The rotary-inertia term uses the accumulated body increment theta (exact to first order in the
// per-step rotation, which is all that matters for the tiny rotary inertia of a wire).
//
// Static solve: minimise U - f . x - M . phi, with load stepping (loads and clamp poses ramp
// linearly over the load steps).
//
// Nodal moments are conservative: potential -M . phi with phi = log(R R_ref^T) the world rotation
// vector of the node since the start of the load step (static) or time step (dynamic). This equals a
// constant world moment whenever the node turns about the moment's axis (planar bending, torsion)
// and to first order in the per-step rotation in dynamics; unlike a constant world moment in 3-D
// (a non-conservative load) it keeps the tangent symmetric and the line search meaningful.
//
// Clamped nodes are eliminated exactly: their pose is prescribed and their rows/columns are
// replaced by identity, so no penalty stiffness pollutes the conditioning.
#pragma once

#include "endoarch/btd_solver.hpp"
#include "endoarch/element.hpp"
#include "endoarch/rod.hpp"
#include "endoarch/sparse_solver.hpp"
#include "endoarch/wall_contact.hpp"

#include <algorithm>
#include <string>
#include <vector>

namespace endoarch {

enum class LinearSolverKind { BlockTridiagonal, Cholmod };

enum class SolveStatus { Converged, MaxIterations, NonFinite, LinearSolveFailed, LineSearchFailed, LeftLumen };
const char* to_string(SolveStatus status);

struct NewtonOptions {
  int max_iterations = 60;
  // Converged when the Newton step is below this: positions relative to the rod length, rotations
  // in radians (max norm over nodes).
  double step_tolerance = 1e-10;
  int max_backtracks = 30;
  // Points that slid far within a dynamic solve are re-linearised (follow_contacts); true: only
  // their terms are replaced in the accepted trial's assembly, false: a full re-assembly (the
  // same up to round-off; kept selectable to test the update against it).
  bool update_followed_contacts = true;
  // A line search that stalls in round-off (or the iteration limit reached while crawling) counts
  // as converged below this step: 100x the tolerance, but no more than 1e-5 (4.5 um on the
  // 450 mm wire) unless the tolerance itself is looser.
  double stall_tolerance() const { return std::max(step_tolerance, std::min(100.0 * step_tolerance, 1e-5)); }
};

struct SolveReport {
  SolveStatus status = SolveStatus::Converged;
  int iterations = 0;        // Newton iterations, summed over load steps
  int load_steps = 0;        // completed load steps
  int regularisations = 0;   // iterations whose Hessian had to be shifted to be positive definite
  int factorisations = 0;    // attempted factorisations (a regularised iteration takes several)
  int backtracks = 0;        // line-search halvings of the step
  int multiplier_updates = 0;  // re-solves after raising the multipliers of pressed-in points
  int follows = 0;             // iterations after which points that slid far were re-linearised
  double last_step_norm = 0.0;
  double seconds_assembly = 0.0, seconds_factor = 0.0, seconds_solve = 0.0;
  // contact detection: the wall queries and expansions of a dynamic step (its contact forces are
  // part of the assembly and the line search's energies)
  double seconds_wall = 0.0;
  bool ok() const { return status == SolveStatus::Converged; }
  std::string message() const;
};

struct IterationTiming {
  double assembly = 0.0, factor = 0.0, solve = 0.0;  // seconds per Newton iteration
};

class RodSystem {
 public:
  explicit RodSystem(RodModel model);

  const RodModel& model() const { return model_; }
  const RodState& state() const { return state_; }
  // Validates sizes and finiteness (std::invalid_argument).
  void set_state(const RodState& state);
  void reset_to_rest();
  // Snapshots (look-ahead controllers): the state and the contact state of every collision point
  // (multipliers, anchors, last results) are everything a step depends on besides the loads and
  // clamps. restore_state copies bit for bit (set_state renormalises the quaternions).
  const std::vector<ContactState>& contact_states() const { return wall_contact_.states; }
  void restore_state(const RodState& state, const std::vector<ContactState>& contacts);

  // Loads, world frame, SI. Dead loads: they do not follow the rod.
  void set_node_force(int node, const Vec3& force);
  void set_node_moment(int node, const Vec3& moment);
  void set_gravity(const Vec3& g);
  void clear_loads();
  const std::vector<Vec3>& node_forces() const { return force_; }

  // Prescribe a node's pose (position + orientation); the node's DOFs are eliminated.
  void clamp(int node, const Pose& pose);
  void unclamp(int node);
  // Fix individual DOFs of a node at their current value (symmetry / planar conditions):
  // mask bits 0-2 = world translations x, y, z; bits 3-5 = body rotations x, y, z. 0 frees them.
  void fix_dofs(int node, unsigned mask);
  bool is_clamped(int node) const { return clamped_[check_node(node)] != 0; }

  double damping_rate = 1.0;  // alpha, 1/s
  LinearSolverKind linear_solver = LinearSolverKind::BlockTridiagonal;

  // On failure the state is restored to what it was before the call.
  // An indefinite Hessian is shifted (Levenberg-Marquardt); the search for the shift starts a
  // decade below the last one that worked, in this step or an earlier one (successive steps of a
  // compressed wire need similar shifts, and each failed try costs a factorisation; the
  // factorisations per control step are in bench/step_timing.py). set_state, restore_state,
  // reset_to_rest and forget_regularisation start it afresh: a step depends on the state and on
  // the steps since the last of those.
  void forget_regularisation() { last_shift_ = kMinShift; }
  SolveReport solve_static(int load_steps, const NewtonOptions& options = NewtonOptions());
  SolveReport step(double dt, const NewtonOptions& options = NewtonOptions());

  // Contact with a rigid wall along the given collision points (wall_contact.hpp). nullptr removes it.
  void set_wall(std::shared_ptr<const Wall> wall, const ContactParams& params,
                std::vector<CollisionPoint> points);
  const std::vector<CollisionPoint>& collision_points() const { return wall_contact_.points; }
  // Material abscissa of collision point k (m from the proximal end).
  double collision_point_abscissa(int k) const { return wall_contact_.abscissa[k]; }
  // The contacts of the last step or static solve (points whose gap < alarm distance).
  void contacts(std::vector<ContactRecord>& out) const;
  // Collision points with material abscissa below s_min take no part in contact (the part of
  // an inserted wire that is still outside the body).
  void set_contact_min_abscissa(double s_min) { wall_contact_.min_abscissa = s_min; }
  // Positions of the collision points (world, m).
  Vec3 collision_point_position(int k) const;
  void reset_contact_state();

  // Only nodes [first, N) are simulated (the deployed part of an inserted wire); the nodes
  // before are ignored by every solve. Changing it allocates nothing after construction.
  void set_active_begin(int first);
  int active_begin() const { return first_; }
  // Kinematic twist (the reference simulator's rotation model): turn every element's rest frame
  // about its tangent by `angle` (rad), i.e. rotate the rest curvature of the whole wire at once.
  void set_rest_twist(double angle);
  double rest_twist() const { return rest_twist_; }
  // For the next step() only: the proximal drive changed its insertion speed by `slide` (m/s).
  // The predictor slides every free node along the wire's current shape by the change (the
  // constant-velocity predictor alone would drive the old motion against the clamp's new one,
  // compressing or stretching the first elements by the whole change).
  void set_predictor_slide(double slide) { predictor_slide_ = slide; }
  // Write a node's pose and velocity directly (prescribed, not simulated nodes).
  void set_node_pose(int node, const Pose& pose, const Vec3& velocity);
  // Write a node's velocities (m/s; rad/s in its body frame), keeping its pose.
  void set_node_velocity(int node, const Vec3& velocity, const Vec3& angular_velocity);

  double elastic_energy() const;
  double kinetic_energy() const;
  void element_strains(std::vector<ElementStrain>& out) const;

  // Costs of one Newton iteration's parts at the current state, averaged over `repeats`.
  IterationTiming time_newton_iteration(int repeats);

  // Test support: the assembled static (dt = 0) or dynamic Hessian and gradient, dense, with
  // clamped DOFs eliminated. Allocates.
  Eigen::MatrixXd dense_hessian(double dt = 0.0);
  Eigen::VectorXd dense_gradient(double dt = 0.0);

 private:
  int check_node(int node) const;
  void start_increment();
  // Assemble gradient and Hessian at the current iterate. dt = 0: static. Returns false if the
  // gradient (or, with CHOLMOD, the Hessian) is not finite; the block factorisation catches a
  // Hessian that is not (factor_and_solve). Unless merit_out is null it also gets the merit at
  // the iterate, bit for bit merit()'s (the same terms summed in the same order).
  bool assemble(double dt, double load_scale, bool with_hessian, double* merit_out = nullptr);
  // Node i's load potential and incremental inertia/drag terms, added to phi (merit's order).
  void add_node_potential(double& phi, int i, double dt, double load_scale, const Vec3& x, const Quat& q,
                          const Vec3& theta) const;
  // Converged (delta_ holds the Newton step), NonFinite (the Hessian has a NaN or inf) or
  // LinearSolveFailed (not positive definite even after regularisation).
  SolveStatus factor_and_solve(SolveReport& report);
  bool hessian_finite() const;
  double merit(double dt, double load_scale, const std::vector<Vec3>& x,
               const std::vector<Quat>& q, const std::vector<Vec3>& theta) const;
  SolveStatus newton(double dt, double load_scale, const NewtonOptions& options, SolveReport& report);
  void apply_clamps(double fraction);
  // The node the chord-following trials integrate from (the clamped one, else the first), or -1
  // where they do not apply (more than one clamp, or fixed DOFs); fills chord_step_ from delta_.
  int prepare_chord_trials();
  void chord_following_trial(int root, double alpha);
  // Point k's gradient g and (unless null) Hessian h, times scale, into its element's block rows.
  void scatter_contact_terms(size_t k, const Vec3& g, const Mat3* h, double scale);
  // Re-sample the wall for points that moved far since their last sample (see rod_system.cpp);
  // returns how many linearisations changed (negative: and the assembly could not be updated).
  // beyond_reach: also those that moved beyond their linearisation's reach (ContactState::lin_reach).
  int follow_contacts(bool update_assembly, double& merit_change, bool beyond_reach = false);

  RodModel model_;
  RodState state_;
  std::vector<Vec3> force_, moment_;
  Vec3 gravity_ = Vec3::Zero();
  std::vector<char> clamped_;
  std::vector<unsigned> fixed_dofs_;
  std::vector<Pose> clamp_target_, clamp_start_;

  // Buffers (allocated once).
  BlockTridiagonal hessian_;
  BlockTridiagonalLDLT btd_;
  BlockTridiagonalLDLT btd_spare_;  // the shift search's last good factorisation while it tries a smaller shift
  CholmodSolver cholmod_;
  std::vector<Vec6> gradient_, delta_, solve_in_, solve_out_;
  std::vector<Vec3> step_start_x_, theta_acc_, trial_x_, trial_theta_;
  std::vector<Quat> step_start_q_, trial_q_;
  std::vector<Vec3> step_start_v_, step_start_w_;
  std::vector<Mat6> diag_backup_;
  RodState step_backup_;
  std::vector<ElementChord> chord_, trial_chord_;  // the iterate's element chords; a trial's
  std::vector<Vec3> chord_step_, trial_chord_vector_;  // chord change per unit Newton step; a trial's chords
  std::vector<double> chord_sign_;  // the sign pairing each element's node quaternions, from the iterate
  int first_ = 0;
  double rest_twist_ = 0.0;
  double predictor_slide_ = 0.0;
  Mat3 rest_twist_rotation_ = Mat3::Identity();
  static constexpr double kMinShift = 1e-8;  // smallest relative diagonal shift of a regularisation
  static constexpr int kMaxShiftDecades = 16;  // kMinShift to 1e6
  // The shift that last made the Hessian positive definite, kept across steps (see
  // forget_regularisation).
  double last_shift_ = kMinShift;
  ElementParams element(int e) const;  // model element with the kinematic twist applied
  // elements e .. e+count-1 for the batched kernels: the model's, or twisted copies in `twisted`
  void batch_params(int e, int count, ElementParams* twisted, const ElementParams** params) const;
  WallContact wall_contact_;
  std::vector<double> multiplier_backup_;  // the multipliers at the start of a dynamic step
};

}  // namespace endoarch
