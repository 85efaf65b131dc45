// Wire-wall contact mechanics: the per-point incremental contact potential that the Newton solver
// adds to the rod's (rod_system.hpp), the wall's expansion per point, and the contact state's
// update after a solve, as free functions over the contact data (contact.hpp). SI units.
//
// The wall is expanded per point at the start of each substep (as constraint-based solvers
// linearise it): g(p) = d(p0) + n0 . (p - p0) + (p - p0)^T K0 (p - p0) / 2 - r with the distance
// d(p0), normal n0 and, for points near the wall, the curvature K0 (the distance's Hessian, the
// wall's shape operator in the tangent plane) sampled once. Within the substep the potential is
// then smooth with an exact tangent, and a handful of wall queries per point per substep suffice.
// The curvature term matters: a tangent plane alone is off by motion^2 / (2 wall radius), 0.05 mm
// for 1 mm of sliding around a 10 mm lumen, enough to put points through the wall and force a
// re-linearised solve (with tangent planes alone a large share of all Newton iterations goes to
// those re-solves; bench/step_timing.py --no-wall-curvature runs that formulation).
//
// Normal (Signorini) contact by an augmented Lagrangian: with gap g and multiplier
// lambda (warm-started from the previous substep, updated lambda <- max(0, lambda - k_n g) after
// each solve), the potential is max(0, lambda - k_n g)^2 / (2 k_n): force max(0, lambda - k_n g)
// along the wall normal, stiffness k_n n n^T. The multiplier, not k_n, makes the penetration small.
//
// Coulomb friction with a real stick/slip distinction by return mapping (Wriggers / Laursen):
// each contact keeps an anchor on the wall; u = tangential part of (p - anchor). Trial force
// k_t |u| <= mu f_n: stick (elastic potential k_t |u|^2 / 2); otherwise slip (potential
// mu f_n (|u| - mu f_n / (2 k_t)), force mu f_n u/|u|), and after the step the anchor is pulled
// along so that the force sits on the friction cone. f_n is lagged (the normal force at the start
// of the substep) so that friction has a potential and Newton stays symmetric.
//
// A collision point p = (1 - t) x_e + t x_{e+1} touches only the two nodes of its element, so
// every contact term lands in the (e, e), (e, e+1), (e+1, e+1) blocks: the system stays
// block-tridiagonal (the rod's assembly scatters them there).
#pragma once

#include "endoarch/contact.hpp"
#include "endoarch/rod.hpp"

#include <memory>
#include <vector>

namespace endoarch {

// Position of collision point c on a rod with node positions x (world, m).
inline Vec3 point_position(const CollisionPoint& c, const std::vector<Vec3>& x) {
  return (1.0 - c.t) * x[c.element] + c.t * x[c.element + 1];
}

// ---- one collision point (radius: its wire radius) -----------------------------------------

// The wall sample w taken at p as the point's expansion. lin_point is kept even without a wall
// within reach: it is also the reference of the follow test (RodSystem::follow_contacts).
void set_linearisation(ContactState& st, const Wall& wall, const ContactParams& params, double radius,
                       const Vec3& p, const WallSample& w);
// The expanded gap at p (with its gradient w.r.t. p unless null).
double expanded_gap(const ContactState& st, double radius, const Vec3& p, Vec3* gradient);
// Contact potential at p, normal and friction (gradient and Hessian w.r.t. p unless null; zero
// without a linearised wall).
double contact_potential(const ContactState& st, const ContactParams& params, double radius, const Vec3& p,
                         Vec3* grad, Mat3* hess);
// After a converged solve, for a point at p whose true wall sample there is w: the multiplier
// update with the expanded gap the solve used, the normal force, the anchor's return mapping
// (move_anchors: a slipping anchor follows onto the friction cone) and the outputs.
void update_point_state(ContactState& st, const ContactParams& params, double radius, const Vec3& p,
                        const WallSample& w, bool move_anchors);

// ---- all collision points of one rod ---------------------------------------------------------

// The rod's contact with the wall: its collision points and their states. Positions come in
// as the rod's node positions; `first` is the rod's first simulated node (RodSystem::active_begin).
struct WallContact {
  std::shared_ptr<const Wall> wall;  // null: no contact
  ContactParams params;
  std::vector<CollisionPoint> points;
  std::vector<double> abscissa;  // material abscissa of each point, m from the proximal end
  double min_abscissa = -1.0;    // points below take no part in contact
  std::vector<ContactState> states;
  std::vector<WallSample> samples;  // relinearise_missed's wall samples, per point
  std::vector<Vec3> sample_point;   // where each was taken (NaN: none)

  // Point k takes part in contact: on a simulated element, at or beyond min_abscissa.
  bool in_range(size_t k, int first) const { return points[k].element >= first && abscissa[k] >= min_abscissa; }
};

// Sets the wall (null: none), parameters and collision points of the rod `model`'s contact,
// every point's state fresh; min_abscissa is kept. Bad parameters or points throw
// std::invalid_argument and leave `contact` as it was.
void assign_wall(WallContact& contact, std::shared_ptr<const Wall> wall, const ContactParams& params,
                 std::vector<CollisionPoint> points, const RodModel& model);
// Sample the wall at the points (start of a substep / contact round) and expand it there.
// Returns the number of points outside the lumen beyond the distance field's reach.
int linearise_contacts(WallContact& contact, const std::vector<Vec3>& x, int first);
// Re-linearise the points the substep's wall linearisation got wrong; returns their number
// (escaped: how many of them are outside the mesh beyond the field's reach). Keeps every
// point's sample in `samples`.
int relinearise_missed(WallContact& contact, const std::vector<Vec3>& x, int first, double penetration_tolerance,
                       int& escaped);
// A collision point of the trial positions trial_x is far outside the wall (and was not at x).
bool trial_tunnels(const WallContact& contact, const std::vector<Vec3>& trial_x, const std::vector<Vec3>& x,
                   int first);
// Augmented-Lagrangian update within a substep: points that the penalty presses through the
// wall deeper than the tolerance (by `samples`) take their current normal force as multiplier.
// Returns their number.
int raise_pressed_multipliers(WallContact& contact, const std::vector<Vec3>& x, int first,
                              double penetration_tolerance);
// Points through the wall by more than the tolerance (or beyond the field's reach outside);
// sampled: `samples` holds the wall at x.
int penetrating_points(const WallContact& contact, const std::vector<Vec3>& x, int first,
                       double penetration_tolerance, bool sampled);
// update_point_state for every point (points out of range are reset); sampled as above.
void update_contact_state(WallContact& contact, const std::vector<Vec3>& x, int first, bool move_anchors,
                          bool sampled);
// The active contacts (points whose gap < alarm distance or that carry a force).
void contact_records(const WallContact& contact, std::vector<ContactRecord>& out);

}  // namespace endoarch
