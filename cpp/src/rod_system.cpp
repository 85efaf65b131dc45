#include "endoarch/rod_system.hpp"

#include <chrono>
#include <cmath>
#include <sstream>
#include <stdexcept>
#include <type_traits>

namespace endoarch {

namespace {
using Clock = std::chrono::steady_clock;

// All count entries finite: x * 0 is 0 for a finite x and NaN for NaN or inf, and four
// independent sums vectorise (Eigen's allFinite compares entry by entry).
bool all_finite(const double* p, int count) {
  double acc[4] = {0.0, 0.0, 0.0, 0.0};
  int i = 0;
  for (; i + 4 <= count; i += 4)
    for (int k = 0; k < 4; ++k) acc[k] += p[i + k] * 0.0;
  for (; i < count; ++i) acc[0] += p[i] * 0.0;
  return (acc[0] + acc[1]) + (acc[2] + acc[3]) == 0.0;
}
double seconds_since(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}
// f(), its duration added to `seconds` (the report's time split).
template <class F>
auto timed(double& seconds, F&& f) {
  const auto t0 = Clock::now();
  if constexpr (std::is_void_v<decltype(f())>) {
    f();
    seconds += seconds_since(t0);
  } else {
    auto result = f();
    seconds += seconds_since(t0);
    return result;
  }
}
}  // namespace

const char* to_string(SolveStatus status) {
  switch (status) {
    case SolveStatus::Converged: return "converged";
    case SolveStatus::MaxIterations: return "Newton did not converge within the iteration limit";
    case SolveStatus::NonFinite: return "non-finite value (NaN or Inf) in the rod state or forces";
    case SolveStatus::LinearSolveFailed: return "the linear solve failed (matrix not positive definite even after regularisation)";
    case SolveStatus::LineSearchFailed: return "the line search found no decrease of the potential";
    case SolveStatus::LeftLumen: return "a collision point ended the step through the vessel wall (more than 0.1 mm outside the lumen)";
  }
  return "unknown";
}

std::string SolveReport::message() const {
  std::ostringstream os;
  os << to_string(status) << " (" << iterations << " Newton iterations, " << load_steps
     << " load steps completed, last step norm " << last_step_norm << ")";
  return os.str();
}

RodSystem::RodSystem(RodModel model) : model_(std::move(model)) {
  const int n = model_.num_nodes;
  if (n < 2) throw std::invalid_argument("a rod needs at least 2 nodes");
  state_ = RodState::at_rest(model_);
  force_.assign(n, Vec3::Zero());
  moment_.assign(n, Vec3::Zero());
  clamped_.assign(n, 0);
  fixed_dofs_.assign(n, 0u);
  clamp_target_.assign(n, Pose());
  clamp_start_.assign(n, Pose());
  hessian_.resize(n);
  btd_.resize(n);
  btd_spare_.resize(n);
  gradient_.assign(n, Vec6::Zero());
  delta_.assign(n, Vec6::Zero());
  step_start_x_ = state_.position;
  step_start_q_ = state_.orientation;
  step_start_v_ = state_.velocity;
  step_start_w_ = state_.angular_velocity;
  theta_acc_.assign(n, Vec3::Zero());
  trial_x_ = state_.position;
  trial_q_ = state_.orientation;
  trial_theta_.assign(n, Vec3::Zero());
  diag_backup_.assign(n, Mat6::Zero());
  solve_in_.assign(n, Vec6::Zero());
  solve_out_.assign(n, Vec6::Zero());
  chord_.resize(n - 1);
  trial_chord_.resize(n - 1);
  chord_step_.assign(n - 1, Vec3::Zero());
  trial_chord_vector_.assign(n - 1, Vec3::Zero());
  chord_sign_.assign(n - 1, 1.0);
}

void RodSystem::start_increment() {
  // The references of the incremental potential (inertia, drag, load potentials) are the
  // current state; the accumulated rotation increment starts at zero.
  step_start_x_ = state_.position;
  step_start_q_ = state_.orientation;
  step_start_v_ = state_.velocity;
  step_start_w_ = state_.angular_velocity;
  for (auto& t : theta_acc_) t.setZero();
}

int RodSystem::check_node(int node) const {
  if (node < 0 || node >= model_.num_nodes) {
    std::ostringstream os;
    os << "node index " << node << " out of range [0, " << model_.num_nodes << ")";
    throw std::out_of_range(os.str());
  }
  return node;
}

void RodSystem::set_state(const RodState& s) {
  const size_t n = static_cast<size_t>(model_.num_nodes);
  if (s.position.size() != n || s.orientation.size() != n || s.velocity.size() != n ||
      s.angular_velocity.size() != n)
    throw std::invalid_argument("state must have " + std::to_string(n) + " nodes");
  for (size_t i = 0; i < n; ++i) {
    if (!s.position[i].allFinite() || !s.orientation[i].coeffs().allFinite() ||
        !s.velocity[i].allFinite() || !s.angular_velocity[i].allFinite())
      throw std::invalid_argument("state of node " + std::to_string(i) + " is not finite");
    if (std::abs(s.orientation[i].norm() - 1.0) > 1e-6)
      throw std::invalid_argument("orientation of node " + std::to_string(i) +
                                  " is not a unit quaternion");
  }
  state_ = s;
  for (auto& q : state_.orientation) q.normalize();
  forget_regularisation();
}

void RodSystem::reset_to_rest() {
  state_ = RodState::at_rest(model_);
  forget_regularisation();
}

void RodSystem::restore_state(const RodState& s, const std::vector<ContactState>& contacts) {
  const size_t n = static_cast<size_t>(model_.num_nodes);
  if (s.position.size() != n || s.orientation.size() != n || s.velocity.size() != n ||
      s.angular_velocity.size() != n || contacts.size() != wall_contact_.points.size())
    throw std::invalid_argument("snapshot does not belong to this rod (node or collision point count differs)");
  state_ = s;
  wall_contact_.states = contacts;
  forget_regularisation();
}

void RodSystem::set_node_force(int node, const Vec3& f) {
  check_node(node);
  if (!f.allFinite()) throw std::invalid_argument("force must be finite");
  force_[node] = f;
}

void RodSystem::set_node_moment(int node, const Vec3& m) {
  check_node(node);
  if (!m.allFinite()) throw std::invalid_argument("moment must be finite");
  moment_[node] = m;
}

void RodSystem::set_gravity(const Vec3& g) {
  if (!g.allFinite()) throw std::invalid_argument("gravity must be finite");
  gravity_ = g;
}

void RodSystem::clear_loads() {
  for (auto& f : force_) f.setZero();
  for (auto& m : moment_) m.setZero();
  gravity_.setZero();
}

void RodSystem::clamp(int node, const Pose& pose) {
  check_node(node);
  if (!pose.position.allFinite() || !pose.orientation.coeffs().allFinite() ||
      std::abs(pose.orientation.norm() - 1.0) > 1e-6)
    throw std::invalid_argument("clamp pose must be finite with a unit quaternion");
  clamped_[node] = 1;
  clamp_target_[node] = pose;
  clamp_target_[node].orientation.normalize();
}

void RodSystem::unclamp(int node) { clamped_[check_node(node)] = 0; }

void RodSystem::fix_dofs(int node, unsigned mask) {
  check_node(node);
  if (mask > 63u) throw std::invalid_argument("fix_dofs: mask must be in [0, 63]");
  fixed_dofs_[node] = mask;
}

void RodSystem::apply_clamps(double fraction) {
  for (int i = 0; i < model_.num_nodes; ++i) {
    if (!clamped_[i]) continue;
    const Pose& a = clamp_start_[i];
    const Pose& b = clamp_target_[i];
    state_.position[i] = a.position + fraction * (b.position - a.position);
    state_.orientation[i] = a.orientation.slerp(fraction, b.orientation).normalized();
  }
}

void RodSystem::set_active_begin(int first) {
  if (first < 0 || first > model_.num_nodes - 2)
    throw std::out_of_range("active_begin " + std::to_string(first) + " out of range [0, " +
                            std::to_string(model_.num_nodes - 2) + "]");
  if (first == first_) return;
  first_ = first;
  // vectors keep their capacity: no allocation after construction
  hessian_.resize(model_.num_nodes - first_);
  btd_.resize(model_.num_nodes - first_);
  btd_spare_.resize(model_.num_nodes - first_);
}

void RodSystem::set_rest_twist(double angle) {
  if (!std::isfinite(angle)) throw std::invalid_argument("rest twist must be finite");
  rest_twist_ = angle;
  rest_twist_rotation_ = Eigen::AngleAxisd(angle, Vec3::UnitX()).toRotationMatrix();
}

ElementParams RodSystem::element(int e) const {
  ElementParams p = model_.elements[e];
  if (rest_twist_ != 0.0) {
    // Kinematic twist: every element's rest frame turned about its own axis by the same angle,
    // so the rest curvature (and shear) turn with it and the twist itself costs no energy.
    p.rest_kappa = rest_twist_rotation_ * p.rest_kappa;
    p.rest_gamma = rest_twist_rotation_ * p.rest_gamma;
  }
  return p;
}

void RodSystem::batch_params(int e, int count, ElementParams* twisted, const ElementParams** params) const {
  for (int j = 0; j < count; ++j) {
    if (rest_twist_ != 0.0) {
      twisted[j] = element(e + j);
      params[j] = &twisted[j];
    } else {
      params[j] = &model_.elements[e + j];
    }
  }
}

void RodSystem::set_node_pose(int node, const Pose& pose, const Vec3& velocity) {
  check_node(node);
  state_.position[node] = pose.position;
  state_.orientation[node] = pose.orientation.normalized();
  state_.velocity[node] = velocity;
  state_.angular_velocity[node].setZero();
}

void RodSystem::set_node_velocity(int node, const Vec3& velocity, const Vec3& angular_velocity) {
  check_node(node);
  if (!velocity.allFinite() || !angular_velocity.allFinite()) throw std::invalid_argument("node velocity must be finite");
  state_.velocity[node] = velocity;
  state_.angular_velocity[node] = angular_velocity;
}

void RodSystem::set_wall(std::shared_ptr<const Wall> wall, const ContactParams& params,
                         std::vector<CollisionPoint> points) {
  assign_wall(wall_contact_, std::move(wall), params, std::move(points), model_);
  multiplier_backup_.assign(wall_contact_.points.size(), 0.0);
}

void RodSystem::reset_contact_state() { wall_contact_.states.assign(wall_contact_.points.size(), ContactState()); }

Vec3 RodSystem::collision_point_position(int k) const {
  return point_position(wall_contact_.points[k], state_.position);
}

void RodSystem::contacts(std::vector<ContactRecord>& out) const { contact_records(wall_contact_, out); }

void RodSystem::scatter_contact_terms(size_t k, const Vec3& g, const Mat3* h, double scale) {
  // Clamped nodes' rows are skipped: the assembly sets them itself (and a follow leaves them so).
  const CollisionPoint& c = wall_contact_.points[k];
  const int e = c.element, b0 = first_;
  const double w0 = 1.0 - c.t, w1 = c.t;
  if (!clamped_[e]) {
    gradient_[e].head<3>() += (scale * w0) * g;
    if (h) hessian_.diag[e - b0].topLeftCorner<3, 3>() += (scale * w0 * w0) * *h;
  }
  if (!clamped_[e + 1]) {
    gradient_[e + 1].head<3>() += (scale * w1) * g;
    if (h) hessian_.diag[e + 1 - b0].topLeftCorner<3, 3>() += (scale * w1 * w1) * *h;
  }
  if (h && !clamped_[e] && !clamped_[e + 1]) hessian_.lower[e + 1 - b0].topLeftCorner<3, 3>() += (scale * w0 * w1) * *h;
}

int RodSystem::follow_contacts(bool update_assembly, double& merit_change, bool beyond_reach) {
  // Inside a dynamic Newton solve: points that moved more than kFollowDistance from where the wall
  // was last sampled for them get a fresh sample (a snapping shaft slides millimetres along a
  // curved wall within one substep, past what one tangent plane describes). Cheap: a distance test
  // per point, an SDF sample only for the points that moved.
  // Only those points' contact terms change: merit_change gets the change of the merit, and with
  // update_assembly their old terms in gradient_ and hessian_ are replaced by the new ones (as a
  // full assembly would give them, up to round-off; measured, a full assembly and energy pass
  // after each of the ~5 follows per control step cost 6% of the step). A point on a node with
  // fixed DOFs leaves the assembly stale: the return value is then negative (its magnitude the
  // count), and the caller re-assembles.
  // (Below a substep's insertion at full speed, 2.67 mm: measured in bench/step_timing.py's
  // scenario, 0.7-2 mm took the same iterations within 2%, 3-5 mm 5% more.)
  constexpr double kFollowDistance = 1.5e-3;
  int changed = 0;
  bool stale = false;
  WallContact& wc = wall_contact_;
  Vec3 g;
  Mat3 h;
  // one point's terms, added with the sign given
  const auto add_terms = [&](size_t k, const Vec3& p, double sign) {
    const double e0 = contact_potential(wc.states[k], wc.params, wc.points[k].radius, p, &g,
                                        update_assembly ? &h : nullptr);
    if (!update_assembly || e0 == 0.0) return e0;
    const int e = wc.points[k].element;
    if (fixed_dofs_[e] || fixed_dofs_[e + 1]) {
      stale = true;
      return e0;
    }
    scatter_contact_terms(k, g, &h, sign);
    return e0;
  };
  for (size_t k = 0; k < wc.points.size(); ++k) {
    if (!wc.in_range(k, first_)) continue;
    ContactState& st = wc.states[k];
    const double radius = wc.points[k].radius;
    const Vec3 p = point_position(wc.points[k], state_.position);
    const double follow = beyond_reach ? std::min(kFollowDistance, st.lin_reach) : kFollowDistance;
    if ((p - st.lin_point).squaredNorm() < follow * follow) continue;
    const WallSample w = wc.wall->sample(p);
    // invalid: far inside (no wall within reach) or escaped (caught by the final check)
    if (!(w.valid || st.lin_valid)) {
      set_linearisation(st, *wc.wall, wc.params, radius, p, w);  // (no potential before or after)
      continue;
    }
    ++changed;
    const double before = add_terms(k, p, -1.0);
    set_linearisation(st, *wc.wall, wc.params, radius, p, w);
    merit_change += add_terms(k, p, 1.0) - before;
  }
  return stale ? -changed : changed;
}

bool RodSystem::assemble(double dt, double load_scale, bool with_hessian, double* merit_out) {
  const int n = model_.num_nodes;
  const int b0 = first_;  // node i <-> block i - b0
  // The elements write each block row they reach first (node k's from element k-1) and add to
  // it after (element k's): only the first node's row starts from zero, no zeroing pass.
  gradient_[b0].setZero();
  if (with_hessian) hessian_.diag[0].setZero();
  Vec12 ge;
  Mat12 he;
  double energy = 0.0;  // the merit, summed as merit() does
  auto one_element = [&](int e) {
    energy += element_energy_gradient_hessian(element(e), state_.position[e], state_.orientation[e],
                                              state_.position[e + 1], state_.orientation[e + 1], ge,
                                              with_hessian ? &he : nullptr, &chord_[e]);
    gradient_[e] += ge.head<6>();
    gradient_[e + 1] = ge.tail<6>();
    if (with_hessian) {
      hessian_.diag[e - b0] += he.topLeftCorner<6, 6>();
      hessian_.diag[e + 1 - b0] = he.bottomRightCorner<6, 6>();
      hessian_.lower[e + 1 - b0] = he.bottomLeftCorner<6, 6>();
    }
  };
  // Batches of element_batch_size() (8 with AVX-512), then of 4, through the SIMD kernels (the
  // same results bit for bit); the rest and any batch with a large relative rotation one by one.
  int e = b0;
  ElementParams twisted[kMaxElementBatch];
  const ElementParams* params[kMaxElementBatch];
  double batch_energy[kMaxElementBatch];
  for (const int batch : {element_batch_size(), 4})
    for (; e + batch <= n - 1; e += batch) {
      batch_params(e, batch, twisted, params);
      if (element_accumulate_batch(batch, params, &state_.position[e], &state_.orientation[e], &gradient_[e],
                                   with_hessian ? &hessian_.diag[e - b0] : nullptr, &hessian_.lower[e + 1 - b0],
                                   &chord_[e], merit_out ? batch_energy : nullptr)) {
        if (merit_out)
          for (int j = 0; j < batch; ++j) energy += batch_energy[j];
        continue;
      }
      for (int j = 0; j < batch; ++j) one_element(e + j);
    }
  // The last 1-3 elements through the 4-wide kernel too, its first lanes the elements before them
  // again (their outputs are dropped; the real lanes' block rows come out as the one-element
  // path leaves them, bit for bit): the scalar path costs about 3x per element.
  if (const int tail = n - 1 - e; tail > 0 && e - (4 - tail) >= b0) {
    const int lead = 4 - tail, e0 = e - lead;
    Vec6 g[5];
    Mat6 d[5], l[4];
    ElementChord c[4];
    double energies[4];
    g[0].setZero();
    d[0].setZero();
    batch_params(e0, 4, twisted, params);
    if (element_accumulate_batch(4, params, &state_.position[e0], &state_.orientation[e0], g, with_hessian ? d : nullptr,
                                 l, c, merit_out ? energies : nullptr)) {
      for (int j = lead; j <= 4; ++j) {
        gradient_[e0 + j] = g[j];
        if (with_hessian) hessian_.diag[e0 + j - b0] = d[j];
      }
      for (int j = lead; j < 4; ++j) {
        hessian_.lower[e0 + j + 1 - b0] = l[j];
        chord_[e0 + j] = c[j];
        if (merit_out) energy += energies[j];
      }
      e = n - 1;
    }
  }
  for (; e < n - 1; ++e) one_element(e);
  if (const WallContact& wc = wall_contact_; wc.wall) {
    Vec3 g;
    Mat3 h;
    for (size_t k = 0; k < wc.points.size(); ++k) {
      if (!wc.in_range(k, first_) || !wc.states[k].lin_valid) continue;  // no wall within reach: no potential
      const double e0 = contact_potential(wc.states[k], wc.params, wc.points[k].radius,
                                          point_position(wc.points[k], state_.position), &g,
                                          with_hessian ? &h : nullptr);
      energy += e0;
      if (e0 != 0.0) scatter_contact_terms(k, g, with_hessian ? &h : nullptr, 1.0);
    }
  }
  for (int i = b0; i < n; ++i) {
    if (merit_out) add_node_potential(energy, i, dt, load_scale, state_.position[i], state_.orientation[i], theta_acc_[i]);
    const double m = model_.node_mass[i];
    const Vec3& inertia = model_.node_inertia[i];
    gradient_[i].head<3>() -= load_scale * (force_[i] + m * gravity_);
    if (moment_[i].squaredNorm() > 0.0) {
      // V = -lambda M . phi,  phi = log(R R_ref^T); body perturbation theta = R^T omega (spatial).
      const Vec3 phi = log_quat(state_.orientation[i] * step_start_q_[i].conjugate());
      const Mat3 jl_inv = right_jacobian_inverse(-phi);
      const Mat3 rot = state_.orientation[i].toRotationMatrix();
      const Vec3 mo = load_scale * moment_[i];
      gradient_[i].tail<3>() -= rot.transpose() * (jl_inv.transpose() * mo);
      if (with_hessian) {
        const Mat3 k = jl_inv.transpose() * right_jacobian_inverse_derivative(-phi, mo);
        hessian_.diag[i - b0].bottomRightCorner<3, 3>() += rot.transpose() * (0.5 * (k + k.transpose())) * rot;
      }
    }
    if (dt > 0.0) {
      const double h = dt;
      const Vec3 a = state_.position[i] - step_start_x_[i];
      gradient_[i].head<3>() += (m / (h * h)) * (a - h * step_start_v_[i]) + (damping_rate * m / h) * a;
      const Vec3& th = theta_acc_[i];
      gradient_[i].tail<3>() += inertia.cwiseProduct((th - h * step_start_w_[i]) / (h * h) +
                                                     (damping_rate / h) * th);
      if (with_hessian) {
        hessian_.diag[i - b0].topLeftCorner<3, 3>().diagonal().array() += m / (h * h) + damping_rate * m / h;
        hessian_.diag[i - b0].bottomRightCorner<3, 3>().diagonal() += inertia * (1.0 / (h * h) + damping_rate / h);
      }
    }
  }
  if (merit_out) *merit_out = energy;
  bool finite = true;
  for (int i = b0; i < n; ++i) {
    const int k = i - b0;
    if (clamped_[i]) {
      gradient_[i].setZero();
      if (with_hessian) {
        hessian_.diag[k].setIdentity();
        if (k > 0) hessian_.lower[k].setZero();
        if (i + 1 < n) hessian_.lower[k + 1].setZero();
      }
    } else if (fixed_dofs_[i]) {
      for (int c = 0; c < 6; ++c) {
        if (!(fixed_dofs_[i] & (1u << c))) continue;
        gradient_[i](c) = 0.0;
        if (!with_hessian) continue;
        hessian_.diag[k].row(c).setZero();
        hessian_.diag[k].col(c).setZero();
        hessian_.diag[k](c, c) = 1.0;
        if (k > 0) hessian_.lower[k].row(c).setZero();
        if (i + 1 < n) hessian_.lower[k + 1].col(c).setZero();
      }
    }
    finite = finite && gradient_[i].allFinite();
  }
  // The Hessian's entries are checked only where the factorisation needs it (factor_and_solve):
  // the block factorisation fails on any entry that is not finite.
  if (with_hessian && linear_solver == LinearSolverKind::Cholmod) finite = finite && hessian_finite();
  return finite;
}

bool RodSystem::hessian_finite() const {
  for (int k = 0; k < hessian_.size(); ++k)
    if (!all_finite(hessian_.diag[k].data(), 36) || (k > 0 && !all_finite(hessian_.lower[k].data(), 36))) return false;
  return true;
}

SolveStatus RodSystem::factor_and_solve(SolveReport& report) {
  const int n = model_.num_nodes;
  const int b0 = first_;
  const int blocks = n - b0;
  // The solvers work on the active blocks (the first `blocks` slots of preallocated buffers);
  // gradient and delta are indexed by node.
  solve_in_.resize(blocks);
  solve_out_.resize(blocks);
  for (int i = b0; i < n; ++i) solve_in_[i - b0] = -gradient_[i];
  auto factor = [&]() {
    ++report.factorisations;
    return linear_solver == LinearSolverKind::Cholmod ? cholmod_.factor(hessian_) : btd_.factor(hessian_);
  };
  auto t0 = Clock::now();
  bool ok = factor();
  // A NaN or inf in the blocks fails the factorisation (its pivots are not finite): told apart from
  // an indefinite Hessian only then (checking every assembly cost 2% of the step).
  if (!ok && linear_solver == LinearSolverKind::BlockTridiagonal && !hessian_finite()) {
    report.seconds_factor += seconds_since(t0);
    return SolveStatus::NonFinite;
  }
  if (!ok) {
    // Indefinite Hessian (e.g. a compressed wire past buckling): shift the diagonal by a growing
    // fraction of itself (Levenberg-Marquardt) until it is positive definite.
    // The search starts a decade below the shift that last worked (forget_regularisation): successive
    // iterations of a compressed wire need similar shifts, and each failed try costs a (partial)
    // factorisation.
    // The shift taken is the smallest of the decades tau_j = tau_0 10^j (tau_0 as above, up to
    // 1e6) that factorises: a larger shift of a positive definite matrix stays positive definite,
    // so the search may start anywhere and walk down while it succeeds, or up while it fails. The
    // first regularisation of a control step starts at 1e-2 (where most such searches ended:
    // 1e-3 to 1 in bench/step_timing.py) instead of climbing from 1e-8, a (partial) factorisation
    // per decade; later ones start at tau_0, a decade below the last shift.
    ++report.regularisations;
    for (int k = 0; k < blocks; ++k) diag_backup_[k] = hessian_.diag[k];
    double taus[kMaxShiftDecades] = {};
    int decades = 0;
    for (double tau = std::max(kMinShift, 0.1 * last_shift_); tau <= 1e6 && decades < kMaxShiftDecades; tau *= 10.0)
      taus[decades++] = tau;
    const auto factor_shifted = [&](double tau) {
      for (int k = 0; k < blocks; ++k) {
        hessian_.diag[k] = diag_backup_[k];
        for (int c = 0; c < 6; ++c) hessian_.diag[k](c, c) += tau * std::abs(diag_backup_[k](c, c)) + 1e-300;
      }
      return factor();
    };
    int j = 0;
    if (last_shift_ == kMinShift)
      while (j + 1 < decades && taus[j] < 1e-2 * (1.0 - 1e-9)) ++j;
    int smallest_ok = -1;  // the smallest decade known to factorise
    if (factor_shifted(taus[j])) {
      smallest_ok = j;
      const bool spare = linear_solver == LinearSolverKind::BlockTridiagonal;
      for (; j > 0; --j) {
        if (spare) std::swap(btd_, btd_spare_);  // the spare keeps the factorisation that worked
        if (!factor_shifted(taus[j - 1])) {
          if (spare) std::swap(btd_, btd_spare_);
          else factor_shifted(taus[j]);
          break;
        }
        smallest_ok = j - 1;
      }
    } else {
      while (++j < decades)
        if (factor_shifted(taus[j])) {
          smallest_ok = j;
          break;
        }
    }
    // (the diagonal stays shifted by the last try; the solve uses the factorisation only)
    ok = smallest_ok >= 0;
    if (ok) last_shift_ = taus[smallest_ok];
  }
  report.seconds_factor += seconds_since(t0);
  if (!ok) return SolveStatus::LinearSolveFailed;
  t0 = Clock::now();
  if (linear_solver == LinearSolverKind::Cholmod)
    cholmod_.solve(solve_in_, solve_out_);
  else
    btd_.solve(solve_in_, solve_out_);
  report.seconds_solve += seconds_since(t0);
  // back to node indexing (delta_[i] for node i; inactive nodes get zero)
  for (int i = n - 1; i >= b0; --i) delta_[i] = solve_out_[i - b0];
  for (int i = 0; i < b0; ++i) delta_[i].setZero();
  for (int i = b0; i < n; ++i)
    if (!delta_[i].allFinite()) return SolveStatus::LinearSolveFailed;
  return SolveStatus::Converged;
}

double RodSystem::merit(double dt, double load_scale, const std::vector<Vec3>& x,
                        const std::vector<Quat>& q, const std::vector<Vec3>& theta) const {
  // Internal energy + potential of the dead forces and moments + contact + incremental
  // inertia/drag terms.
  const int n = model_.num_nodes;
  double phi = 0.0;
  ElementStrain st;
  int e = first_;
  ElementParams twisted[kMaxElementBatch];
  const ElementParams* params[kMaxElementBatch];
  double energy[kMaxElementBatch];
  for (const int batch : {element_batch_size(), 4})
    for (; e + batch <= n - 1; e += batch) {
      batch_params(e, batch, twisted, params);
      if (element_energy_batch(batch, params, &x[e], &q[e], energy)) {
        for (int j = 0; j < batch; ++j) phi += energy[j];
        continue;
      }
      for (int j = 0; j < batch; ++j) {
        element_strain(*params[j], x[e + j], q[e + j], x[e + j + 1], q[e + j + 1], st);
        phi += st.energy;
      }
    }
  if (const int tail = n - 1 - e; tail > 0 && e - (4 - tail) >= first_) {  // as in assemble
    const int lead = 4 - tail, e0 = e - lead;
    batch_params(e0, 4, twisted, params);
    if (element_energy_batch(4, params, &x[e0], &q[e0], energy)) {
      for (int j = lead; j < 4; ++j) phi += energy[j];
      e = n - 1;
    }
  }
  for (; e < n - 1; ++e) {
    element_strain(element(e), x[e], q[e], x[e + 1], q[e + 1], st);
    phi += st.energy;
  }
  if (const WallContact& wc = wall_contact_; wc.wall)
    for (size_t k = 0; k < wc.points.size(); ++k) {
      if (!wc.in_range(k, first_) || !wc.states[k].lin_valid) continue;  // no wall within reach: no potential
      phi += contact_potential(wc.states[k], wc.params, wc.points[k].radius, point_position(wc.points[k], x), nullptr,
                               nullptr);
    }
  for (int i = first_; i < n; ++i) add_node_potential(phi, i, dt, load_scale, x[i], q[i], theta[i]);
  return phi;
}

void RodSystem::add_node_potential(double& phi, int i, double dt, double load_scale, const Vec3& x, const Quat& q,
                                   const Vec3& theta) const {
  const double m = model_.node_mass[i];
  phi -= load_scale * (force_[i] + m * gravity_).dot(x - step_start_x_[i]);
  if (moment_[i].squaredNorm() > 0.0)
    phi -= load_scale * moment_[i].dot(log_quat(q * step_start_q_[i].conjugate()));
  if (dt > 0.0) {
    const double h = dt;
    const Vec3 a = x - step_start_x_[i];
    phi += 0.5 * m / (h * h) * (a - h * step_start_v_[i]).squaredNorm() + 0.5 * damping_rate * m / h * a.squaredNorm();
    const Vec3 dw = theta - h * step_start_w_[i];
    const Vec3& inertia = model_.node_inertia[i];
    phi += 0.5 / (h * h) * dw.dot(inertia.cwiseProduct(dw)) +
           0.5 * damping_rate / h * theta.dot(inertia.cwiseProduct(theta));
  }
}

// The full Newton step with the nodes placed along the rotated chords: each element keeps its
// linearly predicted chord in its (updated) midpoint frame, and positions are integrated along
// the chain from the clamped node. A straight-line position update would stretch every element
// that rotates by theta by l theta^2 / 2, and for a slender wire (EA l^2 / EI ~ 1e5) that spurious
// stretch energy dwarfs the bending energy and cripples the line search. The correction is second
// order in the step, so Newton's local quadratic convergence is kept.
// Applies only with at most one clamped node (the chain is integrated from it).
int RodSystem::prepare_chord_trials() {
  const int n = model_.num_nodes;
  int root = first_, clamps = 0;
  for (int i = first_; i < n; ++i)
    if (clamped_[i] || fixed_dofs_[i]) {
      if (clamped_[i]) root = i;
      clamps += clamped_[i] ? 1 : 2;  // fixed DOFs: the chain cannot be integrated freely
    }
  if (clamps > 1) return -1;
  // The chords' change per unit step (the line search's trials scale it: one pass per iteration),
  // and the sign that pairs each element's quaternions in its midpoint frame, taken at the
  // iterate (as its chords were) and kept for all trials: chosen per trial, it flips for an
  // element whose relative rotation is near pi, and the trial's chord turns by pi with it, so
  // that even the shortest trial moved the nodes beyond it by twice the chord (measured on
  // wound-up wires: the line search then fails at any step length).
  for (int e = first_; e < n - 1; ++e) {
    chord_sign_[e] = state_.orientation[e].dot(state_.orientation[e + 1]) < 0.0 ? -1.0 : 1.0;
    const ElementChord& c = chord_[e];
    Vec6 dth;
    dth << delta_[e].tail<3>(), delta_[e + 1].tail<3>();
    chord_step_[e] = c.rm.transpose() * (delta_[e + 1].head<3>() - delta_[e].head<3>()) + c.db_dtheta * dth;
  }
  return root;
}

void RodSystem::chord_following_trial(int root, double alpha) {
  const int n = model_.num_nodes;
  // (Measured: the divisions of the normalisations were most of this function's time; one
  // division per quaternion instead of four, and none of the square roots for the midpoint frames.)
  for (int i = first_; i < n; ++i) {
    Quat q = state_.orientation[i] * exp_quat(alpha * delta_[i].tail<3>());
    q.coeffs() *= 1.0 / std::sqrt(q.coeffs().squaredNorm());
    trial_q_[i] = q;
    trial_theta_[i] = theta_acc_[i] + alpha * delta_[i].tail<3>();
  }
  // the rotated chords first (independent), then the chain (a serial sum only)
  for (int e = first_; e < n - 1; ++e) {
    const Quat& q0 = trial_q_[e];
    const Quat& q1 = trial_q_[e + 1];
    // mid_frame(q0, q1) = m / |m| with m = q0 +- q1; m rotates v to |m|^2 R_m v, so R_m v is
    // v + (2 / |m|^2) (w u x v + u x (u x v)) with (w, u) = m: no square root needed.
    const double sign = chord_sign_[e];
    const Vec3 u = q0.vec() + sign * q1.vec();
    const double w = q0.w() + sign * q1.w();
    const Vec3 v = chord_[e].b + alpha * chord_step_[e];
    const Vec3 uv = u.cross(v);
    trial_chord_vector_[e] = v + (2.0 / (w * w + u.squaredNorm())) * (w * uv + u.cross(uv));
  }
  trial_x_[root] = state_.position[root] + alpha * delta_[root].head<3>();
  for (int i = root + 1; i < n; ++i) trial_x_[i] = trial_x_[i - 1] + trial_chord_vector_[i - 1];
  for (int i = root - 1; i >= first_; --i) trial_x_[i] = trial_x_[i + 1] - trial_chord_vector_[i];
}

// Line searches failed for tunnelling that a solve may redo after re-linearising (see newton).
constexpr int kMaxTunnelFollows = 4;

SolveStatus RodSystem::newton(double dt, double load_scale, const NewtonOptions& options,
                              SolveReport& report) {
  const int n = model_.num_nodes;
  const double length_scale = model_.total_length;
  for (int i = 0; i < first_; ++i) {
    trial_x_[i] = state_.position[i];
    trial_q_[i] = state_.orientation[i];
    trial_theta_[i] = theta_acc_[i];
  }
  double phi_current = merit(dt, load_scale, state_.position, state_.orientation, theta_acc_);
  // The first trial of each line search is evaluated by assembling there: the merit comes with the
  // gradient and Hessian (bit for bit merit()'s), which the next iteration then uses if the trial
  // is accepted (most are), instead of a separate energy pass.
  const auto swap_trial = [&] {
    state_.position.swap(trial_x_);
    state_.orientation.swap(trial_q_);
    theta_acc_.swap(trial_theta_);
  };
  bool assembled = false;  // gradient_, hessian_ and chord_ are those of the current iterate
  double newton_step = 0.0;  // the last iteration's step if it was a plain Newton step (else 0)
  int tunnel_follows = 0;
  for (int it = 0; it < options.max_iterations; ++it) {
    const int regularisations = report.regularisations;
    if (!assembled) {
      auto t0 = Clock::now();
      const bool finite = assemble(dt, load_scale, true);
      report.seconds_assembly += seconds_since(t0);
      if (!finite) return SolveStatus::NonFinite;
    }
    assembled = false;
    if (const SolveStatus linear = factor_and_solve(report); linear != SolveStatus::Converged) return linear;

    double gd = 0.0, step_norm = 0.0;
    for (int i = first_; i < n; ++i) {
      gd += gradient_[i].dot(delta_[i]);
      step_norm = std::max({step_norm, delta_[i].head<3>().norm() / length_scale, delta_[i].tail<3>().norm()});
    }
    report.last_step_norm = step_norm;

    // Backtracking (Armijo) line search on the potential.
    const double phi0 = phi_current;  // the merit of the accepted trial of the last iteration
    double alpha = 1.0;
    double phi = phi0;
    bool accepted = false;
    // Near the solution the decrease drowns in round-off: a tiny predicted decrease is accepted.
    const double roundoff = 1e-13 * (std::abs(phi0) + 1e-30);
    // A trial that takes a collision point through the wall beyond its reach is rejected like one
    // without enough decrease: points not linearised (far from the wall when sampled) feel no
    // contact potential, and an iterate could otherwise fling them tens of millimetres outside
    // (measured during snaps), where every wall query falls back to exact FCL distances.
    bool tunnelled = false;  // a trial with enough decrease was rejected for tunnelling
    const auto tunnels = [&] {
      const bool t = wall_contact_.wall && dt > 0.0 &&
                     timed(report.seconds_wall, [&] { return trial_tunnels(wall_contact_, trial_x_, state_.position, first_); });
      tunnelled = tunnelled || t;
      return t;
    };
    // The trials follow the rotated chords where that applies, scaled back by halves along that
    // path (the straight full step after a rejected chord-following one was never accepted:
    // 0 of 2958 in bench/step_timing.py).
    const int chord_root = prepare_chord_trials();
    const bool chords = chord_root >= 0;
    for (int bt = 0; bt <= options.max_backtracks + 1; ++bt) {
      if (bt > 0) {
        alpha *= 0.5;
        ++report.backtracks;
      }
      if (chords) {
        chord_following_trial(chord_root, alpha);
      } else {
        for (int i = first_; i < n; ++i) {
          trial_x_[i] = state_.position[i] + alpha * delta_[i].head<3>();
          trial_q_[i] = (state_.orientation[i] * exp_quat(alpha * delta_[i].tail<3>())).normalized();
          trial_theta_[i] = theta_acc_[i] + alpha * delta_[i].tail<3>();
        }
      }
      bool finite = true;
      if (bt == 0) {
        swap_trial();  // assemble at the trial, then back (gradient_, hessian_, trial_chord_: the trial's)
        chord_.swap(trial_chord_);
        auto t0 = Clock::now();
        finite = assemble(dt, load_scale, true, &phi);
        report.seconds_assembly += seconds_since(t0);
        swap_trial();
        chord_.swap(trial_chord_);
      } else {
        phi = merit(dt, load_scale, trial_x_, trial_q_, trial_theta_);
      }
      if (finite && std::isfinite(phi) && (phi - phi0 <= 1e-4 * alpha * gd || std::abs(gd) <= roundoff) && !tunnels()) {
        accepted = true;
        assembled = bt == 0;
        break;
      }
    }
    if (!accepted) {
      // The line search stalls in round-off (or on the kinks of a sampled wall) only near the
      // solution: a small remaining step counts as converged.
      if (step_norm < options.stall_tolerance()) return SolveStatus::Converged;
      // Every trial that lowered the merit took a point beyond its linearisation's reach through
      // the wall. A point between its reach and the follow distance feels the plane it was
      // linearised on, which may not face the wall it now meets, and the iterates close in on
      // that wall from inside until even the shortest trial crosses it. Re-linearised at the
      // iterate, it feels that wall, and the iteration is redone from there.
      if (tunnelled && tunnel_follows < kMaxTunnelFollows) {
        double merit_change = 0.0;
        const int followed = timed(report.seconds_wall, [&] { return follow_contacts(false, merit_change, true); });
        if (followed != 0) {
          ++tunnel_follows;
          phi_current = merit(dt, load_scale, state_.position, state_.orientation, theta_acc_);
          assembled = false;  // gradient_ and hessian_ hold the first trial's assembly
          newton_step = 0.0;
          continue;
        }
      }
      return SolveStatus::LineSearchFailed;
    }
    swap_trial();
    if (assembled) chord_.swap(trial_chord_);  // the trial's chords come along
    phi_current = phi;
    ++report.iterations;
    // Dynamic steps follow the wall with the points that slid far: the potential changed, so
    // the merit and (when it is the accepted trial's) the assembly are updated, and the iteration
    // goes on.
    if (dt > 0.0 && wall_contact_.wall) {
      double merit_change = 0.0;
      const bool update = assembled && options.update_followed_contacts;
      const int followed = timed(report.seconds_wall, [&] { return follow_contacts(update, merit_change); });
      if (followed != 0) {
        ++report.follows;
        if (options.update_followed_contacts) {
          phi_current += merit_change;
        } else {
          phi_current = merit(dt, load_scale, state_.position, state_.orientation, theta_acc_);
          assembled = false;
        }
        if (followed < 0) assembled = false;
        newton_step = 0.0;
        continue;
      }
    }
    if (step_norm < options.step_tolerance) return SolveStatus::Converged;
    // Two plain Newton steps in a row (full, unshifted, the potential unchanged) in the quadratic
    // regime (below 1e-3 and at least halving): the next would be about C s^2 with
    // C = s / s_prev^2. Below the tolerance, this iterate is as converged as the next would be
    // by the test above, and that iteration is saved (bench/step_timing.py counts the iterations
    // per control step). The tip paths keep their accuracy against 22 substeps: 0.27-0.34 mm at
    // most, 0.09 mm mean over 8 arches (tests/python/test_sim_simulation.py checks one).
    const bool plain = alpha == 1.0 && report.regularisations == regularisations;
    if (plain && newton_step > 0.0 && step_norm < 1e-3 && step_norm < 0.5 * newton_step &&
        step_norm * step_norm * step_norm < options.step_tolerance * newton_step * newton_step)
      return SolveStatus::Converged;
    newton_step = plain ? step_norm : 0.0;
  }
  // Out of iterations but crawling below the stall tolerance (non-smooth contact
  // switching near the solution): as good as the stalled-line-search case above.
  if (report.last_step_norm < options.stall_tolerance()) return SolveStatus::Converged;
  return SolveStatus::MaxIterations;
}

SolveReport RodSystem::solve_static(int load_steps, const NewtonOptions& options) {
  if (load_steps < 1) throw std::invalid_argument("load_steps must be >= 1, got " + std::to_string(load_steps));
  SolveReport report;
  const RodState backup = state_;
  const std::vector<ContactState> contact_backup = wall_contact_.states;
  for (int i = 0; i < model_.num_nodes; ++i)
    clamp_start_[i] = Pose{state_.position[i], state_.orientation[i]};
  step_start_x_ = state_.position;  // reference of the force potential
  const bool wall = wall_contact_.wall != nullptr;
  for (int k = 1; k <= load_steps; ++k) {
    const double lambda = static_cast<double>(k) / load_steps;
    apply_clamps(lambda);
    // With contact, repeat the solve with updated multipliers until the gaps settle.
    const int rounds = wall ? 30 : 1;
    for (int round = 0; round < rounds; ++round) {
      step_start_q_ = state_.orientation;  // moment potential: rotation since the load step began
      for (auto& t : theta_acc_) t.setZero();
      if (wall && linearise_contacts(wall_contact_, state_.position, first_) > 0) report.status = SolveStatus::LeftLumen;
      else report.status = newton(0.0, lambda, options, report);
      if (!report.ok()) {
        state_ = backup;
        wall_contact_.states = contact_backup;
        return report;
      }
      if (!wall) break;
      update_contact_state(wall_contact_, state_.position, first_, false, false);
      double worst = 0.0;
      for (const auto& c : wall_contact_.states)
        if (c.normal_force > 0.0) worst = std::max(worst, std::abs(c.gap));
      if (worst < 1e-7) break;  // contact gaps within 0.1 um of closure
    }
    if (wall) update_contact_state(wall_contact_, state_.position, first_, true, false);
    report.load_steps = k;
  }
  for (auto& v : state_.velocity) v.setZero();
  for (auto& w : state_.angular_velocity) w.setZero();
  return report;
}

// Re-linearisation rounds of a dynamic step: a buckled shaft that snaps slides collision points
// millimetres along a curved wall within one substep, past what one tangent plane describes.
constexpr int kRelinearisations = 10;
// How deep in the wall, by the distance field, a contact may end an accepted step (its
// multiplier is raised beyond it, and the substep fails if it stays). The field's trilinear
// interpolation errs by up to about 0.03 mm against the mesh near sharp walls (bench/soak.py's
// exact checks), so this keeps the penetration of the mesh itself within 0.1 mm.
constexpr double kPenetrationLimit = 7e-5;

SolveReport RodSystem::step(double dt, const NewtonOptions& options) {
  if (!(std::isfinite(dt) && dt > 0.0))
    throw std::invalid_argument("dt must be a finite number > 0 s, got " + std::to_string(dt));
  SolveReport report;
  const double slide = predictor_slide_;  // for this step only, whatever happens in it
  predictor_slide_ = 0.0;
  step_backup_ = state_;  // copy-assignment reuses the buffers: no allocation
  const int n = model_.num_nodes;
  start_increment();
  // The wall, linearised at the start-of-step positions.
  const bool wall = wall_contact_.wall != nullptr;
  if (wall && timed(report.seconds_wall, [&] { return linearise_contacts(wall_contact_, state_.position, first_); }) > 0) {
    report.status = SolveStatus::LeftLumen;
    return report;
  }
  // Predictor: constant velocity, to second order in the rotation (x += h v + h^2/2 omega x v:
  // a node turning with its frame moves on an arc, and the straight h v alone shears the short,
  // shear-stiff tip elements by the arc's sagitta), plus the change of the insertion speed
  // (set_predictor_slide): every free node slides by it along its axis and turns with the wire's
  // current curvature there, as a frame carried along the wire's shape. Turning the frames keeps
  // them consistent with the slid positions; without it a slide along the J-tip's arc sheared
  // its elements by hundreds of newtons. With the released base nodes' velocities
  // (Simulation::place_outside_nodes) it saves Newton iterations and factorisations per control
  // step over a predictor without the slide (bench/step_timing.py counts both).
  const double ds = dt * slide;
  Vec3 kappa_left = Vec3::Zero();  // body curvature of element i-1 (the rotation axis is the same in both node frames)
  for (int i = first_; i < n; ++i) {
    const Quat q0 = state_.orientation[i];
    theta_acc_[i] = dt * state_.angular_velocity[i];
    state_.position[i] += dt * state_.velocity[i] + (0.5 * dt * dt) * (q0 * state_.angular_velocity[i]).cross(state_.velocity[i]);
    if (ds != 0.0) {
      const Vec3 kappa_right = i + 1 < n ? Vec3(log_quat(q0.conjugate() * state_.orientation[i + 1]) /
                                                (model_.abscissa[i + 1] - model_.abscissa[i]))
                                         : Vec3::Zero();
      if (!clamped_[i]) {
        const int sides = (i > first_ ? 1 : 0) + (i + 1 < n ? 1 : 0);
        state_.position[i] += ds * (q0 * Vec3::UnitX());
        theta_acc_[i] += (ds / sides) * ((i > first_ ? kappa_left : Vec3::Zero()) + kappa_right);
      }
      kappa_left = kappa_right;
    }
    state_.orientation[i] = (q0 * exp_quat(theta_acc_[i])).normalized();
  }
  for (int i = first_; i < n; ++i) {
    if (!clamped_[i]) continue;
    state_.position[i] = clamp_target_[i].position;
    state_.orientation[i] = clamp_target_[i].orientation;
    theta_acc_[i] = log_quat(step_start_q_[i].conjugate() * state_.orientation[i]);
  }
  report.status = newton(dt, 1.0, options, report);
  // Points that were far from any wall when the step began but reached one during it were not
  // linearised, and points that slid along a curved wall may be through it: re-linearise those
  // (only those: the others' planes stay, so the solve restarts converged for them and takes
  // fewer Newton iterations than after re-linearising all; bench/step_timing.py) and solve
  // again (a few rounds; a point that left the distance field's reach makes the step fail, and
  // the caller retries a shorter one).
  // sampled: the last pass found nothing to re-linearise, so its wall samples are those of the
  // final positions, and the checks below reuse them.
  // The multipliers may rise within the step (raise_pressed_multipliers): kept to be put back if
  // the step fails, so that a failed step changes nothing.
  bool sampled = false;
  std::vector<ContactState>& states = wall_contact_.states;
  if (wall)
    for (size_t k = 0; k < states.size(); ++k) multiplier_backup_[k] = states[k].multiplier;
  for (int round = 0; wall && report.ok() && round < kRelinearisations; ++round) {
    int escaped = 0;
    const int missed =
        timed(report.seconds_wall, [&] { return relinearise_missed(wall_contact_, state_.position, first_, 5e-5, escaped); });
    if (missed == 0) {
      sampled = true;
      // Pressed in by the penalty beyond the final check's tolerance: raise their multipliers and
      // solve again, a few iterations from the converged state, instead of failing the substep
      // and bisecting it (two more full solves); StepStats::multiplier_updates counts them.
      if (round + 1 < kRelinearisations && raise_pressed_multipliers(wall_contact_, state_.position, first_, kPenetrationLimit) > 0) {
        ++report.multiplier_updates;
        sampled = false;
        report.status = newton(dt, 1.0, options, report);
        continue;
      }
      break;
    }
    if (escaped > 0) report.status = SolveStatus::LeftLumen;
    else report.status = newton(dt, 1.0, options, report);
  }
  // Still through the wall beyond the limit: the step fails (the caller retries shorter ones).
  if (wall && report.ok() &&
      timed(report.seconds_wall, [&] { return penetrating_points(wall_contact_, state_.position, first_, kPenetrationLimit, sampled); }) > 0)
    report.status = SolveStatus::LeftLumen;
  if (!report.ok()) {
    state_ = step_backup_;
    if (wall)
      for (size_t k = 0; k < states.size(); ++k) states[k].multiplier = multiplier_backup_[k];
    return report;
  }
  report.load_steps = 1;
  for (int i = first_; i < n; ++i) {
    state_.velocity[i] = (state_.position[i] - step_start_x_[i]) / dt;
    state_.angular_velocity[i] = theta_acc_[i] / dt;
  }
  if (wall)
    timed(report.seconds_wall, [&] { update_contact_state(wall_contact_, state_.position, first_, true, sampled); });
  state_.time += dt;
  return report;
}

double RodSystem::elastic_energy() const {
  double u = 0.0;
  ElementStrain st;
  for (int e = first_; e < model_.num_nodes - 1; ++e) {
    element_strain(element(e), state_.position[e], state_.orientation[e],
                   state_.position[e + 1], state_.orientation[e + 1], st);
    u += st.energy;
  }
  return u;
}

double RodSystem::kinetic_energy() const {
  double t = 0.0;
  for (int i = first_; i < model_.num_nodes; ++i) {
    t += 0.5 * model_.node_mass[i] * state_.velocity[i].squaredNorm();
    t += 0.5 * state_.angular_velocity[i].dot(model_.node_inertia[i].cwiseProduct(state_.angular_velocity[i]));
  }
  return t;
}

void RodSystem::element_strains(std::vector<ElementStrain>& out) const {
  out.resize(model_.num_nodes - 1);
  for (int e = 0; e < model_.num_nodes - 1; ++e)
    element_strain(element(e), state_.position[e], state_.orientation[e],
                   state_.position[e + 1], state_.orientation[e + 1], out[e]);
}

IterationTiming RodSystem::time_newton_iteration(int repeats) {
  if (repeats < 1) throw std::invalid_argument("repeats must be >= 1");
  start_increment();
  SolveReport report;
  for (int r = 0; r < repeats; ++r) {
    auto t0 = Clock::now();
    assemble(0.0, 1.0, true);
    report.seconds_assembly += seconds_since(t0);
    factor_and_solve(report);
  }
  IterationTiming timing;
  timing.assembly = report.seconds_assembly / repeats;
  timing.factor = report.seconds_factor / repeats;
  timing.solve = report.seconds_solve / repeats;
  return timing;
}

Eigen::MatrixXd RodSystem::dense_hessian(double dt) {
  start_increment();
  assemble(dt, 1.0, true);
  const int n = model_.num_nodes;
  // Active blocks only (nodes first_..N-1).
  const int blocks = n - first_;
  Eigen::MatrixXd h = Eigen::MatrixXd::Zero(6 * blocks, 6 * blocks);
  for (int k = 0; k < blocks; ++k) {
    h.block<6, 6>(6 * k, 6 * k) = hessian_.diag[k];
    if (k > 0) {
      h.block<6, 6>(6 * k, 6 * (k - 1)) = hessian_.lower[k];
      h.block<6, 6>(6 * (k - 1), 6 * k) = hessian_.lower[k].transpose();
    }
  }
  return h;
}

Eigen::VectorXd RodSystem::dense_gradient(double dt) {
  start_increment();
  assemble(dt, 1.0, false);
  Eigen::VectorXd g(6 * model_.num_nodes);
  for (int i = 0; i < model_.num_nodes; ++i) g.segment<6>(6 * i) = gradient_[i];
  return g;
}

}  // namespace endoarch
