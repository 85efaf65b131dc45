// The beam element: a discrete geometrically exact (Simo-Reissner / Cosserat) rod element with
// strains at the element midpoint.
//
//   psi   = log(R0^T R1)                       relative rotation vector
//   R_m   = R0 exp(psi / 2)                    midpoint frame (= normalised q0 + q1)
//   gamma = R_m^T (x1 - x0) / l - e_x - gamma_rest   stretch (x) and shear (y, z)
//   kappa = psi / l - kappa_rest                   twist (x) and bending (y, z)
//   U     = l / 2 (gamma^T C_gamma gamma + kappa^T C_kappa kappa)
//
// Objective (rigid motions leave psi and R_m^T (x1 - x0) unchanged), exact for constant-curvature
// rest arcs (strains measured against the element's own rest frames), locking free (one-point
// integration), second-order convergent. Gradient and the consistent Hessian (material AND
// geometric parts) are analytic, with respect to the perturbation
//   z = (a0, theta0, a1, theta1):  x_k <- x_k + a_k,  R_k <- R_k exp([theta_k]x).
#pragma once

#include "endoarch/rod.hpp"

namespace endoarch {

using Vec12 = Eigen::Matrix<double, 12, 1>;
using Mat12 = Eigen::Matrix<double, 12, 12>;

struct ElementStrain {
  Vec3 gamma;       // stretch/shear strain (minus rest)
  Vec3 kappa;       // twist/curvature strain (minus rest), 1/m
  Vec3 force;       // n = C_gamma gamma, in the midpoint frame, N
  Vec3 moment;      // m = C_kappa kappa, in the midpoint frame, N m
  Quat mid_frame;   // R_m
  double energy;    // J
};

// Strains and energy only (cheap; used by line searches and outputs).
void element_strain(const ElementParams& p, const Vec3& x0, const Quat& q0, const Vec3& x1,
                    const Quat& q1, ElementStrain& out);

// The element's chord in its midpoint frame, b = R_m^T (x1 - x0), and its linearisation:
// db = R_m^T (a1 - a0) + db_dtheta (theta0, theta1). The Newton update uses it to move nodes
// along the rotated chords instead of along straight lines (see rod_system.cpp).
struct ElementChord {
  Vec3 b;
  Mat3 rm;
  Eigen::Matrix<double, 3, 6> db_dtheta;
};

// Energy, gradient and (if hessian != nullptr) the consistent 12x12 Hessian; optionally the
// chord linearisation.
double element_energy_gradient_hessian(const ElementParams& p, const Vec3& x0, const Quat& q0,
                                       const Vec3& x1, const Quat& q1, Vec12& gradient,
                                       Mat12* hessian, ElementChord* chord = nullptr);

// Batches of B consecutive elements through SIMD kernels (lanes across elements), bit for bit
// the results of the one-element functions. B is 4, or element_batch_size() (8 where the CPU has
// AVX-512, else 4: AVX, or the x86-64 baseline SSE2); at most kMaxElementBatch.
constexpr int kMaxElementBatch = 8;
int element_batch_size();
// Elements e .. e+B-1 into the block rows of a chain assembled element by element in order
// (no zeroing pass): node e's gradient and, unless diag is null, Hessian block diag[0] get the
// first element's part added; for nodes e+1 .. e+B, gradient[j] and diag[j] are written with
// element e+j-1's part and then get element e+j's part added (except the last); the coupling
// blocks lower[0..B-1] (A_{k,k-1} of nodes e+1 .. e+B) and the chords chord[0..B-1] are written. params: the B elements'
// constants; x, q: nodes e .. e+B. Returns false, having written nothing, when some element's
// relative rotation exceeds 0.56 rad (beyond the series of the batched log map): the caller
// then takes element_energy_gradient_hessian for these B elements. Unless energy is null, the B
// elements' energies go to energy[0..B-1], bit for bit element_energy_batch's.
bool element_accumulate_batch(int count, const ElementParams* const* params, const Vec3* x, const Quat* q,
                              Vec6* gradient, Mat6* diag, Mat6* lower, ElementChord* chord,
                              double* energy = nullptr);
// The energies of elements e .. e+B-1 into energy[0..B-1] (element_strain's); false as above.
bool element_energy_batch(int count, const ElementParams* const* params, const Vec3* x, const Quat* q,
                          double* energy);

// Midpoint frame of two node orientations: normalised q0 + q1 after aligning their signs.
Quat mid_frame(const Quat& q0, const Quat& q1);

// SO(3) helpers, exposed for the tests.
Mat3 skew(const Vec3& v);
Vec3 log_quat(const Quat& q);          // rotation vector of a unit quaternion (angle in [0, pi])
Quat exp_quat(const Vec3& theta);      // unit quaternion of a rotation vector
Mat3 right_jacobian_inverse(const Vec3& psi);
// M(p, w) with w^T (D J_r^{-1}(p)[u]) v = u^T M(p, w) v: the second-order term of the log map.
Mat3 right_jacobian_inverse_derivative(const Vec3& p, const Vec3& w);

}  // namespace endoarch
