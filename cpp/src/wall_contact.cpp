#include "endoarch/wall_contact.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

namespace endoarch {

void set_linearisation(ContactState& st, const Wall& wall, const ContactParams& params, double radius,
                       const Vec3& p, const WallSample& w) {
  st.lin_point = p;
  st.lin_valid = w.valid;
  // far_outside(q) needs a distance below -outside_reach() at q, and the distance is 1-Lipschitz
  st.lin_reach = wall.outside_reach() + std::max(0.0, wall.distance_lower_bound(w));
  if (!w.valid) return;
  st.lin_normal = w.normal;
  st.lin_distance = w.distance;
  // only near the wall: the curvature takes four more samples
  if (params.curvature_range > 0.0 && w.distance - radius < params.curvature_range)
    st.lin_curvature = wall.curvature(p, w.normal);
  else st.lin_curvature.setZero();
}

double expanded_gap(const ContactState& st, double radius, const Vec3& p, Vec3* gradient) {
  const Vec3 d = p - st.lin_point;
  const Vec3 kd = st.lin_curvature * d;
  if (gradient) *gradient = st.lin_normal + kd;
  return st.lin_distance + st.lin_normal.dot(d) + 0.5 * d.dot(kd) - radius;
}

double contact_potential(const ContactState& st, const ContactParams& params, double radius, const Vec3& p,
                         Vec3* grad, Mat3* hess) {
  if (grad) grad->setZero();
  if (hess) hess->setZero();
  if (!st.lin_valid) return 0.0;
  const double kn = params.normal_stiffness;
  const Vec3& n = st.lin_normal;
  double energy = 0.0;
  // Normal: max(0, lambda - k_n g)^2 / (2 k_n) with the expanded gap.
  Vec3 dg;
  const double gap = expanded_gap(st, radius, p, &dg);
  const double fn = std::max(0.0, st.multiplier - kn * gap);
  if (fn > 0.0) {
    energy += 0.5 * fn * fn / kn;
    if (grad) *grad -= fn * dg;
    if (hess) *hess += kn * dg * dg.transpose() - fn * st.lin_curvature;
  }
  // Friction with the lagged normal force of the previous step.
  const double mu_fn = params.friction * st.normal_force;
  if (mu_fn > 0.0 && st.has_anchor) {
    const double kt = params.tangential_stiffness;
    const Mat3 pt = Mat3::Identity() - n * n.transpose();
    const Vec3 u = pt * (p - st.anchor);
    const double un = u.norm();
    if (kt * un <= mu_fn) {  // stick
      energy += 0.5 * kt * un * un;
      if (grad) *grad += kt * u;
      if (hess) *hess += kt * pt;
    } else {  // slip
      energy += mu_fn * (un - 0.5 * mu_fn / kt);
      const Vec3 dir = u / un;
      if (grad) *grad += mu_fn * dir;
      if (hess) *hess += (mu_fn / un) * (pt - dir * dir.transpose());
    }
  }
  return energy;
}

void update_point_state(ContactState& st, const ContactParams& params, double radius, const Vec3& p,
                        const WallSample& w, bool move_anchors) {
  const double kn = params.normal_stiffness;
  const double kt = params.tangential_stiffness;
  st.position = p;
  st.gap = w.distance - radius;
  st.normal = st.lin_valid ? st.lin_normal : w.normal;
  double fn = 0.0;
  if (st.lin_valid) {
    fn = std::max(0.0, st.multiplier - kn * expanded_gap(st, radius, p, nullptr));
  }
  st.multiplier = fn;
  st.normal_force = fn;
  st.active = fn > 0.0 || (w.valid && st.gap < params.alarm_distance);
  st.tangential_force.setZero();
  if (fn > 0.0) {
    if (!st.has_anchor) {
      // a new contact sticks where it began (the linearisation point is the start of the step)
      st.anchor = st.lin_valid ? st.lin_point : p;
      st.has_anchor = true;
    }
    const Mat3 pt = Mat3::Identity() - st.normal * st.normal.transpose();
    const Vec3 u = pt * (p - st.anchor);
    const double mu_fn = params.friction * fn;
    Vec3 force = -kt * u;  // on the wire
    if (force.norm() > mu_fn) {
      force *= mu_fn / force.norm();
      // slip: the anchor follows so that the force is on the cone (in static contact rounds
      // only once the rounds have settled, so a round run with a lagged normal force cannot
      // turn a sticking contact into a sliding one)
      if (move_anchors) st.anchor = p + force / kt;
    }
    st.tangential_force = force;
  } else {
    st.has_anchor = false;
  }
}

void assign_wall(WallContact& contact, std::shared_ptr<const Wall> wall, const ContactParams& params,
                 std::vector<CollisionPoint> points, const RodModel& model) {
  params.validate();
  for (const auto& c : points)
    if (c.element < 0 || c.element >= model.num_elements() || !(c.t >= 0.0 && c.t <= 1.0) || !(c.radius >= 0.0))
      throw std::invalid_argument("collision point out of range (element, t in [0, 1], radius >= 0)");
  contact.wall = std::move(wall);
  contact.params = params;
  contact.points = std::move(points);
  const size_t count = contact.points.size();
  contact.states.assign(count, ContactState());
  contact.samples.assign(count, WallSample{0.0, Vec3::Zero(), false});
  contact.sample_point.assign(count, Vec3::Constant(std::numeric_limits<double>::quiet_NaN()));  // none yet
  contact.abscissa.resize(count);
  for (size_t k = 0; k < count; ++k) {
    const int e = contact.points[k].element;
    contact.abscissa[k] = model.abscissa[e] + contact.points[k].t * (model.abscissa[e + 1] - model.abscissa[e]);
  }
}

int linearise_contacts(WallContact& contact, const std::vector<Vec3>& x, int first) {
  int escaped = 0;
  for (size_t k = 0; k < contact.points.size(); ++k) {
    ContactState& st = contact.states[k];
    st.lin_valid = false;
    if (!contact.in_range(k, first)) continue;
    const Vec3 p = point_position(contact.points[k], x);
    // The last substep's final wall check sampled the points where this one starts: the same
    // query (the wall is immutable), so its answer is reused when the position is the same.
    const WallSample w = contact.sample_point[k] == p ? contact.samples[k] : contact.wall->sample(p);
    set_linearisation(st, *contact.wall, contact.params, contact.points[k].radius, p, w);
    if (!w.valid && w.distance < 0.0) ++escaped;  // outside the mesh, beyond the band
  }
  return escaped;
}

int relinearise_missed(WallContact& contact, const std::vector<Vec3>& x, int first, double penetration_tolerance,
                       int& escaped) {
  // Points the linearisation got wrong: not linearised but now near or beyond the wall, or
  // linearised but now penetrating the true wall by more than the tolerance (they slid along
  // the tangent plane past a curved or branching wall). They are re-linearised where they are
  // now; the others keep their planes, so the next solve starts converged for them.
  int missed = 0;
  escaped = 0;
  for (size_t k = 0; k < contact.points.size(); ++k) {
    if (!contact.in_range(k, first)) continue;
    ContactState& st = contact.states[k];
    const double radius = contact.points[k].radius;
    const Vec3 p = point_position(contact.points[k], x);
    const WallSample w = contact.wall->sample(p);
    contact.samples[k] = w;
    contact.sample_point[k] = p;
    const double gap = w.distance - radius;
    const bool out = !w.valid && w.distance < 0.0;
    // (A point through the wall that its expansion places there too is pressed in by the penalty
    // within the substep, not misdescribed: a new expansion at the same place would change nothing.)
    if (!(out || (!st.lin_valid && w.valid && gap < contact.params.alarm_distance) ||
          (st.lin_valid && w.valid && gap < -penetration_tolerance &&
           expanded_gap(st, radius, p, nullptr) - gap > penetration_tolerance)))
      continue;
    ++missed;
    escaped += out ? 1 : 0;
    set_linearisation(st, *contact.wall, contact.params, radius, p, w);
  }
  return missed;
}

bool trial_tunnels(const WallContact& contact, const std::vector<Vec3>& trial_x, const std::vector<Vec3>& x,
                   int first) {
  // Only points that moved farther than the wall's outside reach plus their distance from the
  // wall since their linearisation can have got beyond it (ContactState::lin_reach); a distance
  // test for the others, so that most points skip the field sample here.
  // A point already beyond it in the current iterate (the predictor can put it there) does not
  // count: no trial could help that.
  for (size_t k = 0; k < contact.points.size(); ++k) {
    if (!contact.in_range(k, first)) continue;
    const Vec3 p = point_position(contact.points[k], trial_x);
    const double reach = contact.states[k].lin_reach;
    if ((p - contact.states[k].lin_point).squaredNorm() < reach * reach) continue;
    if (contact.wall->far_outside(p) && !contact.wall->far_outside(point_position(contact.points[k], x))) return true;
  }
  return false;
}

int raise_pressed_multipliers(WallContact& contact, const std::vector<Vec3>& x, int first,
                              double penetration_tolerance) {
  // The multiplier carries what the penalty alone would press in: a contact whose force grew by
  // more than k_n * tolerance within one substep ends that deep in the wall. One update of its
  // multiplier (lambda <- max(0, lambda - k_n g)) and a re-solve from the converged state (a few
  // iterations) replaces failing the substep and bisecting it (two more full solves).
  const double kn = contact.params.normal_stiffness;
  int raised = 0;
  for (size_t k = 0; k < contact.points.size(); ++k) {
    if (!contact.in_range(k, first)) continue;
    ContactState& st = contact.states[k];
    const double radius = contact.points[k].radius;
    const WallSample& w = contact.samples[k];
    if (!st.lin_valid || !w.valid || w.distance - radius >= -penetration_tolerance) continue;
    const double fn = st.multiplier - kn * expanded_gap(st, radius, point_position(contact.points[k], x), nullptr);
    if (fn <= st.multiplier) continue;
    st.multiplier = fn;
    ++raised;
  }
  return raised;
}

int penetrating_points(const WallContact& contact, const std::vector<Vec3>& x, int first,
                       double penetration_tolerance, bool sampled) {
  // Points really through the wall: beyond the distance field's reach outside, or deeper than the
  // tolerance (points that only came within the alarm distance are not counted).
  int through = 0;
  for (size_t k = 0; k < contact.points.size(); ++k) {
    if (!contact.in_range(k, first)) continue;
    const WallSample w = sampled ? contact.samples[k] : contact.wall->sample(point_position(contact.points[k], x));
    if ((!w.valid && w.distance < 0.0) || (w.valid && w.distance - contact.points[k].radius < -penetration_tolerance))
      ++through;
  }
  return through;
}

void update_contact_state(WallContact& contact, const std::vector<Vec3>& x, int first, bool move_anchors,
                          bool sampled) {
  // After a converged solve: multiplier update with the linearised gap the solve used, the
  // normal force, the anchor return mapping, and the outputs (with the true gap).
  for (size_t k = 0; k < contact.points.size(); ++k) {
    ContactState& st = contact.states[k];
    if (!contact.in_range(k, first)) {
      st = ContactState();
      continue;
    }
    const Vec3 p = point_position(contact.points[k], x);
    const WallSample w = sampled ? contact.samples[k] : contact.wall->sample(p);
    update_point_state(st, contact.params, contact.points[k].radius, p, w, move_anchors);
  }
}

void contact_records(const WallContact& contact, std::vector<ContactRecord>& out) {
  out.clear();
  for (size_t k = 0; k < contact.states.size(); ++k) {
    const ContactState& st = contact.states[k];
    if (!st.active) continue;
    out.push_back({static_cast<int>(k), st.position, st.normal, st.normal_force, st.tangential_force, st.gap});
  }
}

}  // namespace endoarch
