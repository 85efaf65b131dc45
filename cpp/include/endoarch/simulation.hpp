// The guidewire simulation: a wire pushed and twisted at its proximal end through an insertion
// point into a rigid vessel (the one object the Python layer drives). SI units.
//
// Insertion (like BeamAdapter's interventional controller, without re-meshing): the wire is
// discretised once along its whole length; nodes keep their material abscissa s (from the
// proximal end). With inserted length L_in, the material point s_ins = L - L_in sits at the
// insertion point P. Nodes with s <= s_ins are outside the body: they are prescribed on the
// insertion axis, x = P - (s_ins - s) d, oriented R_ins Rx(rotation), and not simulated; the
// last of them is the clamped base of the simulated (deployed) part. As the wire advances, nodes
// become free one by one (and are prescribed again when it is retracted). The rotation reaches
// the deployed wire through that clamp, i.e. through the torsional stiffness GJ, or (option
// kinematic_twist) turns the rest frames of the whole wire at once like the reference.
#pragma once

#include "endoarch/contact.hpp"
#include "endoarch/rod_system.hpp"

#include <memory>
#include <stdexcept>
#include <vector>

namespace endoarch {

struct SimulationOptions {
  // Per control step (2 = 67 ms each). The wire is quasi-static at these rates: the tip path
  // with 2 substeps stays close to the one with the reference's 22
  // (tests/python/test_sim_simulation.py checks it in an arch), and fewer substeps take fewer
  // Newton iterations per control step (bench/step_timing.py --substeps compares the costs).
  int substeps = 2;
  double max_translation_speed = 0.040;  // m/s (speeds are clipped to +-)
  double max_rotation_speed = 3.14;      // rad/s
  double tip_element_length = 1.5e-3;    // m, mechanical elements in the tip arc
  double shaft_element_length = 4e-3;    // m, on the shaft
  double tip_point_spacing = 0.5e-3;     // m, collision points in the distal tip_point_length
  double tip_point_length = 20e-3;       // m
  double shaft_point_spacing = 2e-3;     // m
  double damping_rate = 5.0;             // 1/s, viscous drag (blood)
  ContactParams contact;
  // Newton step tolerance: positions relative to the wire length, 1e-5 of 450 mm = 4.5 um, and
  // rotations 1e-5 rad. The solve converges quadratically by then, so the state is far closer;
  // the wall is a sampled field, and tighter tolerances buy nothing but Newton iterations
  // (bench/step_timing.py --newton-tolerance compares them). 80 iterations: a solve that needs
  // more than 40 is mostly a wound-up wire converging linearly, which a bisection would restart
  // twice at about the same cost (bench/soak.py --only --set max_iterations=N compares limits on
  // the soak's hard arches); steps that converge in fewer are unchanged.
  NewtonOptions newton = {80, 1e-5, 30};
  // A substep whose Newton solve fails is retried as two half steps, down to 2^-max_bisections of
  // the substep (snap-through of the tip, sudden contact changes); only then the step fails.
  // Six levels: steps of a wire pushed hard into a branch (bench/soak.py's recorded cases,
  // tests/python/data/soak_cases.npz) converge at 1/32 or 1/64 of a substep, sooner than the
  // fallbacks below fail at 1/16.
  int max_bisections = 6;
  // Snap damping (pseudo-transient continuation): a substep whose Newton solve still fails at
  // the smallest bisection is retried with the drag raised to this rate, then 10x and 100x it.
  // A buckled or twisted wire that snaps has (with its tiny mass) no equilibrium near its start
  // state, shorter steps do not change that, and Newton cannot cross to the far one; the heavy
  // drag makes the problem convex near the start, so the wire moves part of the way and the
  // following substeps go on (the snap takes milliseconds to tens of milliseconds instead of
  // well under one: slower than it would be, counted in StepStats::damped_substeps). Once a
  // substep needed it, later failing substeps of the same control step go to it directly.
  // It comes after the bisections, which resolve most failures at less cost
  // (bench/sim_robustness.py counts how often each fallback is used). 0 disables it.
  double snap_damping_rate = 1e4;  // 1/s
  // A substep that still fails at the smallest bisection (typically a tip jammed against the wall
  // that the commanded push would drive through it) is redone holding the inserted length, then
  // also the rotation; the rest of the control step holds the inserted length. Only if holding
  // fails too does the step raise. false: such a substep fails the step at once.
  bool hold_when_stuck = true;
  // The last try for a substep that failed all of the above: it is redone from its start (with
  // its bisections and fallbacks) allowing this many Newton iterations per solve. A wire pushed
  // hundreds of millimetres into an arch, wound up with a hundred or more contacts switching
  // between stick and slip, converges only linearly: some of its substeps need 100-200
  // iterations whatever their length, so bisecting does not help them (bench/soak.py's failures,
  // tests/python/data/soak_cases.npz). Steps that pass without it are unchanged. 0 (or at most
  // newton.max_iterations) disables it.
  int patient_iterations = 200;
  // false: rotation reaches the deployed wire through its torsional stiffness (physical);
  // true: the reference's kinematic twist, every rest frame turned at once (for parity with
  // SOFA/BeamAdapter-trained policies: no torsional wind-up, friction cannot resist it).
  bool kinematic_twist = false;
  // The push an operator's hand can give (N): when a substep's advance would compress the wire at
  // the insertion point beyond it, the substep is redone without advancing (the wire slips in the
  // hand). Without a limit, a kinematically pushed, jammed wire builds up forces of tens of newtons
  // and can be driven through the wall. 0 disables the limit.
  double max_insertion_force = 2.0;
  // std::invalid_argument naming the first bad field (contact and newton ones included) and its
  // value in SI units. These initialisers are the only statement of the defaults: the bindings
  // and the millimetre face (python/endoarch/sim/options.py) read them.
  void validate() const;
};

// Raised when a step fails (Newton diverged or produced NaN); the simulation keeps the state of
// the start of the failed control step and can be reset.
struct SimulationError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

struct StepStats {
  int newton_iterations = 0;
  int bisections = 0;
  int backtracks = 0;
  int regularisations = 0;
  int factorisations = 0;
  int stalled_substeps = 0;  // substeps in which the insertion force limit stopped the advance (the
                             // rest of the control step then holds the inserted length)
  int held_substeps = 0;     // substeps redone holding the proximal end (hold_when_stuck)
  int damped_substeps = 0;   // substeps that converged only with snap damping
  int patient_substeps = 0;  // substeps that converged only in the patient last try
  int multiplier_updates = 0;  // re-solves after raising pressed-in contacts' multipliers
  int contact_follows = 0;     // Newton iterations after which points that slid far were re-linearised
  double seconds_assembly = 0.0, seconds_factor = 0.0, seconds_solve = 0.0, seconds_total = 0.0;
  double seconds_contact_detection = 0.0;  // SolveReport::seconds_wall
};

// The state of a Simulation: everything its next step depends on besides the model (wire, wall,
// insertion point and direction, options). The clamp of the proximal nodes and the active part of
// the wire are functions of the inserted length and rotation, placed again on restore; the solver's
// buffers, factorisations and backups are scratch space that no result depends on (a restored
// snapshot steps bit for bit in any Simulation of the same model, whatever it ran before:
// tests/python/test_sim_snapshot.py). Pickled from Python by bindings/snapshot.cpp.
struct SimulationSnapshot {
  RodState rod;
  std::vector<ContactState> contacts;
  double inserted_length = 0.0;
  double rotation = 0.0;
};

class Simulation {
 public:
  // wall may be nullptr (free space). insertion_direction must be non-zero.
  Simulation(const WireSpec& wire, std::shared_ptr<const Wall> wall, const Vec3& insertion_point,
             const Vec3& insertion_direction, const SimulationOptions& options = SimulationOptions());

  void reset(double inserted_length = 0.0, double rotation = 0.0);
  // The full state (wire, contact multipliers and anchors, insertion); restore() returns to it
  // exactly: the steps after it repeat bit for bit. For look-ahead controllers that try
  // commands and go back. restore throws std::invalid_argument for another wire's snapshot.
  SimulationSnapshot snapshot() const;
  void restore(const SimulationSnapshot& snapshot);
  // Advance by `duration` seconds with the given (clipped) speeds; throws SimulationError.
  StepStats step(double translation_speed, double rotation_speed, double duration);

  double inserted_length() const { return inserted_length_; }
  double rotation() const { return rotation_; }
  double total_length() const { return rod_.model().total_length; }
  Vec3 tip_position() const { return rod_.state().position.back(); }
  // Deployed nodes, tip first, ending at the insertion point.
  void wire_positions(std::vector<Vec3>& out) const;
  // Collision points inside the body, tip first (positions, m).
  void collision_positions(std::vector<Vec3>& out) const;
  void contacts(std::vector<ContactRecord>& out) const { rod_.contacts(out); }
  const RodSystem& rod() const { return rod_; }
  const SimulationOptions& options() const { return options_; }
  int num_deployed_nodes() const { return rod_.model().num_nodes - base_node_ - 1; }
  // Axial compression of the wire where it enters the body (N, > 0 when pushed).
  double insertion_force() const;

 private:
  void place_outside_nodes(double speed);
  bool advance(double dt, double v, double w, int depth, StepStats& stats, SolveReport& last);
  // Back to a saved rod state with its inserted length and rotation (the proximal nodes placed).
  void rewind(const RodState& state, double inserted_length, double rotation);
  // One rod step of the substep from `before` (retry: restore it first) with the insertion advanced by v dt and the
  // rotation by w dt (the proximal nodes placed accordingly); adds its costs to stats.
  SolveReport solve_substep(const RodState& before, double length0, double rotation0, double dt, double v,
                            double w, bool retry, StepStats& stats);
  Pose prescribed_pose(int node) const;

  // Model: fixed at construction.
  SimulationOptions options_;
  Vec3 insertion_point_, insertion_direction_;
  Quat insertion_frame_;
  // The wire: its model, its state (poses, velocities, contact states) and its solver's scratch.
  RodSystem rod_;
  // State (with the rod's; together a SimulationSnapshot).
  double inserted_length_ = 0.0, rotation_ = 0.0;
  // Derived from the state by place_outside_nodes.
  int base_node_ = -1;  // the clamped node (last one outside), -1 before the first placement
  // Scratch: backups within one step.
  RodState start_state_, control_backup_;
  std::vector<RodState> substep_backup_;
  int iteration_limit_ = 0;  // Newton iterations per solve: newton.max_iterations, or patient_iterations in the last try
};

}  // namespace endoarch
