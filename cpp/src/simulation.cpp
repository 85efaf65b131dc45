#include "endoarch/simulation.hpp"

#include <chrono>
#include <cmath>
#include <limits>
#include <sstream>
#include <string>

namespace endoarch {

namespace {

std::string show(double v, const char* unit) {
  std::ostringstream os;
  os << v;
  if (*unit) os << ' ' << unit;
  return os.str();
}

void require_positive(double v, const char* name, const char* unit) {
  if (!(std::isfinite(v) && v > 0.0))
    throw std::invalid_argument(std::string(name) + " must be a finite number > 0, got " + show(v, unit));
}

void require_non_negative(double v, const char* name, const char* unit, const char* zero = "") {
  if (!(std::isfinite(v) && v >= 0.0))
    throw std::invalid_argument(std::string(name) + " must be a finite number >= 0" + zero + ", got " +
                                show(v, unit));
}

void require_at_least(int v, int lo, const char* name) {
  if (v < lo) throw std::invalid_argument(std::string(name) + " must be >= " + std::to_string(lo) + ", got " +
                                          std::to_string(v));
}

// Discretise each section by its target element length (arcs by the tip length).
WireSpec with_element_counts(WireSpec spec, const SimulationOptions& o) {
  for (auto& s : spec.sections)
    if (s.num_elements <= 0) {
      const double h = s.kind == Section::Kind::Arc ? o.tip_element_length : o.shaft_element_length;
      s.num_elements = std::max(1, static_cast<int>(std::ceil(s.length / h - 1e-9)));
    }
  return spec;
}

Quat frame_from_direction(const Vec3& d) {
  // Any frame with local x = d; the roll reference is fixed by this construction.
  return Quat::FromTwoVectors(Vec3::UnitX(), d).normalized();
}

}  // namespace

// Beyond this many halvings a substep's 2^-n no longer fits the retry buffers' purpose: a
// failure that 2^-30 of a substep does not resolve is not one that a shorter step resolves.
constexpr int kMaxBisections = 30;

void SimulationOptions::validate() const {
  require_at_least(substeps, 1, "substeps");
  require_positive(max_translation_speed, "max_translation_speed", "m/s");
  require_positive(max_rotation_speed, "max_rotation_speed", "rad/s");
  require_positive(tip_element_length, "tip_element_length", "m");
  require_positive(shaft_element_length, "shaft_element_length", "m");
  require_positive(tip_point_spacing, "tip_point_spacing", "m");
  require_non_negative(tip_point_length, "tip_point_length", "m");
  require_positive(shaft_point_spacing, "shaft_point_spacing", "m");
  require_non_negative(damping_rate, "damping_rate", "1/s");
  require_at_least(max_bisections, 0, "max_bisections");
  if (max_bisections > kMaxBisections)
    throw std::invalid_argument("max_bisections must be <= " + std::to_string(kMaxBisections) + ", got " +
                                std::to_string(max_bisections));
  require_non_negative(snap_damping_rate, "snap_damping_rate", "1/s", " (0 = off)");
  require_non_negative(max_insertion_force, "max_insertion_force", "N", " (0 = no limit)");
  require_at_least(patient_iterations, 0, "patient_iterations");
  contact.validate();
  require_at_least(newton.max_iterations, 1, "newton.max_iterations");
  require_positive(newton.step_tolerance, "newton.step_tolerance", "");
  require_at_least(newton.max_backtracks, 0, "newton.max_backtracks");
}

Simulation::Simulation(const WireSpec& wire, std::shared_ptr<const Wall> wall, const Vec3& insertion_point,
                       const Vec3& insertion_direction, const SimulationOptions& options)
    : options_((options.validate(), options)),
      insertion_point_(insertion_point),
      insertion_direction_(insertion_direction),
      rod_(build_rod_model(with_element_counts(wire, options), 0)) {
  if (!insertion_point.allFinite()) throw std::invalid_argument("insertion_point must be finite");
  if (!insertion_direction.allFinite() || insertion_direction.norm() < 1e-12)
    throw std::invalid_argument("insertion_direction must be finite and non-zero");
  insertion_direction_.normalize();
  insertion_frame_ = frame_from_direction(insertion_direction_);
  rod_.damping_rate = options_.damping_rate;
  if (wall) {
    const WallSample w = wall->sample(insertion_point_);
    if (!(w.distance > 0.0))
      throw std::invalid_argument("insertion_point lies outside the vessel lumen (signed distance " +
                                  std::to_string(w.distance * 1e3) + " mm)");
    rod_.set_wall(std::move(wall), options_.contact,
                  collision_points(rod_.model(), options_.tip_point_length, options_.tip_point_spacing,
                                   options_.shaft_point_spacing));
  }
  start_state_ = rod_.state();
  control_backup_ = start_state_;
  substep_backup_.assign(options_.max_bisections + 1, start_state_);
  reset();
}

Pose Simulation::prescribed_pose(int node) const {
  // On the insertion axis, behind the insertion point by (s_ins - s), with the applied roll.
  const double s_ins = total_length() - inserted_length_;
  const double s = rod_.model().abscissa[node];
  Pose p;
  p.position = insertion_point_ - (s_ins - s) * insertion_direction_;
  const double roll = options_.kinematic_twist ? 0.0 : rotation_;  // kinematic: the rest frames turn instead
  p.orientation = (insertion_frame_ * Quat(Eigen::AngleAxisd(roll, Vec3::UnitX()))).normalized();
  return p;
}

void Simulation::place_outside_nodes(double speed) {
  const RodModel& m = rod_.model();
  const int n = m.num_nodes;
  const double s_ins = total_length() - inserted_length_;
  int base = 0;  // last node with s <= s_ins
  while (base + 1 < n && m.abscissa[base + 1] <= s_ins + 1e-12) ++base;
  base = std::min(base, n - 2);  // at least one element is always simulated
  if (base != base_node_) {
    if (base_node_ >= 0) rod_.unclamp(base_node_);
    // Nodes released into the vessel (the old base, clamped at rest, and any between it and the
    // new base) go on with the first free node's velocities: else the predictor holds the old
    // base back while its neighbour moves on, stretching their element by a whole substep's
    // insertion (measured: predicted energies of 40-90 J, against ~0.02 J at equilibrium, in 18%
    // of the substeps).
    if (base_node_ >= 0 && base < base_node_ && base_node_ + 1 < n) {
      const RodState& s = rod_.state();
      const Vec3 v = s.velocity[base_node_ + 1], w = s.angular_velocity[base_node_ + 1];
      for (int i = base + 1; i <= base_node_; ++i) rod_.set_node_velocity(i, v, w);
    }
    rod_.set_active_begin(base);
    base_node_ = base;
  }
  const Vec3 velocity = speed * insertion_direction_;
  for (int i = 0; i <= base; ++i) rod_.set_node_pose(i, prescribed_pose(i), velocity);
  rod_.clamp(base, prescribed_pose(base));
  rod_.set_contact_min_abscissa(s_ins);
  if (options_.kinematic_twist) rod_.set_rest_twist(rotation_);
}

void Simulation::reset(double inserted_length, double rotation) {
  if (!(std::isfinite(inserted_length) && inserted_length >= 0.0 && inserted_length <= total_length()))
    throw std::invalid_argument("inserted_length must lie in [0, total length]");
  if (!std::isfinite(rotation)) throw std::invalid_argument("rotation must be finite");
  rod_.set_state(start_state_);
  rod_.reset_contact_state();
  inserted_length_ = inserted_length;
  rotation_ = rotation;
  // Deployed part in its rest shape relative to the base: place every node from the rest shape
  // transformed so that the base node's rest frame sits at its prescribed pose. The old base
  // is released first: a node left clamped would pin the wire where it once entered.
  if (base_node_ >= 0) rod_.unclamp(base_node_);
  base_node_ = -1;
  place_outside_nodes(0.0);
  const RodModel& m = rod_.model();
  const Pose base = prescribed_pose(base_node_);
  const Quat to_world = base.orientation * m.rest_orientation[base_node_].conjugate();
  RodState s = rod_.state();
  for (int i = base_node_ + 1; i < m.num_nodes; ++i) {
    s.position[i] = base.position + to_world * (m.rest_position[i] - m.rest_position[base_node_]);
    s.orientation[i] = (to_world * m.rest_orientation[i]).normalized();
    s.velocity[i].setZero();
    s.angular_velocity[i].setZero();
  }
  rod_.set_state(s);
}

SimulationSnapshot Simulation::snapshot() const {
  return SimulationSnapshot{rod_.state(), rod_.contact_states(), inserted_length_, rotation_};
}

void Simulation::restore(const SimulationSnapshot& snap) {
  if (!(std::isfinite(snap.inserted_length) && snap.inserted_length >= 0.0 && snap.inserted_length <= total_length()) ||
      !std::isfinite(snap.rotation))
    throw std::invalid_argument("snapshot: inserted length or rotation out of range");
  if (snap.rod.position.size() != rod_.state().position.size() || snap.contacts.size() != rod_.contact_states().size())
    throw std::invalid_argument("snapshot does not belong to this simulation (node or collision point count differs)");
  inserted_length_ = snap.inserted_length;
  rotation_ = snap.rotation;
  place_outside_nodes(0.0);                       // base node, clamp, active part, rest twist
  rod_.restore_state(snap.rod, snap.contacts);   // then the saved poses and velocities exactly
}

StepStats Simulation::step(double translation_speed, double rotation_speed, double duration) {
  if (!std::isfinite(translation_speed))
    throw std::invalid_argument("translation_speed must be finite, got " + show(translation_speed, "m/s"));
  if (!std::isfinite(rotation_speed))
    throw std::invalid_argument("rotation_speed must be finite, got " + show(rotation_speed, "rad/s"));
  require_positive(duration, "duration", "s");
  {
    // The inertia terms divide by the substep squared, down to the smallest bisection.
    const double parts = options_.substeps * std::ldexp(1.0, options_.max_bisections);
    const double dt_min = duration / parts;
    if (!std::isfinite(1.0 / (dt_min * dt_min)))
      throw std::invalid_argument("duration must be at least " +
                                  show(parts / std::sqrt(std::numeric_limits<double>::max()), "s") +
                                  " (1 / (duration / substeps / 2^max_bisections)^2 must be finite), got " +
                                  show(duration, "s"));
  }
  const auto t0 = std::chrono::steady_clock::now();
  const double v = std::clamp(translation_speed, -options_.max_translation_speed, options_.max_translation_speed);
  const double w = std::clamp(rotation_speed, -options_.max_rotation_speed, options_.max_rotation_speed);
  const double dt = duration / options_.substeps;
  control_backup_ = rod_.state();  // reuses its buffers after the first step
  rod_.forget_regularisation();    // a control step depends on its start state only (snapshots)
  const double length0 = inserted_length_, rotation0 = rotation_;
  StepStats stats;
  iteration_limit_ = options_.newton.max_iterations;  // each step starts with it, even after an exception in a last try
  for (int k = 0; k < options_.substeps; ++k) {
    SolveReport last;
    // Once the insertion force limit (or a hold, below) has stopped the advance, the rest of this
    // control step holds the inserted length: a jammed wire would fail again in every substep, and
    // each failed try costs a full solve.
    const bool holding = stats.stalled_substeps > 0 || stats.held_substeps > 0;
    const double v_k = holding && v > 0.0 ? 0.0 : v;
    const double length_k = inserted_length_, rotation_k = rotation_;
    bool ok = advance(dt, v_k, w, 0, stats, last);
    // A tip jammed against the wall that the push (or twist) would drive through it, even in the
    // smallest bisection: redo the substep holding the inserted length, then also the rotation
    // (the wire slips in the operator's hand, as at the insertion force limit).
    for (int hold = 0; !ok && options_.hold_when_stuck && hold < 2; ++hold) {
      const double w_h = hold == 0 ? w : 0.0;
      if (hold == 0 && v_k == 0.0) continue;  // already holding the insertion: go on to the twist
      if (hold == 1 && w == 0.0) break;
      rewind(substep_backup_[0], length_k, rotation_k);  // the state at the start of this substep
      ++stats.held_substeps;
      ok = advance(dt, 0.0, w_h, 0, stats, last);
    }
    if (!ok && options_.patient_iterations > options_.newton.max_iterations) {
      rewind(substep_backup_[0], length_k, rotation_k);
      iteration_limit_ = options_.patient_iterations;
      ok = advance(dt, v_k, w, 0, stats, last);
      iteration_limit_ = options_.newton.max_iterations;
      if (ok) ++stats.patient_substeps;
    }
    if (!ok) {
      rewind(control_backup_, length0, rotation0);  // back to the start of the control step
      std::ostringstream os;
      os << "simulation step failed in substep " << k + 1 << " of " << options_.substeps << " (after "
         << options_.max_bisections << " bisections): " << last.message();
      throw SimulationError(os.str());
    }
  }
  stats.seconds_total = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return stats;
}

void Simulation::rewind(const RodState& state, double inserted_length, double rotation) {
  inserted_length_ = inserted_length;
  rotation_ = rotation;
  place_outside_nodes(0.0);
  rod_.set_state(state);
}

SolveReport Simulation::solve_substep(const RodState& before, double length0, double rotation0, double dt,
                                      double v, double w, bool retry, StepStats& stats) {
  if (retry) rewind(before, length0, rotation0);  // rod_.step restored the rod, not the insertion
  // The wire's sliding speed at the insertion point in the last substep: that of the first free
  // node along its axis (the clamped base node itself is placed before each substep, at rest).
  const RodState& s0 = rod_.state();
  const int first_free = std::min(base_node_ + 1, rod_.model().num_nodes - 1);
  const double slide0 = s0.velocity[first_free].dot(s0.orientation[first_free] * Vec3::UnitX());
  inserted_length_ = std::clamp(length0 + v * dt, 0.0, total_length());
  rotation_ = rotation0 + w * dt;
  const double slide = (inserted_length_ - length0) / dt;
  place_outside_nodes(slide);
  rod_.set_predictor_slide(slide - slide0);
  NewtonOptions newton = options_.newton;
  newton.max_iterations = iteration_limit_;
  const SolveReport r = rod_.step(dt, newton);
  stats.newton_iterations += r.iterations;
  stats.backtracks += r.backtracks;
  stats.multiplier_updates += r.multiplier_updates;
  stats.contact_follows += r.follows;
  stats.regularisations += r.regularisations;
  stats.factorisations += r.factorisations;
  stats.seconds_assembly += r.seconds_assembly;
  stats.seconds_factor += r.seconds_factor;
  stats.seconds_solve += r.seconds_solve;
  stats.seconds_contact_detection += r.seconds_wall;
  return r;
}

bool Simulation::advance(double dt, double v, double w, int depth, StepStats& stats, SolveReport& last) {
  const double length0 = inserted_length_, rotation0 = rotation_;
  RodState& before = substep_backup_[depth];  // one buffer per bisection depth: no allocation
  before = rod_.state();
  last = solve_substep(before, length0, rotation0, dt, v, w, false, stats);
  // Snap damping (see SimulationOptions): heavier drag once even the smallest bisection failed
  // (a shorter step does not help a snap: the wire's inertia is negligible at any step used here),
  // or at once when an earlier substep of this control step needed it (the snap is still going on:
  // the bisections would only fail again, at a full solve each).
  const bool snapping = depth == options_.max_bisections || stats.damped_substeps > 0;
  if (!last.ok() && snapping && options_.snap_damping_rate > 0.0) {
    const double base_rate = rod_.damping_rate;
    for (int k = 0; k < 3 && !last.ok(); ++k) {
      rod_.damping_rate = options_.snap_damping_rate * std::pow(10.0, k);
      last = solve_substep(before, length0, rotation0, dt, v, w, true, stats);
    }
    rod_.damping_rate = base_rate;
    if (last.ok()) ++stats.damped_substeps;
  }
  if (last.ok()) {
    if (options_.max_insertion_force > 0.0 && v > 0.0 && inserted_length_ > length0 &&
        insertion_force() > options_.max_insertion_force) {
      // Too hard a push: redo this substep holding the inserted length.
      rewind(before, length0, rotation0);
      ++stats.stalled_substeps;
      return advance(dt, 0.0, w, depth, stats, last);
    }
    return true;
  }
  rewind(before, length0, rotation0);  // rod_.step restored the rod; undo the insertion increment
  if (depth >= options_.max_bisections) return false;
  // Two half steps.
  ++stats.bisections;
  return advance(0.5 * dt, v, w, depth + 1, stats, last) && advance(0.5 * dt, v, w, depth + 1, stats, last);
}

double Simulation::insertion_force() const {
  // Axial compression of the first deployed element (its stress resultant along the tangent).
  ElementStrain st;
  const int e = base_node_;
  const RodModel& m = rod_.model();
  element_strain(m.elements[e], rod_.state().position[e], rod_.state().orientation[e],
                 rod_.state().position[e + 1], rod_.state().orientation[e + 1], st);
  return -st.force.x();
}

void Simulation::wire_positions(std::vector<Vec3>& out) const {
  out.clear();
  const auto& x = rod_.state().position;
  for (int i = rod_.model().num_nodes - 1; i > base_node_; --i) out.push_back(x[i]);
  out.push_back(insertion_point_);
}

void Simulation::collision_positions(std::vector<Vec3>& out) const {
  out.clear();
  const double s_ins = total_length() - inserted_length_;
  const auto& pts = rod_.collision_points();
  for (int k = static_cast<int>(pts.size()) - 1; k >= 0; --k) {
    if (rod_.collision_point_abscissa(k) >= s_ins) out.push_back(rod_.collision_point_position(k));
  }
}

}  // namespace endoarch
